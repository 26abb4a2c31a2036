"""The EKF's derivation (derive/estimation.py) and its emitted step (generated/).

Each emitted piece is checked against an independent Python-side computation at seeded
random points: the process model against the full plant, the accelerometer model against
F's IMU, and the composed predict / Joseph updates against a numpy loop that chains the
RK4 Jacobian by hand from the process model's own Jacobian (1e-12).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from derive import estimation as DE
from derive import model
from derive import symbols as S
from slipwmr import estimation as E
from slipwmr import generated as gen
from slipwmr.errors import InvalidParameterError

ROOT = Path(__file__).resolve().parent.parent
RNG = np.random.default_rng(1515)


def _point(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A plausible EKF state, torques and parameters (Sec. 4.1 robot, MF tyre)."""
    x = np.array([*rng.uniform(-1, 1, 3), rng.uniform(-0.2, 0.2), *rng.uniform(0.5, 2.5, 2),
                  *rng.uniform(5, 25, 2), *rng.uniform(-30, 30, 2), rng.uniform(0.2, 0.9),
                  rng.uniform(-1e-2, 1e-2)])
    u = rng.uniform(-2, 2, 2)
    vals = {"m": 10.0, "I": 0.5, "I_w": 0.01, "b": 0.2, "d": 0.05, "r": 0.1,
            "K1x": 24.5, "K2x": 1.65, "K3x": 12.0, "K4x": -0.5, "K1y": 49.0, "K2y": 1.3,
            "K3y": 10.0, "K4y": -1.0, "eps_v": 0.05, "mu_n": 0.5, "mx": 0.05, "my": -0.02,
            "cpr": 4096.0}
    p = np.array([vals[s.name] for s in DE.P_EKF])
    return x, u, p


def test_process_model_is_the_full_plant_at_the_nominal_friction() -> None:
    f, full = gen.load("estimation_process"), gen.load("model_full_rhs")
    for _ in range(10):
        x, u, p = _point(RNG)
        x[E.I_MU] = p[len(S.P_FULL)]  # mu_e = mu_n: K1 unscaled
        got = np.asarray(f(x, u, p)).ravel()
        want = np.asarray(full(x[:8], u, p[:len(S.P_FULL)])).ravel()
        np.testing.assert_allclose(got[:8], want, rtol=1e-13, atol=1e-12)
        assert np.all(got[8:10] == x[6:8])  # the wheel angles integrate the spin rates
        assert np.all(got[10:] == 0.0)  # random walks: zero drift


def test_friction_state_scales_the_peak_factors_symbolically_and_numerically() -> None:
    rhs = DE.process_rhs()
    scaled = model.full_plant_rhs().xreplace({S.K1x: S.K1x * 2, S.K1y: S.K1y * 2})
    diff = (rhs[:8, 0] - scaled).xreplace({DE.mu_e: 2 * DE.mu_n})
    pt = {s: 0.3 + 0.1 * i for i, s in enumerate(sorted(diff.free_symbols, key=str))}
    assert max(abs(float(e.evalf(subs=pt))) for e in diff) < 1e-12
    f = gen.load("estimation_process")
    x, u, p = _point(RNG)
    x2 = x.copy()
    x2[E.I_MU] = 2 * x[E.I_MU]
    p2 = p.copy()
    i1x, i1y = (S.P_FULL.index(k) for k in (S.K1x, S.K1y))
    p2[i1x] *= 2
    p2[i1y] *= 2
    a, b = (np.asarray(f(xx, u, pp)).ravel() for xx, pp in ((x2, p), (x, p2)))
    np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-12)


def test_accelerometer_model_is_the_robot_imu_without_noise_and_bias() -> None:
    h, imu = gen.load("estimation_h_accel"), gen.load("robot_imu")
    for _ in range(8):
        x, u, p = _point(RNG)
        x[E.I_MU] = p[len(S.P_FULL)]
        pf = p[:len(S.P_FULL)]
        p_imu = [p[-3], p[-2], 0.0, 0.0, 0.0, 0.0, 0.0]
        want = np.asarray(imu(x[:8], u, pf, p_imu, np.zeros(3))).ravel()
        got = np.asarray(h(x, u, p)).ravel()
        np.testing.assert_allclose(got, want[1:3], rtol=1e-13, atol=1e-12)
        g = np.asarray(gen.load("estimation_h_gyro")(x, u, p)).ravel()
        assert abs(g[0] - ((x[4] - x[5]) / (2 * 0.2) + x[11])) < 1e-13


def test_encoder_model_is_the_floored_count_less_half_a_count() -> None:
    """The register floors the angle: the model is the cell's centre, within half a count."""
    h, enc = gen.load("estimation_h_encoder"), gen.load("robot_encoder")
    rng = np.random.default_rng(4)
    x, u, p = _point(rng)
    cpr = p[-1]
    step = 2 * math.pi / cpr
    res = []
    for th in rng.uniform(-30, 30, 400):
        x[8] = x[9] = th
        q = float(np.asarray(enc(th, 0.0, [cpr, 1e-3])[0]).ravel()[0])
        model = np.asarray(h(x, u, p)).ravel()
        assert model[0] == model[1]
        res.append(q - model[0])
    res = np.array(res)
    assert np.all(np.abs(res) <= step / 2 * (1 + 1e-6))
    assert abs(res.mean()) < 0.1 * step  # unbiased (a floor without the offset: -step/2)
    assert res.var() == pytest.approx(step**2 / 12, rel=0.2)  # the tuning's r_encoder


def _python_predict(x: np.ndarray, P: np.ndarray, u: np.ndarray, q: np.ndarray, p: np.ndarray,
                    dt: float, C: np.ndarray | None = None, s_tau: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RK4 and its state and input Jacobians chained by hand from the process model's
    Jacobian; the held torque disturbance (variance ``s_tau``, cross-covariance ``C``)."""
    f = gen.load("estimation_process")
    jac = f.jacobian()  # d xdot / d(x, u, p)

    def fa(z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        v = np.asarray(f(z, u, p)).ravel()
        J = jac(z, u, p, v)
        return v, np.asarray(J[0]), np.asarray(J[1])

    n = len(x)
    eye = np.eye(n)
    k1, A1, B1 = fa(x)
    k2, A2, B2 = fa(x + dt / 2 * k1)
    D2, E2 = A2 @ (eye + dt / 2 * A1), A2 @ (dt / 2 * B1) + B2
    k3, A3, B3 = fa(x + dt / 2 * k2)
    D3, E3 = A3 @ (eye + dt / 2 * D2), A3 @ (dt / 2 * E2) + B3
    k4, A4, B4 = fa(x + dt * k3)
    D4, E4 = A4 @ (eye + dt * D3), A4 @ (dt * E3) + B4
    xn = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    F = eye + dt / 6 * (A1 + 2 * D2 + 2 * D3 + D4)
    G = dt / 6 * (B1 + 2 * E2 + 2 * E3 + E4)
    C = np.zeros((n, 2)) if C is None else C
    S_ = np.diag(np.zeros(2) if s_tau is None else s_tau)
    Pn = F @ P @ F.T + F @ C @ G.T + G @ C.T @ F.T + G @ S_ @ G.T + np.diag(q) * dt
    return xn, (Pn + Pn.T) / 2, F @ C + G @ S_


def _random_spd(rng: np.random.Generator, n: int) -> np.ndarray:
    a = rng.normal(size=(n, n)) * 0.05
    return a @ a.T + np.diag(rng.uniform(1e-4, 1e-2, n))


def test_emitted_predict_matches_the_python_loop_to_1e_12() -> None:
    pred = gen.load("estimation_predict")
    rng = np.random.default_rng(7)
    for _ in range(5):
        x, u, p = _point(rng)
        P = _random_spd(rng, DE.NX)
        q = rng.uniform(0, 1e-2, DE.NX)
        C = rng.normal(size=(DE.NX, 2)) * 1e-3
        s_tau = rng.uniform(0, 1e-3, 2)
        xe, Pe, Ce = pred(x, P.ravel(order="F"), C.ravel(order="F"), u, q, s_tau, p, 1e-3)
        xw, Pw, Cw = _python_predict(x, P, u, q, p, 1e-3, C, s_tau)
        np.testing.assert_allclose(np.asarray(xe).ravel(), xw, rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.asarray(Pe).reshape(DE.NX, DE.NX, order="F"), Pw,
                                   rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.asarray(Ce).reshape(DE.NX, 2, order="F"), Cw,
                                   rtol=0, atol=1e-12)


def test_held_disturbance_over_several_steps_is_the_tick_maps_input_jacobian() -> None:
    """Two RK4 steps with the cross-covariance ``C`` give ``G2 S G2'`` with ``G2`` the input
    Jacobian of the two-step map (the disturbance is one constant over the tick), not the
    sum of two independent steps' ``G S G'``."""
    pred = gen.load("estimation_predict")
    st = gen.load("estimation_step_state")
    x, u, p = _point(np.random.default_rng(3))
    s_tau = np.array([1e-4, 4e-4])
    P0 = np.zeros(DE.NX * DE.NX)
    xa, Pa, Ca = pred(x, P0, np.zeros(2 * DE.NX), u, np.zeros(DE.NX), s_tau, p, 5e-4)
    _, Pb, _ = pred(xa, Pa, Ca, u, np.zeros(DE.NX), s_tau, p, 5e-4)
    import casadi as ca

    us = ca.SX.sym("u", 2)
    two = st(st(x, us, p, 5e-4), us, p, 5e-4)
    G2 = np.asarray(ca.Function("g", [us], [ca.jacobian(two, us)])(u))
    want = G2 @ np.diag(s_tau) @ G2.T
    got = np.asarray(Pb).reshape(DE.NX, DE.NX, order="F")
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-14)


@pytest.mark.parametrize("sensor", ["encoder", "gyro", "accel", "pose"])
def test_emitted_joseph_update_matches_the_python_loop(sensor: str) -> None:
    upd, h = gen.load(f"estimation_update_{sensor}"), gen.load(f"estimation_h_{sensor}")
    rng = np.random.default_rng(sum(map(ord, sensor)))
    jac = h.jacobian()
    for _ in range(5):
        x, u, p = _point(rng)
        P = _random_spd(rng, DE.NX)
        hx = np.asarray(h(x, u, p)).ravel()
        ny = hx.size
        r = rng.uniform(1e-4, 1e-2, ny)
        y = hx + rng.normal(size=ny) * np.sqrt(r)
        H = np.asarray(jac(x, u, p, hx)[0]).reshape(ny, DE.NX)
        Sm = H @ P @ H.T + np.diag(r)
        K = np.linalg.solve(Sm, H @ P).T
        e = y - hx
        A = np.eye(DE.NX) - K @ H
        Pw = A @ P @ A.T + K @ np.diag(r) @ K.T
        xu, Pu, inn, nis = upd(x, P.ravel(order="F"), y, r, u, p)
        Pu = np.asarray(Pu).reshape(DE.NX, DE.NX, order="F")
        np.testing.assert_allclose(np.asarray(xu).ravel(), x + K @ e, rtol=0, atol=1e-12)
        np.testing.assert_allclose(Pu, (Pw + Pw.T) / 2, rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.asarray(inn).ravel(), e, atol=1e-13)
        assert abs(float(nis) - e @ np.linalg.solve(Sm, e)) < 1e-10
        assert np.all(np.linalg.eigvalsh(Pu) > 0)  # Joseph form keeps P positive definite
        assert np.trace(Pu) < np.trace(P)


def _expm_taylor(X: np.ndarray, squarings: int = 20, terms: int = 30) -> np.ndarray:
    """A second, independent matrix exponential: Taylor series after scaling by
    ``2^-squarings``, squared back (numpy only)."""
    Y = X / 2.0**squarings
    E_, term = np.eye(len(X)), np.eye(len(X))
    for k in range(1, terms):
        term = term @ Y / k
        E_ = E_ + term
    for _ in range(squarings):
        E_ = E_ @ E_
    return E_


def test_zoh_covariance_and_state_step_match_numpy() -> None:
    """The tick's covariance: ``P+ = Phi P Phi' + Gam S Gam' + Q dt`` with ``[[Phi, Gam],
    [0, I]] = exp([[A, B], [0, 0]] dt)`` (Van Loan); the emitted Pade exponential against a
    Taylor series; RK4 of the state against the numpy chain."""
    zoh, st = gen.load("estimation_predict_zoh"), gen.load("estimation_step_state")
    f = gen.load("estimation_process")
    jac = f.jacobian()
    rng = np.random.default_rng(11)
    for _ in range(4):
        x, u, p = _point(rng)
        P = _random_spd(rng, DE.NX)
        q = rng.uniform(0, 1e-2, DE.NX)
        s_tau = rng.uniform(0, 1e-3, 2)
        dt = 1e-3
        J = jac(x, u, p, f(x, u, p))
        A, B = np.asarray(J[0]), np.asarray(J[1])
        X = np.zeros((DE.NX + 2, DE.NX + 2))
        X[:DE.NX, :DE.NX], X[:DE.NX, DE.NX:] = A * dt, B * dt
        Ex = _expm_taylor(X)
        Phi, Gam = Ex[:DE.NX, :DE.NX], Ex[:DE.NX, DE.NX:]
        want = Phi @ P @ Phi.T + Gam @ np.diag(s_tau) @ Gam.T + np.diag(q) * dt
        got = np.asarray(zoh(x, P.ravel(order="F"), u, q, s_tau, p, dt)).reshape(
            DE.NX, DE.NX, order="F")
        np.testing.assert_allclose(got, (want + want.T) / 2, rtol=1e-9, atol=1e-12)
        xw, _, _ = _python_predict(x, P, u, q, p, dt)
        np.testing.assert_allclose(np.asarray(st(x, u, p, dt)).ravel(), xw, rtol=0, atol=1e-12)


def test_zoh_transition_is_the_tick_maps_jacobian_where_backward_euler_is_not() -> None:
    """At a turning state (wheel-spin mode at ``|lambda| Ts`` about 1) the exact transition
    is the AD Jacobian of the state's own map over the tick (many RK4 steps), to the
    linearisation's error; backward Euler's ``dt M B`` is off by 10 % (why it was
    replaced)."""
    import casadi as ca

    zoh, st = gen.load("estimation_predict_zoh"), gen.load("estimation_step_state")
    f = gen.load("estimation_process")
    x, u, p = _point(np.random.default_rng(5))
    x[4:6], x[6:8] = 2.0, 20.3  # rolling at 2 m/s with a little slip
    dt, n = 1e-3, 100
    xs, us = ca.SX.sym("x", DE.NX), ca.SX.sym("u", 2)
    z = xs
    for _ in range(n):
        z = st(z, us, p, dt / n)
    G = np.asarray(ca.Function("g", [xs, us], [ca.jacobian(z, us)])(x, u))
    s_tau = np.array([1.0, 0.0])  # one wheel's disturbance: P+ = Gam e1 e1' Gam'
    Pg = np.asarray(zoh(x, np.zeros(DE.NX**2), u, np.zeros(DE.NX), s_tau, p, dt)).reshape(
        DE.NX, DE.NX, order="F")
    gam = np.sqrt(np.diag(Pg))
    i = 6  # the wheel's spin rate
    err_zoh = abs(gam[i] / abs(G[i, 0]) - 1)
    jac = f.jacobian()
    J = jac(x, u, p, f(x, u, p))
    A, B = np.asarray(J[0]), np.asarray(J[1])
    be = dt * np.linalg.solve(np.eye(DE.NX) - dt * A, B)
    err_be = abs(abs(be[i, 0]) / abs(G[i, 0]) - 1)
    assert err_be > 0.05 and err_zoh < err_be / 3, (err_zoh, err_be)


def test_filter_step_is_in_the_c_bundle() -> None:
    header = (ROOT / "generated" / "c" / "slipwmr_generated.h").read_text()
    for name in ("estimation_predict", "estimation_predict_zoh", "estimation_step_state",
                 *(f"estimation_update_{s}" for s in E.SENSORS)):
        assert f"int {name}(" in header, name
    # (the whole bundle compiles with -std=c99 -Wall -Wextra -Werror: tests/test_c_bundle.py)


def test_manifest_records_the_composition() -> None:
    entry = gen.manifest()["functions"]["estimation_predict"]
    assert entry["composed_from"] == ["estimation_process"]
    assert entry["inputs"][1]["shape"] == [DE.NX * DE.NX, 1]


def test_wilson_hilferty_quantiles_against_tables() -> None:
    # chi-square table values (Abramowitz & Stegun, Table 26.8)
    for p, k, want in ((0.975, 10, 20.4832), (0.025, 10, 3.24697), (0.975, 100, 129.561),
                       (0.025, 100, 74.2219), (0.95, 30, 43.7730)):
        assert abs(E.chi2_ppf(p, k) / want - 1) < (1e-2 if k < 30 else 2e-3), (p, k)
    lo, hi = E.band(10, 50)
    # chi2(500) table quantiles 439.936 and 563.852, over 50 runs
    assert lo == pytest.approx(439.936 / 50, rel=1e-3)
    assert hi == pytest.approx(563.852 / 50, rel=1e-3)
    with pytest.raises(InvalidParameterError):
        E.chi2_ppf(1.2, 3)


def test_tuning_defaults_come_from_the_sensor_and_actuator_models() -> None:
    from slipwmr.world.params import Actuators, Sensors

    s = Sensors()
    r = E.EstimatorTuning().r(s, 1e-3)
    step = 2 * math.pi / s.encoder_cpr
    assert r["encoder"][0] == pytest.approx(step**2 / 12)  # the count, not a speed
    tn = E.EstimatorTuning()
    q = tn.q(s, 1e-3)
    assert q[0] == 0.0 and q[4] == 0.0 and q[6] == 0.0 and q[8] == 0.0  # no diagonal margin
    a = Actuators()
    assert tn.s_tau(a) == pytest.approx(np.full(2, a.torque_noise**2))  # the plant's
    quiet = Actuators(torque_noise=0.0)
    assert tn.s_tau(quiet) == pytest.approx(np.full(2, E.TORQUE_NOISE_FLOOR**2))
    from dataclasses import replace

    assert replace(tn, torque_noise=0.0).s_tau(a) == pytest.approx(np.zeros(2))  # as given
    assert r["gyro"][0] == pytest.approx(s.gyro_noise**2)
    assert r["accel"][0] == pytest.approx(s.acc_noise**2 + s.acc_bias**2)
    assert r["pose"][2] == pytest.approx(s.mocap_heading_noise**2)


@pytest.mark.parametrize(("key", "value", "word"), [
    ("q_mu", -1e-3, "q_mu"), ("r_gyro", -1.0, "r_gyro"), ("p0_vel", 0.0, "p0_vel"),
    ("mu0_std", -0.1, "mu0_std"), ("sensors", ("lidar",), "sensors"),
    ("nis_bound", 0.0, "nis_bound"), ("q_vel", float("inf"), "q_vel"),
    ("torque_noise", -1e-3, "torque_noise"), ("q_wheel", True, "q_wheel"),
    ("p0_cov", [[1.0, 2.0], [2.0, 1.0]], "p0_cov"), ("sensors", "gyro", "sensors"),
    ("encoder_repeats", 2, "encoder_repeats"), ("mu_sigma_points", 2, "mu_sigma_points")])
def test_bad_tuning_is_refused_naming_it(key: str, value: object, word: str) -> None:
    with pytest.raises(InvalidParameterError, match=word):
        E.tuning_from_dict({key: value})
    with pytest.raises(InvalidParameterError, match="unknown keys"):
        E.tuning_from_dict({"q_typo": 1.0})


def test_a_prior_covariance_that_is_not_positive_definite_is_refused() -> None:
    bad = np.eye(E.NX) * 1e-4
    bad[3, 4] = bad[4, 3] = 1e-3  # |corr| > 1
    with pytest.raises(InvalidParameterError, match="p0_cov.*not positive definite"):
        E.tuning_from_dict({"p0_cov": bad.tolist()})
    asym = np.eye(E.NX)
    asym[0, 1] = 0.1
    with pytest.raises(InvalidParameterError, match="p0_cov.*symmetric"):
        E.tuning_from_dict({"p0_cov": asym.tolist()})
    good = E.tuning_from_dict({"p0_cov": (np.eye(E.NX) * 1e-4).tolist()})
    assert np.allclose(good.p0().reshape(E.NX, E.NX), np.eye(E.NX) * 1e-4)


def test_zero_measurement_variance_is_not_positive_definite() -> None:
    from slipwmr.world.params import Sensors

    with pytest.raises(InvalidParameterError, match="r_gyro.*positive definite"):
        E.EstimatorTuning(r_gyro=0.0).r(Sensors(), 1e-3)
