"""Issue 16, deliverable 2: a nonlinear model-predictive controller (NMPC) for parking
and for turning (:func:`nmpc_turn`, notes at the end).

The controller regulates the robot to the goal pose (the origin, heading 0, at rest). It
knows the **design plant** ``model_design_rhs`` (linear traction of Eq. 8 with both
slips, wheel-speed inputs; loaded from ``generated/``, never retyped) with the
parameters the controller believes: the Sec. 4.1 setup in the ideal world, the robot
world's ``[controller_model]`` (tyre slopes at zero slip, ``eps_v`` of the plant tyre)
in the robot world. It never sees the truth plant of the robot world (Magic Formula
tyres, wheel spin, servo, sensors).

**The optimal-control problem** solved at every sample ``t_k`` (ours), on ``N`` intervals
of the control period ``Ts`` (horizon ``T_h = N Ts``), piecewise-constant wheel speeds::

    min  sum_k Ts [q_pos |p_k|^2 + q_phi phi_k^2 + r_u |u_k|^2] + r_du sum_k |u_k - u_{k-1}|^2
         + w_terminal * sum_i s_i
    s.t. x_0 = x_meas,  x_{k+1} = Radau(x_k, u_k)  (multiple shooting),
         |u_k| <= w_max (wheel-speed bound),  |u_k - u_{k-1}| <= Ts a_max,
         |x_N| <= s  (terminal pose at the goal and at rest, an L1 exact penalty)

* **Discretisation**: each interval is ``substeps`` steps of the L-stable 3-stage Radau
  IIA method (the plant is stiff near rest, rate ~ ``|beta| 2 A / eps_v``); the stage
  equations are constraints of the NLP. The collocation matrix is
  :func:`slipwmr.optimal._radau`'s. The first predicted trajectory is checked against a
  CVODES replay of the emitted plant (``tests/test_nmpc.py``).
* **Torque bound**: the design plant has wheel-speed inputs and no torques; the motors'
  ``tau_max`` enters as a wheel-acceleration bound ``a_max = tau_max / (I_w + m r^2 / 2)``
  (the loaded wheel, pure rolling; ours), a rate bound on the commands.
* **Terminal set**: the goal at rest is an equilibrium of the design plant (``u = 0``);
  the terminal pose and velocities are penalised by an L1 exact penalty (always
  feasible, equal to the hard constraint when ``w_terminal`` exceeds its multiplier),
  so the plan of every sample arrives at the goal within the horizon. A quadratic stage
  cost alone stalls a nonholonomic robot beside the goal (a lateral offset ``e`` costs
  ``~e^2``, the manoeuvre removing it ``~e``).
* **Computation delay**: with ``delay = 1`` (the robot world's ``[control]
  delay_samples``) the command computed at ``t_k`` is applied from ``t_{k+1}``; the
  first interval's input is then fixed to the command in force (the delay is predicted).
* **Warm start**: the previous solution shifted by one interval (last input repeated,
  last state held), multipliers shifted too.

**Solvers** (``solver=``): ``"ipopt"`` (interior point, a full solve per sample, warm
started; the default, measured fastest: see the README's "NMPC" section), ``"sqp"``
(CasADi ``sqpmethod``, Gauss-Newton Hessian: the cost's own, constant; QP solver ``qrqp``
or ``osqp``; a full solve, at most 30 iterations) and ``"rti"`` (the real-time iteration:
one ``sqpmethod`` step, one QP, per sample from the shifted guess, no line search). The
first plan is always a full IPOPT solve before ``t = 0`` (:meth:`Nmpc.initialise`). Every
sample's wall time of the solver call is recorded. A step whose solve fails (IPOPT or
SQP not converged, or the RTI's QP failing) is not silent: the controller applies the
**shifted previous plan** (its next input) and counts the sample in ``status_counts`` /
``fallbacks``; after ``N - 1`` failures in a row, or a failed first plan,
:class:`slipwmr.errors.OptimalControlError`.

**Worlds**: ``"ideal"``: the design plant itself (Sec. 4.1 parameters), state feedback,
integrated with RK4 (:class:`slipwmr.stepper.Stepper`, step below the stiff limit), no
delay. ``"robot"``: the robot world's own blocks (:mod:`slipwmr.world.scenarios`: full
plant with wheel angles, encoders/IMU/motion capture, pass-through estimator, the
wheel-speed PI servo ``robot_servo`` with its torque and speed limits, RK4 sub-steps),
wired by :func:`slipwmr.world.blocks.assemble` around a controller block that holds the
NMPC's command in its state; the loop ticks at the servo rate in compiled windows of one
control period, the NMPC runs in Python between windows. The NMPC reads the pose (motion
capture), ``v1, v2`` (truth + ``velocity_noise``, as every robot-world law) and
``eta_dot`` as the sensors deliver it (0 unless ``lateral_source = "truth"``).

**Tunable gains** (:class:`NmpcGains`): ``horizon_s``, ``q_pos``, ``q_phi``, ``r_u``,
``r_du``, ``w_terminal``; :data:`NMPC_GRID` is the 2 x 3 grid the comparison tunes over.

**Turning** (Sec. 3.2's task, :func:`nmpc_turn`; ours): a *tracking* NMPC around a known
equilibrium, not an economic one (a yaw-rate objective at the tyre's peak took 28-500
IPOPT iterations per sample in a prototype). The reference is the tightest steady circle
at the set speed on the controller's tyre model (:func:`steady_turn_multistart`,
``"peak"``: each tyre at most at its force peak); the prediction model
(:func:`turn_model`) is the body rows of ``model_full_rhs`` with the wheel speeds as
inputs (the servo holds them), ``eps_v = 5 cm/s``; cost and constraints in
:func:`build_turn` (same transcription, warm start, fallback and solvers as parking).
The controller is GIVEN the plant's tyre model (Magic Formula shape and ``mu``, unless
``model_mu``); the ESC law is given ``mu`` only through its gain rule.
"""

from __future__ import annotations

import argparse
import csv
import math
import time
from collections import Counter
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from slipwmr.errors import DivergenceError, InvalidParameterError, OptimalControlError
from slipwmr.params import Setup, Start, check_finite, fmt, require, vector

SETTLE_POS_M = 0.01
SETTLE_PHI_RAD = 0.01
#: success needs the robot inside the tolerance for at least this long before the end [s]
HOLD_S = 3.0
SOLVERS: tuple[str, ...] = ("ipopt", "sqp", "rti")
WORLD_NAMES: tuple[str, ...] = ("ideal", "robot")
DEFAULT_RATE_HZ = 10.0
DEFAULT_T_FINAL = 12.0
#: the ideal world's speed regularisation [m/s] (the robot world's plant tyre value,
#: ``slipwmr.world.run.ROBOT_EPS_V``): at the Sec. 4.1 design value 1e-3 the slip
#: dynamics are not resolved by the 100 ms shooting intervals (the NLP is nearly
#: non-smooth at v = 0) and IPOPT hit its iteration limit within 2 s (measured)
IDEAL_EPS_V = 0.05
#: the comparison's tuning grid: two gains of :class:`NmpcGains`, three values each
NMPC_GRID: dict[str, tuple[float, ...]] = {
    "horizon_s": (1.5, 2.0, 3.0),
    "q_pos": (3.0, 10.0, 30.0),
}


def _gains_from_mapping(cls: Any, gains: Mapping[str, float] | None) -> Any:
    """``cls()`` (a gains dataclass) with ``gains`` by name (unknown names raise)."""
    if not gains:
        return cls()
    known = {f.name for f in fields(cls)}
    bad = sorted(set(gains) - known)
    if bad:
        raise InvalidParameterError(f"unknown NMPC gain(s) {bad}; known: {sorted(known)}")
    vals: dict[str, Any] = {k: (int(v) if k == "substeps" else float(v))
                            for k, v in gains.items()}
    return replace(cls(), **vals)


@dataclass(frozen=True)
class NmpcGains:
    """Tunable weights and horizon of the NMPC (see the module notes for the cost).

    Attributes:
        horizon_s: prediction horizon ``T_h`` [s] (``N = round(T_h / Ts)`` intervals).
        q_pos: stage weight on ``x0^2 + y0^2`` [1/(m^2 s)].
        q_phi: stage weight on ``phi^2`` [1/(rad^2 s)].
        r_u: stage weight on ``th1'^2 + th2'^2`` [s/rad^2].
        r_du: weight on the command steps ``|u_k - u_{k-1}|^2`` [s^2/rad^2].
        w_terminal: L1 penalty on the terminal pose and velocities (per m, rad, m/s)
            outside the terminal box.
        tol_pos, tol_phi: half-widths of the terminal box on ``x0, y0`` [m] and ``phi``
            [rad] (the velocities: 0). A box, not the point: the exact point makes the
            feedback high-gain at the goal (a lateral offset ``e`` needs a heading
            excursion ~ ``e / L`` over a short travel ``L``), and measured with the robot
            world's motion-capture noise (0.5 mm, 1 mrad) the heading then wandered by
            0.027 rad; inside the box only the small stage cost acts.
        park_pos, park_phi: the park mode (ours, like the robot world's terminal phase):
            once the measured ``|x0|, |y0| <= park_pos``, ``|phi| <= park_phi`` and both
            wheel-centre speeds are below 1 cm/s, the command is 0 (the servo holds the
            wheels) until the measured pose leaves twice that box; the NMPC keeps solving
            (its timing and warm start stay current). Measured without it (terminal box
            3 mm): the robot parks at the box's edge and the motion-capture noise moving
            it across the edge drove the heading to 0.0092 rad at 10 Hz, 0.016 rad at
            20 Hz. ``park_pos = 0`` disables it.
        substeps: Radau IIA steps per shooting interval.
    """

    horizon_s: float = 2.0
    q_pos: float = 10.0
    q_phi: float = 2.0
    r_u: float = 1e-3
    r_du: float = 1e-3
    w_terminal: float = 100.0
    tol_pos: float = 3e-3
    tol_phi: float = 3e-3
    park_pos: float = 4e-3
    park_phi: float = 4e-3
    substeps: int = 1

    def __post_init__(self) -> None:
        check_finite(self)
        require(0.1 <= self.horizon_s <= 30.0, "nmpc.horizon_s", self.horizon_s,
                "must lie in [0.1, 30] s")
        for k in ("q_pos", "q_phi", "w_terminal"):
            require(getattr(self, k) > 0, f"nmpc.{k}", getattr(self, k), "must be > 0")
        for k in ("r_u", "r_du", "tol_pos", "tol_phi", "park_pos", "park_phi"):
            require(getattr(self, k) >= 0, f"nmpc.{k}", getattr(self, k), "must be >= 0")
        require(isinstance(self.substeps, int) and 1 <= self.substeps <= 8, "nmpc.substeps",
                self.substeps, "must be an integer in [1, 8]")

    @classmethod
    def from_mapping(cls, gains: Mapping[str, float] | None) -> NmpcGains:
        """Defaults overridden by ``gains`` (unknown names raise)."""
        return _gains_from_mapping(cls, gains)


@dataclass(frozen=True)
class TurnGains:
    """Weights and horizon of the turning NMPC (:func:`build_turn`; ours, measured).

    The cost tracks the steady turn (a known equilibrium), quadratic in the deviation.

    Attributes:
        horizon_s: prediction horizon [s].
        q_eta: stage weight on ``(eta' - eta'_ref)^2`` [1/(m^2 s)] (times ``Ts``).
        q_v: stage weight on ``(v1 - v1_ref)^2 + (v2 - v2_ref)^2`` [1/(m^2 s)].
        r_u: stage weight on ``|u - u_ref|^2`` (wheel speeds) [s/rad^2]. Measured on the
            runs at 1 m/s (20 Hz, both worlds, both solvers): at 0.1 the robot reached
            the reference within 0.2 s and then slid off it onto a circle with the inner
            wheel at -17 rad/s in 3 of 10 runs (the peak is an unstable equilibrium, and
            a 0.5 s plan found leaving it cheaper); at 1.0 all 10 hold it, 0 fallbacks
            (``horizon_s = 1``: 10 of 10 but 2 fallbacks and a 267 ms p99 in one;
            ``q_terminal = 10``: 8 of 10). At 1e-3 the
            inner wheel also settled spinning (slip ratio 1.5, same force) at 2 m/s.
        r_du: weight on the command steps ``|u_k - u_{k-1}|^2`` [s^2/rad^2].
        q_terminal: weight on the terminal deviation (``q_eta, q_v`` scaled by it, no
            time factor) [1].
        substeps: Radau IIA steps per shooting interval.
    """

    horizon_s: float = 0.5
    q_eta: float = 10.0
    q_v: float = 10.0
    r_u: float = 1.0
    r_du: float = 1e-3
    q_terminal: float = 1.0
    substeps: int = 1

    def __post_init__(self) -> None:
        check_finite(self)
        require(0.02 <= self.horizon_s <= 10.0, "nmpc.horizon_s", self.horizon_s,
                "must lie in [0.02, 10] s")
        for k in ("q_eta", "q_v"):
            require(getattr(self, k) > 0, f"nmpc.{k}", getattr(self, k), "must be > 0")
        for k in ("r_u", "r_du", "q_terminal"):
            require(getattr(self, k) >= 0, f"nmpc.{k}", getattr(self, k), "must be >= 0")
        require(isinstance(self.substeps, int) and 1 <= self.substeps <= 8, "nmpc.substeps",
                self.substeps, "must be an integer in [1, 8]")

    @classmethod
    def from_mapping(cls, gains: Mapping[str, float] | None) -> TurnGains:
        """Defaults overridden by ``gains`` (unknown names raise)."""
        return _gains_from_mapping(cls, gains)


@dataclass
class StepResult:
    """One NMPC sample.

    Attributes:
        u: the command [rad/s] (applied now, or from the next sample with a delay).
        status: solver status (``"fallback: ..."`` when the shifted plan was used).
        ok: the solve was accepted.
        solve_time_s: wall time of the solver call.
        iterations: solver iterations.
    """

    u: NDArray[np.float64]
    status: str
    ok: bool
    solve_time_s: float
    iterations: int


@dataclass
class Nmpc:
    """The NMPC (build once with :func:`build`; call :meth:`step` every sample).

    Attributes:
        solver_name: ``ipopt``, ``sqp`` or ``rti``.
        ts: control period [s]; n: intervals; delay: 0 or 1 sample.
        p_model: the design plant's parameter vector the controller believes.
        w_max: wheel-speed bound [rad/s]; du_max: command step bound per sample [rad/s].
        gains: the weights.
    """

    solver_name: str
    ts: float
    n: int
    delay: int
    p_model: NDArray[np.float64]
    w_max: float
    du_max: float
    gains: NmpcGains | TurnGains
    solver: Any = None
    nw: int = 0
    idx_x: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    idx_u: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    idx_k: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    lbw: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    ubw: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    lbg: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    ubg: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    w0: NDArray[np.float64] | None = None
    lam_x: NDArray[np.float64] | None = None
    lam_g: NDArray[np.float64] | None = None
    u_prev: NDArray[np.float64] = field(default_factory=lambda: np.zeros(2))
    fails_in_row: int = 0
    init_solver: Any = None
    plan_u: NDArray[np.float64] | None = None
    first: dict[str, Any] | None = None
    init_record: dict[str, Any] | None = None
    idx_gint: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    _unshifted: bool = False
    parked: bool = False
    #: ``"park"`` (state ``[x0, y0, phi, eta', v1, v2]``, heading wrapped, park mode) or
    #: ``"turn"`` (state ``[eta', v1, v2]``; ``p_model`` = reference state and input, then
    #: the full plant's ``p``: see :func:`build_turn`)
    task: str = "park"

    # --- warm start ----------------------------------------------------------------

    def _shift(self, w: NDArray[np.float64]) -> NDArray[np.float64]:
        out = w.copy()
        for part in (self.idx_x, self.idx_u, self.idx_k):
            a = w[part]
            a_shift = np.concatenate([a[1:], a[-1:]], axis=0)
            out[part] = a_shift
        return out

    def _shift_g(self, lam: NDArray[np.float64]) -> NDArray[np.float64]:
        out = lam.copy()
        a = lam[self.idx_gint]
        out[self.idx_gint] = np.concatenate([a[1:], a[-1:]], axis=0)
        return out

    def _guess(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """A pure-rolling path over the horizon (:func:`slipwmr.optimal._kinematic_guess`);
        turning: the states blended linearly from ``x`` to the reference, the reference
        input throughout."""
        if self.task == "turn":
            z_ref, u_ref = self.p_model[:3], self.p_model[3:5]
            lam = np.linspace(0.0, 1.0, self.n + 1)[:, None]
            xs_t = (1 - lam) * x[None, :] + lam * z_ref[None, :]
            w = np.zeros(self.nw)
            w[self.idx_x] = xs_t
            w[self.idx_u] = np.tile(np.clip(u_ref, -self.w_max, self.w_max), (self.n, 1))
            w[self.idx_k] = np.repeat(xs_t[1:], 3 * self.gains.substeps, axis=0).reshape(
                self.idx_k.shape)
            return w
        from slipwmr import generated as gen
        from slipwmr.optimal import _kinematic_guess
        from slipwmr.params import RobotParams

        lab = list(gen.describe("model_design_rhs").input("p").labels)
        rb = RobotParams(**{k: float(self.p_model[lab.index(k)])
                            for k in ("m", "I", "I_w", "b", "d", "r")})
        xs8, _, _ = _kinematic_guess(x, self.n, rb, rb.r * self.w_max, self.n * self.ts)
        xs = xs8[:6]  # the design state (the guess also carries the OCP's wheel speeds)
        us = np.zeros((2, self.n))  # interval k's wheel speeds: those of node k+1 / r
        us[:, :-1] = xs[4:6, 1:self.n] / rb.r
        w = np.zeros(self.nw)
        w[self.idx_x] = xs.T
        w[self.idx_u] = np.clip(us.T, -self.w_max, self.w_max)
        w[self.idx_k] = np.repeat(xs.T[1:], 3 * self.gains.substeps, axis=0).reshape(
            self.idx_k.shape)
        return w

    def initialise(self, x_meas: NDArray[np.float64]) -> dict[str, Any]:
        """The first plan, before the run starts (the robot at rest): IPOPT from a
        pure-rolling guess, up to ``init_max_iter`` (3,000) iterations, whatever the
        per-sample solver (its time is recorded apart, in ``init_record``).

        Returns:
            Its record (status, iterations, wall time), also kept in ``init_record``.

        Raises:
            OptimalControlError: IPOPT did not solve it.
        """
        from slipwmr.optimal import SUCCESS

        x = np.asarray(x_meas, float).ravel().copy()
        if self.task == "park":
            x[2] = math.atan2(math.sin(x[2]), math.cos(x[2]))
        lbw, ubw = self.lbw.copy(), self.ubw.copy()
        if self.delay:
            lbw[self.idx_u[0]] = ubw[self.idx_u[0]] = self.u_prev
        t0 = time.perf_counter()
        sol = self.init_solver(x0=self._guess(x), lbx=lbw, ubx=ubw, lbg=self.lbg,
                               ubg=self.ubg, p=np.concatenate([x, self.u_prev, self.p_model]))
        wall = time.perf_counter() - t0
        st = self.init_solver.stats()
        status = str(st.get("return_status", "unknown"))
        rec = {"solver": "ipopt", "status": status, "iterations": int(st.get("iter_count", 0)),
               "solve_time_s": wall}
        if status not in SUCCESS:
            raise OptimalControlError(f"NMPC: the initial plan failed (IPOPT status {status}, "
                                      f"{rec['iterations']} iterations)", status=status,
                                      stats=rec)
        self.w0 = np.asarray(sol["x"]).ravel()
        self.lam_x = np.asarray(sol["lam_x"]).ravel()
        self.lam_g = np.asarray(sol["lam_g"]).ravel()
        self.plan_u = self.w0[self.idx_u]
        self.init_record = rec
        self._unshifted = True
        return rec

    # --- one sample ------------------------------------------------------------------

    def step(self, x_meas: NDArray[np.float64]) -> StepResult:
        """Solve from the measured design-plant state ``[x0, y0, phi, eta', v1, v2]``.

        Returns:
            The command and the solve's record (a failed solve falls back to the shifted
            plan; see the module notes).

        Raises:
            OptimalControlError: the first solve failed, or ``n - 1`` in a row did.
        """
        x = np.asarray(x_meas, float).ravel().copy()
        park = self.task == "park"
        if park:
            x[2] = math.atan2(math.sin(x[2]), math.cos(x[2]))
        if self.w0 is None:
            self.initialise(x)
        assert self.w0 is not None
        if self._unshifted:  # the initial plan starts at this very sample
            w0 = self.w0.copy()
            lam_x, lam_g = self.lam_x, self.lam_g
            self._unshifted = False
        else:
            w0 = self._shift(self.w0)
            # keep the warm start on the measured branch of the heading
            if park:
                ph = w0[self.idx_x[:, 2]]
                w0[self.idx_x[:, 2]] = ph - 2 * math.pi * round((ph[0] - x[2]) / (2 * math.pi))
            w0[self.idx_x[0]] = x
            lam_x = None if self.lam_x is None else self._shift(self.lam_x)
            lam_g = None if self.lam_g is None else self._shift_g(self.lam_g)
        lbw, ubw = self.lbw.copy(), self.ubw.copy()
        if self.delay:  # the first interval runs on the command already in force
            lbw[self.idx_u[0]] = ubw[self.idx_u[0]] = self.u_prev
        par = np.concatenate([x, self.u_prev, self.p_model])
        args: dict[str, Any] = {"x0": w0, "lbx": lbw, "ubx": ubw, "lbg": self.lbg,
                                "ubg": self.ubg, "p": par}
        if lam_x is not None and lam_g is not None:
            args["lam_x0"], args["lam_g0"] = lam_x, lam_g
        t0 = time.perf_counter()
        sol = self.solver(**args)
        wall = time.perf_counter() - t0
        st = self.solver.stats()
        status = str(st.get("return_status", "unknown"))
        iters = int(st.get("iter_count", 0))
        wv = np.asarray(sol["x"]).ravel()
        ok = bool(st.get("success", False)) and bool(np.all(np.isfinite(wv)))
        if self.solver_name == "rti":  # one SQP step by design: accept unless the QP failed
            ok = status in ("Maximum_Iterations_Exceeded", "Solve_Succeeded") and bool(
                np.all(np.isfinite(wv)))
            if status == "Maximum_Iterations_Exceeded":  # sqpmethod's word for "one step"
                status = "RTI_step"
        elif self.solver_name == "ipopt":
            from slipwmr.optimal import SUCCESS

            ok = ok and status in SUCCESS
        k_cmd = 1 if self.delay else 0
        if ok:
            self.w0 = wv
            self.lam_x = np.asarray(sol["lam_x"]).ravel()
            self.lam_g = np.asarray(sol["lam_g"]).ravel()
            self.fails_in_row = 0
            self.plan_u = wv[self.idx_u]
            u = self.plan_u[k_cmd].copy()
            if self.first is None:
                self.first = {"x": wv[self.idx_x].copy(), "u": wv[self.idx_u].copy(),
                              "p": self.p_model.copy(), "ts": self.ts}
        else:
            if self.plan_u is None:
                raise OptimalControlError(
                    f"NMPC ({self.solver_name}): the first solve failed (status {status}, "
                    f"{iters} iterations)", status=status, stats={"iter_count": iters})
            self.fails_in_row += 1
            if self.fails_in_row >= self.n - 1:
                raise OptimalControlError(
                    f"NMPC ({self.solver_name}): {self.fails_in_row} solves failed in a row "
                    f"(last status {status}); the shifted plan is used up", status=status,
                    stats={"iter_count": iters})
            self.plan_u = np.concatenate([self.plan_u[1:], self.plan_u[-1:]], axis=0)
            u = self.plan_u[k_cmd].copy()
            if self.w0 is not None:
                self.w0 = self._shift(self.w0)
            status = f"fallback: {status}"
        u = np.clip(u, -self.w_max, self.w_max)
        q = self.gains
        if park and isinstance(q, NmpcGains) and q.park_pos > 0:
            f = 2.0 if self.parked else 1.0
            inside = (max(abs(x[0]), abs(x[1])) <= f * q.park_pos and abs(x[2]) <= f * q.park_phi)
            self.parked = inside and (self.parked or max(abs(x[4]), abs(x[5])) < 0.01)
            if self.parked:
                u = np.zeros(2)
                status = f"parked ({status})"
        # the command in force during the next solve's first interval (with a delay), and
        # the reference of its command-step cost and bound (either way)
        self.u_prev = u.copy()
        return StepResult(u, status, ok, wall, iters)


def build(p_model: NDArray[np.float64], ts: float, gains: NmpcGains | None = None, *,
          solver: str = "ipopt", delay: int = 0, w_max: float = 60.0,
          du_max: float = math.inf, qpsol: str = "qrqp", max_iter: int | None = None,
          init_max_iter: int = 3000) -> Nmpc:
    """Build the NMPC's NLP on ``model_design_rhs`` and its solver.

    Args:
        p_model: the design plant's ``p`` (labels of ``model_design_rhs``).
        ts: control period [s] (= the shooting interval).
        gains: weights and horizon (default :class:`NmpcGains`).
        solver: ``ipopt``, ``sqp`` or ``rti``.
        delay: 0 or 1 sample of computation delay.
        w_max: wheel-speed bound [rad/s].
        du_max: bound on the command step per sample [rad/s].
        qpsol: the QP solver of ``sqp`` / ``rti`` (``qrqp`` or ``osqp``).
        max_iter: iteration limit per sample (default 100 IPOPT, 30 SQP; RTI: 1).
        init_max_iter: IPOPT's iteration limit for the first plan.

    Raises:
        InvalidParameterError: a bad solver name, period or delay.
    """
    import casadi as ca

    from slipwmr import generated as gen

    gains = gains or NmpcGains()
    n = _check_build(solver, ts, delay, qpsol, gains.horizon_s)
    require(math.isfinite(w_max) and w_max > 0, "w_max", w_max, "must be > 0")
    rhs = gen.load("model_design_rhs")
    nx, nu, npm = rhs.numel_in(0), rhs.numel_in(1), rhs.numel_in(2)
    m_sub = gains.substeps
    par = ca.SX.sym("par", nx + nu + npm)
    xm, up, pm = par[:nx], par[nx:nx + nu], par[nx + nu:]
    h = ts / m_sub
    w_parts: list[Any] = []
    g: list[Any] = []
    lbg: list[float] = []
    ubg: list[float] = []
    cost = ca.SX(0)
    idx_x, idx_u, idx_k = [], [], []
    off = 0

    def var(name: str, size: int) -> tuple[Any, list[int]]:
        nonlocal off
        v = ca.SX.sym(name, size)
        w_parts.append(v)
        ids = list(range(off, off + size))
        off += size
        return v, ids

    xk, ids = var("x0", nx)
    idx_x.append(ids)
    g.append(xk - xm)
    lbg += [0.0] * nx
    ubg += [0.0] * nx
    u_last = up
    q = gains
    lbw: list[float] = [-math.inf] * nx
    ubw: list[float] = [math.inf] * nx
    idx_g = []
    for k in range(n):
        g_start = len(lbg)
        uk, ids = var(f"u{k}", nu)
        idx_u.append(ids)
        lbw += [-w_max] * nu
        ubw += [w_max] * nu
        stage, ids = var(f"K{k}", nx * 3 * m_sub)
        idx_k.append(ids)
        lbw += [-math.inf] * (nx * 3 * m_sub)
        ubw += [math.inf] * (nx * 3 * m_sub)
        start, rows = _radau_interval(rhs, xk, stage, uk, pm, h, m_sub)
        g += rows
        lbg += [0.0] * (nx * 3 * m_sub)
        ubg += [0.0] * (nx * 3 * m_sub)
        cost += ts * (q.q_pos * (xk[0] ** 2 + xk[1] ** 2) + q.q_phi * xk[2] ** 2
                      + q.r_u * ca.sumsqr(uk))
        cost += q.r_du * ca.sumsqr(uk - u_last)
        if math.isfinite(du_max):
            g.append(uk - u_last)
            lbg += [-du_max] * nu
            ubg += [du_max] * nu
        u_last = uk
        xk, ids = var(f"x{k + 1}", nx)
        idx_x.append(ids)
        lbw += [-math.inf] * nx
        ubw += [math.inf] * nx
        g.append(start - xk)
        lbg += [0.0] * nx
        ubg += [0.0] * nx
        idx_g.append(list(range(g_start, len(lbg))))
    s_t, _ = var("s_terminal", nx)
    lbw += [0.0] * nx
    ubw += [math.inf] * nx
    g.append(xk - s_t)
    g.append(xk + s_t)
    tol = [q.tol_pos, q.tol_pos, q.tol_phi] + [0.0] * (nx - 3)
    lbg += [-math.inf] * nx + [-v for v in tol]
    ubg += tol + [math.inf] * nx
    cost += q.w_terminal * ca.sum1(s_t)
    wv = ca.vertcat(*w_parts)
    nlp = {"x": wv, "f": cost, "g": ca.vertcat(*g), "p": par}
    init = ca.nlpsol("nmpc_init", "ipopt", nlp, _ipopt_opts(init_max_iter))
    if solver == "ipopt":
        nlpsolver = ca.nlpsol("nmpc", "ipopt", nlp, _ipopt_opts(max_iter or 100, warm=True))
    else:
        # Gauss-Newton: the cost is quadratic (plus the linear slack term), so its exact
        # Hessian is constant; the constraints' curvature is left out, so every QP is
        # convex
        lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", nlp["g"].numel())
        hess = ca.hessian(cost, wv)[0]
        hfun = ca.Function("nmpc_gn_hess", [wv, par, lam_f, lam_g], [lam_f * hess],
                           ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
        nlpsolver = ca.nlpsol("nmpc", "sqpmethod", nlp,
                              {**_sqp_opts(solver, qpsol, max_iter), "hess_lag": hfun})
    return Nmpc(solver, ts, n, delay, np.asarray(p_model, float), w_max, du_max, gains,
                nlpsolver, off, np.array(idx_x), np.array(idx_u), np.array(idx_k),
                np.array(lbw), np.array(ubw), np.array(lbg), np.array(ubg), init_solver=init,
                idx_gint=np.array(idx_g))


def turn_model() -> Any:
    """The turning NMPC's prediction model ``(z, u, p) -> z'``: the body-frame rows
    ``[eta'', v1', v2']`` of the emitted ``model_full_rhs`` (Magic Formula tyres) with the
    wheel speeds ``u = [th1', th2']`` as inputs (the servo holds them). Those rows do not
    read the torques nor the pose (checked in ``tests/test_nmpc.py``), so nothing is
    dropped but the wheels' own dynamics, which the servo takes over."""
    import casadi as ca

    from slipwmr import generated as gen

    rhs = gen.load("model_full_rhs")
    z, u, p = ca.SX.sym("z", 3), ca.SX.sym("u", 2), ca.SX.sym("p", rhs.numel_in(2))
    xd = rhs(ca.vertcat(ca.SX.zeros(3), z, u), ca.SX.zeros(2), p)
    return ca.Function("turn_model", [z, u, p], [xd[3:6]], ["z", "u", "p"], ["zdot"])


def turn_plant() -> Any:
    """The ideal world's turning plant ``(x, u, p) -> x'``: ``model_full_rhs``'s rows
    ``[x0, y0, phi, eta', v1, v2]`` with the wheel speeds as inputs (as :func:`turn_model`
    plus the pose)."""
    import casadi as ca

    from slipwmr import generated as gen

    rhs = gen.load("model_full_rhs")
    x, u, p = ca.SX.sym("x", 6), ca.SX.sym("u", 2), ca.SX.sym("p", rhs.numel_in(2))
    xd = rhs(ca.vertcat(x, u), ca.SX.zeros(2), p)
    return ca.Function("turn_plant", [x, u, p], [xd[:6]], ["x", "u", "p"], ["xdot"])


def build_turn(p_full: NDArray[np.float64], z_ref: NDArray[np.float64],
               u_ref: NDArray[np.float64], ts: float, gains: TurnGains | None = None, *,
               solver: str = "ipopt", delay: int = 0, w_max: float = 60.0,
               du_max: float = math.inf, qpsol: str = "qrqp", max_iter: int | None = None,
               init_max_iter: int = 3000) -> Nmpc:
    """Build the turning NMPC (a tracking NMPC around a steady turn).

    On ``N = horizon / Ts`` intervals of :func:`turn_model` (multiple shooting, Radau IIA,
    as :func:`build`)::

        min  sum_k Ts [q_eta (eta'_k - eta'_ref)^2 + q_v |v_k - v_ref|^2
                       + r_u |u_k - u_ref|^2] + r_du sum_k |u_k - u_{k-1}|^2
             + q_terminal [q_eta (eta'_N - eta'_ref)^2 + q_v |v_N - v_ref|^2]
        s.t. z_0 = z_meas, |u_k| <= w_max, |u_k - u_{k-1}| <= du_max

    Args:
        p_full: ``model_full_rhs``'s ``p`` the controller believes (its tyre).
        z_ref, u_ref: the reference equilibrium ``[eta', v1, v2]`` and wheel speeds.
        ts, gains, solver, delay, w_max, du_max, qpsol, max_iter, init_max_iter: as
            :func:`build`.

    Raises:
        InvalidParameterError: a bad solver name, period or delay.
    """
    import casadi as ca

    gains = gains or TurnGains()
    n = _check_build(solver, ts, delay, qpsol, gains.horizon_s)
    f = turn_model()
    nx, nu, npm = 3, 2, f.numel_in(2)
    m_sub = gains.substeps
    par = ca.SX.sym("par", nx + nu + nx + nu + npm)
    xm, up = par[:nx], par[nx:nx + nu]
    zr, ur, pm = par[nx + nu:2 * nx + nu], par[2 * nx + nu:2 * nx + 2 * nu], par[2 * (nx + nu):]
    q = gains
    wq = ca.vertcat(q.q_eta, q.q_v, q.q_v)
    h = ts / m_sub
    parts: list[Any] = []
    g: list[Any] = []
    idx_x, idx_u, idx_k, idx_g = [], [], [], []
    lbw: list[float] = []
    ubw: list[float] = []
    nrow = 0

    def var(name: str, size: int, lo: float, hi: float) -> tuple[Any, list[int]]:
        v = ca.SX.sym(name, size)
        ids = list(range(len(lbw), len(lbw) + size))
        parts.append(v)
        lbw.extend([lo] * size)
        ubw.extend([hi] * size)
        return v, ids

    xk, ids = var("z0", nx, -math.inf, math.inf)
    idx_x.append(ids)
    g.append(xk - xm)
    lbg, ubg = [0.0] * nx, [0.0] * nx
    cost = ca.SX(0)
    u_last = up
    for k in range(n):
        g0 = len(lbg)
        uk, ids = var(f"u{k}", nu, -w_max, w_max)
        idx_u.append(ids)
        stage, ids = var(f"K{k}", nx * 3 * m_sub, -math.inf, math.inf)
        idx_k.append(ids)
        end, rows = _radau_interval(f, xk, stage, uk, pm, h, m_sub)
        g += rows
        lbg += [0.0] * (nx * 3 * m_sub)
        ubg += [0.0] * (nx * 3 * m_sub)
        cost += ts * (ca.dot(wq, (xk - zr) ** 2) + q.r_u * ca.sumsqr(uk - ur))
        cost += q.r_du * ca.sumsqr(uk - u_last)
        if math.isfinite(du_max):
            g.append(uk - u_last)
            lbg += [-du_max] * nu
            ubg += [du_max] * nu
        u_last = uk
        xk, ids = var(f"z{k + 1}", nx, -math.inf, math.inf)
        idx_x.append(ids)
        g.append(end - xk)
        lbg += [0.0] * nx
        ubg += [0.0] * nx
        idx_g.append(list(range(g0, len(lbg))))
    cost += q.q_terminal * ca.dot(wq, (xk - zr) ** 2)
    nrow = len(lbg)
    wv = ca.vertcat(*parts)
    nlp = {"x": wv, "f": cost, "g": ca.vertcat(*g), "p": par}
    assert nlp["g"].numel() == nrow
    init = ca.nlpsol("nmpc_turn_init", "ipopt", nlp, _ipopt_opts(init_max_iter))
    if solver == "ipopt":
        nlpsolver = ca.nlpsol("nmpc_turn", "ipopt", nlp, _ipopt_opts(max_iter or 100, warm=True))
    else:  # Gauss-Newton (the cost is quadratic: its Hessian is constant), as build
        lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", nrow)
        hess = ca.hessian(cost, wv)[0]
        hfun = ca.Function("nmpc_turn_gn_hess", [wv, par, lam_f, lam_g], [lam_f * hess],
                           ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
        nlpsolver = ca.nlpsol("nmpc_turn", "sqpmethod", nlp,
                              {**_sqp_opts(solver, qpsol, max_iter), "hess_lag": hfun})
    p_ext = np.concatenate([np.asarray(z_ref, float), np.asarray(u_ref, float),
                            np.asarray(p_full, float)])
    ctl = Nmpc(solver, ts, n, delay, p_ext, w_max, du_max, gains, nlpsolver, len(lbw),
               np.array(idx_x), np.array(idx_u), np.array(idx_k), np.array(lbw),
               np.array(ubw), np.array(lbg), np.array(ubg), init_solver=init,
               idx_gint=np.array(idx_g), task="turn")
    return ctl


def _radau_interval(rhs: Any, x_start: Any, stage: Any, uk: Any, pm: Any, h: float,
                    m_sub: int) -> tuple[Any, list[Any]]:
    """One shooting interval: ``m_sub`` Radau IIA steps of ``rhs(x, u, p)`` from
    ``x_start`` on the stage values ``stage`` (``nx * 3 * m_sub``, step by step).

    Returns:
        The interval's end state and its stage equations (each ``= 0``).
    """
    from slipwmr.optimal import _radau

    _, c = _radau()
    nx = x_start.numel()
    rows = []
    start = x_start
    for s in range(m_sub):
        pts = [start] + [stage[nx * (3 * s + j): nx * (3 * s + j + 1)] for j in range(3)]
        for j in range(1, 4):
            xp = sum(c[r, j] * pts[r] for r in range(4))
            rows.append(h * rhs(pts[j], uk, pm) - xp)
        start = pts[3]
    return start, rows


def _ipopt_opts(max_iter: int, warm: bool = False) -> dict[str, Any]:
    opts: dict[str, Any] = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                            "ipopt.max_iter": max_iter, "ipopt.tol": 1e-6,
                            "ipopt.fixed_variable_treatment": "make_constraint"}
    if warm:
        # measured on the robot world's Sec. 4.1 run: mu_init 1e-3 and tol 1e-6 took 9-14
        # iterations per warm-started sample, mu_init 1e-5 and tol 1e-4 take 2-5
        opts.update({"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-5,
                     "ipopt.tol": 1e-4, "ipopt.warm_start_bound_push": 1e-6,
                     "ipopt.warm_start_mult_bound_push": 1e-6})
    return opts


#: OSQP's settings in ``sqp`` / ``rti``. The QPs are ill-conditioned (the stiff slip
#: rows); measured in the robot world (Sec. 4.1 start, 10 Hz, RTI): its time follows the
#: iteration cap (1e-6 with polish, OSQP's default cap 4,000: median 143 ms; cap 200:
#: 10 ms, but the robot did not settle, 0.024 rad at 8 s; cap 1,000: settles, 3.70 s,
#: at 25 ms median)
OSQP_OPTIONS: dict[str, Any] = {"osqp.eps_abs": 1e-4, "osqp.eps_rel": 1e-4,
                                "osqp.polish": False, "osqp.max_iter": 1000}
#: ``sqpmethod``'s primal and dual tolerances (IPOPT's ``tol`` is 1e-4 too)
SQP_TOL = 1e-4


def _sqp_opts(solver: str, qpsol: str, max_iter: int | None = None) -> dict[str, Any]:
    qp_opts: dict[str, Any] = ({"print_iter": False, "print_header": False,
                                "print_info": False, "error_on_fail": False}
                               if qpsol == "qrqp" else
                               {"osqp.verbose": False, "error_on_fail": False,
                                "warm_start_primal": True, "warm_start_dual": True,
                                **OSQP_OPTIONS})
    tol = SQP_TOL
    return {"qpsol": qpsol, "print_time": False, "print_header": False,
            "print_iteration": False, "print_status": False, "error_on_fail": False,
            "qpsol_options": qp_opts, "max_iter": 1 if solver == "rti" else (max_iter or 30),
            "tol_pr": tol, "tol_du": tol,
            **({"max_iter_ls": 0} if solver == "rti" else {})}


# --- worlds ------------------------------------------------------------------------------


@dataclass
class Trace:
    """A closed-loop NMPC run, per servo tick (robot) or integration step (ideal).

    Attributes:
        t: times [s]; x: plant states ``(n, nx)`` with ``labels``; u_wheel: wheel speeds
            ``th1', th2'`` [rad/s] (the plant's in the robot world, the inputs in the
            ideal world); cmd: the NMPC command in force [rad/s]; tau: applied torques
            [N m] (robot world; NaN in the ideal world).
        samples: per control sample ``t``, ``solve_time_s``, ``status``, ``iterations``.
        info: world, rates, substeps, parameters.
    """

    t: NDArray[np.float64]
    x: NDArray[np.float64]
    labels: tuple[str, ...]
    u_wheel: NDArray[np.float64]
    cmd: NDArray[np.float64]
    tau: NDArray[np.float64]
    samples: list[dict[str, Any]]
    info: dict[str, Any]


def _check_build(solver: str, ts: float, delay: int, qpsol: str, horizon_s: float) -> int:
    """The options both NMPC builders share; returns the shooting intervals ``N``.

    Raises:
        InvalidParameterError: a bad solver name, period, delay or horizon.
    """
    require(solver in SOLVERS, "solver", solver, f"must be one of {list(SOLVERS)}")
    require(math.isfinite(ts) and 1e-3 <= ts <= 1.0, "ts", ts, "must lie in [1 ms, 1 s]")
    require(delay in (0, 1), "delay", delay, "must be 0 or 1")
    require(qpsol in ("qrqp", "osqp"), "qpsol", qpsol, "must be 'qrqp' or 'osqp'")
    n = max(2, round(horizon_s / ts))
    require(n <= 200, "nmpc.horizon_s", horizon_s,
            f"gives {n} intervals at Ts = {fmt(ts)} s (at most 200)")
    return int(n)


def _check_run(rate_hz: float, t_final: float) -> int:
    require(math.isfinite(rate_hz) and 1.0 <= rate_hz <= 200.0, "rate_hz", rate_hz,
            "must lie in [1, 200] Hz")
    require(math.isfinite(t_final) and 0 < t_final <= 600.0, "t_final", t_final,
            "must lie in (0, 600] s")
    n = t_final * rate_hz
    require(abs(n - round(n)) < 1e-6 * max(1.0, n) and round(n) >= 1, "t_final", t_final,
            f"must be a multiple of the control period 1/rate = {fmt(1 / rate_hz)} s")
    return int(round(n))


def _diverged(x: NDArray[np.float64], labels: tuple[str, ...]) -> str | None:
    from slipwmr.regulation import BOUNDS

    if not np.all(np.isfinite(x)):
        return "non-finite state"
    for i, lab in enumerate(labels):
        if lab in BOUNDS:
            lo, hi = BOUNDS[lab]
            if not lo <= x[i] <= hi:
                return f"{lab} = {x[i]:.4g} left [{lo:g}, {hi:g}]"
    return None


def run_ideal(start: Start, setup: Setup, gains: NmpcGains, *, rate_hz: float,
              t_final: float, solver: str = "ipopt", qpsol: str = "qrqp",
              w_max: float | None = None) -> Trace:
    """The NMPC on the design plant itself (state feedback, no delay, no noise).

    The plant is ``model_design_rhs`` with the setup's parameters, integrated by RK4
    (:class:`slipwmr.stepper.Stepper`) with steps below its stiff limit
    (:func:`slipwmr.regulation.stiff_rate`, ``h rate <= 2``), inputs held over each
    control period; the NMPC's model is the same plant (it knows it exactly).
    """
    from slipwmr.optimal import Bounds, design_params
    from slipwmr.regulation import stiff_rate
    from slipwmr.stepper import Stepper

    n_samples = _check_run(rate_hz, t_final)
    ts = 1.0 / rate_hz
    b = Bounds.robot_world()
    w_max = b.w_max if w_max is None else w_max
    p = design_params(setup)
    rb = setup.robot
    a_max = b.tau_max / (rb.I_w + rb.m * rb.r**2 / 2)
    ctl = build(p, ts, gains, solver=solver, delay=0, w_max=w_max, du_max=a_max * ts,
                qpsol=qpsol)
    n_rec = max(1, round(ts / 0.005))  # rows every <= 5 ms
    h_rec = ts / n_rec
    sub = max(1, math.ceil(stiff_rate(setup, "baseline") * h_rec / 2.0))
    stepper = Stepper("model_design_rhs", h_rec, sub, params=p)
    labels = tuple(stepper.labels["x"])
    x = start.state()
    ts_, xs_, us_, cs_ = [0.0], [x.copy()], [], []
    samples: list[dict[str, Any]] = []
    for k in range(n_samples):
        r = ctl.step(x)
        samples.append({"t": k * ts, "solve_time_s": r.solve_time_s, "status": r.status,
                        "iterations": r.iterations})
        for j in range(n_rec):
            us_.append(r.u.copy())
            cs_.append(r.u.copy())
            x = stepper.step(x, r.u)
            ts_.append(k * ts + (j + 1) * h_rec)
            xs_.append(x.copy())
        why = _diverged(x, labels)
        if why:
            raise DivergenceError(f"NMPC ideal world diverged at t = {ts_[-1]:.3f} s: {why}",
                                  t=ts_[-1], state=x)
    us_.append(us_[-1])
    cs_.append(cs_[-1])
    u_arr = np.array(us_)
    return Trace(np.array(ts_), np.array(xs_), labels, u_arr, np.array(cs_),
                 np.full_like(u_arr, np.nan), samples,
                 {"world": "ideal", "control_rate_hz": rate_hz, "delay_samples": 0,
                  "rk4_step_s": h_rec / sub, "plant": "model_design_rhs",
                  "plant_params": dict(zip(
                      _design_labels(), p.tolist(), strict=True)),
                  "model_params": dict(zip(_design_labels(), p.tolist(), strict=True)),
                  "w_max_rad_s": w_max, "du_max_rad_s_per_sample": a_max * ts,
                  "intervals": ctl.n, "init": ctl.init_record, "first_plan": ctl.first})


def _design_labels() -> tuple[str, ...]:
    from slipwmr import generated as gen

    return tuple(gen.describe("model_design_rhs").input("p").labels)


def _hold_block() -> Any:
    """The controller block of the robot-world loop: the NMPC's command, held in its state
    (the Python loop writes the command into the state between windows)."""
    import casadi as ca

    from slipwmr.world.blocks import Block

    xhat, xk, p = ca.SX.sym("xhat", 8), ca.SX.sym("xk", 2), ca.SX.sym("p_ctl", 0)
    fn = ca.Function("controller", [xhat, xk, p], [xk, xk], ["xhat", "xk", "p_ctl"],
                     ["cmd", "xk_next"])
    return Block("controller", fn, np.zeros(0), np.zeros(2), ("w_cmd1", "w_cmd2"),
                 ("rad/s", "rad/s"), ("w_ref1", "w_ref2"), ("rad/s", "rad/s"),
                 doc="NMPC wheel-speed command, held between samples (set by the Python loop)")


def robot_world_loop(start: Start | None, rate_hz: float, world: Any = None,
                     robot_cfg: Any = None, x0: NDArray[np.float64] | None = None,
                     substeps: int | None = None) -> tuple[Any, dict[str, Any]]:
    """The robot world's blocks around the NMPC's hold block, wired by ``assemble``.

    Plant ``full_plant``, ``robot_sensors``, ``pass_through_estimator``,
    ``wheel_speed_servo`` (the NMPC commands wheel speeds, whatever ``actuators.drive``
    says: that key chooses the sigma-process law's drive), RK4 sub-steps from the
    world's stiff-rate rule (:func:`slipwmr.world.scenarios.substeps_for`) unless
    ``substeps`` is given. The plant starts at rest at ``start``, or at ``x0`` (its full
    state ``[x0, y0, phi, eta', v1, v2, th1', th2', th1, th2]``).

    Raises:
        InvalidParameterError: ``control.mode = "continuous"``, a rate that does not
            divide the servo rate, an unstable servo.

    Returns:
        The :class:`slipwmr.world.blocks.WorldLoop` and a description (controller model,
        ticks per sample, substeps, the plant's initial state).
    """
    from slipwmr.world import scenarios as sc
    from slipwmr.world.blocks import assemble
    from slipwmr.world.run import RobotRegulation, plant_and_model

    cfg = (robot_cfg or RobotRegulation()).resolved()
    w = world or cfg.world
    require(w.control.mode == "sampled", "control.mode", w.control.mode,
            "the NMPC runs sampled only (its solver cannot sit inside the RK4 stages)")
    w = replace(w, control=replace(w.control, rate_hz=rate_hz))
    n_c, n_m = w.check(cfg.robot, rate_hz)
    p_full, model, rate, sub = plant_and_model(cfg, w)
    sub = sub if substeps is None else int(substeps)
    if x0 is None:
        x0 = np.array([*(start or Start()).state(), 0.0, 0.0, 0.0, 0.0])
    loop = assemble(sc.full_plant(p_full), sc.wheel_speed_servo(w), _hold_block(),
                    sc.pass_through_estimator(), sc.robot_sensors(w, p_full, n_m, x0),
                    ts=w.actuators.ts, substeps=sub, name="world_nmpc")
    return loop, {"controller_model": model, "n_control_ticks": n_c, "n_mocap_ticks": n_m,
                  "substeps": sub, "x0": x0, "world": w, "robot": cfg.robot,
                  "tyre": cfg.tyre, "stiff_rate_1_s": rate}


def _window_functions(loop: Any, n_c: int) -> tuple[Any, Any]:
    """Compiled ``measure(z, w, P) -> y`` and ``window(z, W, P) -> (Z, rows)``: one tick's
    sensor reading, and ``n_c`` ticks of :attr:`WorldLoop.tick` (the world's own wiring)."""
    import casadi as ca

    from slipwmr.engine import compile_functions

    nx, nxd, nw, nP = loop.nx, loop.nxd, loop.nw, loop.P.size
    nu = len(loop.labels["u"])
    z, w, t, P = ca.SX.sym("z", nx + nxd), ca.SX.sym("w", nw), ca.SX.sym("t"), ca.SX.sym(
        "P", nP)
    x1, xd1, u = loop.tick(z[:nx], z[nx:], w, t, P)
    row = loop.rows(z[:nx], z[nx:], w, t, P)
    ny = len(loop.blocks["sensors"].out_labels)
    y = row[nx + nxd + nu: nx + nxd + nu + ny]
    one = ca.Function("nmpc_tick", [z, w, t, P], [ca.vertcat(x1, xd1), ca.vertcat(
        x1[:nx], u)], ["z", "w", "t", "P"], ["z_next", "row"])
    meas = ca.Function("nmpc_world_measure", [z, w, P], [y], ["z", "w", "P"], ["y"])
    acc = one.mapaccum("nmpc_acc", n_c)
    Z, W, Pm = ca.MX.sym("z", nx + nxd), ca.MX.sym("W", nw, n_c), ca.MX.sym("P", nP)
    zs, rows = acc(Z, W, ca.MX.zeros(1, n_c), ca.repmat(Pm, 1, n_c))
    win = ca.Function(f"nmpc_world_window_{n_c}", [Z, W, Pm], [zs, rows], ["z", "W", "P"],
                      ["Z", "rows"])
    (m2, w2), _ = compile_functions([meas, win], name=f"nmpc_world_{n_c}")
    return m2, w2


def _robot_samples(loop: Any, info: dict[str, Any], ctl: Nmpc, n_samples: int, ts: float,
                   read: slice, cmd0: NDArray[np.float64] | None = None) -> tuple[Any, ...]:
    """The robot world's sample loop around ``ctl`` (:func:`run_robot`'s notes): the
    NMPC reads ``xhat[read]``; ``cmd0`` is the command in force before ``t = 0``.

    Returns:
        ``t, x, labels, u_wheel, cmd, tau, samples`` of a :class:`Trace`.
    """
    from slipwmr.world.loop import loop_noise

    w = info["world"]
    n_c = info["n_control_ticks"]
    delay = int(w.control.delay_samples)
    a = w.actuators
    measure, window = _window_functions(loop, n_c)
    ns = loop.blocks["sensors"].state0.size
    noise = loop_noise(loop, int(w.sensors.seed), n_samples * n_c)
    z = np.concatenate([info["x0"], loop.xd0])
    nx = loop.nx
    labels = tuple(loop.labels["x"])
    ts_, xs_, uw_, cs_, tau_ = [], [], [], [], []
    samples: list[dict[str, Any]] = []
    cmd_in_force = np.zeros(2) if cmd0 is None else np.asarray(cmd0, float).copy()
    for k in range(n_samples):
        wk = noise[k * n_c:(k + 1) * n_c]
        y = np.asarray(measure(z, wk[0], loop.P)).ravel()
        r = ctl.step(y[read])
        samples.append({"t": k * ts, "solve_time_s": r.solve_time_s, "status": r.status,
                        "iterations": r.iterations})
        applied = cmd_in_force if delay else r.u
        z[nx + ns:nx + ns + 2] = applied
        zs, rows = window(z, wk.T, loop.P)
        zs, rows = np.asarray(zs), np.asarray(rows)
        xr = rows[:nx].T
        ts_.append(k * ts + np.arange(n_c) * a.ts)
        xs_.append(xr)
        uw_.append(xr[:, 6:8])
        tau_.append(rows[nx:nx + 2].T)
        cs_.append(np.tile(applied, (n_c, 1)))
        z = zs[:, -1].copy()
        cmd_in_force = r.u.copy()
        why = _diverged(z[:nx], labels)
        if why:
            raise DivergenceError(f"NMPC robot world diverged at t = {(k + 1) * ts:.3f} s: "
                                  f"{why}", t=(k + 1) * ts, state=z[:nx])
    t = np.concatenate([*ts_, [n_samples * ts]])
    x = np.vstack([*xs_, z[None, :nx]])
    uw = np.vstack([*uw_, z[None, 6:8]])
    cm = np.vstack([*cs_, cmd_in_force[None, :]])
    tau = np.vstack([*tau_, tau_[-1][-1:]])
    return t, x, labels, uw, cm, tau, samples


def run_robot(start: Start, gains: NmpcGains, *, rate_hz: float, t_final: float,
              solver: str = "ipopt", qpsol: str = "qrqp", world: Any = None,
              robot_cfg: Any = None) -> Trace:
    """The NMPC as the controller of the robot world (see the module notes).

    Each control sample: the sensors' reading at the sample tick (the same noise row the
    tick uses), the pass-through estimator, the NMPC on ``xhat[:6]``; its command enters
    the hold block's state (from this sample, or from the next with ``delay_samples =
    1``), and ``n_c`` servo ticks run in one compiled window.
    """
    n_samples = _check_run(rate_hz, t_final)
    loop, info = robot_world_loop(start, rate_hz, world, robot_cfg)
    w = info["world"]
    delay = int(w.control.delay_samples)
    model = info["controller_model"]
    p_model = vector(_design_labels(), extra=model)
    rb = info["robot"]
    a = w.actuators
    mu = float(w.controller_model.given().get("mu", info["tyre"].mu))
    a_max = min(a.tau_max / (model["I_w"] + model["m"] * model["r"] ** 2 / 2),
                mu * rb.g / model["r"])
    ts = 1.0 / rate_hz
    ctl = build(p_model, ts, gains, solver=solver, delay=delay, w_max=a.w_max,
                du_max=a_max * ts, qpsol=qpsol)
    t, x, labels, uw, cm, tau, samples = _robot_samples(loop, info, ctl, n_samples, ts,
                                                        slice(0, 6))
    return Trace(t, x, labels, uw, cm, tau, samples,
                 {"world": "robot", "control_rate_hz": rate_hz, "delay_samples": delay,
                  "servo_rate_hz": a.servo_rate_hz, "rk4_substeps_per_tick": loop.substeps,
                  "plant": "model_full_rhs (+ wheel angles), Magic Formula tyre",
                  "plant_robot": asdict(rb), "plant_tyre": asdict(info["tyre"]),
                  "model_params": dict(model), "sources": loop.sources,
                  "settings": w.as_dict(), "w_max_rad_s": a.w_max,
                  "du_max_rad_s_per_sample": a_max * ts, "intervals": ctl.n,
                  "init": ctl.init_record, "first_plan": ctl.first})


# --- metrics, the comparison's entry point -----------------------------------------------


def _stats(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"median": None, "p99": None, "max": None, "mean": None, "n": 0}
    a = np.asarray(values, float)
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99)),
            "max": float(a.max()), "mean": float(a.mean()), "n": int(a.size)}


def trace_metrics(tr: Trace, hold_s: float = HOLD_S) -> dict[str, Any]:
    """Settle time, final errors, peak wheel speed, energy and solve-time statistics.

    ``settle_time_s``: the first time from which the TRUE pose stays inside 1 cm /
    0.01 rad to the end (``None`` if it is outside at the end); ``success``: settled at
    least ``hold_s`` before the end. Energy ``integral (th1'^2 + th2'^2) dt`` [rad^2/s]
    (trapezoid over the ticks; the plant's wheel speeds in the robot world, the inputs
    in the ideal world).
    """
    t, x = tr.t, tr.x
    pos = np.hypot(x[:, 0], x[:, 1])
    phi = np.arctan2(np.sin(x[:, 2]), np.cos(x[:, 2]))
    inside = (pos <= SETTLE_POS_M) & (np.abs(phi) <= SETTLE_PHI_RAD)
    settle = None
    if inside[-1]:
        out = np.nonzero(~inside)[0]
        settle = float(t[0] if out.size == 0 else t[out[-1] + 1])
    w2 = np.sum(tr.u_wheel**2, axis=1)
    energy = float(np.sum(0.5 * (w2[1:] + w2[:-1]) * np.diff(t)))
    return {
        "world": tr.info["world"],
        "success": bool(settle is not None and t[-1] - settle >= hold_s),
        "settle_time_s": settle,
        "hold_s": hold_s,
        "final_pos_err_m": float(pos[-1]),
        "final_phi_err_rad": float(abs(phi[-1])),
        "max_pos_err_after_settle_m": None if settle is None else float(
            pos[t >= settle].max()),
        "max_phi_err_after_settle_rad": None if settle is None else float(
            np.abs(phi[t >= settle]).max()),
        "peak_wheel_speed_rad_s": float(np.max(np.abs(tr.u_wheel))),
        "peak_torque_N_m": (None if np.all(np.isnan(tr.tau)) else
                            float(np.nanmax(np.abs(tr.tau)))),
        "energy": energy,
        "energy_unit": "rad^2/s",
        **_solve_metrics(tr),
    }


def _solve_metrics(tr: Trace) -> dict[str, Any]:
    """Solve-time statistics, ``real_time`` (p99 < period), statuses and fallbacks."""
    counts = Counter(s["status"] for s in tr.samples)
    period = 1.0 / tr.info["control_rate_hz"]
    st = _stats([s["solve_time_s"] for s in tr.samples])
    return {
        "control_rate_hz": tr.info["control_rate_hz"],
        "control_period_s": period,
        "solve_time_s": st,
        "solve_time_p99_s": st["p99"],
        "real_time": bool(st["p99"] is not None and st["p99"] < period),
        "iterations": _stats([float(s["iterations"]) for s in tr.samples]),
        "status_counts": dict(counts),
        "fallbacks": int(sum(v for k, v in counts.items() if "fallback" in k)),
        "parked_samples": int(sum(v for k, v in counts.items() if k.startswith("parked"))),
        "samples": len(tr.samples),
        "t_final_s": float(tr.t[-1]),
    }


def nmpc_regulate(start: Start, setup: Setup | None = None, *, world: str = "ideal",
                  gains: Mapping[str, float] | None = None, t_final: float = DEFAULT_T_FINAL,
                  rate_hz: float = 10.0, solver: str = "ipopt", qpsol: str = "qrqp",
                  eps_v: float | None = None, robot_world: Any = None,
                  robot_cfg: Any = None, raise_errors: bool = False,
                  keep_trace: bool = False) -> dict[str, Any]:
    """Park with the NMPC from ``start``; the comparison's entry point.

    Args:
        start: the start pose at rest.
        setup: ideal world: the design plant's robot and traction (default Sec. 4.1);
            robot world: its ``robot`` is the plant's robot (the tyre is the robot world's).
        world: ``"ideal"`` or ``"robot"``.
        gains: overrides of :class:`NmpcGains` by name (e.g. from :data:`NMPC_GRID`).
        t_final: horizon of the run [s] (a multiple of ``1 / rate_hz``).
        rate_hz: control rate [Hz] (robot world: must divide the 1 kHz servo rate).
        solver: ``ipopt`` (default: measured the fastest, see the README), ``sqp``, ``rti``.
        qpsol: QP solver of ``sqp`` / ``rti``: ``qrqp`` or ``osqp``.
        eps_v: ideal world only: the design plant's (and the NMPC's) speed
            regularisation; ``None`` = :data:`IDEAL_EPS_V`; give the setup's value to run
            its own (measured at 1e-3 m/s: IPOPT hits its iteration limit within 2 s).
        robot_world: robot world only: a :class:`slipwmr.world.params.World`.
        robot_cfg: robot world only: a :class:`slipwmr.world.run.RobotRegulation` (the
            plant's robot and tyre, e.g. a comparison regime); default: ``setup.robot``
            on the robot world's default tyre.
        raise_errors: raise a failed solve / divergence instead of returning it.
        keep_trace: add the run itself (:class:`Trace`, not JSON) as ``"trace"``.

    Returns:
        :func:`trace_metrics` plus ``gains``, ``solver``, ``start``, ``world_info`` (all
        JSON-ready); on a failure (unless ``raise_errors``) ``success = False`` and
        ``error``.

    Raises:
        InvalidParameterError: bad options (always raised).
        OptimalControlError, DivergenceError: with ``raise_errors``.
    """
    require(world in WORLD_NAMES, "world", world, f"must be one of {list(WORLD_NAMES)}")
    require(qpsol in ("qrqp", "osqp"), "qpsol", qpsol, "must be 'qrqp' or 'osqp'")
    g = NmpcGains.from_mapping(gains)
    setup = setup or Setup()
    try:
        if world == "ideal":
            eps = IDEAL_EPS_V if eps_v is None else eps_v
            s2 = replace(setup, traction=replace(setup.traction, eps_v=eps))
            tr = run_ideal(start, s2, g, rate_hz=rate_hz, t_final=t_final, solver=solver,
                           qpsol=qpsol)
        else:
            from slipwmr.world.run import RobotRegulation

            tr = run_robot(start, g, rate_hz=rate_hz, t_final=t_final, solver=solver,
                           qpsol=qpsol, world=robot_world,
                           robot_cfg=robot_cfg or RobotRegulation(robot=setup.robot))
    except (OptimalControlError, DivergenceError) as exc:
        if raise_errors:
            raise
        return {"world": world, "success": False, "error": str(exc),
                "error_type": type(exc).__name__, "settle_time_s": None,
                "final_pos_err_m": None, "final_phi_err_rad": None,
                "peak_wheel_speed_rad_s": None, "energy": None, "solve_time_p99_s": None,
                "gains": asdict(g), "solver": solver, "start": asdict(start)}
    m = trace_metrics(tr)
    info = {k: v for k, v in tr.info.items() if k != "first_plan"}
    m.update({"gains": asdict(g), "solver": solver if solver == "ipopt" else
              f"{solver} ({qpsol})", "start": asdict(start), "world_info": info})
    if keep_trace:
        m["trace"] = tr
    return m


# --- turning: worlds, metrics, entry point -----------------------------------------------

TURN_T_FINAL = 10.0
TURN_RATE_HZ = 20.0


@dataclass(frozen=True)
class TurnSetup:
    """What one turning run is: the ground, the speed, and what the controller is given.

    Attributes:
        mu: the plant's friction coefficient; speed: the set speed ``|v_Po|`` [m/s].
        model_mu: the friction coefficient of the controller's tyre model and reference
            (``None``: the plant's, i.e. the controller is GIVEN the ground; see the README).
        robot: the plant's (and the model's) robot.
        reference: ``"peak"`` or ``"tightest"`` (:func:`steady_turn_multistart`).
        speed_of: the speed held, ``"forward"`` (``(v1 + v2) / 2``, the ESC law's) or
            ``"Po"`` (``|v_Po|``).
        model_eps_v: the speed regularisation of the controller's tyre model [m/s]
            (the plant's is ``TyreParams``' 1 mm/s). Measured with the model at 1 mm/s
            at 1 m/s, where the inner wheel's ground speed crosses 0 on mu 0.5 and 0.7:
            with ``r_u = 1`` the first plan failed (IPOPT: infeasible) in the ideal world
            on mu 0.5 and the robot world had a fallback; with ``r_u = 0.1`` two of the
            four IPOPT runs settled on a wrong circle (inner wheel at -22 rad/s). At
            5 cm/s (:data:`IDEAL_EPS_V`) all 36 grid runs meet the bars, 0 fallbacks.
        tyre: the tyre's shape (``TyreParams``; default its defaults), for the plant and
            the model alike; its ``mu`` and ``eps_v`` are replaced by the ones above.
    """

    def tyre_at(self, mu: float, eps_v: float | None = None) -> Any:
        """:attr:`tyre` at friction ``mu`` (and ``eps_v`` when given)."""
        from slipwmr.turning import TyreParams

        t = replace(self.tyre or TyreParams(), mu=mu)
        return t if eps_v is None else replace(t, eps_v=eps_v)

    mu: float = 0.3
    speed: float = 2.0
    model_mu: float | None = None
    robot: Any = None
    reference: str = "peak"
    speed_of: str = "forward"
    model_eps_v: float = IDEAL_EPS_V
    tyre: Any = None

    def __post_init__(self) -> None:
        from slipwmr.turning import MAX_SPEED

        for k in ("mu", "speed", "model_mu", "model_eps_v"):
            v = getattr(self, k)
            if v is None and k == "model_mu":
                continue
            require(isinstance(v, (int, float)) and math.isfinite(v) and v > 0, k, v,
                    "must be > 0")
        require(self.speed <= MAX_SPEED, "speed", self.speed, f"must be <= {fmt(MAX_SPEED)} m/s")
        require(self.mu <= 2.0 and (self.model_mu or 1.0) <= 2.0, "mu", self.mu,
                "must be <= 2 (a friction coefficient)")
        require(self.reference in REFERENCES, "reference", self.reference,
                f"must be one of {list(REFERENCES)}")
        require(self.speed_of in SPEEDS, "speed_of", self.speed_of,
                f"must be one of {list(SPEEDS)}")


def turn_reference(setup: TurnSetup) -> dict[str, Any]:
    """The controller's reference: the tightest steady circle at ``speed`` on its tyre
    model (``model_mu``) under the robot world's bounds (:func:`steady_turn_multistart`)."""
    from slipwmr.optimal import Bounds
    from slipwmr.params import RobotParams

    robot = setup.robot or RobotParams()
    mu_m = setup.mu if setup.model_mu is None else setup.model_mu
    return steady_turn_multistart(setup.speed, mu_m, robot, Bounds.robot_world(),
                                  setup.reference, setup.speed_of, setup.model_eps_v,
                                  tyre=setup.tyre_at(mu_m, setup.model_eps_v))


#: the multi-start's guesses: lateral speed ``eta' = -s * speed`` (0: no drift) and the
#: radius ``k * m v^2 / F3_peak`` (1.3 is :func:`slipwmr.optimal.steady_turn`'s own)
STEADY_GUESSES: tuple[tuple[float, float], ...] = (
    (0.0, 1.3), (0.1, 1.3), (0.3, 1.0), (0.5, 0.8), (0.7, 0.8), (0.3, 3.0), (0.0, 3.0))


#: the turning NMPC's references (:func:`steady_turn_multistart`)
REFERENCES: tuple[str, ...] = ("peak", "tightest")
#: the speed a steady turn holds: the forward speed ``(v1 + v2) / 2`` or ``|v_Po|``
SPEEDS: tuple[str, ...] = ("forward", "Po")
#: weight of the wheel slips ``(r th' - v_i)^2`` [s/m^2 per 1/s of yaw rate] beside the
#: yaw rate in :func:`steady_turn_multistart` (picks the least-slip branch; measured at
#: mu = 0.3, 2 m/s: the yaw rate within 1e-4 of the unweighted optimum)
STEADY_SLIP_WEIGHT = 1e-3


def steady_turn_multistart(speed: float, mu: float, robot: Any, bounds: Any,
                           reference: str = "peak", speed_of: str = "forward",
                           eps_v: float | None = None, tyre: Any = None) -> dict[str, Any]:
    """:func:`slipwmr.optimal.steady_turn`'s problem (the tightest steady left circle of
    ``P_o`` at ``|v_Po| = speed`` on ``model_full_rhs``: equilibrium, torque and
    wheel-speed bounds, yaw rate maximised) from each guess of :data:`STEADY_GUESSES`;
    the largest yaw rate among the solved ones (the best objective).

    ``eps_v``: the tyre's speed regularisation (default: ``TyreParams``'s); ``tyre``: the
    whole tyre (replaces ``mu`` and ``eps_v``).
    ``speed_of = "forward"`` (default) holds the forward speed ``v = (v1 + v2) / 2`` at
    ``speed`` instead, the speed the ESC law holds and its metrics judge (``"Po"``:
    ``|v_Po|``, steady_turn's).

    ``reference = "tightest"``: that problem as posed (the box ``-v <= eta', v1, v2 <=
    2 v`` of ``steady_turn``; a wider box, ``|eta'| <= v`` and ``|v_i| <= v + r w_max``,
    for ``"peak"``). ``"peak"`` adds ``|sa| <= |sa_peak|`` and ``|sr_i| <=
    sr_peak`` (each tyre at most at its force peak, no sliding past it; ours): without
    it the optimum is a drift far past the lateral peak (``sa = -0.75`` rad at mu = 0.3,
    2 m/s) whose circle is inside the lateral tyre limit only because the Magic Formula
    here has no combined slip (the wheels' longitudinal peaks add to the lateral one).

    Ours: ``steady_turn`` from its one guess returns a pivot about the inner wheel at
    ``mu`` 0.5 and 0.7, 1 m/s (1.17 and 1.65 x the tyre limit; the drift found here is
    tighter) and fails at ``mu = 0.7``, 2 m/s (measured).

    Raises:
        OptimalControlError: no guess solved.
    """
    import casadi as ca

    from slipwmr.optimal import SUCCESS, _full, _ipopt_opts
    from slipwmr.turning import TyreParams, tyre_peaks

    if tyre is None:
        tyre = TyreParams(mu=mu) if eps_v is None else TyreParams(mu=mu, eps_v=eps_v)
    rhs, p, _ = _full(robot, tyre)
    limit = robot.m * speed**2 / tyre_peaks(tyre, robot).f3_peak_N
    z, tau = ca.MX.sym("z", 5), ca.MX.sym("tau", 2)
    xd = rhs(ca.vertcat(0, 0, 0, z), tau, p)
    require(speed_of in SPEEDS, "speed_of", speed_of, f"must be one of {list(SPEEDS)}")
    held = xd[0] ** 2 + xd[1] ** 2 - speed**2 if speed_of == "Po" else (z[1] + z[2]) / 2 - speed
    g = ca.vertcat(xd[3:], held, xd[2])
    lbg = [0.0] * 6 + [0.0]
    ubg = [0.0] * 6 + [math.inf]
    require(reference in REFERENCES, "reference", reference,
            f"must be one of {list(REFERENCES)}")
    peaks = tyre_peaks(tyre, robot)
    if reference == "peak":
        from slipwmr import generated as gen

        sl = gen.load("model_full_forces")(ca.vertcat(0, 0, 0, z), p)[3:6]  # sr1, sr2, sa
        g = ca.vertcat(g, sl)
        lbg += [-peaks.sr_peak, -peaks.sr_peak, -abs(peaks.sa_peak)]
        ubg += [peaks.sr_peak, peaks.sr_peak, abs(peaks.sa_peak)]
    # "tightest": steady_turn's box (measured without it: a spin in place at 22 rad/s,
    # P_o on a 4.5 cm circle at 1 m/s, the wheels at their 60 rad/s bound); "peak": the
    # slip bounds hold the wheels, and the box would cap the yaw rate at v / b (at 1 m/s
    # on mu 0.5 and 0.7 a pivot about the inner wheel, 1.17 and 1.65 x the tyre limit)
    vmax = 2 * speed if reference == "tightest" else speed + robot.r * bounds.w_max
    lbx = [-speed, -vmax, -vmax] + [-bounds.w_max] * 2 + [-bounds.tau_max] * 2
    ubx = [vmax if reference == "tightest" else speed, vmax, vmax] + [bounds.w_max] * 2 + [
        bounds.tau_max] * 2
    # the yaw rate, and among equal yaw rates the smaller wheel slips (the equilibria
    # come in branches with an inner wheel spinning at the same force)
    slip = (robot.r * z[3] - z[1]) ** 2 + (robot.r * z[4] - z[2]) ** 2
    solver = ca.nlpsol("steady_turn_ms", "ipopt", {
        "x": ca.vertcat(z, tau), "f": -xd[2] + STEADY_SLIP_WEIGHT * slip, "g": g},
        _ipopt_opts())
    yaw_f = ca.Function("yaw", [z, tau], [xd[2]])
    best: dict[str, Any] | None = None
    tried = []
    t0 = time.perf_counter()
    for s_lat, k in STEADY_GUESSES:
        w = speed / (k * limit)
        eta = -s_lat * speed
        v = math.sqrt(max(speed**2 - eta**2, 0.0))
        guess = [eta, v + w * robot.b, v - w * robot.b, (v + w * robot.b) / robot.r,
                 (v - w * robot.b) / robot.r, 0.0, 0.0]
        sol = solver(x0=guess, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        status = str(solver.stats()["return_status"])
        xv = np.asarray(sol["x"]).ravel()
        yaw = float(yaw_f(xv[:5], xv[5:]))
        fv = float(sol["f"])
        tried.append({"guess": [s_lat, k], "status": status, "yaw_rate_rad_s": yaw})
        if status in SUCCESS and yaw > 0 and (best is None or fv < best["f"]):
            best = {"yaw_rate_rad_s": yaw, "x": xv, "guess": [s_lat, k], "f": fv}
    wall = time.perf_counter() - t0
    if best is None:
        raise OptimalControlError(f"steady turn at {fmt(speed)} m/s, mu = {fmt(mu)}: no "
                                  f"guess solved ({tried})", status="no_guess_solved",
                                  stats={"tried": tried})
    xv, yaw = best["x"], best["yaw_rate_rad_s"]
    radius = math.hypot(xv[0], (xv[1] + xv[2]) / 2) / yaw  # |v_Po| / yaw rate
    return {"problem": "steady_turn_multistart", "plant": "model_full_rhs",
            "reference": reference, "speed_of": speed_of, "speed_m_s": speed, "mu": mu,
            "radius_m": radius,
            "yaw_rate_rad_s": yaw,
            "tyre_limit_radius_m": limit, "radius_over_tyre_limit": radius / limit,
            "state": dict(zip(("eta_dot", "v1", "v2", "th1_dot", "th2_dot"),
                              xv[:5].tolist(), strict=True)),
            "torques_N_m": xv[5:].tolist(), "guess": best["guess"], "tried": tried,
            "solve_time_s": wall, "bounds": asdict(bounds)}


def _turn_params(setup: TurnSetup, mu: float, eps_v: float | None = None
                 ) -> NDArray[np.float64]:
    from slipwmr.optimal import _full
    from slipwmr.params import RobotParams

    return _full(setup.robot or RobotParams(), setup.tyre_at(mu, eps_v))[1]


def _turn_controller(setup: TurnSetup, ref: dict[str, Any], gains: TurnGains, ts: float,
                     solver: str, qpsol: str, delay: int, w_max: float, du_max: float
                     ) -> Nmpc:
    mu_m = setup.mu if setup.model_mu is None else setup.model_mu
    st = ref["state"]
    z_ref = np.array([st["eta_dot"], st["v1"], st["v2"]])
    u_ref = np.array([st["th1_dot"], st["th2_dot"]])
    ctl = build_turn(_turn_params(setup, mu_m, setup.model_eps_v), z_ref, u_ref, ts, gains,
                     solver=solver,
                     delay=delay, w_max=w_max, du_max=du_max, qpsol=qpsol)
    return ctl


def run_turn_ideal(setup: TurnSetup, gains: TurnGains, *, rate_hz: float, t_final: float,
                   solver: str = "ipopt", qpsol: str = "qrqp") -> Trace:
    """The turning NMPC on its own model (:func:`turn_plant`, wheel speeds imposed, state
    feedback, no delay), from straight driving at ``speed`` (wheels rolling)."""
    from slipwmr.optimal import Bounds
    from slipwmr.params import RobotParams
    from slipwmr.stepper import Stepper

    n_samples = _check_run(rate_hz, t_final)
    ts = 1.0 / rate_hz
    rb = setup.robot or RobotParams()
    b = Bounds.robot_world()
    a_max = b.tau_max / (rb.I_w + rb.m * rb.r**2 / 2)
    ref = turn_reference(setup)
    ctl = _turn_controller(setup, ref, gains, ts, solver, qpsol, 0, b.w_max, a_max * ts)
    p = _turn_params(setup, setup.mu)
    n_rec = max(1, round(ts / 0.005))  # rows every <= 5 ms
    h_rec = ts / n_rec
    stepper = Stepper(turn_plant(), h_rec, max(1, math.ceil(h_rec / 1e-3)), params=p)
    v = setup.speed
    x = np.array([0.0, 0.0, 0.0, 0.0, v, v])
    ctl.u_prev = np.full(2, v / rb.r)
    labels = tuple(_full_labels())
    ts_, xs_, cs_ = [0.0], [np.r_[x, ctl.u_prev]], []
    samples: list[dict[str, Any]] = []
    for k in range(n_samples):
        r = ctl.step(x[3:6])
        samples.append({"t": k * ts, "solve_time_s": r.solve_time_s, "status": r.status,
                        "iterations": r.iterations})
        for j in range(n_rec):
            cs_.append(r.u.copy())
            x = stepper.step(x, r.u)
            ts_.append(k * ts + (j + 1) * h_rec)
            xs_.append(np.r_[x, r.u])
        why = _diverged(np.r_[x, r.u], labels)
        if why:
            raise DivergenceError(f"turning NMPC ideal world diverged at t = {ts_[-1]:.3f} s:"
                                  f" {why}", t=ts_[-1], state=x)
    cs_.append(cs_[-1])
    xa = np.array(xs_)
    return Trace(np.array(ts_), xa, labels, xa[:, 6:8], np.array(cs_),
                 np.full((len(ts_), 2), np.nan), samples,
                 {"world": "ideal", "control_rate_hz": rate_hz, "delay_samples": 0,
                  "rk4_step_s": h_rec / max(1, math.ceil(h_rec / 1e-3)),
                  "plant": "model_full_rhs rows x0..v2, wheel speeds imposed (turn_plant)",
                  "w_max_rad_s": b.w_max, "du_max_rad_s_per_sample": a_max * ts,
                  "intervals": ctl.n, "init": ctl.init_record, "reference": ref,
                  "p_plant": p.tolist(), "p_model": ctl.p_model[5:].tolist(),
                  "first_plan": ctl.first})


def run_turn_robot(setup: TurnSetup, gains: TurnGains, *, rate_hz: float, t_final: float,
                   solver: str = "ipopt", qpsol: str = "qrqp", world: Any = None) -> Trace:
    """The turning NMPC as the controller of the robot world (as :func:`run_robot`).

    The plant is the robot world's turning plant (``full_plant``, Magic Formula tyre at
    ``mu``, its ``eps_v``, ``TurningSim.substeps`` RK4 sub-steps per 1 ms tick, as the
    ESC law's robot-world turn); the NMPC commands wheel speeds through the servo
    ``robot_servo`` and reads ``eta', v1, v2`` as the ESC law does there (truth +
    noise: ``lateral_source = "truth"``, since no sensor measures ``eta'``), one
    computation delay predicted.
    """
    from slipwmr.params import RobotParams
    from slipwmr.turning import TurningSim
    from slipwmr.world.params import World
    from slipwmr.world.run import RobotRegulation

    n_samples = _check_run(rate_hz, t_final)
    ts = 1.0 / rate_hz
    w = world or World()
    w = replace(w, sensors=replace(w.sensors, lateral_source="truth"))
    rb = setup.robot or RobotParams()
    v = setup.speed
    w0 = v / rb.r
    x0 = np.array([0.0, 0.0, 0.0, 0.0, v, v, w0, w0, 0.0, 0.0])
    cfg = RobotRegulation(robot=rb, tyre=setup.tyre_at(setup.mu), world=w)
    loop, info = robot_world_loop(None, rate_hz, w, cfg, x0=x0,
                                  substeps=int(TurningSim().substeps))
    a = info["world"].actuators
    delay = int(info["world"].control.delay_samples)
    mu_m = setup.mu if setup.model_mu is None else setup.model_mu
    a_max = min(a.tau_max / (rb.I_w + rb.m * rb.r**2 / 2), mu_m * rb.g / rb.r)
    ref = turn_reference(setup)
    ctl = _turn_controller(setup, ref, gains, ts, solver, qpsol, delay, a.w_max, a_max * ts)
    ctl.u_prev = np.full(2, w0)
    t, x, labels, uw, cm, tau, samples = _robot_samples(loop, info, ctl, n_samples, ts,
                                                        slice(3, 6), cmd0=ctl.u_prev)
    return Trace(t, x, labels, uw, cm, tau, samples,
                 {"world": "robot", "control_rate_hz": rate_hz, "delay_samples": delay,
                  "servo_rate_hz": a.servo_rate_hz, "rk4_substeps_per_tick": loop.substeps,
                  "plant": "model_full_rhs (+ wheel angles), Magic Formula tyre",
                  "sources": loop.sources, "settings": info["world"].as_dict(),
                  "w_max_rad_s": a.w_max, "du_max_rad_s_per_sample": a_max * ts,
                  "intervals": ctl.n, "init": ctl.init_record, "reference": ref,
                  "p_model": ctl.p_model[5:].tolist(), "first_plan": ctl.first})


def _full_labels() -> tuple[str, ...]:
    from slipwmr import generated as gen

    return tuple(gen.describe("model_full_rhs").input("x").labels)


def turn_trace_metrics(tr: Trace, setup: TurnSetup) -> dict[str, Any]:
    """The ESC law's turning metrics (:func:`slipwmr.turning.turning_metrics`' names) of
    an NMPC run, plus the solve-time statistics.

    Over the run's last half: the circle fitted to the centre of mass ``x_c, y_c``
    (``radius_over_limit`` = radius / ``m v^2 / F3_peak`` at the set speed), the mean
    ``|F3|`` over the plant's peak, the mean forward speed ``(v1 + v2) / 2`` and the mean
    speed of ``P_o`` ``sqrt(eta'^2 + v^2)``; the rms errors of both against the set
    speed over the whole run, and of the held one (``speed_of``) over the last half.
    """
    from slipwmr import generated as gen
    from slipwmr.params import RobotParams
    from slipwmr.turning import circle_radius, tyre_peaks

    robot = setup.robot or RobotParams()
    peaks = tyre_peaks(setup.tyre_at(setup.mu), robot)
    sig_f = gen.load("turning_signals")
    lab = list(gen.describe("turning_signals").output("sig").labels)
    x8 = tr.x[:, :8]
    n = x8.shape[0]
    p = _turn_params(setup, setup.mu)
    sig = np.asarray(sig_f.map(n)(x8.T, np.zeros((3, n)), np.zeros((2, n)),
                                  np.tile(p[:, None], n),
                                  np.zeros((gen.load("turning_signals").numel_in(4), n))))
    col = {k: sig[i] for i, k in enumerate(lab)}
    t = tr.t
    half = t >= t[-1] / 2
    v_fwd = col["v"]
    v_po = np.hypot(x8[:, 3], v_fwd)
    limit = robot.m * setup.speed**2 / peaks.f3_peak_N
    radius = circle_radius(col["x_c"][half], col["y_c"][half])
    ref = tr.info.get("reference") or {}
    out = {
        "task": "turn", "world": tr.info["world"], "mu": setup.mu, "speed_m_s": setup.speed,
        "model_mu": setup.mu if setup.model_mu is None else setup.model_mu,
        "reference": setup.reference, "speed_of": setup.speed_of,
        "f3_peak_N": peaks.f3_peak_N, "radius_limit_m": limit,
        "steady_radius_m": radius, "radius_over_limit": radius / limit,
        "f3_steady_over_peak": float(np.mean(np.abs(col["F3"][half])) / peaks.f3_peak_N),
        "f3_min_over_peak_last_half": float(np.min(np.abs(col["F3"][half]))
                                            / peaks.f3_peak_N),
        "steady_slip_angle_rad": float(np.mean(col["sa"][half])),
        "steady_slip_ratios": [float(np.mean(col["sr1"][half])),
                               float(np.mean(col["sr2"][half]))],
        "steady_wheel_speeds_rad_s": [float(np.mean(tr.u_wheel[half, 0])),
                                      float(np.mean(tr.u_wheel[half, 1]))],
        "mean_speed_last_half_m_s": float(np.mean(v_fwd[half])),
        "mean_speed_Po_last_half_m_s": float(np.mean(v_po[half])),
        "speed_rms_error_m_s": float(np.sqrt(np.mean((v_fwd - setup.speed) ** 2))),
        "speed_Po_rms_error_m_s": float(np.sqrt(np.mean((v_po - setup.speed) ** 2))),
        "held_speed_rms_error_last_half_m_s": float(np.sqrt(np.mean(
            ((v_fwd if setup.speed_of == "forward" else v_po)[half] - setup.speed) ** 2))),
        "peak_wheel_speed_rad_s": float(np.max(np.abs(tr.u_wheel))),
        "peak_torque_N_m": (None if np.all(np.isnan(tr.tau)) else
                            float(np.nanmax(np.abs(tr.tau)))),
        "reference_radius_over_limit": ref.get("radius_over_tyre_limit"),
        "reference_state": ref.get("state"),
    }
    out.update(_solve_metrics(tr))
    return out


#: the comparison's turning bars (the ESC law's: radius <= 1.07 x the tyre limit, |F3| >=
#: 0.93 x its peak) and the held speed within 1 % over the last half
TURN_BARS: dict[str, str] = {
    "radius": "radius_over_limit <= 1.07",
    "f3": "f3_steady_over_peak >= 0.93",
    "speed": "held_speed_rms_error_last_half_m_s < 0.01 speed",
}


def turn_bars(m: Mapping[str, Any]) -> dict[str, bool]:
    """Which of :data:`TURN_BARS` a turning run meets."""
    return {"radius": bool(m["radius_over_limit"] <= 1.07),
            "f3": bool(m["f3_steady_over_peak"] >= 0.93),
            "speed": bool(m["held_speed_rms_error_last_half_m_s"] < 0.01 * m["speed_m_s"])}


def nmpc_turn(mu: float = 0.3, speed: float = 2.0, *, world: str = "ideal",
              model_mu: float | None = None, reference: str = "peak",
              speed_of: str = "forward", gains: Mapping[str, float] | None = None,
              t_final: float = TURN_T_FINAL, rate_hz: float = TURN_RATE_HZ,
              solver: str = "ipopt", qpsol: str = "qrqp", robot_world: Any = None,
              raise_errors: bool = False, keep_trace: bool = False,
              tyre: Any = None) -> dict[str, Any]:
    """Turn as sharply as the ground allows at ``speed`` with the tracking NMPC.

    From straight driving at ``speed`` (wheels rolling), the NMPC tracks the steady
    turn of :func:`turn_reference` (see :func:`build_turn`).

    Args:
        mu: the plant's friction coefficient; speed: the set speed [m/s].
        world: ``"ideal"`` (:func:`run_turn_ideal`) or ``"robot"``
            (:func:`run_turn_robot`).
        model_mu: the controller's friction coefficient (default: the plant's).
        reference: ``"peak"`` (default) or ``"tightest"`` (:func:`steady_turn_multistart`).
        speed_of: ``"forward"`` (default, the ESC law's) or ``"Po"`` (:class:`TurnSetup`).
        gains: overrides of :class:`TurnGains` by name.
        t_final, rate_hz, solver, qpsol, robot_world, raise_errors, keep_trace: as
            :func:`nmpc_regulate`.
        tyre: the tyre's shape for plant and model (:attr:`TurnSetup.tyre`).

    Returns:
        :func:`turn_trace_metrics` plus ``bars`` (:func:`turn_bars`), ``success`` (all
        bars met), ``gains``, ``solver``, ``world_info``; a failed solve or divergence
        (unless ``raise_errors``): ``success = False`` and ``error``.

    Raises:
        InvalidParameterError: bad options (always raised).
    """
    require(world in WORLD_NAMES, "world", world, f"must be one of {list(WORLD_NAMES)}")
    require(solver in SOLVERS, "solver", solver, f"must be one of {list(SOLVERS)}")
    require(qpsol in ("qrqp", "osqp"), "qpsol", qpsol, "must be 'qrqp' or 'osqp'")
    g = TurnGains.from_mapping(gains)
    setup = TurnSetup(mu=mu, speed=speed, model_mu=model_mu, reference=reference,
                      speed_of=speed_of, tyre=tyre)
    _check_run(rate_hz, t_final)
    from slipwmr.optimal import Bounds
    from slipwmr.params import RobotParams

    v_roll = RobotParams().r * Bounds.robot_world().w_max
    require(speed < v_roll, "speed", speed,
            f"must be below {fmt(v_roll)} m/s (r w_max: the wheels cannot roll faster)")
    try:
        if world == "ideal":
            tr = run_turn_ideal(setup, g, rate_hz=rate_hz, t_final=t_final, solver=solver,
                                qpsol=qpsol)
        else:
            tr = run_turn_robot(setup, g, rate_hz=rate_hz, t_final=t_final, solver=solver,
                                qpsol=qpsol, world=robot_world)
    except (OptimalControlError, DivergenceError) as exc:
        if raise_errors:
            raise
        return {"task": "turn", "world": world, "mu": mu, "speed_m_s": speed,
                "success": False, "error": str(exc), "error_type": type(exc).__name__,
                "radius_over_limit": None, "f3_steady_over_peak": None,
                "solve_time_p99_s": None, "gains": asdict(g), "solver": solver}
    m = turn_trace_metrics(tr, setup)
    m["bars"] = turn_bars(m)
    m["success"] = all(m["bars"].values())
    m.update({"gains": asdict(g), "solver": solver if solver == "ipopt" else
              f"{solver} ({qpsol})", "world_info": {k: v for k, v in tr.info.items()
                                                   if k not in ("reference", "first_plan")}})
    if keep_trace:
        m["trace"] = tr
    return m


# --- CLI -------------------------------------------------------------------------------


def write_trajectory(tr: Trace, path: Path, every: int = 1) -> None:
    """The run as a CSV (``name [unit]`` header), every ``every``-th row and the last."""
    units = {"x0": "m", "y0": "m", "phi": "rad", "eta_dot": "m/s", "v1": "m/s", "v2": "m/s",
             "th1_dot": "rad/s", "th2_dot": "rad/s", "th1": "rad", "th2": "rad"}
    keep = np.unique(np.r_[np.arange(0, len(tr.t), max(1, every)), len(tr.t) - 1])
    head = ["t [s]", *(f"{k} [{units.get(k, '')}]" for k in tr.labels),
            "wheel1 [rad/s]", "wheel2 [rad/s]", "cmd1 [rad/s]", "cmd2 [rad/s]",
            "tau1 [N*m]", "tau2 [N*m]"]
    with path.open("w", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(head)
        for i in keep:
            wr.writerow([f"{tr.t[i]:.6g}", *(f"{v:.9g}" for v in tr.x[i]),
                         *(f"{v:.9g}" for v in tr.u_wheel[i]), *(f"{v:.9g}" for v in tr.cmd[i]),
                         *(f"{v:.9g}" for v in tr.tau[i])])


def add_parser(subparsers: Any) -> None:
    """Register ``slipwmr nmpc``."""
    p = subparsers.add_parser(
        "nmpc", help="park (or turn, --task turn) with the NMPC (metrics.json, "
                     "trajectory.csv, solves.csv)",
        description="Nonlinear MPC (CasADi, multiple shooting on emitted models) parking "
                    "the robot at the goal (--task park, the design plant) or turning as "
                    "sharply as the ground allows at a speed (--task turn, tracking the "
                    "steady turn on model_full_rhs), in the ideal or the robot world; "
                    "records every sample's solve time.")
    d = Start()
    p.add_argument("--task", choices=("park", "turn"), default="park")
    p.add_argument("--world", choices=WORLD_NAMES, default="ideal")
    p.add_argument("--x0", type=float, default=None, help=f"park: start x [m] ({d.x0})")
    p.add_argument("--y0", type=float, default=None, help=f"park: start y [m] ({d.y0})")
    p.add_argument("--phi0", type=float, default=None,
                   help=f"park: start heading [rad] ({d.phi0})")
    p.add_argument("--mu", type=float, default=None, help="turn: friction coefficient (0.3)")
    p.add_argument("--speed", type=float, default=None, help="turn: set speed [m/s] (2)")
    p.add_argument("--model-mu", type=float, default=None,
                   help="turn: the controller's friction coefficient (default: --mu)")
    p.add_argument("--reference", choices=REFERENCES, default=None,
                   help="turn: the steady turn tracked (peak: slips within the tyre's "
                        "peaks, default; tightest: any slip)")
    p.add_argument("--t-final", type=float, default=None,
                   help=f"horizon [s] (park {DEFAULT_T_FINAL:g}, turn {TURN_T_FINAL:g})")
    p.add_argument("--rate", type=float, default=None,
                   help=f"control rate [Hz] (park {DEFAULT_RATE_HZ:g}, turn {TURN_RATE_HZ:g})")
    p.add_argument("--solver", choices=SOLVERS, default="ipopt",
                   help="ipopt (full solve), sqp (sqpmethod, full solve), rti (one SQP step)")
    p.add_argument("--qpsol", choices=("qrqp", "osqp"), default="qrqp",
                   help="QP solver of sqp / rti")
    p.add_argument("--horizon", type=float, default=None, help="prediction horizon [s]")
    p.add_argument("--out", required=True, help="output directory")
    p.set_defaults(func=run)


def _write_run(out: Path, m: dict[str, Any], tr: Trace, every: int) -> None:
    from slipwmr.outputs import atomic_output_dir, dumps_json

    with atomic_output_dir(out) as tmp:
        (Path(tmp) / "metrics.json").write_text(dumps_json(m))
        write_trajectory(tr, Path(tmp) / "trajectory.csv", every=every)
        with (Path(tmp) / "solves.csv").open("w", newline="") as fh:
            wr = csv.writer(fh)
            wr.writerow(["t [s]", "solve_time [s]", "iterations [1]", "status"])
            for s in tr.samples:
                wr.writerow([f"{s['t']:.6g}", f"{s['solve_time_s']:.6g}", s["iterations"],
                             s["status"]])


def _solve_line(m: dict[str, Any], rate: float) -> str:
    st = m["solve_time_s"]
    return (f"solve time median {st['median'] * 1e3:.1f} ms, p99 {st['p99'] * 1e3:.1f} ms, "
            f"max {st['max'] * 1e3:.1f} ms (period {1e3 / rate:.0f} ms); {m['fallbacks']} "
            "fallbacks")


def run(args: argparse.Namespace) -> int:
    """``slipwmr nmpc``: run and write the folder atomically."""
    from slipwmr.outputs import check_output_target

    out = Path(args.out)
    check_output_target(out)
    task = getattr(args, "task", "park")
    wrong = [f"--{k.replace('_', '-')}" for k in
             (("mu", "speed", "model_mu", "reference") if task == "park"
              else ("x0", "y0", "phi0"))
             if getattr(args, k, None) is not None]
    if wrong:
        raise InvalidParameterError(f"{', '.join(wrong)} do(es) not apply to --task {task}")
    gains = {} if args.horizon is None else {"horizon_s": args.horizon}
    if task == "turn":
        rate = TURN_RATE_HZ if args.rate is None else args.rate
        t_final = TURN_T_FINAL if args.t_final is None else args.t_final
        TurnGains.from_mapping(gains)
        _check_run(rate, t_final)
        mu = 0.3 if args.mu is None else args.mu
        speed = 2.0 if args.speed is None else args.speed
        m = nmpc_turn(mu, speed, world=args.world, model_mu=args.model_mu,
                      reference=args.reference or "peak", gains=gains,
                      t_final=t_final, rate_hz=rate, solver=args.solver, qpsol=args.qpsol,
                      raise_errors=True, keep_trace=True)
        tr: Trace = m.pop("trace")
        _write_run(out, m, tr, every=10 if args.world == "robot" else 1)
        print(f"nmpc --task turn ({m['solver']}, {args.world} world, {rate:g} Hz): mu "
              f"{fmt(mu)}, v {fmt(speed)} m/s: radius {m['steady_radius_m']:.4g} m = "
              f"{m['radius_over_limit']:.4f} x tyre limit, |F3| "
              f"{m['f3_steady_over_peak']:.4f} x peak, speed of P_o "
              f"{m['mean_speed_Po_last_half_m_s']:.4g} m/s; {_solve_line(m, rate)} -> {out}")
        return 0
    d = Start()
    start = Start(*(d_ if v is None else v for v, d_ in
                    ((args.x0, d.x0), (args.y0, d.y0), (args.phi0, d.phi0))))
    rate = DEFAULT_RATE_HZ if args.rate is None else args.rate
    t_final = DEFAULT_T_FINAL if args.t_final is None else args.t_final
    NmpcGains.from_mapping(gains)
    _check_run(rate, t_final)
    m = nmpc_regulate(start, world=args.world, gains=gains, t_final=t_final,
                      rate_hz=rate, solver=args.solver, qpsol=args.qpsol,
                      raise_errors=True, keep_trace=True)
    tr = m.pop("trace")
    _write_run(out, m, tr, every=10 if args.world == "robot" else 1)
    settle = m["settle_time_s"]
    print(f"nmpc ({m['solver']}, {args.world} world, {rate:g} Hz): settle "
          f"{'never' if settle is None else f'{settle:.4g} s'}, final "
          f"{m['final_pos_err_m']:.3g} m / "
          f"{m['final_phi_err_rad']:.3g} rad, {_solve_line(m, rate)} -> {out}")
    return 0
