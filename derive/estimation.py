"""Estimation (issue 15, ours): an extended Kalman filter on the full slip plant.

Nothing here is in the paper (its laws assume ``v1, v2, eta'`` and the slip measured).

* :func:`process_rhs`: the process model, the full plant of :func:`derive.model.full_plant_rhs`
  (Eqs. 1b, 2, 6, 10, 11; torque inputs) with the Magic Formula peak factors scaled by the
  friction state ``mu_e`` (``K1 -> K1 mu_e / mu_n``: the tyre parameters are given at the
  nominal friction ``mu_n``) and augmented by ``mu_e`` and the gyro bias ``b_g``, both
  random walks (zero drift; their process noise is the tuning's ``q``).
* :func:`h_encoder`, :func:`h_gyro`, :func:`h_accel`, :func:`h_pose`: measurement models.
  Encoders: the wheel ANGLES (the count; its quantisation enters the tuning as white noise
  of variance ``(2 pi / cpr)^2 / 12``). Measuring the angle rather than the differenced speed
  is exact: the differenced speed is the MEAN spin rate over the last tick, which lags the
  end-of-tick rate by half a tick and, on the stiff tyre, misses the fast slip transient
  after each torque step (measured in turning: 0.04 rad/s rms against 2.4e-3 of
  quantisation). Gyro: ``phi' + b_g``.
  Accelerometer: the specific force at ``(mx, my)`` from F's derived kinematics
  (:func:`derive.robot.imu`, bias-free, noise-free). Pose source: ``x0, y0, phi``.
* :func:`emit_composed`: the filter itself, built in CasADi from the emitted functions by
  algorithmic differentiation (``ca.jacobian``; no finite differences, nothing retyped):
  ``estimation_predict`` (one RK4 step of length ``dt`` of the state, ``P+ = F P F' + Q dt``
  with ``F`` the Jacobian of the RK4 map, plus the motor-torque disturbance through
  ``G = d x+ / d tau``) and ``estimation_update_<sensor>`` (Joseph form;
  innovation and NIS). Covariances travel column-major-flattened (``P`` is ``n^2`` long);
  ``Q`` (spectral densities) and ``R`` (variances) are diagonals.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import cache
from typing import Any

import casadi as ca
import sympy as sp

from derive import model, robot
from derive import symbols as S
from derive.spec import ComposedSpec, FunctionSpec, port

_sym = S._sym
mu_e = _sym("mu_e", "1", r"\hat\mu", "(ours) friction coefficient as an estimated EKF state")
mu_n = _sym("mu_n", "1", r"\mu_n", "(ours) friction coefficient the tyre's K1x, K1y are given at",
            positive=True)

#: EKF state: the full plant state, the wheel angles, then the friction and the gyro bias.
X_EKF: tuple[sp.Symbol, ...] = (*S.X_FULL, robot.th1, robot.th2, mu_e, robot.b_g)
#: EKF model parameters: the full plant's, the nominal friction, the IMU position and the
#: encoders' counts per revolution.
P_EKF: tuple[sp.Symbol, ...] = (*S.P_FULL, mu_n, robot.mx, robot.my, robot.cpr)
U_EKF: tuple[sp.Symbol, ...] = (S.tau1, S.tau2)
NX = len(X_EKF)


def _friction_scaled(e: sp.Expr | sp.Matrix) -> Any:
    """Scale the Magic Formula peak factors by the friction state: ``K1 -> K1 mu_e / mu_n``."""
    return e.xreplace({S.K1x: S.K1x * mu_e / mu_n, S.K1y: S.K1y * mu_e / mu_n})


@cache
def process_rhs() -> sp.Matrix:
    """Eqs. 1b, 2, 6, 10, 11 (ours, augmented): ``d/dt [x_full, th1, th2, mu_e, b_g]``.

    The full plant with ``K1x, K1y`` scaled by ``mu_e / mu_n``; the wheel angles integrate
    the spin rates; ``mu_e`` and ``b_g`` are random walks, so their drift is zero.
    """
    f = _friction_scaled(model.full_plant_rhs())
    return sp.Matrix([*f, S.th1_dot, S.th2_dot, 0, 0])


def h_encoder() -> sp.Matrix:
    """Encoders (ours): the count (times ``2 pi / cpr``) of the wheel angles ``[th1, th2]``.

    The register floors the angle (:func:`derive.robot.encoder`), so the reading is the
    angle less half a count on average: ``th - pi / cpr``; the rest, uniform over a count,
    is the quantisation noise of the tuning.
    """
    return sp.Matrix([robot.th1 - sp.pi / robot.cpr, robot.th2 - sp.pi / robot.cpr])


def h_gyro() -> sp.Matrix:
    """Eqs. 3-5 (ours, sensor): gyro reading ``phi' + b_g = (v1 - v2)/(2 b) + b_g``."""
    return sp.Matrix([model.world_velocity_of_com()[2] + robot.b_g])


@cache
def h_accel() -> sp.Matrix:
    """Eqs. 3-6, 11 (ours, sensor): accelerometer specific force at ``(mx, my)``, body frame.

    F's derived IMU model (:func:`derive.robot.imu`) without noise and bias, with the
    friction state in the tyre forces.
    """
    acc = robot.imu()[1:3, 0]
    zero = {robot.sig_a: 0, robot.b_ax: 0, robot.b_ay: 0, robot.n_ax: 0, robot.n_ay: 0}
    return sp.Matrix(_friction_scaled(acc.xreplace(zero)))


def h_pose() -> sp.Matrix:
    """Pose source (ours): ``[x0, y0, phi]`` of ``P_o``."""
    return sp.Matrix([S.x0, S.y0, S.phi])


#: sensor name -> (measurement model, labels, units, uses the torques)
SENSORS: dict[str, tuple[Callable[[], sp.Matrix], tuple[str, ...], tuple[str, ...]]] = {
    "encoder": (h_encoder, ("q1", "q2"), ("rad", "rad")),
    "gyro": (h_gyro, ("gyro",), ("rad/s",)),
    "accel": (h_accel, ("acc_x", "acc_y"), ("m/s^2", "m/s^2")),
    "pose": (h_pose, ("x0_m", "y0_m", "phi_m"), ("m", "m", "rad")),
}


def _state_units() -> tuple[str, ...]:
    return tuple(S.unit_of(s) for s in X_EKF)


def _xdot_units() -> list[str]:
    table = {"m": "m/s", "1": "1/s", "m/s": "m/s^2", "1/s": "1/s^2", "rad": "rad/s",
             "rad/s": "rad/s^2"}
    return [table[u] for u in _state_units()]


def emit_specs() -> list[FunctionSpec]:
    """The estimator's SymPy pieces: process model and one measurement model per sensor."""
    x, u, p = port("x", list(X_EKF)), port("u", list(U_EKF)), port("p", list(P_EKF))
    dots = [f"{s.name}_dot" if not s.name.endswith("_dot") else s.name.replace("_dot", "_ddot")
            for s in X_EKF]
    dom = (("v1", 0.5, 3.0), ("v2", 0.5, 3.0), ("eps_v", 1e-3, 1e-1), ("mu_e", 0.2, 1.0))
    specs = [FunctionSpec("estimation_process", (x, u, p),
                          (port("xdot", process_rhs(), dots, _xdot_units()),),
                          ("1b", "2", "6", "10", "11"), process_rhs,
                          notes="ours: full plant, K1 scaled by mu_e/mu_n, random-walk mu_e, b_g",
                          domain=dom)]
    for name, (h, labels, units) in SENSORS.items():
        specs.append(FunctionSpec(f"estimation_h_{name}", (x, u, p),
                                  (port("y", h(), list(labels), list(units)),),
                                  (), h, notes=f"ours: {name} measurement model", domain=dom))
    return specs


# --- the filter, composed in CasADi -------------------------------------------------------


def _labels_p() -> tuple[str, ...]:
    return tuple(f"P_{i}_{j}" for j in range(NX) for i in range(NX))


def _p_units() -> tuple[str, ...]:
    u = _state_units()
    return tuple(f"{u[i]}*{u[j]}" if u[i] != "1" or u[j] != "1" else "1"
                 for j in range(NX) for i in range(NX))


def _rk4(f: ca.Function, x: ca.SX, u: ca.SX, p: ca.SX, dt: ca.SX) -> ca.SX:
    k1 = f(x, u, p)
    k2 = f(x + dt / 2 * k1, u, p)
    k3 = f(x + dt / 2 * k2, u, p)
    k4 = f(x + dt * k3, u, p)
    return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def build_predict(funcs: dict[str, Any]) -> ca.Function:
    """EKF prediction (ours): one RK4 step of ``estimation_process`` and its covariance.

    The motor torques of a tick are the applied ones plus a disturbance ``w`` (white from
    tick to tick, held over the tick: the robot world's ``actuators.torque_noise``) of
    variance ``s_tau``. Over a tick of several RK4 steps ``w`` is one constant, so the step
    carries the cross-covariance ``C = cov(x, w)`` (zero at the start of a tick):
    ``x+ = RK4(x, tau, dt)``, ``F = d x+ / d x``, ``G = d x+ / d tau`` by ``ca.jacobian``
    (algorithmic differentiation of the emitted process model),
    ``P+ = F P F' + F C G' + G C' F' + G S G' + diag(q) dt``, ``C+ = F C + G S``
    (``S = diag(s_tau)``), ``P+`` symmetrised. With one step per tick and ``C = 0`` this is
    ``F P F' + G S G'``.
    """
    f = funcs["estimation_process"]
    x, P, u = ca.SX.sym("x", NX), ca.SX.sym("P", NX * NX), ca.SX.sym("tau", 2)
    C, s_tau = ca.SX.sym("C", NX * 2), ca.SX.sym("s_tau", 2)
    q, p, dt = ca.SX.sym("q", NX), ca.SX.sym("p", len(P_EKF)), ca.SX.sym("dt")
    xn = _rk4(f, x, u, p, dt)
    F, G = ca.jacobian(xn, x), ca.jacobian(xn, u)
    Pm, Cm, Sw = ca.reshape(P, NX, NX), ca.reshape(C, NX, 2), ca.diag(s_tau)
    FC = F @ Cm @ G.T
    Pn = F @ Pm @ F.T + FC + FC.T + G @ Sw @ G.T + ca.diag(q) * dt
    Pn = (Pn + Pn.T) / 2
    return ca.Function("estimation_predict", [x, P, C, u, q, s_tau, p, dt],
                       [xn, ca.vec(Pn), ca.vec(F @ Cm + G @ Sw)],
                       ["x", "P", "C", "tau", "q", "s_tau", "p", "dt"],
                       ["x_pred", "P_pred", "C_pred"])


def build_step_state(funcs: dict[str, Any]) -> ca.Function:
    """One RK4 step of the state only (ours): ``x+ = RK4(x, tau, dt)`` of the process model.

    The stiff regulation tyre needs many RK4 steps per tick for stability; the prediction
    then moves the state by these and the covariance once per tick
    (:func:`build_predict_zoh`).
    """
    f = funcs["estimation_process"]
    x, u = ca.SX.sym("x", NX), ca.SX.sym("tau", 2)
    p, dt = ca.SX.sym("p", len(P_EKF)), ca.SX.sym("dt")
    return ca.Function("estimation_step_state", [x, u, p, dt], [_rk4(f, x, u, p, dt)],
                       ["x", "tau", "p", "dt"], ["x_pred"])


#: squarings of the scaled exponential (:func:`expm_zoh`): ``||A dt|| / 2^12 <= 0.5`` up to
#: ``||A dt|| = 2048`` (measured on the runs: spectral radius of ``A Ts`` at most 1.03 in
#: turning, 34 in regulation at rest)
EXPM_SQUARINGS = 12
#: Pade (6, 6) coefficients ``c_k = (12 - k)! 6! / (12! k! (6 - k)!)``
_PADE6 = tuple(math.factorial(12 - k) * math.factorial(6)
               / (math.factorial(12) * math.factorial(k) * math.factorial(6 - k))
               for k in range(7))


def expm_zoh(A: ca.SX, B: ca.SX, dt: ca.SX,
             squarings: int = EXPM_SQUARINGS) -> tuple[ca.SX, ca.SX]:
    """``Phi = exp(A dt)``, ``Gam = int_0^dt exp(A s) ds B`` (ours): the exact transition of
    ``x' = A x + B w`` over ``dt`` with ``w`` held (zero-order hold).

    The exponential of the augmented ``[[A, B], [0, 0]] dt`` (Van Loan 1978) by scaling and
    squaring with a (6, 6) Pade approximant (Higham 2005, Sec. 2): scaled by
    ``2^-squarings``, then squared back. Unlike the backward-Euler map ``(I - dt A)^-1``,
    which is exact only for modes much slower or much faster than ``1/dt``, this is exact for
    the linearisation at every rate: the turning tyre's wheel-spin mode has ``|lambda| dt``
    0.7-1.0, where backward Euler's gain ``dt / (1 + |lambda| dt)`` is 0.5 dt against the
    exact ``(1 - e^-|lambda| dt) / |lambda|`` = 0.63 dt.
    """
    n, m = A.size1(), B.size2()
    X = ca.vertcat(ca.horzcat(A, B), ca.SX(m, n + m)) * (dt / 2.0**squarings)
    eye = ca.SX.eye(n + m)
    X2 = X @ X
    X4 = X2 @ X2
    X6 = X4 @ X2
    c = _PADE6
    U = X @ (c[1] * eye + c[3] * X2 + c[5] * X4)
    V = c[0] * eye + c[2] * X2 + c[4] * X4 + c[6] * X6
    E = ca.solve(V - U, V + U)
    for _ in range(squarings):
        E = E @ E
    return E[:n, :n], E[:n, n:]


#: the exact transition is trusted while ``||Phi||_1 <= ZOH_MAX_GROWTH ||M||_1`` (``M`` the
#: backward-Euler map); beyond (or not finite), the tick takes ``M`` (:func:`build_predict_zoh`)
ZOH_MAX_GROWTH = 10.0


def build_predict_zoh(funcs: dict[str, Any]) -> ca.Function:
    """Covariance over one tick by the exact transition of the linearisation (ours).

    ``A = d f / d x``, ``B = d f / d tau`` at ``x`` (``ca.jacobian`` of the emitted process
    model), ``Phi, Gam`` their zero-order-hold transition over ``dt`` (:func:`expm_zoh`;
    ``exp(lambda dt) -> 0`` for a slip mode far faster than ``1/dt``: its old error is
    forgotten, its new one is the quasi-steady response), ``P+ = Phi P Phi' + Gam
    diag(s_tau) Gam' + diag(q) dt``, symmetrised: the torque disturbance ``w`` (variance
    ``s_tau``) is held over the tick. The runtime evaluates it at the END of the tick
    (``slipwmr.estimation.predict_tick``): at the start of a torque step from rest the slip
    is still 0 and ``dF/dmu = 0``.

    Where the linearisation has a stiff UNSTABLE mode (a wheel's ground speed crossing
    zero inside the ``eps_v`` band: ``rho(A dt)`` above 100 measured, turning at mu 0.5,
    1 m/s), ``exp(A dt)`` grows by ``e^100``, which the nonlinear tyre never does (its force
    saturates within the tick). There the tick takes the backward-Euler map ``M = (I - dt
    A)^-1``, ``G = dt M B`` instead, which maps every stiff mode, stable or not, to its
    quasi-steady response: when ``||Phi||_1 > ZOH_MAX_GROWTH ||M||_1`` or ``Phi`` is not
    finite. The test is relative: on a stable tyre both maps carry the same rolling coupling
    (a body-speed error becomes ``1/r`` = 10.5 times a wheel-speed error), so an absolute
    bound of 10 on ``||Phi||_1`` sent the regulation filter to backward Euler on most ticks
    (10-run ANEES 15.2; 12.95 with the relative test).
    """
    f = funcs["estimation_process"]
    x, P, u = ca.SX.sym("x", NX), ca.SX.sym("P", NX * NX), ca.SX.sym("tau", 2)
    q, s_tau = ca.SX.sym("q", NX), ca.SX.sym("s_tau", 2)
    p, dt = ca.SX.sym("p", len(P_EKF)), ca.SX.sym("dt")
    xdot = f(x, u, p)
    A, B = ca.jacobian(xdot, x), ca.jacobian(xdot, u)
    Phi, Gam = expm_zoh(A, B, dt)
    M = ca.solve(ca.SX.eye(NX) - dt * A, ca.SX.eye(NX))
    Pm, Sw = ca.reshape(P, NX, NX), ca.diag(s_tau)

    def cov(T: ca.SX, G: ca.SX) -> ca.SX:
        Pn = T @ Pm @ T.T + G @ Sw @ G.T + ca.diag(q) * dt
        return (Pn + Pn.T) / 2

    trusted = ca.norm_1(Phi) <= ZOH_MAX_GROWTH * ca.norm_1(M)  # false for inf and NaN too
    Pn = ca.if_else(trusted, cov(Phi, Gam), cov(M, dt * M @ B))
    return ca.Function("estimation_predict_zoh", [x, P, u, q, s_tau, p, dt],
                       [ca.vec(Pn)], ["x", "P", "tau", "q", "s_tau", "p", "dt"], ["P_pred"])


def build_update(sensor: str) -> Callable[[dict[str, Any]], ca.Function]:
    """EKF update for ``sensor`` (ours): Joseph form, innovation and NIS.

    ``H = dh/dx`` by ``ca.jacobian`` of the emitted measurement model, ``S = H P H' + R``,
    ``K = P H' S^-1``, ``x+ = x + K e``, ``P+ = (I - K H) P (I - K H)' + K R K'``,
    ``NIS = e' S^-1 e``.
    """

    def build(funcs: dict[str, Any]) -> ca.Function:
        h = funcs[f"estimation_h_{sensor}"]
        ny = h.numel_out(0)
        x, P, y = ca.SX.sym("x", NX), ca.SX.sym("P", NX * NX), ca.SX.sym("y", ny)
        r, u, p = ca.SX.sym("r", ny), ca.SX.sym("tau", 2), ca.SX.sym("p", len(P_EKF))
        hx = h(x, u, p)
        H = ca.jacobian(hx, x)
        Pm = ca.reshape(P, NX, NX)
        R = ca.diag(r)
        Sm = H @ Pm @ H.T + R
        Si = ca.inv(Sm)
        K = Pm @ H.T @ Si
        e = y - hx
        A = ca.SX.eye(NX) - K @ H
        Pn = A @ Pm @ A.T + K @ R @ K.T
        Pn = (Pn + Pn.T) / 2
        nis = e.T @ Si @ e
        return ca.Function(f"estimation_update_{sensor}", [x, P, y, r, u, p],
                           [x + K @ e, ca.vec(Pn), e, nis],
                           ["x", "P", "y", "r", "tau", "p"], ["x_upd", "P_upd", "innov", "nis"])

    return build


def emit_composed() -> list[ComposedSpec]:
    """The filter step: ``estimation_predict`` and ``estimation_update_<sensor>``."""
    xs = tuple(s.name for s in X_EKF)
    xu = _state_units()
    ps = tuple(s.name for s in P_EKF)
    pu = tuple(S.unit_of(s) for s in P_EKF)
    pl, pun = _labels_p(), _p_units()
    q_units = tuple(f"({v})^2*s" if v != "1" else "1/s" for v in xu)
    tau = (("tau1", "tau2"), ("N*m", "N*m"))
    s_tau = ("s_tau", ("s_tau1", "s_tau2"), ("(N*m)^2", "(N*m)^2"))
    cl = tuple(f"C_{i}_{j}" for j in range(2) for i in range(NX))
    cu = tuple(f"{xu[i]}*N*m" if xu[i] != "1" else "N*m" for j in range(2) for i in range(NX))
    out = [ComposedSpec(
        "estimation_predict", build_predict,
        (("x", xs, xu), ("P", pl, pun), ("C", cl, cu), ("tau", *tau),
         ("q", tuple(f"q_{lab}" for lab in xs), q_units), s_tau, ("p", ps, pu),
         ("dt", ("dt",), ("s",))),
        (("x_pred", xs, xu), ("P_pred", pl, pun), ("C_pred", cl, cu)), ("estimation_process",),
        ("1b", "2", "6", "10", "11"), build_predict,
        notes="ours: RK4 step + covariance (with the held torque disturbance's cross-"
              "covariance) by algorithmic differentiation (ca.jacobian)"),
        ComposedSpec(
            "estimation_step_state", build_step_state,
            (("x", xs, xu), ("tau", *tau), ("p", ps, pu), ("dt", ("dt",), ("s",))),
            (("x_pred", xs, xu),), ("estimation_process",), ("1b", "2", "6", "10", "11"),
            build_step_state, notes="ours: one RK4 step of the EKF state"),
        ComposedSpec(
            "estimation_predict_zoh", build_predict_zoh,
            (("x", xs, xu), ("P", pl, pun), ("tau", *tau),
             ("q", tuple(f"q_{lab}" for lab in xs), q_units), s_tau, ("p", ps, pu),
             ("dt", ("dt",), ("s",))),
            (("P_pred", pl, pun),), ("estimation_process",), ("1b", "2", "6", "10", "11"),
            build_predict_zoh,
            notes="ours: covariance by the exact zero-order-hold transition of the "
                  "linearisation (Pade scaling and squaring of [[A, B], [0, 0]] dt); A, B by "
                  "ca.jacobian")]
    for name, (_h, labels, units) in SENSORS.items():
        r_units = tuple(f"({v})^2" if v != "1" else "1" for v in units)
        out.append(ComposedSpec(
            f"estimation_update_{name}", build_update(name),
            (("x", xs, xu), ("P", pl, pun), ("y", labels, units),
             ("r", tuple(f"r_{lab}" for lab in labels), r_units), ("tau", *tau), ("p", ps, pu)),
            (("x_upd", xs, xu), ("P_upd", pl, pun), ("innov", labels, units),
             ("nis", ("nis",), ("1",))),
            (f"estimation_h_{name}",), (), build_update,
            notes=f"ours: Joseph-form EKF update with the {name}; H by ca.jacobian"))
    return out
