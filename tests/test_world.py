"""The robot's world (issue 13): blocks, sampling, sensors, parameters, bars."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from slipwmr import regulation as R
from slipwmr import turning as T
from slipwmr import world as W
from slipwmr.errors import InvalidParameterError
from slipwmr.params import RobotParams
from slipwmr.world import scenarios as sc
from slipwmr.world.params import (
    Actuators,
    Control,
    ControllerModel,
    Sensors,
    World,
    world_from_dict,
)

SHORT = W.RobotRegulation(t_final=2.0, record_every=10)


# --- parameters ---------------------------------------------------------------------------


@pytest.mark.parametrize(("section", "key", "value", "rule"), [
    ("control", "rate_hz", -1.0, "must be > 0"),
    ("control", "delay_samples", 2, "0 or 1"),
    ("control", "mode", "magic", "must be one of"),
    ("actuators", "tau_max", 0.0, "must be > 0"),
    ("actuators", "w_max", -3.0, "must be > 0"),
    ("actuators", "servo_rate_hz", 0.0, "must be > 0"),
    ("sensors", "gyro_noise", -1e-3, "standard deviation"),
    ("sensors", "mocap_pos_noise", -1.0, "standard deviation"),
    ("sensors", "velocity_noise", -1.0, "standard deviation"),
    ("sensors", "encoder_cpr", 10.5, "positive integer"),
    ("controller_model", "beta", 3.0, "must be < 0"),
    ("controller_model", "m", -17.0, "must be > 0"),
])
def test_bad_settings_name_the_rule(section: str, key: str, value: object, rule: str) -> None:
    with pytest.raises(InvalidParameterError, match=rule) as exc:
        world_from_dict({section: {key: value}})
    assert f"{section}.{key}" in str(exc.value)


def test_unknown_key_is_refused() -> None:
    with pytest.raises(InvalidParameterError, match="unknown key"):
        world_from_dict({"sensors": {"gyro_nosie": 1.0}})


def test_unstable_servo_gain_is_refused_by_the_derived_rule() -> None:
    """kp so large that the bare wheel's sampled loop is unstable (Jury margins < 0)."""
    robot = RobotParams()
    Actuators().check_stable(robot)  # defaults are stable
    with pytest.raises(InvalidParameterError, match="unstable for the bare wheel"):
        Actuators(kp=10.0).check_stable(robot)
    # small kp with a large ki: unstable too (the integral overtakes the damping)
    with pytest.raises(InvalidParameterError, match="Jury"):
        Actuators(kp=0.3, ki=200.0).check_stable(robot)


def test_rates_must_divide_the_servo_rate() -> None:
    with pytest.raises(InvalidParameterError, match="control.rate_hz"):
        World(control=Control(rate_hz=300.0)).check(RobotParams(), 100.0)
    with pytest.raises(InvalidParameterError, match="sensors.mocap_rate_hz"):
        World(sensors=Sensors(mocap_rate_hz=70.0)).check(RobotParams(), 100.0)
    assert World().check(RobotParams(), 100.0) == (10, 10)


def test_controller_model_defaults_to_the_plant_with_tyre_slopes() -> None:
    tyre = T.TyreParams(eps_v=0.05)
    robot = RobotParams()
    pf = tyre.p_full(robot)
    m = sc.controller_model(World(), robot, pf, tyre.eps_v)
    assert m["alpha"] == pytest.approx(pf["K1x"] * pf["K2x"] * pf["K3x"])
    assert m["beta"] == pytest.approx(-pf["K1y"] * pf["K2y"] * pf["K3y"] / 2)
    assert m["m"] == robot.m and m["eps_v"] == 0.05
    w = World(controller_model=ControllerModel(m=20.0, alpha=100.0))
    m2 = sc.controller_model(w, robot, pf, tyre.eps_v)
    assert m2["m"] == 20.0 and m2["alpha"] == 100.0 and m2["I"] == robot.I


# --- the ideal world is today's --------------------------------------------------------------


def test_ideal_world_is_todays_regulation_bit_for_bit() -> None:
    setup = R.Setup(sim=R.RegulationSim(t_final=5.0))
    a = R.simulate_regulation("corrected", setup=setup)
    b = W.simulate_regulation("corrected", setup=setup, world="ideal")
    assert np.array_equal(a.result.x, b.result.x) and np.array_equal(a.result.sig, b.result.sig)
    assert b.metrics["world"] == "ideal"


def test_ideal_world_is_todays_turning_bit_for_bit() -> None:
    sim = T.TurningSim(t_final=0.5)
    a = T.simulate_turn(0.3, 2.0, sim=sim)
    b = W.simulate_turn(0.3, 2.0, world="ideal", sim=sim)
    assert np.array_equal(a.result.x, b.result.x) and np.array_equal(a.result.xc, b.result.xc)


def test_unknown_world_is_refused() -> None:
    with pytest.raises(InvalidParameterError, match="world"):
        W.simulate_regulation(world="mars")


# --- the robot world -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def short_run() -> R.RegulationRun:
    return W.simulate_regulation("corrected", robot_cfg=SHORT)


def test_robot_run_is_seeded_and_reproducible(short_run: R.RegulationRun) -> None:
    again = W.simulate_regulation("corrected", robot_cfg=SHORT)
    assert np.array_equal(short_run.result.x, again.result.x)
    other = replace(SHORT, world=World(sensors=Sensors(seed=1)))
    diff = W.simulate_regulation("corrected", robot_cfg=other)
    assert not np.array_equal(short_run.result.sig, diff.result.sig)


def test_robot_metrics_say_where_everything_came_from(short_run: R.RegulationRun) -> None:
    m = short_run.metrics
    assert m["world"] == "robot" and m["control_rate_hz"] == 100.0
    assert set(m["settings"]) == {"control", "actuators", "sensors", "controller_model"}
    assert "motion capture" in m["sources"]["x0, y0, phi"]
    assert "TRUE" in m["sources"]["v1, v2"]
    assert "slow manifold" in m["sources"]["eta_dot"]
    assert "integration_error_estimate" in m


def test_sampled_law_is_held_and_delayed(short_run: R.RegulationRun) -> None:
    """The force command changes only every 10 ticks (100 Hz) and starts one sample late."""
    res = short_run.result
    f = res["F_ref1"]  # the command applied in the row's tick, one row per sample
    assert f[0] == 0.0 and f[1] != 0.0  # delay: the first sample's command is applied at 2nd
    fast = W.simulate_regulation("corrected", robot_cfg=replace(SHORT, t_final=0.1,
                                                                record_every=1))
    g = fast.result["F_ref1"]
    changes = np.nonzero(np.diff(g))[0] + 1
    assert changes.size > 0 and np.all(changes % 10 == 0)


def test_mocap_is_held_between_frames() -> None:
    run_ = W.simulate_regulation("corrected", robot_cfg=replace(SHORT, t_final=0.05,
                                                                record_every=1))
    x = run_.result["x0_m"]
    changes = np.nonzero(np.diff(x))[0] + 1
    assert changes.size >= 4 and np.all(changes % 10 == 0)
    assert np.max(np.abs(x - run_.result["x0"])) < 5 * 5e-4 + 1e-3


def test_encoder_speed_is_quantised() -> None:
    run_ = W.simulate_regulation("corrected", robot_cfg=replace(SHORT, t_final=0.5))
    step = 2 * math.pi / 2**20 / 1e-3
    w = run_.result["w_hat1"]
    assert np.allclose(w / step, np.round(w / step), atol=1e-6)


def test_swapping_a_block_changes_only_that_block() -> None:
    """A noise-free sensors block in place of the default: mocap equals the truth."""
    cfg = W.RobotRegulation(t_final=0.5, record_every=10).resolved()
    start = R.Start()
    x0 = np.array([*start.state(), 0, 0, 0, 0])
    quiet = World(sensors=Sensors(mocap_pos_noise=0.0, mocap_heading_noise=0.0,
                                  mocap_rate_hz=1000.0))
    block = sc.robot_sensors(quiet, cfg.tyre.p_full(cfg.robot), 1, x0)
    run_ = W.simulate_regulation("corrected", robot_cfg=replace(cfg), swap={"sensors": block})
    res = run_.result
    assert np.array_equal(res["x0_m"], res["x0"]) and np.array_equal(res["phi_m"], res["phi"])


def test_servo_drive_saturates_the_torque() -> None:
    w = World(actuators=Actuators(drive="servo", tau_max=1e-3, motor_lag_s=0.0,
                                  torque_noise=0.0))
    run_ = W.simulate_regulation("corrected", robot_cfg=replace(SHORT, world=w))
    tau = run_.result.u
    assert np.max(np.abs(tau)) <= 1e-3 + 1e-15
    assert np.max(np.abs(tau)) == pytest.approx(1e-3)


def test_a_negative_torque_noise_is_refused_naming_it() -> None:
    with pytest.raises(InvalidParameterError, match="actuators.torque_noise"):
        Actuators(torque_noise=-0.01)


def test_the_plant_receives_the_motor_torque_plus_its_disturbance() -> None:
    """``actuators.torque_noise``: the plant's torque is the reported (saturated, lagged)
    torque plus white noise of that std from the seed's second stream; the sensors' noise
    of a seed is unchanged by it."""
    from slipwmr.world import scenarios as sc
    from slipwmr.world.loop import noise_rows

    for drive in (sc.torque_drive(World(actuators=Actuators(torque_noise=0.02))),
                  sc.wheel_speed_servo(World(actuators=Actuators(torque_noise=0.02)))):
        xa = np.zeros(drive.state0.size)
        u, xa_next = drive.fn([0.3, -0.2], np.zeros(len(sc.Y_LABELS)), xa, [1.0, -2.0],
                              drive.params)
        reported = np.asarray(xa_next).ravel()[-2:]
        np.testing.assert_allclose(np.asarray(u).ravel() - reported, [0.02, -0.04], atol=1e-15)
    a, b = noise_rows(3, 50, 11), noise_rows(3, 50, 11, 2)
    assert np.array_equal(a, b[:, :11]) and b.shape == (51, 13)
    res = {sd: W.simulate_regulation("corrected", robot_cfg=replace(
        SHORT, world=World(actuators=Actuators(torque_noise=sd)))).result for sd in (0.0, 0.02)}
    r = res[0.02]
    assert 0 < abs(float(r.x[-1, 0] - res[0.0].x[-1, 0]))  # the plant felt it


def test_step_halving_estimate_is_reported_and_small() -> None:
    run_ = W.simulate_regulation("corrected", robot_cfg=replace(SHORT, t_final=5.0),
                                 error_estimate=True)
    est = run_.metrics["integration_error_estimate"]
    assert est["final_position_diff_m"] < 1e-3 and est["final_heading_diff_rad"] < 1e-3
    assert set(est["final_state_abs_diff"]) >= {"x0", "y0", "phi"}


# --- bars (long) -------------------------------------------------------------------------------


@pytest.mark.slow
def test_sec41_start_reaches_the_goal_in_the_robot_world() -> None:
    m = W.simulate_regulation("corrected", error_estimate=True).metrics
    assert not m["diverged"]
    assert m["final_position_error_m"] <= 0.02 and m["final_heading_error_rad"] <= 0.02
    est = m["integration_error_estimate"]
    assert est["final_position_diff_m"] < 1e-3 and est["final_heading_diff_rad"] < 1e-3


@pytest.mark.slow
def test_sec41_start_with_the_plant_20_percent_heavier() -> None:
    plant = RobotParams(m=17.0 * 1.2, I=0.537 * 1.2)
    cfg = W.RobotRegulation(robot=plant, world=World(
        controller_model=ControllerModel(m=17.0, I=0.537)))
    m = W.simulate_regulation("corrected", robot_cfg=cfg).metrics
    assert m["controller_model_used"]["m"] == 17.0
    assert m["final_position_error_m"] <= 0.02 and m["final_heading_error_rad"] <= 0.02


# --- CLI ------------------------------------------------------------------------------------------


def test_cli_robot_regulate_writes_the_world_fields(tmp_path: Path) -> None:
    import argparse
    import json

    from slipwmr.world import cli

    toml = tmp_path / "p.toml"
    toml.write_text("[control]\nrate_hz = 50.0\n[sensors]\nseed = 3\n[sim]\nt_final = 1.0\n")
    args = argparse.Namespace(params=toml, t_final=None, law="corrected", x0=-2.0, y0=-1.0,
                              phi0=math.pi / 2, out=tmp_path / "out", estimator="truth")
    assert cli.regulate(args) == 0
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert m["world"] == "robot" and m["control_rate_hz"] == 50.0
    assert m["settings"]["sensors"]["seed"] == 3
    assert m["integration_error_estimate"]["final_position_diff_m"] < 1e-3
    assert (tmp_path / "out" / "trajectory.csv").exists()
    assert m["estimator"] == {"kind": "truth"}


def test_cli_estimator_truth_and_the_estimator_section(tmp_path: Path, capsys: Any) -> None:
    import json

    from slipwmr.cli import main

    toml = tmp_path / "p.toml"
    toml.write_text("[estimator]\nq_mu = 2e-4\n")
    out = tmp_path / "truth"
    assert main(["turn", "--world", "robot", "--estimator", "truth", "--params", str(toml),
                 "--t-final", "0.3", "--out", str(out), "--no-plots"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["estimator"] == {"kind": "truth"}
    assert not any("EKF" in v for v in m["sources"].values())
    out = tmp_path / "ekf"
    assert main(["turn", "--world", "robot", "--params", str(toml), "--t-final", "0.3",
                 "--out", str(out), "--no-plots"]) == 0
    m = json.loads((out / "metrics.json").read_text())  # the robot world's default: the EKF
    assert m["estimator"]["kind"] == "ekf" and m["estimator"]["tuning"]["q_mu"] == 2e-4
    assert any("EKF" in v for v in m["sources"].values())
    assert "turn --world robot --estimator ekf" in capsys.readouterr().out


@pytest.mark.parametrize(("section", "word"), [
    ("q_mu = -1e-3", "estimator.q_mu"), ("torque_noise = -1.0", "estimator.torque_noise"),
    ("p0_vel = 0.0", "estimator.p0_vel"), ("r_gyro = 0.0", "estimator.r_gyro"),
    ("p0_cov = [[1.0, 2.0], [2.0, 1.0]]", "estimator.p0_cov"), ("q_typo = 1.0", "unknown keys")])
def test_cli_bad_estimator_tuning_exits_2_naming_it(tmp_path: Path, capsys: Any, section: str,
                                                     word: str) -> None:
    from slipwmr.cli import main

    toml = tmp_path / "p.toml"
    toml.write_text(f"[estimator]\n{section}\n")
    out = tmp_path / "out"
    assert main(["regulate", "--world", "robot", "--params", str(toml), "--out", str(out),
                 "--t-final", "0.1"]) == 2
    assert word in capsys.readouterr().err
    assert not out.exists()
    # load_config checks the section for every command (the ideal world's too)
    if "r_gyro" not in section:  # a derived variance is checked where the sensors are known
        assert main(["turn", "--params", str(toml), "--out", str(out)]) == 2


def test_cli_estimator_flags_are_refused_in_the_ideal_world(tmp_path: Path,
                                                            capsys: Any) -> None:
    from slipwmr.cli import main

    out = tmp_path / "out"
    assert main(["regulate", "--estimator", "ekf", "--out", str(out)]) == 2
    assert "--world robot" in capsys.readouterr().err
    assert main(["turn", "--world", "robot", "--estimator", "truth", "--mc", "3",
                 "--out", str(out)]) == 2
    assert "--estimator ekf" in capsys.readouterr().err
    assert not out.exists()


def test_cli_turn_mc_adds_the_consistency_figures(tmp_path: Path) -> None:
    import json

    from slipwmr.cli import main

    out = tmp_path / "out"
    assert main(["turn", "--world", "robot", "--t-final", "0.6", "--mc", "2", "--out",
                 str(out), "--no-plots", "--no-references"]) == 0
    mc = json.loads((out / "metrics.json").read_text())["estimator"]["monte_carlo"]
    c = mc["consistency"]
    assert c["runs"] == 2 and c["state_dim"] == 12 and len(c["nees_band_time_avg"]) == 2
    assert set(c["nis"]) == {"encoder", "gyro", "pose"}
    for k in ("v1", "v2", "eta_dot", "sr1", "sr2", "sa", "F3", "mu_e"):
        assert math.isfinite(mc["rms"][k]), k
    assert set(mc["per_state_nees"]) >= {"mu_e", "v1", "th1"}


def test_cli_bad_toml_writes_nothing(tmp_path: Path) -> None:
    import argparse

    from slipwmr.world import cli

    toml = tmp_path / "p.toml"
    toml.write_text("[actuators]\ntau_max = 0.0\n")
    args = argparse.Namespace(params=toml, t_final=1.0, law="corrected", x0=-2.0, y0=-1.0,
                              phi0=1.0, out=tmp_path / "out")
    with pytest.raises(InvalidParameterError, match="actuators.tau_max"):
        cli.regulate(args)
    assert not (tmp_path / "out").exists()
    toml.write_text("[sensors]\ngyro_noise = -1.0\n")
    with pytest.raises(InvalidParameterError, match="sensors.gyro_noise"):
        cli.regulate(args)
    toml.write_text("[control]\nrate_hz = 0.0\n[warp]\nx = 1\n")
    with pytest.raises(InvalidParameterError, match="unknown section"):
        cli.regulate(args)


@pytest.mark.slow
def test_turning_in_the_robot_world_meets_its_bars() -> None:
    m = W.simulate_turn(0.5, 2.0, error_estimate=True).metrics
    assert all(m["bars_robot"].values()), m["bars_robot"]
    assert m["integration_error_estimate"]["radius_rel_diff"] < 5e-3


def test_small_heading_starts_with_the_premanoeuvre() -> None:
    cfg = W.RobotRegulation(t_final=3.0, record_every=10)
    res = W.simulate_regulation("corrected", R.Start(1.0, 1.0, 0.1), robot_cfg=cfg).result
    assert res["premanoeuvre"][0] == 1.0 and res["pre_target"][0] == pytest.approx(math.pi / 2)
    assert res["phi"][-1] > 0.2  # turning towards +pi/2
    big = W.simulate_regulation("corrected", robot_cfg=replace(cfg, t_final=0.5)).result
    assert big["premanoeuvre"][0] == 0.0


@pytest.mark.slow
def test_small_heading_grid_starts_reach_the_goal() -> None:
    """Four starts of the 100-start grid that failed before the pre-manoeuvre existed."""
    starts = [R.Start(1.1067446240034737, 1.9169131567582505, 0.24091764497789336),
              R.Start(-0.9370783882799438, 1.997931714346287, 0.01028842533874208),
              R.Start(0.8291588715036351, -1.1886958641622436, 0.12697625437383708),
              R.Start(-0.13463169097499206, -1.2943562344963837, 0.20822896221521692)]
    for s_ in starts:
        m = W.simulate_regulation("corrected", s_).metrics
        assert m["final_position_error_m"] <= 0.02 and m["final_heading_error_rad"] <= 0.02, s_


def test_a_new_horizon_compiles_nothing(tmp_path: Path) -> None:
    """The robot world runs on the engine's chunked runtime: a second t_final reuses the
    libraries of the first (issue 11.12 for the robot world), with the same rows. In a
    fresh process with an empty cache, so nothing compiled earlier hides a compile."""
    import json
    import os
    import subprocess
    import sys

    code = (
        "import json, sys, numpy as np\n"
        "from pathlib import Path\n"
        "from slipwmr import world as W\n"
        "from slipwmr.world.run import RobotRegulation\n"
        "cache = Path(sys.argv[1])\n"
        "libs = lambda: sorted(p.name for p in cache.rglob('*.so'))\n"
        "a = W.simulate_regulation(robot_cfg=RobotRegulation(t_final=2.0), world='robot')\n"
        "first = libs()\n"
        "b = W.simulate_regulation(robot_cfg=RobotRegulation(t_final=3.0), world='robot')\n"
        "n = len(a.result.t)\n"
        "print(json.dumps({'first': first, 'second': libs(), 't_end': float(b.result.t[-1]),"
        " 'same': bool(np.array_equal(b.result.x[:n], a.result.x))}))\n"
    )
    cache = tmp_path / "cache"
    env = {**os.environ, "SLIPWMR_CACHE": str(cache),
           "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.run([sys.executable, "-c", code, str(cache)], env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert got["first"] and got["second"] == got["first"]
    assert got["same"] and got["t_end"] == pytest.approx(3.0)


def test_robot_turn_refuses_ideal_world_options() -> None:
    """``sim=`` belongs to the ideal world (the robot world takes it in ``robot_cfg``): a
    keyword the robot world would ignore is refused, not dropped."""
    with pytest.raises(InvalidParameterError, match="options of the ideal world"):
        W.simulate_turn(0.3, 2.0, world="robot", sim=T.TurningSim(t_final=0.1))
    with pytest.raises(InvalidParameterError, match="gains_pr"):
        from slipwmr.world import scenarios as sc

        sc.turning_controller("esc", {}, np.zeros(9), 1, 0, 1e-3, np.zeros(3), 0,
                              np.array([2.0, 1.0, 1.0]))


def test_robot_turn_at_low_friction_needs_the_alpha_floor() -> None:
    """At mu = 0.1 the rule's alpha (0.1 mu m g = 1.7 N) let the sampled ESC law stall at
    23 x the tyre limit, |F3| 4 % of the peak (the comparison found it); with the robot
    world's 5 N floor it meets the ESC bars (1.07 x, 0.93 x)."""
    cfg = W.RobotTurning()
    assert cfg.turning_gains(T.TyreParams(mu=0.1), cfg.robot).alpha == cfg.alpha_min_N
    m = W.simulate_turn(0.1, 2.0, robot_cfg=cfg).metrics
    assert m["radius_over_limit"] <= 1.07 and m["f3_steady_over_peak"] >= 0.93
    stalled = W.simulate_turn(0.1, 2.0, robot_cfg=replace(cfg, alpha_min_N=0.0)).metrics
    assert stalled["radius_over_limit"] > 5.0  # the defect the floor mends


def test_turning_bars_of_a_run_without_a_steady_state_fail_instead_of_raising() -> None:
    """A diverged turn has no steady radius (None): its bars are False, not a TypeError."""
    m = {"radius_over_limit": None, "f3_steady_over_peak": None, "speed_rms_error_m_s": None,
         "speed_m_s": 2.0}
    from slipwmr.world.run import turning_bars

    assert turning_bars(m) == {"radius": False, "f3": False, "speed": False}
    good = {"radius_over_limit": 1.01, "f3_steady_over_peak": 0.99,
            "speed_rms_error_m_s": 0.001, "speed_m_s": 2.0}
    assert turning_bars(good) == {"radius": True, "f3": True, "speed": True}
