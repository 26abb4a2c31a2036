"""Issue 16, the turning half: is the slip-aware turning law worth it? Tuned, against the optimum.

The task of Sec. 3.2: from straight driving at a speed, turn as sharply as the ground
allows while holding that speed. Contenders (pluggable, :func:`contenders`):

* ``esc`` (slip-aware): the paper's corrected sliding-mode extremum-seeking law with its
  lateral-force observer (``turning_controller``), gains by :meth:`TurningGains.rule`
  scaled with the task's friction, two of them tuned (``lam``, ``gamma``);
* ``pure_rolling`` (slip-ignorant): a wheel-speed servo to Eq. 9's pure-rolling wheel
  speeds for a commanded circle of ``radius_factor`` x the tyre limit
  ``m v^2 / F3_peak`` (``turning_pure_rolling``), ``radius_factor`` tuned: what a user
  ignoring slip would build, asking for a circle the tyre can (or cannot) hold;
* ``nmpc`` (slip-aware) when :mod:`slipwmr.nmpc` offers ``nmpc_turn``.

Both worlds: ``ideal`` (:func:`slipwmr.turning.simulate_turn`: full plant, 1 kHz control)
and ``robot`` (:func:`slipwmr.world.run.simulate_turn`: 1 kHz sampled, sensors, delay,
torque limits, the law reading the measured state). Every contender is given the task's
friction (the ESC law's gain rule and the reference's commanded circle scale with it; the
paper's law assumes the peak force bound known), so none knows more than another.

Tasks: a regime (``nominal``: mu around 0.3, Magic Formula stiffness B = 10; ``low``: mu
around 0.1, B = 5) x a friction and a speed drawn from it: training draws from seed 1,
test draws from seed 2 (checked disjoint).

Metrics per task (from the run's second half, as the turning metrics): success = no
divergence, a steady circle fitted, and the speed held (the mean speed within
:data:`SPEED_TOL` of the set speed: a robot that slows down turns tighter for free); the
steady radius over the optimum ``R_opt`` (:func:`slipwmr.optimal.steady_turn`, the
tightest steady circle of the full plant at that speed under the same torque and
wheel-speed bounds), over the tyre limit, ``|F3| / peak``, peak wheel speed and the
energy proxy ``integral (th1'^2 + th2'^2) dt`` (as in the parking comparison). A radius
below ``R_opt`` at the held speed is a lower-bound violation, recorded (either the optimum
is only local or a run is wrong).

Tuning (the parking comparison's procedure, with radius for settle time): on the training
tasks, among the grid points whose peak wheel speed stays within ``w_max``, those with
the highest success rate; of them the smallest median radius / optimum.

Verdict per world and regime, each slip-aware contender against the baseline: worth it
iff its test success rate is >= the baseline's and (its median radius / optimum is <=
:data:`slipwmr.compare.SPEEDUP_RULE` x the baseline's, or the baseline never succeeds).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from slipwmr.params import TyreParams

WORLD_NAMES = ("ideal", "robot")
#: the regimes: the tyre (its mu replaced per task) and the range the task's mu is drawn from
REGIMES: dict[str, dict[str, Any]] = {
    "nominal": {"tyre": TyreParams(mu=0.3), "mu": (0.25, 0.35)},
    "low": {"tyre": TyreParams(mu=0.1, B_lat=5.0, B_lon=5.0), "mu": (0.08, 0.12)},
}
SPEED_RANGE = (1.0, 3.0)
#: success needs |mean speed of the second half / set speed - 1| <= SPEED_TOL
SPEED_TOL = 0.01
BASELINE = "pure_rolling"
PROCEDURE = ("grid over the law's gains; among the points with peak wheel speed <= w_max, "
             "those with the highest training success rate; of them the smallest median "
             "radius / optimum")
GRIDS: dict[str, dict[str, tuple[float, ...]]] = {
    "esc": {"lam": (0.25, 0.5, 1.0), "gamma": (0.1, 0.2, 0.4)},
    "pure_rolling": {"radius_factor": (0.8, 0.9, 1.0, 1.1, 1.2)},
}
#: training and test draws per regime, and the horizon [s]
SIZES = {"quick": {"train": 1, "test": 1, "t_final": 10.0},
         "full": {"train": 3, "test": 10, "t_final": 10.0}}


@dataclass(frozen=True)
class TurnTask:
    """One turning task: a regime, its friction and the speed, in a world."""

    regime: str
    mu: float
    speed: float
    world: str = "ideal"

    def key(self) -> tuple[str, float, float, str]:
        """Identity of the task (the split test uses it)."""
        return (self.regime, self.mu, self.speed, self.world)

    def tyre(self) -> TyreParams:
        """The plant's tyre of this task."""
        return replace(REGIMES[self.regime]["tyre"], mu=self.mu)


def tasks(n: int, seed: int, world: str = "ideal",
          regimes: Sequence[str] | None = None) -> list[TurnTask]:
    """``n`` seeded (mu, speed) draws per regime (``numpy.random.default_rng([seed, 16])``)."""
    rng = np.random.default_rng([seed, 16])
    out = []
    for reg in (regimes or list(REGIMES)):
        lo, hi = REGIMES[reg]["mu"]
        for _ in range(n):
            out.append(TurnTask(reg, round(float(rng.uniform(lo, hi)), 4),
                                round(float(rng.uniform(*SPEED_RANGE)), 3), world))
    return out


def split(n_train: int, n_test: int, world: str = "ideal",
          regimes: Sequence[str] | None = None) -> tuple[list[TurnTask], list[TurnTask]]:
    """Training (seed 1) and test (seed 2) tasks; raises if a task is in both."""
    from slipwmr.errors import InvalidParameterError

    train, test = tasks(n_train, 1, world, regimes), tasks(n_test, 2, world, regimes)
    both = {t.key() for t in train} & {t.key() for t in test}
    if both:
        raise InvalidParameterError(f"{len(both)} turning task(s) in both the training and "
                                    "test set")
    return train, test


@dataclass(frozen=True)
class TurnContender:
    """A turning law: its kind, tuning grid and runner ``run(tasks, gains, t_final)``."""

    name: str
    slip_aware: bool
    grid: Mapping[str, tuple[float, ...]]
    run: Callable[[Sequence[TurnTask], Mapping[str, float], float], list[dict[str, Any]]]


def optimum(task: TurnTask, bounds: Any) -> dict[str, Any]:
    """The steady-turn optimum of a task (:func:`slipwmr.optimal.steady_turn`), or its error."""
    from slipwmr.errors import OptimalControlError
    from slipwmr.optimal import steady_turn

    try:
        r = steady_turn(task.speed, task.tyre(), bounds=bounds)
    except OptimalControlError as exc:  # recorded, never a number
        return {"radius_opt_m": None, "status": exc.status, "error": str(exc).splitlines()[0]}
    return {"radius_opt_m": r["radius_m"], "status": r["status"],
            "tyre_limit_radius_m": r["tyre_limit_radius_m"],
            "iterations": r["iterations"], "solve_time_s": r["solve_time_s"]}


def row_of(run_: Any, task: TurnTask, r_opt: float | None) -> dict[str, Any]:
    """One task's metrics from a :class:`slipwmr.turning.TurnRun` (module notes)."""
    res = run_.result
    return row_from(run_.metrics, np.asarray(res.t), np.asarray(res["th1_dot"]),
                    np.asarray(res["th2_dot"]), task, r_opt)


def row_from(m: Mapping[str, Any], t: np.ndarray, w1: np.ndarray, w2: np.ndarray,
             task: TurnTask, r_opt: float | None) -> dict[str, Any]:
    """One task's metrics from turning metrics ``m`` (the names of
    :func:`slipwmr.turning.turning_metrics`) and the wheel speeds over time."""
    th2 = w1**2 + w2**2
    radius, v = m.get("steady_radius_m"), m.get("mean_speed_last_half_m_s")
    held = v is not None and abs(v / task.speed - 1.0) <= SPEED_TOL
    ok = m.get("diverged") is None and radius is not None and held
    return {"success": bool(ok), "diverged": m.get("diverged"),
            "steady_radius_m": radius, "mean_speed_m_s": v, "speed_held": bool(held),
            "radius_over_optimal": (float(radius) / r_opt
                                    if ok and radius is not None and r_opt else None),
            "radius_over_tyre_limit": m.get("radius_over_limit"),
            "f3_over_peak": m.get("f3_steady_over_peak"),
            "peak_wheel_speed_rad_s": float(np.max(np.maximum(np.abs(w1), np.abs(w2))))
            if len(t) else None,
            "energy_rad2_s": float(np.sum(0.5 * (th2[1:] + th2[:-1]) * np.diff(t)))
            if len(t) > 1 else None}


def _law_rows(law: str) -> Callable[[Sequence[TurnTask], Mapping[str, float], float],
                                    list[dict[str, Any]]]:
    def go(task_list: Sequence[TurnTask], gains: Mapping[str, float], t_final: float
           ) -> list[dict[str, Any]]:
        from slipwmr import turning as T
        from slipwmr.params import RobotParams
        from slipwmr.world import run as W

        robot = RobotParams()
        rows = []
        for task in task_list:
            tyre = task.tyre()
            sim = T.TurningSim(t_final=t_final)
            kw: dict[str, Any] = {"tyre": tyre}
            if law == BASELINE:
                kw["references"] = replace(T.ReferenceGains(), **gains)
            elif task.world == "ideal":
                kw["gains"] = replace(T.TurningGains.rule(tyre, robot), **gains)
            if task.world == "ideal":
                run_ = W.simulate_turn(task.mu, task.speed, world="ideal", controller=law,
                                       sim=sim, **kw)
            else:
                cfg = W.RobotTurning(sim=sim)
                if law != BASELINE:  # the robot world's rule, two gains replaced
                    cfg = replace(cfg, gains=replace(cfg.turning_gains(tyre, robot), **gains))
                run_ = W.simulate_turn(task.mu, task.speed, world="robot", controller=law,
                                       robot_cfg=cfg, **kw)
            rows.append(row_of(run_, task, task_opt(task)))
        return rows
    return go


_OPT: dict[tuple[Any, ...], dict[str, Any]] = {}


def task_opt(task: TurnTask) -> float | None:
    """``R_opt`` of a task (cached per process; the robot world's actuator bounds)."""
    from slipwmr.optimal import Bounds

    k = (task.regime, task.mu, task.speed)
    if k not in _OPT:
        _OPT[k] = optimum(task, Bounds.robot_world())
    return _OPT[k]["radius_opt_m"]


#: the turning NMPC's grid (``slipwmr.nmpc.TurnGains``; its defaults are grid points)
NMPC_GRID: dict[str, tuple[float, ...]] = {"horizon_s": (0.5, 1.0), "r_u": (0.3, 1.0, 3.0)}


def _nmpc_contender() -> TurnContender | None:
    """``slipwmr.nmpc.nmpc_turn`` (the tracking NMPC at 20 Hz, IPOPT) as a contender."""
    from slipwmr.compare import _nmpc_module

    nmpc = _nmpc_module()
    if nmpc is None or not hasattr(nmpc, "nmpc_turn"):
        return None

    def go(task_list: Sequence[TurnTask], gains: Mapping[str, float], t_final: float
           ) -> list[dict[str, Any]]:
        rows = []
        for task in task_list:
            m = nmpc.nmpc_turn(task.mu, task.speed, world=task.world, tyre=task.tyre(),
                               gains=dict(gains), t_final=t_final, keep_trace=True)
            tr = m.pop("trace", None)
            if tr is None:  # a failed solve or a divergence: recorded, no figures
                rows.append({"success": False, "diverged": m.get("error_type"),
                             "error": m.get("error"), "steady_radius_m": None,
                             "speed_held": False, "radius_over_optimal": None,
                             "peak_wheel_speed_rad_s": None})
                continue
            row = row_from({**m, "diverged": None}, tr.t, tr.u_wheel[:, 0], tr.u_wheel[:, 1],
                           task, task_opt(task))
            row["solve_time_p99_s"] = m.get("solve_time_p99_s")
            row["fallbacks"] = m.get("fallbacks")
            rows.append(row)
        return rows

    return TurnContender("nmpc", True, NMPC_GRID, go)


def contenders(with_nmpc: bool = True) -> dict[str, TurnContender]:
    """``esc`` and ``pure_rolling``, and ``nmpc`` when it offers a turning NMPC."""
    out = {"esc": TurnContender("esc", True, GRIDS["esc"], _law_rows("esc")),
           BASELINE: TurnContender(BASELINE, False, GRIDS[BASELINE], _law_rows(BASELINE))}
    c = _nmpc_contender() if with_nmpc else None
    if c is not None:
        out["nmpc"] = c
    return out


def _median_radius(rows: Sequence[Mapping[str, Any]]) -> float | None:
    v = [r["radius_over_optimal"] for r in rows if r.get("success")
         and r.get("radius_over_optimal") is not None]
    return float(np.median(v)) if v else None


def summarise(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Success rate and medians (over the successful runs) of one regime's test rows."""
    good = [r for r in rows if r["success"]]

    def med(k: str) -> float | None:
        v = [r[k] for r in good if r.get(k) is not None]
        return float(np.median(v)) if v else None

    return {"tasks": len(rows), "success_rate": len(good) / len(rows) if rows else 0.0,
            "median_radius_over_optimal": _median_radius(rows),
            "median_radius_over_tyre_limit": med("radius_over_tyre_limit"),
            "median_f3_over_peak": med("f3_over_peak"),
            "median_peak_wheel_speed_rad_s": med("peak_wheel_speed_rad_s"),
            "median_energy_rad2_s": med("energy_rad2_s")}


def verdicts(summary: Mapping[str, Mapping[str, Mapping[str, Any]]],
             aware: Sequence[str]) -> dict[str, Any]:
    """The rule of the module notes on ``summary[regime][law]``."""
    from slipwmr.compare import SPEEDUP_RULE

    out: dict[str, Any] = {}
    for regime, by_law in summary.items():
        b = by_law[BASELINE]
        per: dict[str, Any] = {}
        for law in aware:
            if law not in by_law:
                continue
            a = by_law[law]
            ra, rb = a["median_radius_over_optimal"], b["median_radius_over_optimal"]
            tighter = (ra is not None and rb is not None and ra <= SPEEDUP_RULE * rb) or (
                rb is None and ra is not None)
            per[law] = {"slip_aware_worth_it": bool(a["success_rate"] >= b["success_rate"]
                                                    and tighter),
                        "success_rate": {law: a["success_rate"], BASELINE: b["success_rate"]},
                        "median_radius_over_optimal": {law: ra, BASELINE: rb}}
        out[regime] = {"rule": f"success(slip-aware) >= success(baseline) and (median radius "
                               f"/ optimum (slip-aware) <= {SPEEDUP_RULE} x the baseline's, "
                               "or the baseline never succeeds)", "by_law": per}
    return out


def _inside_optimum(t: TurnTask, row: dict[str, Any]) -> dict[str, Any] | None:
    """:func:`slipwmr.compare.evaluate`'s ``bound``: a held circle inside the optimum."""
    ro = row.get("radius_over_optimal")
    if row["success"] and ro is not None and ro < 1.0:
        return {"radius_over_optimal": ro}
    return None


def compare(quick: bool = True, worlds: Sequence[str] = WORLD_NAMES,
            progress: Callable[[str], None] | None = None, with_nmpc: bool = True,
            w_max: float | None = None) -> dict[str, Any]:
    """The turning comparison (``quick``: :data:`SIZES` ``quick``); JSON-ready."""
    from slipwmr.compare import evaluate
    from slipwmr.optimal import Bounds

    note = progress or (lambda s: None)
    size = SIZES["quick" if quick else "full"]
    bounds = Bounds.robot_world()
    w_max = bounds.w_max if w_max is None else w_max
    cons = contenders(with_nmpc)
    doc: dict[str, Any] = {"procedure": PROCEDURE, "speed_tol": SPEED_TOL,
                           "regimes": {k: {"tyre": asdict(v["tyre"]), "mu_range": v["mu"]}
                                       for k, v in REGIMES.items()},
                           "speed_range_m_s": SPEED_RANGE, "t_final_s": size["t_final"],
                           "contenders_available": sorted(cons),
                           "verdict_rule": verdicts.__doc__, "worlds": {}}
    t_all = time.perf_counter()
    for world in worlds:
        t0 = time.perf_counter()
        train, test = split(int(size["train"]), int(size["test"]), world)
        note(f"turning, {world}: {len(train)} training, {len(test)} test tasks")
        wd: dict[str, Any] = {"train": [asdict(t) for t in train],
                              "test": [asdict(t) for t in test],
                              "optimal": [{"task": asdict(t), **_opt_record(t)} for t in test],
                              "contenders": {}}
        wd["contenders"], summary, violations = evaluate(
            {n: _as_contender(c) for n, c in cons.items()}, world, train, test, w_max,
            float(size["t_final"]), list(REGIMES), summarise, _inside_optimum, note,
            f"turning, {world}", score=_median_radius,
            score_name="median_radius_over_optimal")
        wd["summary"] = summary
        wd["verdicts"] = verdicts(summary, [n for n, c in cons.items() if c.slip_aware])
        wd["lower_bound_violations"] = violations
        wd["wall_time_s"] = time.perf_counter() - t0
        doc["worlds"][world] = wd
    doc["wall_time_s"] = time.perf_counter() - t_all
    return doc


def _opt_record(task: TurnTask) -> dict[str, Any]:
    task_opt(task)
    return dict(_OPT[(task.regime, task.mu, task.speed)])


def _as_contender(c: TurnContender) -> Any:
    """The parking comparison's :class:`slipwmr.compare.Contender` view (for its ``tune``)."""
    from slipwmr.compare import Contender

    def run(world: str, tasks_: Sequence[Any], gains: Mapping[str, float], t_final: float
            ) -> list[dict[str, Any]]:
        return c.run(tasks_, gains, t_final)

    return Contender(c.name, c.slip_aware, c.grid, run)


#: the turning summary's columns (:func:`slipwmr.compare.summary_table`)
SUMMARY_COLUMNS = (("median radius / optimum", "median_radius_over_optimal"),
                   ("radius / tyre limit", "median_radius_over_tyre_limit"),
                   ("abs(F3) / peak", "median_f3_over_peak"),
                   ("peak wheel speed [rad/s]", "median_peak_wheel_speed_rad_s"),
                   ("energy [rad^2/s]", "median_energy_rad2_s"))


def report_lines(doc: Mapping[str, Any]) -> list[str]:
    """The turning part of the report section (markdown lines)."""
    from slipwmr.compare import _f, summary_table

    lines = ["### Turning: the tightest circle at a held speed", "",
             f"Tuning: {doc['procedure']}. Success: no divergence, a steady circle, the mean "
             f"speed within {doc['speed_tol']:.0%} of the set speed. Radius relative to the "
             "steady-turn optimum of the full plant under the same bounds.", ""]
    for world, wd in doc["worlds"].items():
        lines += [f"#### {world} world", "",
                  f"{len(wd['test'])} test tasks, {len(wd['train'])} training tasks "
                  "(disjoint); tuned gains: " + "; ".join(
                      f"{n} {c['gains']}" for n, c in wd["contenders"].items()) + ".", "",
                  *summary_table(wd["summary"], SUMMARY_COLUMNS)]
        n_opt = sum(o["radius_opt_m"] is not None for o in wd["optimal"])
        lines += ["", f"Steady-turn optimum solved for {n_opt} of {len(wd['optimal'])} test "
                  f"tasks; {len(wd['lower_bound_violations'])} run(s) inside it.", ""]
    lines += ["| world | regime | slip-aware law | success (law / baseline) | "
              "median radius / optimum (law / baseline) | worth it? |",
              "|---|---|---|---|---|---|"]
    for world, wd in doc["worlds"].items():
        for reg, v in wd["verdicts"].items():
            for law, lv in v["by_law"].items():
                sr, rr = lv["success_rate"], lv["median_radius_over_optimal"]
                lines.append(f"| {world} | {reg} | {law} | {sr[law]:.0%} / {sr[BASELINE]:.0%} "
                             f"| {_f(rr[law])} / {_f(rr[BASELINE])} | "
                             f"{'yes' if lv['slip_aware_worth_it'] else 'no'} |")
    first = next(iter(doc["worlds"].values()), None)
    if first is not None:
        lines += ["", f"Rule: {next(iter(first['verdicts'].values()))['rule']}."]
    return lines

