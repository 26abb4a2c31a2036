"""derive/robot.py: each robot-world expression symbolically and at seeded points."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp

from derive import model, robot
from derive import symbols as S
from slipwmr import generated as gen

TYRE = {"K1x": 25.0, "K2x": 1.65, "K3x": 10.0, "K4x": 0.0,
        "K1y": 50.0, "K2y": 1.3, "K3y": 10.0, "K4y": -1.0}


@pytest.mark.parametrize("seed", range(3))
def test_traction_slopes_are_the_tyre_slopes_at_zero_slip(seed: int) -> None:
    """alpha = dFx/dsr(0); 2 beta = dF3/dsa(0), by central differences of the plant's forces."""
    rng = np.random.default_rng(seed)
    p = {k: v * rng.uniform(0.5, 1.5) for k, v in TYRE.items()}
    p["K4x"], p["K4y"] = rng.uniform(-1, 0.5, 2)
    slopes = np.asarray(gen.load("robot_traction")([p[k] for k in TYRE])).ravel()
    h = 1e-7
    fx = sp.lambdify(S.S, model.tyre_longitudinal(S.S).subs({getattr(S, k): v
                                                            for k, v in p.items()}))
    fy = sp.lambdify(S.S, model.tyre_lateral(S.S).subs({getattr(S, k): v for k, v in p.items()}))
    assert slopes[0] == pytest.approx((fx(h) - fx(-h)) / (2 * h), rel=1e-6)
    assert 2 * slopes[1] == pytest.approx((fy(h) - fy(-h)) / (2 * h), rel=1e-6)
    assert slopes[0] > 0 > slopes[1]


def test_beta_matches_the_design_models_lateral_slope() -> None:
    """The design model with beta from robot_traction has the plant's F3 slope at v1 = v2."""
    beta = robot.traction_slopes()[1]
    v, sa_ = 0.7, 1e-6
    f3 = model.linear_traction_eq8()[2].subs({S.v1: v, S.v2: v, S.eta_dot: v * math.tan(sa_),
                                              S.beta: beta})
    lat = sp.diff(model.tyre_lateral(S.S), S.S).subs(S.S, 0)
    val = {getattr(S, k): x for k, x in TYRE.items()}
    assert float((f3 / sa_).subs(val)) == pytest.approx(float(lat.subs(val)), rel=1e-6)


def _servo_roots(kp: float, ki: float, ts: float, J: float) -> np.ndarray:
    """Closed-loop poles of the sampled wheel + PI + differencing encoder, by simulation matrix."""
    # state: w_k, w_{k-1}, i_k ; tau = kp (r - (w_k + w_{k-1})/2) + ki i ; r = 0
    A = np.array([[1 - ts * kp / (2 * J), -ts * kp / (2 * J), ts * ki / J],
                  [1.0, 0.0, 0.0],
                  [-ts / 2, -ts / 2, 1.0]])
    return np.linalg.eigvals(A)


@pytest.mark.parametrize("seed", range(4))
def test_servo_margins_agree_with_the_closed_loop_poles(seed: int) -> None:
    """Jury margins all > 0 iff every pole of the sampled loop (built independently) is inside."""
    rng = np.random.default_rng(seed)
    f = gen.load("robot_servo_margins")
    agree = 0
    for _ in range(200):
        kp, ki = 10 ** rng.uniform(-2, 1.5), 10 ** rng.uniform(-1, 4)
        ts, J = 10 ** rng.uniform(-4, -2), 10 ** rng.uniform(-3, -1)
        stable = bool(np.all(np.asarray(f([kp, ki, ts, J])) > 0))
        poles = _servo_roots(kp, ki, ts, J)
        assert stable == bool(np.max(np.abs(poles)) < 1), (kp, ki, ts, J, poles)
        agree += 1
    assert agree == 200


def test_characteristic_polynomial_is_the_matrix_one() -> None:
    """The derived polynomial equals det(zI - A) of the state-space loop, symbolically."""
    kp, ki, ts, J = robot.kp_w, robot.ki_w, robot.Ts, robot.J_w
    A = sp.Matrix([[1 - ts * kp / (2 * J), -ts * kp / (2 * J), ts * ki / J],
                   [1, 0, 0], [-ts / 2, -ts / 2, 1]])
    char = (robot.zz * sp.eye(3) - A).det()
    assert sp.simplify(char - robot.servo_characteristic_polynomial().as_expr()) == 0


def test_servo_law_saturates_and_stops_integrating() -> None:
    """PI output clipped at tau_max; the integral holds when saturated and winding further."""
    f = gen.load("robot_servo")
    ps = [2.0, 50.0, 1.0, 30.0, 0.0, 1e-3]  # kp ki tau_max w_max T_m Ts
    tau, xs = f([100.0, 0.0], [0.0, 0.0], [0.0, 0.0, 0.0, 0.0], ps)
    tau, xs = np.asarray(tau).ravel(), np.asarray(xs).ravel()
    assert tau[0] == pytest.approx(1.0) and tau[1] == 0.0
    assert xs[0] == 0.0  # saturated, e > 0, tau_u > 0: no integration
    tau, xs = f([0.1, -0.1], [0.0, 0.0], [0.0, 0.0, 0.0, 0.0], ps)
    tau, xs = np.asarray(tau).ravel(), np.asarray(xs).ravel()
    assert tau[0] == pytest.approx(0.2) and tau[1] == pytest.approx(-0.2)
    assert xs[0] == pytest.approx(1e-4) and xs[1] == pytest.approx(-1e-4)
    # motor lag T_m = Ts: half way to the command in one tick
    tau, _ = f([0.1, 0.1], [0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [*ps[:4], 1e-3, 1e-3])
    assert np.asarray(tau).ravel()[0] == pytest.approx(0.1)


@pytest.mark.parametrize("seed", range(3))
def test_encoder_quantises_like_floor(seed: int) -> None:
    """q = 2 pi/cpr floor(theta cpr / 2 pi) at seeded angles, and the speed by differencing."""
    rng = np.random.default_rng(seed)
    f = gen.load("robot_encoder")
    cpr, ts = 4096.0, 1e-3
    for th in rng.uniform(-500, 500, 50):
        q, w = f([th, th + 0.01], [0.0, 0.0], [cpr, ts])
        q = np.asarray(q).ravel()
        step = 2 * math.pi / cpr
        assert q[0] == pytest.approx(step * math.floor(th / step), abs=1e-9)
        assert 0 <= th - q[0] < step + 1e-9
        assert float(np.asarray(w).ravel()[0]) == pytest.approx(q[0] / ts)


@pytest.mark.parametrize("seed", range(3))
def test_accelerometer_is_the_second_derivative_of_the_mount_point(seed: int) -> None:
    """IMU specific force = R^T d^2/dt^2 of the mount point, by differencing a plant trajectory."""
    rng = np.random.default_rng(seed)
    rhs = gen.load("model_full_rhs")
    f = gen.load("robot_imu")
    p = [17.0, 0.537, 0.0023, 0.24, 0.05, 0.095, *TYRE.values(), 1e-2]
    x = np.array([0.0, 0.0, rng.uniform(-3, 3), rng.uniform(-0.2, 0.2),
                  *rng.uniform(0.8, 2.0, 2), 0.0, 0.0])
    x[6:] = x[4:6] / 0.095 * (1 + rng.uniform(-0.05, 0.05, 2))
    u = rng.uniform(-1, 1, 2)
    mount = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1)])
    pimu = [*mount, 0.0, 0.0, 0.0, 0.0, 0.0]

    def point(xx: np.ndarray) -> np.ndarray:
        c, s = math.cos(xx[2]), math.sin(xx[2])
        return xx[:2] + np.array([c * mount[0] - s * mount[1], s * mount[0] + c * mount[1]])

    def step(xx: np.ndarray, h: float) -> np.ndarray:
        k1 = np.asarray(rhs(xx, u, p)).ravel()
        k2 = np.asarray(rhs(xx + h / 2 * k1, u, p)).ravel()
        k3 = np.asarray(rhs(xx + h / 2 * k2, u, p)).ravel()
        k4 = np.asarray(rhs(xx + h * k3, u, p)).ravel()
        return xx + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    h, n = 2e-5, 4
    fwd, bwd = x.copy(), x.copy()
    for _ in range(n):
        fwd, bwd = step(fwd, h / n), step(bwd, -h / n)
    a_world = (point(fwd) - 2 * point(x) + point(bwd)) / h**2
    c, s = math.cos(x[2]), math.sin(x[2])
    a_body = np.array([c * a_world[0] + s * a_world[1], -s * a_world[0] + c * a_world[1]])
    out = np.asarray(f(x, u, p, pimu, [0.0, 0.0, 0.0])).ravel()
    assert out[1:] == pytest.approx(a_body, rel=1e-4, abs=1e-4)
    assert out[0] == pytest.approx((x[4] - x[5]) / (2 * 0.24))


def test_mocap_and_imu_noise_enter_scaled() -> None:
    """sigma * n is added (and nothing else changes): the noise inputs are not ignored."""
    f = gen.load("robot_mocap")
    out = np.asarray(f([1.0, 2.0, 0.3], [0.01, 0.02], [1.0, -2.0, 0.5])).ravel()
    assert out == pytest.approx([1.01, 1.98, 0.31])
