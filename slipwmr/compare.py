"""Issue 16: is slip-aware control worth it? A tuned comparison against the optimal bound.

Contenders (ideal world: the design plant ``model_design_rhs``, continuous control, the
plant the regulation laws run on): the corrected sigma-process law (slip-aware, with its
terminal phase: ``regulation_control_phased``) and the pure-rolling baseline
(slip-ignorant, ``regulation_baseline``). The NMPC contender and the robot world are not
part of this comparison (not delivered; see the issue-16 report).

Tasks: a start pose at rest x a traction regime (the design plant's linear traction:
``nominal`` alpha = 20 N, beta = -12 N, the Sec. 4.1 values, and ``low``, both
stiffnesses / 4: four times the slip for the same forces).

Tuning (ONE procedure for every contender, :data:`PROCEDURE`): a 3 x 3 grid over two
gains of the law, run on the training tasks through the engine's batch; among the grid
points with a peak wheel speed within the bound ``w_max``, those with the highest
training success rate, and of them the one with the smallest median settle time (the
Sec. 4.1 gains are a grid point, so tuning can only help on the training set).

Test: tasks with starts drawn from a different seed than the training starts (checked:
no task in both), every contender with its tuned gains, and the optimal-control bound
(:func:`slipwmr.optimal.parking`) of each test start.

Metrics per task: success (settled within 1 cm / 0.01 rad and stays, never diverged),
settle time, settle time / the optimal time, peak wheel speed, energy
``E = integral (th1'^2 + th2'^2) dt`` [rad^2/s] (trapezoid on the recorded rows; the
design plant has wheel-speed inputs, so an input-effort proxy, not Joules).

Verdict rule, per regime: "slip-aware control is worth it" iff the slip-aware law's
test success rate is >= the baseline's AND its median settle time is <= 0.9 x the
baseline's; "it is not" otherwise (the numbers behind each verdict are in the JSON).
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from slipwmr.params import LinearTraction, Setup, Start

REGIMES: dict[str, LinearTraction] = {
    "nominal": LinearTraction(alpha=20.0, beta=-12.0),
    "low": LinearTraction(alpha=5.0, beta=-3.0),
}
SLIP_AWARE, BASELINE = "corrected", "baseline"
#: the tuning grid of each contender: two gains, three values each
GRIDS: dict[str, dict[str, tuple[float, ...]]] = {
    "corrected": {"k1": (0.044, 0.1, 0.2), "K": (0.5, 1.0, 2.0)},
    "baseline": {"kb_gamma": (0.2, 0.4, 0.8), "kb_k": (0.6, 1.2, 2.4)},
}
SPEEDUP_RULE = 0.9
PROCEDURE = ("3 x 3 grid over two gains; among the points with peak wheel speed <= w_max, "
             "those with the highest training success rate; of them the smallest median "
             "settle time")


@dataclass(frozen=True)
class Task:
    """One comparison task: a start at rest on a traction regime."""

    start: Start
    regime: str

    def key(self) -> tuple[float, float, float, str]:
        """Identity of the task (the split test uses it)."""
        return (self.start.x0, self.start.y0, self.start.phi0, self.regime)


def tasks(n_starts: int, seed: int, regimes: Sequence[str] = tuple(REGIMES)) -> list[Task]:
    """``n_starts`` seeded starts (:func:`slipwmr.optimal.start_set`) x ``regimes``."""
    from slipwmr.optimal import start_set

    return [Task(s, r) for r in regimes for s in start_set(n_starts, seed=seed)]


def split(n_train: int, n_test: int, regimes: Sequence[str] = tuple(REGIMES)
          ) -> tuple[list[Task], list[Task]]:
    """Training (seed 1) and test (seed 2) tasks; raises if a task is in both."""
    from slipwmr.errors import InvalidParameterError

    train, test = tasks(n_train, 1, regimes), tasks(n_test, 2, regimes)
    both = {t.key() for t in train} & {t.key() for t in test}
    if both:
        raise InvalidParameterError(f"{len(both)} task(s) in both the training and test set")
    return train, test


def _setup(law: str, regime: str, gains: Mapping[str, float]) -> Setup:
    s = Setup(traction=REGIMES[regime])
    if law == "baseline":
        return replace(s, baseline=replace(s.baseline, **gains))
    g = dict(gains)
    if "K" in g:
        g.setdefault("L", g["K"])
    return replace(s, gains=replace(s.gains, **g))


def run_tasks(law: str, task_list: Sequence[Task], gains: Mapping[str, float]
              ) -> list[dict[str, Any]]:
    """Run ``law`` with ``gains`` on every task (one engine batch per regime)."""
    from slipwmr.engine import simulate_batch
    from slipwmr.errors import SingularStateError
    from slipwmr.regulation import BOUNDS, _loop, auto_substeps, check_start, metrics, param_vectors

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
                             None, param_vectors(setup, law), sim.t_final, sim.dt,
                             auto_substeps(setup, law), sim.record_every, BOUNDS,
                             on_divergence="truncate", progress=False)
        for i, r in zip(ok, res, strict=True):
            m = metrics(r, law, setup, task_list[i].start)
            th2 = np.asarray(r["th1_dot"]) ** 2 + np.asarray(r["th2_dot"]) ** 2
            energy = float(np.sum(0.5 * (th2[1:] + th2[:-1]) * np.diff(r.t)))
            out[i] = {"success": m["settle_time_s"] is not None and not m["diverged"],
                      "settle_time_s": m["settle_time_s"],
                      "peak_wheel_speed_rad_s": m["max_wheel_speed_rad_s"],
                      "energy_rad2_s": energy,
                      "final_position_error_m": m["final_position_error_m"],
                      "final_heading_error_rad": m["final_heading_error_rad"]}
    return [out[i] for i in range(len(task_list))]


def _median_settle(rows: Sequence[Mapping[str, Any]]) -> float | None:
    vals = [r["settle_time_s"] for r in rows if r.get("success")]
    return float(np.median(vals)) if vals else None


def tune(law: str, train: Sequence[Task], w_max: float) -> dict[str, Any]:
    """The grid procedure of the module notes; returns the chosen gains and the grid."""
    from slipwmr.errors import OptimalControlError

    names = list(GRIDS[law])
    grid = []
    for a in GRIDS[law][names[0]]:
        for b in GRIDS[law][names[1]]:
            gains = {names[0]: a, names[1]: b}
            if law == "corrected" and gains["K"] <= gains["k1"]:
                continue
            rows = run_tasks(law, train, gains)
            rate = sum(r["success"] for r in rows) / len(rows)
            peak = max((r.get("peak_wheel_speed_rad_s") or 0.0) for r in rows)
            grid.append({"gains": gains, "success_rate": rate, "peak_wheel_speed_rad_s": peak,
                         "median_settle_s": _median_settle(rows)})
    within = [g for g in grid if g["peak_wheel_speed_rad_s"] <= w_max
              and g["median_settle_s"] is not None]
    if not within:
        raise OptimalControlError(f"tuning {law}: no grid point settles within the bounds",
                                  status="tuning")
    top = max(g["success_rate"] for g in within)
    best = min((g for g in within if g["success_rate"] == top),
               key=lambda g: g["median_settle_s"])
    return {"gains": best["gains"], "grid": grid, "procedure": PROCEDURE}


def verdicts(summary: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> dict[str, Any]:
    """The stated rule applied to per-regime summaries ``summary[regime][law]``."""
    out: dict[str, Any] = {}
    for regime, by_law in summary.items():
        a, b = by_law[SLIP_AWARE], by_law[BASELINE]
        faster = (a["median_settle_s"] is not None and b["median_settle_s"] is not None
                  and a["median_settle_s"] <= SPEEDUP_RULE * b["median_settle_s"])
        if b["median_settle_s"] is None and a["median_settle_s"] is not None:
            faster = True
        worth = bool(a["success_rate"] >= b["success_rate"] and faster)
        out[regime] = {"slip_aware_worth_it": worth,
                       "rule": f"success(slip-aware) >= success(baseline) and median settle "
                               f"(slip-aware) <= {SPEEDUP_RULE} x median settle (baseline)",
                       "success_rate": {SLIP_AWARE: a["success_rate"],
                                        BASELINE: b["success_rate"]},
                       "median_settle_s": {SLIP_AWARE: a["median_settle_s"],
                                           BASELINE: b["median_settle_s"]}}
    return out


def summarise(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Success rate, median settle / optimum, median peak wheel speed and energy."""
    good = [r for r in rows if r["success"]]
    ratio = [r["settle_over_optimal"] for r in good if r.get("settle_over_optimal")]
    return {"tasks": len(rows), "success_rate": len(good) / len(rows) if rows else 0.0,
            "median_settle_s": _median_settle(rows),
            "median_settle_over_optimal": float(np.median(ratio)) if ratio else None,
            "median_peak_wheel_speed_rad_s": float(np.median(
                [r["peak_wheel_speed_rad_s"] for r in good])) if good else None,
            "median_energy_rad2_s": float(np.median([r["energy_rad2_s"] for r in good]))
            if good else None}


def compare(quick: bool = True) -> dict[str, Any]:
    """The whole comparison (``quick``: 2 training and 2 test starts per regime)."""
    from slipwmr.errors import OptimalControlError
    from slipwmr.optimal import Bounds, parking

    n_train, n_test = (2, 2) if quick else (4, 20)
    bounds = Bounds.robot_world()
    train, test = split(n_train, n_test)
    doc: dict[str, Any] = {"world": "ideal (design plant, continuous control)",
                           "bounds": asdict(bounds), "regimes": {k: asdict(v) for k, v in
                                                                 REGIMES.items()},
                           "train": [asdict(t) for t in train],
                           "test": [asdict(t) for t in test], "contenders": {}}
    optimum: dict[tuple[float, float, float, str], dict[str, Any]] = {}
    for t in test:
        try:
            r = parking(t.start, Setup(traction=REGIMES[t.regime]), bounds)
            optimum[t.key()] = {"t_opt_s": r.t_opt_s, "status": r.status,
                                "iterations": r.iterations, "solve_time_s": r.solve_time_s,
                                "eps_v_solved": r.extra["eps_v_solved"],
                                "replay_defect_per_state": r.extra["replay_defect_per_state"]}
        except OptimalControlError as exc:  # a failed solve is recorded, never a number
            optimum[t.key()] = {"t_opt_s": None, "status": exc.status,
                                "error": str(exc).splitlines()[0]}
    doc["optimal"] = [{"task": asdict(t), **optimum[t.key()]} for t in test]
    summary: dict[str, dict[str, Any]] = {reg: {} for reg in REGIMES}
    lower_bound_violations = []
    for law in (SLIP_AWARE, BASELINE):
        tuned = tune(law, train, bounds.w_max)
        rows = run_tasks(law, test, tuned["gains"])
        for t, row in zip(test, rows, strict=True):
            t_opt = optimum[t.key()]["t_opt_s"]
            row["settle_over_optimal"] = (row["settle_time_s"] / t_opt
                                          if row["success"] and t_opt else None)
            if row["success"] and t_opt is not None and row["settle_time_s"] < t_opt:
                lower_bound_violations.append({"law": law, "task": asdict(t),
                                               "settle_time_s": row["settle_time_s"],
                                               "t_opt_s": t_opt})
        doc["contenders"][law] = {**tuned, "test": [{"task": asdict(t), **r}
                                                    for t, r in zip(test, rows, strict=True)]}
        for reg in REGIMES:
            summary[reg][law] = summarise([r for t, r in zip(test, rows, strict=True)
                                           if t.regime == reg])
    doc["summary"] = summary
    doc["verdicts"] = verdicts(summary)
    doc["lower_bound_violations"] = lower_bound_violations
    return doc


def figure(doc: Mapping[str, Any], path: Path) -> Path:
    """Per regime and law: test success rate and median settle time / optimal time."""
    from slipwmr.plotting import pyplot

    plt = pyplot()

    regs = list(doc["summary"])
    laws = [SLIP_AWARE, BASELINE]
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.5))
    for j, law in enumerate(laws):
        xs = np.arange(len(regs)) + 0.35 * j
        s = [doc["summary"][r][law] for r in regs]
        ax[0].bar(xs, [v["success_rate"] for v in s], 0.35, label=law)
        ax[1].bar(xs, [v["median_settle_over_optimal"] or 0.0 for v in s], 0.35, label=law)
    for a, lab in zip(ax, ("test success rate", "median settle time / optimal time"),
                      strict=True):
        a.set_xticks(np.arange(len(regs)) + 0.175, regs)
        a.set_ylabel(lab)
    ax[1].set_yscale("log")
    ax[0].legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def report_section(doc: Mapping[str, Any], fig_path: Path | None = None
                   ) -> tuple[str, list[str]]:
    """The report section "Is slip-aware control worth it?" (markdown, figure paths).

    Args:
        doc: a ``comparison.json`` document (:func:`compare`).
        fig_path: where to draw the figure (none drawn when ``None``).
    """
    lines = ["## Is slip-aware control worth it?", "",
             f"World: {doc['world']}; bound |th'| <= {doc['bounds']['w_max']} rad/s; "
             f"{len(doc['test'])} test tasks, {len(doc['train'])} training tasks (disjoint).",
             "", "| regime | law | success | median settle [s] | settle / optimum | "
             "peak wheel speed [rad/s] | energy [rad^2/s] |", "|---|---|---|---|---|---|---|"]

    def f(v: Any) -> str:
        return "-" if v is None else (f"{v:.3g}" if isinstance(v, float) else str(v))

    for reg, by_law in doc["summary"].items():
        for law, s in by_law.items():
            lines.append(f"| {reg} | {law} | {s['success_rate']:.0%} | "
                         f"{f(s['median_settle_s'])} | {f(s['median_settle_over_optimal'])} | "
                         f"{f(s['median_peak_wheel_speed_rad_s'])} | "
                         f"{f(s['median_energy_rad2_s'])} |")
    lines.append("")
    for reg, v in doc["verdicts"].items():
        lines.append(f"- **{reg}**: slip-aware control is "
                     f"{'worth it' if v['slip_aware_worth_it'] else 'not worth it'} "
                     f"(rule: {v['rule']}).")
    n_bad = len(doc["lower_bound_violations"])
    lines.append(f"- Lower bound: {n_bad} controller settle time(s) below the optimal time.")
    figs: list[str] = []
    if fig_path is not None:
        figs.append(str(figure(doc, fig_path)))
        lines.append(f"\n![comparison]({fig_path.name})")
    return "\n".join(lines) + "\n", figs


def add_parser(subparsers: Any) -> None:
    """Register ``slipwmr compare``."""
    p = subparsers.add_parser("compare", help="tuned comparison vs the optimal bound "
                              "(comparison.json)")
    p.add_argument("--quick", action="store_true", help="small version (CI)")
    p.add_argument("--out", required=True, help="output directory")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """``slipwmr compare``: write ``comparison.json`` and ``section.md`` atomically."""
    from slipwmr.outputs import atomic_output_dir, check_output_target, dumps_json

    out = Path(args.out)
    check_output_target(out)
    doc = compare(quick=args.quick)
    with atomic_output_dir(out) as tmp:
        text, _ = report_section(doc, Path(tmp) / "compare.png")
        (Path(tmp) / "comparison.json").write_text(dumps_json(doc))
        (Path(tmp) / "section.md").write_text(text)
    print(text)
    return 0

