"""Dimensional analysis of SymPy expressions over the symbol table.

A dimension is a vector of exponents of (kg, m, s); ``rad`` is dimensionless
(angles are written in ``rad`` for the reader, and check as ``1``). :func:`dim` walks an
expression and raises :class:`DimensionError` where terms of a sum disagree or a
transcendental function gets a dimensioned argument. The paper check uses it to
give every derived and every typeset expression a dimensional verdict.
"""

from __future__ import annotations

from fractions import Fraction

import sympy as sp

from derive import symbols as S

Dim = tuple[Fraction, Fraction, Fraction]
ONE: Dim = (Fraction(0), Fraction(0), Fraction(0))
_BASE: dict[str, Dim] = {
    "1": ONE,
    "rad": ONE,  # angles carry the unit rad; it is dimensionless
    "kg": (Fraction(1), Fraction(0), Fraction(0)),
    "m": (Fraction(0), Fraction(1), Fraction(0)),
    "s": (Fraction(0), Fraction(0), Fraction(1)),
    "N": (Fraction(1), Fraction(1), Fraction(-2)),
}


class DimensionError(ValueError):
    """An expression is not dimensionally consistent."""


def _add(a: Dim, b: Dim, k: Fraction = Fraction(1)) -> Dim:
    return (a[0] + k * b[0], a[1] + k * b[1], a[2] + k * b[2])


def _scale(a: Dim, k: Fraction) -> Dim:
    return (a[0] * k, a[1] * k, a[2] * k)


def parse(unit: str) -> Dim:
    """Parse a unit string such as ``"kg*m^2/s"`` or ``"1/s^2"``.

    Args:
        unit: factors joined by ``*`` in the numerator and ``/`` before each
            denominator factor; ``^`` gives integer powers.

    Returns:
        The (kg, m, s) exponents.
    """
    num, *dens = unit.replace(" ", "").split("/")
    out = ONE
    for sign, part in [(1, num)] + [(-1, dd) for dd in dens]:
        for factor in part.split("*"):
            base, _, power = factor.partition("^")
            if base not in _BASE:
                raise DimensionError(f"unknown unit {base!r} in {unit!r}")
            out = _add(out, _BASE[base], Fraction(sign * int(power or 1)))
    return out


def show(d: Dim) -> str:
    """Format a dimension as ``kg^a m^b s^c`` (``1`` when dimensionless)."""
    parts = [f"{n}^{p}" if p != 1 else n
             for n, p in zip(("kg", "m", "s"), d, strict=True) if p != 0]
    return " ".join(parts) or "1"


_DIMENSIONLESS_ARG = (sp.sin, sp.cos, sp.tan, sp.atan, sp.exp, sp.log, sp.tanh, sp.asin,
                      sp.acos)


def dim(expr: sp.Basic, extra: dict[sp.Symbol, str] | None = None) -> Dim:
    """Return the dimension of ``expr``.

    Args:
        expr: a SymPy expression over table symbols (and ``extra``).
        extra: units of symbols that are not in the table.

    Raises:
        DimensionError: inconsistent sums, dimensioned arguments to
            transcendental functions, or unknown symbols.
    """
    extra = extra or {}

    def rec(e: sp.Basic) -> Dim:
        if isinstance(e, sp.Symbol):
            if e in extra:
                return parse(extra[e])
            try:
                return parse(S.unit_of(e))
            except KeyError as exc:
                raise DimensionError(f"symbol {e} has no unit") from exc
        if e.is_Number or e in (sp.pi, sp.E):
            return ONE
        if isinstance(e, sp.Add):
            dims = [rec(a) for a in e.args]
            if any(x != dims[0] for x in dims):
                terms = ", ".join(f"{a}: [{show(x)}]" for a, x in zip(e.args, dims, strict=False))
                raise DimensionError(f"sum of unlike terms: {terms}")
            return dims[0]
        if isinstance(e, sp.Mul):
            out = ONE
            for a in e.args:
                out = _add(out, rec(a))
            return out
        if isinstance(e, sp.Pow):
            base = rec(e.base)
            if e.exp.is_Rational:
                return _scale(base, Fraction(int(e.exp.p), int(e.exp.q)))
            if base == ONE and rec(e.exp) == ONE:
                return ONE
            raise DimensionError(f"non-rational power of a dimensioned base: {e}")
        if isinstance(e, _DIMENSIONLESS_ARG):
            if rec(e.args[0]) != ONE:
                raise DimensionError(f"{e.func.__name__} of a dimensioned argument: {e}")
            return ONE
        if isinstance(e, (sp.sign, sp.Heaviside)):
            rec(e.args[0])
            return ONE
        if isinstance(e, sp.Abs):
            return rec(e.args[0])
        if isinstance(e, sp.atan2):
            a, c = rec(e.args[0]), rec(e.args[1])
            if a != c:
                raise DimensionError(f"atan2 of unlike arguments: {e}")
            return ONE
        if isinstance(e, (sp.Max, sp.Min)):
            dims = [rec(a) for a in e.args]
            if any(x != dims[0] for x in dims):
                raise DimensionError(f"{e.func.__name__} of unlike arguments: {e}")
            return dims[0]
        if isinstance(e, sp.Piecewise):
            dims = [rec(ex) for ex, _ in e.args if not (ex.is_Number and ex == 0)]
            if any(x != dims[0] for x in dims):
                raise DimensionError(f"Piecewise of unlike branches: {e}")
            return dims[0] if dims else ONE
        raise DimensionError(f"no dimensional rule for {type(e).__name__}: {e}")

    return rec(sp.sympify(expr))


def check_matrix(mat: sp.MatrixBase, units: list[str] | None = None,
                 extra: dict[sp.Symbol, str] | None = None) -> list[Dim]:
    """Check every entry of ``mat`` and, if ``units`` given, that entry ``i`` has ``units[i]``.

    Zero entries carry no dimension and are skipped.

    Returns:
        The dimension of each (flattened) entry; ``ONE`` for zero entries.
    """
    out = []
    for i, entry in enumerate(mat):
        if entry == 0:
            out.append(ONE)
            continue
        dd = dim(entry, extra)
        if units is not None and dd != parse(units[i]):
            raise DimensionError(f"entry {i} has [{show(dd)}], expected [{units[i]}]: {entry}")
        out.append(dd)
    return out
