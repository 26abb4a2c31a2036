"""The closed-loop description: functions by role, sizes, labels, parameters.

:class:`ClosedLoop` checks a plant, a held controller, optional controller dynamics
and signals against each other (input roles by name, sizes, labels and units) and
builds the canonical SX functions every backend starts from
(:meth:`ClosedLoop.canonical`). Graph building lives in :mod:`.kernels`, compilation
in :mod:`.compile`, running in :mod:`.run` and :mod:`.batch`.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, Literal

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from slipwmr.errors import InvalidParameterError
from slipwmr.results import GROUPS

if TYPE_CHECKING:
    from slipwmr.engine.compile import BuildInfo
    from slipwmr.engine.kernels import Built, Kernels

Backend = Literal["auto", "compiled", "vm"]

ROLES: tuple[str, ...] = ("x", "xc", "xd", "u", "w", "t")
"""Input names with a fixed role; every other input name is a parameter input.

``x`` plant state, ``xc`` continuous controller state, ``xd`` discrete controller
state, ``u`` held input, ``w`` per-sample exogenous input, ``t`` time."""

XD_NEXT = "xd_next"
"""Name of the controller output that updates the discrete controller state."""

NUMPY_CONTROLLER_HINT = (
    "controller must be a casadi.Function; for a numpy controller use "
    "slipwmr.stepper.Stepper (examples/numpy_controller.py)"
)

_DISCONTINUOUS_OPS: dict[int, str] = {
    ca.OP_SIGN: "sign",
    ca.OP_IF_ELSE_ZERO: "if_else",
    ca.OP_LT: "<",
    ca.OP_LE: "<=",
    ca.OP_EQ: "==",
    ca.OP_NE: "!=",
    ca.OP_NOT: "not",
    ca.OP_AND: "and",
    ca.OP_OR: "or",
    ca.OP_FLOOR: "floor",
    ca.OP_CEIL: "ceil",
    ca.OP_FMOD: "fmod",
    ca.OP_REMAINDER: "remainder",
    ca.OP_COPYSIGN: "copysign",
}

#: CasADi Function classes that cannot be turned into C (they call back into Python).
_NOT_CODEGEN = frozenset({"CallbackInternal"})


def _sx_call(f: ca.Function, args: Mapping[str, ca.SX]) -> list[ca.SX]:
    """Call ``f`` symbolically with SX arguments given by input name; outputs in order."""
    g = f if f.is_a("SXFunction") else f.expand()
    res = g.call({k: v for k, v in args.items() if k in g.name_in()})
    return [ca.vec(res[name]) for name in g.name_out()]


def _part(v: Any, start: int, stop: int) -> Any:
    """``v[start:stop]`` as a column, also when empty (CasADi gives 1x0 otherwise)."""
    if stop <= start:
        return type(v)(0, 1)
    return v[start:stop]


def _default_labels(prefix: str, n: int) -> tuple[str, ...]:
    return tuple(f"{prefix}[{i}]" for i in range(n))


def _check_function(role: str, f: Any) -> ca.Function:
    """``f`` as a casadi.Function, or a clear error for a Python callable."""
    if isinstance(f, ca.Function):
        return f
    what = type(f).__name__
    if role == "controller" and callable(f):
        raise InvalidParameterError(f"{NUMPY_CONTROLLER_HINT} (got a {what})")
    raise InvalidParameterError(
        f"{role} must be a casadi.Function (got a {what}); wrap numpy code with "
        "slipwmr.stepper.Stepper (examples/numpy_controller.py)"
    )


def not_codegen(f: ca.Function) -> list[str]:
    """Names of the functions inside ``f`` that cannot be code-generated (callbacks)."""
    found = [f] if f.class_name() in _NOT_CODEGEN else []
    found += [g for g in f.find_functions() if g.class_name() in _NOT_CODEGEN]
    return sorted({g.name() for g in found})


class ClosedLoop:
    """A sampled-data closed loop: plant, held controller, controller dynamics, signals.

    Args:
        plant: ``(x, u, <params>) -> xdot`` (may also read ``xd``, ``w``, ``t``).
        controller: ``(x, xc, xd, w, t, <params>) -> u [, xd_next]``; evaluated at the
            sample instants and held. A second output named ``xd_next`` updates the
            discrete controller state ``xd``.
        controller_dynamics: ``(x, xc, u, <params>) -> xc_dot``, integrated with the
            plant in the same RK4 sub-steps. Needed iff the controller has states.
        signals: ``(x, xc, u, <params>) -> sig...``; every output is recorded.
        labels: column names per group (``"x"``, ``"xc"``, ``"xd"``, ``"u"``,
            ``"sig"``) and entry names per parameter input (key = its input name);
            defaults ``x[0]``, ... and, for signals, the output names.
        units: units, same keys; default ``""``.
        docs: meanings, same keys (e.g. from the manifest); default none.
        name: a name for the loop (used in results and cache file names).

    Raises:
        InvalidParameterError: a function is not a casadi.Function, inconsistent
            sizes, missing inputs or bad labels.
    """

    def __init__(
        self,
        plant: ca.Function,
        controller: ca.Function,
        controller_dynamics: ca.Function | None = None,
        signals: ca.Function | None = None,
        *,
        labels: Mapping[str, Sequence[str]] | None = None,
        units: Mapping[str, Sequence[str]] | None = None,
        docs: Mapping[str, Sequence[str]] | None = None,
        name: str = "loop",
    ) -> None:
        self.plant = _check_function("plant", plant)
        self.controller = _check_function("controller", controller)
        self.controller_dynamics = (None if controller_dynamics is None else
                                    _check_function("controller_dynamics", controller_dynamics))
        self.signals = None if signals is None else _check_function("signals", signals)
        self.name = name
        funcs = self.functions
        if "u" in controller.name_in():
            raise InvalidParameterError(
                f"controller {controller.name()!r} has an input 'u': it computes u, the last "
                "held input is not available to it (keep such memory in xc or xd)"
            )
        for nm in ("x", "u"):
            if nm not in plant.name_in():
                raise InvalidParameterError(f"plant {plant.name()!r} has no input named {nm!r}")
        self.nx = plant.numel_in("x")
        self.nu = plant.numel_in("u")
        self.nxc = 0
        for f in funcs.values():
            if "xc" in f.name_in():
                self.nxc = f.numel_in("xc")
        if controller_dynamics is not None:
            self.nxc = controller_dynamics.numel_out(0)
        elif self.nxc:
            raise InvalidParameterError("controller has an input 'xc' but no controller_dynamics")
        has_xd_next = XD_NEXT in controller.name_out()
        self.nxd = controller.numel_out(XD_NEXT) if has_xd_next else 0
        self.nw = 0
        for f in funcs.values():
            if "xd" in f.name_in() and not has_xd_next:
                raise InvalidParameterError(
                    f"{f.name()!r} has an input 'xd' but the controller has no output "
                    f"{XD_NEXT!r}: the discrete state is updated by the controller"
                )
            if "w" in f.name_in():
                self.nw = f.numel_in("w")
            if "t" in f.name_in() and f.numel_in("t") != 1:
                raise InvalidParameterError(f"{f.name()!r}: input 't' must be a scalar")
        self.uses_t = any("t" in f.name_in() for f in funcs.values())
        for role, f in funcs.items():
            for nm, n in (("x", self.nx), ("u", self.nu), ("xc", self.nxc), ("xd", self.nxd),
                          ("w", self.nw)):
                if nm in f.name_in() and f.numel_in(nm) != n:
                    raise InvalidParameterError(
                        f"{role} {f.name()!r}: input {nm!r} has {f.numel_in(nm)} entries, "
                        f"expected {n}"
                    )
        if controller.numel_out(0) != self.nu:
            raise InvalidParameterError(
                f"controller output has {controller.numel_out(0)} entries, plant u has {self.nu}"
            )
        if plant.numel_out(0) != self.nx:
            raise InvalidParameterError("plant output size differs from its state size")
        # parameter inputs, in order of first appearance
        self.params: dict[str, tuple[int, int]] = {}
        for role, f in funcs.items():
            for i, nm in enumerate(f.name_in()):
                if nm in ROLES:
                    continue
                shape = (f.size1_in(i), f.size2_in(i))
                if nm in self.params and self.params[nm] != shape:
                    raise InvalidParameterError(
                        f"parameter input {nm!r} has shape {shape} in {role}, "
                        f"{self.params[nm]} elsewhere"
                    )
                self.params.setdefault(nm, shape)
        self.np = sum(a * b for a, b in self.params.values())

        sig_names: list[str] = []
        if signals is not None:
            for j, nm in enumerate(signals.name_out()):
                n = signals.numel_out(j)
                sig_names += [nm] if n == 1 else [f"{nm}[{i}]" for i in range(n)]
        sizes = {"x": self.nx, "xc": self.nxc, "xd": self.nxd, "u": self.nu,
                 "sig": len(sig_names)}
        defaults = {
            "x": _default_labels("x", self.nx),
            "xc": _default_labels("xc", self.nxc),
            "xd": _default_labels("xd", self.nxd),
            "u": _default_labels("u", self.nu),
            "sig": tuple(sig_names),
        }
        labels = dict(labels or {})
        units = dict(units or {})
        docs = dict(docs or {})
        self.labels: dict[str, tuple[str, ...]] = {}
        self.units: dict[str, tuple[str, ...]] = {}
        self.docs: dict[str, tuple[str, ...]] = {}
        for g in GROUPS:
            lab = tuple(labels.get(g, defaults[g]))
            uni = tuple(units.get(g, ("",) * sizes[g]))
            if len(lab) != sizes[g] or len(uni) != sizes[g]:
                raise InvalidParameterError(
                    f"group {g!r}: {sizes[g]} entries, {len(lab)} labels, {len(uni)} units"
                )
            self.labels[g] = lab
            self.units[g] = uni
        self.param_labels: dict[str, tuple[str, ...]] = {}
        self.param_units: dict[str, tuple[str, ...]] = {}
        for nm, (r, c) in self.params.items():
            lab = tuple(labels.get(nm, _default_labels(nm, r * c)))
            uni = tuple(units.get(nm, ("",) * (r * c)))
            if len(lab) != r * c or len(uni) != r * c:
                raise InvalidParameterError(f"parameter input {nm!r}: {r * c} entries, "
                                            f"{len(lab)} labels, {len(uni)} units")
            self.param_labels[nm], self.param_units[nm] = lab, uni
        unknown = set(labels) | set(units) | set(docs)
        unknown -= set(GROUPS) | set(self.params)
        if unknown:
            raise InvalidParameterError(f"labels/units/docs for unknown groups {sorted(unknown)}")
        for g, d in docs.items():
            n = sizes[g] if g in sizes else len(self.param_labels[g])
            if len(d) != n:
                raise InvalidParameterError(f"docs of {g!r}: {len(d)} entries, expected {n}")
            self.docs[g] = tuple(str(s) for s in d)
        all_names = ["t"] + [n for g in GROUPS for n in self.labels[g]]
        dup = {n for n in all_names if all_names.count(n) > 1}
        if dup:
            raise InvalidParameterError(f"duplicate column names {sorted(dup)}")
        self.nsig = sizes["sig"]
        self.nz = self.nx + self.nxc
        self.nrow = self.nz + self.nxd + self.nu + self.nsig
        self.callbacks = sorted({n for f in funcs.values() for n in not_codegen(f)})
        self._cache: dict[tuple[Any, ...], Built] = {}
        self._canon: tuple[ca.Function, ca.Function, ca.Function] | None = None

    @classmethod
    def from_generated(
        cls,
        plant: str | ca.Function,
        controller: str | ca.Function,
        controller_dynamics: str | ca.Function | None = None,
        signals: str | ca.Function | None = None,
        *,
        labels: Mapping[str, Sequence[str]] | None = None,
        units: Mapping[str, Sequence[str]] | None = None,
        name: str | None = None,
        directory: str | os.PathLike[str] | None = None,
    ) -> ClosedLoop:
        """Build a loop from functions in ``generated/`` (by name) or given Functions.

        Labels, units and meanings (where the manifest has them) of ``x`` and ``u``
        come from the plant's manifest entry, of ``xc`` from the controller dynamics'
        output, of ``sig`` from the signal function's outputs; ``labels``/``units``
        override per group (an overridden group drops its manifest meanings).

        Raises:
            StaleGeneratedError: a named function is missing or stale.
        """
        from slipwmr import generated as gen

        def get(f: str | ca.Function | None) -> ca.Function | None:
            return gen.load(f, directory) if isinstance(f, str) else f

        def doc(port: Any) -> tuple[str, ...] | None:
            d = getattr(port, "docs", None)
            return None if d is None else tuple(d)

        lab: dict[str, Sequence[str]] = {}
        uni: dict[str, Sequence[str]] = {}
        dcs: dict[str, Sequence[str] | None] = {}
        for f in (plant, controller, controller_dynamics, signals):
            if isinstance(f, str):
                for port in gen.describe(f, directory).inputs:
                    if port.name in ROLES:
                        continue
                    if port.name in lab and tuple(lab[port.name]) != port.labels:
                        raise InvalidParameterError(
                            f"input {port.name!r} of {f!r} has entries {port.labels}, "
                            f"another function's has {tuple(lab[port.name])}: inputs with "
                            "one name are shared, so they must mean the same"
                        )
                    lab[port.name], uni[port.name] = port.labels, port.units
                    dcs[port.name] = doc(port)
        if isinstance(plant, str):
            info = gen.describe(plant, directory)
            for g in ("x", "u"):
                lab[g], uni[g] = info.input(g).labels, info.input(g).units
                dcs[g] = doc(info.input(g))
        if isinstance(controller_dynamics, str):
            out = gen.describe(controller_dynamics, directory).outputs[0]
            lab["xc"], uni["xc"] = out.labels, out.units
            dcs["xc"] = doc(out)
        if isinstance(signals, str):
            outs = gen.describe(signals, directory).outputs
            lab["sig"] = [s for o in outs for s in o.labels]
            uni["sig"] = [s for o in outs for s in o.units]
            sd = [doc(o) for o in outs]
            dcs["sig"] = None if any(d is None for d in sd) else [s for d in sd for s in d or ()]
        for g in set(labels or {}) | set(units or {}):
            dcs.pop(g, None)
        lab.update(labels or {})
        uni.update(units or {})
        p, c = get(plant), get(controller)
        assert p is not None and c is not None
        loop_name = name or (controller if isinstance(controller, str) else c.name())
        return cls(p, c, get(controller_dynamics), get(signals), labels=lab, units=uni,
                   docs={g: d for g, d in dcs.items() if d is not None}, name=loop_name)

    @property
    def functions(self) -> dict[str, ca.Function]:
        """The Functions of the loop by role (absent optional ones left out)."""
        out = {"plant": self.plant, "controller": self.controller}
        if self.controller_dynamics is not None:
            out["controller_dynamics"] = self.controller_dynamics
        if self.signals is not None:
            out["signals"] = self.signals
        return out

    @property
    def columns(self) -> tuple[str, ...]:
        """All result column names."""
        return ("t",) + tuple(n for g in GROUPS for n in self.labels[g])

    @property
    def ns(self) -> int:
        """Size of the carried state ``[x; xc; xd; k]`` (``k``: sample counter, iff ``t``)."""
        return self.nz + self.nxd + int(self.uses_t)

    def meanings(self) -> dict[str, str]:
        """``{column: meaning}`` for the columns whose group has docs."""
        return {n: d for g in GROUPS if g in self.docs
                for n, d in zip(self.labels[g], self.docs[g], strict=True)}

    # ---- parameters ------------------------------------------------------------------

    def pack_params(self, p: Mapping[str, Any] | ArrayLike | None) -> NDArray[np.float64]:
        """Flatten parameter inputs into the engine's parameter vector.

        Args:
            p: ``{input name: value}``, where a value is an array (flattened
                column-major, CasADi order) or a ``{entry label: number}`` dict with
                every label of that input (see :attr:`param_labels`). An array is
                accepted alone when there is exactly one parameter input.

        Returns:
            The stacked vector, in :attr:`params` order.

        Raises:
            InvalidParameterError: a missing, unknown or wrongly sized parameter or
                entry label.
        """
        if not self.params:
            return np.zeros(0)
        if p is None:
            raise InvalidParameterError(f"parameters required: {', '.join(self.params)}")
        if not isinstance(p, Mapping):
            if len(self.params) != 1:
                raise InvalidParameterError(
                    f"several parameter inputs ({', '.join(self.params)}): pass a dict"
                )
            p = {next(iter(self.params)): p}
        unknown = set(p) - set(self.params)
        if unknown:
            raise InvalidParameterError(
                f"unknown parameter inputs {sorted(unknown)}; known: {', '.join(self.params)}"
            )
        parts = []
        for nm, (r, c) in self.params.items():
            if nm not in p:
                raise InvalidParameterError(f"missing parameter input {nm!r}")
            val = p[nm]
            if isinstance(val, Mapping):
                val = self._by_label(nm, val)
            try:
                v = np.asarray(val, dtype=float)
            except (TypeError, ValueError) as e:
                raise InvalidParameterError(
                    f"parameter input {nm!r}: not numbers ({type(val).__name__}): {e}"
                ) from None
            if v.size != r * c:
                raise InvalidParameterError(
                    f"parameter input {nm!r}: {v.size} values, expected {r * c}"
                )
            parts.append(v.reshape((r, c), order="F").ravel(order="F") if v.ndim == 2
                         else v.ravel())
        return np.concatenate(parts)

    def _by_label(self, nm: str, val: Mapping[str, Any]) -> list[float]:
        labels = self.param_labels[nm]
        unknown = [k for k in val if k not in labels]
        if unknown:
            raise InvalidParameterError(
                f"parameter input {nm!r}: unknown entr{'y' if len(unknown) == 1 else 'ies'} "
                f"{', '.join(map(repr, unknown))}; its entries are {', '.join(labels)}"
            )
        missing = [k for k in labels if k not in val]
        if missing:
            raise InvalidParameterError(
                f"parameter input {nm!r}: missing entr{'y' if len(missing) == 1 else 'ies'} "
                f"{', '.join(map(repr, missing))} (all of {', '.join(labels)} are required)"
            )
        out = []
        for k in labels:
            try:
                out.append(float(val[k]))
            except (TypeError, ValueError):
                raise InvalidParameterError(
                    f"parameter {nm}[{k!r}] = {val[k]!r} is not a number"
                ) from None
        return out

    def unpack_params(self, P: NDArray[np.float64]) -> dict[str, dict[str, float]]:
        """``{input name: {entry label: value}}`` of a packed parameter vector."""
        out: dict[str, dict[str, float]] = {}
        k = 0
        for nm, lab in self.param_labels.items():
            out[nm] = {lb: float(v) for lb, v in zip(lab, P[k : k + len(lab)], strict=True)}
            k += len(lab)
        return out

    # ---- canonical SX functions ----------------------------------------------------

    def canonical(self) -> tuple[ca.Function, ca.Function, ca.Function]:
        """Return ``rhs``, ``ctrl`` and ``row``, the SX functions every backend uses.

        * ``rhs(z, u, P, xd, w, t) -> zdot``
        * ``ctrl(z, P, xd, w, t) -> (u, xd_next)``
        * ``row(z, P, xd, w, t) -> [z; xd; u; sig]`` (``u`` from ``ctrl``)

        ``z = [x; xc]`` is the integrated state, ``P`` the packed parameter vector,
        ``xd``, ``w`` and ``t`` are empty (``t`` is ``1x1`` but unused) when the
        loop has no such input.
        """
        if self._canon is not None:
            return self._canon
        z = ca.SX.sym("z", self.nz)
        u = ca.SX.sym("u", self.nu)
        P = ca.SX.sym("P", self.np)
        xd = ca.SX.sym("xd", self.nxd)
        w = ca.SX.sym("w", self.nw)
        t = ca.SX.sym("t")
        args: dict[str, ca.SX] = {"x": z[: self.nx], "xc": _part(z, self.nx, self.nz), "u": u,
                                  "xd": xd, "w": w, "t": t}
        k = 0
        for nm, (r, c) in self.params.items():
            args[nm] = ca.reshape(_part(P, k, k + r * c), r, c)
            k += r * c
        xdot = _sx_call(self.plant, args)[0]
        parts = [xdot]
        if self.controller_dynamics is not None:
            parts.append(_sx_call(self.controller_dynamics, args)[0])
        ins = [z, u, P, xd, w, t]
        names = ["z", "u", "P", "xd", "w", "t"]
        rhs = ca.Function("rhs", ins, [ca.vertcat(*parts)], names, ["zdot"])
        c_out = _sx_call(self.controller, {k2: v for k2, v in args.items() if k2 != "u"})
        u_e = c_out[0]
        xdn = (c_out[self.controller.name_out().index(XD_NEXT)] if self.nxd
               else ca.SX(0, 1))
        cins = [z, P, xd, w, t]
        cnames = ["z", "P", "xd", "w", "t"]
        ctrl = ca.Function("ctrl", cins, [u_e, xdn], cnames, ["u", "xd_next"])
        row_parts = [z, xd, u_e]
        if self.signals is not None:
            sargs = dict(args)
            sargs["u"] = u_e
            row_parts += _sx_call(self.signals, sargs)
        row = ca.Function("row", cins, [ca.vertcat(*row_parts)], cnames, ["row"])
        self._canon = (rhs, ctrl, row)
        return self._canon

    def discontinuities(self) -> list[str]:
        """Names of the discontinuous operations in the integrated right-hand side."""
        rhs = self.canonical()[0]
        found = {
            _DISCONTINUOUS_OPS[op]
            for op in (rhs.instruction_id(i) for i in range(rhs.n_instructions()))
            if op in _DISCONTINUOUS_OPS
        }
        return sorted(found)

    # ---- graphs (see .kernels) -------------------------------------------------------

    def kernels(self, substeps: int, unroll_block: int = 1, hoist: bool = False,
                unroll_substeps: bool = False) -> Kernels:
        """The building blocks of a run; see :func:`slipwmr.engine.kernels.kernels`."""
        from slipwmr.engine.kernels import kernels

        return kernels(self, substeps, unroll_block, hoist, unroll_substeps)

    def horizon_function(
        self, kern: Kernels, n_rec: int, record_every: int, name: str = "slipwmr_horizon"
    ) -> ca.Function:
        """A whole run as one Function; see :func:`slipwmr.engine.kernels.horizon_function`."""
        from slipwmr.engine.kernels import horizon_function

        return horizon_function(self, kern, n_rec, record_every, name)

    def vm_sample_kernels(self, substeps: int) -> tuple[Kernels, bool]:
        """The VM's one-sample kernels; see :func:`slipwmr.engine.kernels.vm_sample_kernels`."""
        from slipwmr.engine.kernels import vm_sample_kernels

        return vm_sample_kernels(self, substeps)

    def build(self, substeps: int, record_every: int, backend: Backend | int = "auto",
              *legacy: Any) -> tuple[Built, BuildInfo]:
        """The chunk functions of this loop (compiled once per configuration).

        The horizon length is not part of the configuration: one library serves every
        ``t_final`` (see :mod:`slipwmr.engine.kernels`).

        Args:
            substeps: RK4 steps per sample.
            record_every: samples per recorded row.
            backend: ``"auto"``, ``"compiled"`` or ``"vm"``. The older call
                ``build(substeps, n_rec, record_every, backend)`` is accepted too
                (``n_rec`` no longer matters).

        Returns:
            The :class:`~slipwmr.engine.kernels.Built` chunk set and its build info.
        """
        from slipwmr.engine.kernels import build

        if not isinstance(backend, str):  # build(substeps, n_rec, record_every, backend)
            record_every, backend = int(backend), (legacy[0] if legacy else "auto")
        return build(self, substeps, record_every, backend)  # type: ignore[arg-type]
