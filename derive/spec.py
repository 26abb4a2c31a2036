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
    """

    name: str
    entries: tuple[sp.Expr, ...]
    labels: tuple[str, ...]
    units: tuple[str, ...]

    def __post_init__(self) -> None:
        n = len(self.entries)
        if len(self.labels) != n or len(self.units) != n:
            raise ValueError(f"port {self.name}: {n} entries, {len(self.labels)} labels, "
                             f"{len(self.units)} units")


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


def port(name: str, entries: list[sp.Expr] | sp.MatrixBase,
         labels: list[str] | None = None, units: list[str] | None = None) -> Port:
    """Build a :class:`Port`; input labels/units default from the symbol table.

    Args:
        name: port name.
        entries: symbols (inputs) or expressions (outputs).
        labels: names per entry; for symbols, defaults to the symbol names.
        units: unit per entry; for table symbols, defaults to the table's units.
    """
    from derive import symbols as S

    ents = tuple(sp.sympify(e) for e in (list(entries) if not isinstance(entries, list)
                                         else entries))
    if labels is None:
        labels = [str(e) for e in ents]
    if units is None:
        units = [S.unit_of(e) for e in ents]  # type: ignore[arg-type]
    return Port(name, ents, tuple(labels), tuple(units))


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
