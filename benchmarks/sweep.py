"""Sweep throughput (issue 14, item 6): ``python -m benchmarks.sweep [--runs N] [--json F]``.

One regulation sweep spec (corrected law, Sec. 4.1 horizon 200 s, a pose grid on +-3 m
of about ``--runs`` starts, none with ``phi0 = 0``) measured side by side:

* ``sweep, 1 core``: :func:`slipwmr.sweep.run` with one engine thread;
* ``sweep, all cores``: all cores (threads of the engine's batch);
* ``sweep, Dask LocalCluster(2 x 1 thread)``: the same chunks as Dask tasks;
* each of the last two also with early stopping off (``[stop] enabled = false``): the
  efficiency against the ideal without the saving early stopping brings;
* ``naive loop``: :func:`slipwmr.regulation.simulate_regulation` once per run, timed on
  an evenly spaced subset of the runs and extrapolated (said in the output);
* ``ideal``: cores x 1 / (engine time of one full-horizon run, one thread, measured
  as a one-thread batch of a subset divided by its runs).

runs/s counts the sweep's compute (chunks through the engine, metrics, Zarr writes);
the Dask cluster start-up is shown separately. Bars (issue 14): local >= 85 % of ideal,
Dask >= 75 %, both >= 5x naive.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np


def bench_spec(runs: int, t_final: float, stop: bool) -> dict[str, Any]:
    """A pose grid of about ``runs`` starts: ``n x n`` positions x 8 headings (none 0)."""
    n = max(2, round(math.sqrt(runs / 8)))
    heads = [-math.pi + (k + 0.5) * 2 * math.pi / 8 for k in range(8)]
    return {"scenario": "regulate", "law": "corrected", "t_final": t_final, "chunk_runs": 100,
            "stop": {"enabled": stop},
            "axes": {"start.x0": {"linspace": [-3.0, 3.0, n]},
                     "start.y0": {"linspace": [-3.0, 3.0, n]}, "start.phi0": heads}}


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the table."""
    from slipwmr import regulation as R
    from slipwmr.engine import simulate_batch
    from slipwmr.sweep import parse_spec
    from slipwmr.sweep import run as sweep_run

    ap = argparse.ArgumentParser(prog="python -m benchmarks.sweep")
    ap.add_argument("--runs", type=int, default=2000, help="runs of the sweep (about)")
    ap.add_argument("--t-final", type=float, default=200.0, help="horizon [s]")
    ap.add_argument("--naive", type=int, default=40, help="runs of the naive subset")
    ap.add_argument("--json", type=Path, default=None, help="also write the numbers here")
    args = ap.parse_args(argv)
    cores = os.cpu_count() or 1
    spec = parse_spec(bench_spec(args.runs, args.t_final, True))
    spec_nostop = parse_spec(bench_spec(args.runs, args.t_final, False))
    setup = R.Setup(sim=R.RegulationSim(t_final=args.t_final))
    tmp = Path(tempfile.mkdtemp(prefix="bench-sweep-"))
    rows: list[tuple[str, float, str]] = []
    res: dict[str, Any] = {"runs": spec.n_runs, "t_final_s": args.t_final, "cores": cores}
    say = (lambda _m: None)
    try:
        # compile once (not part of any row)
        starts = [R.Start(**{k.split(".")[1]: v for k, v in spec.run_values(i).items()})
                  for i in np.linspace(0, spec.n_runs - 1, args.naive).astype(int)]
        R.simulate_regulation("corrected", starts[0], setup)
        # ideal: the engine's one-thread time per full-horizon run
        x0 = np.stack([s.state() for s in starts])
        pv = R.param_vectors(setup, "corrected")
        t0 = time.perf_counter()
        simulate_batch(R._loop("corrected"), x0, None, pv, args.t_final, setup.sim.dt,
                       R.auto_substeps(setup, "corrected"), setup.sim.record_every, R.BOUNDS,
                       n_threads=1, progress=False)
        per_run = (time.perf_counter() - t0) / len(starts)
        ideal = cores / per_run
        res["engine_single_run_s"] = per_run
        res["ideal_runs_per_s"] = ideal
        # naive loop on a subset
        t0 = time.perf_counter()
        for s in starts:
            R.simulate_regulation("corrected", s, setup)
        naive = len(starts) / (time.perf_counter() - t0)
        res["naive_runs_per_s"] = naive
        cases: list[tuple[str, Any, dict[str, Any]]] = [
            ("sweep, 1 core", spec, {"threads": 1}),
            (f"sweep, all cores ({cores})", spec, {}),
            (f"sweep, all cores ({cores}), no early stop", spec_nostop, {}),
            ("sweep, Dask LocalCluster(2 x 1)", spec, {"dask": True}),
            ("sweep, Dask LocalCluster(2 x 1), no early stop", spec_nostop, {"dask": True}),
        ]
        client = cluster = None
        for name, sp, kw in cases:
            out = tmp / name.replace(" ", "_").replace(",", "").replace("(", "").replace(")", "")
            extra = ""
            if kw.pop("dask", False):
                if client is None:
                    from distributed import Client, LocalCluster

                    t0 = time.perf_counter()
                    cluster = LocalCluster(n_workers=2, threads_per_worker=1,
                                           dashboard_address=None)
                    client = Client(cluster)
                    res["dask_startup_s"] = time.perf_counter() - t0
                    extra = f"cluster start {res['dask_startup_s']:.1f} s not counted"
                kw["client"] = client
            s = sweep_run(sp, out, figures=False, note=say, **kw)
            rate = s["runs_per_s"]
            res[name] = {"runs_per_s": rate, "compute_wall_time_s": s["compute_wall_time_s"],
                         "counts": s["counts"],
                         "stopped_early_or_diverged": s["stopped_early_or_diverged"]}
            rows.append((name, rate, extra))
            shutil.rmtree(out, ignore_errors=True)
        if client is not None:
            client.close()
            cluster.close()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"sweep benchmark: {spec.n_runs} regulation runs (corrected, {args.t_final:g} s "
          f"horizon, 1 ms RK4, law in every stage), {cores} cores")
    print(f"  engine single run (one-thread batch of {len(starts)}): {per_run * 1e3:.1f} ms -> "
          f"ideal {ideal:.1f} runs/s on {cores} cores")
    print(f"  {'case':52s} {'runs/s':>8s} {'/ideal':>7s} {'/naive':>7s}")
    print(f"  {'naive loop (simulate_regulation per run; ' + str(len(starts)) + ' runs timed,':52s}"
          f" {naive:8.1f} {naive / ideal:7.2f} {1.0:7.2f}")
    print("   extrapolated to the sweep)")
    for name, rate, extra in rows:
        print(f"  {name:52s} {rate:8.1f} {rate / ideal:7.2f} {rate / naive:7.2f}  {extra}")
    print("  bars: local >= 0.85 ideal, Dask >= 0.75 ideal, both >= 5x naive (early stopping "
          "counts); the 'no early stop' rows show the overhead alone")
    if args.json is not None:
        args.json.write_text(json.dumps(res, indent=2, default=str) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
