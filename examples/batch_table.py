"""Batch results as a table: 100 starts of the Sec. 3.1 regulation loop in one batch.

One :func:`slipwmr.engine.simulate_batch` call runs the corrected sigma-process law
(``slipwmr.regulation``, law ``"corrected"``) on the design slip plant from 100
seeded random starts (positions in a 4 m x 4 m box, any heading, at rest), and
:class:`slipwmr.results.BatchResult` stacks them into arrays ``(runs, samples,
columns)`` with a validity mask: a run that diverges (starts with a heading very
near 0 are close to the sigma-process's singular set ``z3 = 0``, Eq. 25) is
truncated there, NaN padded and masked, and its divergence time is kept.

Two CSV files are written into ``OUT_DIR`` (default ``batch_table/``):
``samples.csv`` (one row per recorded sample of every run, index ``run, t``, from
``BatchResult.to_dataframe()``) and ``runs.csv`` (one row per run: start, final
state, divergence, from ``to_dataframe(summary=True)``); the units are in the
header cells (``name [unit]``). ``to_xarray()`` gives the same as a Dataset with
dims ``run, time`` and units and meanings as attributes.

Run: ``python examples/batch_table.py [OUT_DIR]``; ``SLIPWMR_EXAMPLE_T`` sets the
horizon in seconds (default 200, the paper's). Needs pandas (``pip install slipwmr[tables]``).
"""

import os
import sys
import time
from pathlib import Path

import numpy as np

from slipwmr import regulation as R
from slipwmr.engine import simulate_batch
from slipwmr.results import BatchResult

T_FINAL = float(os.environ.get("SLIPWMR_EXAMPLE_T", "200"))  # Sec. 4.1: 200 s
OUT = Path(sys.argv[1] if len(sys.argv) > 1 else "batch_table")


def starts(n: int = 100, seed: int = 12) -> np.ndarray:
    """``n`` seeded random starts at rest: ``[x0, y0, phi, eta', v1, v2]``."""
    rng = np.random.default_rng(seed)
    return np.stack([R.Start(*rng.uniform((-2, -2, -np.pi), (2, 2, np.pi))).state()
                     for _ in range(n)])


def with_units(df):  # noqa: ANN001, ANN201
    """Name every column and index level ``name [unit]`` (the CSV convention of slipwmr)."""
    units = df.attrs["units"]
    out = df.rename(columns={c: f"{c} [{units.get(c, '')}]" for c in df.columns})
    out.index.names = [f"{n} [{units[n]}]" if n in units else n for n in df.index.names]
    return out


if __name__ == "__main__":
    setup = R.Setup()
    x0 = starts()
    t0 = time.perf_counter()
    runs = simulate_batch(R._loop("corrected"), x0, None, R.param_vectors(setup, "corrected"),
                          T_FINAL, setup.sim.dt, R.auto_substeps(setup, "corrected"),
                          setup.sim.record_every, R.BOUNDS, progress=False)
    wall = time.perf_counter() - t0
    batch = BatchResult(runs)
    samples = batch.to_dataframe()
    summary = batch.to_dataframe(summary=True)
    OUT.mkdir(parents=True, exist_ok=True)
    with_units(samples).to_csv(OUT / "samples.csv")
    with_units(summary).to_csv(OUT / "runs.csv")
    ok = ~batch.diverged
    dist = np.hypot(batch.final("x0"), batch.final("y0"))
    print(f"{batch.runs} runs x {batch.samples} samples in one batch ({wall:.2f} s wall, "
          f"compile included): arrays {batch.values.shape}, valid rows {int(batch.valid.sum())}")
    print(f"diverged={int(batch.diverged.sum())} (at t = "
          f"{np.round(batch.divergence_t[~ok], 3).tolist()} s)")
    print(f"after {T_FINAL:g} s: distance to the goal median {np.median(dist[ok]):.4f} m, "
          f"|phi| median {np.median(np.abs(batch.final('phi')[ok])):.4f} rad")
    print(f"wrote {OUT / 'samples.csv'} ({len(samples)} rows) and {OUT / 'runs.csv'} "
          f"({len(summary)} rows)")
