"""Sweeps at scale (issue 14): many closed-loop runs from one spec, locally or on Dask.

``slipwmr.sweep.run(spec, out, client=None, resume=False)`` runs a spec (see
:mod:`slipwmr.sweep.spec`) into ``out/sweep.zarr`` (an xarray Dataset), ``out/summary.json``
and ``out/figures/``; ``slipwmr sweep SPEC.toml --out DIR`` is the same from the shell.
"""

from __future__ import annotations

from slipwmr.sweep.run import open_sweep, outcome_names, run
from slipwmr.sweep.spec import SweepSpec, load_spec, parse_spec

__all__ = ["SweepSpec", "load_spec", "open_sweep", "outcome_names", "parse_spec",
           "reproduce_full", "run"]


def __getattr__(name: str) -> object:
    if name == "reproduce_full":
        from slipwmr.sweep.reproduce import reproduce_full

        return reproduce_full
    raise AttributeError(name)
