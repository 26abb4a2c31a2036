"""Benchmark of the closed-loop engine: ``python -m benchmarks.bench [--json FILE]``.

Run from the repository root (``make bench``); it lives outside the runtime package.

One scenario of the full slip plant (``model_full_rhs``: Magic Formula traction,
wheel spin dynamics, torque inputs) is run side by side, interleaved, and the
median of several repeats is reported. The default scenario is the very loop
``slipwmr turn`` runs (:func:`turning_scenario`: loop, tyre, gains, sampling and start
all from :mod:`slipwmr.turning`, Sec. 4.2's mu = 0.3, v = 2 m/s, a shorter horizon);
the bench keeps no parameter values of its own. Cases:

* ``engine_compiled`` -- :func:`slipwmr.engine.simulate`, compiled backend (warm cache);
* ``engine_vm`` -- the same horizon Function in CasADi's VM;
* ``c_floor`` -- a plain C driver running the same RK4/ZOH loop on the C bundle
  (``generated/c/slipwmr_generated.c``), built by this bench with ``-O3``;
* ``baseline`` -- what a user would write instead: ``scipy.integrate.solve_ivp``
  (RK45, rtol 1e-6, atol 1e-9) on a ``sympy.lambdify`` of the same right-hand side;
* ``batch_1000`` -- 1,000 runs (friction and initial speed varied) on all cores,
  against the baseline extrapolated from 10 of those runs, and the same runs on one
  thread (the parallel speed-up);
* ``c_step_api`` -- the C closed loop of ``examples/c`` (the generated step API,
  ``generated/c/slipwmr_step.c``) on the Sec. 4.2 turning run: time per control step,
  beside the compiled engine's;
* ``import_slipwmr``, ``compile_first_call``, ``cached_load`` -- reported apart,
  plus a sweep of ``-O0..-O3`` (compile time vs run time) that justifies
  :data:`slipwmr.engine.DEFAULT_CFLAGS`, and a census of the VM's per-sample graph
  (:func:`vm_census`: why the VM costs what it costs).

This is a developer tool: it imports scipy, sympy and ``derive`` (the runtime never
does) and prints. Bars (issue 4): compiled <= 1.3x C floor and >= 80x baseline;
VM <= 4x C floor; batch >= 150x baseline; compile <= 2 s; cached load <= 50 ms.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from slipwmr import engine as E

REPO = Path(__file__).resolve().parent.parent
BUNDLE = REPO / "generated" / "c" / "slipwmr_generated.c"


# ---------------------------------------------------------------------------------------
# Scenario
# ---------------------------------------------------------------------------------------

#: The turning run of Sec. 4.2 the bench times: friction and speed as ``slipwmr turn``'s
#: defaults (``simulate_turn(mu=0.3, speed=2.0)``); only the horizon is shorter, so that
#: the slow baseline fits its repeats.
TURN_MU, TURN_SPEED, TURN_T_FINAL = 0.3, 2.0, 0.2


def toolkit_params(mu: float = TURN_MU) -> dict[str, float]:
    """``model_full_rhs``'s ``p`` by label: the toolkit's validated tyre and robot.

    ``slipwmr.turning.TyreParams(mu=mu).p_full(RobotParams())`` -- the very numbers
    ``slipwmr turn --mu MU`` runs with (issue 6's tyre, Sec. 4.1 robot).
    """
    from slipwmr.params import RobotParams
    from slipwmr.turning import TyreParams

    return TyreParams(mu=mu).p_full(RobotParams())


def toolkit_gains(mu: float = TURN_MU, speed: float = TURN_SPEED) -> dict[str, float]:
    """``turning_controller``'s ``gains`` by label: ``TurningGains.rule(tyre, robot)``
    at ``mu`` with ``v_r = speed`` -- what ``simulate_turn(mu, speed)`` uses."""
    import slipwmr
    from slipwmr.params import RobotParams
    from slipwmr.turning import TurningGains, TyreParams

    vec = TurningGains.rule(TyreParams(mu=mu), RobotParams()).vector(speed)
    labels = slipwmr.describe("turning_controller").input("gains").labels
    return dict(zip(labels, vec, strict=True))


def _by_label(d: dict[str, float], labels: Any) -> NDArray[np.float64]:
    return np.array([d[n] for n in labels], dtype=float)


def _same_order(loop: E.ClosedLoop, name: str, labels: list[str]) -> None:
    """The lambdified baseline takes ``name`` in ``derive.symbols`` order; so must the loop."""
    got = list(loop.param_labels[name])
    if got != labels:
        raise SystemExit(f"bench: the loop's {name!r} entries {got} are not in derive's "
                         f"order {labels}: run make derive")


@dataclass(frozen=True)
class BaselineRun:
    """One baseline run, possibly stopped at its wall-time budget.

    Attributes:
        final: final state, or ``None`` when the budget ran out first.
        fraction: simulated fraction of the horizon (1.0 when finished).
        wall_s: wall time spent.
    """

    final: NDArray[np.float64] | None
    fraction: float
    wall_s: float

    @property
    def estimate_s(self) -> float:
        """Wall time of the whole horizon (measured, or extrapolated linearly)."""
        return self.wall_s / max(self.fraction, 1e-300)


Baseline = Callable[[NDArray[np.float64], dict[str, NDArray[np.float64]], float], BaselineRun]
"""``(z0, params, budget_s) -> BaselineRun``: the scipy code a user would write instead."""


class _OverBudget(Exception):
    def __init__(self, t: float) -> None:
        super().__init__(t)
        self.t = t


def _budgeted(f: Callable[[float, Any], Any], deadline: float) -> Callable[[float, Any], Any]:
    """Wrap a solve_ivp right-hand side so that it stops the solver at ``deadline``."""

    def g(t: float, z: Any) -> Any:
        if time.perf_counter() > deadline:
            raise _OverBudget(t)
        return f(t, z)

    return g


@dataclass
class Scenario:
    """One benchmark scenario and everything each contender needs to run it."""

    name: str
    description: str
    loop: E.ClosedLoop
    z0: NDArray[np.float64]
    p: dict[str, NDArray[np.float64]]
    t_final: float
    dt_control: float
    substeps: int
    record_every: int
    baseline: Baseline
    baseline_desc: str
    batch_z0: NDArray[np.float64]
    batch_p: list[dict[str, NDArray[np.float64]]]
    py_rk4: Callable[[NDArray[np.float64], dict[str, NDArray[np.float64]]],
                     NDArray[np.float64]] | None = None
    notes: list[str] = field(default_factory=list)


def python_rk4(rhs: Callable[[Any, Any], Any], ctrl: Callable[[Any], Any], z0: Any, n: int,
               substeps: int, dt: float) -> NDArray[np.float64]:
    """The same sampled-data RK4 loop written in Python on lambdified functions."""
    z = np.array(z0, dtype=float)
    h = dt / substeps
    for _ in range(n):
        u = ctrl(z)
        for _ in range(substeps):
            k1 = np.asarray(rhs(z, u))
            k2 = np.asarray(rhs(z + h / 2 * k1, u))
            k3 = np.asarray(rhs(z + h / 2 * k2, u))
            k4 = np.asarray(rhs(z + h * k3, u))
            z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return z


def _full_plant_loop(controller: ca.Function, notes: list[str],
                     controller_dynamics: ca.Function | None = None,
                     signals: ca.Function | str = "model_full_forces",
                     sig_labels: tuple[list[str], list[str]] | None = None) -> E.ClosedLoop:
    """Full plant from generated/ (or derive, said so) with the given controller parts."""
    import slipwmr

    try:
        loop = E.ClosedLoop.from_generated(
            "model_full_rhs", controller, controller_dynamics, signals,
            labels=None if sig_labels is None else {"sig": sig_labels[0]},
            units=None if sig_labels is None else {"sig": sig_labels[1]}, name="bench")
        notes.append("plant: generated/model_full_rhs.casadi")
        return loop
    except slipwmr.SlipwmrError as e:
        from derive import model
        from derive.emit import build_function

        specs = {s.name: s for s in model.emit_specs()}
        plant = build_function(specs["model_full_rhs"])
        notes.append(f"plant: generated/ unavailable ({type(e).__name__}); model_full_rhs "
                     "built by derive.emit.build_function")
        ins = {p.name: p for p in specs["model_full_rhs"].inputs}
        labels = {g: list(ins[g].labels) for g in ("x", "u", "p")}
        units = {g: list(ins[g].units) for g in ("x", "u", "p")}
        if isinstance(signals, str):
            out = specs[signals].outputs[0]
            signals = build_function(specs[signals])
            labels["sig"], units["sig"] = list(out.labels), list(out.units)
        elif sig_labels is not None:
            labels["sig"], units["sig"] = sig_labels
        return E.ClosedLoop(plant, controller, controller_dynamics, signals, labels=labels,
                            units=units, name="bench")


def _rolling_state(v: float) -> list[float]:
    """Sec. 4.2's start, as :func:`slipwmr.turning.simulate_turn` builds it: pose 0,
    speed ``v``, wheels rolling (``w = v / r``)."""
    from slipwmr.params import RobotParams

    w0 = v / RobotParams().r
    return [0.0, 0.0, 0.0, 0.0, v, v, w0, w0]


def open_loop_scenario(notes: list[str] | None = None) -> Scenario:
    """Full plant under held wheel torques (used while no turning controller exists).

    The start is Sec. 4.2's (pose 0, speed 2 m/s, rolling wheels); unequal torques
    make the robot accelerate into a slipping turn. The wheel spin dynamics are
    stiff (I_w = 0.0023 kg m^2): RK4 is stable up to h = 1e-3 s and there agrees
    with CVODES to 2e-7, RK45 needs ~2.5e-3 s steps; so h = dt = 1e-3 s. The
    input is constant, so the baseline is one solve_ivp call over the horizon.
    """
    import sympy as sp
    from scipy.integrate import solve_ivp

    import derive.symbols as S
    from derive import model

    notes = [] if notes is None else notes
    x = ca.SX.sym("x", 8)
    tau = ca.SX.sym("tau", 2)
    hold = ca.Function("hold_torque", [x, tau], [tau], ["x", "tau"], ["u"])
    loop = _full_plant_loop(hold, notes)
    labels = [s.name for s in S.P_FULL]
    _same_order(loop, "p", labels)
    p = _by_label(toolkit_params(), labels)
    notes.append("parameters: slipwmr.turning.TyreParams(mu).p_full(RobotParams()), the "
                 "toolkit's tyre and Sec. 4.1 robot")
    u = np.array([0.4, 0.1])
    rhs_fn = sp.lambdify((list(S.X_FULL), [S.tau1, S.tau2], list(S.P_FULL)),
                         list(model.full_plant_rhs()), modules="numpy", cse=True)
    T = 2.0

    def baseline(z0: NDArray[np.float64], q: dict[str, NDArray[np.float64]], budget: float
                 ) -> BaselineRun:
        pp, uu = q["p"], q["tau"]
        t0 = time.perf_counter()
        f = _budgeted(lambda t, xx: rhs_fn(xx, uu, pp), t0 + budget)
        try:
            sol = solve_ivp(f, (0.0, T), z0, method="RK45", rtol=1e-6, atol=1e-9)
        except _OverBudget as e:
            return BaselineRun(None, e.t / T, time.perf_counter() - t0)
        return BaselineRun(np.asarray(sol.y[:, -1]), 1.0, time.perf_counter() - t0)

    rng = np.random.default_rng(20261213)
    mus, speeds = rng.uniform(0.2, 0.8, 1000), rng.uniform(1.0, 2.5, 1000)
    mus[0], speeds[0] = 0.3, 2.0
    notes.append("controller: plant-only open-loop run with held torques tau = (0.4, 0.1) "
                 "N m (the engine still evaluates and holds u every sample)")
    return Scenario(
        name="full_plant_open_loop_torque",
        description=f"model_full_rhs, tau held (0.4, 0.1) N m, {T} s, dt = h = 1e-3 s, "
                    "start (0, 0, 0), v = 2 m/s, mu = 0.3; records x, u and "
                    "model_full_forces (F1, F2, F3, sr1, sr2, sa) every 10 samples",
        loop=loop, z0=np.array(_rolling_state(2.0)), p={"p": p, "tau": u}, t_final=T,
        dt_control=1e-3, substeps=1, record_every=10, baseline=baseline,
        baseline_desc="solve_ivp(RK45, rtol 1e-6, atol 1e-9) over the horizon on "
                      "sympy.lambdify(full_plant_rhs); one call (the input is constant)",
        batch_z0=np.array([_rolling_state(v) for v in speeds]),
        batch_p=[{"p": _by_label(toolkit_params(mu), labels), "tau": u} for mu in mus],
        notes=notes,
        py_rk4=lambda z0, q: python_rk4(lambda z, uu: rhs_fn(z, uu, q["p"]),
                                        lambda z: q["tau"], z0, round(T / 1e-3), 1, 1e-3),
    )


def turning_scenario() -> Scenario:
    """The loop ``slipwmr turn`` runs (Sec. 3.2 ESC, speed law, observer, force tracking).

    Everything comes from :mod:`slipwmr.turning`, nothing is retyped: the loop is
    ``slipwmr.turning._loop("esc")`` (generated ``model_full_rhs``,
    ``turning_controller``, ``turning_controller_dynamics``, ``turning_signals``), the
    parameters ``TyreParams(mu).p_full(RobotParams())``, the gains
    ``TurningGains.rule(tyre, robot).vector(speed)``, the sampling ``TurningSim()``'s
    ``dt``, ``substeps`` and ``record_every``, the start that of ``simulate_turn``
    (Sec. 4.2: pose 0 at ``speed``, rolling wheels, controller states 0). Only the
    horizon is shorter (:data:`TURN_T_FINAL`) so that the baseline fits its repeats.
    The C floor, the Python RK4 loop and the lambdify baseline get the same vectors;
    the batch varies ``mu`` (through ``TyreParams(mu=...)``, gains by the same rule) and
    the speed over ``slipwmr turn --grid``'s range, each run exactly a
    ``simulate_turn(mu, speed)``. The baseline integrates the same sampled loop:
    solve_ivp restarted at every sample with the input held (the only way scipy can
    hold a sampled input), on lambdified plant + observer from ``derive``.

    Raises:
        SlipwmrError: a generated function is missing or stale (``make derive``).
    """
    import sympy as sp
    from scipy.integrate import solve_ivp

    import derive.symbols as S
    from derive import model, turning
    from slipwmr import turning as T_
    from slipwmr.params import RobotParams

    robot, sim = RobotParams(), T_.TurningSim()
    loop = T_._loop("esc")
    notes = ["loop: slipwmr.turning._loop('esc') = generated/model_full_rhs + "
             "turning_controller, turning_controller_dynamics, turning_signals (the loop "
             "of `slipwmr turn`)",
             "parameters: TyreParams(mu).p_full(RobotParams()); gains: "
             "TurningGains.rule(tyre, robot).vector(speed); dt, substeps, record_every: "
             "TurningSim()"]
    p_labels, g_labels = [s.name for s in S.P_FULL], [s.name for s in turning.G_TURN]
    _same_order(loop, "p", p_labels)
    _same_order(loop, "gains", g_labels)

    def params(mu: float, speed: float) -> dict[str, NDArray[np.float64]]:
        tyre = T_.TyreParams(mu=mu)
        gains = T_.TurningGains.rule(tyre, robot)
        gains.check_against(tyre, robot)
        return {"p": _by_label(tyre.p_full(robot), p_labels),
                "gains": np.array(gains.vector(speed), dtype=float)}

    def start(speed: float) -> list[float]:
        return _rolling_state(speed) + [0.0, 0.0, 0.0]

    T, dt, sub, rec = TURN_T_FINAL, sim.dt, int(sim.substeps), int(sim.record_every)
    zs = list(S.X_FULL) + list(turning.XC_TURN)
    us, ps, gs = [S.tau1, S.tau2], list(S.P_FULL), list(turning.G_TURN)
    rhs_l = sp.lambdify((zs, us, ps, gs), list(model.full_plant_rhs())
                        + list(turning.turning_controller_dynamics()), modules="numpy",
                        cse=True)
    ctrl_l = sp.lambdify((zs, ps, gs), list(turning.turning_controller()), modules="numpy",
                         cse=True)
    n = round(T / dt)

    def baseline(z0: NDArray[np.float64], q: dict[str, NDArray[np.float64]], budget: float
                 ) -> BaselineRun:
        z, pp, gg = np.array(z0, dtype=float), q["p"], q["gains"]
        t0 = time.perf_counter()
        for k in range(n):
            uu = ctrl_l(z, pp, gg)

            def rhs(t: float, zz: Any, uu: Any = uu) -> Any:
                return rhs_l(zz, uu, pp, gg)

            f = _budgeted(rhs, t0 + budget)
            try:
                sol = solve_ivp(f, (k * dt, (k + 1) * dt), z, method="RK45", rtol=1e-6,
                                atol=1e-9)
            except _OverBudget as e:
                return BaselineRun(None, e.t / T, time.perf_counter() - t0)
            z = sol.y[:, -1]
        return BaselineRun(z, 1.0, time.perf_counter() - t0)

    rng = np.random.default_rng(20261213)
    mus = rng.uniform(min(T_.GRID_MU), max(T_.GRID_MU), 1000)
    speeds = rng.uniform(min(T_.GRID_SPEED), max(T_.GRID_SPEED), 1000)
    mus[0], speeds[0] = TURN_MU, TURN_SPEED
    return Scenario(
        name="full_plant_turning_closed_loop",
        description=f"slipwmr turn's loop: model_full_rhs + Sec. 3.2 turning controller "
                    f"(ESC Eq. 59, speed Eq. 66, observer Eqs. 69-73, force tracking "
                    f"3.2.4), {T} s from the Sec. 4.2 start (v = {TURN_SPEED} m/s, mu = "
                    f"{TURN_MU}), dt = {dt} s, h = {dt / sub} s (TurningSim); records x, "
                    f"xc, u and the {loop.nsig} turning signals every {rec} samples",
        loop=loop, z0=np.array(start(TURN_SPEED)), p=params(TURN_MU, TURN_SPEED),
        t_final=T, dt_control=dt, substeps=sub, record_every=rec,
        baseline=baseline,
        baseline_desc="solve_ivp(RK45, rtol 1e-6, atol 1e-9) restarted at each of the "
                      f"{n} samples with the lambdified controller's output held, on "
                      "sympy.lambdify(full_plant_rhs + turning_controller_dynamics); the "
                      "observer's sgn makes RK45's step collapse, so it is run "
                      "to a wall-time budget and its time extrapolated linearly",
        batch_z0=np.array([start(v) for v in speeds]),
        batch_p=[params(mu, v) for mu, v in zip(mus, speeds, strict=True)], notes=notes,
        py_rk4=lambda z0, q: python_rk4(lambda z, uu: rhs_l(z, uu, q["p"], q["gains"]),
                                        lambda z: ctrl_l(z, q["p"], q["gains"]), z0, n, sub,
                                        dt),
    )


def scenario(which: str = "auto") -> Scenario:
    """``"turning"``, ``"open-loop"``, or ``"auto"`` (turning if its loop loads, else open loop)."""
    import slipwmr

    if which in ("auto", "turning"):
        try:
            return turning_scenario()
        except slipwmr.SlipwmrError as e:
            if which == "turning":
                raise SystemExit(f"bench: the turning loop does not load: {e}") from e
            return open_loop_scenario([f"the turning loop does not load ({e}): fell back to "
                                       "the open-loop run"])
    return open_loop_scenario()


# ---------------------------------------------------------------------------------------
# The C floor
# ---------------------------------------------------------------------------------------

_DRIVER = r"""
/* slipwmr bench: the C floor. The same sampled-data loop as the engine, written by
 * hand: the controller once per sample, its output held, RK4 sub-steps on
 * z = [x; xc] calling the CasADi-generated C functions directly; no recording.
 * Written by benchmarks/bench.py. */
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
%(includes)s
#define NX %(nx)d
#define NZ %(nz)d
#define NU %(nu)d
%(params)s
static const casadi_real* ARG[64];
static casadi_real* RES[64];
static casadi_int* IW;
static casadi_real* W;
static casadi_real U[NU > 0 ? NU : 1];
static void rhs(const casadi_real* z, casadi_real* dz) {
  const casadi_real* x = z; const casadi_real* xc = z + NX; (void)xc;
  %(plant_bind)s RES[0] = dz; %(plant)s(ARG, RES, IW, W, 0);
  %(cdyn_call)s
}
int main(void) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w, mx_iw = 1, mx_w = 1;
  %(work)s
  IW = malloc(sizeof(casadi_int) * mx_iw);
  W = malloc(sizeof(casadi_real) * mx_w);
  casadi_real z[NZ] = {%(z0)s};
  casadi_real k1[NZ], k2[NZ], k3[NZ], k4[NZ], t[NZ];
  const long N = %(n)ld, S = %(s)d;
  const casadi_real h = %(dt).17g / S;
  struct timespec a, b;
  clock_gettime(CLOCK_MONOTONIC, &a);
  for (long k = 0; k < N; ++k) {
    { const casadi_real* x = z; const casadi_real* xc = z + NX; (void)xc;
      %(ctrl_bind)s RES[0] = U; %(ctrl)s(ARG, RES, IW, W, 0); }
    for (int s = 0; s < S; ++s) {
      rhs(z, k1); for (int i = 0; i < NZ; ++i) t[i] = z[i] + h / 2 * k1[i];
      rhs(t, k2); for (int i = 0; i < NZ; ++i) t[i] = z[i] + h / 2 * k2[i];
      rhs(t, k3); for (int i = 0; i < NZ; ++i) t[i] = z[i] + h * k3[i];
      rhs(t, k4);
      for (int i = 0; i < NZ; ++i) z[i] += h / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
    }
  }
  clock_gettime(CLOCK_MONOTONIC, &b);
  printf("%%.9e\n", (double)(b.tv_sec - a.tv_sec) + 1e-9 * (double)(b.tv_nsec - a.tv_nsec));
  for (int i = 0; i < NZ; ++i) printf("%%.17g\n", z[i]);
  return 0;
}
"""


def _c_array(v: NDArray[np.float64]) -> str:
    return ", ".join(repr(float(a)) for a in np.ravel(v, order="F")) or "0"


def build_c_floor(sc: Scenario, workdir: Path) -> tuple[Path, str]:
    """Write and build (-O3) the C driver; return the executable and the bundles used.

    Functions found in ``generated/c/slipwmr_generated.c`` are called from there;
    any other (e.g. the bench's torque hold) goes into a temporary CodeGenerator
    bundle compiled alongside.
    """
    cc = E.find_compiler()
    if cc is None:
        raise SystemExit("bench: the C floor needs a C compiler")
    loop = sc.loop
    funcs = loop.functions
    committed = BUNDLE.read_text() if BUNDLE.exists() else ""
    extra = [f for f in funcs.values() if f"int {f.name()}(" not in committed]
    srcs: list[str] = []
    includes: list[str] = []
    used: list[str] = []
    if len(extra) < len(funcs):
        srcs.append(str(BUNDLE))
        includes.append(f'#include "{BUNDLE.with_suffix(".h")}"')
        used.append(str(BUNDLE.relative_to(REPO)) + ": " + ", ".join(
            f.name() for f in funcs.values() if f not in extra))
    if extra:
        cg = ca.CodeGenerator("bench_extra.c", {"with_header": True})
        for f in extra:
            cg.add(f)
        cg.generate(str(workdir) + "/")
        srcs.append(str(workdir / "bench_extra.c"))
        includes.append(f'#include "{workdir / "bench_extra.h"}"')
        used.append("temporary CodeGenerator bundle: " + ", ".join(f.name() for f in extra))
    pvals = {nm: np.asarray(v, dtype=float) for nm, v in sc.p.items()}
    params = "\n".join(f"static const casadi_real P_{nm}[] = {{{_c_array(v)}}};"
                       for nm, v in pvals.items())

    def bind(f: ca.Function, u_var: str = "U") -> str:
        src = {"x": "x", "xc": "xc", "u": u_var}
        return " ".join(f"ARG[{i}] = {src.get(nm, f'P_{nm}')};"
                        for i, nm in enumerate(f.name_in()))

    cd = loop.controller_dynamics
    cdyn_call = "" if cd is None else (
        f"{bind(cd)} RES[0] = dz + NX; {cd.name()}(ARG, RES, IW, W, 0);")
    work = " ".join(
        f"{f.name()}_work(&sz_arg, &sz_res, &sz_iw, &sz_w); "
        f"if (sz_iw + 1 > mx_iw) mx_iw = sz_iw + 1; if (sz_w + 1 > mx_w) mx_w = sz_w + 1;"
        for f in funcs.values() if f is not loop.signals)
    z0 = sc.z0
    drv = workdir / "c_floor.c"
    drv.write_text(_DRIVER % {
        "includes": "\n".join(includes), "nx": loop.nx, "nz": loop.nz, "nu": loop.nu,
        "params": params, "plant_bind": bind(loop.plant), "plant": loop.plant.name(),
        "cdyn_call": cdyn_call, "ctrl_bind": bind(loop.controller),
        "ctrl": loop.controller.name(), "work": work, "z0": _c_array(z0),
        "n": round(sc.t_final / sc.dt_control), "s": sc.substeps, "dt": sc.dt_control,
    })
    exe = workdir / "c_floor"
    subprocess.run([cc, "-O3", str(drv), *srcs, "-o", str(exe), "-lm"],
                   check=True, capture_output=True, text=True)
    return exe, "; ".join(used)


def run_c_floor(exe: Path) -> tuple[float, NDArray[np.float64]]:
    out = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.split()
    return float(out[0]), np.array([float(v) for v in out[1:]])


# ---------------------------------------------------------------------------------------
# Measurements
# ---------------------------------------------------------------------------------------


def _timed(fn: Callable[[], Any]) -> tuple[float, Any]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def import_time() -> float:
    code = ("import time; t = time.perf_counter(); import slipwmr; "
            "print(time.perf_counter() - t)")
    ts = []
    for _ in range(5):
        out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                             text=True, cwd=REPO)
        ts.append(float(out.stdout.strip()))
    return statistics.median(ts)


def _machine() -> dict[str, Any]:
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    cc = E.find_compiler()
    ccv = (subprocess.run([cc, "--version"], capture_output=True, text=True).stdout
           .splitlines()[0] if cc else "none")
    return {"cpu": model, "cores": os.cpu_count(), "python": platform.python_version(),
            "casadi": ca.CasadiMeta.version(), "numpy": np.__version__, "cc": ccv,
            "platform": platform.platform()}


def compile_sweep(sc: Scenario, repeats: int) -> list[dict[str, Any]]:
    """Compile time (fresh cache) and run time per optimisation level."""
    n, n_rec = E._grid(sc.t_final, sc.dt_control, sc.record_every)
    H = sc.loop.horizon_function(sc.loop.kernels(sc.substeps), n_rec, sc.record_every)
    Pd = np.concatenate([sc.loop.pack_params(sc.p), [sc.dt_control]])
    rows = []
    built: dict[str, ca.Function] = {}
    nosi = "-fno-semantic-interposition"
    for flags in [(lvl, nosi) for lvl in ("-O0", "-O1", "-O2", "-O3")] + [("-O1",)]:
        lvl = " ".join(flags)
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            built[lvl] = E.compile_function(H, cflags=(*flags, "-fPIC", "-shared"),
                                            require=True, directory=Path(d))[0]
            rows.append({"flags": lvl, "compile_s": time.perf_counter() - t0})
    times: dict[str, list[float]] = {k: [] for k in built}
    for _ in range(repeats):
        for lvl, fc in built.items():
            t0 = time.perf_counter()
            fc(sc.z0, Pd)
            times[lvl].append(time.perf_counter() - t0)
    for r in rows:
        r["run_median_s"] = statistics.median(times[str(r["flags"])])
    return rows


#: CasADi operations that call libm (the rest are arithmetic, comparisons, I/O).
_LIBM_OPS = frozenset(getattr(ca, f"OP_{n}") for n in (
    "SIN", "COS", "TAN", "ASIN", "ACOS", "ATAN", "ATAN2", "EXP", "LOG", "POW", "CONSTPOW",
    "SINH", "COSH", "TANH", "ASINH", "ACOSH", "ATANH", "ERF"))


def vm_census(loop: E.ClosedLoop, sc: Scenario, n_samples: int, vm_s: float, c_s: float
              ) -> dict[str, Any]:
    """What one control sample costs the VM: instructions, libm calls, ns per instruction.

    The VM runs the CSE'd SX graph of one sample (:meth:`ClosedLoop.vm_sample_kernels`,
    the one the VM build uses); ``vm_ns_per_instruction`` divides the measured VM run by
    ``n_samples x`` that count, ``c_floor_ns_per_instruction`` does the same for the C
    floor (same arithmetic, the compiler's own CSE aside). The VM pays a dispatch per
    instruction; a libm call costs about the same in both, so the VM / C ratio is set
    by the arithmetic per libm call.
    """
    f = loop.vm_sample_kernels(sc.substeps)[0].sample
    if not f.is_a("SXFunction"):
        return {"note": "the VM sample is not one SX graph; no census"}
    ops = [f.instruction_id(i) for i in range(f.n_instructions())]
    io = {ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST}
    n_libm = sum(o in _LIBM_OPS for o in ops)
    n_arith = sum(o not in _LIBM_OPS and o not in io for o in ops)
    per = n_samples * len(ops)
    return {"instructions_per_sample": len(ops), "libm_calls_per_sample": n_libm,
            "arithmetic_per_sample": n_arith,
            "arithmetic_per_libm_call": n_arith / max(n_libm, 1),
            "rk4_stages_per_sample": 4 * sc.substeps,
            "vm_ns_per_instruction": 1e9 * vm_s / per,
            "c_floor_ns_per_instruction": 1e9 * c_s / per}


def _median(xs: list[float]) -> float:
    return statistics.median(xs) if xs else float("nan")


def run_bench(repeats: int = 7, batch_repeats: int = 2, n_batch: int = 1000,
              baseline_repeats: int = 3, which: str = "auto", budget_s: float = 30.0
              ) -> dict[str, Any]:
    """Run every case; return the JSON-ready report.

    Args:
        repeats: interleaved repeats of the single-run cases (medians reported).
        batch_repeats: repeats of the batch case.
        n_batch: runs in the batch case.
        baseline_repeats: repeats of the baseline (slow) among the interleaved ones.
        which: scenario, see :func:`scenario`.
        budget_s: wall-time budget of one baseline run (the batch's baseline runs get
            a tenth each); a run stopped by it is extrapolated linearly and flagged.
    """
    t_setup, sc = _timed(lambda: scenario(which))
    loop = sc.loop
    nx = loop.nx
    args = (sc.z0[:nx], sc.z0[nx:], sc.p, sc.t_final, sc.dt_control, sc.substeps,
            sc.record_every)
    n, n_rec = E._grid(sc.t_final, sc.dt_control, sc.record_every)
    report: dict[str, Any] = {"machine": _machine(), "scenario": {
        "name": sc.name, "description": sc.description, "t_final": sc.t_final,
        "dt_control": sc.dt_control, "substeps": sc.substeps, "rk4_steps": n * sc.substeps,
        "record_every": sc.record_every, "notes": sc.notes, "baseline": sc.baseline_desc,
        "cflags": list(E.DEFAULT_CFLAGS), "scenario_setup_s": t_setup}}

    saved_cache = os.environ.get("SLIPWMR_CACHE")
    with tempfile.TemporaryDirectory() as d:
        os.environ["SLIPWMR_CACHE"] = d

        def fresh() -> E.ClosedLoop:
            return E.ClosedLoop(loop.plant, loop.controller, loop.controller_dynamics,
                                loop.signals, name="fresh")

        # compile time (fresh cache), then cached load (new loop object, warm cache)
        t0 = time.perf_counter()
        info1 = fresh().build(sc.substeps, n_rec, sc.record_every, "compiled")[1]
        t_first = time.perf_counter() - t0
        loads = []
        for _ in range(5):
            t0 = time.perf_counter()
            info2 = fresh().build(sc.substeps, n_rec, sc.record_every, "compiled")[1]
            loads.append(time.perf_counter() - t0)
            assert info2.cache_hit
        t_load = statistics.median(loads)
        loop.build(sc.substeps, n_rec, sc.record_every, "compiled")
        loop.build(sc.substeps, n_rec, sc.record_every, "vm")

        with tempfile.TemporaryDirectory() as wd:
            exe, bundle = build_c_floor(sc, Path(wd))
            report["scenario"]["c_bundle"] = bundle
            cases: dict[str, Callable[[], NDArray[np.float64]]] = {
                "engine_compiled": lambda: E.simulate(loop, *args, backend="compiled")
                .final_state(),
                "engine_vm": lambda: E.simulate(loop, *args, backend="vm").final_state(),
            }
            bl = "baseline_solve_ivp_rk45_lambdify"
            times: dict[str, list[float]] = {k: [] for k in [*cases, "c_floor", bl]}
            finals: dict[str, NDArray[np.float64] | None] = {}
            b_runs: list[BaselineRun] = []
            for rep in range(repeats):  # interleaved
                tc, finals["c_floor"] = run_c_floor(exe)
                times["c_floor"].append(tc)
                for k, fn in cases.items():
                    t, finals[k] = _timed(fn)
                    times[k].append(t)
                if rep < baseline_repeats and sc.py_rk4 is not None:
                    t, finals["python_rk4_lambdify"] = _timed(lambda: sc.py_rk4(sc.z0, sc.p))
                    times.setdefault("python_rk4_lambdify", []).append(t)
                if rep < baseline_repeats and not (b_runs and b_runs[-1].final is None):
                    b_runs.append(sc.baseline(sc.z0, sc.p, budget_s))
                    times[bl].append(b_runs[-1].estimate_s)
                    finals[bl] = b_runs[-1].final

            # batch: engine on all cores vs the baseline on 10 of its runs, extrapolated
            bz0, bp = sc.batch_z0[:n_batch], sc.batch_p[:n_batch]
            bt, bt1, b10 = [], [], []
            batch_res: list[Any] = []
            batch1_res: list[Any] = []

            def batch(threads: int | None) -> list[Any]:
                return E.simulate_batch(
                    loop, bz0[:, :nx], bz0[:, nx:], bp, sc.t_final, sc.dt_control,
                    sc.substeps, sc.record_every, backend="compiled", progress=False,
                    n_threads=threads)

            for _ in range(batch_repeats):  # all cores and one thread, interleaved
                t, batch_res = _timed(lambda: batch(None))
                bt.append(t)
                t, batch1_res = _timed(lambda: batch(1))
                bt1.append(t)
                b10.append(sum(sc.baseline(bz0[j], bp[j], budget_s / 10).estimate_s
                               for j in range(min(10, n_batch))))
    if saved_cache is None:
        os.environ.pop("SLIPWMR_CACHE", None)
    else:
        os.environ["SLIPWMR_CACHE"] = saved_cache

    med = {k: _median(v) for k, v in times.items()}
    c, base = med["c_floor"], med["baseline_solve_ivp_rk45_lambdify"]
    out_cases: list[dict[str, Any]] = []
    cfin = finals["c_floor"]
    assert cfin is not None
    for k in ["engine_compiled", "engine_vm", "c_floor", bl]:
        fk = finals.get(k)
        out_cases.append({
            "name": k, "median_s": med[k], "ratio_to_c": med[k] / c,
            "ratio_to_baseline": med[k] / base,
            "max_final_state_diff_vs_c": None if fk is None
            else float(np.abs(fk - cfin).max()),
            "repeats": len(times[k]),
        })
    out_cases[3]["extrapolated"] = any(r.final is None for r in b_runs)
    out_cases[3]["simulated_fraction"] = min(r.fraction for r in b_runs)
    out_cases[3]["budget_s"] = budget_s
    if "python_rk4_lambdify" in times:
        k = "python_rk4_lambdify"
        fk = finals[k]
        assert fk is not None
        out_cases.append({
            "name": k, "median_s": med[k], "ratio_to_c": med[k] / c,
            "ratio_to_baseline": med[k] / base,
            "max_final_state_diff_vs_c": float(np.abs(fk - cfin).max()),
            "repeats": len(times[k]),
            "note": "informative, not a bar: the same fixed-step RK4/ZOH loop in Python "
                    "on the lambdified functions",
        })
    b_med = _median(bt)
    b_base = _median(b10) * n_batch / min(10, n_batch)
    diverged = sum(r.divergence is not None for r in batch_res)
    out_cases.append({
        "name": f"batch_{n_batch}_compiled_{os.cpu_count()}_threads", "median_s": b_med,
        "ratio_to_c": b_med / (c * n_batch), "ratio_to_baseline": b_med / b_base,
        "max_final_state_diff_vs_c": float(np.abs(batch_res[0].final_state() - cfin).max()),
        "repeats": len(bt), "baseline_extrapolated_s": b_base, "diverged_runs": diverged,
        "note": f"ratio_to_c against c_floor x {n_batch} runs on one core; run 0 is the "
                "scenario; baseline = 10 of the same runs x n/10",
    })
    b1_med = _median(bt1)
    out_cases.append({
        "name": f"batch_{n_batch}_compiled_1_thread", "median_s": b1_med,
        "ratio_to_c": b1_med / (c * n_batch), "ratio_to_baseline": b1_med / b_base,
        "max_final_state_diff_vs_c": float(np.abs(batch1_res[0].final_state() - cfin).max()),
        "repeats": len(bt1), "parallel_speedup": b1_med / b_med,
        "note": f"the same {n_batch} runs on one thread: parallel_speedup = this / the "
                f"{os.cpu_count()}-thread case",
    })
    t_imp = import_time()
    for name, val, note in [
        ("import_slipwmr", t_imp, "fresh interpreter, median of 5"),
        ("compile_first_call", t_first, f"graph + codegen + cc {' '.join(E.DEFAULT_CFLAGS)} + "
                                        f"load, fresh cache (cache_hit={info1.cache_hit})"),
        ("cached_load", t_load, "new ClosedLoop + graph + codegen + hash + dlopen, warm cache"),
    ]:
        out_cases.append({"name": name, "median_s": val, "ratio_to_c": None,
                          "ratio_to_baseline": None, "max_final_state_diff_vs_c": None,
                          "note": note})
    report["cases"] = out_cases
    try:  # accuracy of the scheme on this scenario (CVODES, sample by sample)
        ref = E.simulate_reference(loop, *args[:5], sc.record_every)
        eng = E.simulate(loop, *args, backend="compiled")
        report["scenario"]["engine_vs_reference_max_abs"] = float(
            np.abs(eng.table() - ref.table()).max())
    except E.NonSmoothError as e:
        report["scenario"]["engine_vs_reference_max_abs"] = f"not run: {e}"
    eng_ns = (1e9 * med["engine_compiled"] / n) if "turning" in sc.name else None
    report["c_step_api"] = c_step_api(repeats, eng_ns)
    report["compile_sweep"] = compile_sweep(sc, repeats)
    report["vm_census"] = vm_census(loop, sc, n, med["engine_vm"], c)
    speed = {c_["name"]: c_ for c_ in out_cases}
    bname = next(c_["name"] for c_ in out_cases if c_["name"].startswith("batch_"))
    report["bars"] = {
        "compiled_le_1.3x_c": speed["engine_compiled"]["ratio_to_c"] <= 1.3,
        "compiled_ge_80x_baseline": 1 / speed["engine_compiled"]["ratio_to_baseline"] >= 80,
        "vm_le_4x_c": speed["engine_vm"]["ratio_to_c"] <= 4,
        "batch_ge_150x_baseline": 1 / speed[bname]["ratio_to_baseline"] >= 150,
        "compile_le_2s": t_first <= 2.0,
        "cached_load_le_50ms": t_load <= 0.050,
        "compiled_matches_c_1e-12": speed["engine_compiled"]["max_final_state_diff_vs_c"]
        <= 1e-12 * max(1.0, float(np.abs(cfin).max())),
    }
    return report


def c_step_api(repeats: int, engine_ns_per_step: float | None = None) -> dict[str, Any]:
    """Time the C closed loop of ``examples/c`` (step API) per control step.

    Builds ``examples/c`` with its Makefile (``-O2``, like the engine) into a temporary
    folder and runs ``sec42.params`` (Sec. 4.2: 10 s at 1 kHz, 10 RK4 sub-steps)
    ``repeats`` times inside the program; reports the best time per control step.
    """
    example = REPO / "examples" / "c"
    with tempfile.TemporaryDirectory() as wd:
        proc = subprocess.run(["make", "-s", "-C", str(example), f"OUT={wd}"],
                              capture_output=True, text=True, timeout=600)
        if proc.returncode != 0:
            return {"error": f"make -C examples/c failed: {proc.stderr[-500:]}"}
        run = subprocess.run([str(Path(wd) / "turning_loop"), str(example / "sec42.params"),
                              str(max(1, repeats))], capture_output=True, text=True,
                             timeout=600)
    if run.returncode != 0:
        return {"error": f"turning_loop failed: {run.stderr[-500:]}"}
    vals = dict(line.split(maxsplit=1) for line in run.stdout.splitlines())
    ns = float(vals["ns_per_control_step"])
    out: dict[str, Any] = {"ns_per_control_step": ns, "samples": int(vals["samples"]),
                           "substeps": int(vals["substeps"]), "repeats": int(vals["repeats"]),
                           "params": "examples/c/sec42.params", "cflags": "-std=c99 -O2"}
    if engine_ns_per_step is not None:
        out["engine_compiled_ns_per_control_step"] = engine_ns_per_step
        out["engine_over_c_step_api"] = engine_ns_per_step / ns
    return out


def _print(rep: dict[str, Any]) -> None:
    m = rep["machine"]
    print(f"machine: {m['cpu']}, {m['cores']} cores; Python {m['python']}, casadi "
          f"{m['casadi']}, {m['cc']}")
    s = rep["scenario"]
    print(f"scenario: {s['name']}: {s['description']}")
    print(f"  baseline: {s['baseline']}")
    for n in s["notes"]:
        print(f"  note: {n}")
    print(f"  C floor bundle: {s['c_bundle']}")
    print(f"  engine vs CVODES reference, max |diff| over all rows: "
          f"{s.get('engine_vs_reference_max_abs')}")
    print(f"{'case':42s} {'median':>11s} {'x C floor':>10s} {'baseline/x':>11s} "
          f"{'|dx_final| vs C':>16s}")
    for c in rep["cases"]:
        rc = f"{c['ratio_to_c']:10.3f}" if c["ratio_to_c"] is not None else f"{'':10s}"
        rb = (f"{1 / c['ratio_to_baseline']:11.1f}" if c["ratio_to_baseline"] is not None
              else f"{'':11s}")
        dx = (f"{c['max_final_state_diff_vs_c']:16.2e}"
              if c["max_final_state_diff_vs_c"] is not None else f"{'':16s}")
        print(f"{c['name']:42s} {c['median_s'] * 1e3:9.2f}ms {rc} {rb} {dx}")
    print("compile sweep (fresh cache): " + "; ".join(
        f"{r['flags']}: compile {r['compile_s']:.2f} s, run {r['run_median_s'] * 1e3:.2f} ms"
        for r in rep["compile_sweep"]))
    v = rep.get("vm_census", {})
    if "instructions_per_sample" in v:
        print(f"VM census, one sample ({v['rk4_stages_per_sample']} RK4 stages): "
              f"{v['instructions_per_sample']} instructions, {v['libm_calls_per_sample']} "
              f"libm calls, {v['arithmetic_per_sample']} arithmetic "
              f"({v['arithmetic_per_libm_call']:.1f} per libm call); "
              f"{v['vm_ns_per_instruction']:.2f} ns per instruction in the VM, "
              f"{v['c_floor_ns_per_instruction']:.2f} in the C floor")
    cases = {c["name"]: c for c in rep["cases"]}
    b1 = next((c for c in rep["cases"] if c.get("parallel_speedup")), None)
    if b1 is not None:
        print(f"batch parallel speed-up on {rep['machine']['cores']} cores: "
              f"{b1['parallel_speedup']:.2f}x")
    bl = cases["baseline_solve_ivp_rk45_lambdify"]
    if bl.get("extrapolated"):
        print(f"baseline stopped at its {bl['budget_s']:.0f} s budget after "
              f"{100 * bl['simulated_fraction']:.2g} % of the horizon; its time is extrapolated")
    print(f"C floor vs baseline: {1 / cases['c_floor']['ratio_to_baseline']:.3g}x (the "
          "ceiling of any RK4 engine at this step)")
    cs = rep.get("c_step_api", {})
    if "ns_per_control_step" in cs:
        eng = cs.get("engine_compiled_ns_per_control_step")
        print(f"C step API (examples/c, Sec. 4.2 run, {cs['samples']} samples x "
              f"{cs['substeps']} RK4): {cs['ns_per_control_step'] / 1e3:.2f} us per control "
              f"step" + (f"; compiled engine {eng / 1e3:.2f} us" if eng else ""))
    elif cs:
        print(f"C step API: {cs.get('error')}")
    print("bars: " + ", ".join(f"{k} {'PASS' if v else 'FAIL'}" for k, v in rep["bars"].items()))


def main(argv: list[str] | None = None) -> int:
    """CLI entry: run the bench, print the table, optionally write JSON."""
    ap = argparse.ArgumentParser(prog="python -m benchmarks.bench", description=__doc__.split(
        "\n\n")[0])
    ap.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    ap.add_argument("--repeats", type=int, default=7, help="repeats per case (median)")
    ap.add_argument("--batch", type=int, default=1000, help="runs in the batch case")
    ap.add_argument("--batch-repeats", type=int, default=2, help="repeats of the batch case")
    ap.add_argument("--baseline-repeats", type=int, default=3,
                    help="repeats of the (slow) baseline")
    ap.add_argument("--scenario", choices=("auto", "turning", "open-loop"), default="auto",
                    help="auto: the turning closed loop when derive.turning exists")
    ap.add_argument("--baseline-budget", type=float, default=30.0,
                    help="wall-time budget [s] of one baseline run before extrapolating")
    a = ap.parse_args(argv)
    rep = run_bench(repeats=a.repeats, batch_repeats=a.batch_repeats, n_batch=a.batch,
                    baseline_repeats=a.baseline_repeats, which=a.scenario,
                    budget_s=a.baseline_budget)
    _print(rep)
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(rep, indent=2, default=str) + "\n")
        print(f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
