"""The estimator block of the robot world (issue 15): an EKF on the full slip plant.

The filter step is emitted (``estimation_predict``, ``estimation_update_<sensor>``, built in
derive/estimation.py by ``ca.jacobian`` of the derived models); this module only wires it
into a :class:`slipwmr.world.blocks.Block` whose discrete state (in the loop's ``xd``) is
``[xhat (12), P (144, column-major), mocap tick counter, encoder count (2), NIS per sensor
(4), the counts of the last encoder update (2)]``, so one compiled call per horizon stays
true. Each tick (the servo period ``Ts``):

1. predict from the previous tick with the torques the motor driver reported for it
   (``n_pred`` RK4 steps of ``Ts / n_pred``: the tyre is stiff at low speed; beyond 4 steps
   the covariance by the exact zero-order-hold transition of the model linearised at the
   end of the tick, ``estimation_predict_zoh``); the
   process noise is the motors' torque disturbance (``actuators.torque_noise``) through
   the input Jacobian;
2. update with the encoders' counts (wheel angles; the estimator re-accumulates the count
   from the sensors' differenced speed, ``q_k = q_{k-1} + Ts w_hat_k``, exactly what the
   encoder register holds; a count equal to the last one used is not used again), the gyro,
   optionally the accelerometer, and the pose source on the ticks where a new frame
   arrives.

The controller is fed ``xhat[:8]`` (X_FULL order, the pass-through estimator's layout).

Tuning (:class:`EstimatorTuning`, TOML ``[estimator]``): measurement variances default to
the sensor models (noise variance, plus ``step^2/12`` per quantised reading, plus the
accelerometer's unmodelled bias squared); the process noise defaults to the actuator model
(the torque disturbance, entering through ``G = d x+ / d tau``); the rest are the documented
defaults below.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from slipwmr import generated as gen
from slipwmr.errors import DivergenceError, InvalidParameterError

NX = 12
SENSORS: tuple[str, ...] = ("encoder", "gyro", "accel", "pose")
STATE_LABELS: tuple[str, ...] = ("x0", "y0", "phi", "eta_dot", "v1", "v2", "th1_dot",
                                 "th2_dot", "th1", "th2", "mu_e", "b_g")
STATE_UNITS: tuple[str, ...] = ("m", "m", "rad", "m/s", "m/s", "m/s", "rad/s", "rad/s", "rad",
                                "rad", "1", "rad/s")
#: index of the friction state
I_MU = STATE_LABELS.index("mu_e")
ESTIMATORS: tuple[str, ...] = ("ekf", "truth")
#: the least torque disturbance [N m] the filter assumes by default (``torque_noise`` NaN):
#: with the world's ``actuators.torque_noise = 0`` the process noise would be 0 and the
#: covariance of the stiff slip directions, which the tick's transition forgets, singular
TORQUE_NOISE_FLOOR = 5e-4


class EstimatorDivergedError(DivergenceError):
    """The filter diverged: covariance not positive definite, or an innovation beyond bound."""


@dataclass(frozen=True)
class EstimatorTuning:
    """``[estimator]``: the EKF's noise model and prior (NaN = derived from the world).

    The filter's process model is the robot world's plant itself (same equations, the
    torques the motor driver reports as inputs). What it cannot know is the motors' torque
    disturbance (``[actuators] torque_noise``: white from tick to tick, held over a tick),
    so that is its process noise: ``torque_noise`` (default: the actuator model's) enters
    the prediction through the input Jacobian (``Gam`` of the tick's zero-order-hold
    transition, ``estimation_predict_zoh``; ``d x+ / d tau`` of the RK4 step with the held
    disturbance's cross-covariance, ``estimation_predict``): ``P+ = Phi P Phi' + Gam s Gam'``.
    It
    reaches the wheel spin, the body speeds and the slip in the proportions the plant gives
    them (a diagonal ``Q`` on the speeds does not: measured, 10 turning runs against a
    disturbed plant, ANEES 87.6). ``q_vel, q_wheel`` add diagonal densities on top (0).

    Attributes:
        sensors: sensors the filter uses (of ``encoder, gyro, accel, pose``).
        torque_noise: the torque disturbance the filter assumes, std per tick per wheel
            [N m]; NaN: ``[actuators] torque_noise`` (the plant's).
        q_pose: position/heading process noise density [m^2/s, rad^2/s].
        q_vel: extra body-velocity process noise density (eta_dot, v1, v2) [(m/s)^2/s].
        q_wheel: extra wheel-speed process noise density [(rad/s)^2/s].
        q_angle: wheel-angle density [rad^2/s] (NaN: ``step^2 / 12 / Ts``, one quantisation
            variance per tick, for a count that stands still; measured: it throws away the
            speed information of a moving wheel, regulation ANEES 4.6 on 10 runs, encoder NIS
            1.06 of 2: the repeated count is handled by ``encoder_repeats`` instead).
        q_mu: friction random-walk density [1/s]. The robot world's friction is constant,
            so the model is 0; 1e-10 is a floor (a drift of 1e-4 over 100 s) that keeps mu's
            variance from collapsing. 10-run turning ANEES (with the sigma points): 0 ->
            13.6, 1e-12 -> 11.7, 1e-11 -> 11.2, 1e-10 -> 10.8; but at ``[actuators]
            torque_noise`` 0.03 N m, 1e-12 -> 22.2 (overconfident in the mu-slip cross
            terms) against 13.3 at 1e-10; regulation 12.9 at both. 1e-10 is the smallest
            floor that stayed inside the band at every noise level tried (README). Raise it
            for a surface that changes.
        q_bias: gyro-bias random-walk density [(rad/s)^2/s].
        r_encoder: count (angle) variance [rad^2]; NaN: ``step^2 / 12``.
        r_gyro: gyro variance; NaN: ``gyro_noise^2``.
        r_accel: accelerometer variance; NaN: ``acc_noise^2 + acc_bias^2`` (the bias is not
            a filter state; treated as noise).
        r_pos, r_heading: pose variances; NaN: ``mocap_pos_noise^2``,
            ``mocap_heading_noise^2``.
        mu0, mu0_std: prior friction and its std (the filter does not know the plant's mu).
        p0_pose, p0_vel, p0_wheel, p0_angle, p0_bias: prior stds [m or rad, m/s, rad/s, rad,
            rad/s]: a robot parked or on a tracked straight run knows its speeds to about the
            encoders' one-count-per-tick resolution (``2 pi / cpr / Ts`` = 6e-3 rad/s, 0.6
            mm/s at the wheel), rounded up to 1e-2 rad/s and 1e-3 m/s; its pose to the mocap
            (1e-3); its angles to 1e-4 rad; the bias to 3 x the sensor's.
        p0_cov: a full prior covariance (``NX x NX``, state order; replaces the prior stds),
            checked symmetric and positive definite.
        prior_sample: 1 (default): the filter starts from the true start state plus one
            seeded draw from the prior covariance (the start a consistent filter assumes:
            its prior error IS distributed as ``P0``; starting it on the truth makes the
            NEES of every weakly observable state too small); 0: from the true start.
        n_pred: RK4 steps per tick in the prediction; 0: derived: regulation, RK4 stable
            (``h rate <= 2``) on the filter's model at the largest friction its prior admits,
            ``mu0 + 2 mu0_std`` (the wheel-spin mode's rate grows with mu: a filter stepping
            at the plant's rate is unstable once its mu exceeds the plant's by 40 %);
            turning (at speed, the rest-stiffness rule does not apply), the loop's steps.
            Beyond :data:`RK4_COVARIANCE_MAX_STEPS` the covariance takes the zero-order-hold
            transition once per tick.
        nis_bound: an innovation whose NIS exceeds this stops the run (divergence).
        encoder_repeats: 0 (default): a count equal to the last count the filter used is not
            a new reading and is not used again (the count's quantisation error is constant
            while the wheel stays inside one count, so n equal readings carry about one
            reading's information; used as n white readings, a parked wheel's angle variance
            shrank as 1/n and mu collapsed to 0.0003 +- 0.0014 for a plant at 0.3); its NIS
            is per used reading, scaled to 2 dof, and held when neither count is new.
            1: every tick's count is a new white reading.
    """

    sensors: tuple[str, ...] = ("encoder", "gyro", "pose")
    torque_noise: float = math.nan
    q_pose: float = 0.0
    q_vel: float = 0.0
    q_wheel: float = 0.0
    q_angle: float = 0.0
    q_mu: float = 1e-10
    q_bias: float = 1e-12
    r_encoder: float = math.nan
    r_gyro: float = math.nan
    r_accel: float = math.nan
    r_pos: float = math.nan
    r_heading: float = math.nan
    mu0: float = 0.5
    mu0_std: float = 0.25
    p0_pose: float = 1e-3
    p0_vel: float = 1e-3
    p0_wheel: float = 1e-2
    p0_angle: float = 1e-4
    p0_bias: float = 3e-3
    n_pred: int = 0
    nis_bound: float = 1e6
    p0_cov: tuple[tuple[float, ...], ...] | None = None
    prior_sample: int = 1
    encoder_repeats: int = 0
    mu_sigma_points: int = 1

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "p0_cov":
                _check_cov(v)
                continue
            if f.name == "sensors":
                bad = [s for s in v if s not in SENSORS]
                if bad or not v:
                    raise InvalidParameterError(f"estimator.sensors = {list(v)}: each must be "
                                                f"one of {list(SENSORS)} (at least one)")
                continue
            if isinstance(v, float) and math.isnan(v) and (f.name.startswith(("r_", "q_"))
                                                           or f.name == "torque_noise"):
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise InvalidParameterError(f"estimator.{f.name} = {v!r}: must be a finite "
                                            "number")
            if f.name.startswith(("q_", "r_")) or f.name == "torque_noise":
                if v < 0:
                    raise InvalidParameterError(f"estimator.{f.name} = {v!r}: a noise must be "
                                                ">= 0")
            if f.name.startswith(("p0_", "mu0_std")) and v <= 0:
                raise InvalidParameterError(f"estimator.{f.name} = {v!r}: a prior std must be "
                                            "> 0 (else the prior covariance is not positive "
                                            "definite)")
        if self.mu0 <= 0:
            raise InvalidParameterError(f"estimator.mu0 = {self.mu0!r}: a friction must be > 0")
        if self.prior_sample not in (0, 1):
            raise InvalidParameterError(f"estimator.prior_sample = {self.prior_sample!r}: 0 or 1")
        if self.mu_sigma_points not in (0, 1):
            raise InvalidParameterError(f"estimator.mu_sigma_points = "
                                        f"{self.mu_sigma_points!r}: 0 or 1")
        if self.encoder_repeats not in (0, 1):
            raise InvalidParameterError(f"estimator.encoder_repeats = "
                                        f"{self.encoder_repeats!r}: 0 or 1")
        if self.n_pred < 0 or float(self.n_pred) != int(self.n_pred):
            raise InvalidParameterError(f"estimator.n_pred = {self.n_pred!r}: an integer >= 0")
        if self.nis_bound <= 0:
            raise InvalidParameterError(f"estimator.nis_bound = {self.nis_bound!r}: must be > 0")

    def q(self, sensors: Any = None, ts: float = 1e-3) -> NDArray[np.float64]:
        """Diagonal process noise spectral densities, EKF state order (``q_angle`` NaN:
        one quantisation variance per tick)."""
        from slipwmr.world.params import Sensors

        s = sensors or Sensors()
        step = 2 * math.pi / s.encoder_cpr
        q_angle = _or(self.q_angle, step**2 / 12 / ts)
        return np.array([self.q_pose] * 3 + [self.q_vel] * 3 + [self.q_wheel] * 2
                        + [q_angle] * 2 + [self.q_mu, self.q_bias])

    def s_tau(self, actuators: Any = None) -> NDArray[np.float64]:
        """Variance of the torque disturbance per tick, per wheel [N^2 m^2]. NaN
        ``torque_noise``: the actuator model's, but at least :data:`TORQUE_NOISE_FLOOR`
        (a noise-free motor would leave the slip directions' covariance singular)."""
        from slipwmr.world.params import Actuators

        a = actuators or Actuators()
        sd = _or(self.torque_noise, max(a.torque_noise, TORQUE_NOISE_FLOOR))
        return np.full(2, sd**2)

    def p0(self, sensors: Any = None) -> NDArray[np.float64]:
        """Prior covariance (diagonal, column-major flattened); positive definite by the
        rules of ``__post_init__`` (every prior std > 0)."""
        if self.p0_cov is not None:
            return np.array(self.p0_cov, float).ravel(order="F")
        d = np.array([self.p0_pose] * 3 + [self.p0_vel] * 3 + [self.p0_wheel] * 2
                     + [self.p0_angle] * 2 + [self.mu0_std, self.p0_bias]) ** 2
        return np.diag(d).ravel(order="F")

    def r(self, sensors: Any, ts: float) -> dict[str, NDArray[np.float64]]:
        """Measurement variances per sensor, the NaN ones derived from ``sensors``.

        Raises:
            InvalidParameterError: a derived variance that is not > 0 (the innovation
                covariance would not be positive definite).
        """
        step = 2 * math.pi / sensors.encoder_cpr
        d = {
            "encoder": _or(self.r_encoder, step**2 / 12),
            "gyro": _or(self.r_gyro, sensors.gyro_noise**2),
            "accel": _or(self.r_accel, sensors.acc_noise**2 + sensors.acc_bias**2),
            "pos": _or(self.r_pos, sensors.mocap_pos_noise**2),
            "heading": _or(self.r_heading, sensors.mocap_heading_noise**2),
        }
        for k, v in d.items():
            s = k if k not in ("pos", "heading") else "pose"
            if s in self.sensors and not v > 0:
                raise InvalidParameterError(
                    f"estimator.r_{k} = {v!r} (derived from [sensors] when not given): the "
                    f"measurement covariance of the {s} must be positive definite (> 0)")
        return {"encoder": np.full(2, d["encoder"]), "gyro": np.array([d["gyro"]]),
                "accel": np.full(2, d["accel"]),
                "pose": np.array([d["pos"], d["pos"], d["heading"]])}


def _check_cov(v: Any) -> None:
    """``p0_cov``: None, or a finite symmetric positive definite ``NX x NX`` matrix."""
    if v is None:
        return
    try:
        a = np.array(v, dtype=float)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"estimator.p0_cov: a {NX} x {NX} matrix of numbers"
                                    ) from None
    if a.shape != (NX, NX) or not np.all(np.isfinite(a)):
        raise InvalidParameterError(f"estimator.p0_cov: must be a finite {NX} x {NX} matrix "
                                    f"(state order {list(STATE_LABELS)}); got shape "
                                    f"{list(a.shape)}")
    if not np.allclose(a, a.T, rtol=1e-12, atol=0.0):
        raise InvalidParameterError("estimator.p0_cov: the prior covariance must be symmetric")
    try:
        np.linalg.cholesky(a)
    except np.linalg.LinAlgError:
        ev = float(np.linalg.eigvalsh(a)[0])
        raise InvalidParameterError(f"estimator.p0_cov: the prior covariance is not positive "
                                    f"definite (smallest eigenvalue {ev:.3g})") from None


def _or(v: float, default: float) -> float:
    return default if math.isnan(v) else float(v)


def tuning_from_dict(section: Mapping[str, Any] | None) -> EstimatorTuning:
    """``[estimator]`` of a TOML file -> :class:`EstimatorTuning` (unknown keys refused)."""
    if not section:
        return EstimatorTuning()
    known = {f.name for f in fields(EstimatorTuning)}
    bad = sorted(set(section) - known)
    if bad:
        raise InvalidParameterError(f"[estimator]: unknown keys {bad}; known: {sorted(known)}")
    kw = dict(section)
    for k, v in kw.items():
        if k == "sensors":
            if not isinstance(v, (list, tuple)) or not all(isinstance(x, str) for x in v):
                raise InvalidParameterError(f"estimator.sensors = {v!r}: a list of sensor names "
                                            f"({list(SENSORS)})")
            kw[k] = tuple(v)
        elif k == "p0_cov":
            if not isinstance(v, (list, tuple)) or not all(isinstance(r, (list, tuple))
                                                           for r in v):
                raise InvalidParameterError(f"estimator.p0_cov: a {NX} x {NX} matrix (a list "
                                            f"of {NX} rows), state order {list(STATE_LABELS)}")
            kw[k] = tuple(tuple(r) for r in v)
        elif isinstance(v, bool) or not isinstance(v, (int, float)):
            raise InvalidParameterError(f"estimator.{k} = {v!r}: must be a number")
    return EstimatorTuning(**kw)


def p_ekf(p_model: Mapping[str, float], mu_n: float, sensors: Any) -> NDArray[np.float64]:
    """The ``p`` input of the emitted filter by label (the controller's model, not the plant)."""
    info = gen.describe("estimation_process").input("p")
    vals = {**p_model, "mu_n": mu_n, "mx": sensors.imu_x, "my": sensors.imu_y,
            "cpr": sensors.encoder_cpr}
    return np.array([float(vals[k]) for k in info.labels])


#: up to this many RK4 steps per tick, the covariance follows the exact Jacobian of each
#: step (``estimation_predict``); beyond, it is propagated once per tick by the exact
#: zero-order-hold transition of the linearisation (``estimation_predict_zoh``) while the
#: state takes the RK4 steps
#: (``estimation_step_state``): the cost of the Jacobian chain grows with the steps.
RK4_COVARIANCE_MAX_STEPS = 4

#: a repeated encoder count's variance factor (``encoder_repeats = 0``): it carries no
#: information (gain ~1e-12 of a new reading's)
ENCODER_REPEAT_INFLATION = 1e12


def predict_tick(x: Any, P: Any, u: Any, q: Any, s_tau: Any, p: Any, ts: float, steps: int,
                 n_map: int = 0, mu_sigma: Any = 1.0) -> tuple[Any, Any]:
    """The filter's prediction over one tick of ``ts`` with ``steps`` RK4 steps; ``s_tau``:
    the torque disturbance's variance (held over the tick). ``mu_sigma`` (1 or 0, may be
    symbolic): the friction direction by sigma points (:func:`tick_function`).

    ``n_map > 0``: the same on ``n_map`` columns at once (the trace's re-prediction).
    """
    fn = tick_function(int(steps))
    fn = fn.map(n_map) if n_map else fn
    return fn(x, P, u, q, s_tau, p, ts, mu_sigma)


#: sigma-point spread along the friction direction, in its standard deviations: the
#: three-point Gauss-Hermite rule (exact for a cubic response to a Gaussian mu)
MU_SIGMA_SPREAD = math.sqrt(3.0)


@functools.cache
def tick_function(steps: int) -> ca.Function:
    """``(x, P, tau, q, s_tau, p, ts, mu_sigma) -> (x_pred, P_pred)``: one tick of the
    prediction.

    Up to :data:`RK4_COVARIANCE_MAX_STEPS` steps, ``estimation_predict`` per step (the
    exact Jacobian of each RK4 step). Beyond, the state takes the steps of
    ``estimation_step_state`` and the covariance the tick's exact zero-order-hold
    transition ``estimation_predict_zoh``, linearised at the END of the tick (at the start
    of a torque step from rest the slip is still 0, dF/dmu = 0 there, and mu's uncertainty
    would never reach the slip it causes).

    ``mu_sigma = 1`` (the second branch; a run-time switch, so both share one compiled
    loop): the tyre force is bilinear in mu and the slip, and
    over mu's prior (0.5 +- 0.25) the slip a torque step causes varies as 1/mu; linearised
    at mu_hat, the first steps from rest overshot mu (0.50 -> 0.145 -> 0.219 +- 0.010 in
    two ticks for a plant at 0.3) and claimed 8 sigma of certainty. So the direction of the
    joint Gaussian along mu, ``l = P[:, mu] / sigma_mu``, is propagated by sigma points
    ``x +- s l`` (``s`` = :data:`MU_SIGMA_SPREAD`, less if ``mu - s sigma_mu`` would fall
    below 0.1 mu, at least 1) through the state's own RK4 steps: with ``a, c`` the
    half-difference and the curvature of the three images, the predicted mean is
    ``F(x) + c / s^2`` and that direction's covariance ``a a' / s^2 + c c' (s^2 - 1) / s^4``
    (the unscented transform of one dimension); the rest, ``P - l l'``, goes through the
    linearised transition. As ``sigma_mu -> 0`` this is the EKF.
    """
    x, P, u = ca.SX.sym("x", NX), ca.SX.sym("P", NX * NX), ca.SX.sym("tau", 2)
    q, s_tau, ts = ca.SX.sym("q", NX), ca.SX.sym("s_tau", 2), ca.SX.sym("ts")
    p = ca.SX.sym("p", gen.load("estimation_step_state").numel_in("p"))
    sig = ca.SX.sym("mu_sigma")
    ins, names = [x, P, u, q, s_tau, p, ts, sig], ["x", "P", "tau", "q", "s_tau", "p", "ts",
                                                   "mu_sigma"]
    if steps <= RK4_COVARIANCE_MAX_STEPS:
        pred = gen.load("estimation_predict")
        xn, Pn, C = x, P, ca.SX.zeros(NX * 2)
        for _ in range(steps):
            xn, Pn, C = pred(xn, Pn, C, u, q, s_tau, p, ts / steps)
        return ca.Function("ekf_tick", ins, [xn, Pn], names, ["x_pred", "P_pred"])
    zoh, st = gen.load("estimation_predict_zoh"), gen.load("estimation_step_state")

    def run(z: Any) -> Any:
        for _ in range(steps):
            z = st(z, u, p, ts / steps)
        return z

    x0 = run(x)
    Pm = ca.reshape(P, NX, NX)
    var = Pm[I_MU, I_MU]
    sd = ca.sqrt(ca.fmax(var, 1e-300))
    l = Pm[:, I_MU] / sd
    sp = ca.fmax(1.0, ca.fmin(MU_SIGMA_SPREAD, 0.9 * x[I_MU] / sd))
    xa, xb = run(x + sp * l), run(x - sp * l)
    a, c = (xa - xb) / 2, (xa + xb) / 2 - x0
    on = sig > 0.5
    cond = Pm - l @ l.T  # mu's row and column are 0: the rest, given mu
    # one transition for both branches (SX evaluates both sides of an if_else)
    Pz = ca.reshape(zoh(x0, ca.if_else(on, ca.vec((cond + cond.T) / 2), P), u, q, s_tau, p,
                        ts), NX, NX)
    Pd = Pz + ca.if_else(on, a @ a.T / sp**2 + c @ c.T * (sp**2 - 1) / sp**4,
                         ca.SX.zeros(NX, NX))
    return ca.Function("ekf_tick", ins, [ca.if_else(on, x0 + c / sp**2, x0),
                                         ca.vec((Pd + Pd.T) / 2)], names,
                       ["x_pred", "P_pred"])


def settled_prior(tn: EstimatorTuning, sensors: Any, x: NDArray[np.float64],
                  p: NDArray[np.float64], ts: float,
                  s_tau: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
    """The prior covariance settled through one tick of the model (column-major flat).

    ``P0 <- Phi P0 Phi' + Gam diag(s_tau) Gam'`` at the start state, torque 0 (the emitted
    ``estimation_predict_zoh``; ``s_tau`` default the tuning's with the default actuators):
    independent wheel-speed and body-speed errors would be slip errors, which the stiff tyre
    removes in microseconds (9 N of tyre force at rest for 0.01 rad/s); the settled prior
    keeps the rolling direction's variance, and the slip directions keep what one tick of
    the torque disturbance puts there.
    """
    zoh = gen.load("estimation_predict_zoh")
    s = tn.s_tau() if s_tau is None else s_tau
    P = np.asarray(zoh(x, tn.p0(sensors), [0.0, 0.0], np.zeros(NX), s, p, ts)).ravel()
    return P


def prior_draw(tn: EstimatorTuning, sensors: Any,
               P0: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
    """The prior mean's error for ``prior_sample = 1``: one draw from the prior covariance
    ``P0`` (default the tuning's; column-major flat) with
    ``numpy.random.default_rng([sensors.seed, 15])``, zero for ``mu`` and the gyro bias
    (their prior means ``mu0`` and 0 are the user's, not draws)."""
    rng = np.random.default_rng([int(sensors.seed), 15])
    P = tn.p0(sensors) if P0 is None else P0
    L = np.linalg.cholesky(np.asarray(P).reshape(NX, NX, order="F"))
    d = L @ rng.standard_normal(NX)
    d[I_MU:] = 0.0
    return np.asarray(d, float)


def ekf_block(world: Any, p_model: Mapping[str, float], mu_n: float, n_mocap: int,
              x_start: NDArray[np.float64], n_pred: int,
              tuning: EstimatorTuning | None = None) -> Any:
    """The EKF as a stateful estimator :class:`~slipwmr.world.blocks.Block`.

    Args:
        world: the robot world's settings (``sensors``, ``actuators.ts``).
        p_model: the controller model's full-plant parameters by label (its tyre's K1 at
            friction ``mu_n``).
        mu_n: the friction the model's ``K1x, K1y`` are given at.
        n_mocap: ticks per pose frame (as the sensors block).
        x_start: the start state (the filter's prior mean; its ``mu`` is ``tuning.mu0``).
        n_pred: RK4 steps per tick of the prediction (when ``tuning.n_pred`` is 0).
        tuning: noise model and prior.
    """
    from slipwmr.world.blocks import Block

    tn = tuning or EstimatorTuning()
    ts = float(world.actuators.ts)
    steps = int(tn.n_pred or n_pred)
    pred = gen.load("estimation_predict")
    upd = {s: gen.load(f"estimation_update_{s}") for s in SENSORS}
    r = tn.r(world.sensors, ts)
    y = ca.SX.sym("y", 11)
    ne = NX + NX * NX + 3 + len(SENSORS) + 2
    xe, up = ca.SX.sym("xe", ne), ca.SX.sym("u_prev", 2)
    npe = pred.numel_in("p")
    pe = ca.SX.sym("p_est", npe + NX + 4)
    p, q = pe[:npe], pe[npe:npe + NX]
    s_tau, nm, mu_sig = pe[npe + NX:npe + NX + 2], pe[npe + NX + 2], pe[npe + NX + 3]
    x, P = xe[:NX], xe[NX:NX + NX * NX]
    count = xe[NX + NX * NX]
    x, P = predict_tick(x, P, up, q, s_tau, p, ts, steps, mu_sigma=mu_sig)
    q_last = xe[NX + NX * NX + 1:NX + NX * NX + 3]
    qacc = q_last + ts * y[6:8]  # the encoder count [rad]
    nis_prev = xe[NX + NX * NX + 3:NX + NX * NX + 3 + len(SENSORS)]
    q_used = xe[NX + NX * NX + 3 + len(SENSORS):]  # the counts of the last encoder update
    meas = {"encoder": qacc, "gyro": y[8], "accel": y[9:11], "pose": y[0:3]}
    r_tick = dict(r)
    n_enc = ca.SX(2.0)
    if not tn.encoder_repeats:
        # a count equal to the last tick's is not a new reading: its quantisation error is
        # the last reading's (constant while the wheel stays inside one count), so it is
        # not used again (innovation 0, variance x ENCODER_REPEAT_INFLATION)
        step = 2 * math.pi / float(world.sensors.encoder_cpr)
        new = ca.fabs(qacc - q_used) > step / 2
        q_used = ca.if_else(new, qacc, q_used)
        h_enc = gen.load("estimation_h_encoder")(x, up, p)
        meas["encoder"] = ca.if_else(new, qacc, h_enc)
        r_tick["encoder"] = ca.if_else(new, r["encoder"], r["encoder"] * ENCODER_REPEAT_INFLATION)
        n_enc = ca.sum1(new)
    nis = []
    for i, s in enumerate(SENSORS):
        if s not in tn.sensors:
            nis.append(nis_prev[i] * 0)
            continue
        xu, Pu, _e, ni = upd[s](x, P, meas[s], r_tick[s], up, p)
        if s == "encoder" and not tn.encoder_repeats:
            # NIS per used reading, scaled to the 2 dof of the test; held if none was new
            ni = ca.if_else(n_enc > 0.5, ni * 2 / ca.fmax(n_enc, 1), nis_prev[i])
        if s == "pose":
            take = count < 0.5
            x, P = ca.if_else(take, xu, x), ca.if_else(take, Pu, P)
            ni = ca.if_else(take, ni, nis_prev[i])  # held: the last frame's NIS
        else:
            x, P = xu, Pu
        nis.append(ni)
    count_next = ca.if_else(count + 1 >= nm - 0.5, 0, count + 1)
    fn = ca.Function("estimator", [y, xe, up, pe],
                     [x[:8], ca.vertcat(x, P, count_next, qacc, *nis, q_used)],
                     ["y", "xe", "u_prev", "p_est"], ["xhat", "xe_next"])
    s_tau_v = tn.s_tau(world.actuators)
    pv = np.concatenate([p_ekf(p_model, mu_n, world.sensors), tn.q(world.sensors, ts), s_tau_v,
                         [float(n_mocap), float(tn.mu_sigma_points)]])
    # the first tick predicts from t = -Ts: the prior is the start state one tick earlier
    # (pose and wheel angles moved back by the emitted process model's rates, torque 0)
    xs = np.concatenate([np.asarray(x_start, float)[:10], [tn.mu0, 0.0]])
    rate = np.asarray(gen.load("estimation_process")(xs, [0.0, 0.0], pv[:npe])).ravel()
    x0 = xs.copy()
    for i in (0, 1, 2, 8, 9):
        x0[i] -= ts * rate[i]
    P0 = settled_prior(tn, world.sensors, xs, pv[:npe], ts, s_tau_v)
    if tn.prior_sample:  # the prior mean is the truth plus one draw from the prior
        x0 += prior_draw(tn, world.sensors, P0)
    # the encoder register before the first tick, as the sensors block quantised it
    enc = gen.load("robot_encoder")
    th_prev = xs[8:10] - xs[6:8] * ts
    q_prev = np.asarray(enc(th_prev, [0.0, 0.0], [world.sensors.encoder_cpr, ts])[0]).ravel()
    # no count used yet: one a full revolution away from the register, so the first is new
    state0 = np.concatenate([x0, P0, [0.0], q_prev, np.zeros(len(SENSORS)),
                             q_prev - 2 * math.pi])
    labels = (*(f"ekf_{s}" for s in STATE_LABELS),
              *(f"ekf_P_{i}_{j}" for j in range(NX) for i in range(NX)), "ekf_count",
              "ekf_q1", "ekf_q2", *(f"ekf_nis_{s}" for s in SENSORS), "ekf_q1_used",
              "ekf_q2_used")
    pu = [f"{a}*{b}" for b in STATE_UNITS for a in STATE_UNITS]
    units = (*STATE_UNITS, *pu, "1", "rad", "rad", *("1",) * len(SENSORS), "rad", "rad")
    sources = {"x0, y0, phi, eta_dot, v1, v2, th1_dot, th2_dot":
               f"EKF (emitted estimation_predict / estimation_update_*) on "
               f"{' + '.join(tn.sensors)}; the law reads only the estimate"}
    return Block("estimator", fn, pv, state0, labels, units, STATE_LABELS[:8],
                 STATE_UNITS[:8], sources=sources,
                 doc=f"EKF on the full slip plant ({', '.join(tn.sensors)})")


# --- runs -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class EkfTrace:
    """The filter's record of one run (rows of the loop's result).

    Attributes:
        t: row times [s]; xhat: estimates (rows, 10); P: covariances (rows, 10, 10);
        truth: true EKF-state values (rows, 10); nis: per sensor (rows,), NaN where no
        update; nees: (rows,).
    """

    t: NDArray[np.float64]
    xhat: NDArray[np.float64]
    P: NDArray[np.float64]
    truth: NDArray[np.float64]
    nis: dict[str, NDArray[np.float64]]
    nees: NDArray[np.float64]
    tau: NDArray[np.float64] | None = None
    p: NDArray[np.float64] | None = None


def trace(res: Any, mu_true: float, gyro_bias: float, block: Any, n_pred: int, ts: float,
          sensors: Sequence[str]) -> EkfTrace:
    """Extract the EKF's prior estimate at each row, its covariance, NEES and NIS.

    A row at tick ``k`` holds the filter's posterior of tick ``k - 1``; it is predicted
    to ``t_k`` with the emitted ``estimation_predict`` and the torques applied during the
    tick (the actuator state's last two entries), so estimate and truth share a time.

    Raises:
        EstimatorDivergedError: a covariance that is not positive definite (or not
            finite), with the first time it happens.
    """
    labels = list(res.names["xc"])
    i0 = labels.index("ekf_x0")
    xc = np.asarray(res.xc)
    xpost = xc[:, i0:i0 + NX]
    Ppost = xc[:, i0 + NX:i0 + NX + NX * NX]
    ia = labels.index("tau_a1")
    tau = xc[:, ia:ia + 2]
    npe = gen.load("estimation_predict").numel_in("p")
    p, q = block.params[:npe], block.params[npe:npe + NX]
    s_tau, mu_sigma = block.params[npe + NX:npe + NX + 2], block.params[npe + NX + 3]
    xp, Pp = predict_tick(xpost.T, Ppost.T, tau.T, q, s_tau, p, ts, n_pred, n_map=len(xc),
                          mu_sigma=float(mu_sigma))
    xhat = np.asarray(xp).T.copy()
    xhat[0] = xpost[0]
    Pf = np.asarray(Pp).T.copy()
    Pf[0] = Ppost[0]
    P = Pf.reshape(-1, NX, NX, order="C").transpose(0, 2, 1)
    nis_all = xc[:, i0 + NX + NX * NX + 3:i0 + NX + NX * NX + 3 + len(SENSORS)]
    x = np.asarray(res.x)
    truth = np.column_stack([x[:, :10], np.full(len(x), mu_true), np.full(len(x), gyro_bias)])
    t = np.asarray(res.t)
    nees = np.full(len(t), np.nan)
    for k in range(len(t)):
        try:
            L = np.linalg.cholesky(P[k])
        except np.linalg.LinAlgError:
            raise EstimatorDivergedError(f"EKF covariance not positive definite at t = "
                                         f"{t[k]:.4g} s", t=float(t[k]), state=xhat[k]) from None
        e = np.linalg.solve(L, xhat[k] - truth[k])
        nees[k] = float(e @ e)
    if not np.all(np.isfinite(nees)):
        k = int(np.argmax(~np.isfinite(nees)))
        raise EstimatorDivergedError(f"EKF estimate not finite at t = {t[k]:.4g} s",
                                     t=float(t[k]), state=xhat[k])
    nis = {s: np.where(nis_all[:, i] > 0, nis_all[:, i], np.nan) for i, s in enumerate(SENSORS)}
    nis = {s: v if s in sensors else v * np.nan for s, v in nis.items()}
    return EkfTrace(t, xhat, P, truth, nis, nees, tau, np.asarray(p, float))


def check_innovations(tr: EkfTrace, bound: float) -> None:
    """Raise :class:`EstimatorDivergedError` at the first NIS beyond ``bound``."""
    for s, v in tr.nis.items():
        over = np.nonzero(np.nan_to_num(v, nan=0.0) > bound)[0]
        if over.size:
            k = int(over[0])
            raise EstimatorDivergedError(f"EKF {s} innovation beyond its bound (NIS "
                                         f"{v[k]:.3g} > {bound:g}) at t = {tr.t[k]:.4g} s",
                                         t=float(tr.t[k]), state=tr.xhat[k])


# --- chi-square bands without scipy -----------------------------------------------------------


def _norm_ppf(p: float) -> float:
    """Standard-normal quantile by bisection on ``erf`` (math only; |error| < 1e-12)."""
    lo, hi = -40.0, 40.0
    for _ in range(200):
        mid = (lo + hi) / 2
        if 0.5 * (1 + math.erf(mid / math.sqrt(2))) < p:
            lo = mid
        else:
            hi = mid
    return (lo + hi) / 2


def chi2_ppf(p: float, dof: float) -> float:
    """Chi-square quantile by the Wilson-Hilferty approximation.

    ``chi2_p(k) ~ k (1 - 2/(9k) + z_p sqrt(2/(9k)))^3``; measured against tables at the
    2.5 / 97.5 % points: relative error 0.75 % at ``k = 10``, < 0.1 % for ``k >= 100``
    (the bands here use ``k`` = runs x state dimension >= 500).
    """
    if dof <= 0 or not 0 < p < 1:
        raise InvalidParameterError(f"chi2_ppf(p={p}, dof={dof}): need 0 < p < 1, dof > 0")
    z = _norm_ppf(p)
    a = 2.0 / (9.0 * dof)
    return dof * (1 - a + z * math.sqrt(a)) ** 3


def band(dof: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """95 % band of the average of ``n`` independent chi-square(dof) values."""
    lo, hi = (1 - level) / 2, (1 + level) / 2
    return chi2_ppf(lo, dof * n) / n, chi2_ppf(hi, dof * n) / n


def consistency(traces: Sequence[EkfTrace], t_from: float = 0.0) -> dict[str, Any]:
    """NEES and NIS statistics of a Monte Carlo set (rows with ``t >= t_from``).

    Bar-Shalom's test (Bar-Shalom, Li, Kirubarajan 2001, Sec. 5.4): ANEES(t), the average
    over the ``N`` runs of the NEES at row ``t``, is chi-square(``N n``) / ``N`` for a
    consistent filter; its 95 % band is ``[chi2_0.025(N n), chi2_0.975(N n)] / N``. The
    verdict (``nees_inside_band``) compares the TIME AVERAGE of ANEES(t) with that band;
    also reported: the fraction of rows whose ANEES(t) is inside it, and the much narrower
    band of the mean of all ``N x rows`` values (``nees_band_all_samples``: valid only if
    the rows were independent, which they are not). NIS per sensor likewise (its ``dof``,
    the runs' average at each row where the sensor updated).
    """
    n = len(traces)
    sel = traces[0].t >= t_from
    nees = np.array([tr.nees[sel] for tr in traces])
    anees = nees.mean(axis=0)
    lo, hi = band(NX, n)
    lo_a, hi_a = band(NX, n * int(sel.sum()))
    avg = float(anees.mean())
    out: dict[str, Any] = {
        "runs": n, "state_dim": NX, "rows": int(sel.sum()), "t_from_s": t_from,
        "test": "time average of ANEES(t) (mean over runs at each row) against the 95 % band "
                "of the mean of N chi2(n) values (Bar-Shalom)",
        "nees_time_avg": avg, "nees_band_time_avg": [lo, hi],
        "nees_inside_band": bool(lo <= avg <= hi),
        "nees_fraction_rows_in_band": float(np.mean((anees >= lo) & (anees <= hi))),
        "nees_band_all_samples": [lo_a, hi_a],
        "nees_inside_all_samples_band": bool(lo_a <= avg <= hi_a),
        "chi2_method": "Wilson-Hilferty", "nis": {},
    }
    for s in SENSORS:
        v = np.array([tr.nis[s][sel] for tr in traces])
        ok = np.isfinite(v)
        if not ok.any():
            continue
        dof = {"encoder": 2, "gyro": 1, "accel": 2, "pose": 3}[s]
        rows = ok.any(axis=0)
        anis = np.nanmean(np.where(ok, v, np.nan)[:, rows], axis=0)
        blo, bhi = band(dof, n)
        a_ = float(anis.mean())
        out["nis"][s] = {"dof": dof, "time_avg": a_, "band": [blo, bhi],
                         "inside_band": bool(blo <= a_ <= bhi), "samples": int(ok.sum()),
                         "fraction_rows_in_band": float(np.mean((anis >= blo) & (anis <= bhi)))}
    return out


def rms_errors(traces: Sequence[EkfTrace], forces: Sequence[NDArray[np.float64]] | None = None,
               forces_hat: Sequence[NDArray[np.float64]] | None = None) -> dict[str, float]:
    """RMS estimation errors over all runs and rows: ``v1, v2, eta_dot, mu`` (+ slip, F3)."""
    err = np.concatenate([tr.xhat - tr.truth for tr in traces])
    out = {k: float(np.sqrt(np.mean(err[:, STATE_LABELS.index(k)] ** 2)))
           for k in ("eta_dot", "v1", "v2", "mu_e")}
    if forces is not None and forces_hat is not None:
        f, fh = np.concatenate(list(forces)), np.concatenate(list(forces_hat))
        for j, k in enumerate(("F3", "sr1", "sr2", "sa")):
            out[k] = float(np.sqrt(np.mean((f[:, j] - fh[:, j]) ** 2)))
    return out


def slip_of(p_model: Mapping[str, float], mu_n: float, states: NDArray[np.float64],
            mu: NDArray[np.float64]) -> NDArray[np.float64]:
    """``[F3, sr1, sr2, sa]`` at each row from the emitted full-plant forces (friction ``mu``)."""
    f = gen.load("model_full_forces")
    labels = gen.describe("model_full_forces").input("p").labels
    out = np.zeros((len(states), 4))
    for k in range(len(states)):
        pm = dict(p_model)
        pm["K1x"] = p_model["K1x"] * mu[k] / mu_n
        pm["K1y"] = p_model["K1y"] * mu[k] / mu_n
        v = np.asarray(f(states[k, :8], [pm[lab] for lab in labels])).ravel()
        out[k] = [v[2], v[3], v[4], v[5]]
    return out


def tuning_dict(t: EstimatorTuning) -> dict[str, Any]:
    """JSON-able tuning (for ``metrics.json``)."""
    d = asdict(t)
    d["sensors"] = list(t.sensors)
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in d.items()}


def simulate_turn(mu: float = 0.3, speed: float = 2.0, *, estimator: str = "ekf",
                  tuning: EstimatorTuning | None = None, robot_cfg: Any = None,
                  seed: int | None = None, controller: str = "esc",
                  error_estimate: bool = False) -> tuple[Any, Any]:
    """Robot-world turning with the EKF (or the pass-through ``truth``) in the loop.

    Returns:
        ``(TurnRun, EkfTrace | None)``; the run's metrics gain ``estimator``.
    """
    from dataclasses import replace

    from slipwmr import turning as T
    from slipwmr.world import run as W

    _check_estimator(estimator)
    cfg = robot_cfg or W.RobotTurning()
    if seed is not None:
        cfg = replace(cfg, world=replace(cfg.world, sensors=replace(cfg.world.sensors,
                                                                    seed=int(seed))))
    if estimator == "truth":
        run_ = W.simulate_turn(mu, speed, robot_cfg=cfg, controller=controller,
                               error_estimate=error_estimate)
        run_.metrics["estimator"] = {"kind": "truth"}
        return run_, None
    tn = tuning or EstimatorTuning()
    w = cfg.world
    sim = cfg.sim or T.TurningSim()
    cm = w.controller_model.given()
    tyre = T.TyreParams(mu=mu)
    ctl_tyre = replace(tyre, mu=cm.get("mu", tn.mu0), eps_v=cm.get("eps_v", tyre.eps_v))
    ctl_robot = replace(cfg.robot, **{k: cm[k] for k in ("m", "I", "I_w", "b", "d", "r")
                                      if k in cm})
    _, n_m = w.check(cfg.robot, W.TURNING_RATE_HZ)
    w0 = speed / cfg.robot.r
    x0 = np.array([0.0, 0.0, 0.0, 0.0, speed, speed, w0, w0, 0.0, 0.0])
    blk = ekf_block(w, ctl_tyre.p_full(ctl_robot), ctl_tyre.mu, n_m, x0, int(sim.substeps), tn)
    run_ = W.simulate_turn(mu, speed, robot_cfg=cfg, controller=controller,
                           swap={"estimator": blk}, error_estimate=error_estimate)
    tr = trace(run_.result, mu, w.sensors.gyro_bias, blk, int(tn.n_pred or sim.substeps),
               w.actuators.ts, tn.sensors)
    check_innovations(tr, tn.nis_bound)
    run_.metrics["estimator"] = estimator_metrics(tr, tn)
    return run_, tr


def simulate_regulation(law: str = "corrected", start: Any = None, *, estimator: str = "ekf",
                        tuning: EstimatorTuning | None = None, robot_cfg: Any = None,
                        seed: int | None = None,
                        error_estimate: bool = False) -> tuple[Any, Any]:
    """Robot-world regulation with the EKF (or ``truth``: F's pass-through) in the loop.

    Returns:
        ``(RegulationRun, EkfTrace | None)``.
    """
    from dataclasses import replace

    from slipwmr import regulation as R
    from slipwmr.world import run as W
    from slipwmr.world import scenarios as sc
    from slipwmr.world.params import World

    _check_estimator(estimator)
    cfg = (robot_cfg or W.RobotRegulation()).resolved()
    if seed is not None:
        cfg = replace(cfg, world=replace(cfg.world, sensors=replace(cfg.world.sensors,
                                                                    seed=int(seed))))
    if estimator == "truth":
        run_ = W.simulate_regulation(law, start, robot_cfg=cfg, error_estimate=error_estimate)
        run_.metrics["estimator"] = {"kind": "truth"}
        return run_, None
    tn = tuning or EstimatorTuning()
    start = start or R.Start()
    w = cfg.world
    _, n_m = w.check(cfg.robot, W.REGULATION_RATE_HZ)
    # the filter's own RK4 steps: stable (h rate <= 2) on its model at the largest friction
    # its prior admits, mu0 + 2 mu0_std (the stiffness of the wheel-spin mode grows with mu)
    p_stiff = replace(cfg.tyre, mu=tn.mu0 + 2 * tn.mu0_std).p_full(cfg.robot)
    slopes = sc.controller_model(World(), cfg.robot, p_stiff, cfg.tyre.eps_v)
    rate = sc.stiff_rate(p_stiff, (slopes["alpha"], slopes["beta"]))
    sub = sc.substeps_for(rate, w.actuators.ts)
    xs = start.state()
    x0 = np.array([*xs, 0.0, 0.0, 0.0, 0.0])
    # the filter's model: the plant tyre's shape at the prior friction (mu is a state)
    p_model = replace(cfg.tyre, mu=tn.mu0).p_full(cfg.robot)
    blk = ekf_block(w, p_model, tn.mu0, n_m, x0, sub, tn)
    run_ = W.simulate_regulation(law, start, robot_cfg=cfg, swap={"estimator": blk},
                                 error_estimate=error_estimate)
    tr = trace(run_.result, cfg.tyre.mu, w.sensors.gyro_bias, blk, int(tn.n_pred or sub),
               w.actuators.ts, tn.sensors)
    check_innovations(tr, tn.nis_bound)
    run_.metrics["estimator"] = estimator_metrics(tr, tn)
    return run_, tr


def _check_estimator(estimator: str) -> None:
    if estimator not in ESTIMATORS:
        raise InvalidParameterError(f"estimator = {estimator!r}: one of {list(ESTIMATORS)}")


# --- observability ----------------------------------------------------------------------------


def _rk4_jacobian(x: NDArray[np.float64], u: NDArray[np.float64], p: NDArray[np.float64],
                  dt: float, n: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """State after ``n`` RK4 steps of ``estimation_process`` and its Jacobian.

    The Jacobian is chained from CasADi's algorithmic Jacobian of the emitted process model
    (no finite differences); the same chain the emitted ``estimation_predict`` builds.
    """
    f = gen.load("estimation_process")
    jac = f.jacobian()
    eye = np.eye(NX)
    Phi = eye.copy()
    h = dt / n

    def fa(z: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        v = np.asarray(f(z, u, p)).ravel()
        return v, np.asarray(jac(z, u, p, v)[0])

    for _ in range(n):
        k1, A1 = fa(x)
        k2, A2 = fa(x + h / 2 * k1)
        D2 = A2 @ (eye + h / 2 * A1)
        k3, A3 = fa(x + h / 2 * k2)
        D3 = A3 @ (eye + h / 2 * D2)
        k4, A4 = fa(x + h * k3)
        D4 = A4 @ (eye + h * D3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        Phi = (eye + h / 6 * (A1 + 2 * D2 + 2 * D3 + D4)) @ Phi
    return x, Phi


def observability(tr: EkfTrace, sensors: Sequence[str], t0: float, rows: int = 10,
                  n_sub: int = 20, tuning: EstimatorTuning | None = None,
                  sensor_cfg: Any = None, ts: float = 1e-3) -> dict[str, Any]:
    """Numerical observability of the EKF state along a run, for a sensor set.

    Along the TRUE trajectory from ``t0`` over ``rows`` recorded rows, stack
    ``O = [R^-1/2 H_k Phi_k]`` (``Phi_k`` the transition from ``t0``, ``H_k`` the emitted
    measurement models' algorithmic Jacobians; the pose is used at every row), scale the
    columns by the prior stds, and report its singular values, numerical rank
    (``s > 1e-6 s_max``) and, per state, the ratio posterior/prior std of the information
    ``O'O + I`` (near 1: the window tells nothing about that state).
    """
    from slipwmr.world.params import Sensors

    tn = tuning or EstimatorTuning()
    r = tn.r(sensor_cfg or Sensors(), ts)
    hs = {s: gen.load(f"estimation_h_{s}") for s in sensors}
    jac = {s: f.jacobian() for s, f in hs.items()}
    k0 = int(np.searchsorted(tr.t, t0))
    if tr.tau is None or tr.p is None or k0 + rows >= len(tr.t):
        raise InvalidParameterError(f"observability: window t0 = {t0} s, {rows} rows does not "
                                    "fit the run")
    prior = np.sqrt(np.diagonal(tn.p0(sensor_cfg or Sensors()).reshape(NX, NX)))
    x = tr.truth[k0].copy()
    Phi = np.eye(NX)
    blocks = []
    for k in range(k0, k0 + rows):
        u = tr.tau[k + 1]
        for s in sensors:
            hv = np.asarray(hs[s](x, u, tr.p)).ravel()
            H = np.asarray(jac[s](x, u, tr.p, hv)[0]).reshape(hv.size, NX)
            blocks.append((H / np.sqrt(r[s])[:, None]) @ Phi)
        dt = float(tr.t[k + 1] - tr.t[k])
        x, Phik = _rk4_jacobian(x, u, tr.p, dt, n_sub)
        Phi = Phik @ Phi
        x = tr.truth[k + 1].copy()  # re-anchor on the true trajectory
    O = np.vstack(blocks) * prior[None, :]
    if not np.all(np.isfinite(O)):
        raise InvalidParameterError(f"observability: the transition blew up (RK4 with "
                                    f"{n_sub} steps per row is unstable on the stiff tyre "
                                    "here): increase n_sub")
    sv = np.linalg.svd(O, compute_uv=False)
    info = O.T @ O + np.eye(NX)
    post = np.sqrt(np.diagonal(np.linalg.inv(info)))
    return {"sensors": list(sensors), "t0_s": float(tr.t[k0]), "rows": rows,
            "singular_values": [float(v) for v in sv],
            "rank": int(np.sum(sv > 1e-6 * sv[0])),
            "posterior_over_prior_std": dict(zip(STATE_LABELS, map(float, post), strict=True))}


def derived_quantities(tr: EkfTrace, p_model: Mapping[str, float] | None = None,
                       mu_n: float | None = None) -> dict[str, dict[str, NDArray[np.float64]]]:
    """``F3, sr1, sr2, sa`` of the estimate (with 1-sigma by the AD Jacobian) and the truth.

    The estimate's values use the emitted ``model_full_forces`` at the estimated state and
    friction; sigma is ``sqrt(J P J')`` with ``J`` CasADi's Jacobian of that composition.
    The truth's values use the plant tyre (the EKF model at the true friction).
    """
    if tr.p is None:
        raise InvalidParameterError("derived_quantities: the trace carries no parameters")
    forces = gen.load("model_full_forces")
    npf = forces.numel_in(1)
    x = ca.SX.sym("x", NX)
    pe = ca.SX.sym("p", tr.p.size)
    i1x, i1y = 6, 10  # K1x, K1y in P_FULL order
    mu_nom = pe[npf]
    scale = x[I_MU] / mu_nom
    pf = ca.vertcat(pe[:i1x], pe[i1x] * scale, pe[i1x + 1:i1y], pe[i1y] * scale,
                    pe[i1y + 1:npf])
    g = forces(x[:8], pf)[[2, 3, 4, 5]]
    fn = ca.Function("g", [x, pe], [g, ca.jacobian(g, x)])
    n = len(tr.t)
    est, sig, tru = np.zeros((n, 4)), np.zeros((n, 4)), np.zeros((n, 4))
    for k in range(n):
        v, J = fn(tr.xhat[k], tr.p)
        J = np.asarray(J)
        est[k] = np.asarray(v).ravel()
        sig[k] = np.sqrt(np.maximum(np.diagonal(J @ tr.P[k] @ J.T), 0))
        tru[k] = np.asarray(fn(tr.truth[k], tr.p)[0]).ravel()
    names = ("F3", "sr1", "sr2", "sa")
    return {nm: {"est": est[:, j], "sigma": sig[:, j], "truth": tru[:, j]}
            for j, nm in enumerate(names)}


def plot_traces(tr: EkfTrace, path: Any, title: str = "") -> Any:
    """Estimate vs truth with +-2 sigma (eta_dot, slip ratios, slip angle, F3, mu), NEES,
    and the trajectory (truth vs estimate); written to ``path`` (PNG)."""
    from slipwmr.plotting import pyplot

    plt = pyplot()

    dq = derived_quantities(tr)
    fig, ax = plt.subplots(4, 2, figsize=(11, 12))
    sd = np.sqrt(np.maximum(np.diagonal(tr.P, axis1=1, axis2=2), 0))
    panels = [("eta_dot [m/s]", tr.xhat[:, 3], 2 * sd[:, 3], tr.truth[:, 3]),
              ("mu", tr.xhat[:, I_MU], 2 * sd[:, I_MU], tr.truth[:, I_MU])]
    for nm, lab in (("sr1", "slip ratio 1"), ("sr2", "slip ratio 2"), ("sa", "slip angle [rad]"),
                    ("F3", "F3 [N]")):
        d = dq[nm]
        panels.append((lab, d["est"], 2 * d["sigma"], d["truth"]))
    for a, (lab, e, s2, t) in zip(ax.flat[:6], panels, strict=True):
        a.fill_between(tr.t, e - s2, e + s2, color="C0", alpha=0.25, label="estimate +-2 sigma")
        a.plot(tr.t, e, "C0", lw=1, label="estimate")
        a.plot(tr.t, t, "k--", lw=1, label="truth")
        a.set_ylabel(lab)
        a.set_xlabel("t [s]")
        lo_v = min(float(np.min(t)), float(np.percentile(e, 2)))
        hi_v = max(float(np.max(t)), float(np.percentile(e, 98)))
        span = (hi_v - lo_v) or max(abs(hi_v), 1e-3)
        a.set_ylim(lo_v - 0.25 * span, hi_v + 0.25 * span)
    ax.flat[0].legend(fontsize=7)
    lo, hi = band(NX, 1)
    a = ax.flat[6]
    a.semilogy(tr.t[1:], tr.nees[1:], lw=0.8)
    a.axhline(lo, color="r", ls=":")
    a.axhline(hi, color="r", ls=":", label="95 % chi2(10) band, one run")
    a.set_ylabel("NEES")
    a.set_xlabel("t [s]")
    a.legend(fontsize=7)
    a = ax.flat[7]
    a.plot(tr.truth[:, 0], tr.truth[:, 1], "k--", label="truth")
    a.plot(tr.xhat[:, 0], tr.xhat[:, 1], "C0", lw=1, label="estimate")
    a.set_aspect("equal", adjustable="datalim")
    a.set_xlabel("x0 [m]")
    a.set_ylabel("y0 [m]")
    a.legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_anees(traces: Sequence[EkfTrace], path: Any, title: str = "") -> Any:
    """Monte Carlo average NEES over time with its 95 % band (``len(traces)`` runs)."""
    from slipwmr.plotting import pyplot

    plt = pyplot()

    an = np.mean([tr.nees for tr in traces], axis=0)
    lo, hi = band(NX, len(traces))
    fig, a = plt.subplots(figsize=(7, 3.5))
    t = traces[0].t
    a.semilogy(t[1:], an[1:], lw=0.8, label=f"ANEES, {len(traces)} runs")
    a.axhline(lo, color="r", ls=":")
    a.axhline(hi, color="r", ls=":", label="95 % band")
    a.set_xlabel("t [s]")
    a.set_ylabel("average NEES")
    a.legend(fontsize=8)
    a.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


SENSOR_SETS: dict[str, tuple[str, ...]] = {
    "encoders+gyro": ("encoder", "gyro"),
    "+accelerometer": ("encoder", "gyro", "accel"),
    "+pose": ("encoder", "gyro", "accel", "pose"),
}


def sensor_comparison(mu: float = 0.3, speed: float = 2.0, seeds: Sequence[int] = (0, 1, 2),
                      tuning: EstimatorTuning | None = None) -> dict[str, Any]:
    """Turning with each sensor set: RMS estimation errors, NEES and the controller's result.

    Returns:
        ``{set name: {"rms": ..., "nees_time_avg": ..., "radius_m": [...],
        "f3_over_peak": [...], "mu_at_2s": [...]}}`` (numbers for the report). A set whose
        filter diverges is reported with its error message.
    """
    from dataclasses import replace

    base = tuning or EstimatorTuning()
    out: dict[str, Any] = {}
    for name, ss in SENSOR_SETS.items():
        tn = replace(base, sensors=ss)
        trs, rad, f3, mu2 = [], [], [], []
        try:
            for s in seeds:
                run, tr = simulate_turn(mu, speed, seed=int(s), tuning=tn)
                trs.append(tr)
                rad.append(run.metrics.get("steady_radius_m"))
                f3.append(run.metrics.get("f3_steady_over_peak"))
                mu2.append(float(tr.xhat[int(np.searchsorted(tr.t, 2.0)), I_MU]))
        except (EstimatorDivergedError, DivergenceError) as exc:
            out[name] = {"error": str(exc)}
            continue
        out[name] = {"rms": rms_errors(trs),
                     "nees_time_avg": consistency(trs, 0.05)["nees_time_avg"],
                     "radius_m": rad, "f3_over_peak": f3, "mu_at_2s": mu2}
    return out


def estimator_metrics(tr: EkfTrace, tn: EstimatorTuning) -> dict[str, Any]:
    """The ``estimator`` entry of ``metrics.json`` for one run (JSON-able).

    Tuning, the run's time-averaged NEES and NIS against their bands (one run), RMS errors of
    ``v1, v2, eta_dot, mu`` and of ``F3`` and the slip quantities, and the final ``mu``
    estimate with its standard deviation (so a user sees when it is not informative).
    """
    dq = derived_quantities(tr)
    rms = rms_errors([tr])
    for k, d in dq.items():
        rms[k] = float(np.sqrt(np.mean((d["est"] - d["truth"]) ** 2)))
    return {"kind": "ekf", "tuning": tuning_dict(tn), "consistency": consistency([tr], 0.05),
            "rms": rms, "mu_final": float(tr.xhat[-1, I_MU]),
            "mu_final_std": float(np.sqrt(tr.P[-1, I_MU, I_MU]))}


def monte_carlo_metrics(traces: Sequence[EkfTrace], t_from: float = 0.05) -> dict[str, Any]:
    """``metrics.json["estimator"]["monte_carlo"]``: consistency and RMS errors of N runs.

    ``consistency`` (:func:`consistency`: the run-averaged NEES at each row, time-averaged,
    against the 95 % band of the mean of ``runs x rows`` chi-square(12) values; NIS per
    sensor likewise), the per-state time-averaged normalised squared errors (which states
    are inconsistent), and RMS errors over all runs and rows of ``v1, v2, eta_dot, mu`` and
    of ``F3``, the slip ratios and the slip angle (:func:`derived_quantities`).
    """
    rms = rms_errors(traces)
    dqs = [derived_quantities(tr) for tr in traces]
    for k in ("F3", "sr1", "sr2", "sa"):
        err = np.concatenate([d[k]["est"] - d[k]["truth"] for d in dqs])
        rms[k] = float(np.sqrt(np.mean(err**2)))
    return {"consistency": consistency(traces, t_from), "per_state_nees": per_state(traces,
                                                                                    t_from),
            "rms": rms, "seeds_runs": len(traces)}


def per_state(traces: Sequence[EkfTrace], t_from: float = 0.05) -> dict[str, dict[str, float]]:
    """Per state: the mean over runs and rows of ``e_i^2 / P_ii`` (1 if consistent) and of
    ``e_i / sqrt(P_ii)`` (0 if unbiased)."""
    sel = traces[0].t >= t_from
    e = np.concatenate([(tr.xhat - tr.truth)[sel] for tr in traces])
    sd = np.concatenate([np.sqrt(np.diagonal(tr.P, axis1=1, axis2=2))[sel] for tr in traces])
    z = e / sd
    return {lab: {"z2_mean": float(np.mean(z[:, i] ** 2)), "z_mean": float(np.mean(z[:, i]))}
            for i, lab in enumerate(STATE_LABELS)}
