"""``slipwmr reproduce --out DIR``: the paper's figures, metrics and a report, in one command.

Steps (each timed, shown on stderr as it runs):

1. the paper check summary, read from ``generated/paper_check.json`` (no SymPy);
2. the regulation scenario of Sec. 4.1 with each law (``DIR/regulation/``);
3. the turning scenario of Sec. 4.2 with the references (``DIR/turning/``), Fig. 2;
   then the robot world: ideal vs robot, limits by bisection (``DIR/robot_world/``);
4. one animation of each scenario (``slipwmr animate``; GIFs in their run folders);
5. ``DIR/report.md`` and a self-contained ``DIR/report.html``.

Each closed-loop module contributes ``reproduce(out_dir, progress) -> dict``; the
report's verdicts are computed from what they return and the paper check.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from slipwmr import animate, report
from slipwmr.generated import paper_check
from slipwmr.outputs import atomic_output_dir, check_output_target


class _Progress:
    """One line per step on stderr, with elapsed times."""

    def __init__(self, total: int) -> None:
        self.total, self.step, self.t0 = total, 0, time.perf_counter()
        self.timings: dict[str, float] = {}
        self._last = self.t0
        self._name = ""

    def start(self, name: str) -> None:
        self._close()
        self.step += 1
        self._name = name
        self._last = time.perf_counter()
        print(f"[{self.step}/{self.total}] {name} ...", file=sys.stderr, flush=True)

    def note(self, text: str) -> None:
        print(f"      {text}", file=sys.stderr, flush=True)

    def _close(self) -> None:
        if self._name:
            self.timings[self._name] = time.perf_counter() - self._last
            print(f"      done in {self.timings[self._name]:.1f} s", file=sys.stderr, flush=True)
            self._name = ""

    def finish(self) -> float:
        self._close()
        return time.perf_counter() - self.t0


def run_reproduce(out: Path, progress: _Progress | None = None, full: bool = False
                  ) -> dict[str, Any]:
    """Run every step into ``out``; return a summary with paths and timings.

    ``out`` is replaced as a whole when every step is done
    (:func:`slipwmr.outputs.atomic_output_dir`); a failed or interrupted run leaves the
    previous ``out`` as it was.

    Args:
        out: the output folder.
        progress: where progress goes (default: stderr).
        full: also run the regulation grid of 192 starts, the sweeps and the tuned
            comparison of issue 16 (``comparison/``).
    """
    with atomic_output_dir(out) as tmp:
        summary = _run_into(tmp, progress, full)
    return {k: (v.replace(str(tmp), str(out)) if isinstance(v, str) else
                [f.replace(str(tmp), str(out)) for f in v] if k == "figures" else v)
            for k, v in summary.items()}


def _run_into(out: Path, progress: _Progress | None, full: bool) -> dict[str, Any]:
    from slipwmr import regulation, turning

    prog = progress or _Progress(8 if full else 6)
    prog.start("paper check (generated/paper_check.json)")
    items = paper_check()
    errata = [i for i in items if i["verdict"] != "holds"]
    prog.note(f"{len(items)} items: {len(items) - len(errata)} hold, {len(errata)} differ or "
              f"are inconsistent")
    prog.start("regulation, Sec. 4.1, every law")
    note: Callable[[str], None] = prog.note
    reg = regulation.reproduce(out / "regulation", note, grid=full)
    prog.start("turning, Sec. 4.2, with references")
    turn = turning.reproduce(out / "turning", note)
    prog.start("robot world: ideal vs robot, limits of rate and noise by bisection")
    from slipwmr.world.report import robot_world_section

    robot = robot_world_section(out, note)
    sweeps = None
    if full:
        from slipwmr.sweep import reproduce as sweep_reproduce

        prog.start("sweeps (--full): regions of attraction, turning map, mismatch")
        sweeps = sweep_reproduce.reproduce_full(out / "sweeps", note)
    comparison = None
    if full:
        from slipwmr import compare

        prog.start("is slip-aware control worth it? (--full): the tuned comparison")
        comparison = compare.reproduce(out / "comparison", note)
    prog.start("animations (slipwmr animate), one per scenario")
    animate.reproduce(out, reg["default_law"], note)
    prog.start("report")
    rows = [*report.paper_check_claim(items),
            *report.regulation_claims(reg["by_law"], reg["default_law"], reg.get("grid")),
            *report.phase_claims(reg.get("long_run"), reg.get("small_heading")),
            *report.turning_claims(turn["main"], turn.get("grid"), turn.get("speed_law_paper")),
            *report.robot_world_claims(robot),
            *(report.sweep_claims(sweeps) if sweeps is not None else []),
            *(report.comparison_claims(comparison) if comparison is not None else [])]
    figures = report.figure_files(out)
    md, page = report.write(out, rows, figures, errata,
                            extra_md=lambda: [*report.robot_world_table(robot), *(
                                ["", *report.comparison_table(comparison)]
                                if comparison is not None else [])])
    (out / "claims.json").write_text(json.dumps([r.__dict__ for r in rows], indent=2) + "\n")
    total = prog.finish()
    summary = {"report_md": str(md), "report_html": str(page), "figures": [str(f) for f in figures],
               "timings_s": prog.timings, "total_s": total}
    (out / "timings.json").write_text(json.dumps({**prog.timings, "total": total},
                                                 indent=2) + "\n")
    return summary


def add_parser(sub: Any) -> None:
    """Register ``slipwmr reproduce``."""
    p = sub.add_parser("reproduce", help="reproduce the paper's figures and metrics, and report")
    # beside results/regulate and results/turn (the other commands' defaults), not above
    # them: an output folder is replaced as a whole
    p.add_argument("--out", type=Path, default=Path("results/reproduce"),
                   help="output folder (results/reproduce)")
    p.add_argument("--full", action="store_true",
                   help="also run the regulation grid of 192 starts (regulation/grid.json) and "
                        "the sweeps (sweeps/: regions of attraction of three laws on "
                        "25 x 25 x 8 poses, the 12 x 12 turning map, the +-40 %% mismatch "
                        "sweeps; about an hour on 2 cores) and the tuned comparison of "
                        "issue 16 (comparison/: 'slipwmr compare' in full)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """CLI body of ``slipwmr reproduce``."""
    check_output_target(args.out)
    summary = run_reproduce(args.out, full=args.full)
    print(f"report: {summary['report_md']} and {summary['report_html']} "
          f"({len(summary['figures'])} figures, {summary['total_s']:.1f} s)")
    return 0
