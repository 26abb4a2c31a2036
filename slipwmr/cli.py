"""The ``slipwmr`` command line.

Subcommands: ``functions`` and ``describe`` (the emitted functions), ``paper-check``
(the verdicts recorded in ``generated/paper_check.json``), and the closed loops
``regulate``, ``turn`` and ``reproduce``, each contributed by its module through
``add_parser(subparsers)`` and ``run(args) -> int``.

Exit codes: 0 success; 2 invalid input (bad parameter, singular start state);
3 a diverging run (its rows and metrics up to the divergence are still written);
4 stale or missing ``generated/``; 1 anything else that slipwmr raises on purpose.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from collections.abc import Sequence

from slipwmr.errors import (
    DivergenceError,
    InvalidParameterError,
    SingularStateError,
    SlipwmrError,
    StaleGeneratedError,
)

#: modules that contribute a subcommand through add_parser/run
COMMAND_MODULES = ("slipwmr.regulation", "slipwmr.turning", "slipwmr.reproduce",
                   "slipwmr.sweep.cli")

EXIT_INVALID, EXIT_DIVERGED, EXIT_STALE, EXIT_OTHER = 2, 3, 4, 1


def _functions(args: argparse.Namespace) -> int:
    from slipwmr.generated import describe, functions

    for name in functions():
        print(f"{name:36s} {describe(name).docline}")
    return 0


def _describe(args: argparse.Namespace) -> int:
    from slipwmr.generated import describe

    info = describe(args.name)
    print(f"{info.name}: {info.docline}")
    print(f"  equations: {', '.join(info.equations)}")
    for kind, ports in (("in ", info.inputs), ("out", info.outputs)):
        for p in ports:
            cols = ", ".join(f"{lab} [{u}]" for lab, u in zip(p.labels, p.units, strict=False))
            print(f"  {kind} {p.name}: {cols}")
    return 0


def _paper_check(args: argparse.Namespace) -> int:
    from slipwmr.generated import generated_dir

    items = json.loads((generated_dir() / "paper_check.json").read_text())
    for it in items:
        if args.all or it["verdict"] != "holds":
            print(f"Eq. {it['eq']:10s} {it['verdict']:12s} {it['quantity']}")
            if it["verdict"] != "holds":
                print(f"    consequence: {it['consequence']}")
    counts = {v: sum(i["verdict"] == v for i in items) for v in ("holds", "differs",
                                                                    "inconsistent")}
    print(f"{len(items)} items: {counts['holds']} hold, {counts['differs']} differ, "
          f"{counts['inconsistent']} inconsistent")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every available subcommand."""
    parser = argparse.ArgumentParser(prog="slipwmr", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("functions", help="list the emitted CasADi functions")
    p.set_defaults(func=_functions)
    p = sub.add_parser("describe", help="ports, units and equations of one function")
    p.add_argument("name")
    p.set_defaults(func=_describe)
    p = sub.add_parser("paper-check", help="the paper check's verdicts (from generated/)")
    p.add_argument("--all", action="store_true", help="also list the items that hold")
    p.set_defaults(func=_paper_check)
    for mod_name in COMMAND_MODULES:
        try:
            mod = importlib.import_module(mod_name)
        except ModuleNotFoundError as exc:
            if exc.name != mod_name:
                raise
            continue
        mod.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``slipwmr`` console script."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (InvalidParameterError, SingularStateError) as exc:
        print(f"slipwmr: invalid input: {exc}", file=sys.stderr)
        return EXIT_INVALID
    except DivergenceError as exc:
        print(f"slipwmr: the run diverged at t = {exc.t:.4g} s: {exc}", file=sys.stderr)
        return EXIT_DIVERGED
    except StaleGeneratedError as exc:
        print(f"slipwmr: {exc}", file=sys.stderr)
        return EXIT_STALE
    except SlipwmrError as exc:
        print(f"slipwmr: {exc}", file=sys.stderr)
        return EXIT_OTHER


if __name__ == "__main__":
    sys.exit(main())
