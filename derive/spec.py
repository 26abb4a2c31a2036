"""Declarative description of one emitted function.

Derive modules return SymPy objects; each also exposes ``emit_specs()`` returning a
list of :class:`FunctionSpec`. :mod:`derive.registry` collects them and
:mod:`derive.emit` turns them into ``generated/<name>.casadi`` files. Nothing is
emitted at import time.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import sympy as sp


@dataclass(frozen=True)
class Port:
    """A named input or output vector.

    Attributes:
        name: port name (``"x"``, ``"u"``, ``"p"``, ``"xdot"``).
        entries: for inputs, the symbols in order; for outputs, the expressions.
        labels: one name per entry (``"x0"``, ``"phi"``, ...), used in results and CSVs.
        units: one unit string per entry.
        docs: one meaning per entry (empty: none given; :func:`port` always fills it).
    """

    name: str
    entries: tuple[sp.Expr, ...]
    labels: tuple[str, ...]
    units: tuple[str, ...]
    docs: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        n = len(self.entries)
        if len(self.labels) != n or len(self.units) != n or len(self.docs) not in (0, n):
            raise ValueError(f"port {self.name}: {n} entries, {len(self.labels)} labels, "
                             f"{len(self.units)} units, {len(self.docs)} docs")


@dataclass(frozen=True)
class FunctionSpec:
    """One function to emit as ``generated/<name>.casadi``.

    Attributes:
        name: ``<group>_<quantity>``; the CasADi Function name and the file stem.
        inputs: input ports (symbol vectors).
        outputs: output ports (expression vectors).
        equations: paper equation labels it implements (``("13", "14")``).
        derive_fn: the derive function whose result this is; its qualified name and
            the first line of its docstring go into the manifest.
        notes: free text for the manifest (e.g. which regularisation it uses).
        tags: free labels (recorded in the manifest).
        domain: sampling box for the numeric tests, ``((symbol name, low, high), ...)``;
            symbols not listed are drawn from [-1, 1], or [0.1, 2] when declared
            positive. Use it to keep draws off (or deliberately near) singular sets,
            e.g. ``(("z3", 1e-3, 1.0),)``. Recorded in the manifest.
    """

    name: str
    inputs: tuple[Port, ...]
    outputs: tuple[Port, ...]
    equations: tuple[str, ...]
    derive_fn: Callable[..., object]
    notes: str = ""
    tags: tuple[str, ...] = field(default_factory=tuple)
    domain: tuple[tuple[str, float, float], ...] = ()


class MeaningError(ValueError):
    """An entry has no unit and meaning in ``derive/symbols.py``, or a unit that disagrees."""


def meaning(port_name: str, label: str, entry: sp.Basic, unit: str | None) -> tuple[str, str]:
    """Return ``(unit, meaning)`` of one port entry from ``derive/symbols.py``.

    Looked up, in order: ``LABELS["<port>.<label>"]``; ``LABELS[label]``; the table symbol
    called ``label``; the entry itself when it is a table symbol; ``<base>_dot`` as the
    rate of ``<base>`` (a table symbol or ``LABELS`` entry). A given ``unit`` must have the
    same dimension as the one found; the table's spelling wins (``rad`` rather than ``1``).

    Raises:
        MeaningError: nothing found, or the dimensions disagree.
    """
    from derive import symbols as S
    from derive import units as U

    table = S.all_symbols()
    found: tuple[str, str] | None = None
    if f"{port_name}.{label}" in S.LABELS:
        found = S.LABELS[f"{port_name}.{label}"]
    elif label in S.LABELS:
        found = S.LABELS[label]
    elif label in table:
        found = (table[label].unit, table[label].doc)
    elif isinstance(entry, sp.Symbol) and entry.name in table:
        found = (table[entry.name].unit, table[entry.name].doc)
    elif label.endswith("_dot"):
        base = label[: -len("_dot")]
        got = S.LABELS.get(base) or ((table[base].unit, table[base].doc) if base in table
                                     else None)
        if got is not None:
            bu = got[0]
            du = ("rad/s" if bu == "rad" else "N" if bu == "kg*m/s"
                  else bu[:-1] + "s^2" if bu.endswith("/s") else f"{bu}/s")
            found = (du, f"rate of: {got[1]}")
    if found is None or not found[1]:
        raise MeaningError(f"port {port_name}: entry {label!r} has no meaning in "
                           f"derive/symbols.py (add it to LABELS or give the symbol a doc)")
    if unit is not None and U.parse(unit) != U.parse(found[0]):
        raise MeaningError(f"port {port_name}: entry {label!r} declared [{unit}] but "
                           f"derive/symbols.py says [{found[0]}]")
    return found


def port(name: str, entries: list[sp.Expr] | sp.MatrixBase,
         labels: list[str] | None = None, units: list[str] | None = None) -> Port:
    """Build a :class:`Port`; units and meanings come from ``derive/symbols.py``.

    Args:
        name: port name.
        entries: symbols (inputs) or expressions (outputs).
        labels: names per entry; for symbols, defaults to the symbol names.
        units: unit per entry, checked against the symbol table (see :func:`meaning`);
            the table's spelling is recorded.

    Raises:
        MeaningError: an entry has no meaning, or its unit disagrees with the table.
    """
    ents = tuple(sp.sympify(e) for e in (list(entries) if not isinstance(entries, list)
                                         else entries))
    if labels is None:
        labels = [str(e) for e in ents]
    found = [meaning(name, lab, e, None if units is None else units[i])
             for i, (lab, e) in enumerate(zip(labels, ents, strict=True))]
    return Port(name, ents, tuple(labels), tuple(u for u, _ in found),
                tuple(d for _, d in found))


@dataclass(frozen=True)
class ComposedSpec:
    """One function built in CasADi from already-emitted functions (e.g. by ``ca.jacobian``).

    Hook for derivations whose last step is algorithmic differentiation or composition of
    emitted expressions (the EKF of :mod:`derive.estimation`): nothing is retyped, the
    builder only calls and differentiates the translated functions. Emitted after every
    :class:`FunctionSpec`, into ``generated/`` and the C bundle, by :func:`derive.emit.emit`.

    Attributes:
        name: ``<group>_<quantity>``.
        build: ``{name: casadi.Function of every FunctionSpec} -> casadi.Function``.
        inputs, outputs: ``(port name, labels, units)`` per port, in order.
        uses: names of the emitted functions it is built from (recorded in the manifest).
        equations, derive_fn, notes, tags: as in :class:`FunctionSpec`.
    """

    name: str
    build: Callable[[dict[str, object]], object]
    inputs: tuple[tuple[str, tuple[str, ...], tuple[str, ...]], ...]
    outputs: tuple[tuple[str, tuple[str, ...], tuple[str, ...]], ...]
    uses: tuple[str, ...]
    equations: tuple[str, ...]
    derive_fn: Callable[..., object]
    notes: str = ""
    tags: tuple[str, ...] = field(default_factory=tuple)
