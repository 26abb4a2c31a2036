"""Optimal-control references (issue 16): minimum-time parking and the tightest turn.

Every problem is a CasADi ``Opti`` NLP solved by IPOPT (shipped with casadi) on the
*emitted* plant functions (``generated/``, never retyped):

* :func:`parking` — minimum-time parking from a start to the goal on the **design plant**
  ``model_design_rhs`` (linear traction of Eq. 8 with both slips: the plant the
  regulation laws run on in the ideal world), under the robot world's actuator bounds
  (:class:`slipwmr.world.params.Actuators`): the wheel speed ``|th_i'| <= w_max``
  (60 rad/s) and the motor torque ``|I_w th_i'' + r F_i| <= tau_max`` (8 N m; Eq. 1b
  with the design plant's longitudinal forces ``model_design_forces``). For the torque
  bound the wheel speeds become states and their accelerations the piecewise-constant
  inputs. Without it the optimum slammed the wheels and exploited the design plant's
  unbounded low-speed slip forces (``F = alpha sr``, ``sr ~ r th'/eps_v`` at rest);
  its replay missed the goal by 4.7 cm / 0.34 rad at the Sec. 4.1 start. End condition:
  inside the controllers' settle tolerance (``|p| <= 1 cm``, ``|phi - phi_goal| <= 0.01
  rad`` with ``phi_goal`` 0 or ``2 pi sign(phi0)``, :func:`heading_goals`: the settle box
  wraps the heading; :data:`slipwmr.regulation.SETTLE_POS_M`) and at rest
  (``eta' = v1 = v2 = 0`` with the wheels stopped, an equilibrium of the plant), so the
  robot stays there: the optimal time is a lower bound on the settle time of every
  controller that keeps the same bounds from that start (as far as a local NLP optimum
  can say; the speed regularisation it was solved at is recorded, ``eps_v_solved``).
* :func:`steady_turn` — the steady-state optimum of turning on the **full plant**
  ``model_full_rhs`` (Magic Formula tyres, wheel spin, torque inputs): the smallest circle
  at a given speed of ``P_o`` among the plant's equilibria in the body frame, under
  ``|tau_i| <= tau_max`` and ``|th_i'| <= w_max``; compared with the tyre-peak limit
  ``m v^2 / F3_peak`` of :func:`slipwmr.turning.tyre_peaks`.
* :func:`turn_entry` — the time-optimal entry from straight driving at a speed into a
  steady turn at least as tight as a given yaw rate (default: the tightest circle's), on
  the full plant with the wheel accelerations as inputs (the torque input's wheel-spin
  mode, unstable beyond the tyre's peak, is then gone; with torque inputs the same
  transcription ended ``Infeasible_Problem_Detected`` or left 2.9 rad/s of replay defect
  in the wheel speeds).

Discretisation: multiple shooting with piecewise-constant inputs on ``N`` intervals of
length ``T/N`` (``T`` free). The plants are stiff near rest: the slip forces' rate is
``|beta| (2/eps_v) A`` ~ 3,300 1/s at ``eps_v = 1e-3`` (:func:`slipwmr.regulation.
stiff_rate`), so an explicit RK4 interval would need ``h < 0.8 ms`` (thousands of
intervals). Each interval is therefore integrated by ``substeps`` steps of the L-stable
3-stage Radau IIA method (order 5), their stage equations being constraints of the NLP
(the bounds hold at every stage point). The result is checked afterwards by replaying
the optimal inputs with CVODES (BDF, tolerances 1e-10): ``replay_defect`` is the largest
difference between the replay of one interval from its node and the next node (the
result is the continuation rung of smallest ``eps_v`` whose pose defect is within
:data:`REPLAY_POS_M` / :data:`REPLAY_PHI_RAD`, see :func:`parking`);
``open_loop_replay`` applies all inputs from the start in one go (the goal miss a robot
would see), at the solved and at the plant's ``eps_v``.

A failed or infeasible solve raises :class:`slipwmr.errors.OptimalControlError` with the
solver's status; no number is returned from a failed solve.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from slipwmr.errors import OptimalControlError
from slipwmr.params import (
    RobotParams,
    Setup,
    Start,
    TyreParams,
    fmt,
    full_plant_params,
    require,
    vector,
)

SETTLE_POS_M = 0.01
SETTLE_PHI_RAD = 0.01
#: IPOPT statuses accepted as a solution
#: continuation in the speed regularisation eps_v [m/s] (the stiff rest dynamics, rate
#: ~ 1/eps_v): each solve warm-starts the next, down to the plant's own eps_v
EPS_LADDER = (0.1, 0.03, 0.01, 3e-3)
#: the first rung (which must succeed) gets this many times the iteration budget
FIRST_RUNG_FACTOR = 5
SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
#: mesh refinement: per-interval replay miss [state units] above which an interval's
#: Radau steps are multiplied by REFINE_FACTOR
REFINE_TOL = 1e-3
REFINE_FACTOR = 4
#: wall-time cap [s] of each continuation rung after the first (IPOPT max_wall_time): a
#: rung that hits it ends Maximum_WallTime_Exceeded and the last success is the result.
#: Measured without it: a failing eps_v = 0.001 rung took 478 s for its 600 iterations.
RUNG_WALL_S = 60.0
#: a failed rung after the first is retried at most this many times in all at the
#: geometric mean of its eps_v and the last solved one
MAX_BISECT = 2
#: primal-dual warm start of the rungs after the first
WARM_DUALS = True
#: per-interval replay tolerance [m, rad] a solved rung must meet to be the result
#: (a tenth of the settle box)
REPLAY_POS_M = 1e-3
REPLAY_PHI_RAD = 1e-3
#: typical magnitudes of the NLP's variables (``opti.set_linear_scale``): the design state
#: ``[x0, y0, phi, eta', v1, v2]`` [m, m, rad, m/s, m/s, m/s], the wheel speeds [rad/s] and
#: the wheel accelerations [rad/s^2] (peaks ~2,500). Unscaled, IPOPT crawled along a flat
#: valley after reaching feasibility (dual infeasibility ~1e-4, T falling 1e-5 per
#: iteration) and 3 of the 20 starts of ``start_set(20)`` ended Maximum_Iterations_Exceeded
#: at 3,000 iterations of the first stage; scaled, those three solve it in 95-438.
X_SCALE = (1.0, 1.0, 1.0, 0.1, 1.0, 1.0, 30.0, 30.0)
U_SCALE = 300.0


@dataclass(frozen=True)
class Bounds:
    """Actuator bounds every contender faces (defaults: the robot world's ``[actuators]``).

    Attributes:
        w_max: wheel-speed bound [rad/s] (``|th_i'| <= w_max``).
        tau_max: motor torque bound [N m] (full plant only).
    """

    w_max: float = 60.0
    tau_max: float = 8.0

    def __post_init__(self) -> None:
        require(math.isfinite(self.w_max) and self.w_max > 0, "bounds.w_max", self.w_max,
                "must be a finite number > 0")
        require(math.isfinite(self.tau_max) and self.tau_max > 0, "bounds.tau_max",
                self.tau_max, "must be a finite number > 0")

    @classmethod
    def robot_world(cls) -> Bounds:
        """The robot world's actuator defaults (``slipwmr.world.params.Actuators``)."""
        try:
            from slipwmr.world.params import Actuators
        except ImportError:  # the world package is optional for this module
            return cls()
        a = Actuators()
        return cls(w_max=float(a.w_max), tau_max=float(a.tau_max))


@dataclass
class OcpResult:
    """A solved optimal-control problem.

    Attributes:
        problem: ``"parking"`` or ``"turn_entry"``.
        plant: the emitted plant function used.
        status: IPOPT's return status.
        iterations: IPOPT iterations.
        solve_time_s: wall time of the solve.
        t_opt_s: the optimal final time ``T``.
        t: node times ``(N+1,)``.
        x: node states ``(N+1, nx)``.
        u: interval inputs ``(N, nu)``.
        labels_x, labels_u: their labels from the manifest.
        bounds: the bounds used.
        replay_defect: largest |CVODES replay - next node| over the intervals and states
            (state units; per state in ``extra["replay_defect_per_state"]``).
        extra: problem-specific numbers.
    """

    problem: str
    plant: str
    status: str
    iterations: int
    solve_time_s: float
    t_opt_s: float
    t: NDArray[np.float64]
    x: NDArray[np.float64]
    u: NDArray[np.float64]
    labels_x: tuple[str, ...]
    labels_u: tuple[str, ...]
    bounds: Bounds
    replay_defect: float
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """Everything as JSON-ready values (the trajectory included)."""
        return {"problem": self.problem, "plant": self.plant, "solver": "ipopt",
                "status": self.status, "iterations": self.iterations,
                "solve_time_s": self.solve_time_s, "t_opt_s": self.t_opt_s,
                "bounds": asdict(self.bounds), "replay_defect": self.replay_defect,
                "n_intervals": len(self.u), "discretisation": "multiple shooting, "
                "Radau IIA (3 stages) steps per interval, piecewise-constant inputs",
                **self.extra,
                "trajectory": {"t": self.t.tolist(),
                               "x": {k: self.x[:, i].tolist()
                                     for i, k in enumerate(self.labels_x)},
                               "u": {k: self.u[:, i].tolist()
                                     for i, k in enumerate(self.labels_u)}}}


# --- building blocks -------------------------------------------------------------------


def _radau() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Collocation derivative matrix ``C`` (4 x 4) of the Radau IIA 3-stage step."""
    import casadi as ca

    tau = np.array([0.0, *ca.collocation_points(3, "radau")])
    c = np.zeros((4, 4))
    for j in range(4):
        coef = np.array([1.0])
        for r in range(4):
            if r != j:
                coef = np.convolve(coef, [1.0, -tau[r]]) / (tau[j] - tau[r])
        der = np.polyder(coef)
        for r in range(4):
            c[j, r] = np.polyval(der, tau[r])
    return tau, c


def _shoot(opti: Any, f: Callable[[Any, Any], Any], xk: Any, uk: Any, h: Any, nx: int,
           substeps: int = 1) -> tuple[Any, Any]:
    """One interval from node ``xk``: ``substeps`` Radau IIA steps (stage equations added).

    Returns the end state and the stage variables ``(nx, 3 substeps)`` (for initial guesses).
    """
    _, c = _radau()
    xs = opti.variable(nx, 3 * substeps)
    start = xk
    for m in range(substeps):
        pts = [start] + [xs[:, 3 * m + j] for j in range(3)]
        for j in range(1, 4):
            xp = sum(c[r, j] * pts[r] for r in range(4))
            opti.subject_to(h / substeps * f(pts[j], uk) == xp)
        start = pts[3]
    return start, xs


def _ipopt_opts(max_iter: int = 3000, print_level: int = 0,
                wall_s: float | None = None, warm: bool = False) -> dict[str, Any]:
    """IPOPT on the NLP expanded to SX (2-3x faster per iteration than the MX graph).

    ``warm``: a primal-dual warm start (the multipliers of the last solve are set as
    initial values by the caller) with a small initial barrier parameter.
    """
    opts: dict[str, Any] = {"expand": True, "ipopt.print_level": print_level,
                            "print_time": False, "ipopt.sb": "yes",
                            "ipopt.max_iter": max_iter, "ipopt.tol": 1e-8}
    if wall_s is not None:
        opts["ipopt.max_wall_time"] = wall_s
    if warm:
        opts.update({"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-5,
                     "ipopt.warm_start_bound_push": 1e-6,
                     "ipopt.warm_start_slack_bound_push": 1e-6,
                     "ipopt.warm_start_mult_bound_push": 1e-6})
    return opts


def _fail_stats(exc: OptimalControlError) -> dict[str, Any]:
    """Iterations and wall time of a failed solve (from the error's statistics)."""
    return {"iterations": exc.stats.get("iter_count"), "wall_s": exc.stats.get("wall_s")}


def _solve(opti: Any, what: str) -> tuple[Any, dict[str, Any], float]:
    t0 = time.perf_counter()
    try:
        sol = opti.solve()
    except RuntimeError as exc:
        stats = dict(opti.stats())
        stats["wall_s"] = time.perf_counter() - t0
        status = str(stats.get("return_status", "unknown"))
        raise OptimalControlError(
            f"{what}: IPOPT did not solve the problem (status {status}, "
            f"{stats.get('iter_count', '?')} iterations): {str(exc).splitlines()[0]}",
            status=status, stats={k: v for k, v in stats.items()
                                  if isinstance(v, (int, float, str, bool))}) from None
    wall = time.perf_counter() - t0
    stats = dict(sol.stats())
    status = str(stats.get("return_status", "unknown"))
    if status not in SUCCESS:
        raise OptimalControlError(f"{what}: IPOPT status {status}", status=status)
    return sol, stats, wall


def _cvodes(f: Any, p: NDArray[np.float64], nx: int, nu: int) -> Any:
    """``x(h)`` from ``x0`` under constant ``u`` for ``x' = f(x, u, p)``: CVODES (BDF, 1e-10)."""
    import casadi as ca

    xs, us, hs = ca.MX.sym("x", nx), ca.MX.sym("u", nu), ca.MX.sym("h")
    ode = hs * f(xs, us, p)
    return ca.integrator("replay", "cvodes", {"x": xs, "p": ca.vertcat(us, hs), "ode": ode},
                         0.0, 1.0, {"abstol": 1e-10, "reltol": 1e-10})


def _interval_defects(f: Any, p: NDArray[np.float64], t: NDArray[np.float64],
                      x: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.float64]:
    """``|CVODES(x_k, u_k, h) - x_{k+1}|`` per interval and state ``(N, nx)``."""
    integ = _cvodes(f, p, x.shape[1], u.shape[1])
    out = np.zeros((len(u), x.shape[1]))
    for k in range(len(u)):
        end = np.asarray(integ(x0=x[k], p=np.concatenate([u[k], [t[k + 1] - t[k]]]))["xf"])
        out[k] = np.abs(end.ravel() - x[k + 1])
    return out


# --- parking ---------------------------------------------------------------------------


def design_params(setup: Setup) -> NDArray[np.float64]:
    """The ``p`` vector of ``model_design_rhs`` by label."""
    from slipwmr import generated as gen

    return vector(gen.describe("model_design_rhs").input("p").labels, setup.robot,
                  setup.traction)


def _augmented(rhs: Any, forces: Any) -> tuple[Any, Any]:
    """The design plant with its wheel speeds as states: ``z = [x (6), th1', th2']``.

    Returns ``f(z, a, p) -> z'`` (``a`` = wheel accelerations) and ``tau(z, a, p)``, the
    motor torques ``I_w th_i'' + r F_i`` that drive the wheels (Eq. 1b with the design
    plant's longitudinal forces ``F1, F2`` of ``model_design_forces``).
    """
    import casadi as ca

    z, a, p = ca.MX.sym("z", 8), ca.MX.sym("a", 2), ca.MX.sym("p", 9)
    x, w = z[:6], z[6:]
    fr = forces(x, w, p)
    i_w, r = p[2], p[5]
    f = ca.Function("design_aug", [z, a, p], [ca.vertcat(rhs(x, w, p), a)])
    tau = ca.Function("design_tau", [z, a, p], [i_w * a + r * fr[:2]])
    return f, tau


def _parking_nlp(f: Any, tau: Any, x0: NDArray[np.float64], n: int,
                 substeps: int | Sequence[int], bounds: Bounds, n_p: int
                 ) -> tuple[Any, Any, Any, Any, list[Any], Any, Any]:
    """The parking NLP on ``n`` intervals of ``substeps`` Radau IIA steps each.

    The wheel-speed bound holds at every stage point (they include every node but the
    first, where the wheels are at rest), the torque bound at every stage point and node.
    The final heading is within the tolerance of the parameter ``phi_goal`` (0 or
    ``+-2 pi``: the controllers' settle box wraps the heading).
    """
    import casadi as ca

    nx, nu = 8, 2
    opti = ca.Opti()
    big_t = opti.variable()
    xn = opti.variable(nx, n + 1)
    un = opti.variable(nu, n)
    pp = opti.parameter(n_p)
    phi_goal = opti.parameter()
    xsc = np.asarray(X_SCALE)[:, None]
    opti.set_linear_scale(xn, np.tile(xsc, (1, n + 1)))
    opti.set_linear_scale(un, np.full((nu, n), U_SCALE))
    stages = []
    subs = [substeps] * n if isinstance(substeps, int) else list(substeps)
    for k in range(n):
        end, xs = _shoot(opti, lambda x, u: f(x, u, pp), xn[:, k], un[:, k], big_t / n, nx,
                         subs[k])
        stages.append(xs)
        opti.set_linear_scale(xs, np.tile(xsc, (1, xs.shape[1])))
        opti.subject_to(xn[:, k + 1] == end)
        for j in range(xs.shape[1]):
            opti.subject_to(opti.bounded(-bounds.tau_max, tau(xs[:, j], un[:, k], pp),
                                         bounds.tau_max))
            opti.subject_to(opti.bounded(-bounds.w_max, xs[6:, j], bounds.w_max))
        opti.subject_to(opti.bounded(-bounds.tau_max, tau(xn[:, k], un[:, k], pp),
                                     bounds.tau_max))
    opti.subject_to(xn[:6, 0] == x0)
    opti.subject_to(xn[6:, 0] == 0)  # at rest: the wheels too
    opti.subject_to(xn[0, n] ** 2 + xn[1, n] ** 2 <= SETTLE_POS_M ** 2)
    opti.subject_to(opti.bounded(-SETTLE_PHI_RAD, xn[2, n] - phi_goal, SETTLE_PHI_RAD))
    opti.subject_to(xn[3:, n] == 0)  # at rest with the wheels stopped: an equilibrium
    opti.subject_to(opti.bounded(0.05, big_t, 120.0))
    # objective: T, plus a tiny smoothness term on the wheel accelerations against the
    # chattering of singular arcs (weight 1e-10 s per (rad/s^2)^2)
    opti.minimize(big_t + 1e-10 * ca.sumsqr(un[:, 1:] - un[:, :-1]))
    return opti, big_t, xn, un, stages, pp, phi_goal


def parking(start: Start | None = None, setup: Setup | None = None,
            bounds: Bounds | None = None, n_intervals: int = 32,
            t_guess: float | None = None, substeps: int = 2, max_iter: int = 600,
            refine: int = 0) -> OcpResult:
    """Minimum-time parking on the design plant (see the module notes).

    The wheel speeds are states and their accelerations the (piecewise-constant) inputs,
    so that the torque bound ``|I_w th_i'' + r F_i| <= tau_max`` of the robot world's
    motors applies (without it the optimum slams the wheels and exploits the design
    plant's unbounded low-speed slip forces, ``F = alpha sr`` with ``sr ~ r th'/eps_v``
    at rest: measured replay defect 4.7 cm / 0.34 rad at the Sec. 4.1 start).

    The NLP's variables are scaled (:data:`X_SCALE`, :data:`U_SCALE`) and expanded to SX.
    Stage 1: one Radau step per interval at ``eps_v = 0.1`` m/s from four pure-rolling
    initial guesses (forwards and backwards, to each heading of :func:`heading_goals`),
    every attempt recorded (``extra["stage1_attempts"]``). Stage 2: ``substeps`` Radau
    steps per interval from the stage-1 optimum of least ``T`` (the next one if it fails),
    continued along :data:`EPS_LADDER` down to the plant's ``eps_v``, each rung
    primal-dual warm-started from the last (:data:`WARM_DUALS`) and capped at
    :data:`RUNG_WALL_S`; a failed rung is bisected (at most :data:`MAX_BISECT` times).
    Every rung is recorded (``extra["continuation"]``: status, iterations, wall time,
    ``T``, the per-interval CVODES pose defect). The result is the solved rung of smallest
    ``eps_v`` whose replay is within :data:`REPLAY_POS_M` / :data:`REPLAY_PHI_RAD` per
    interval (smaller ``eps_v``, stiffer crossings of zero ground speed, larger defects;
    if no rung is, the smallest ``eps_v`` solved, ``replay_within_tolerance`` False);
    ``extra["eps_v_solved"]`` and ``extra["plant_eps_v_reached"]`` say which. If no
    attempt solves the first rung, :class:`OptimalControlError`.

    Args:
        start: the start pose at rest (default the Sec. 4.1 one).
        setup: robot and traction (default Sec. 4.1).
        bounds: wheel-speed and torque bounds (default the robot world's).
        n_intervals: shooting intervals ``N``.
        t_guess: initial guess of ``T`` (default: the pure-rolling path at 60 % speed).
        substeps: Radau steps per interval in stage 2.
        max_iter: IPOPT iteration limit per rung of the continuation (the first rung,
            stages 1 and 2, and each refinement get :data:`FIRST_RUNG_FACTOR` times it).
        refine: rounds of mesh refinement after the continuation (intervals whose CVODES
            replay misses the next node by more than :data:`REFINE_TOL` get
            :data:`REFINE_FACTOR` times the Radau steps, re-solved warm-started; a failed
            refinement keeps the last solution and says so in ``extra["refinements"]``).
            Off by default: from the Sec. 4.1 start one round left the eta_dot defect at
            0.036 m/s (the optimiser moves the zero-crossing exploit, see the README).

    Raises:
        InvalidParameterError: ``n_intervals < 4`` or ``substeps < 1``.
        OptimalControlError: IPOPT fails or the problem is infeasible.
    """
    from slipwmr import generated as gen

    start = start or Start()
    setup = setup or Setup()
    bounds = bounds or Bounds.robot_world()
    require(isinstance(n_intervals, int) and n_intervals >= 4, "n_intervals", n_intervals,
            "must be an integer >= 4")
    require(isinstance(substeps, int) and substeps >= 1, "substeps", substeps,
            "must be an integer >= 1")
    rhs = gen.load("model_design_rhs")
    info = gen.describe("model_design_rhs")
    f, tau = _augmented(rhs, gen.load("model_design_forces"))
    p = design_params(setup)
    x0 = start.state()
    nu, n = 2, n_intervals
    rb = setup.robot
    what = f"parking from ({fmt(start.x0)}, {fmt(start.y0)}, {fmt(start.phi0)})"

    eps_idx = list(info.input("p").labels).index("eps_v")
    eps_plant = float(p[eps_idx])
    ladder = [e for e in EPS_LADDER if e > eps_plant] + [eps_plant]

    def with_eps(eps: float) -> NDArray[np.float64]:
        pe = p.copy()
        pe[eps_idx] = eps
        return pe

    # stage 1: one Radau step per interval at the first rung, from each pure-rolling guess
    # (forwards and backwards to the goal); the solved ones, best T first, seed stage 2
    opti, big_t, xn, un, stages, pp, pg = _parking_nlp(f, tau, x0, n, 1, bounds, len(p))
    opti.set_value(pp, with_eps(ladder[0]))
    opti.solver("ipopt", _ipopt_opts(FIRST_RUNG_FACTOR * max_iter))
    attempts: list[dict[str, Any]] = []
    seeds: list[tuple[float, NDArray[np.float64], NDArray[np.float64], float]] = []
    wall, iters = 0.0, 0
    for (name, goal), (guess, ug, t0) in _kinematic_guesses(x0, n, rb, rb.r * bounds.w_max,
                                                            t_guess).items():
        opti.set_value(pg, goal)
        opti.set_initial(xn, guess)
        for k, xs in enumerate(stages):
            opti.set_initial(xs, np.repeat(guess[:, k + 1:k + 2], 3, axis=1))
        opti.set_initial(big_t, t0)
        opti.set_initial(un, ug)
        try:
            sol, stats, w = _solve(opti, f"{what} (stage 1, {name} guess to phi = "
                                         f"{fmt(goal)}, eps_v = {fmt(ladder[0])})")
        except OptimalControlError as exc:
            attempts.append({"stage": 1, "guess": name, "phi_goal": goal, "eps_v": ladder[0],
                             "status": exc.status, **_fail_stats(exc)})
            wall += float(exc.stats.get("wall_s", 0.0))
            continue
        wall += w
        iters += int(stats["iter_count"])
        attempts.append({"stage": 1, "guess": name, "phi_goal": goal, "eps_v": ladder[0],
                         "status": str(stats["return_status"]),
                         "iterations": int(stats["iter_count"]), "wall_s": w,
                         "t_opt_s": float(sol.value(big_t))})
        seeds.append((float(sol.value(big_t)), np.asarray(sol.value(xn)),
                      np.asarray(sol.value(un)), goal))
    if not seeds:
        raise OptimalControlError(
            f"{what}: stage 1 solved from no initial guess ("
            + ", ".join(f"{a['guess']}: {a['status']}" for a in attempts) + ")",
            status=str(attempts[-1]["status"]), stats={"attempts": attempts})
    seeds.sort(key=lambda s: s[0])
    # stage 2: substeps Radau steps per interval along the eps_v ladder, warm-started
    o2, t2, x2, u2, st2, pp2, pg2 = _parking_nlp(f, tau, x0, n, substeps, bounds, len(p))
    frac = np.linspace(0.0, 1.0, 3 * substeps + 1)[1:]
    solved: list[dict[str, Any]] = []
    best = None
    for t1, x1, u1, goal in seeds:  # the first rung from each stage-1 optimum until one solves
        o2.set_value(pg2, goal)
        phi_goal = goal
        o2.set_initial(t2, t1)
        o2.set_initial(x2, x1)
        o2.set_initial(u2, u1)
        for k, xs in enumerate(st2):  # the stage points on the chord between the nodes
            o2.set_initial(xs, x1[:, k:k + 1] + np.outer(x1[:, k + 1] - x1[:, k], frac))
        o2.solver("ipopt", _ipopt_opts(FIRST_RUNG_FACTOR * max_iter))
        o2.set_value(pp2, with_eps(ladder[0]))
        try:
            sol2, stats, w = _solve(o2, f"{what} (eps_v = {fmt(ladder[0])})")
        except OptimalControlError as exc:
            solved.append({"eps_v": ladder[0], "status": exc.status, **_fail_stats(exc)})
            wall += float(exc.stats.get("wall_s", 0.0))
            continue
        best = (ladder[0], sol2, stats, w)
        break
    if best is None:
        raise OptimalControlError(
            f"{what}: stage 2 at eps_v = {fmt(ladder[0])} solved from no stage-1 optimum "
            f"({', '.join(str(s['status']) for s in solved)})",
            status=str(solved[-1]["status"]), stats={"attempts": attempts + solved})
    rungs: list[tuple[float, Any, dict[str, Any], dict[str, Any]]] = []

    def keep(eps: float, sol2: Any, stats: dict[str, Any], w: float) -> None:
        entry = {"eps_v": eps, "status": str(stats["return_status"]),
                 "t_opt_s": float(sol2.value(t2)), "iterations": int(stats["iter_count"]),
                 "wall_s": w}
        solved.append(entry)
        rungs.append((eps, sol2, stats, entry))

    keep(*best)
    wall += best[3]
    iters += int(best[2]["iter_count"])
    # the later rungs; a failed rung is bisected (geometric mean with the last solved
    # eps_v, at most MAX_BISECT times in all) before the continuation gives up
    todo = list(ladder[1:])
    bisected = 0
    while todo:
        eps = todo[0]
        o2.solver("ipopt", _ipopt_opts(max_iter, wall_s=RUNG_WALL_S, warm=WARM_DUALS))
        o2.set_initial(best[1].value_variables())
        if WARM_DUALS:
            o2.set_initial(o2.lam_g, best[1].value(o2.lam_g))
        o2.set_value(pp2, with_eps(eps))
        try:
            sol2, stats, w = _solve(o2, f"{what} (eps_v = {fmt(eps)})")
        except OptimalControlError as exc:
            solved.append({"eps_v": eps, "status": exc.status, **_fail_stats(exc)})
            wall += float(exc.stats.get("wall_s", 0.0))
            if bisected >= MAX_BISECT:
                break
            bisected += 1
            todo.insert(0, math.sqrt(best[0] * eps))
            continue
        todo.pop(0)
        best = (eps, sol2, stats, w)
        wall += w
        iters += int(stats["iter_count"])
        keep(*best)
    # the result: the solved rung of smallest eps_v whose per-interval CVODES replay lands
    # within REPLAY_POS_M / REPLAY_PHI_RAD of every next node (smaller eps_v, stiffer
    # crossings of zero ground speed, larger defects); if none does, the smallest eps_v
    # solved, and replay_within_tolerance says so
    chosen = None
    for eps, sol2, stats, entry in reversed(rungs):
        tr = float(sol2.value(t2))
        xr = np.asarray(sol2.value(x2)).T
        ur = np.asarray(sol2.value(u2)).T.reshape(n, nu)
        tt = np.linspace(0.0, tr, n + 1)
        per = _interval_defects(f, with_eps(eps), tt, xr, ur)
        entry["replay_pose_defect_m"] = float(np.max(np.hypot(per[:, 0], per[:, 1])))
        entry["replay_heading_defect_rad"] = float(np.max(per[:, 2]))
        ok = (entry["replay_pose_defect_m"] <= REPLAY_POS_M
              and entry["replay_heading_defect_rad"] <= REPLAY_PHI_RAD)
        if chosen is None or ok:
            chosen = (eps, stats, tr, xr, ur, tt, ok)
        if ok:
            break
    assert chosen is not None
    eps_solved, stats, t_opt, x, u, t, replay_ok = chosen
    pe = with_eps(eps_solved)
    # mesh refinement: an interval whose replay misses its next node by more than
    # REFINE_TOL in any state (a wheel's ground speed crossing zero inside it, where the
    # slip force spikes between stage points) gets REFINE_FACTOR times the Radau steps
    subs = [substeps] * n
    refinements: list[dict[str, Any]] = []
    for _ in range(refine):
        per = _interval_defects(f, pe, t, x, u)
        bad = [k for k in range(n) if np.max(per[k, :6]) > REFINE_TOL]
        if not bad:
            break
        subs = [s * REFINE_FACTOR if k in bad else s for k, s in enumerate(subs)]
        o3, t3, x3, u3, st3, pp3, pg3 = _parking_nlp(f, tau, x0, n, subs, bounds, len(p))
        o3.set_value(pg3, phi_goal)
        o3.set_initial(t3, t_opt)
        o3.set_initial(x3, x.T)
        o3.set_initial(u3, u.T)
        for k, xs in enumerate(st3):
            fr = np.linspace(0.0, 1.0, 3 * subs[k] + 1)[1:]
            o3.set_initial(xs, x[k][:, None] + np.outer(x[k + 1] - x[k], fr))
        o3.set_value(pp3, pe)
        o3.solver("ipopt", _ipopt_opts(FIRST_RUNG_FACTOR * max_iter))
        try:
            sol3, st, w = _solve(o3, f"{what} (refined, eps_v = {fmt(eps_solved)})")
        except OptimalControlError as exc:
            refinements.append({"intervals": bad, "status": exc.status})
            break
        wall += w
        iters += int(st["iter_count"])
        stats = st
        t_opt = float(sol3.value(t3))
        x = np.asarray(sol3.value(x3)).T
        u = np.asarray(sol3.value(u3)).T.reshape(n, nu)
        t = np.linspace(0.0, t_opt, n + 1)
        refinements.append({"intervals": bad, "status": str(st["return_status"]),
                            "t_opt_s": t_opt, "iterations": int(st["iter_count"])})
    per = _interval_defects(f, pe, t, x, u)
    defects = np.max(per, axis=0)
    if refinements:  # the tolerance check of the result as refined
        replay_ok = bool(np.max(np.hypot(per[:, 0], per[:, 1])) <= REPLAY_POS_M
                         and np.max(per[:, 2]) <= REPLAY_PHI_RAD)
    end = _replay_open_loop(f, pe, t, x[0], u)
    torques = np.array([np.asarray(tau(x[k], u[k], pe)).ravel() for k in range(n)])
    labels = (*info.input("x").labels, *info.input("u").labels)
    return OcpResult("parking", "model_design_rhs", str(stats["return_status"]),
                     iters, wall, t_opt, t, x, u, labels, ("th1_ddot", "th2_ddot"), bounds,
                     float(np.max(defects)),
                     {"start": asdict(start),
                      "peak_wheel_speed_rad_s": float(np.max(np.abs(x[:, 6:]))),
                      "peak_node_torque_N_m": float(np.max(np.abs(torques))),
                      "substeps": substeps, "substeps_per_interval": subs,
                      "refinements": refinements, "eps_v_plant": eps_plant,
                      "eps_v_solved": eps_solved,
                      "plant_eps_v_reached": eps_solved == eps_plant,
                      "replay_within_tolerance": replay_ok,
                      "replay_tolerance": {"position_m": REPLAY_POS_M,
                                           "heading_rad": REPLAY_PHI_RAD},
                      "continuation": solved, "stage1_attempts": attempts,
                      "replay_defect_per_state": dict(zip(labels, defects.tolist(),
                                                          strict=True)),
                      "open_loop_replay": {
                          "eps_v": eps_solved,
                          "final_position_error_m": float(math.hypot(end[0], end[1])),
                          "final_heading_error_rad": _wrapped_abs(end[2]),
                          "defect_position_m": float(math.hypot(end[0] - x[-1, 0],
                                                                end[1] - x[-1, 1])),
                          "defect_heading_rad": float(abs(end[2] - x[-1, 2])),
                          "final_state": dict(zip(labels, end.tolist(), strict=True))},
                      "open_loop_replay_plant_eps": _pose_miss(
                          _replay_open_loop(f, p, t, x[0], u), x[-1]),
                      "final_position_error_m": float(math.hypot(x[-1, 0], x[-1, 1])),
                      "final_heading_error_rad": _wrapped_abs(x[-1, 2]),
                      "heading_goal_rad": phi_goal,
                      "tolerance": {"position_m": SETTLE_POS_M,
                                    "heading_rad": SETTLE_PHI_RAD,
                                    "at_rest": True}})


def _wrapped_abs(phi: float) -> float:
    """``|phi|`` wrapped to ``[0, pi]`` (the settle box's heading error)."""
    return float(abs(math.atan2(math.sin(phi), math.cos(phi))))


def _pose_miss(end: NDArray[np.float64], node: NDArray[np.float64]) -> dict[str, float]:
    """Final pose error of a replay, absolute and against the optimum's last node."""
    return {"final_position_error_m": float(math.hypot(end[0], end[1])),
            "final_heading_error_rad": _wrapped_abs(end[2]),
            "defect_position_m": float(math.hypot(end[0] - node[0], end[1] - node[1])),
            "defect_heading_rad": float(abs(end[2] - node[2]))}


def _replay_open_loop(f: Any, p: NDArray[np.float64], t: NDArray[np.float64],
                      z0: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.float64]:
    """The optimal inputs applied open loop from the start (CVODES): the final state."""
    integ = _cvodes(f, p, len(z0), u.shape[1])
    z = np.asarray(z0, dtype=float)
    for k in range(len(u)):
        z = np.asarray(integ(x0=z, p=np.concatenate([u[k], [t[k + 1] - t[k]]]))["xf"]).ravel()
    return z


def _kinematic_guesses(x0: NDArray[np.float64], n: int, rb: RobotParams, v_max: float,
                       t_guess: float | None
                       ) -> dict[tuple[str, float],
                                 tuple[NDArray[np.float64], NDArray[np.float64], float]]:
    """The pure-rolling guesses of :func:`_kinematic_guess`, forwards and backwards, to
    each final heading of :func:`heading_goals`: ``{(name, phi_goal): guess}``."""
    return {(name, goal): _kinematic_guess(x0, n, rb, v_max, t_guess, reverse=rev,
                                           phi_goal=goal)
            for goal in heading_goals(float(x0[2]))
            for name, rev in (("forward", False), ("reverse", True))}


def heading_goals(phi0: float) -> tuple[float, ...]:
    """The final headings the parking problem is solved to: 0 and the multiple of
    ``2 pi`` on the start's side (``2 pi sign(phi0)``; the settle box wraps the heading,
    and a robot at ``phi0 = 3`` may park faster at ``2 pi`` than at 0). Farther windings
    need a net turn of more than ``2 pi - |phi0|`` beyond these two and are not tried."""
    if phi0 == 0.0:
        return (0.0,)
    return (0.0, math.copysign(2.0 * math.pi, phi0))


def _kinematic_guess(x0: NDArray[np.float64], n: int, rb: RobotParams, v_max: float,
                     t_guess: float | None, reverse: bool = False,
                     phi_goal: float | None = None
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """A pure-rolling path at 60 % of the bound: turn to the goal, drive, turn to 0.

    ``reverse``: turn the back to the goal and drive backwards. ``phi_goal``: the last
    turn ends at exactly this heading (default: the nearest multiple of ``2 pi``, which
    the wrapped turns reach).

    Returns node states ``(8, n+1)`` (the design state and the wheel speeds), wheel
    accelerations ``(2, n)`` and ``T``: consistent with the kinematics (Eq. 9), so the
    slip states start near their quasi-steady values.
    """
    v = 0.6 * v_max
    w = v / rb.b
    dist = math.hypot(x0[0], x0[1])
    head = math.atan2(-x0[1], -x0[0])
    if reverse:
        head, v = head + math.pi, -v
    turn1 = math.atan2(math.sin(head - x0[2]), math.cos(head - x0[2]))
    turn2 = math.atan2(math.sin(-head), math.cos(-head))
    if phi_goal is not None:
        turn2 = phi_goal - (x0[2] + turn1)
    segs = [(abs(turn1) / w, 0.0, math.copysign(w, turn1)), (dist / abs(v), v, 0.0),
            (abs(turn2) / w, 0.0, math.copysign(w, turn2))]
    total = sum(s[0] for s in segs)
    big_t = t_guess if t_guess is not None else max(total, 0.1)
    h = big_t / n
    xs = np.zeros((6, n + 1))
    us = np.zeros((2, n))
    xs[:, 0] = x0
    for k in range(n):
        tk = (k + 0.5) * h * total / big_t
        acc = 0.0
        vk = wk = 0.0
        for dur, sv, sw in segs:
            if tk < acc + dur:
                vk, wk = sv, sw
                break
            acc += dur
        scale = total / big_t
        vk, wk = vk * scale, wk * scale
        x, y, ph = xs[:3, k]
        xs[:3, k + 1] = [x + h * vk * math.cos(ph), y + h * vk * math.sin(ph), ph + h * wk]
        v1, v2 = vk + rb.b * wk, vk - rb.b * wk  # phi' = (v1 - v2)/(2b)
        xs[3:, k + 1] = [0.0, v1, v2]
        us[:, k] = [v1 / rb.r, v2 / rb.r]
    xs[3:, -1] = 0.0
    us[:, -1] = 0.0
    # wheel speeds as states (node k carries the speed of interval k), accelerations between
    wheels = np.concatenate([np.zeros((2, 1)), us[:, 1:], np.zeros((2, 1))], axis=1)
    return np.vstack([xs, wheels]), np.diff(wheels, axis=1) / h, big_t


def start_set(n: int = 20, seed: int = 16, half_width: float = 2.0) -> list[Start]:
    """``n`` seeded random starts in the box ``+-half_width`` m, any heading, off the goal."""
    rng = np.random.default_rng(seed)
    out: list[Start] = []
    while len(out) < n:
        x, y = rng.uniform(-half_width, half_width, 2)
        if math.hypot(x, y) < 0.2:
            continue
        out.append(Start(float(x), float(y), float(rng.uniform(-math.pi, math.pi))))
    return out


# --- turning ---------------------------------------------------------------------------


def _full(robot: RobotParams, tyre: TyreParams) -> tuple[Any, NDArray[np.float64], Any]:
    from slipwmr import generated as gen

    info = gen.describe("model_full_rhs")
    p = vector(info.input("p").labels, extra=full_plant_params(robot, tyre))
    return gen.load("model_full_rhs"), p, info


#: initial guesses of :func:`steady_turn`: (circle radius / tyre limit, lateral speed /
#: speed); every one is solved and the tightest circle kept
STEADY_GUESSES = ((1.3, -0.1), (2.0, -0.05), (1.0, -0.3), (4.0, 0.0), (0.8, -0.5))


def steady_turn(speed: float, tyre: TyreParams | None = None, robot: RobotParams | None = None,
                bounds: Bounds | None = None) -> dict[str, Any]:
    """The tightest steady left-hand circle at ``speed`` of ``P_o`` on the full plant.

    Unknowns: the body-frame state ``[eta', v1, v2, th1', th2']`` and the torques; the
    equilibrium conditions are ``d/dt [eta', v1, v2, th1', th2'] = 0`` of
    ``model_full_rhs``, ``|v_Po| = speed``; the objective maximises the yaw rate, so the
    radius ``R = speed / |phi'|`` is the smallest steady one.

    Raises:
        InvalidParameterError: ``speed <= 0``.
        OptimalControlError: no steady circle found.
    """
    import casadi as ca

    require(math.isfinite(speed) and speed > 0, "speed", speed, "must be > 0")
    tyre = tyre or TyreParams()
    robot = robot or RobotParams()
    bounds = bounds or Bounds.robot_world()
    rhs, p, _ = _full(robot, tyre)
    from slipwmr.turning import tyre_peaks

    peaks = tyre_peaks(tyre, robot)
    limit = robot.m * speed**2 / peaks.f3_peak_N
    opti = ca.Opti()
    z = opti.variable(5)  # eta', v1, v2, th1', th2'
    tau = opti.variable(2)
    x = ca.vertcat(0, 0, 0, z)
    xd = rhs(x, tau, p)
    opti.subject_to(xd[3:] == 0)
    opti.subject_to(xd[0] ** 2 + xd[1] ** 2 == speed**2)
    opti.subject_to(opti.bounded(-bounds.tau_max, tau, bounds.tau_max))
    opti.subject_to(opti.bounded(-bounds.w_max, z[3:], bounds.w_max))
    # a box on the body velocities (they cannot exceed the speed by much on a circle):
    # without it IPOPT's iterates run off along the wheel spins
    opti.subject_to(opti.bounded(-speed, z[:3], 2 * speed))
    opti.subject_to(xd[2] >= 0)
    opti.minimize(-xd[2])
    opti.solver("ipopt", _ipopt_opts())
    # IPOPT is local and, from one guess, reported Infeasible_Problem_Detected for 7 of 26
    # (mu, speed) draws of the turning comparison: the best of STEADY_GUESSES (circle at a
    # multiple of the tyre limit, lateral speed as a fraction of the speed, no wheel slip)
    best: tuple[Any, dict[str, Any], float] | None = None
    failures: list[OptimalControlError] = []
    wall = 0.0
    for factor, lat in STEADY_GUESSES:
        w0 = speed / (factor * limit)
        opti.set_initial(z, [lat * speed, speed + w0 * robot.b, speed - w0 * robot.b,
                             (speed + w0 * robot.b) / robot.r, (speed - w0 * robot.b) / robot.r])
        opti.set_initial(tau, 0.0)
        try:
            sol_k, stats_k, wall_k = _solve(opti, f"steady turn at {fmt(speed)} m/s")
        except OptimalControlError as exc:
            failures.append(exc)
            continue
        wall += wall_k
        if best is None or float(sol_k.value(xd[2])) > float(best[0].value(xd[2])):
            best = (sol_k, stats_k, wall_k)
    if best is None:
        raise failures[-1]
    sol, stats, _ = best
    yaw = float(sol.value(xd[2]))
    radius = speed / abs(yaw)
    zv = np.asarray(sol.value(z)).ravel()
    return {"problem": "steady_turn", "plant": "model_full_rhs", "speed_m_s": speed,
            "mu": tyre.mu, "status": str(stats["return_status"]),
            "iterations": int(stats["iter_count"]), "solve_time_s": wall,
            "radius_m": radius, "yaw_rate_rad_s": yaw,
            "tyre_limit_radius_m": limit, "radius_over_tyre_limit": radius / limit,
            "state": dict(zip(("eta_dot", "v1", "v2", "th1_dot", "th2_dot"), zv.tolist(),
                              strict=True)),
            "torques_N_m": np.asarray(sol.value(tau)).ravel().tolist(),
            "guesses": len(STEADY_GUESSES), "guesses_failed": len(failures),
            "bounds": asdict(bounds)}


#: :func:`turn_entry`'s default end: a steady turn within 1 % of the tightest circle's yaw
ENTRY_YAW_FRACTION = 0.99
#: :func:`turn_entry`'s guesses of the final time, as multiples of its rule's guess; each is
#: solved and the shortest time kept (IPOPT is local: at mu = 0.12, 1.1 m/s the guesses
#: ended at 1.82 s and 0.67 s; a continuation from looser circles, tried, took more
#: iterations than it saved)
ENTRY_T_FACTORS = (1.0, 2.0, 0.5)


def _full_augmented(rhs: Any, p: NDArray[np.float64]) -> tuple[Any, Any]:
    """The full plant with wheel accelerations as inputs: ``f(x, a) -> x'``, ``tau(x, a)``.

    ``tau = I_w a + r F_i`` (Eq. 1b with the full plant's longitudinal forces of
    ``model_full_forces``) is the motor torque that gives the wheels the acceleration
    ``a``; replacing the torque input by ``a`` removes the wheel-spin mode (rate ~ 1e4
    1/s at speed, unstable beyond the tyre's peak), which the Radau steps damp instead of
    following: measured at mu = 0.3, 2 m/s, torque inputs left a replay defect of
    2.9 rad/s in the wheel speeds, accelerations 5 mm/s in the body speeds.
    """
    import casadi as ca

    from slipwmr import generated as gen

    forces = gen.load("model_full_forces")
    x, a = ca.MX.sym("x", 8), ca.MX.sym("a", 2)
    i_w, r = float(p[2]), float(p[5])
    tau = ca.Function("full_tau", [x, a], [i_w * a + r * forces(x, p)[:2]])
    f = ca.Function("full_aug", [x, a], [ca.vertcat(rhs(x, tau(x, a), p)[:6], a)])
    return f, tau


def turn_entry(speed: float, tyre: TyreParams | None = None, robot: RobotParams | None = None,
               bounds: Bounds | None = None, yaw_rate: float | None = None,
               n_intervals: int = 30, substeps: int = 2, max_iter: int = 1000,
               t_guess: float | None = None,
               t_factors: Sequence[float] = ENTRY_T_FACTORS,
               steady: Mapping[str, Any] | None = None) -> OcpResult:
    """The time-optimal entry from straight driving at ``speed`` into a steady turn.

    Start: driving straight at ``speed`` with rolling wheels (an equilibrium of the full
    plant at zero torque). End: a steady left turn of the full plant at the same speed of
    ``P_o`` (its body-frame rates zero under a torque within the bound, wheels not
    accelerating) whose yaw rate is at least ``yaw_rate`` (default:
    :data:`ENTRY_YAW_FRACTION` of the tightest circle's, :func:`steady_turn`): the least
    time any controller under the same bounds needs to reach a circle that tight.
    Multiple shooting on ``model_full_rhs`` with the wheel
    accelerations as inputs (:func:`_full_augmented`), ``substeps`` Radau IIA steps per
    interval, the torque and wheel-speed bounds at every node and stage point. The
    final-time guesses ``t_factors x t_guess`` (default :data:`ENTRY_T_FACTORS` x a rule
    of speed and friction) are each solved; the shortest time is the result. ``steady``:
    :func:`steady_turn`'s result at the same speed, tyre, robot and bounds, when the
    caller has it already (else it is solved here).

    Raises:
        InvalidParameterError: ``speed <= 0``, ``yaw_rate <= 0``, ``n_intervals < 4``.
        OptimalControlError: IPOPT fails (status in the error) or no steady turn exists.
    """
    import casadi as ca

    require(math.isfinite(speed) and speed > 0, "speed", speed, "must be > 0")
    require(isinstance(n_intervals, int) and n_intervals >= 4, "n_intervals", n_intervals,
            "must be an integer >= 4")
    tyre = tyre or TyreParams()
    robot = robot or RobotParams()
    bounds = bounds or Bounds.robot_world()
    ss = steady if steady is not None else steady_turn(speed, tyre, robot, bounds)
    # the tightest circle's own yaw rate is a single point of the end set (no interior:
    # IPOPT then ended Infeasible or at its iteration limit in 2 of 5 cases measured)
    target = ENTRY_YAW_FRACTION * ss["yaw_rate_rad_s"] if yaw_rate is None else yaw_rate
    require(math.isfinite(target) and target > 0, "yaw_rate", target, "must be > 0")
    rhs, p, info = _full(robot, tyre)
    f, tau = _full_augmented(rhs, p)
    n, nx = n_intervals, 8
    x0 = np.array([0.0, 0.0, 0.0, 0.0, speed, speed, speed / robot.r, speed / robot.r])
    zss = np.array(list(ss["state"].values()))
    opti = ca.Opti()
    big_t, xn, un = opti.variable(), opti.variable(nx, n + 1), opti.variable(2, n)
    tau_end = opti.variable(2)
    stages = []
    for k in range(n):
        end, xs = _shoot(opti, f, xn[:, k], un[:, k], big_t / n, nx, substeps)
        stages.append(xs)
        opti.subject_to(xn[:, k + 1] == end)
        for j in range(xs.shape[1]):
            opti.subject_to(opti.bounded(-bounds.tau_max, tau(xs[:, j], un[:, k]),
                                         bounds.tau_max))
            opti.subject_to(opti.bounded(-bounds.w_max, xs[6:, j], bounds.w_max))
        opti.subject_to(opti.bounded(-bounds.tau_max, tau(xn[:, k], un[:, k]), bounds.tau_max))
    opti.subject_to(xn[:, 0] == x0)
    xd = rhs(xn[:, n], tau_end, p)
    opti.subject_to(xd[3:] == 0)  # a steady turn: body rates and wheel spins constant
    opti.subject_to(opti.bounded(-bounds.tau_max, tau_end, bounds.tau_max))
    opti.subject_to(xd[0] ** 2 + xd[1] ** 2 == speed**2)
    opti.subject_to(opti.bounded(1e-3, big_t, 20.0))
    opti.minimize(big_t)
    # the entry takes about the time the tyre's peak force needs to build the turn's
    # lateral speed and yaw rate: 0.43 s at mu = 0.3, 2 m/s (measured); scaled by v / mu
    t0 = t_guess or 0.45 * (speed / 2.0) * (0.3 / tyre.mu)
    opti.solver("ipopt", _ipopt_opts(max_iter))
    yaw_min = opti.parameter()
    opti.subject_to(xd[2] >= yaw_min)
    opti.set_value(yaw_min, target)
    failures: list[OptimalControlError] = []
    best: tuple[Any, dict[str, Any], float] | None = None
    tried: list[dict[str, Any]] = []
    for factor in t_factors:  # every guess of the final time; the shortest T is kept
        tg = factor * t0
        for k in range(n + 1):  # the body-frame state on the chord to the tightest circle
            xg = x0.copy()
            xg[3:] = x0[3:] + (k / n) * (zss - x0[3:])
            opti.set_initial(xn[:, k], xg)
            if k < n:
                opti.set_initial(stages[k], np.repeat(xg[:, None], 3 * substeps, axis=1))
                opti.set_initial(un[:, k], (zss[3:] - x0[6:]) / tg)
        opti.set_initial(tau_end, ss["torques_N_m"])
        opti.set_initial(big_t, tg)
        try:
            sol_k, stats_k, wall_k = _solve(opti, f"turn entry at {fmt(speed)} m/s, mu = "
                                                  f"{fmt(tyre.mu)} (guess T = {fmt(tg)} s)")
        except OptimalControlError as exc:
            failures.append(exc)
            tried.append({"t_guess_s": tg, "status": exc.status})
            continue
        t_k = float(sol_k.value(big_t))
        tried.append({"t_guess_s": tg, "status": str(stats_k["return_status"]), "t_opt_s": t_k,
                      "iterations": int(stats_k["iter_count"]), "solve_time_s": wall_k})
        if best is None or t_k < float(best[0].value(big_t)):
            best = (sol_k, stats_k, wall_k)
    if best is None:
        raise failures[-1]
    sol, stats, wall = best
    t_opt = float(sol.value(big_t))
    t = np.linspace(0.0, t_opt, n + 1)
    x = np.asarray(sol.value(xn)).T
    u = np.asarray(sol.value(un)).T.reshape(n, 2)
    defects = _interval_defects(lambda xx, uu, _p: f(xx, uu), p, t, x, u)
    torques = np.array([np.asarray(tau(x[k], u[k])).ravel() for k in range(n)])
    return OcpResult(
        problem="turn_entry", plant="model_full_rhs", status=str(stats["return_status"]),
        iterations=int(stats["iter_count"]), solve_time_s=wall, t_opt_s=t_opt, t=t, x=x, u=u,
        labels_x=tuple(info.input("x").labels), labels_u=("th1_ddot", "th2_ddot"),
        bounds=bounds, replay_defect=float(defects.max()),
        extra={"speed_m_s": speed, "mu": tyre.mu, "yaw_rate_target_rad_s": target,
               "yaw_rate_end_rad_s": float(sol.value(xd[2])),
               "radius_end_m": speed / float(sol.value(xd[2])),
               "steady_turn_radius_m": ss["radius_m"], "t_guesses": tried,
               "replay_defect_per_state": defects.max(axis=0).tolist(),
               "torques_N_m": torques.tolist(),
               "end_torques_N_m": np.asarray(sol.value(tau_end)).ravel().tolist()})


# --- CLI -------------------------------------------------------------------------------


def add_parser(subparsers: Any) -> None:
    """Register ``slipwmr optimal``."""
    p = subparsers.add_parser(
        "optimal", help="minimum-time parking optimum from a start, or the tightest turn and "
                        "its time-optimal entry (optimal.json)",
        description="Minimum-time parking on the design plant under the robot world's "
                    "wheel-speed and torque bounds (CasADi Opti + IPOPT); writes optimal.json "
                    "with the solver status, optimal time, bounds and trajectory.")
    d = Start()
    p.add_argument("--x0", type=float, default=d.x0)
    p.add_argument("--y0", type=float, default=d.y0)
    p.add_argument("--phi0", type=float, default=d.phi0)
    p.add_argument("--params", default=None, help="TOML parameter file ([robot], [traction])")
    p.add_argument("--intervals", type=int, default=32, help="shooting intervals N")
    p.add_argument("--w-max", type=float, default=None, help="wheel-speed bound [rad/s]")
    p.add_argument("--tau-max", type=float, default=None, help="motor torque bound [N m]")
    p.add_argument("--turn-speed", type=float, default=None,
                   help="instead of parking: the tightest steady turn at this speed and the "
                        "time-optimal entry into it from straight driving (full plant)")
    p.add_argument("--out", required=True, help="output directory")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """``slipwmr optimal``: solve and write ``optimal.json`` atomically."""
    from slipwmr.outputs import atomic_output_dir, check_output_target, dumps_json
    from slipwmr.params import load_config

    out = Path(args.out)
    check_output_target(out)
    cfg = load_config(args.params)
    setup = cfg.setup()
    b = Bounds.robot_world()
    b = Bounds(w_max=b.w_max if args.w_max is None else args.w_max,
               tau_max=b.tau_max if args.tau_max is None else args.tau_max)
    if getattr(args, "turn_speed", None) is not None:  # the turning problems ([tyre], [robot])
        steady = steady_turn(args.turn_speed, cfg.tyre, cfg.robot, b)
        entry = turn_entry(args.turn_speed, cfg.tyre, cfg.robot, b, steady=steady)
        with atomic_output_dir(out) as tmp:
            (Path(tmp) / "optimal.json").write_text(dumps_json(
                {"steady_turn": steady, "turn_entry": entry.to_json()}))
        print(f"tightest steady turn at {fmt(args.turn_speed)} m/s: radius "
              f"{steady['radius_m']:.4f} m ({steady['radius_over_tyre_limit']:.3f} x the tyre "
              f"limit); time-optimal entry {entry.t_opt_s:.4f} s ({entry.status}); "
              f"optimal.json written to {out}")
        return 0
    res = parking(Start(args.x0, args.y0, args.phi0), setup, b, args.intervals)
    with atomic_output_dir(out) as tmp:
        (Path(tmp) / "optimal.json").write_text(dumps_json(res.to_json()))
    print(f"optimal parking time {res.t_opt_s:.4f} s ({res.status}, {res.iterations} "
          f"iterations, {res.solve_time_s:.2f} s; eps_v = {fmt(res.extra['eps_v_solved'])}, "
          f"replay within tolerance: {res.extra['replay_within_tolerance']}); "
          f"optimal.json written to {out}")
    return 0

