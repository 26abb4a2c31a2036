"""Issue 16, deliverable 2: the NMPC (slipwmr.nmpc)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from slipwmr import generated as gen
from slipwmr import nmpc
from slipwmr.errors import InvalidParameterError, OptimalControlError
from slipwmr.params import Start


def _robot_model() -> np.ndarray:
    """The robot world's controller model (design plant) as ``model_design_rhs``'s p."""
    from slipwmr.params import vector
    from slipwmr.world import scenarios as sc
    from slipwmr.world.params import World
    from slipwmr.world.run import RobotRegulation

    cfg = RobotRegulation().resolved()
    model = sc.controller_model(World(), cfg.robot, cfg.tyre.p_full(cfg.robot), cfg.tyre.eps_v)
    return vector(gen.describe("model_design_rhs").input("p").labels, extra=model)


def _replay_open_loop(p: np.ndarray, ts: float, x0: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The plan's inputs replayed from ``x0`` alone by CVODES on the emitted plant."""
    import casadi as ca

    rhs = gen.load("model_design_rhs")
    xs, us = ca.SX.sym("x", 6), ca.SX.sym("u", 2)
    integ = ca.integrator("replay", "cvodes", {"x": xs, "p": us, "ode": rhs(xs, us, p)},
                          0.0, ts, {"abstol": 1e-10, "reltol": 1e-10})
    out = [np.asarray(x0, float)]
    for uk in u:
        out.append(np.asarray(integ(x0=out[-1], p=uk)["xf"]).ravel())
    return np.array(out)


@pytest.fixture(scope="module")
def ideal() -> dict[str, Any]:
    return nmpc.nmpc_regulate(Start(), world="ideal", t_final=8.0, rate_hz=10.0)


def test_ideal_world_reaches_the_goal_and_records_solve_times(ideal: dict[str, Any]) -> None:
    m = ideal
    assert m["success"], m.get("error")
    assert m["final_pos_err_m"] <= 0.01 and m["final_phi_err_rad"] <= 0.01
    assert m["max_pos_err_after_settle_m"] <= 0.01
    assert m["settle_time_s"] is not None and m["settle_time_s"] <= 8.0 - nmpc.HOLD_S
    st = m["solve_time_s"]
    assert st["n"] == m["samples"] == 80
    assert 0 < st["median"] <= st["p99"] <= st["max"]
    assert m["solve_time_p99_s"] == st["p99"]
    assert sum(m["status_counts"].values()) == m["samples"]
    assert m["fallbacks"] == 0
    assert m["peak_wheel_speed_rad_s"] <= m["world_info"]["w_max_rad_s"] + 1e-9
    assert m["energy"] > 0
    # the comparison's contract: these keys, and JSON-ready
    assert {"success", "settle_time_s", "final_pos_err_m", "final_phi_err_rad",
            "peak_wheel_speed_rad_s", "energy", "solve_time_p99_s"} <= set(m)
    json.loads(json.dumps(m))


def test_grid_is_two_gains_by_three_values_of_the_dataclass() -> None:
    assert len(nmpc.NMPC_GRID) == 2
    assert all(len(v) == 3 for v in nmpc.NMPC_GRID.values())
    for name, values in nmpc.NMPC_GRID.items():
        for v in values:
            assert getattr(nmpc.NmpcGains.from_mapping({name: v}), name) == v
    with pytest.raises(InvalidParameterError, match="unknown NMPC gain"):
        nmpc.NmpcGains.from_mapping({"q_nope": 1.0})
    with pytest.raises(InvalidParameterError, match="nmpc.horizon_s"):
        nmpc.NmpcGains(horizon_s=-1.0)


def test_first_plan_agrees_with_a_replay_of_the_emitted_plant() -> None:
    """The discretisation (one Radau IIA step per 100 ms interval) against CVODES from the
    start alone: the predicted trajectory is the plant's, to millimetres."""
    p = _robot_model()
    ctl = nmpc.build(p, 0.1, delay=1, w_max=60.0, du_max=3.1)
    x0 = Start().state()
    ctl.initialise(x0)
    assert ctl.w0 is not None
    x_plan, u_plan = ctl.w0[ctl.idx_x], ctl.w0[ctl.idx_u]
    rep = _replay_open_loop(p, 0.1, x0, u_plan)
    err = np.abs(rep - x_plan)
    pos = np.hypot(err[:, 0], err[:, 1])
    print(f"replay: position {pos.max():.3g} m, heading {err[:, 2].max():.3g} rad, "
          f"eta_dot {err[:, 3].max():.3g}, v {err[:, 4:6].max():.3g} m/s")
    # measured: 3.0 mm in position over the 2 s plan (0.14 % of the 2.2 m travelled),
    # 0.0018 rad in heading, 0.020 m/s in the wheel-centre speeds
    assert pos.max() < 0.006
    assert err[:, 2].max() < 0.005
    assert err[:, 4:6].max() < 0.04
    # the 2 s plan cannot reach the goal under the acceleration bound (the terminal
    # penalty is soft): it gets within a tenth of the start's distance
    assert math.hypot(*x_plan[-1, :2]) < 0.1 * math.hypot(*x0[:2])


def test_failed_solves_fall_back_to_the_shifted_plan_and_are_counted() -> None:
    p = _robot_model()
    ctl = nmpc.build(p, 0.1, delay=0, w_max=60.0, max_iter=1)
    x0 = Start().state()
    ctl.initialise(x0)
    assert ctl.plan_u is not None
    plan = ctl.plan_u.copy()
    away = x0 + np.array([0.05, -0.05, 0.1, 0.0, 0.0, 0.0])  # one iteration cannot do it
    r = ctl.step(away)
    assert not r.ok and r.status.startswith("fallback: ")
    np.testing.assert_allclose(r.u, plan[1])  # the previous plan's next input
    with pytest.raises(OptimalControlError, match="in a row"):
        for _ in range(ctl.n):
            ctl.step(away)


def test_failed_first_solve_is_a_typed_error() -> None:
    ctl = nmpc.build(_robot_model(), 0.1, delay=0, w_max=60.0, init_max_iter=1)
    with pytest.raises(OptimalControlError) as exc:
        ctl.step(Start().state())
    assert exc.value.status == "Maximum_Iterations_Exceeded"


@pytest.mark.parametrize("argv, message", [
    (["--rate", "-1"], "rate_hz"),
    (["--t-final", "1.05"], "multiple of the control period"),
    (["--world", "robot", "--rate", "7"], "control.rate_hz"),
    (["--horizon", "0"], "nmpc.horizon_s"),
    (["--solver", "newton"], "invalid choice"),
    (["--world", "moon"], "invalid choice"),
    (["--task", "turn", "--mu", "-1"], "mu"),
    (["--task", "turn", "--speed", "0"], "speed"),
    (["--task", "turn", "--speed", "6"], "the wheels cannot roll faster"),
    (["--task", "turn", "--model-mu", "nan"], "model_mu"),
    (["--task", "turn", "--x0", "1"], "not apply to --task turn"),
    (["--mu", "0.5"], "not apply to --task park"),
    (["--task", "fly"], "invalid choice"),
])
def test_bad_options_exit_2_and_write_nothing(tmp_path: Path, capsys: Any, argv: list[str],
                                              message: str) -> None:
    from slipwmr.cli import main

    out = tmp_path / "o"
    try:
        code = main(["nmpc", *argv, "--out", str(out)])
    except SystemExit as exc:  # argparse's own refusals
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err
    assert message in err
    assert not out.exists()


def test_robot_world_reaches_the_goal_in_real_time(tmp_path: Path) -> None:
    """The bar: from the Sec. 4.1 start in the robot world, within 1 cm / 0.01 rad and
    staying (5.6 s with an empty compile cache, measured). The other half of the bar, p99
    of the solve time below the 100 ms period, is a speed claim: measured by
    ``python -m benchmarks.nmpc`` (``make bench``), not asserted in a timed test."""
    from slipwmr.cli import main

    out = tmp_path / "robot"
    assert main(["nmpc", "--world", "robot", "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["success"] and m["world"] == "robot"
    assert m["final_pos_err_m"] <= 0.01 and m["final_phi_err_rad"] <= 0.01
    assert m["max_pos_err_after_settle_m"] <= 0.01
    assert m["max_phi_err_after_settle_rad"] <= 0.01
    assert m["real_time"] == (m["solve_time_p99_s"] < m["control_period_s"])
    assert m["world_info"]["delay_samples"] == 1
    assert m["peak_wheel_speed_rad_s"] <= 60.0 * 1.05  # the servo's speed limit
    head = (out / "trajectory.csv").read_text().splitlines()[0]
    assert head.startswith("t [s],x0 [m],y0 [m],phi [rad]")
    rows = (out / "solves.csv").read_text().splitlines()
    assert len(rows) == m["samples"] + 1
    assert math.isclose(m["t_final_s"], 12.0)


# --- the turning NMPC ----------------------------------------------------------------------


def test_turn_model_is_the_full_plants_body_rows_with_wheel_speed_inputs() -> None:
    """The prediction model drops nothing but the wheels' own dynamics: the body rows of
    ``model_full_rhs`` read neither the torques nor the pose."""
    import casadi as ca

    f = gen.load("model_full_rhs")
    x, u, p = ca.SX.sym("x", 8), ca.SX.sym("u", 2), ca.SX.sym("p", f.numel_in(2))
    xd = f(x, u, p)
    for i in range(3, 6):
        assert not ca.depends_on(xd[i], u) and not ca.depends_on(xd[i], x[:3])
    pv = nmpc._turn_params(nmpc.TurnSetup(mu=0.5), 0.5)
    rng = np.random.default_rng(3)
    for _ in range(5):
        xr = np.r_[rng.normal(size=3), rng.uniform(-1, 1), rng.uniform(1, 3, 2),
                   rng.uniform(5, 30, 2)]
        full = np.asarray(f(xr, rng.normal(size=2), pv)).ravel()
        np.testing.assert_allclose(np.asarray(nmpc.turn_model()(xr[3:6], xr[6:8], pv)).ravel(),
                                   full[3:6], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(np.asarray(nmpc.turn_plant()(xr[:6], xr[6:8], pv)).ravel(),
                                   full[:6], rtol=1e-12, atol=1e-12)


def test_turn_first_plan_agrees_with_a_replay_of_the_emitted_model() -> None:
    """One Radau IIA step per 50 ms interval against CVODES, from straight driving at
    2 m/s into the drift of the reference (mu = 0.3): the prediction is the model's."""
    import casadi as ca

    setup = nmpc.TurnSetup(mu=0.3, speed=2.0)
    ref = nmpc.turn_reference(setup)
    ctl = nmpc._turn_controller(setup, ref, nmpc.TurnGains(), 0.05, "ipopt", "qrqp", 0,
                                60.0, math.inf)
    z0 = np.array([0.0, 2.0, 2.0])
    ctl.u_prev = np.full(2, 2.0 / 0.095)
    ctl.initialise(z0)
    assert ctl.w0 is not None
    z_plan, u_plan = ctl.w0[ctl.idx_x], ctl.w0[ctl.idx_u]
    pv = ctl.p_model[5:]
    zs, us = ca.SX.sym("z", 3), ca.SX.sym("u", 2)
    integ = ca.integrator("replay_turn", "cvodes",
                          {"x": zs, "p": us, "ode": nmpc.turn_model()(zs, us, pv)},
                          0.0, 0.05, {"abstol": 1e-10, "reltol": 1e-10})
    rep = [z0]
    for uk in u_plan:
        rep.append(np.asarray(integ(x0=rep[-1], p=uk)["xf"]).ravel())
    err = np.abs(np.array(rep) - z_plan).max()
    print(f"turn replay: {err:.3g} m/s over {ctl.n} intervals")
    assert err < 1e-3  # m/s (measured 6.2e-5)
    # the plan heads for the drift: lateral speed towards the reference's
    assert z_plan[-1, 0] < 0.5 * ref["state"]["eta_dot"]


def test_steady_turn_multistart_is_steady_turns_problem_and_the_peak_reference() -> None:
    """``"tightest"`` on ``|v_Po|`` is :func:`slipwmr.optimal.steady_turn`'s problem (same
    optimum where that one solves); ``"peak"`` keeps the tyre at its lateral peak."""
    from slipwmr.optimal import Bounds, steady_turn
    from slipwmr.params import RobotParams
    from slipwmr.turning import TyreParams, tyre_peaks

    rb, b = RobotParams(), Bounds.robot_world()
    st = steady_turn(2.0, TyreParams(mu=0.3), rb)
    ms = nmpc.steady_turn_multistart(2.0, 0.3, rb, b, "tightest", "Po")
    assert math.isclose(ms["yaw_rate_rad_s"], st["yaw_rate_rad_s"], rel_tol=1e-4)
    assert math.isclose(ms["radius_m"], st["radius_m"], rel_tol=1e-4)
    assert ms["radius_over_tyre_limit"] < 0.8  # the drift (see the README)
    pk = nmpc.steady_turn_multistart(2.0, 0.3, rb, b)  # "peak", forward speed
    s_ = pk["state"]
    assert math.isclose((s_["v1"] + s_["v2"]) / 2, 2.0, rel_tol=1e-8)
    sa = math.atan2(s_["eta_dot"], 2.0)
    assert math.isclose(sa, tyre_peaks(TyreParams(mu=0.3), rb).sa_peak, rel_tol=1e-3)
    # P_o's circle: the limit m v^2 / F3_peak is at the forward speed, |v_Po| is 1.7 %
    # above it (sa); at |v_Po| = v the wheels' forces pull it inside (measured 0.9828)
    assert 1.0 < pk["radius_over_tyre_limit"] < 1.03
    po = nmpc.steady_turn_multistart(2.0, 0.3, rb, b, "peak", "Po")
    assert 0.95 < po["radius_over_tyre_limit"] < 1.0


@pytest.fixture(scope="module")
def turn_ideal() -> dict[str, Any]:
    return nmpc.nmpc_turn(0.3, 2.0, world="ideal", t_final=6.0)


def test_turn_ideal_world_holds_the_tyre_peak_at_speed(turn_ideal: dict[str, Any]) -> None:
    """mu = 0.3, 2 m/s from straight driving: on the circle of the peak reference, inside
    the ESC law's bars (radius <= 1.07 x the tyre limit, |F3| >= 0.93 x the peak) with
    margin (measured: 1.0114 and 1.000), the forward speed held."""
    m = turn_ideal
    assert m["success"] and m["task"] == "turn" and m["fallbacks"] == 0
    assert all(m["bars"].values())
    assert m["reference"] == "peak" and m["speed_of"] == "forward"
    assert m["radius_over_limit"] < 1.02
    assert m["f3_steady_over_peak"] > 0.99
    assert m["held_speed_rms_error_last_half_m_s"] < 0.005 * 2.0
    ref = m["reference_state"]
    np.testing.assert_allclose(m["steady_wheel_speeds_rad_s"],
                               [ref["th1_dot"], ref["th2_dot"]], atol=0.1)
    st = m["solve_time_s"]
    assert st["n"] == m["samples"] == 120
    assert 0 < st["median"] <= st["p99"] <= st["max"]
    assert m["real_time"] == (st["p99"] < m["control_period_s"])
    json.loads(json.dumps(m))


def test_turn_robot_world_cli_writes_the_run(tmp_path: Path) -> None:
    from slipwmr.cli import main

    out = tmp_path / "turn"
    assert main(["nmpc", "--task", "turn", "--world", "robot", "--mu", "0.7", "--speed", "1",
                 "--t-final", "6", "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["success"] and m["world"] == "robot" and m["mu"] == 0.7 and m["model_mu"] == 0.7
    assert m["world_info"]["delay_samples"] == 1
    assert m["control_rate_hz"] == nmpc.TURN_RATE_HZ
    assert m["radius_over_limit"] < 1.02  # measured 1.0119
    assert m["f3_steady_over_peak"] > 0.99
    assert m["held_speed_rms_error_last_half_m_s"] < 0.005 * 1.0
    assert m["peak_wheel_speed_rad_s"] <= 60.0 * 1.05
    rows = (out / "solves.csv").read_text().splitlines()
    assert len(rows) == m["samples"] + 1 == 121
    head = (out / "trajectory.csv").read_text().splitlines()[0]
    assert head.startswith("t [s],x0 [m],y0 [m],phi [rad]")


def test_turning_nmpc_takes_the_tyre_shape() -> None:
    """``tyre=`` reaches the reference (and the plant): the comparison's low regime is a
    soft tyre (B = 5), not only a lower mu."""
    from slipwmr.turning import TyreParams

    stiff = nmpc.turn_reference(nmpc.TurnSetup(mu=0.1, speed=1.5))
    soft = nmpc.TurnSetup(mu=0.1, speed=1.5, tyre=TyreParams(mu=0.7, B_lat=5.0, B_lon=5.0))
    assert soft.tyre_at(0.1).mu == 0.1 and soft.tyre_at(0.1).B_lat == 5.0
    ref = nmpc.turn_reference(soft)
    assert abs(ref["state"]["eta_dot"] - stiff["state"]["eta_dot"]) > 1e-3  # more slip
