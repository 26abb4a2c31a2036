"""The report's robot-world section (slipwmr.world.report, slipwmr.report.robot_world_claims).

The fast tests check the bisection on a known threshold and that the claims' verdicts
follow from the files; the slow one reads the section ``slipwmr reproduce`` wrote (shared
with tests/test_report.py) and checks its verdicts and limits against its own trials.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from reproduced_once import reproduced

from slipwmr import report as R
from slipwmr.world import report as WR
from slipwmr.world.params import Sensors


def _threshold(limit: float, calls: list[float]):  # type: ignore[no-untyped-def]
    def passes(v: float) -> tuple[bool, dict[str, float]]:
        calls.append(v)
        return v >= limit, {"v": v}
    return passes


@pytest.mark.parametrize("limit", [2.06, 7.3, 41.0])
def test_bisection_brackets_a_known_threshold(limit: float) -> None:
    calls: list[float] = []
    res = WR.bisect(_threshold(limit, calls), 100.0, 1.0, 5)
    lo, hi = res["bracket"]
    assert res["bracketed"] and hi < limit <= lo == res["limit"]
    assert res["ratio"] == pytest.approx(lo / hi) and res["ratio"] <= 100 ** (1 / 2 ** 5) + 1e-9
    assert len(calls) == 6 == len(res["trials"]) and calls[0] == 1.0
    assert [t["meets_bar"] for t in res["trials"]] == [c >= limit for c in calls]


def test_bisection_reports_an_unbracketed_limit_and_snaps() -> None:
    res = WR.bisect(_threshold(0.5, []), 100.0, 1.0, 5)
    assert not res["bracketed"] and res["limit"] == 1.0 and len(res["trials"]) == 1
    # rates snap to servo / integer: every trial is a rate the robot world accepts
    res = WR.bisect(_threshold(3.0, []), 100.0, 1.0, 5, lambda v: 1000 / max(1, round(1000 / v)))
    for t in res["trials"]:
        n = 1000 / t["value"]
        assert math.isclose(n, round(n), rel_tol=1e-9)


def test_noise_scale_multiplies_the_white_noise_only() -> None:
    base, s = Sensors(), WR.scaled_sensors(4.0)
    for k in WR.NOISE_FIELDS:
        assert getattr(s, k) == pytest.approx(4 * getattr(base, k))
    assert (s.gyro_bias, s.acc_bias, s.encoder_cpr) == (base.gyro_bias, base.acc_bias,
                                                        base.encoder_cpr)


def _doc(reg_ok: bool, rate: float, noise: float) -> dict:  # type: ignore[type-arg]
    side = {"regulation": {"ideal": {"final_position_error_m": 2e-4,
                                     "final_heading_error_rad": 3e-4, "meets_bar": True},
                           "robot": {"final_position_error_m": 9e-5 if reg_ok else 0.3,
                                     "final_heading_error_rad": 0.012, "meets_bar": reg_ok}},
            "turning": {"ideal": {"radius_over_limit": 1.01, "f3_steady_over_peak": 0.99,
                                  "meets_bar": True},
                        "robot": {"radius_over_limit": 1.01, "f3_steady_over_peak": 0.99,
                                  "meets_bar": True}}}
    lim = {"limit": rate, "bracket": [rate, rate / 1.2], "bracketed": True, "ratio": 1.2,
           "unit": "Hz"}
    nz = {"limit": noise, "bracket": [noise, noise * 1.2], "bracketed": True, "ratio": 1.2,
          "unit": "x"}
    return {"side_by_side": side, "figure": "robot_world/fig_world_comparison.png",
            "limits": {"regulation": {"rate": lim, "noise": nz},
                       "turning": {"rate": {**lim, "limit": 500.0}, "noise": nz}}}


@pytest.mark.parametrize(("reg_ok", "rate", "noise"),
                         [(True, 2.0, 3.6), (False, 2.0, 3.6), (True, 100.0, 3.6),
                          (True, 2.0, 1.0)])
def test_claims_follow_from_the_written_summary(tmp_path: Path, reg_ok: bool, rate: float,
                                                noise: float) -> None:
    (tmp_path / WR.FOLDER).mkdir()
    (tmp_path / WR.FOLDER / "summary.json").write_text(json.dumps(_doc(reg_ok, rate, noise)))
    rows = R.robot_world_claims(WR.load_summary(tmp_path))
    assert [r.part for r in rows] == ["robot world"] * 4
    assert rows[0].verdict == (R.HOLDS if reg_ok else R.FAILS)
    assert rows[1].verdict == R.HOLDS
    margin = rate < 100.0 and noise > 1.0
    assert rows[2].verdict == (R.HOLDS if margin else R.FAILS)
    assert rows[3].verdict == (R.HOLDS if noise > 1.0 else R.FAILS)
    table = "\n".join(R.robot_world_table(WR.load_summary(tmp_path)))
    assert f"| regulation, corrected | {R._fmt(rate)} |" in table
    assert "fig_world_comparison" in R.CAPTIONS


@pytest.mark.slow
def test_reproduce_robot_world_section(tmp_path_factory: pytest.TempPathFactory) -> None:
    rep = reproduced(tmp_path_factory)
    d = rep / WR.FOLDER
    doc = WR.load_summary(rep)
    assert (d / WR.FIGURE).is_file() and doc["figure"] == f"{WR.FOLDER}/{WR.FIGURE}"
    # the side-by-side verdicts are the bars applied to the runs' own metrics files
    for scen, ok in (("regulation", WR.regulation_ok), ("turning", WR.turning_ok)):
        for world in ("ideal", "robot"):
            m = json.loads((d / f"{scen}_{world}.json").read_text())
            assert m["world"] == world
            assert doc["side_by_side"][scen][world]["meets_bar"] == ok(m), (scen, world)
    # issue 13's bars at the robot world's defaults
    assert doc["side_by_side"]["regulation"]["robot"]["meets_bar"]
    assert doc["side_by_side"]["turning"]["robot"]["meets_bar"]
    limits = json.loads((d / "limits.json").read_text())
    for scen in ("regulation", "turning"):
        for q in ("rate", "noise"):
            r = limits[scen][q]
            assert r["bracketed"], (scen, q)
            by_value = {t["value"]: t["meets_bar"] for t in r["trials"]}
            lo, hi = r["bracket"]
            assert by_value[hi] is False and (lo not in by_value or by_value[lo]), (scen, q)
            assert r["ratio"] <= 1.6
    claims = [c for c in json.loads((rep / "claims.json").read_text())
              if c["part"] == "robot world"]
    assert [c["verdict"] for c in claims] == [c.verdict for c in R.robot_world_claims(doc)]
    assert "Robot world: limits of each law" in (rep / "report.md").read_text()


@pytest.mark.slow
def test_continuous_mode_runs_the_law_inside_the_rk4_stages_and_parks() -> None:
    from slipwmr.world import run as W
    from slipwmr.world.params import Control, World

    cfg = W.RobotRegulation(world=World(control=Control(mode="continuous")))
    loop, _ = W.regulation_loop("corrected", cfg.resolved(), np.array([-2, -1, 1.57, 0, 0, 0,
                                                                        0, 0, 0, 0.0]))
    assert loop.continuous and loop.name.endswith("_continuous")
    m = W.simulate_regulation("corrected", world="robot", robot_cfg=cfg).metrics
    assert m["control_mode"] == "continuous" and m["control_rate_hz"] is None
    assert m["control_delay_samples"] == 0
    assert WR.regulation_ok(m), (m["final_position_error_m"], m["final_heading_error_rad"])
    sampled = W.simulate_regulation("corrected", world="robot").metrics
    assert m["final_heading_error_rad"] != sampled["final_heading_error_rad"]
