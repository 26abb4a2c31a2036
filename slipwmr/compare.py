"""Issue 16: is slip-aware control worth it? A tuned comparison against the optimal bound.

Worlds and contenders (pluggable: :data:`CONTENDERS`, one entry per law):

* ``ideal`` world: the design plant ``model_design_rhs``, continuous control, the plant
  the regulation laws run on. Contenders: ``corrected`` (slip-aware: the corrected
  sigma-process law) and ``baseline`` (slip-ignorant: the pure-rolling law
  ``regulation_baseline``), both through the engine's batch.
* ``robot`` world (:mod:`slipwmr.world`, read-only use): the full plant (Magic Formula
  tyres, wheel spin), sampled control at 100 Hz with a one-sample delay, sensors, torque
  and wheel-speed limits. Contenders: ``corrected`` runs as the robot world's ``phased``
  law (the corrected law with its terminal phase, force commands as motor torques: the
  cascade the robot world needs); ``baseline`` is ``regulation_baseline`` sampled at the
  same rate with its wheel-speed commands through the robot's PI wheel-speed servo (what
  a user ignoring slip would build: the world's wheel-speed controller block,
  ``slipwmr.world.scenarios.regulation_controller("baseline", ...)``).
* ``nmpc`` (slip-aware) joins both worlds when :mod:`slipwmr.nmpc` imports
  (``nmpc_regulate(start, setup, world=, gains=, t_final=, robot_cfg=)``, grid
  ``NMPC_GRID``) and is asked for (the full comparison; ``--quick`` only with ``--nmpc``);
  it runs :data:`NMPC_T_FINAL_S` of each task and, in the ideal world, its own eps_v
  (``plant_eps_v`` in its rows). The JSON says whether it was included.

Tasks: a start pose at rest x a regime. Ideal-world regimes are the design plant's linear
traction (``nominal`` alpha = 20 N, beta = -12 N, the Sec. 4.1 values; ``low``: both
stiffnesses / 4, four times the slip for the same forces). Robot-world regimes are the
plant's tyre (``nominal``: mu = 0.3, Magic Formula stiffness B = 10; ``low``: mu = 0.1 and
B = 5, low friction and soft tyres). Starts span distances up to 2.8 m, so the same gains
run at different speeds (regulation has no speed set-point; the peak wheel speed of every
run is recorded).

Tuning (ONE procedure for every contender and world, :data:`PROCEDURE`): a 3 x 3 grid over
two gains of the law run on the training tasks; among the grid points whose peak wheel
speed stays within ``w_max``, those with the highest training success rate, and of them
the one with the smallest median settle time (the default gains are grid points).

Test: starts drawn from a different seed than the training starts (checked: no task in
both), every contender with its tuned gains, and the optimal-control bound
(:func:`slipwmr.optimal.parking` on the design plant with the regime's linear traction;
in the robot world the tyre's slopes at zero slip and the plant's eps_v, which makes it
a reference there, not a certified bound).

Metrics per task: success (within 1 cm / 0.01 rad at the end and from the settle time on,
never diverged), settle time, settle time / optimal time, peak wheel speed, and energy
``E = integral (th1'^2 + th2'^2) dt`` [rad^2/s] (trapezoid on the recorded rows: an
input-effort proxy, the same in both worlds).

Verdict rule, per world and regime, for each slip-aware contender against the
slip-ignorant baseline: "slip-aware control is worth it" iff its test success rate is
>= the baseline's AND (its median settle time is <= 0.9 x the baseline's, or the
baseline never settles while it does); "it is not" otherwise.
"""

from __future__ import annotations

import argparse
import functools
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from slipwmr.params import LinearTraction, Setup, Start, TyreParams

WORLD_NAMES = ("ideal", "robot")
#: the robot plant's speed regularisation [m/s] (the robot world's default, ROBOT_EPS_V)
ROBOT_EPS_V = 0.05
REGIMES: dict[str, dict[str, Any]] = {
    "ideal": {"nominal": LinearTraction(alpha=20.0, beta=-12.0),
              "low": LinearTraction(alpha=5.0, beta=-3.0)},
    "robot": {"nominal": TyreParams(mu=0.3, eps_v=ROBOT_EPS_V),
              "low": TyreParams(mu=0.1, B_lat=5.0, B_lon=5.0, eps_v=ROBOT_EPS_V)},
}
SLIP_AWARE, BASELINE = "corrected", "baseline"
SPEEDUP_RULE = 0.9
PROCEDURE = ("3 x 3 grid over two gains; among the points with peak wheel speed <= w_max, "
             "those with the highest training success rate; of them the smallest median "
             "settle time")
#: the settle box is :func:`slipwmr.regulation.settle_time`'s (1 cm / 0.01 rad, heading wrapped)


@dataclass(frozen=True)
class Task:
    """One comparison task: a start at rest on a regime of a world."""

    start: Start
    regime: str
    world: str = "ideal"

    def key(self) -> tuple[float, float, float, str, str]:
        """Identity of the task (the split test uses it)."""
        return (self.start.x0, self.start.y0, self.start.phi0, self.regime, self.world)


@dataclass(frozen=True)
class Contender:
    """A law in the comparison: its kind, tuning grid and runner.

    ``run(world, tasks, gains, t_final) -> rows`` (one metrics dict per task).
    """

    name: str
    slip_aware: bool
    grid: Mapping[str, tuple[float, ...]]
    run: Callable[[str, Sequence[Task], Mapping[str, float], float], list[dict[str, Any]]]
    valid: Callable[[Mapping[str, float]], bool] = lambda g: True


def tasks(n_starts: int, seed: int, world: str = "ideal",
          regimes: Sequence[str] | None = None) -> list[Task]:
    """``n_starts`` seeded starts (:func:`slipwmr.optimal.start_set`) x ``regimes``."""
    from slipwmr.optimal import start_set

    regs = list(regimes if regimes is not None else REGIMES[world])
    return [Task(s, r, world) for r in regs for s in start_set(n_starts, seed=seed)]


def split(n_train: int, n_test: int, world: str = "ideal",
          regimes: Sequence[str] | None = None) -> tuple[list[Task], list[Task]]:
    """Training (seed 1) and test (seed 2) tasks; raises if a task is in both."""
    from slipwmr.errors import InvalidParameterError

    train, test = tasks(n_train, 1, world, regimes), tasks(n_test, 2, world, regimes)
    both = {t.key() for t in train} & {t.key() for t in test}
    if both:
        raise InvalidParameterError(f"{len(both)} task(s) in both the training and test set")
    return train, test


# --- metrics from recorded rows ---------------------------------------------------------


def row_metrics(t: np.ndarray, x0: np.ndarray, y0: np.ndarray, phi: np.ndarray,
                w1: np.ndarray, w2: np.ndarray, diverged: bool) -> dict[str, Any]:
    """Success, settle time, peak wheel speed and energy of one recorded run.

    The heading error is ``phi`` wrapped to ``(-pi, pi]``: a robot parked at
    ``phi = 2 pi`` faces the goal's way (the pure-rolling baseline ends there from some
    starts; unwrapped, it counted as a failure).
    """
    from slipwmr.regulation import settle_time

    pos = np.hypot(x0, y0)
    settle = None if diverged else settle_time(t, pos, phi)
    phi = np.arctan2(np.sin(phi), np.cos(phi))
    th2 = w1**2 + w2**2
    return {"success": settle is not None, "settle_time_s": settle,
            "peak_wheel_speed_rad_s": float(np.max(np.maximum(np.abs(w1), np.abs(w2)))),
            "energy_rad2_s": float(np.sum(0.5 * (th2[1:] + th2[:-1]) * np.diff(t))),
            "final_position_error_m": float(pos[-1]),
            "final_heading_error_rad": float(abs(phi[-1])), "diverged": diverged}


# --- the ideal world ---------------------------------------------------------------------


def _setup(law: str, regime: str, gains: Mapping[str, float]) -> Setup:
    s = Setup(traction=REGIMES["ideal"][regime])
    if law == BASELINE:
        return replace(s, baseline=replace(s.baseline, **gains))
    g = dict(gains)
    if "K" in g:
        g.setdefault("L", g["K"])
    return replace(s, gains=replace(s.gains, **g))


def _ideal_rows(law: str, task_list: Sequence[Task], gains: Mapping[str, float],
                t_final: float) -> list[dict[str, Any]]:
    """Run ``law`` with ``gains`` on every task (one engine batch per regime)."""
    from slipwmr.engine import simulate_batch
    from slipwmr.errors import SingularStateError
    from slipwmr.regulation import BOUNDS, _loop, auto_substeps, check_start, param_vectors

    out: dict[int, dict[str, Any]] = {}
    for regime in sorted({t.regime for t in task_list}):
        setup = _setup(law, regime, gains)
        idx = [i for i, t in enumerate(task_list) if t.regime == regime]
        ok = []
        for i in idx:
            try:
                check_start(setup, task_list[i].start, law)
                ok.append(i)
            except SingularStateError as exc:
                out[i] = {"success": False, "refused": str(exc), "settle_time_s": None}
        if not ok:
            continue
        sim = setup.sim
        res = simulate_batch(_loop(law), np.stack([task_list[i].start.state() for i in ok]),
                             None, param_vectors(setup, law), t_final or sim.t_final, sim.dt,
                             auto_substeps(setup, law), sim.record_every, BOUNDS,
                             on_divergence="truncate", progress=False)
        for i, r in zip(ok, res, strict=True):
            out[i] = row_metrics(r.t, r["x0"], r["y0"], r["phi"], np.asarray(r["th1_dot"]),
                                 np.asarray(r["th2_dot"]), r.divergence is not None)
    return [out[i] for i in range(len(task_list))]


def run_tasks(law: str, task_list: Sequence[Task], gains: Mapping[str, float]
              ) -> list[dict[str, Any]]:
    """Ideal-world rows of ``law`` (kept for callers of the first version)."""
    return _ideal_rows(law, task_list, gains, 0.0)


# --- the robot world ---------------------------------------------------------------------


def _robot_cfg(regime: str, t_final: float, drive: str, gains: Any = None) -> Any:
    from slipwmr.world.params import World
    from slipwmr.world.run import RobotRegulation

    w = World()
    w = replace(w, actuators=replace(w.actuators, drive=drive))
    return RobotRegulation(tyre=REGIMES["robot"][regime], gains=gains, world=w,
                           t_final=t_final)


def _robot_rows(law: str, task_list: Sequence[Task], gains: Mapping[str, float],
                t_final: float) -> list[dict[str, Any]]:
    """Robot-world rows: ``phased`` (torque drive) or the baseline block (servo drive)."""
    from slipwmr.params import RegulationGains
    from slipwmr.regulation import BOUNDS
    from slipwmr.world import scenarios as sc
    from slipwmr.world.loop import loop_noise, run
    from slipwmr.world.run import regulation_loop

    rows = []
    for task in task_list:
        xs = task.start.state()
        x0 = np.array([*xs, 0.0, 0.0, 0.0, 0.0])
        if abs(xs[2]) < 1e-9:
            rows.append({"success": False, "settle_time_s": None,
                         "refused": "phi0 = 0: the sigma-process divides by phi"})
            continue
        if law == BASELINE:
            cfg = _robot_cfg(task.regime, t_final, "servo")
            loop, info = regulation_loop("corrected", cfg, x0)
            bg = {**asdict(Setup().baseline), **gains}
            blk = sc.regulation_controller(BASELINE, info["controller_model"], bg,
                                           info["n_control_ticks"],
                                           cfg.world.control.delay_samples)
            loop, info = regulation_loop("corrected", cfg, x0, {"controller": blk})
        else:
            g = dict(gains)
            if "K" in g:
                g.setdefault("L", g["K"])
            cfg = _robot_cfg(task.regime, t_final, "torque", replace(RegulationGains(), **g))
            loop, info = regulation_loop("phased", cfg, x0)
        cfg = cfg.resolved()
        noise = loop_noise(loop, int(cfg.world.sensors.seed), round(cfg.t_final / loop.ts))
        res = run(loop, x0, cfg.t_final, cfg.record_every, noise, bounds=BOUNDS,
                  meta={"world": "robot"})
        rows.append(row_metrics(res.t, res["x0"], res["y0"], res["phi"],
                                np.asarray(res["th1_dot"]), np.asarray(res["th2_dot"]),
                                res.divergence is not None))
    return rows


def _law_rows(law: str) -> Callable[[str, Sequence[Task], Mapping[str, float], float],
                                    list[dict[str, Any]]]:
    def go(world: str, task_list: Sequence[Task], gains: Mapping[str, float],
           t_final: float) -> list[dict[str, Any]]:
        f = _ideal_rows if world == "ideal" else _robot_rows
        return f(law, task_list, gains, t_final)
    return go


# --- the NMPC contender (optional) ------------------------------------------------------


def _nmpc_module() -> Any:
    """``slipwmr.nmpc`` if it imports (written elsewhere; optional here), else ``None``."""
    import importlib

    try:
        return importlib.import_module("slipwmr.nmpc")
    except ImportError:
        return None


def _nmpc_rows(world: str, task_list: Sequence[Task], gains: Mapping[str, float],
               t_final: float) -> list[dict[str, Any]]:
    """``slipwmr.nmpc.nmpc_regulate`` on each task (its own metrics, mapped to ours)."""
    import inspect

    nmpc = _nmpc_module()
    assert nmpc is not None
    takes_cfg = "robot_cfg" in inspect.signature(nmpc.nmpc_regulate).parameters
    rows = []
    for task in task_list:
        setup = Setup(traction=REGIMES["ideal"][task.regime]) if world == "ideal" else None
        kw: dict[str, Any] = {}
        horizon = min(t_final or Setup().sim.t_final, NMPC_T_FINAL_S)
        if world == "robot" and takes_cfg:  # the regime's tyre reaches the NMPC's plant
            kw["robot_cfg"] = _robot_cfg(task.regime, horizon, "torque")
        m = nmpc.nmpc_regulate(task.start, setup, world=world, gains=dict(gains),
                               t_final=horizon, **kw)
        ok = bool(m.get("success"))
        rows.append({"success": ok, "settle_time_s": m.get("settle_time_s") if ok else None,
                     "peak_wheel_speed_rad_s": m.get("peak_wheel_speed_rad_s"),
                     "energy_rad2_s": m.get("energy"),
                     "final_position_error_m": m.get("final_pos_err_m"),
                     "final_heading_error_rad": m.get("final_phi_err_rad"),
                     "solve_time_p99_s": m.get("solve_time_p99_s"),
                     # without a robot_cfg argument the NMPC runs the robot world's default
                     # tyre whatever the regime: recorded, so a reader can discount it
                     "regime_applied": world == "ideal" or takes_cfg,
                     "t_final_s": horizon,
                     # ideal world: the NMPC's own speed regularisation (its solver fails at
                     # the Sec. 4.1 1e-3 m/s); the robot world's plant is the same for all
                     "plant_eps_v": (getattr(nmpc, "IDEAL_EPS_V", None) if world == "ideal"
                                     else None)})
    return rows


#: the NMPC's horizon in the comparison [s] (capped: 10 solves per simulated second; it
#: settled within 1.7-7.3 s from every start measured, see the README, and "stays" is
#: checked over the rest of the run)
NMPC_T_FINAL_S = 20.0

#: the grids of the two laws (the NMPC's is ``slipwmr.nmpc.NMPC_GRID``)
GRIDS: dict[str, dict[str, tuple[float, ...]]] = {
    "corrected": {"k1": (0.044, 0.1, 0.2), "K": (0.5, 1.0, 2.0)},
    "baseline": {"kb_gamma": (0.2, 0.4, 0.8), "kb_k": (0.6, 1.2, 2.4)},
}


def contenders(with_nmpc: bool = True) -> dict[str, Contender]:
    """The contenders of this run: the two laws, and ``nmpc`` when it imports (and
    ``with_nmpc``)."""
    out = {
        SLIP_AWARE: Contender(SLIP_AWARE, True, GRIDS[SLIP_AWARE], _law_rows(SLIP_AWARE),
                              lambda g: g["K"] > g["k1"]),
        BASELINE: Contender(BASELINE, False, GRIDS[BASELINE], _law_rows(BASELINE)),
    }
    nmpc = _nmpc_module() if with_nmpc else None
    if nmpc is None:
        return out
    out["nmpc"] = Contender("nmpc", True, {k: tuple(v) for k, v in nmpc.NMPC_GRID.items()},
                            _nmpc_rows)
    return out


def _median_settle(rows: Sequence[Mapping[str, Any]]) -> float | None:
    vals = [r["settle_time_s"] for r in rows if r.get("success")]
    return float(np.median(vals)) if vals else None


def tune(c: Contender, world: str, train: Sequence[Any], w_max: float, t_final: float,
         grid: Mapping[str, Sequence[float]] | None = None,
         score: Callable[[Sequence[Mapping[str, Any]]], float | None] = _median_settle,
         score_name: str = "median_settle_s") -> dict[str, Any]:
    """The grid procedure of the module notes; returns the chosen gains and the grid.

    ``score`` (smaller is better; ``None``: no successful run) is the median settle time
    here and the median radius / optimum in :mod:`slipwmr.compare_turning`; it is
    recorded per grid point under ``score_name``. A contender whose every grid point fails
    on the training tasks keeps the grid point with the highest success rate (then the
    lowest peak wheel speed) and says so.
    """
    grid = grid or c.grid
    names = list(grid)
    points: list[dict[str, Any]] = []
    for a in grid[names[0]]:
        for b in grid[names[1]] if len(names) > 1 else [None]:
            gains = {names[0]: a} if b is None else {names[0]: a, names[1]: b}
            if not c.valid(gains):
                continue
            rows = c.run(world, train, gains, t_final)
            rate = sum(bool(r["success"]) for r in rows) / len(rows)
            peak = max((r.get("peak_wheel_speed_rad_s") or 0.0) for r in rows)
            points.append({"gains": gains, "success_rate": rate,
                           "peak_wheel_speed_rad_s": peak, score_name: score(rows)})
    within = [g for g in points if g["peak_wheel_speed_rad_s"] <= w_max
              and g[score_name] is not None]
    if within:
        top = max(g["success_rate"] for g in within)
        best = min((g for g in within if g["success_rate"] == top),
                   key=lambda g: g[score_name])
        note = None
    else:
        best = max(points, key=lambda g: (g["success_rate"], -g["peak_wheel_speed_rad_s"]))
        note = "no grid point settled on a training task within the bound"
    return {"gains": best["gains"], "grid": points, "procedure": PROCEDURE, "note": note}


def verdicts(summary: Mapping[str, Mapping[str, Mapping[str, Any]]],
             aware: Sequence[str] = (SLIP_AWARE,)) -> dict[str, Any]:
    """The stated rule applied to per-regime summaries ``summary[regime][law]``.

    Returns ``{regime: {...}}`` for the first slip-aware law (``aware[0]``) with every
    slip-aware law's own verdict under ``by_law``.
    """
    out: dict[str, Any] = {}
    for regime, by_law in summary.items():
        b = by_law[BASELINE]
        per: dict[str, Any] = {}
        for law in aware:
            if law not in by_law:
                continue
            a = by_law[law]
            faster = (a["median_settle_s"] is not None and b["median_settle_s"] is not None
                      and a["median_settle_s"] <= SPEEDUP_RULE * b["median_settle_s"])
            if b["median_settle_s"] is None and a["median_settle_s"] is not None:
                faster = True
            per[law] = {"slip_aware_worth_it": bool(a["success_rate"] >= b["success_rate"]
                                                    and faster),
                        "success_rate": {law: a["success_rate"],
                                         BASELINE: b["success_rate"]},
                        "median_settle_s": {law: a["median_settle_s"],
                                            BASELINE: b["median_settle_s"]}}
        first = per[aware[0]]
        out[regime] = {**first,
                       "rule": f"success(slip-aware) >= success(baseline) and (median settle "
                               f"(slip-aware) <= {SPEEDUP_RULE} x median settle (baseline) or "
                               "the baseline never settles)",
                       "by_law": per}
    return out


def summarise(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Success rate, median settle / optimum, median peak wheel speed and energy."""
    good = [r for r in rows if r["success"]]
    ratio = [r["settle_over_optimal"] for r in good if r.get("settle_over_optimal")]

    def med(k: str) -> float | None:
        v = [r[k] for r in good if r.get(k) is not None]
        return float(np.median(v)) if v else None

    return {"tasks": len(rows), "success_rate": len(good) / len(rows) if rows else 0.0,
            "median_settle_s": _median_settle(rows),
            "median_settle_over_optimal": float(np.median(ratio)) if ratio else None,
            "median_peak_wheel_speed_rad_s": med("peak_wheel_speed_rad_s"),
            "median_energy_rad2_s": med("energy_rad2_s")}


#: sizes per mode: training starts and test starts per regime, horizon [s] (0: the ideal
#: world's default), and for how many test starts per regime the optimal-control bound is
#: solved (about a minute per solve on this machine; the rest are recorded as not computed)
SIZES = {
    "quick": {"ideal": {"train": 2, "test": 2, "t_final": 0.0, "bounds": 0},
              "robot": {"train": 1, "test": 1, "t_final": 40.0, "bounds": 0}},
    "full": {"ideal": {"train": 4, "test": 20, "t_final": 0.0, "bounds": 2},
             "robot": {"train": 2, "test": 20, "t_final": 150.0, "bounds": 2}},
}


def _bound_setup(task: Task) -> Setup:
    """The design plant of a task's optimal-control bound (module notes)."""
    if task.world == "ideal":
        return Setup(traction=REGIMES["ideal"][task.regime])
    from slipwmr.params import RobotParams
    from slipwmr.world import scenarios as sc
    from slipwmr.world.params import World

    tyre = REGIMES["robot"][task.regime]
    rb = RobotParams()
    model = sc.controller_model(World(), rb, tyre.p_full(rb), tyre.eps_v)
    return Setup(traction=LinearTraction(alpha=float(model["alpha"]),
                                         beta=float(model["beta"]), eps_v=tyre.eps_v))


def optimal_bounds(test: Sequence[Task], bounds: Any, limit: int | None = None
                   ) -> dict[tuple[Any, ...], dict[str, Any]]:
    """The parking optimum of each test task (the first ``limit`` of each world/regime)."""
    from slipwmr.errors import OptimalControlError
    from slipwmr.optimal import parking

    seen: dict[tuple[str, str], int] = {}
    out: dict[tuple[Any, ...], dict[str, Any]] = {}
    for t in test:
        n = seen.get((t.world, t.regime), 0)
        seen[(t.world, t.regime)] = n + 1
        if limit is not None and n >= limit:
            out[t.key()] = {"t_opt_s": None, "status": "not computed"}
            continue
        try:
            r = parking(t.start, _bound_setup(t), bounds)
            out[t.key()] = {"t_opt_s": r.t_opt_s, "status": r.status,
                            "iterations": r.iterations, "solve_time_s": r.solve_time_s,
                            "eps_v_solved": r.extra["eps_v_solved"],
                            "plant_eps_v_reached": r.extra["plant_eps_v_reached"],
                            "replay_defect": r.replay_defect}
        except OptimalControlError as exc:  # a failed solve is recorded, never a number
            out[t.key()] = {"t_opt_s": None, "status": exc.status,
                            "error": str(exc).splitlines()[0]}
    return out


def _parking_bound(optimum: Mapping[tuple[Any, ...], Mapping[str, Any]], t: Task,
                   row: dict[str, Any]) -> dict[str, Any] | None:
    """:func:`evaluate`'s ``bound`` for parking: settle / optimum, and a settle time below it."""
    t_opt = optimum[t.key()]["t_opt_s"]
    row["settle_over_optimal"] = (row["settle_time_s"] / t_opt
                                  if row["success"] and t_opt else None)
    if row["success"] and t_opt is not None and row["settle_time_s"] < t_opt:
        return {"settle_time_s": row["settle_time_s"], "t_opt_s": t_opt}
    return None


def evaluate(cons: Mapping[str, Contender], world: str, train: Sequence[Any],
             test: Sequence[Any], w_max: float, t_final: float, regimes: Sequence[str],
             summarise_rows: Callable[[Sequence[Mapping[str, Any]]], dict[str, Any]],
             bound: Callable[[Any, dict[str, Any]], dict[str, Any] | None],
             note: Callable[[str], None], label: str,
             score: Callable[[Sequence[Mapping[str, Any]]], float | None] = _median_settle,
             score_name: str = "median_settle_s"
             ) -> tuple[dict[str, Any], dict[str, dict[str, Any]], list[dict[str, Any]]]:
    """Tune each contender on ``train`` (:func:`tune`), run it on ``test``, summarise per regime.

    ``bound(task, row)`` adds the row's figure relative to the optimum and returns the
    lower-bound violation of that row (or ``None``); the turning comparison
    (:mod:`slipwmr.compare_turning`) runs the same steps with its own summary, bound and
    score. ``note(f"{label}: tuning {name}")`` before each contender. Returns the
    contenders' records (tuning and per-task rows), ``summary[regime][law]`` and the
    violations.
    """
    records: dict[str, Any] = {}
    summary: dict[str, dict[str, Any]] = {reg: {} for reg in regimes}
    violations: list[dict[str, Any]] = []
    for name, c in cons.items():
        note(f"{label}: tuning {name}")
        tuned = tune(c, world, train, w_max, t_final, score=score, score_name=score_name)
        rows = c.run(world, test, tuned["gains"], t_final)
        for t, row in zip(test, rows, strict=True):
            bad = bound(t, row)
            if bad is not None:
                violations.append({"law": name, "task": asdict(t), **bad})
        records[name] = {**tuned, "slip_aware": c.slip_aware,
                         "test": [{"task": asdict(t), **r} for t, r in zip(test, rows,
                                                                          strict=True)]}
        for reg in regimes:
            summary[reg][name] = summarise_rows([r for t, r in zip(test, rows, strict=True)
                                                 if t.regime == reg])
    return records, summary, violations


def compare(quick: bool = True, worlds: Sequence[str] = WORLD_NAMES,
            progress: Callable[[str], None] | None = None,
            with_nmpc: bool | None = None, turning: bool = True) -> dict[str, Any]:
    """The whole comparison (``quick``: the small CI version, :data:`SIZES`).

    ``with_nmpc``: include the NMPC contender (default: in the full comparison only; its
    3 x 3 tuning grid costs about a minute per training task in ``--quick``).
    ``turning``: add the turning comparison (:mod:`slipwmr.compare_turning`) under
    ``"turning"``.
    """
    from slipwmr.optimal import Bounds

    note = progress or (lambda s: None)
    mode = "quick" if quick else "full"
    bounds = Bounds.robot_world()
    want_nmpc = (not quick) if with_nmpc is None else with_nmpc
    cons = contenders(want_nmpc)
    doc: dict[str, Any] = {"mode": mode, "bounds": asdict(bounds), "procedure": PROCEDURE,
                           "contenders_available": sorted(cons),
                           "nmpc": (f"included (horizon {NMPC_T_FINAL_S:g} s; ideal world on "
                                    "its own eps_v, see plant_eps_v)") if "nmpc" in cons else
                           "excluded (not asked for: --quick leaves it out by default)"
                           if not want_nmpc else "absent (slipwmr.nmpc does not import)",
                           "verdict_rule": verdicts.__doc__, "worlds": {}}
    t_all = time.perf_counter()
    for world in worlds:
        t0 = time.perf_counter()
        size = SIZES[mode][world]
        train, test = split(int(size["train"]), int(size["test"]), world)
        note(f"{world}: {len(train)} training, {len(test)} test tasks")
        optimum = optimal_bounds(test, bounds, limit=int(size["bounds"]))
        wd: dict[str, Any] = {
            "description": ("design plant, continuous control" if world == "ideal" else
                            "full plant, 100 Hz sampled control, sensors, actuator limits"),
            "regimes": {k: asdict(v) for k, v in REGIMES[world].items()},
            "t_final_s": size["t_final"] or Setup().sim.t_final,
            "train": [asdict(t) for t in train], "test": [asdict(t) for t in test],
            "optimal": [{"task": asdict(t), **optimum[t.key()]} for t in test],
            "contenders": {}}
        wd["contenders"], summary, violations = evaluate(
            cons, world, train, test, bounds.w_max, size["t_final"], list(REGIMES[world]),
            summarise, functools.partial(_parking_bound, optimum), note, world)
        wd["summary"] = summary
        wd["verdicts"] = verdicts(summary, [n for n, c in cons.items() if c.slip_aware])
        wd["lower_bound_violations"] = violations
        wd["wall_time_s"] = time.perf_counter() - t0
        doc["worlds"][world] = wd
    if turning:
        from slipwmr import compare_turning

        doc["turning"] = compare_turning.compare(quick, worlds, note, want_nmpc)
    doc["wall_time_s"] = time.perf_counter() - t_all
    return doc


# --- report -------------------------------------------------------------------------------


def figure(doc: Mapping[str, Any], path: Path, ratio_key: str = "median_settle_over_optimal",
           ratio_label: str = "median settle time / optimal time",
           ratio_scale: str = "symlog") -> Path:
    """Per world and regime: success rate and median settle / optimum of each contender,
    and the map of where the slip-aware law beats the baseline (green) or not (red).

    ``ratio_key``, ``ratio_label``, ``ratio_scale``: the summary's figure of merit over the
    optimum and its axis (the turning comparison draws its radius / optimum, 1.3-2.8, on a
    linear axis with the same function)."""
    from slipwmr.plotting import pyplot

    plt = pyplot()
    worlds = list(doc["worlds"])
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.8))
    cells = [(w, r) for w in worlds for r in doc["worlds"][w]["summary"]]
    laws = list(dict.fromkeys(n for w in worlds for n in doc["worlds"][w]["contenders"]))
    width = 0.8 / max(len(laws), 1)
    for j, law in enumerate(laws):
        xs = np.arange(len(cells)) + width * j
        s = [doc["worlds"][w]["summary"][r].get(law, {}) for w, r in cells]
        ax[0].bar(xs, [v.get("success_rate", 0.0) for v in s], width, label=law)
        ax[1].bar(xs, [v.get(ratio_key) or 0.0 for v in s], width, label=law)
    labels = [f"{w}\n{r}" for w, r in cells]
    for a, lab in zip(ax[:2], ("test success rate", ratio_label), strict=True):
        a.set_xticks(np.arange(len(cells)) + 0.4 - width / 2, labels)
        a.set_ylabel(lab)
    if ratio_scale == "symlog":  # settle / optimum spans 3-150
        ax[1].set_yscale("symlog", linthresh=1.0)
    else:
        ax[1].set_yscale(ratio_scale)
    ax[0].legend(fontsize=8)
    # the map: one cell per (world, regime) x slip-aware law
    aware = [n for n in laws if any(doc["worlds"][w]["contenders"].get(n, {}).get("slip_aware")
                                    for w in worlds)]
    grid = np.full((len(aware), len(cells)), np.nan)
    for i, law in enumerate(aware):
        for k, (w, r) in enumerate(cells):
            v = doc["worlds"][w]["verdicts"][r]["by_law"].get(law)
            if v is not None:
                grid[i, k] = 1.0 if v["slip_aware_worth_it"] else 0.0
    ax[2].imshow(grid, cmap="RdYlGn", vmin=0, vmax=1, aspect="auto")
    ax[2].set_xticks(np.arange(len(cells)), labels)
    ax[2].set_yticks(np.arange(len(aware)), aware)
    for i in range(len(aware)):
        for k in range(len(cells)):
            if not np.isnan(grid[i, k]):
                ax[2].text(k, i, "beats" if grid[i, k] else "does not", ha="center",
                           va="center", fontsize=8)
    ax[2].set_title("slip-aware vs baseline (verdict rule)", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _f(v: Any) -> str:
    return "-" if v is None else (f"{v:.3g}" if isinstance(v, float) else str(v))


#: the parking summary's columns after regime, law and success: (header, summary key)
SUMMARY_COLUMNS = (("median settle [s]", "median_settle_s"),
                   ("settle / optimum", "median_settle_over_optimal"),
                   ("peak wheel speed [rad/s]", "median_peak_wheel_speed_rad_s"),
                   ("energy [rad^2/s]", "median_energy_rad2_s"))


def summary_table(summary: Mapping[str, Mapping[str, Mapping[str, Any]]],
                  columns: Sequence[tuple[str, str]]) -> list[str]:
    """Markdown rows ``| regime | law | success | <columns> |`` of ``summary[regime][law]``."""
    lines = ["| regime | law | success | " + " | ".join(h for h, _ in columns) + " |",
             "|---" * (3 + len(columns)) + "|"]
    for reg, by_law in summary.items():
        for law, s in by_law.items():
            lines.append(f"| {reg} | {law} | {s['success_rate']:.0%} | "
                         + " | ".join(_f(s[k]) for _, k in columns) + " |")
    return lines


def verdict_rows(doc: Mapping[str, Any]) -> list[dict[str, Any]]:
    """One row per world, regime and slip-aware law: the verdict and its numbers."""
    out = []
    for world, wd in doc["worlds"].items():
        for reg, v in wd["verdicts"].items():
            for law, lv in v["by_law"].items():
                out.append({"world": world, "regime": reg, "law": law,
                            "worth_it": lv["slip_aware_worth_it"],
                            "success_rate": lv["success_rate"],
                            "median_settle_s": lv["median_settle_s"]})
    return out


def report_section(doc: Mapping[str, Any], fig_path: Path | None = None
                   ) -> tuple[str, list[str]]:
    """The report section "Is slip-aware control worth it?" (markdown, figure paths).

    Args:
        doc: a ``comparison.json`` document (:func:`compare`).
        fig_path: where to draw the figure (none drawn when ``None``).
    """
    b = doc["bounds"]
    lines = ["## Is slip-aware control worth it?", "",
             f"Comparison `{doc.get('mode', '?')}`; bounds |th'| <= {b['w_max']} rad/s, "
             f"|tau| <= {b['tau_max']} N m; tuning: {doc['procedure']}. NMPC: "
             f"{doc.get('nmpc', 'absent')}.", ""]
    for world, wd in doc["worlds"].items():
        lines += [f"### {world} world ({wd['description']})", "",
                  f"{len(wd['test'])} test tasks, {len(wd['train'])} training tasks "
                  "(disjoint); tuned gains: " + "; ".join(
                      f"{n} {c['gains']}" for n, c in wd["contenders"].items()) + ".", "",
                  *summary_table(wd["summary"], SUMMARY_COLUMNS)]
        n_bad = len(wd["lower_bound_violations"])
        n_opt = sum(o["t_opt_s"] is not None for o in wd["optimal"])
        lines += ["", f"Optimal-control bound solved for {n_opt} of {len(wd['optimal'])} "
                  f"test tasks; {n_bad} controller settle time(s) below it.", ""]
    lines += ["### Verdicts (computed by the rule)", "",
              "| world | regime | slip-aware law | success (law / baseline) | "
              "median settle [s] (law / baseline) | worth it? |", "|---|---|---|---|---|---|"]
    for r in verdict_rows(doc):
        sr, ms = r["success_rate"], r["median_settle_s"]
        lines.append(f"| {r['world']} | {r['regime']} | {r['law']} | "
                     f"{sr[r['law']]:.0%} / {sr[BASELINE]:.0%} | "
                     f"{_f(ms[r['law']])} / {_f(ms[BASELINE])} | "
                     f"{'yes' if r['worth_it'] else 'no'} |")
    first = next(iter(doc["worlds"].values()))
    lines += ["", f"Rule: {next(iter(first['verdicts'].values()))['rule']}."]
    figs: list[str] = []
    if fig_path is not None:
        figs.append(str(figure(doc, fig_path)))
        lines.append(f"\n![comparison]({fig_path.name})")
    turning = doc.get("turning")
    if turning:
        from slipwmr import compare_turning

        lines += ["", *compare_turning.report_lines(turning)]
        if fig_path is not None:
            tp = fig_path.with_name(fig_path.stem + "_turning" + fig_path.suffix)
            figs.append(str(figure(turning, tp, "median_radius_over_optimal",
                                   "median radius / optimum", "linear")))
            lines.append(f"\n![turning comparison]({tp.name})")
    return "\n".join(lines) + "\n", figs


def reproduce(out: Path, note: Callable[[str], None] | None = None, quick: bool = False,
              worlds: Sequence[str] = WORLD_NAMES) -> dict[str, Any]:
    """``reproduce --full``'s step: the comparison into ``out`` (JSON, section, figure).

    Returns the ``comparison.json`` document (what the report's claims are built from).
    """
    from slipwmr.outputs import dumps_json

    doc = compare(quick=quick, worlds=worlds, progress=note)
    out.mkdir(parents=True, exist_ok=True)
    text, _ = report_section(doc, out / "compare.png")
    (out / "comparison.json").write_text(dumps_json(doc))
    (out / "section.md").write_text(text)
    return doc


def add_parser(subparsers: Any) -> None:
    """Register ``slipwmr compare``."""
    p = subparsers.add_parser("compare", help="tuned comparison vs the optimal bound "
                              "(comparison.json)")
    p.add_argument("--quick", action="store_true", help="small version (CI)")
    p.add_argument("--world", choices=(*WORLD_NAMES, "both"), default="both",
                   help="which world(s) to compare in (default both)")
    p.add_argument("--nmpc", action=argparse.BooleanOptionalAction, default=None,
                   help="include the NMPC contender (default: in the full comparison, not in "
                        "--quick)")
    p.add_argument("--out", required=True, help="output directory")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """``slipwmr compare``: write ``comparison.json`` and ``section.md`` atomically."""
    from slipwmr.outputs import atomic_output_dir, check_output_target, dumps_json

    out = Path(args.out)
    check_output_target(out)
    worlds = WORLD_NAMES if args.world == "both" else (args.world,)
    doc = compare(quick=args.quick, worlds=worlds, progress=lambda s: print(s, flush=True),
                  with_nmpc=args.nmpc)
    with atomic_output_dir(out) as tmp:
        text, _ = report_section(doc, Path(tmp) / "compare.png")
        (Path(tmp) / "comparison.json").write_text(dumps_json(doc))
        (Path(tmp) / "section.md").write_text(text)
    print(text)
    print(f"comparison ({doc['mode']}) took {doc['wall_time_s']:.1f} s")
    return 0

