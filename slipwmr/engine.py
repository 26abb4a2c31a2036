"""Sampled-data closed-loop simulation engine, built from CasADi Functions.

The loop runs the way a robot runs its controller: the controller is evaluated at
the sample instants ``t_k = k dt`` and its output is held (zero-order hold) until
the next sample; between samples the plant and the continuous controller states
(integrators, filters, observers) are integrated together with ``substeps``
fixed-step RK4 steps of length ``h = dt / substeps``. Switching controllers
(Sec. 3.2 of the paper: ``sgn sin(2 pi s / alpha)``, Eqs. 59, 66, 70) therefore
switch only at sample instants, and the RK4 sub-steps always see a right-hand
side that is smooth in time as long as the plant itself has no switching.

The whole horizon is one CasADi call: an inner ``fold`` over ``record_every``
samples without outputs inside an outer ``mapaccum`` that records one row per
block. That Function is compiled to C (:func:`compile_function`: CasADi
``CodeGenerator`` + the system C compiler, loaded with ``casadi.external``) and
cached on disk by a content hash of the generated C and the compiler command.
Without a compiler the engine falls back to CasADi's VM and says so once. The VM
gives the same numbers but is about 5.5x slower than compiled C on the full slip
plant: it pays a dispatch of ~8 ns for every SX instruction, and a turning sample
has ~10 arithmetic instructions per libm call (``python -m slipwmr.bench`` prints
the census).

Roles of Function inputs are given by their names: ``x`` (plant state), ``xc``
(controller state), ``u`` (held input). Every other input is a *parameter input*
(``p``, ``gains``, ``v_r``, ...): constant over a run, supplied by name, and shared
by every Function that has an input of that name.

Signatures (inputs in any order, matched by name):

* ``plant(x, u, <params>) -> xdot``
* ``controller(x, xc, <params>) -> u`` (``xc`` optional)
* ``controller_dynamics(x, xc, u, <params>) -> xc_dot`` (optional)
* ``signals(x, xc, u, <params>) -> sig...`` (optional; all outputs are recorded)

Example (the full slip plant under held wheel torques, forces recorded)::

    import casadi as ca
    from slipwmr.engine import ClosedLoop, simulate

    x, tau = ca.SX.sym("x", 8), ca.SX.sym("tau", 2)
    hold = ca.Function("hold", [x, tau], [tau], ["x", "tau"], ["u"])
    loop = ClosedLoop.from_generated("model_full_rhs", hold, signals="model_full_forces")
    res = simulate(loop, x0, None, {"p": p_full, "tau": [0.4, 0.1]}, t_final=2.0,
                   dt_control=1e-3, substeps=1, record_every=10)
    res.column("F3"), res.unit("F3")   # lateral force [N]
    res.to_csv("run.csv")              # header "t [s],x0 [m],..."

Reference mode (:func:`simulate_reference`) integrates the same functions with
CVODES (BDF, variable step) sample by sample, restarting the integrator at every
sample instant, so the held input is constant on every integration interval. It
refuses (:class:`NonSmoothError`) a right-hand side that contains discontinuous
operations (``sign``, ``if_else``, comparisons, ``floor``, ...): a variable-step
solver must not be handed raw switching. Smooth the plant with a named width in
``derive/`` and emit that variant to validate it.
"""

from __future__ import annotations

import hashlib
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
import uuid
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from slipwmr.errors import DivergenceError, InvalidParameterError, SlipwmrError
from slipwmr.results import GROUPS, Divergence, SimResult

__all__ = [
    "BuildInfo",
    "ClosedLoop",
    "NonSmoothError",
    "compile_function",
    "simulate",
    "simulate_batch",
    "simulate_reference",
]

Backend = Literal["auto", "compiled", "vm"]

ROLES: tuple[str, ...] = ("x", "xc", "u")
"""Input names with a fixed role; every other input name is a parameter input."""

DEFAULT_CFLAGS: tuple[str, ...] = ("-O2", "-fno-semantic-interposition", "-fPIC", "-shared")
"""Compiler flags for the horizon library.

Measured by ``python -m slipwmr.bench`` (compile sweep, full slip plant, gcc 12, AMD
EPYC, turning loop): -O0 compiles in 0.2 s but runs 2x slower; -O1 compiles in 0.4 s,
-O2 in 0.75 s and runs 5 % faster, -O3 takes 1.2 s for 1 % more. -O2 keeps the compiled
engine clear of its 1.3x-the-C-floor bar; a compile is paid once per configuration
(cached). ``-fno-semantic-interposition`` lets the compiler inline CasADi's helpers
(``casadi_sq``, ``casadi_sign``: global symbols, so in ``-fPIC`` code every call
otherwise goes through the PLT): 3-9 % faster, the same results. No -ffast-math: it
would break the non-finite checks that detect divergence."""

OPTIONAL_CFLAGS: frozenset[str] = frozenset({"-fno-semantic-interposition"})
"""Flags dropped (and the build retried) when the compiler rejects them."""

UNROLL_MAX = 1
"""Sub-steps up to this count are unrolled into one SX expression; more use a fold.

Measured on the full slip plant: a fold of one RK4 step runs as fast as the unrolled
expression (within noise) and compiles 3x faster, so only substeps == 1 is unrolled."""


VM_UNROLL_INSTRUCTIONS = 20_000
"""VM only: unroll samples into one SX block up to this many instructions."""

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

_warned_vm = False


class NonSmoothError(SlipwmrError, ValueError):
    """A variable-step integrator was asked to integrate a switching right-hand side."""


# ---------------------------------------------------------------------------------------
# Closed-loop description
# ---------------------------------------------------------------------------------------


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


class ClosedLoop:
    """A sampled-data closed loop: plant, held controller, controller dynamics, signals.

    Args:
        plant: ``(x, u, <params>) -> xdot``.
        controller: ``(x, xc, <params>) -> u``; evaluated at sample instants and held.
        controller_dynamics: ``(x, xc, u, <params>) -> xc_dot``, integrated with the
            plant in the same RK4 sub-steps. Needed iff the controller has states.
        signals: ``(x, xc, u, <params>) -> sig...``; every output is recorded.
        labels: column names per group (``"x"``, ``"xc"``, ``"u"``, ``"sig"``) and
            entry names per parameter input (key = its input name); defaults
            ``x[0]``, ... and, for signals, the output names.
        units: units, same keys; default ``""``.
        name: a name for the loop (used in results and cache file names).

    Raises:
        InvalidParameterError: inconsistent sizes, missing inputs or bad labels.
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
        name: str = "loop",
    ) -> None:
        self.plant = plant
        self.controller = controller
        self.controller_dynamics = controller_dynamics
        self.signals = signals
        self.name = name
        funcs = self.functions
        if "u" in controller.name_in():
            raise InvalidParameterError(
                f"controller {controller.name()!r} has an input 'u': it computes u, the last "
                "held input is not available to it (keep such memory in xc)"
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
        for role, f in funcs.items():
            for nm, n in (("x", self.nx), ("u", self.nu), ("xc", self.nxc)):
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
        sizes = {"x": self.nx, "xc": self.nxc, "u": self.nu, "sig": len(sig_names)}
        defaults = {
            "x": _default_labels("x", self.nx),
            "xc": _default_labels("xc", self.nxc),
            "u": _default_labels("u", self.nu),
            "sig": tuple(sig_names),
        }
        labels = dict(labels or {})
        units = dict(units or {})
        self.labels: dict[str, tuple[str, ...]] = {}
        self.units: dict[str, tuple[str, ...]] = {}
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
        unknown = set(labels) | set(units)
        unknown -= set(GROUPS) | set(self.params)
        if unknown:
            raise InvalidParameterError(f"labels/units for unknown groups {sorted(unknown)}")
        all_names = ["t"] + [n for g in GROUPS for n in self.labels[g]]
        dup = {n for n in all_names if all_names.count(n) > 1}
        if dup:
            raise InvalidParameterError(f"duplicate column names {sorted(dup)}")
        self.nsig = sizes["sig"]
        self.nz = self.nx + self.nxc
        self.nrow = self.nz + self.nu + self.nsig
        self._cache: dict[tuple[Any, ...], tuple[ca.Function, BuildInfo]] = {}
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

        Labels and units of ``x`` and ``u`` come from the plant's manifest entry, of
        ``xc`` from the controller dynamics' output, of ``sig`` from the signal
        function's outputs; ``labels``/``units`` override per group.

        Raises:
            StaleGeneratedError: a named function is missing or stale.
        """
        from slipwmr import generated as gen

        def get(f: str | ca.Function | None) -> ca.Function | None:
            return gen.load(f, directory) if isinstance(f, str) else f

        lab: dict[str, Sequence[str]] = {}
        uni: dict[str, Sequence[str]] = {}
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
        if isinstance(plant, str):
            info = gen.describe(plant, directory)
            for g in ("x", "u"):
                lab[g], uni[g] = info.input(g).labels, info.input(g).units
        if isinstance(controller_dynamics, str):
            out = gen.describe(controller_dynamics, directory).outputs[0]
            lab["xc"], uni["xc"] = out.labels, out.units
        if isinstance(signals, str):
            outs = gen.describe(signals, directory).outputs
            lab["sig"] = [s for o in outs for s in o.labels]
            uni["sig"] = [s for o in outs for s in o.units]
        lab.update(labels or {})
        uni.update(units or {})
        p, c = get(plant), get(controller)
        assert p is not None and c is not None
        loop_name = name or (controller if isinstance(controller, str) else c.name())
        return cls(p, c, get(controller_dynamics), get(signals), labels=lab, units=uni,
                   name=loop_name)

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

    # ---- parameters ------------------------------------------------------------------

    def pack_params(self, p: Mapping[str, ArrayLike] | ArrayLike | None) -> NDArray[np.float64]:
        """Flatten parameter inputs into the engine's parameter vector.

        Args:
            p: ``{input name: value}``; an array is accepted when there is exactly one
                parameter input. Values are flattened column-major (CasADi order).

        Returns:
            The stacked vector, in :attr:`params` order.

        Raises:
            InvalidParameterError: a missing, unknown or wrongly sized parameter.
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
            v = np.asarray(p[nm], dtype=float)
            if v.size != r * c:
                raise InvalidParameterError(
                    f"parameter input {nm!r}: {v.size} values, expected {r * c}"
                )
            parts.append(v.reshape((r, c), order="F").ravel(order="F") if v.ndim == 2
                         else v.ravel())
        return np.concatenate(parts)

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
        """Return ``rhs(z, u, P) -> zdot``, ``ctrl(z, P) -> u``, ``row(z, P) -> row``.

        ``z = [x; xc]`` is the integrated state, ``P`` the packed parameter vector and
        ``row = [z; u; sig]`` one recorded row (``u = ctrl(z, P)``).
        """
        if self._canon is not None:
            return self._canon
        z = ca.SX.sym("z", self.nz)
        u = ca.SX.sym("u", self.nu)
        P = ca.SX.sym("P", self.np)
        args: dict[str, ca.SX] = {"x": z[: self.nx], "xc": _part(z, self.nx, self.nz), "u": u}
        k = 0
        for nm, (r, c) in self.params.items():
            args[nm] = ca.reshape(_part(P, k, k + r * c), r, c)
            k += r * c
        xdot = _sx_call(self.plant, args)[0]
        parts = [xdot]
        if self.controller_dynamics is not None:
            parts.append(_sx_call(self.controller_dynamics, args)[0])
        rhs = ca.Function("rhs", [z, u, P], [ca.vertcat(*parts)], ["z", "u", "P"], ["zdot"])
        u_e = _sx_call(self.controller, {k2: v for k2, v in args.items() if k2 != "u"})[0]
        ctrl = ca.Function("ctrl", [z, P], [u_e], ["z", "P"], ["u"])
        row_parts = [z, u_e]
        if self.signals is not None:
            sargs = dict(args)
            sargs["u"] = u_e
            row_parts += _sx_call(self.signals, sargs)
        row = ca.Function("row", [z, P], [ca.vertcat(*row_parts)], ["z", "P"], ["row"])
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

    # ---- horizon function ------------------------------------------------------------

    def kernels(self, substeps: int, unroll_block: int = 1, hoist: bool = False,
                unroll_substeps: bool = False) -> Kernels:
        """The building blocks of a run: ``q(Pd) -> Q``, one sample, the recorded row.

        One control sample evaluates the controller once at ``z`` and holds its
        output over ``substeps`` RK4 steps of ``h = dt / substeps``. With ``hoist``,
        every sub-expression that depends on the parameters ``Pd = [P; dt]`` alone
        (``1/m``, ``h/6``, products of Magic Formula coefficients, ...) is extracted
        with ``casadi.extract_parametric`` into ``Q = q(Pd)``, computed once per run
        instead of once per RK4 stage; the arithmetic is otherwise unchanged.

        Args:
            substeps: RK4 steps per sample.
            unroll_block: samples unrolled into one SX block (the VM's per-call
                overhead is then paid once per block, not once per sample).
            unroll_substeps: unroll all sub-steps into one SX expression (VM builds;
                compiled builds unroll only up to :data:`UNROLL_MAX`).
            hoist: extract parameter-only work into ``Q`` (else ``Q = Pd``). Measured
                on the full slip plant: 10 % faster in the VM, 4 % slower compiled
                (the longer pass-through vector costs more than the C compiler's own
                hoisting leaves to gain), so :meth:`build` hoists for the VM only.
        """
        rhs, ctrl, row = self.canonical()
        z = ca.SX.sym("z", self.nz)
        Pd = ca.SX.sym("Pd", self.np + 1)
        P, dt = _part(Pd, 0, self.np), Pd[self.np]
        u = ca.SX.sym("u", self.nu)
        h = dt / substeps
        k1 = rhs(z, u, P)
        k2 = rhs(z + h / 2 * k1, u, P)
        k3 = rhs(z + h / 2 * k2, u, P)
        k4 = rhs(z + h * k3, u, P)
        z_next = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        u_e = ctrl(z, P)
        row_e = row(z, P)
        if substeps <= UNROLL_MAX or unroll_substeps:
            step = ca.Function("rk4", [z, u, Pd], [z_next])
            zz = z
            for _ in range(substeps):
                zz = step(zz, u_e, Pd)
            step_e, uses_fold = zz, False
        else:
            step_e, uses_fold = z_next, True
        exprs = [step_e, u_e, row_e]
        if hoist:
            rets, syms, pars = ca.extract_parametric(exprs, Pd, {"extract_trivial": True})
            Q = ca.vertcat(*syms) if syms else ca.SX(0, 1)
            q_e = ca.vertcat(*pars) if pars else ca.SX(0, 1)
        else:
            rets, Q, q_e = exprs, Pd, Pd
        nq = Q.numel()
        qfun = ca.Function("q", [Pd], [q_e], ["Pd"], ["Q"])
        rowq = ca.Function("row", [z, Q], [rets[2]], ["z", "Q"], ["row"])
        if not uses_fold:
            sample = ca.Function("sample", [z, Q], [ca.cse(rets[0]), Q], ["z", "Q"],
                                 ["z_next", "Q_next"])
            if unroll_block > 1:
                zz = z
                for _ in range(unroll_block):
                    zz = sample(zz, Q)[0]
                sample = ca.Function("block", [z, Q], [ca.cse(zz), Q], ["z", "Q"],
                                     ["z_next", "Q_next"])
        else:
            step3 = ca.Function("rk4", [z, u, Q], [rets[0], u, Q])
            inner = step3.fold(substeps)
            uq = ca.Function("ctrl", [z, Q], [rets[1]])
            zm = ca.MX.sym("z", self.nz)
            qm = ca.MX.sym("Q", nq)
            zn = inner(zm, uq(zm, qm), qm)[0]
            sample = ca.Function("sample", [zm, qm], [zn, qm], ["z", "Q"], ["z_next", "Q_next"])
            unroll_block = 1
        return Kernels(qfun, sample, rowq, max(unroll_block, 1))

    def horizon_function(
        self, kern: Kernels, n_rec: int, record_every: int, name: str = "slipwmr_horizon"
    ) -> ca.Function:
        """The whole run: ``(z0, Pd) -> rows`` with ``rows`` of shape ``(nrow, n_rec + 1)``.

        Column ``k`` is the row at ``t = k * record_every * dt``. ``Q = q(Pd)`` is
        computed once; an inner fold runs the samples between two records, an outer
        mapaccum records one row per block.
        """
        nq = kern.q.numel_out(0)
        if record_every % kern.block:
            raise InvalidParameterError("record_every must be a multiple of the unrolled block")
        reps = record_every // kern.block
        block = kern.sample if reps == 1 else kern.sample.fold(reps)
        zm = ca.MX.sym("z", self.nz)
        qm = ca.MX.sym("Q", nq)
        rec = ca.Function("rec", [zm, qm], [block(zm, qm)[0], qm, kern.row(zm, qm)])
        if kern.sample.is_a("SXFunction") and reps == 1:
            rec = rec.expand()
        acc = rec.mapaccum("acc", n_rec, [0, 1], [0, 1])
        z0 = ca.MX.sym("z0", self.nz)
        Pd = ca.MX.sym("Pd", self.np + 1)
        Q = kern.q(Pd)
        zs, _, rows = acc(z0, Q)
        last = kern.row(zs[:, -1], Q)
        return ca.Function(name, [z0, Pd], [ca.horzcat(rows, last)], ["z0", "Pd"], ["rows"])

    def vm_sample_kernels(self, substeps: int) -> tuple[Kernels, bool]:
        """The VM's one-sample kernels (hoisted) and whether the sub-steps are unrolled.

        Sub-steps are unrolled into one SX graph when it stays within
        :data:`VM_UNROLL_INSTRUCTIONS`; :meth:`build` then unrolls whole samples too.
        """
        k1 = self.kernels(1, hoist=True)
        unroll = substeps * k1.sample.n_instructions() <= VM_UNROLL_INSTRUCTIONS
        return self.kernels(substeps, hoist=True, unroll_substeps=unroll), unroll

    def build(
        self, substeps: int, n_rec: int, record_every: int, backend: Backend = "auto"
    ) -> tuple[ca.Function, BuildInfo]:
        """Return the (possibly compiled) horizon Function and how it was obtained.

        The compiled graph folds single samples (small C, fast compile); the VM graph
        unrolls up to :data:`VM_UNROLL_INSTRUCTIONS` instructions of samples per block.
        """
        key = (substeps, n_rec, record_every, backend)
        if key in self._cache:
            return self._cache[key]
        t0 = time.perf_counter()
        if backend != "vm":
            H = self.horizon_function(self.kernels(substeps), n_rec, record_every)
            built = compile_function(H, require=backend == "compiled")
            if built[1].backend == "compiled":
                self._cache[key] = built
                return built
        # VM: unroll sub-steps, then whole samples, up to VM_UNROLL_INSTRUCTIONS per block
        k1, unroll = self.vm_sample_kernels(substeps)
        per = k1.sample.n_instructions() if k1.sample.is_a("SXFunction") else 0
        blk = 1
        if per:
            blk = max(c for c in range(1, record_every + 1)
                      if record_every % c == 0 and (c == 1 or c * per <= VM_UNROLL_INSTRUCTIONS))
        kern = self.kernels(substeps, blk, hoist=True, unroll_substeps=unroll) if blk > 1 else k1
        Hv = self.horizon_function(kern, n_rec, record_every)
        self._cache[key] = (Hv, BuildInfo("vm", None, False, time.perf_counter() - t0))
        return self._cache[key]


@dataclass(frozen=True)
class Kernels:
    """Pieces of a run: ``q(Pd) -> Q``, ``sample(z, Q) -> (z_next, Q)``, ``row(z, Q)``.

    Attributes:
        q: hoisted parameter-only quantities.
        sample: ``block`` control samples (controller once per sample, held, RK4).
        row: the recorded row ``[z; u; sig]`` at ``z``.
        block: samples per call of ``sample``.
    """

    q: ca.Function
    sample: ca.Function
    row: ca.Function
    block: int


# ---------------------------------------------------------------------------------------
# Compilation
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BuildInfo:
    """How a horizon Function was obtained.

    Attributes:
        backend: ``"compiled"`` or ``"vm"``.
        library: path of the shared library, if compiled.
        cache_hit: the library was loaded from the cache (no compiler run).
        seconds: wall time of code generation + compile (or load).
    """

    backend: str
    library: Path | None
    cache_hit: bool
    seconds: float


def cache_dir() -> Path:
    """The compiled-library cache: ``$SLIPWMR_CACHE`` or ``~/.cache/slipwmr``."""
    env = os.environ.get("SLIPWMR_CACHE")
    d = Path(env) if env else Path.home() / ".cache" / "slipwmr"
    d.mkdir(parents=True, exist_ok=True)
    return d


def find_compiler() -> str | None:
    """The C compiler: ``$CC`` if set, else ``cc`` or ``gcc`` on ``PATH``."""
    cands = [os.environ["CC"]] if os.environ.get("CC") else ["cc", "gcc", "clang"]
    for c in cands:
        path = shutil.which(c)
        if path:
            return path
    return None


def _fallback(reason: str, f: ca.Function, require: bool, t0: float) -> tuple[ca.Function,
                                                                               BuildInfo]:
    global _warned_vm
    if require:
        raise SlipwmrError(f"cannot compile {f.name()!r}: {reason}")
    if not _warned_vm:
        warnings.warn(
            f"slipwmr: {reason}; running the CasADi VM instead (slower, same results)",
            RuntimeWarning,
            stacklevel=4,
        )
        _warned_vm = True
    return f, BuildInfo("vm", None, False, time.perf_counter() - t0)


def compile_function(
    f: ca.Function,
    *,
    cflags: Sequence[str] = DEFAULT_CFLAGS,
    require: bool = False,
    directory: Path | None = None,
) -> tuple[ca.Function, BuildInfo]:
    """Compile a CasADi Function to C and load it, with an on-disk cache.

    The cache key is the SHA-256 of the generated C, the compiler path and the
    flags. Each build writes a new file ``<name>_<hash>_<uuid>.so`` (renamed into
    place atomically), so a rebuild never overwrites a library another process
    has loaded; a later call with the same key loads the first file it finds.

    Args:
        f: the Function.
        cflags: compiler flags (must produce a shared library).
        require: raise instead of falling back to the VM.
        directory: cache directory; default :func:`cache_dir`.

    Returns:
        The loaded Function (``casadi.external``) or ``f`` itself on fallback, and
        a :class:`BuildInfo`.

    Raises:
        SlipwmrError: ``require`` and no compiler or the compilation failed.
    """
    t0 = time.perf_counter()
    cc = find_compiler()
    if cc is None:
        return _fallback("no C compiler found (set $CC)", f, require, t0)
    cg = ca.CodeGenerator(f"{f.name()}.c", {"with_header": False})
    cg.add(f)
    code = cg.dump()
    key = hashlib.sha256(
        "\0".join([code, cc, *cflags, ca.CasadiMeta.version()]).encode()
    ).hexdigest()[:24]
    d = directory or cache_dir()
    stem = f"{f.name()}_{key}"
    hits = sorted(d.glob(f"{stem}_*.so"))
    if hits:
        return ca.external(f.name(), str(hits[0])), BuildInfo(
            "compiled", hits[0], True, time.perf_counter() - t0
        )
    final = d / f"{stem}_{uuid.uuid4().hex[:8]}.so"
    with tempfile.TemporaryDirectory(dir=d) as tmp:
        src = Path(tmp) / f"{stem}.c"
        src.write_text(code)
        out = Path(tmp) / final.name
        proc = subprocess.run(
            [cc, *cflags, str(src), "-o", str(out), "-lm"], capture_output=True, text=True
        )
        if proc.returncode != 0 and OPTIONAL_CFLAGS.intersection(cflags):
            plain = tuple(c for c in cflags if c not in OPTIONAL_CFLAGS)
            return compile_function(f, cflags=plain, require=require, directory=directory)
        if proc.returncode != 0:
            return _fallback(
                f"C compilation failed ({cc}): {proc.stderr.strip()[:500]}", f, require, t0
            )
        os.replace(out, final)
    return ca.external(f.name(), str(final)), BuildInfo(
        "compiled", final, False, time.perf_counter() - t0
    )


# ---------------------------------------------------------------------------------------
# Running
# ---------------------------------------------------------------------------------------


def _grid(t_final: float, dt_control: float, record_every: int) -> tuple[int, int]:
    if not (dt_control > 0 and math.isfinite(dt_control)):
        raise InvalidParameterError(f"dt_control must be positive, got {dt_control}")
    if record_every < 1:
        raise InvalidParameterError(f"record_every must be >= 1, got {record_every}")
    n = round(t_final / dt_control)
    if n < 1 or abs(n * dt_control - t_final) > 1e-9 * max(1.0, abs(t_final)):
        raise InvalidParameterError(
            f"t_final = {t_final} is not a positive multiple of dt_control = {dt_control}"
        )
    if n % record_every:
        raise InvalidParameterError(
            f"{n} samples are not a multiple of record_every = {record_every}"
        )
    return n, n // record_every


def _times(n_rec: int, record_every: int, dt_control: float) -> NDArray[np.float64]:
    return np.arange(n_rec + 1, dtype=np.float64) * float(record_every * dt_control)


def _bounds_index(
    loop: ClosedLoop, bounds: Mapping[str, tuple[float, float]] | None
) -> list[tuple[int, float, float, str]]:
    out = []
    names = [n for g in GROUPS for n in loop.labels[g]]
    for nm, (lo, hi) in (bounds or {}).items():
        if nm not in names:
            raise InvalidParameterError(f"bound on unknown column {nm!r}")
        out.append((names.index(nm), float(lo), float(hi), nm))
    return out


def _to_result(
    loop: ClosedLoop,
    rows: NDArray[np.float64],
    t: NDArray[np.float64],
    bidx: list[tuple[int, float, float, str]],
    meta: dict[str, Any],
) -> SimResult:
    """Rows ``(nrow, n)`` -> result, truncated before the first bad row."""
    bad = ~np.isfinite(rows).all(axis=0)
    first, reason = (int(np.argmax(bad)), "non-finite") if bad.any() else (bad.size, "")
    for i, lo, hi, nm in bidx:  # the earliest row out of any bound (finite rows only)
        with np.errstate(invalid="ignore"):
            out = ~((rows[i, :first] >= lo) & (rows[i, :first] <= hi))
        if out.any():
            first, reason = int(np.argmax(out)), f"bound {nm}"
    div = None
    if first < bad.size:
        k = first
        div = Divergence(float(t[k]), rows[: loop.nz, k].copy(), reason)
        rows, t = rows[:, :k], t[:k]
    a, b, c = loop.nx, loop.nz, loop.nz + loop.nu
    return SimResult(
        t=t.copy(),
        x=rows[:a].T.copy(),
        xc=rows[a:b].T.copy(),
        u=rows[b:c].T.copy(),
        sig=rows[c:].T.copy(),
        names=loop.labels,
        units=loop.units,
        meta=meta,
        divergence=div,
    )


def _raise_divergence(res: SimResult, run: int | None = None) -> None:
    d = res.divergence
    assert d is not None
    which = "" if run is None else f"run {run} "
    raise DivergenceError(
        f"{which}diverged at t = {d.t:.9g} s ({d.reason}); state [x; xc] = "
        f"{np.array2string(d.state, precision=6)}; {len(res)} good rows kept in .partial",
        t=d.t,
        state=d.state,
        partial=res,
    )


def _initial(loop: ClosedLoop, x0: ArrayLike, xc0: ArrayLike | None) -> NDArray[np.float64]:
    x = np.asarray(x0, dtype=float).ravel()
    xc = np.zeros(loop.nxc) if xc0 is None else np.asarray(xc0, dtype=float).ravel()
    if x.size != loop.nx or xc.size != loop.nxc:
        raise InvalidParameterError(
            f"initial state sizes {x.size}, {xc.size}; expected {loop.nx}, {loop.nxc}"
        )
    return np.concatenate([x, xc])


def simulate(
    loop: ClosedLoop,
    x0: ArrayLike,
    xc0: ArrayLike | None,
    p: Mapping[str, ArrayLike] | ArrayLike | None,
    t_final: float,
    dt_control: float,
    substeps: int,
    record_every: int = 1,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    *,
    backend: Backend = "auto",
    on_divergence: Literal["raise", "truncate"] = "raise",
) -> SimResult:
    """Run one sampled-data closed loop over ``[0, t_final]`` in one CasADi call.

    Args:
        loop: the closed loop.
        x0: initial plant state.
        xc0: initial controller state (``None``: zeros).
        p: parameter inputs by name (see :meth:`ClosedLoop.pack_params`).
        t_final: horizon [s], a multiple of ``dt_control * record_every``.
        dt_control: control period [s]; the controller output is held over it.
        substeps: RK4 steps per control period.
        record_every: record one row every this many samples.
        bounds: ``{column: (lo, hi)}`` on any x, xc, u or sig column; leaving them
            counts as divergence. Bounds and finiteness are checked on the recorded
            rows, so an excursion that starts and ends between two records is not
            seen (non-finite values propagate, so those always are); use
            ``record_every=1`` for strict bounds.
        backend: ``"compiled"`` (raise without a compiler), ``"vm"`` or ``"auto"``.
        on_divergence: ``"raise"`` or ``"truncate"`` (return the truncated result
            with :attr:`SimResult.divergence` set).

    Returns:
        The recorded rows at ``t = 0, record_every * dt, ..., t_final``.

    Raises:
        DivergenceError: a row is non-finite or out of bounds (``partial`` holds
            the rows before it; no non-finite row is ever kept).
        InvalidParameterError: inconsistent sizes, grid or parameters.
    """
    return simulate_batch(
        loop, x0, xc0, p, t_final, dt_control, substeps, record_every, bounds,
        backend=backend, on_divergence=on_divergence, progress=False, _single=True,
    )[0]


def _param_rows(
    loop: ClosedLoop,
    p: Mapping[str, ArrayLike] | ArrayLike | Sequence[Mapping[str, ArrayLike]] | None,
) -> NDArray[np.float64]:
    """Packed parameter vectors, one row per run (one row when shared by all runs)."""
    if isinstance(p, Sequence) and p and all(isinstance(q, Mapping) for q in p):
        return np.stack([loop.pack_params(q) for q in p])  # type: ignore[arg-type]
    if p is None or not loop.params:
        return loop.pack_params(p)[None, :]  # type: ignore[arg-type]
    if not isinstance(p, Mapping):
        if len(loop.params) != 1:
            raise InvalidParameterError(
                f"several parameter inputs ({', '.join(loop.params)}): pass a dict"
            )
        p = {next(iter(loop.params)): p}  # type: ignore[dict-item]
    per: dict[str, NDArray[np.float64]] = {}
    for nm, v in p.items():
        r, c = loop.params.get(nm, (1, 1))
        a = np.asarray(v, dtype=float)
        per[nm] = a.reshape(1, -1) if a.size == r * c else a.reshape(a.shape[0], -1)
    n = max(a.shape[0] for a in per.values())
    for nm, a in per.items():
        if a.shape[0] not in (1, n):
            raise InvalidParameterError(f"parameter {nm!r} has {a.shape[0]} runs, others {n}")
    return np.stack([loop.pack_params({nm: a[j % a.shape[0]] for nm, a in per.items()})
                     for j in range(n)])


def _broadcast_runs(
    loop: ClosedLoop,
    x0: ArrayLike,
    xc0: ArrayLike | None,
    p: Mapping[str, ArrayLike] | ArrayLike | Sequence[Mapping[str, ArrayLike]] | None,
    single: bool,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Stack initial states ``(nz, n)`` and parameter vectors ``(np, n)``."""
    if single:
        Ps = loop.pack_params(p)[:, None]  # type: ignore[arg-type]
        return _initial(loop, x0, xc0)[:, None], Ps
    X = np.asarray(x0, dtype=float).reshape(-1, loop.nx)
    XC = (np.zeros((1, loop.nxc)) if xc0 is None or loop.nxc == 0
          else np.asarray(xc0, dtype=float).reshape(-1, loop.nxc))
    Ps = _param_rows(loop, p)
    n = max(X.shape[0], XC.shape[0], Ps.shape[0])
    for nm, a in (("x0", X), ("xc0", XC), ("p", Ps)):
        if a.shape[0] not in (1, n):
            raise InvalidParameterError(f"{nm} has {a.shape[0]} runs, others have {n}")
    Z = np.concatenate([np.broadcast_to(X, (n, loop.nx)), np.broadcast_to(XC, (n, loop.nxc))],
                       axis=1)
    return Z.T.copy(), np.broadcast_to(Ps, (n, loop.np)).T.copy()


def _call(f: ca.Function, a: NDArray[np.float64], b: NDArray[np.float64], nr: int, nc: int
          ) -> NDArray[np.float64]:
    """Evaluate ``f(a, b)`` (one ``nr x nc`` output) without DM conversions.

    CasADi's ``FunctionBuffer`` reads and writes column-major memory directly; a
    C-ordered ``(cols, rows)`` array is exactly that.
    """
    a_cm = np.ascontiguousarray(a.T)
    b_cm = np.ascontiguousarray(b.T)
    out = np.empty((nc, nr))
    buf, trigger = f.buffer()
    # casadi's stubs say (i, buffer, size); the binding takes (i, buffer) and checks size
    buf.set_arg(0, memoryview(a_cm))  # type: ignore[call-arg, arg-type]
    buf.set_arg(1, memoryview(b_cm))  # type: ignore[call-arg, arg-type]
    buf.set_res(0, memoryview(out))  # type: ignore[call-arg, arg-type]
    trigger()
    if buf.ret() != 0:
        raise SlipwmrError(f"evaluation of {f.name()!r} failed (return code {buf.ret()})")
    return out.T


class _Progress:
    """A one-line progress display on stderr (only when stderr is a terminal)."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.total, self.enabled, self.t0 = total, enabled, time.perf_counter()

    def update(self, done: int) -> None:
        if not self.enabled:
            return
        el = time.perf_counter() - self.t0
        eta = el / done * (self.total - done) if done else float("nan")
        sys.stderr.write(
            f"\rslipwmr: {done}/{self.total} runs ({100 * done / self.total:3.0f} %), "
            f"{el:6.1f} s elapsed, ~{eta:5.1f} s left "
        )
        if done >= self.total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def simulate_batch(
    loop: ClosedLoop,
    x0: ArrayLike,
    xc0: ArrayLike | None,
    p: Mapping[str, ArrayLike] | ArrayLike | Sequence[Mapping[str, ArrayLike]] | None,
    t_final: float,
    dt_control: float,
    substeps: int,
    record_every: int = 1,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    *,
    backend: Backend = "auto",
    n_threads: int | None = None,
    on_divergence: Literal["raise", "truncate"] = "truncate",
    progress: bool | None = None,
    _single: bool = False,
) -> list[SimResult]:
    """Run many closed loops (initial states and/or parameter sets) in parallel.

    Runs are broadcast: ``x0`` of shape ``(n, nx)`` or ``(nx,)``, ``xc0`` likewise,
    ``p`` a list of parameter dicts, a dict whose values have a leading run axis,
    or one parameter set for all runs. The horizon Function is mapped with
    ``casadi.Function.map(n, "thread", n_threads)`` and called in chunks; a
    progress line is written to stderr for long batches when it is a terminal.

    Args:
        loop, x0, xc0, p, t_final, dt_control, substeps, record_every, bounds,
            backend: as for :func:`simulate`.
        n_threads: worker threads; default ``os.cpu_count()``.
        on_divergence: ``"truncate"`` (default: diverged runs come back truncated
            with ``divergence`` set) or ``"raise"`` (the first diverged run raises).
        progress: force the progress line on/off; default: stderr is a terminal
            and the batch has more than ``4 * n_threads`` runs.

    Returns:
        One :class:`SimResult` per run, in run order.

    Raises:
        DivergenceError: with ``on_divergence="raise"``.
        InvalidParameterError: inconsistent sizes, grid or parameters.
    """
    n_samples, n_rec = _grid(t_final, dt_control, record_every)
    if substeps < 1:
        raise InvalidParameterError(f"substeps must be >= 1, got {substeps}")
    bidx = _bounds_index(loop, bounds)
    Z0, P = _broadcast_runs(loop, x0, xc0, p, _single)
    n = Z0.shape[1]
    Pd = np.vstack([P, np.full((1, n), float(dt_control))])
    t_build = time.perf_counter()
    H, info = loop.build(substeps, n_rec, record_every, backend)
    t_run = time.perf_counter()
    t = _times(n_rec, record_every, dt_control)
    meta: dict[str, Any] = {"loop": loop.name, "dt_control": dt_control,
                            "substeps": substeps, "record_every": record_every,
                            "samples": n_samples, "steps": n_samples * substeps,
                            "backend": info.backend, "build_s": t_run - t_build,
                            "runs_in_call": n}
    if n == 1:
        outs = [_call(H, Z0, Pd, loop.nrow, n_rec + 1)]
    else:
        threads = n_threads or os.cpu_count() or 1
        show = progress if progress is not None else (sys.stderr.isatty() and n > 4 * threads)
        chunk = n if not show else max(threads, min(n, 4 * threads, math.ceil(n / 20)))
        bar = _Progress(n, bool(show))
        maps: dict[int, ca.Function] = {}
        outs = []
        for s in range(0, n, chunk):
            m = min(chunk, n - s)
            if m not in maps:
                maps[m] = H.map(m, "thread", min(threads, m))
            out = _call(maps[m], Z0[:, s : s + m], Pd[:, s : s + m], loop.nrow, m * (n_rec + 1))
            outs += list(out.reshape(loop.nrow, m, n_rec + 1).transpose(1, 0, 2))
            bar.update(s + m)
    meta["wall_time_s"] = time.perf_counter() - t_run  # evaluation of all runs in the call
    results = []
    for j, rows in enumerate(outs):
        res = _to_result(loop, rows, t, bidx, dict(meta, params=loop.unpack_params(P[:, j])))
        if res.divergence is not None and on_divergence == "raise":
            _raise_divergence(res, None if _single else j)
        results.append(res)
    return results


# ---------------------------------------------------------------------------------------
# Reference mode
# ---------------------------------------------------------------------------------------


def simulate_reference(
    loop: ClosedLoop,
    x0: ArrayLike,
    xc0: ArrayLike | None,
    p: Mapping[str, ArrayLike] | ArrayLike | None,
    t_final: float,
    dt_control: float,
    record_every: int = 1,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    *,
    rtol: float = 1e-11,
    atol: float = 1e-13,
) -> SimResult:
    """Validate the engine: the same loop integrated by CVODES, sample by sample.

    The controller is evaluated at each sample instant exactly as in
    :func:`simulate`; CVODES (variable-order BDF with Newton iterations) then
    integrates ``[x; xc]`` over the sample interval with the input held, and is
    restarted at the next sample instant, so it never integrates across the
    input discontinuity. The whole run is still one CasADi call (a mapaccum of
    the integrator), evaluated in the VM. Continuous kinks (``fabs``, ``fmin``,
    ``fmax``) are accepted: CVODES's error control resolves them by step-size
    reduction; only jump discontinuities are refused.

    Args:
        loop, x0, xc0, p, t_final, dt_control, record_every, bounds: as for
            :func:`simulate`.
        rtol: CVODES relative tolerance.
        atol: CVODES absolute tolerance.

    Returns:
        The recorded rows, on the same time grid as :func:`simulate`.

    Raises:
        NonSmoothError: the plant or controller dynamics contain discontinuous
            operations (``sign``, ``if_else``, comparisons, ...), which a
            variable-step solver must not integrate blindly. Emit a variant
            smoothed with a named width and validate that one.
        DivergenceError: as for :func:`simulate`.
    """
    bad = loop.discontinuities()
    if bad:
        raise NonSmoothError(
            f"the integrated right-hand side of {loop.name!r} contains discontinuous "
            f"operations ({', '.join(bad)}); the reference integrator refuses raw "
            "switching: emit a variant smoothed with a named width, or validate on a "
            "smooth plant"
        )
    n_samples, n_rec = _grid(t_final, dt_control, record_every)
    bidx = _bounds_index(loop, bounds)
    rhs, ctrl, row = loop.canonical()
    z = ca.SX.sym("z", loop.nz)
    up = ca.SX.sym("up", loop.nu + loop.np)
    I = ca.integrator(
        "ref", "cvodes",
        {"x": z, "p": up,
         "ode": rhs(z, _part(up, 0, loop.nu), _part(up, loop.nu, loop.nu + loop.np))},
        0.0, float(dt_control),
        {"abstol": atol, "reltol": rtol, "max_num_steps": 1_000_000},
    )
    zm = ca.MX.sym("z", loop.nz)
    pm = ca.MX.sym("Pd", loop.np + 1)
    um = ctrl(zm, _part(pm, 0, loop.np))
    zn = I(x0=zm, p=ca.vertcat(um, _part(pm, 0, loop.np)))["xf"]
    zs = ca.SX.sym("z", loop.nz)
    ps = ca.SX.sym("Pd", loop.np + 1)
    kern = Kernels(
        q=ca.Function("q", [ps], [ps]),
        sample=ca.Function("sample_ref", [zm, pm], [zn, pm]),
        row=ca.Function("row", [zs, ps], [row(zs, _part(ps, 0, loop.np))]),
        block=1,
    )
    H = loop.horizon_function(kern, n_rec, record_every, name="slipwmr_reference")
    Z0 = _initial(loop, x0, xc0)
    Pd = np.concatenate([loop.pack_params(p), [float(dt_control)]])
    try:
        rows = np.asarray(H(Z0, Pd).full())
    except RuntimeError as e:  # CVODES failure (step too small, too many steps)
        raise DivergenceError(f"reference integrator failed: {e}", t=float("nan"),
                              state=Z0, partial=None) from e
    t = _times(n_rec, record_every, dt_control)
    meta = {"loop": loop.name, "dt_control": dt_control, "record_every": record_every,
            "backend": "reference-cvodes", "rtol": rtol, "atol": atol,
            "params": loop.unpack_params(Pd[: loop.np])}
    res = _to_result(loop, rows, t, bidx, meta)
    if res.divergence is not None:
        _raise_divergence(res)
    return res

