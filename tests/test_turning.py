"""Issue 6: the turning closed loop (Sec. 3.2, 4.2) meets its physical bars."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from slipwmr import cli
from slipwmr import turning as T
from slipwmr.errors import InvalidParameterError
from slipwmr.params import RobotParams

ROBOT = RobotParams()


def _assert_bars(m: dict[str, object]) -> None:
    assert T.bars(m) == {"radius": True, "f3": True, "speed": True, "observer": True}, m
    assert m["steady_slip_angle_in_peak_band"], m
    assert m["diverged"] is None


# --- parameters and bad input --------------------------------------------------------


@pytest.mark.parametrize("kw, rule", [
    ({"mu": 0.0}, "tyre.mu"), ({"mu": -0.3}, "tyre.mu"), ({"C_lat": 2.5}, "tyre.C_lat"),
    ({"C_lon": 1.0}, "tyre.C_lon"), ({"E_lat": 1.2}, "tyre.E_lat"), ({"B_lon": -1.0}, "B_lon"),
])
def test_non_physical_tyre_is_refused(kw: dict[str, float], rule: str) -> None:
    with pytest.raises(InvalidParameterError, match=rule):
        T.TyreParams(**kw)


def test_observer_gain_must_dominate_the_peak() -> None:
    tyre = T.TyreParams(mu=0.3)
    g = T.TurningGains.rule(tyre, ROBOT)
    g.check_against(tyre, ROBOT)
    with pytest.raises(InvalidParameterError, match="N_obs.*max\\|F3\\|"):
        T.TurningGains(**{**g.__dict__, "N_obs": 0.9 * 0.3 * ROBOT.m * ROBOT.g}
                       ).check_against(tyre, ROBOT)


@pytest.mark.parametrize("argv, word", [
    (["--mu", "0"], "mu"), (["--mu", "-1"], "mu"), (["--speed", "0"], "speed"),
    (["--speed", "-2"], "speed"),
])
def test_cli_bad_input_exits_2(tmp_path: Path, argv: list[str], word: str,
                               capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["turn", "--out", str(tmp_path), *argv]) == 2
    assert word in capsys.readouterr().err


@pytest.mark.parametrize("toml, word", [
    ("[turning]\nN_obs = 10.0\n", "N_obs"), ("[tyre]\nC_lat = 2.5\n", "C_lat"),
    ("[tyre]\nE_lon = 1.5\n", "E_lon"), ("[turning]\nbogus = 1.0\n", "bogus"),
])
def test_cli_bad_params_file_exits_2(tmp_path: Path, toml: str, word: str,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "p.toml"
    f.write_text(toml)
    assert cli.main(["turn", "--params", str(f), "--out", str(tmp_path / "o")]) == 2
    assert word in capsys.readouterr().err


# --- tyre -------------------------------------------------------------------------


@pytest.mark.parametrize("mu", [0.3, 0.7])
def test_tyre_peaks(mu: float) -> None:
    pk = T.tyre_peaks(T.TyreParams(mu=mu), ROBOT)
    assert pk.f3_peak_N == pytest.approx(mu * ROBOT.m * ROBOT.g, rel=1e-6)
    assert pk.fx_peak_N == pytest.approx(mu * ROBOT.m * ROBOT.g / 2, rel=1e-6)
    # E_lon = 0: closed form sr* = tan(pi/(2 C))/B (derive.turning.tyre_peak_inner)
    assert pk.sr_peak == pytest.approx(math.tan(math.pi / (2 * 1.65)) / 10.0, rel=1e-9)
    assert pk.sa_peak == pytest.approx(-0.18568, abs=1e-4)
    assert pk.sa_band[0] < pk.sa_peak < pk.sa_band[1] < 0


# --- closed loop --------------------------------------------------------------------


def test_sec42_scenario_meets_the_bars() -> None:
    """mu = 0.3, v = 2 m/s (Sec. 4.2): radius within 3 % of the limit, |F3| >= 97 %, speed
    and observer errors below 1 % of v and 2 % of the peak; <= 2 s wall for 10 s."""
    run = T.simulate_turn(0.3, 2.0)
    _assert_bars(run.metrics)
    assert run.metrics["wall_time_s"] <= 2.0
    assert run.metrics["observer_rms_error_N"] < 0.02 * run.metrics["f3_peak_N"]


@pytest.mark.slow
@pytest.mark.parametrize("mu", T.GRID_MU)
@pytest.mark.parametrize("speed", T.GRID_SPEED)
def test_grid_meets_the_bars(mu: float, speed: float) -> None:
    _assert_bars(T.simulate_turn(mu, speed).metrics)


def test_printed_eq66_destabilises_the_speed_loop() -> None:
    """The printed Eq. 66 spins a wheel up past 1e4 rad/s (1.2e7 rad/s by 10 s unbounded):
    a divergence, flagged, with no radius fitted from it."""
    m = T.simulate_turn(0.3, 2.0, controller="eq66_printed").metrics
    assert m["diverged"] is not None and "th" in m["diverged"], m
    assert 0 < m["diverged_at_s"] < 10.0
    assert m["steady_radius_m"] is None and m["speed_rms_error_m_s"] is None
    assert T.bars(m) == dict.fromkeys(T.BARS, False)


def test_paper_alpha_is_fragile() -> None:
    """alpha = 0.5 N (Sec. 3.2.1) never captures a sliding surface (see the paper check)."""
    tyre = T.TyreParams(mu=0.3)
    g = T.TurningGains(**{**T.TurningGains.rule(tyre, ROBOT).__dict__, "alpha": 0.5})
    m = T.simulate_turn(0.3, 2.0, gains=g).metrics
    assert m["f3_steady_over_peak"] < 0.1


def test_references() -> None:
    sa = T.simulate_turn(0.3, 2.0, controller="sa_regulator").metrics
    pr = T.simulate_turn(0.3, 2.0, controller="pure_rolling").metrics
    assert sa["f3_steady_over_peak"] > 0.99 and abs(sa["radius_over_limit"] - 1) < 0.03
    # pure rolling asked for 0.8 x the limit: it slides wide and loses speed
    assert pr["steady_radius_m"] > 1.1 * pr["radius_cmd_m"]
    assert pr["speed_rms_error_m_s"] > 0.01 * 2.0


def test_cli_writes_every_output(tmp_path: Path) -> None:
    out = tmp_path / "turn"
    assert cli.main(["turn", "--t-final", "2", "--out", str(out)]) == 0
    for name in ("fig02_traction.png", "fig08_trajectory.png", "fig09_lateral_slip.png",
                 "fig10_lateral_force.png", "fig11_wheel_torques.png", "fig12_references.png",
                 "trajectory.csv", "metrics.json"):
        assert (out / name).is_file(), name
    m = json.loads((out / "metrics.json").read_text())
    for key in ("mu", "speed_m_s", "f3_peak_N", "f3_steady_over_peak", "steady_radius_m",
                "radius_limit_m", "point_mass_radius_limit_m", "speed_rms_error_m_s",
                "observer_rms_error_N", "torque_rms_Nm", "wall_time_s", "steps", "references"):
        assert key in m, key
    assert m["radius_limit_m"] == pytest.approx(m["point_mass_radius_limit_m"], rel=1e-3)


# --- issue 11.3: a diverging turn exits 3; issue 12.1: parameters -----------------------


def test_diverging_turn_exits_3_and_writes_rows_and_metrics(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """[turning] T_f = 1e-7 makes the observer filter blow up within 10 ms: exit 3, the
    rows before the divergence and metrics.json written whole, no radius fitted."""
    f = tmp_path / "p.toml"
    f.write_text("[turning]\nT_f = 1e-7\n")
    out = tmp_path / "o"
    assert cli.main(["turn", "--params", str(f), "--t-final", "1", "--no-plots",
                     "--out", str(out)]) == 3
    err = capsys.readouterr().err
    assert "diverged" in err and "Traceback" not in err
    m = json.loads((out / "metrics.json").read_text())
    assert m["diverged"] and m["diverged_at_s"] < 0.1
    assert m["steady_radius_m"] is None and m["radius_over_limit"] is None
    rows = (out / "trajectory.csv").read_text().splitlines()
    assert len(rows) - 1 == m["rows"] >= 1
    assert "nan" not in (out / "trajectory.csv").read_text().lower()


def test_tyre_mu_is_used_when_mu_is_not_given() -> None:
    """Issue 12: simulate_turn(tyre=TyreParams(mu=0.6)) ran at mu = 0.3."""
    run = T.simulate_turn(tyre=T.TyreParams(mu=0.6), sim=T.TurningSim(t_final=0.1))
    assert run.metrics["mu"] == 0.6 and run.tyre.mu == 0.6
    p = run.result.meta["params"]["p"]
    assert p["K1y"] == pytest.approx(0.6 * ROBOT.m * ROBOT.g, rel=1e-12)
    assert run.metrics["f3_peak_N"] == pytest.approx(0.6 * ROBOT.m * ROBOT.g, rel=1e-6)
    # an explicit mu still wins over the tyre's
    assert T.simulate_turn(0.4, tyre=T.TyreParams(mu=0.6),
                           sim=T.TurningSim(t_final=0.1)).metrics["mu"] == 0.4


def test_friction_is_derived_from_mu_and_m() -> None:
    from slipwmr.params import full_plant_params

    for m, mu in ((17.0, 0.3), (30.0, 0.3), (17.0, 0.9)):
        p = full_plant_params(RobotParams(m=m), T.TyreParams(mu=mu))
        assert p["K1y"] == pytest.approx(mu * m * 9.81, rel=1e-15)
        assert p["K1x"] == pytest.approx(mu * m * 9.81 / 2, rel=1e-15)
    from slipwmr import describe

    assert set(full_plant_params(ROBOT, T.TyreParams())) == set(
        describe("model_full_rhs").input("p").labels)


def test_mismatch_loop_reads_its_own_parameters() -> None:
    """The controller reads p_model, the plant p: an exact model gives the same run as the
    shared loop; a wrong model (mu 0.5 believed, 0.3 real) changes the run."""
    sim = T.TurningSim(t_final=0.5)
    same = T.simulate_turn(0.3, 2.0, sim=sim)
    exact = T.simulate_turn(0.3, 2.0, sim=sim, model_tyre=T.TyreParams(mu=0.3))
    assert exact.metrics["model_mismatch"] and not same.metrics["model_mismatch"]
    assert abs(exact.result.x - same.result.x).max() <= 1e-12
    wrong = T.simulate_turn(0.3, 2.0, sim=sim, model_tyre=T.TyreParams(mu=0.5))
    assert wrong.result.meta["params"]["p_model"]["K1y"] == pytest.approx(0.5 * 17 * 9.81)
    assert wrong.result.meta["params"]["p"]["K1y"] == pytest.approx(0.3 * 17 * 9.81)
    assert abs(wrong.result.x - same.result.x).max() > 1e-3
    assert "p_model" in T._loop("esc", mismatch=True).param_labels
