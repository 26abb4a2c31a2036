"""Issue 16: the optimal-control references (slipwmr.optimal)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from slipwmr import generated as gen
from slipwmr import optimal
from slipwmr.errors import InvalidParameterError, OptimalControlError
from slipwmr.params import RobotParams, Start, TyreParams, full_plant_params, vector
from slipwmr.turning import tyre_peaks


def test_bounds_come_from_the_robot_world() -> None:
    from slipwmr.world.params import Actuators

    b = optimal.Bounds.robot_world()
    assert (b.w_max, b.tau_max) == (Actuators().w_max, Actuators().tau_max)
    with pytest.raises(InvalidParameterError, match="bounds.w_max"):
        optimal.Bounds(w_max=0.0)


def test_failed_solve_is_a_typed_error_not_a_number() -> None:
    with pytest.raises(OptimalControlError) as exc:
        optimal.parking(Start(), n_intervals=8, max_iter=1)
    assert exc.value.status  # the solver's status is carried


def test_guesses_go_both_ways_to_each_heading_goal() -> None:
    """Stage 1 starts from a forward and a reverse pure-rolling path to each final heading
    the settle box accepts (0 and 2 pi sign(phi0)); the old single guess from start 0 of
    ``start_set(20)`` ended at -2 pi + 0.06 rad against a terminal box at 0."""
    assert optimal.heading_goals(0.0) == (0.0,)
    assert optimal.heading_goals(-0.5) == (0.0, -2 * math.pi)
    assert optimal.heading_goals(3.0) == (0.0, 2 * math.pi)
    rb = RobotParams()
    s = optimal.start_set(20)[0]  # phi0 = -2.55
    g = optimal._kinematic_guesses(s.state(), 32, rb, rb.r * 60.0, None)
    assert set(g) == {(d, h) for d in ("forward", "reverse") for h in (0.0, -2 * math.pi)}
    for (direction, goal), (x, a, t) in g.items():
        assert x.shape == (8, 33) and a.shape == (2, 32) and t > 0
        assert np.allclose(x[:, 0], [*s.state(), 0.0, 0.0])
        assert np.allclose(x[3:, -1], 0.0)  # ends at rest
        # ends at its own heading goal (to 0.13 rad: midpoint-sampled segments)
        assert abs(x[2, -1] - goal) < 0.2
        assert math.hypot(x[0, -1], x[1, -1]) < 0.05
        drive = (x[4] + x[5]) / 2  # the wheel-centre mean speed
        assert (drive.min() < -1.0) if direction == "reverse" else (drive.max() > 1.0)
        assert (drive.max() <= 1e-12) if direction == "reverse" else (drive.min() >= -1e-12)


def test_start_set_is_seeded_and_off_the_goal() -> None:
    a, b = optimal.start_set(20, seed=3), optimal.start_set(20, seed=3)
    assert a == b and len(a) == 20
    assert all(math.hypot(s.x0, s.y0) >= 0.2 for s in a)


@pytest.mark.parametrize("speed", [1.0, 2.0])
def test_steady_turn_is_an_equilibrium_within_the_bounds(speed: float) -> None:
    tyre, robot = TyreParams(), RobotParams()
    r = optimal.steady_turn(speed, tyre, robot)
    z = [r["state"][k] for k in ("eta_dot", "v1", "v2", "th1_dot", "th2_dot")]
    p = vector(gen.describe("model_full_rhs").input("p").labels,
               extra=full_plant_params(robot, tyre))
    xd = np.asarray(gen.load("model_full_rhs")([0, 0, 0, *z], r["torques_N_m"], p)).ravel()
    assert np.max(np.abs(xd[3:])) < 1e-6  # steady in the body frame
    assert math.hypot(xd[0], xd[1]) == pytest.approx(speed, rel=1e-6)
    assert r["radius_m"] == pytest.approx(speed / xd[2], rel=1e-6)
    assert max(abs(t) for t in r["torques_N_m"]) <= r["bounds"]["tau_max"] + 1e-6
    # the F3-only limit m v^2 / F3_peak is not the optimum: the drive forces add to the
    # centripetal force when the body slides (measured: 0.69 x the limit at 1 m/s)
    limit = robot.m * speed**2 / tyre_peaks(tyre, robot).f3_peak_N
    assert r["tyre_limit_radius_m"] == pytest.approx(limit)
    assert 0.3 < r["radius_over_tyre_limit"] < 1.0


@pytest.fixture(scope="module")
def sec41() -> optimal.OcpResult:
    return optimal.parking(Start())


@pytest.mark.slow
def test_parking_from_the_sec41_start_is_a_lower_bound(sec41: optimal.OcpResult) -> None:
    from slipwmr.regulation import simulate_regulation

    r = sec41
    assert r.status in optimal.SUCCESS
    assert math.hypot(r.x[-1, 0], r.x[-1, 1]) <= optimal.SETTLE_POS_M + 1e-6
    assert abs(r.x[-1, 2] - r.extra["heading_goal_rad"]) <= optimal.SETTLE_PHI_RAD + 1e-6
    assert r.extra["heading_goal_rad"] in optimal.heading_goals(Start().phi0)
    assert np.max(np.abs(r.x[-1, 3:])) < 1e-6  # at rest
    assert np.max(np.abs(r.x[:, 6:])) <= r.bounds.w_max + 1e-6
    assert r.extra["eps_v_solved"] >= r.extra["eps_v_plant"]
    assert r.extra["plant_eps_v_reached"] is (r.extra["eps_v_solved"] == r.extra["eps_v_plant"])
    for law in ("corrected", "baseline"):
        m = simulate_regulation(law, Start()).metrics
        assert m["max_wheel_speed_rad_s"] <= r.bounds.w_max  # the same bound binds both
        assert r.t_opt_s <= m["settle_time_s"]


@pytest.mark.slow
def test_parking_discretisation_is_accurate(sec41: optimal.OcpResult) -> None:
    """The replay defect of the first version (4.7 cm / 0.34 rad) is gone with the torque
    bound: each interval replayed by CVODES lands within 1 mm / 1 mrad of the next node
    (measured 0.07 mm / 0.48 mrad at the eps_v = 0.03 the result is solved at; the rungs
    below it, down to 0.001, reach 1.3 cm / 0.017 rad and are not the result), and the
    whole input sequence applied open loop from the start within 1 cm / 0.01 rad of the
    optimum's end (the robot's view of it)."""
    d = sec41.extra["replay_defect_per_state"]
    assert max(d["x0"], d["y0"]) < 1e-3 and d["phi"] < 1e-3
    ol = sec41.extra["open_loop_replay"]
    assert ol["defect_position_m"] <= 0.01 and ol["defect_heading_rad"] <= 0.01


@pytest.mark.slow
def test_parking_keeps_the_torque_and_wheel_speed_bounds(sec41: optimal.OcpResult) -> None:
    r = sec41
    assert r.labels_x[6:] == ("th1_dot", "th2_dot")  # the wheel speeds are states
    assert np.max(np.abs(r.x[:, 6:])) <= r.bounds.w_max + 1e-6
    assert r.extra["peak_node_torque_N_m"] <= r.bounds.tau_max + 1e-6
    assert np.all(r.x[0, 6:] == 0) or np.max(np.abs(r.x[0, 6:])) < 1e-9  # starts at rest
    # the torque bound binds: the optimum is not the wheel-slamming one of the first version
    assert r.extra["peak_node_torque_N_m"] > 0.9 * r.bounds.tau_max
    assert r.t_opt_s > 0.5


@pytest.mark.slow
def test_a_start_that_used_to_fail_solves_and_records_its_stages() -> None:
    """Start 7 of ``start_set(20)`` ended Maximum_Iterations_Exceeded (3,000 iterations of
    stage 1) before the variables were scaled; now it solves (measured 9-25 s)."""
    from slipwmr.regulation import simulate_regulation

    s = optimal.start_set(20)[7]
    r = optimal.parking(s)
    assert r.status in optimal.SUCCESS
    att = r.extra["stage1_attempts"]
    assert len(att) == 4 and all(a["status"] and a["wall_s"] is not None for a in att)
    goal = r.extra["heading_goal_rad"]
    assert goal in optimal.heading_goals(s.phi0)
    assert abs(r.x[-1, 2] - goal) <= optimal.SETTLE_PHI_RAD + 1e-6
    assert math.hypot(r.x[-1, 0], r.x[-1, 1]) <= optimal.SETTLE_POS_M + 1e-6
    # the result is the solved rung of smallest eps_v whose replay is within tolerance
    tol = r.extra["replay_tolerance"]
    rungs = [c for c in r.extra["continuation"] if "replay_pose_defect_m" in c]
    chosen = [c for c in rungs if c["eps_v"] == r.extra["eps_v_solved"]][-1]
    assert chosen["t_opt_s"] == pytest.approx(r.t_opt_s)
    within = (chosen["replay_pose_defect_m"] <= tol["position_m"]
              and chosen["replay_heading_defect_rad"] <= tol["heading_rad"])
    assert within is r.extra["replay_within_tolerance"]
    for c in rungs:
        if c["eps_v"] < r.extra["eps_v_solved"]:  # rejected: out of tolerance
            assert (c["replay_pose_defect_m"] > tol["position_m"]
                    or c["replay_heading_defect_rad"] > tol["heading_rad"])
    for law in ("corrected", "baseline"):  # measured 94.5 s and 22.4 s
        m = simulate_regulation(law, s).metrics
        assert m["max_wheel_speed_rad_s"] <= r.bounds.w_max
        assert r.t_opt_s <= m["settle_time_s"]


def test_cli_refuses_bad_input_and_writes_nothing(tmp_path: Any) -> None:
    from slipwmr.cli import main

    out = tmp_path / "o"
    assert main(["optimal", "--intervals", "2", "--out", str(out)]) == 2
    assert not out.exists()
    assert main(["optimal", "--w-max", "-1", "--out", str(out)]) == 2
    assert not out.exists()
    assert main(["optimal", "--tau-max", "0", "--out", str(out)]) == 2
    assert not out.exists()
