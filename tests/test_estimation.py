"""The EKF in the robot world's loop (slipwmr/estimation.py): lean closed-loop checks."""

from __future__ import annotations

import numpy as np
import pytest

from slipwmr import estimation as E
from slipwmr.errors import InvalidParameterError


@pytest.fixture(scope="module")
def turn() -> tuple[object, E.EkfTrace]:
    return E.simulate_turn(0.3, 2.0, seed=3)


def test_turning_on_the_estimate_identifies_mu_within_10_percent_at_2_s(turn) -> None:
    run, tr = turn
    k = int(np.searchsorted(tr.t, 2.0))
    assert abs(tr.xhat[k, E.I_MU] - 0.3) < 0.03  # prior mu0 = 0.5: the filter learnt it
    assert tr.P[k, E.I_MU, E.I_MU] < 0.02**2  # and says so: its sigma is informative
    assert any("EKF" in v for v in run.metrics["sources"].values())  # the law reads it
    est = run.metrics["estimator"]
    assert est["kind"] == "ekf" and est["rms"]["F3"] < 5.0 and est["mu_final_std"] < 0.02
    import json

    json.dumps(est)  # metrics.json gains it whole


def test_the_filter_state_lives_in_xd_and_stays_consistent(turn) -> None:
    run, tr = turn
    names = run.result.names["xc"]
    assert "ekf_P_9_9" in names and "ekf_mu_e" in names
    assert np.all(np.isfinite(tr.nees))
    assert np.all(np.linalg.eigvalsh(tr.P) > 0)
    c = E.consistency([tr], t_from=0.05)
    assert 2.0 < c["nees_time_avg"] < 30.0  # one run; the 50-run figure is in the report
    assert 1.5 < c["nis"]["encoder"]["time_avg"] < 2.5
    rms = E.rms_errors([tr])
    assert rms["v1"] < 0.01 and rms["eta_dot"] < 0.01


def test_observability_needs_the_pose_for_the_pose(turn) -> None:
    _, tr = turn
    without = E.observability(tr, ("encoder", "gyro"), 1.0, rows=5, n_sub=10)
    with_pose = E.observability(tr, ("encoder", "gyro", "pose"), 1.0, rows=5, n_sub=10)
    assert without["rank"] == E.NX - 3 and with_pose["rank"] == E.NX  # x0, y0, phi: pose only
    assert without["posterior_over_prior_std"]["x0"] > 0.99
    assert with_pose["posterior_over_prior_std"]["x0"] < 0.5
    assert with_pose["posterior_over_prior_std"]["mu_e"] < 0.1  # tyres excited: mu seen


def test_innovation_beyond_its_bound_stops_with_the_time() -> None:
    with pytest.raises(E.EstimatorDivergedError) as info:
        E.simulate_turn(0.3, 2.0, seed=3, tuning=E.EstimatorTuning(nis_bound=1e-3))
    assert info.value.t >= 0.0 and "at t =" in str(info.value)


def test_bad_estimator_name_is_refused() -> None:
    with pytest.raises(InvalidParameterError, match="estimator"):
        E.simulate_turn(0.3, 2.0, estimator="ukf")


@pytest.mark.slow
def test_regulation_on_the_estimate_parks_from_the_sec41_start_and_grid_starts() -> None:
    from slipwmr.world.run import grid_starts_robot

    run, tr = E.simulate_regulation("corrected")
    m = run.metrics
    assert m["final_position_error_m"] <= 0.03 and m["final_heading_error_rad"] <= 0.03
    assert any("EKF" in v for v in m["sources"].values())
    ok = 0
    for st in grid_starts_robot()[:10]:  # the first 10 of the 100 (all 100: README)
        # no EstimatorDivergedError any more (start 4 stopped with one before the
        # end-of-tick linearisation): a divergence fails the test
        m = E.simulate_regulation("corrected", st)[0].metrics
        ok += m["final_position_error_m"] <= 0.03 and m["final_heading_error_rad"] <= 0.03
    assert ok == 10  # measured 10 of 10 (bar: >= 90 % of the grid)


def _regulation_filter_setup(tn: E.EstimatorTuning) -> tuple[object, dict, object]:
    from dataclasses import replace

    from slipwmr.world import run as W

    cfg = W.RobotRegulation().resolved()
    return cfg.world, replace(cfg.tyre, mu=tn.mu0).p_full(cfg.robot), cfg


def test_a_torque_step_from_rest_carries_the_friction_uncertainty_into_the_slip() -> None:
    """The tick's transition is linearised at the END of the tick: at its start (rest)
    the slip and so dF/dmu are 0, and mu's uncertainty would not reach the slip it causes
    (measured: regulation ANEES 162 -> 7.9 over 10 runs, README)."""
    from slipwmr import generated as gen

    tn = E.EstimatorTuning()
    w, p_model, _ = _regulation_filter_setup(tn)
    p, q = E.p_ekf(p_model, tn.mu0, w.sensors), tn.q(w.sensors, 1e-3)
    s_tau = tn.s_tau(w.actuators)
    x = np.array([0.0] * 10 + [tn.mu0, 0.0])
    P0 = E.settled_prior(tn, w.sensors, x, p, 1e-3, s_tau)
    tau = np.array([-0.5, -0.5])
    _, Pp = E.predict_tick(x, P0, tau, q, s_tau, p, 1e-3, 56)
    P = np.asarray(Pp).reshape(E.NX, E.NX, order="F")
    corr = P[6, E.I_MU] / np.sqrt(P[6, 6] * P[E.I_MU, E.I_MU])
    assert abs(corr) > 0.1  # measured 0.18
    start = np.asarray(gen.load("estimation_predict_zoh")(x, P0, tau, q, s_tau, p, 1e-3))
    assert start.reshape(E.NX, E.NX, order="F")[6, E.I_MU] == 0.0  # the old linearisation


def test_a_repeated_encoder_count_is_not_a_new_reading() -> None:
    """Parked, the count stands still and its quantisation error with it: using each tick's
    count as a new white reading shrinks the angle variance below one reading's (the filter
    then learnt a wrong, confident mu: 0.0003 +- 0.0014 for a plant at 0.3, README)."""
    from dataclasses import replace

    i_th = E.NX + 8 * E.NX + 8  # P[th1, th1] in the block's state
    i_nis = E.NX + E.NX * E.NX + 3  # the encoder NIS
    var = {}
    for rep in (0, 1):
        # a quiet motor (torque_noise 1e-6 N m): the angle variance is the encoders' alone
        tn = replace(E.EstimatorTuning(), encoder_repeats=rep, prior_sample=0,
                     torque_noise=1e-6)
        w, p_model, _ = _regulation_filter_setup(tn)
        blk = E.ekf_block(w, p_model, tn.mu0, 10, np.zeros(10), 56, tn)
        xe, out = blk.state0.copy(), []
        for _ in range(20):  # at rest: the encoder speed 0, the count unchanged
            xe = np.asarray(blk.fn(np.zeros(11), xe, [0.0, 0.0], blk.params)[1]).ravel()
            out.append(xe[i_th])
        var[rep] = np.array(out)
        assert np.isfinite(xe[i_nis]) and xe[i_nis] >= 0.0
    assert np.all(var[0] >= 0.99 * var[0][0])  # the first count is used, the repeats not
    assert var[1][-1] < 0.2 * var[1][0]  # each repeat counted as new: overconfident


def test_the_friction_sigma_points_reduce_to_the_ekf_when_mu_is_known() -> None:
    """``predict_tick(..., mu_sigma=1)``: as mu's variance goes to 0 the sigma points
    collapse onto the mean and the prediction is the linearised one."""
    from dataclasses import replace

    tn = E.EstimatorTuning()
    w, p_model, _ = _regulation_filter_setup(tn)
    p, q, s_tau = E.p_ekf(p_model, tn.mu0, w.sensors), tn.q(w.sensors, 1e-3), tn.s_tau()
    x = np.array([0.1, -0.2, 0.3, 0.001, 0.4, 0.35, 4.2, 3.7, 1.0, 2.0, 0.4, 0.0])
    P = np.asarray(replace(tn, mu0_std=1e-7).p0(w.sensors))
    tau = np.array([0.3, -0.2])
    xs, Ps = E.predict_tick(x, P, tau, q, s_tau, p, 1e-3, 56, mu_sigma=True)
    xl, Pl = E.predict_tick(x, P, tau, q, s_tau, p, 1e-3, 56, mu_sigma=False)
    np.testing.assert_allclose(np.asarray(xs).ravel(), np.asarray(xl).ravel(), atol=1e-12)
    Pl_, Ps_ = np.asarray(Pl).ravel(), np.asarray(Ps).ravel()
    assert np.max(np.abs(Ps_ - Pl_)) < 1e-6 * np.max(np.abs(Pl_))


def test_a_torque_step_from_rest_does_not_overshoot_mu_into_false_certainty() -> None:
    """The first torque steps from rest, 2^21-count encoders, seed 1 (measured): linearised
    at mu_hat, mu went 0.50 -> 0.145 -> 0.219 +- 0.010 in two ticks for a plant at 0.3 (8
    sigma off); with the friction direction by sigma points it is within 3 sigma."""
    from dataclasses import replace

    from slipwmr.world import run as W

    cfg = W.RobotRegulation(t_final=0.1)  # rows every 0.1 s
    cfg = replace(cfg, world=replace(cfg.world, sensors=replace(cfg.world.sensors,
                                                                encoder_cpr=2.0**21)))
    z = {}
    for sig in (1, 0):
        tn = replace(E.EstimatorTuning(), mu_sigma_points=sig)
        _, tr = E.simulate_regulation("corrected", seed=1, robot_cfg=cfg, tuning=tn)
        late = tr.t >= 0.05  # after the first torque step (t = 11 ms)
        z[sig] = np.abs(tr.xhat[late, E.I_MU] - 0.3) / np.sqrt(tr.P[late, E.I_MU, E.I_MU])
    assert np.max(z[1]) < 3.0  # measured 1.3
    assert np.max(z[0]) > 5.0  # the linearised prediction (why the sigma points): 6.1
