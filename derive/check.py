"""The paper check: every typeset form of :mod:`derive.paper` against the derivation.

For each :class:`derive.paper.Typeset` the check

1. applies the entry's substitutions and positivity assumptions to both sides,
2. tries to prove ``printed - derived == 0`` with the entry's simplifier (the
   cheapest that should work), escalating only if it fails (the method used is
   recorded),
3. evaluates both sides at seeded random points of the physical domain,
4. checks both sides dimensionally (:mod:`derive.units`),
5. compares the outcome with the entry's expected verdict and, for errata, the
   recorded difference.

``run(out_dir)`` writes ``paper_check.json`` and ``PAPER_CHECK.md``; ``main()`` is
``python -m derive check``.
"""

from __future__ import annotations

import json
import math
import random
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import sympy as sp

from derive import paper, units
from derive import symbols as S

SEED = 20261213
N_POINTS = 12

#: physical sampling ranges by symbol name (Sec. 4.1 values lie inside)
DOMAIN: dict[str, tuple[float, float]] = {
    "m": (5.0, 40.0), "I": (0.1, 2.0), "I_w": (1e-3, 1e-2), "b": (0.1, 0.5),
    "d": (0.01, 0.2), "r": (0.05, 0.2), "alpha": (5.0, 50.0), "beta": (-50.0, -5.0),
    "eps_v": (1e-3, 1e-1), "phi": (-3.0, 3.0), "x0": (-2.0, 2.0), "y0": (-2.0, 2.0),
    "v1": (0.2, 3.0), "v2": (0.2, 3.0), "eta_dot": (-0.5, 0.5), "phi_dot": (-2.0, 2.0),
    "th1_dot": (2.0, 30.0), "th2_dot": (2.0, 30.0), "tau1": (-3.0, 3.0), "tau2": (-3.0, 3.0),
    "K1": (20.0, 200.0), "K2": (1.2, 1.8), "K3": (5.0, 15.0), "K4": (-1.0, 0.5),
    "K1x": (20.0, 200.0), "K2x": (1.2, 1.8), "K3x": (5.0, 15.0), "K4x": (-1.0, 0.5),
    "K1y": (20.0, 200.0), "K2y": (1.2, 1.8), "K3y": (5.0, 15.0), "K4y": (-1.0, 0.5),
    "k1": (0.01, 1.0), "l1": (0.2, 2.0), "l2": (0.5, 3.0), "K": (0.2, 2.0), "L": (0.2, 2.0),
    "z3": (0.2, 1.5), "y1": (0.2, 1.5), "lam": (0.1, 2.0), "N_obs": (10.0, 100.0),
}

_SIMPLIFIERS = ["none", "expand", "cancel", "together", "trigsimp", "simplify"]


def _apply(name: str, e: sp.Expr) -> sp.Expr:
    if name == "none":
        return e
    if name == "expand":
        return sp.expand(e)
    if name == "cancel":
        return sp.cancel(sp.expand(e))
    if name == "together":
        return sp.together(sp.expand(e))
    if name == "trigsimp":
        return sp.trigsimp(sp.expand(e))
    return sp.simplify(e)


@dataclass
class Result:
    """One line of ``paper_check.json``."""

    eq: str
    quantity: str
    section: str
    verdict: str
    expected: str
    proof: str
    difference: str
    correct_form: str
    consequence: str
    dimension: str
    numeric_max_abs_diff: float
    numeric_points: int
    note: str
    ok: bool
    equations: tuple[str, ...] = ()


def _as_matrix(e: Any) -> sp.Matrix:
    if isinstance(e, sp.MatrixBase):
        return sp.Matrix(e)
    return sp.Matrix([sp.sympify(e)])


def _prepare(entry: paper.Typeset, e: Any) -> sp.Matrix:
    mat = _as_matrix(e)
    if entry.subs is not None:
        mat = mat.subs(entry.subs())
    if entry.positive:
        reps = {sp.Symbol(n, real=True): sp.Symbol(n, positive=True) for n in entry.positive}
        mat = mat.xreplace(reps)
    return mat


def _unpositive(mat: sp.Matrix) -> sp.Matrix:
    """Map positive-assumption copies back to table symbols (for units and printing)."""
    table = S.all_symbols()
    reps = {s_: table[s_.name].symbol for s_ in mat.free_symbols
            if s_.name in table and s_ != table[s_.name].symbol}
    return mat.xreplace(reps)


def prove_zero(diff: sp.Matrix, first: str, escalate: bool = True
               ) -> tuple[bool, str, sp.Matrix]:
    """Try simplifiers from ``first`` upward; return (proved, method, simplified diff).

    Args:
        diff: the matrix to prove zero.
        first: the cheapest simplifier expected to work.
        escalate: try the stronger ones if ``first`` fails (only worth it when the
            numbers say the difference is zero: ``simplify`` on a nonzero
            difference of nested Magic Formula terms can take minutes).
    """
    start = _SIMPLIFIERS.index(first)
    simplified = diff
    for name in _SIMPLIFIERS[start:] if escalate else [first]:
        simplified = diff.applyfunc(lambda x, n=name: _apply(n, x))
        if all(x == 0 for x in simplified):
            return True, name, simplified
    return False, "", simplified


def numeric_diff(a: sp.Matrix, b: sp.Matrix, entry: paper.Typeset, seed: int = SEED
                 ) -> tuple[float, int]:
    """Max |a - b| (relative to the scale of a) over seeded random points; (value, n points)."""
    syms = sorted((a.free_symbols | b.free_symbols), key=lambda x: x.name)
    rng = random.Random(seed)
    worst, used = 0.0, 0
    fa = sp.lambdify(syms, a, modules="mpmath")
    fb = sp.lambdify(syms, b, modules="mpmath")
    for _ in range(N_POINTS * 3):
        vals = []
        for s_ in syms:
            lo, hi = entry.domain.get(s_.name, DOMAIN.get(s_.name, (-1.0, 1.0)))
            if s_.is_positive and lo <= 0:
                lo, hi = 0.1, 2.0
            vals.append(rng.uniform(lo, hi))
        try:
            va = sp.Matrix(fa(*vals)).evalf()
            vb = sp.Matrix(fb(*vals)).evalf()
            scale = max(1.0, max(abs(complex(x)) for x in va))
            err = max(abs(complex(x) - complex(y)) for x, y in zip(va, vb, strict=False)) / scale
        except (ZeroDivisionError, TypeError, ValueError):
            continue
        if not math.isfinite(err):
            continue
        worst, used = max(worst, err), used + 1
        if used >= N_POINTS:
            break
    return worst, used


def _dimension(entry: paper.Typeset, printed: sp.Matrix, derived: sp.Matrix) -> str:
    extra = {sp.Symbol(k, real=True): u for k, u in entry.extra_units.items()}
    extra.update({sp.Symbol(k, positive=True): u for k, u in entry.extra_units.items()})
    msgs = []
    for label, mat in (("printed", printed), ("derived", derived)):
        try:
            dims = units.check_matrix(_unpositive(mat), extra=extra)
        except units.DimensionError as exc:
            msgs.append(f"{label}: {exc}")
            continue
        del dims
    try:
        dp = units.check_matrix(_unpositive(printed), extra=extra)
        dd = units.check_matrix(_unpositive(derived), extra=extra)
        for i, (x, y) in enumerate(zip(dp, dd, strict=False)):
            if x != units.ONE or y != units.ONE:
                if x != y and printed[i] != 0 and derived[i] != 0:
                    msgs.append(f"entry {i}: printed [{units.show(x)}] vs derived "
                                f"[{units.show(y)}]")
    except units.DimensionError:
        pass
    return "consistent" if not msgs else "; ".join(msgs)


def check_entry(entry: paper.Typeset) -> Result:
    """Check one typeset item; see the module docstring."""
    printed = _prepare(entry, entry.printed())
    derived = _prepare(entry, entry.derived())
    if printed.shape != derived.shape:
        raise ValueError(f"Eq. {entry.eq} {entry.quantity}: printed shape {printed.shape} vs "
                         f"derived {derived.shape}")
    diff = printed - derived
    num, npts = numeric_diff(printed, derived, entry)
    proved, method, simplified = prove_zero(diff, entry.simplifier, escalate=num < 1e-9)
    dimension = _dimension(entry, printed, derived)
    if proved:
        verdict = "holds"
        difference = ""
    else:
        verdict = "inconsistent" if entry.expected == "inconsistent" else "differs"
        difference = str(_unpositive(simplified) if simplified.shape != (1, 1)
                         else _unpositive(simplified)[0])
    if proved and num > 1e-9:
        raise AssertionError(f"Eq. {entry.eq} {entry.quantity}: proved zero but numeric "
                             f"difference {num}")
    ok = verdict == entry.expected
    correct = consequence = ""
    if entry.erratum is not None:
        correct, consequence = entry.erratum.correct_form, entry.erratum.consequence
        if not proved:
            recorded = _prepare(entry, entry.erratum.difference())
            exact, _, rest = prove_zero(diff - recorded, entry.simplifier)
            if not exact:
                ok = False
                difference += f"  [DOES NOT MATCH the recorded erratum; residue {list(rest)}]"
    elif not proved:
        ok = False
    if not proved and num < 1e-12 and npts > 0:
        # differs symbolically by our simplifiers but equal numerically: not a valid verdict
        ok = False
        difference += "  [numerically zero: simplifier too weak]"
    return Result(paper.eq_label(entry.eq), entry.quantity, entry.section, verdict,
                  entry.expected, method if proved else "none (difference is nonzero)",
                  difference, correct, consequence, dimension, float(num), npts, entry.note, ok,
                  paper.expand_eq(entry.eq))


def run(out_dir: Path | str, entries: list[paper.Typeset] | None = None) -> list[Result]:
    """Run the paper check; write ``paper_check.json`` and ``PAPER_CHECK.md`` into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    results = [check_entry(e) for e in (entries if entries is not None else paper.entries())]
    data = [{k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(r).items()}
            for r in results]
    (out / "paper_check.json").write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
    (out / "PAPER_CHECK.md").write_text(render_markdown(results))
    return results


def render_markdown(results: list[Result]) -> str:
    """The readable report: a verdict table, the errata, the implicit assumptions."""
    lines = ["# Paper check", "",
             "Generated by `python -m derive check` from `derive/paper.py` (the paper's typeset "
             "forms) and the derivation in `derive/`. Do not edit.", "",
             f"{sum(r.verdict == 'holds' for r in results)} hold, "
             f"{sum(r.verdict == 'differs' for r in results)} differ, "
             f"{sum(r.verdict == 'inconsistent' for r in results)} inconsistent, "
             f"of {len(results)} checked items.", "",
             "| Eq. | quantity | verdict | proof | dimensions | numeric max diff |",
             "| --- | --- | --- | --- | --- | --- |"]
    for r in results:
        lines.append(f"| {r.eq} | {r.quantity} | **{r.verdict}** | {r.proof} | {r.dimension} | "
                     f"{r.numeric_max_abs_diff:.2e} ({r.numeric_points} pts) |")
    lines += ["", "## Errata and inconsistencies", ""]
    for r in results:
        if r.verdict != "holds":
            lines += [f"### Eq. {r.eq}: {r.quantity} ({r.verdict})", "",
                      f"- printed − derived: `{r.difference}`",
                      f"- correct form: {r.correct_form}",
                      f"- consequence: {r.consequence}", ""]
    lines += ["## Implicit assumptions", ""]
    for a in paper.ASSUMPTIONS:
        lines += [f"- **{a.topic}.** {a.statement} *Evidence:* {a.evidence}"]
    notes = [r for r in results if r.note]
    if notes:
        lines += ["", "## Notes", ""]
        lines += [f"- Eq. {r.eq} ({r.quantity}): {r.note}" for r in notes]
    return "\n".join(lines) + "\n"


def main(out_dir: str | None = None) -> int:
    """``python -m derive check``: run, print a summary, non-zero if a verdict is unexpected."""
    t0 = time.perf_counter()
    target = Path(out_dir) if out_dir else Path(__file__).resolve().parents[1] / "generated"
    results = run(target)
    bad = [r for r in results if not r.ok]
    for r in results:
        flag = "" if r.ok else "   <-- UNEXPECTED"
        print(f"Eq. {r.eq:9s} {r.verdict:12s} {r.quantity}{flag}")
    print(f"paper check: {len(results)} items, {len(bad)} unexpected, "
          f"{time.perf_counter() - t0:.1f} s -> {target}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
