"""``slipwmr sweep SPEC.toml --out DIR [--dask local[:N] | --dask tcp://HOST:PORT] [--resume]``."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def add_parser(subparsers: Any) -> None:
    """Register ``slipwmr sweep``."""
    p = subparsers.add_parser("sweep", help="many runs from a spec (regions of attraction, "
                                            "turning maps, mismatch) into DIR/sweep.zarr")
    p.add_argument("spec", type=Path, help="sweep spec (TOML; see slipwmr.sweep.spec)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--dask", default=None, metavar="local[:N]|tcp://HOST:PORT",
                   help="run the chunks as Dask tasks: a LocalCluster of N processes, or a "
                        "running scheduler")
    p.add_argument("--resume", action="store_true",
                   help="continue DIR/sweep.zarr: compute only chunks not yet written")
    p.add_argument("--threads", type=int, default=None,
                   help="local engine threads (default: all cores)")
    p.add_argument("--no-figures", action="store_true", help="skip DIR/figures/")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """``slipwmr sweep``: 0 on success; bad specs raise InvalidParameterError (exit 2)."""
    from slipwmr.errors import InvalidParameterError
    from slipwmr.sweep.run import run as run_sweep
    from slipwmr.sweep.spec import load_spec

    if args.threads is not None and args.threads < 1:
        raise InvalidParameterError(f"--threads {args.threads}: must be >= 1")
    spec = load_spec(args.spec)
    s = run_sweep(spec, args.out, resume=args.resume, dask=args.dask, threads=args.threads,
                  figures=not args.no_figures)
    print(f"sweep: {s['runs']} runs, {s['chunks_computed']} of {s['chunks']} chunks computed, "
          f"{s['runs_per_s']:.1f} runs/s, counts {s['counts']} -> {args.out}")
    return 0
