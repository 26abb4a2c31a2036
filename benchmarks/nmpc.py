"""NMPC solve times (issue 16, item 2): ``python -m benchmarks.nmpc [--starts N] [--json F]``.

The NMPC's real-time feasibility is a speed claim, so it is measured here and not in a
timed unit test: per-sample solve time of the parking NMPC (:mod:`slipwmr.nmpc`, IPOPT, the
measured default) at its default 10 Hz rate,

* from the Sec. 4.1 start in the robot world and in the ideal world (the bar: the robot
  world's 99th percentile below the control period, and the goal reached);
* from ``--starts`` starts of :func:`slipwmr.optimal.start_set` in the robot world (how
  the tail depends on the start);
* the turning NMPC (:func:`slipwmr.nmpc.nmpc_turn`, IPOPT, 20 Hz) in the robot world on
  ``mu = 0.3, 2 m/s`` and ``mu = 0.7, 1 m/s`` (the bar: p99 below the 50 ms period, the
  radius within the ESC law's 1.07 x tyre limit, ``|F3|`` above its 0.93 x peak).

Each run's median, 99th percentile and max solve time are printed with the ratio
p99 / period; the machine (cores, load average at the start and end) is printed with them,
because a loaded machine stretches exactly the tail this measures.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
from pathlib import Path
from typing import Any

from slipwmr.nmpc import nmpc_regulate, nmpc_turn
from slipwmr.optimal import start_set
from slipwmr.params import Start


def _machine() -> dict[str, Any]:
    return {"cores": os.cpu_count(), "python": platform.python_version(),
            "processor": platform.processor() or platform.machine(),
            "load_average": list(os.getloadavg())}


def _row(name: str, m: dict[str, Any]) -> dict[str, Any]:
    st = m.get("solve_time_s") or {}
    period = m.get("control_period_s")
    p99 = st.get("p99")
    return {"name": name, "success": bool(m.get("success")), "median_s": st.get("median"),
            "p99_s": p99, "max_s": st.get("max"), "period_s": period,
            "p99_over_period": (p99 / period) if p99 is not None and period else None,
            "settle_time_s": m.get("settle_time_s"), "error": m.get("error")}


def run_bench(n_starts: int = 5) -> dict[str, Any]:
    """Run the cases; return the report (the machine, the rows and the bar)."""
    machine = _machine()
    rows = [_row("sec41 robot", nmpc_regulate(Start(), world="robot")),
            _row("sec41 ideal", nmpc_regulate(Start(), world="ideal"))]
    for i, s in enumerate(start_set(n_starts, seed=16)):
        rows.append(_row(f"start {i} robot", nmpc_regulate(s, world="robot")))
    turns = []
    for mu, v in ((0.3, 2.0), (0.7, 1.0)):
        m = nmpc_turn(mu, v, world="robot")
        row = _row(f"turn {mu:g}/{v:g} robot", m)
        row["success"] = bool(m.get("success") and m["radius_over_limit"] <= 1.07
                              and m["f3_steady_over_peak"] >= 0.93)
        row["radius_over_limit"] = m.get("radius_over_limit")
        row["f3_over_peak"] = m.get("f3_steady_over_peak")
        rows.append(row)
        turns.append(row)
    machine["load_average_end"] = list(os.getloadavg())
    sec = rows[0]
    bar = bool(sec["success"] and sec["p99_over_period"] is not None
               and sec["p99_over_period"] < 1.0)
    turn_bar = all(r["success"] and r["p99_over_period"] is not None
                   and r["p99_over_period"] < 1.0 for r in turns)
    return {"machine": machine, "rows": rows,
            "bars": {"robot world Sec. 4.1: goal reached and p99 < period": bar,
                     "robot world turns: ESC bars met and p99 < period": turn_bar}}


def _fmt_ms(v: float | None) -> str:
    return "-" if v is None else f"{1e3 * v:.1f}"


def _print(rep: dict[str, Any]) -> None:
    m = rep["machine"]
    print(f"NMPC solve times, IPOPT, 10 Hz (turns 20 Hz); {m['cores']} cores, "
          f"{m['processor']}, Python {m['python']}, load average {m['load_average'][0]:.2f} -> "
          f"{m['load_average_end'][0]:.2f}")
    print(f"{'run':<16} {'median ms':>10} {'p99 ms':>8} {'max ms':>8} {'p99/period':>11} "
          f"{'settle s':>9}  goal (turns: radius/limit, |F3|/peak)")
    for r in rep["rows"]:
        ratio = "-" if r["p99_over_period"] is None else f"{r['p99_over_period']:.2f}"
        settle = "-" if r["settle_time_s"] is None else f"{r['settle_time_s']:.2f}"
        print(f"{r['name']:<16} {_fmt_ms(r['median_s']):>10} {_fmt_ms(r['p99_s']):>8} "
              f"{_fmt_ms(r['max_s']):>8} {ratio:>11} {settle:>9}  "
              f"{'yes' if r['success'] else 'NO ' + str(r['error'] or '')}"
              + (f" ({r['radius_over_limit']:.4f}, {r['f3_over_peak']:.4f})"
                 if r.get("radius_over_limit") is not None else ""))
    print("bars: " + ", ".join(f"{k} {'PASS' if v else 'FAIL'}" for k, v in rep["bars"].items()))


def main(argv: list[str] | None = None) -> int:
    """CLI entry: run the NMPC bench, print the table, optionally write JSON."""
    ap = argparse.ArgumentParser(prog="python -m benchmarks.nmpc",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--starts", type=int, default=5, help="robot-world starts besides Sec. 4.1")
    ap.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    a = ap.parse_args(argv)
    rep = run_bench(a.starts)
    _print(rep)
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(rep, indent=2) + "\n")
        print(f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
