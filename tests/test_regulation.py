"""Issue 5: the Sec. 3.1 regulation loop end to end (each law's actual outcome, stated honestly)."""

from __future__ import annotations

import csv
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from slipwmr import cli
from slipwmr import regulation as R
from slipwmr.errors import InvalidParameterError, SingularStateError
from slipwmr.params import LinearTraction, RegulationGains


@pytest.fixture(scope="module")
def runs() -> dict[str, R.RegulationRun]:
    return {law: R.simulate_regulation(law) for law in R.ALL_LAWS}


def test_corrected_law_reaches_goal(runs: dict[str, R.RegulationRun]) -> None:
    m = runs["corrected"].metrics
    assert not m["diverged"]
    assert m["final_position_error_m"] <= 0.01 and m["final_heading_error_rad"] <= 0.01
    assert m["final_position_error_m"] < 1e-3
    assert m["settle_time_s"] is not None and 100 < m["settle_time_s"] < 130
    assert m["phi_monotone"] and m["inside_paper_condition"] and m["y10_w10"] > 0
    assert m["max_wheel_speed_rad_s"] < 5 and m["max_lateral_slip_speed_m_s"] < 0.01


def test_derived_law_stops_short_as_derived(runs: dict[str, R.RegulationRun]) -> None:
    """The derivation predicts x0 -> d l2/(l2 - l1) = 0.10 m (regulation.quasi_steady_offset)."""
    m = runs["derived"].metrics
    assert not m["diverged"] and m["settle_time_s"] is None
    assert abs(m["final_pose"][0] - 0.05 * 2 / (2 - 1)) < 1e-3
    assert abs(m["final_pose"][1]) < 1e-4 and m["final_heading_error_rad"] < 0.01


def test_paper_law_diverges(runs: dict[str, R.RegulationRun]) -> None:
    m = runs["paper"].metrics
    assert m["diverged"] and m["diverged_at_s"] < 2.0
    assert m["settle_time_s"] is None
    assert np.isfinite(runs["paper"].result.table()).all()


def test_baseline(runs: dict[str, R.RegulationRun]) -> None:
    m = runs["baseline"].metrics
    assert not m["diverged"]
    assert m["final_position_error_m"] <= 0.01 and m["final_heading_error_rad"] <= 0.01


@pytest.mark.parametrize("k1", [0.044, 0.1])
def test_phi_decays_at_k1(k1: float) -> None:
    """Eq. 32 (with Eq. 48's w2 transient gone): -d ln|phi|/dt = k1."""
    setup = R.Setup(gains=RegulationGains(k1=k1))
    m = R.simulate_regulation("corrected", setup=setup).metrics
    assert abs(m["phi_decay_rate_1_s"] - k1) < 1e-3 * k1


def test_w_decay_along_run(runs: dict[str, R.RegulationRun]) -> None:
    """Eqs. 50-51 along the simulated run: w1 = w10 e^{-K t}, w2 = w20 e^{-L t}."""
    for law in ("corrected", "derived"):
        res = runs[law].result
        g = RegulationGains()
        for col, rate in (("w1", g.K), ("w2", g.L)):
            w = res[col]
            pred = w[0] * np.exp(-rate * res.t)
            sel = np.abs(pred) > 1e-6 * abs(w[0])
            assert np.max(np.abs(w[sel] - pred[sel])) < 1e-6 * abs(w[0])
        assert abs(runs[law].metrics["w1_decay_rate_1_s"] - g.K) < 1e-4


def test_default_scenario_is_fast(runs: dict[str, R.RegulationRun]) -> None:
    """Issue 5 bar: the default scenario simulates in <= 1 s wall after compilation."""
    assert runs["corrected"].metrics["wall_time_s"] <= 1.0
    assert runs["corrected"].metrics["steps"] == 200_000


def test_eps_independence() -> None:
    """Issue 5.4: the result converges as eps_v shrinks (differences shrink, outcome stays)."""
    prev, diffs = None, []
    for eps in (1e-2, 1e-3, 1e-4):
        setup = R.Setup(traction=LinearTraction(eps_v=eps))
        run = R.simulate_regulation("corrected", setup=setup)
        m = run.metrics
        assert m["final_position_error_m"] < 1e-3 and m["settle_time_s"] is not None
        X = np.c_[run.result["x0"], run.result["y0"], run.result["phi"]]
        if prev is not None:
            diffs.append(float(np.max(np.abs(X - prev))))
        prev = X
    assert diffs[1] < diffs[0] / 5 and diffs[0] < 1e-3


@pytest.mark.slow
def test_grid_reaches_goal() -> None:
    """Issue 5.3: 192 starts in a 4 m x 4 m box, 8 headings each, all reach the goal."""
    starts = R.grid_starts()
    assert len(starts) >= 100
    out = R.simulate_grid(starts, "corrected")
    assert all("refused" not in o for o in out)
    for o in out:
        assert not o["diverged"], o["start"]
        assert o["final_position_error_m"] <= 0.01, o["start"]
        assert o["final_heading_error_rad"] <= 0.01, o["start"]
    assert sum(not o["inside_paper_condition"] for o in out) > 0  # outside starts work too


def test_singular_start() -> None:
    """Only the laws without a pre-manoeuvre refuse phi0 = 0; corrected refuses only the far."""
    with pytest.raises(SingularStateError, match="z3"):
        R.simulate_regulation("derived", R.Start(1.0, 1.0, 0.0))
    R.check_start(R.Setup(), R.Start(1.0, 1.0, 0.0), "corrected")  # the turn handles it
    with pytest.raises(SingularStateError, match="Hurwitz speed bound"):
        R.check_start(R.Setup(), R.Start(30.0, 0.0, 1.0), "corrected")
    R.check_start(R.Setup(), R.Start(10.0, 0.0, 1.0), "corrected")
    with pytest.raises(SingularStateError, match="y10 w10"):
        R.check_start(R.Setup(), R.Start(1.0, -1.0, 0.3), "corrected", require_condition=True)
    with pytest.raises(SingularStateError, match="pre-manoeuvre"):
        R.check_start(R.Setup(), R.Start(1.0, 1.0, 1e-3), "corrected", require_condition=True)


def _reached(o: dict[str, object]) -> bool:
    return (not o["diverged"] and float(o["final_position_error_m"]) <= 0.01  # type: ignore
            and float(o["final_heading_error_rad"]) <= 0.01)  # type: ignore[arg-type]


def test_small_headings_take_the_premanoeuvre() -> None:
    """Issue 11.2: starts at phi0 = 1e-3 and exactly 0 turn in place first, then reach the goal."""
    starts = [R.Start(1.0, 1.0, 1e-3), R.Start(1.0, 1.0, 0.0), R.Start(-2.0, 0.5, -2e-4)]
    out = R.simulate_grid(starts, "corrected")
    for o in out:
        assert _reached(o), o["start"]
        assert o["premanoeuvre"] and 10.0 < o["sigma_started_at_s"] < 25.0, o
        assert o["settle_time_s"] < 150.0 and o["max_wheel_speed_rad_s"] < 10.0, o
    # the laws without phases still fail from the first start (the reproduction)
    assert R.simulate_regulation("derived", starts[0]).metrics["diverged"]


def test_phases_in_the_record(runs: dict[str, R.RegulationRun]) -> None:
    """Sec. 4.1 start: no pre-manoeuvre (margin > 0 at rest), sigma-process from t = 0."""
    m, res = runs["corrected"].metrics, runs["corrected"].result
    assert not m["premanoeuvre"] and m["sigma_started_at_s"] == 0.0 and m["parked_at_s"] is None
    assert set(np.unique(res["phase"])) == {1.0}
    assert np.allclose(res["t_sigma"], res.t) and not res["t_park"].any()


@pytest.mark.slow
def test_parked_robot_stays_parked() -> None:
    """Issue 11.1: within 1 cm / 0.01 rad at t = 2,000 s from Sec. 4.1 and grid starts."""
    grid = R.grid_starts()
    starts = [R.Start(), grid[0], grid[37], grid[101], grid[-1]]
    setup = R.Setup(sim=R.RegulationSim(t_final=2000.0, record_every=1000))
    out = R.simulate_grid(starts, "corrected", setup)
    floor = R.start_criteria(setup, R.Start().state())["park_floor"]
    for o in out:
        assert _reached(o), o["start"]
        assert o["parked_at_s"] is not None and o["parked_at_s"] < 400.0, o
        assert o["final_position_error_m"] <= 2 * floor + 1e-9, o  # parked at the floor
    run = R.simulate_regulation("corrected", setup=setup)
    res, t_park = run.result, run.metrics["parked_at_s"]
    after = res.t >= t_park + 1.0
    for col in ("x0", "y0", "phi"):
        assert np.ptp(res[col][after]) < 1e-9  # nothing moves once parked
    # the settle time is unchanged (118.6 s at 0.1 s rows; these rows are 1 s apart)
    assert abs(run.metrics["settle_time_s"] - 118.6) <= 1.0


@pytest.mark.slow
def test_random_starts_all_reach_the_goal() -> None:
    """Issue 11.2 bar: 200 seeded starts, +-3 m, |phi0| log-uniform in [1e-4, pi], both signs."""
    rng = np.random.default_rng(2026)
    starts = []
    for _ in range(200):
        x, y = rng.uniform(-3.0, 3.0, 2)
        mag = 10.0 ** rng.uniform(-4.0, math.log10(math.pi))
        starts.append(R.Start(float(x), float(y), float(rng.choice([-1.0, 1.0]) * mag)))
    out = R.simulate_grid(starts, "corrected")
    refused = [o for o in out if "refused" in o]
    assert all(o["refused"] for o in refused)
    assert sum(_reached(o) for o in out if "refused" not in o) + len(refused) == 200
    assert not refused  # within +-3 m nothing needs refusing
    assert sum(o["premanoeuvre"] for o in out) > 50  # the small headings did use the turn


def test_divergence_rerun_is_bounded() -> None:
    """Issue 11.4: the divergence is resolved by re-running one record interval only."""
    setup = R.Setup(sim=R.RegulationSim(t_final=20.0, record_every=500))
    run = R.simulate_regulation("paper", setup=setup)
    res, m = run.result, run.metrics
    assert m["diverged"]
    info = res.meta["refined_divergence"]
    coarse = round(info["from_t_s"] / 0.5) + 1
    assert len(res) == coarse + info["rows"] - 1 <= coarse + 500
    assert info["from_t_s"] < m["diverged_at_s"] <= info["from_t_s"] + 0.5
    assert np.all(np.diff(res.t) > 0) and np.isfinite(res.table()).all()
    fine = R.simulate_regulation("paper", setup=R.Setup(sim=R.RegulationSim(
        t_final=20.0, record_every=1)))
    assert abs(fine.metrics["diverged_at_s"] - m["diverged_at_s"]) < 1e-9


def test_mismatch_loop() -> None:
    """The controller reads p_model, the plant p: same model -> same run; other beta -> other."""
    setup = R.Setup(sim=R.RegulationSim(t_final=20.0))
    loop, loop_mm = R._loop("corrected"), R._loop("corrected", mismatch=True)
    assert "p_model" in loop_mm.params and "p_model" not in loop.params
    from slipwmr.engine import simulate

    x0 = R.Start().state()
    a = simulate(loop, x0, None, R.param_vectors(setup, "corrected"), 20.0, 1e-3, 1, 100)
    b = simulate(loop_mm, x0, None, R.param_vectors(setup, "corrected", setup), 20.0, 1e-3, 1,
                 100)
    assert np.array_equal(a.x, b.x)
    other = replace(setup, traction=LinearTraction(beta=-9.0))
    c = simulate(loop_mm, x0, None, R.param_vectors(setup, "corrected", other), 20.0, 1e-3, 1,
                 100)
    assert np.max(np.abs(c.x - a.x)) > 1e-6


def _cli(tmp: Path, *args: str) -> int:
    return cli.main(["regulate", "--out", str(tmp), *args])


def test_cli_default_writes_everything(tmp_path: Path) -> None:
    out = tmp_path / "reg"
    assert _cli(out) == 0
    names = {p.name for p in out.iterdir()}
    assert {"trajectory.csv", "metrics.json", "fig03_trajectory.png", "fig04_configuration.png",
            "fig05_lateral_slip.png", "fig06_longitudinal_slip.png", "fig07_wheel_speeds.png",
            "fig07b_baseline_comparison.png"} <= names
    m = json.loads((out / "metrics.json").read_text())
    for key in ("law", "diverged", "diverged_at_s", "final_pose", "final_position_error_m",
                "final_heading_error_rad", "settle_time_s", "phi_monotone",
                "max_wheel_speed_rad_s", "max_abs_slip_ratio", "max_lateral_slip_speed_m_s",
                "y10_w10", "wall_time_s", "steps"):
        assert key in m
    assert m["law"] == "corrected" and "baseline" in m["others"]
    with (out / "trajectory.csv").open() as fh:
        header = next(csv.reader(fh))
    assert header[:4] == ["t [s]", "x0 [m]", "y0 [m]", "phi [rad]"]


def test_cli_paper_law_exits_3_and_keeps_rows(tmp_path: Path) -> None:
    out = tmp_path / "paper"
    assert _cli(out, "--law", "paper", "--no-plots", "--no-baseline") == 3
    m = json.loads((out / "metrics.json").read_text())
    assert m["diverged"] and m["diverged_at_s"] is not None
    text = (out / "trajectory.csv").read_text()
    assert "nan" not in text.lower() and "inf" not in text.lower()
    assert len(text.splitlines()) >= 2


@pytest.mark.parametrize("section,key,value,needle", [
    ("robot", "m", -1.0, "robot.m"), ("robot", "I", 0.0, "robot.I"),
    ("robot", "b", 0.0, "robot.b"), ("robot", "r", -0.1, "robot.r"),
    ("traction", "alpha", 0.0, "traction.alpha"), ("traction", "beta", 1.0, "traction.beta"),
    ("regulation", "K", 0.01, "regulation.K"), ("regulation", "l1", 3.0, "regulation.l1"),
])
def test_cli_bad_parameters(tmp_path: Path, capsys: pytest.CaptureFixture[str], section: str,
                            key: str, value: float, needle: str) -> None:
    toml = tmp_path / "bad.toml"
    toml.write_text(f"[{section}]\n{key} = {value}\n")
    out = tmp_path / "out"
    assert _cli(out, "--params", str(toml)) == 2
    assert needle in capsys.readouterr().err
    assert not out.exists()
    assert not any(p.name.startswith(".out.") for p in tmp_path.iterdir())


def test_cli_singular_exit_2(tmp_path: Path) -> None:
    assert _cli(tmp_path / "s", "--phi0", "0", "--law", "derived") == 2
    assert not (tmp_path / "s").exists()
    assert _cli(tmp_path / "far", "--x0", "30", "--y0", "0", "--phi0", "1") == 2
    assert not (tmp_path / "far").exists()


def test_cli_small_heading_reaches_goal(tmp_path: Path) -> None:
    """Issue 11.2's reproduction: --x0 1 --y0 1 --phi0 0.001 exited 3 at 3 ms."""
    out = tmp_path / "small"
    assert _cli(out, "--x0", "1", "--y0", "1", "--phi0", "0.001", "--no-plots",
                "--no-baseline") == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["premanoeuvre"] and m["final_position_error_m"] < 0.01


def test_start_wraps_heading() -> None:
    assert math.isclose(R.Start(0, 1, 2 * math.pi + 0.5).state()[2], 0.5)
    with pytest.raises(InvalidParameterError):
        R.Start(float("nan"), 0, 1)


def test_sim_settings_validated() -> None:
    with pytest.raises(InvalidParameterError, match="multiple"):
        replace(R.RegulationSim(), t_final=0.05)


def test_phase_figure(runs: dict[str, R.RegulationRun], tmp_path: Path) -> None:
    """The report's phase figure is drawn from recorded phases (pre-manoeuvre shown)."""
    from slipwmr import plots_regulation as P

    small = R.simulate_regulation("corrected", R.Start(1.0, 1.0, 1e-3),
                                  R.Setup(sim=R.RegulationSim(t_final=30.0)))
    assert small.metrics["premanoeuvre"] and set(np.unique(small.result["phase"])) == {0.0, 1.0}
    path = tmp_path / P.PHASE_FIGURE
    P.fig08_phases({"Sec. 4.1": runs["corrected"], "small heading": small}, path)
    assert path.stat().st_size > 10_000


def test_settle_time_wraps_the_heading() -> None:
    """A robot parked at phi = 2 pi is at the goal: settled like one at phi = 0 (the
    comparison found the baseline parking so); one at phi = pi is not."""
    from slipwmr.regulation import SETTLE_PHI_RAD, settle_time

    t = np.linspace(0.0, 10.0, 11)
    pos = np.full(11, 1e-3)
    pos[:3] = 1.0
    for offset, expect in ((0.0, 3.0), (2 * np.pi, 3.0), (-2 * np.pi, 3.0), (np.pi, None)):
        phi = np.full(11, offset + 0.5 * SETTLE_PHI_RAD)
        assert settle_time(t, pos, phi) == expect, offset
