"""Command line of the derive package.

Usage::

    python -m derive            # regenerate generated/ (make derive)
    python -m derive --check    # regenerate into a temp folder and compare (make check-generated)
    python -m derive check      # only the paper check (make check)

``--out DIR`` writes (or, with ``--check``, compares against) ``DIR`` instead of the
repository's ``generated/``.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys
import tempfile
import time
import warnings
from collections.abc import Sequence
from pathlib import Path

GENERATED = Path(__file__).resolve().parent.parent / "generated"
FIX = "run `make derive` (python -m derive) and commit generated/"


def _collect() -> tuple[list, list[str]]:  # type: ignore[type-arg]
    from derive import registry

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        specs, missing = registry.collect()
    for w in caught:
        print(f"WARNING: {w.message}", file=sys.stderr)
    return specs, missing


def _generate(out: Path) -> None:
    from derive import emit, registry

    t0 = time.perf_counter()
    specs, missing = _collect()
    t1 = time.perf_counter()
    print(f"derive: {len(specs)} functions from the registry in {t1 - t0:.1f} s")
    timings: dict[str, float] = {}
    manifest = emit.emit(specs, out, missing_modules=missing, timings=timings,
                         composed=registry.all_composed())
    t2 = time.perf_counter()
    if manifest["paper_check"] is None:
        print("WARNING: derive.check.run does not exist: the paper check was NOT run",
              file=sys.stderr)
    for name, entry in sorted(manifest["functions"].items()):
        print(f"derive:   {name:<32} {entry['n_instructions']:>6} instructions "
              f"{entry['n_nodes']:>6} nodes")
    phases = ", ".join(f"{k} {v:.1f} s" for k, v in timings.items())
    print(f"derive: emitted in {t2 - t1:.1f} s ({phases})")


def sync_dir(src: Path, dst: Path) -> None:
    """Make ``dst`` hold exactly the files of ``src`` (stale files are removed)."""
    dst.mkdir(parents=True, exist_ok=True)
    new = {p.relative_to(src) for p in src.rglob("*") if p.is_file()}
    for p in sorted(dst.rglob("*"), reverse=True):
        rel = p.relative_to(dst)
        if p.is_file() and rel not in new:
            print(f"derive: removing stale {rel.as_posix()}")
            p.unlink()
        elif p.is_dir() and not any(p.iterdir()):
            p.rmdir()
    for rel in sorted(new):
        target = dst / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        data = (src / rel).read_bytes()
        if not target.exists() or target.read_bytes() != data:
            target.write_bytes(data)


def cmd_derive(out: Path) -> int:
    """Regenerate ``out`` fully."""
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="slipwmr-generated-") as tmp:
        _generate(Path(tmp))
        sync_dir(Path(tmp), out)
    print(f"derive: wrote {out} in {time.perf_counter() - t0:.1f} s")
    return 0


def cmd_check_generated(committed: Path) -> int:
    """Regenerate into a temp folder and compare with ``committed``."""
    from derive import emit

    t0 = time.perf_counter()
    if not (committed / emit.MANIFEST).exists():
        print(f"check-generated: {committed / emit.MANIFEST} is missing; {FIX}", file=sys.stderr)
        return 1
    with tempfile.TemporaryDirectory(prefix="slipwmr-generated-") as tmp:
        _generate(Path(tmp))
        t1 = time.perf_counter()
        findings = emit.compare_dirs(committed, Path(tmp))
        print(f"check-generated: compared in {time.perf_counter() - t1:.1f} s")
    total = time.perf_counter() - t0
    if not findings:
        print(f"check-generated: {committed} is fresh ({total:.1f} s)")
        return 0
    kinds = sorted({f.kind for f in findings})
    for f in findings:
        print(f"check-generated: {f}", file=sys.stderr)
    if "math changed" in kinds:
        verdict = "the math changed"
    elif "edited" in kinds:
        verdict = "committed files disagree with their own manifest (edited by hand?)"
    elif "tool only" in kinds:
        verdict = ("only the tool changed (.casadi bytes differ, values agree at seeded "
                   "points)")
    else:
        verdict = "files differ (" + ", ".join(kinds) + ")"
    print(f"check-generated: {committed} is STALE: {verdict}; {FIX} ({total:.1f} s)",
          file=sys.stderr)
    return 1


def cmd_paper_check() -> int:
    """Run only the paper check (``derive.check.main()``)."""
    if importlib.util.find_spec("derive.check") is None:
        print("check: derive.check does not exist yet", file=sys.stderr)
        return 2
    mod = importlib.import_module("derive.check")
    main = getattr(mod, "main", None)
    if main is None:
        print("check: derive.check has no main()", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    rc = main()
    print(f"check: paper check in {time.perf_counter() - t0:.1f} s")
    return int(rc or 0)


def main(argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` and run the command; return the exit code."""
    ap = argparse.ArgumentParser(prog="python -m derive", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("command", nargs="?", choices=["check"],
                    help="'check': run only the paper check")
    ap.add_argument("--check", action="store_true", dest="check_generated",
                    help="regenerate into a temp folder and compare with generated/")
    ap.add_argument("--out", type=Path, default=GENERATED,
                    help="folder to write or check (default: the repository's generated/)")
    args = ap.parse_args(argv)
    if args.command == "check":
        return cmd_paper_check()
    if args.check_generated:
        return cmd_check_generated(args.out)
    return cmd_derive(args.out)


if __name__ == "__main__":
    sys.exit(main())
