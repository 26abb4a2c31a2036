"""The ``slipwmr`` command line.

Subcommands: ``functions`` and ``describe`` (the emitted functions), ``paper-check``
(the verdicts recorded in ``generated/paper_check.json``), and the closed loops
``regulate``, ``turn`` and ``reproduce``, each contributed by its module through
``add_parser(subparsers)`` and ``run(args) -> int``.

Exit codes (:data:`EXIT_CODES`, also in ``slipwmr --help``): 0 success; 2 invalid
input (bad parameter or file, singular start, unusable ``--out``, unknown function);
3 a diverging run (its rows and metrics up to the divergence are still written);
4 stale or missing ``generated/``; 1 anything else; 130 interrupted (Ctrl-C, SIGTERM),
with the previous output left as it was and nothing partial written.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from types import FrameType

from slipwmr.errors import (
    DivergenceError,
    InvalidParameterError,
    SingularStateError,
    SlipwmrError,
    StaleGeneratedError,
    UnknownFunctionError,
)

#: modules that contribute a subcommand through add_parser/run
COMMAND_MODULES = ("slipwmr.regulation", "slipwmr.turning", "slipwmr.reproduce", "slipwmr.animate",
                   "slipwmr.sweep.cli", "slipwmr.optimal", "slipwmr.compare", "slipwmr.nmpc")

EXIT_INVALID, EXIT_DIVERGED, EXIT_STALE, EXIT_OTHER, EXIT_INTERRUPTED = 2, 3, 4, 1, 130
EXIT_CODES: dict[int, str] = {
    0: "success",
    EXIT_INVALID: "invalid input: a bad option, parameter or parameter file, a singular "
                  "start, an unusable --out, an unknown function (nothing is written)",
    EXIT_DIVERGED: "the run diverged (its rows and metrics up to the divergence are written)",
    EXIT_STALE: "generated/ is stale or missing (run `make derive`)",
    EXIT_OTHER: "any other error",
    EXIT_INTERRUPTED: "interrupted (Ctrl-C or SIGTERM); the previous output is left intact",
}


def _functions(args: argparse.Namespace) -> int:
    from slipwmr.generated import describe, functions

    for name in functions():
        print(f"{name:36s} {describe(name).docline}")
    return 0


def _describe(args: argparse.Namespace) -> int:
    from slipwmr.generated import describe

    if args.eq is not None:
        from slipwmr.equations import find_equation

        print(find_equation(args.eq))
        return 0
    if args.name is None:
        raise InvalidParameterError("describe needs a function NAME or --eq N "
                                    "(see `slipwmr functions`)")
    info = describe(args.name)
    print(f"{info.name}: {info.docline}")
    print(f"  equations: {', '.join(info.equations)} (slipwmr describe --eq N traces one)")
    print(f"  derived by: {info.derive_fn}")
    if info.notes:
        print(f"  notes: {info.notes}")
    for kind, ports in (("input", info.inputs), ("output", info.outputs)):
        for p in ports:
            print(f"  {kind} {p.name} ({p.shape[0]} entries):")
            for i, (lab, u, doc) in enumerate(zip(p.labels, p.units, p.docs, strict=True)):
                print(f"    [{i}] {lab} [{u}]: {doc}")
    return 0


def _paper_check(args: argparse.Namespace) -> int:
    from slipwmr.generated import paper_check

    items = paper_check()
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
    epilog = "exit codes:\n" + "\n".join(f"  {c:3d}  {t}" for c, t in EXIT_CODES.items())
    parser = argparse.ArgumentParser(prog="slipwmr", description=__doc__.splitlines()[0],
                                     epilog=epilog,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("functions", help="list the emitted CasADi functions")
    p.set_defaults(func=_functions)
    p = sub.add_parser("describe", help="ports, units and meanings of one function, or "
                       "--eq N: where paper equation N is derived, checked, emitted, used, tested")
    p.add_argument("name", nargs="?", help="an emitted function (see `slipwmr functions`)")
    p.add_argument("--eq", metavar="N", help="trace paper equation N (e.g. 47, 1b, App.Minv)")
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


_SIGNALLED: list[int] = []


@contextmanager
def _interrupts(ignore_after: bool = False) -> Iterator[None]:
    """SIGINT and SIGTERM raise ``KeyboardInterrupt`` and are remembered.

    With ``ignore_after`` (the console script) they are ignored from the end of the
    block on instead of restored: a signal on the way out must not print a traceback or
    kill the process after its outputs are complete.

    Remembered because a ``KeyboardInterrupt`` raised inside a CasADi (SWIG) call can
    surface as another exception (``SystemError``, or ``NotImplementedError`` from the
    overload dispatch) that no longer names it; outputs are cleaned up as on Ctrl-C.
    """
    def handler(signum: int, frame: FrameType | None) -> None:
        _SIGNALLED.append(signum)
        raise KeyboardInterrupt

    _SIGNALLED.clear()
    try:
        old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)
               if signal.getsignal(s) is not signal.SIG_IGN}  # nohup'd / background: keep
    except ValueError:  # not the main thread: leave signals alone
        yield
        return
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, signal.SIG_IGN if ignore_after else h)


INTERRUPTED = ("slipwmr: interrupted; nothing partial was written (an earlier result is left "
               "as it was)")


def _caused_by_interrupt(exc: BaseException) -> bool:
    """Whether ``exc`` (e.g. SWIG's ``SystemError``) wraps a ``KeyboardInterrupt``."""
    seen: set[int] = set()
    cur: BaseException | None = exc
    while cur is not None and id(cur) not in seen:
        if isinstance(cur, KeyboardInterrupt):
            return True
        seen.add(id(cur))
        cur = cur.__cause__ or cur.__context__
    return False


def _fmt(value: object) -> str:
    from slipwmr.params import fmt  # lazily: keep the unguarded start-up short (numpy)

    return fmt(value)


def _unknown_function(exc: StaleGeneratedError) -> bool:
    return isinstance(exc, UnknownFunctionError) or exc.cause == "unknown function"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``slipwmr`` console script; returns the exit code (:data:`EXIT_CODES`).

    Every error ends in one line on stderr (set ``SLIPWMR_DEBUG=1`` for the traceback of
    an unexpected one).
    """
    return _run(argv)


def _run(argv: Sequence[str] | None) -> int:
    try:
        with _interrupts(ignore_after=argv is None):
            args = build_parser().parse_args(argv)
            return int(args.func(args))
    except KeyboardInterrupt:
        print(INTERRUPTED, file=sys.stderr)
        return EXIT_INTERRUPTED
    except (InvalidParameterError, SingularStateError) as exc:
        print(f"slipwmr: invalid input: {exc}", file=sys.stderr)
        return EXIT_INVALID
    except DivergenceError as exc:
        print(f"slipwmr: the run diverged at t = {_fmt(exc.t)} s: {exc}", file=sys.stderr)
        return EXIT_DIVERGED
    except StaleGeneratedError as exc:
        if _unknown_function(exc):
            print(f"slipwmr: invalid input: {exc}", file=sys.stderr)
            return EXIT_INVALID
        print(f"slipwmr: {exc}", file=sys.stderr)
        return EXIT_STALE
    except SlipwmrError as exc:
        print(f"slipwmr: {exc}", file=sys.stderr)
        return EXIT_OTHER
    except MemoryError:
        print("slipwmr: out of memory (shorten the horizon or record fewer rows)",
              file=sys.stderr)
        return EXIT_OTHER
    except Exception as exc:  # last resort: one line, never a traceback (unless asked)
        if _SIGNALLED or _caused_by_interrupt(exc):  # Ctrl-C inside CasADi arrives wrapped
            print(INTERRUPTED, file=sys.stderr)
            return EXIT_INTERRUPTED
        if os.environ.get("SLIPWMR_DEBUG"):
            raise
        print(f"slipwmr: unexpected error (a bug; please report it, SLIPWMR_DEBUG=1 shows "
              f"the traceback): {type(exc).__name__}: {_fmt(str(exc))}", file=sys.stderr)
        return EXIT_OTHER


def _exit_as_module(code: int) -> None:
    """End ``python -m slipwmr.cli`` with ``code``, also after an interrupt.

    Measured with SIGTERMs at random delays, as tests/test_fuzz_cli.py sends them: in 14 of
    300, ``python -m`` ended the process with SIGINT (return code -2) after ``main`` had
    returned 130; the same code run by ``python -c`` never did (0 of 150). That fits
    CPython's ``Py_RunMain`` (the ``-m`` path), which kills itself with SIGINT at the very
    end when its "unhandled KeyboardInterrupt" flag is set, while ``-c`` (and a console
    script, a file) leave through ``Py_Exit`` on ``SystemExit``; which call sets the flag
    after our handler caught the interrupt was not found. An interrupted run has already
    cleaned up its outputs, so it leaves through ``os._exit`` after flushing, with the code
    it reported (0 of 300 SIGTERMs ended otherwise).
    """
    if code == EXIT_INTERRUPTED:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    _exit_as_module(main())
