"""Issue 16, item 1(b): the time-optimal entry into the tightest steady turn."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from slipwmr import optimal
from slipwmr.cli import main


@pytest.mark.slow
def test_turn_entry_reaches_the_tightest_circle_within_the_bounds() -> None:
    """From straight driving at 2 m/s (mu = 0.3) into a steady turn within 1 % of the
    tightest circle's yaw rate, in well under the ESC law's 4 s to reach 98 % of its own
    (wider) circle's yaw rate; the replay of the optimal inputs through CVODES stays on
    the nodes, the torques and wheel speeds in bounds. (One final-time guess: the CLI's
    three cost 3x the time.)"""
    steady = optimal.steady_turn(2.0)
    entry = json.loads(json.dumps(optimal.turn_entry(2.0, t_factors=(1.0,)).to_json()))
    assert entry["problem"] == "turn_entry" and entry["status"] in optimal.SUCCESS
    assert entry["yaw_rate_end_rad_s"] >= optimal.ENTRY_YAW_FRACTION * steady[
        "yaw_rate_rad_s"] - 1e-6
    assert 0.1 < entry["t_opt_s"] < 1.0  # 0.44 s measured
    assert entry["replay_defect"] < 0.05  # m/s, rad/s: 0.010 measured
    b = entry["bounds"]
    assert np.max(np.abs(entry["torques_N_m"])) <= b["tau_max"] + 1e-6
    x = entry["trajectory"]["x"]
    assert max(np.max(np.abs(x["th1_dot"])), np.max(np.abs(x["th2_dot"]))) <= b["w_max"] + 1e-6
    assert x["v1"][0] == pytest.approx(2.0) and abs(x["eta_dot"][0]) < 1e-9  # straight, 2 m/s


def test_turn_entry_refuses_bad_input(tmp_path: Path) -> None:
    from slipwmr.errors import InvalidParameterError

    with pytest.raises(InvalidParameterError, match="speed"):
        optimal.turn_entry(-1.0)
    with pytest.raises(InvalidParameterError, match="n_intervals"):
        optimal.turn_entry(2.0, n_intervals=2)
    out = tmp_path / "t"
    assert main(["optimal", "--turn-speed", "-2", "--out", str(out)]) == 2
    assert not out.exists()  # nothing written
