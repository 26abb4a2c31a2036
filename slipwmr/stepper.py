"""A step API for plants, like acados' sim solver: ``x_next = stepper.step(x, u)``.

:class:`Stepper` wraps a plant ``casadi.Function`` ``(x, u, <params>) -> xdot`` (or the
name of an emitted one, e.g. ``"model_full_rhs"``) into one compiled sample step:
``substeps`` fixed RK4 steps of ``h = dt / substeps`` with ``u`` held, the same
arithmetic the engine (:mod:`slipwmr.engine`) unrolls into its horizon. It is
compiled once (:func:`slipwmr.engine.compile_function`, cached on disk) and called
through ``casadi.Function.buffer()`` on preallocated memory, so a step from numpy
costs a few microseconds of Python around the compiled C.

:func:`run_python_loop` closes a loop around any Python controller ``u = f(t, x)``
sample by sample and returns a :class:`~slipwmr.results.SimResult` laid out as the
engine's. That is the way to try a controller that is not (yet) a CasADi
expression; it is slower than :func:`slipwmr.engine.simulate`, which runs the whole
horizon in one compiled call (``examples/numpy_controller.py`` measures by how much).

Parameters are given by name (:func:`named_params`): a dict of manifest labels
(``{"m": 10.0}``), the fields of the parameter dataclasses
(:class:`~slipwmr.params.RobotParams`, :class:`~slipwmr.params.LinearTraction`, the
tyre's ``TyreParams`` with ``mu``), or those dataclasses themselves. Everything not
given takes the Sec. 4.1 defaults, and derived entries are computed for the user:
the Magic Formula peaks ``K1x = mu m g / 2`` (per wheel) and ``K1y = mu m g`` (axle)
follow ``m``, ``g`` and ``mu`` (``TyreParams.p_full``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import fields, is_dataclass, replace
from typing import Any, Literal

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from slipwmr.errors import DivergenceError, InvalidParameterError, SlipwmrError
from slipwmr.params import LinearTraction, RobotParams
from slipwmr.results import GROUPS, Divergence, SimResult

try:  # helper C moves the tyre into params.py; until then it lives in turning.py
    from slipwmr.params import TyreParams  # type: ignore[attr-defined]
except ImportError:  # pragma: no cover - depends on the merge state
    from slipwmr.turning import TyreParams

__all__ = ["Stepper", "named_params", "run_python_loop"]

ROLES: tuple[str, ...] = ("x", "u", "t")
"""Plant inputs with a fixed role; every other input is a parameter input."""


# ---------------------------------------------------------------------------------------
# Parameters by name
# ---------------------------------------------------------------------------------------


def _field_names(cls: type) -> set[str]:
    return {f.name for f in fields(cls)}


def named_params(labels: Sequence[str], *sources: Any) -> NDArray[np.float64]:
    """Build a parameter vector in the order ``labels`` from values given by name.

    Sources are applied in order, later ones winning: a :class:`RobotParams`,
    :class:`LinearTraction` or ``TyreParams`` replaces that set; a dict entry whose
    key is a field of one of them (``m``, ``r``, ``mu``, ``beta``, ``B_lat``, ...)
    replaces that field (validated again by the dataclass); any other key must be
    a label (``K1x``, ...) and sets that entry directly. Unset fields take the
    Sec. 4.1 defaults; the tyre's entries are then derived from the robot and the
    tyre (``K1x = mu m g / 2``, ``K1y = mu m g``, ``K2..K4`` from ``C, B, E``), unless
    given as labels.

    Args:
        labels: the entry labels of the parameter input
            (``slipwmr.describe(name).input("p").labels``).
        sources: dicts and parameter dataclasses.

    Returns:
        The vector, ``len(labels)`` entries.

    Raises:
        InvalidParameterError: an unknown name, a value breaking a dataclass rule,
            a label without a value.
    """
    robot, traction, tyre = RobotParams(), LinearTraction(), TyreParams()
    direct: dict[str, float] = {}
    rob_f, tra_f, tyr_f = (_field_names(c) for c in (RobotParams, LinearTraction, TyreParams))
    for src in sources:
        if src is None:
            continue
        if isinstance(src, RobotParams):
            robot = src
        elif isinstance(src, LinearTraction):
            traction = src
        elif isinstance(src, TyreParams):
            tyre = src
        elif isinstance(src, Mapping):
            for k, v in src.items():
                try:
                    val = float(v)
                except (TypeError, ValueError) as exc:
                    raise InvalidParameterError(f"parameter {k!r} = {v!r}: must be a number"
                                                ) from exc
                hit = False
                if k in rob_f:
                    robot, hit = replace(robot, **{k: val}), True
                if k in tra_f:
                    traction, hit = replace(traction, **{k: val}), True
                if k in tyr_f:
                    tyre, hit = replace(tyre, **{k: val}), True
                if not hit:
                    if k not in labels:
                        known = sorted(set(labels) | rob_f | tra_f | tyr_f)
                        raise InvalidParameterError(
                            f"unknown parameter {k!r}; known names: {', '.join(known)}")
                    if not math.isfinite(val):
                        raise InvalidParameterError(f"parameter {k!r} = {val}: must be finite")
                    direct[k] = val
        elif is_dataclass(src) and not isinstance(src, type):
            for f in fields(src):
                v = getattr(src, f.name)
                if isinstance(v, (int, float)) and f.name in labels:
                    direct[f.name] = float(v)
        else:
            raise InvalidParameterError(
                f"parameters by name: a dict or a params dataclass, got {type(src).__name__} "
                "(pass a full vector as the only source)")
    values: dict[str, float] = {}
    for part in (robot, traction):
        values.update({f.name: float(getattr(part, f.name)) for f in fields(part)})
    values.update(tyre.p_full(robot))
    values.update(direct)
    missing = [lb for lb in labels if lb not in values]
    if missing:
        raise InvalidParameterError(f"no value for parameter(s) {missing}")
    return np.array([values[lb] for lb in labels], dtype=float)


# ---------------------------------------------------------------------------------------
# The stepper
# ---------------------------------------------------------------------------------------


class Stepper:
    """One compiled sample step of a plant: ``substeps`` RK4 steps, ``u`` held.

    Args:
        plant: ``(x, u, [t], <params>) -> xdot`` as a ``casadi.Function``, or the
            name of an emitted function (``"model_full_rhs"``), whose labels and
            units then name the result columns.
        dt: sample period [s] (the input is held over it).
        substeps: RK4 steps per sample.
        params: default parameters (see :meth:`pack`); ``step`` may override them.
        backend: ``"auto"`` (compile, fall back to the VM without a compiler),
            ``"compiled"`` (raise without one) or ``"vm"``.

    Attributes:
        nx, nu: state and input sizes.
        labels, units: ``{"x": ..., "u": ...}`` column names and units.
        param_labels: entry labels per parameter input.
        backend: ``"compiled"`` or ``"vm"``, how the step runs.

    Raises:
        InvalidParameterError: a plant without ``x`` or ``u``, a bad ``dt`` or
            ``substeps``, bad parameters.
    """

    def __init__(
        self,
        plant: ca.Function | str,
        dt: float,
        substeps: int = 1,
        params: Any = None,
        *,
        backend: Literal["auto", "compiled", "vm"] = "auto",
    ) -> None:
        from slipwmr import generated as gen
        from slipwmr.engine import compile_function

        info = None
        if isinstance(plant, str):
            info = gen.describe(plant)
            plant = gen.load(plant)
        if not isinstance(plant, ca.Function):
            raise InvalidParameterError(
                f"plant must be a casadi.Function or the name of an emitted function, got "
                f"{type(plant).__name__}")
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise InvalidParameterError(f"dt = {dt!r}: must be a positive number of seconds")
        if not (isinstance(substeps, int) and substeps >= 1):
            raise InvalidParameterError(f"substeps = {substeps!r}: must be an integer >= 1")
        names = plant.name_in()
        for nm in ("x", "u"):
            if nm not in names:
                raise InvalidParameterError(f"plant {plant.name()!r} has no input named {nm!r}")
        self.plant, self.dt, self.substeps = plant, float(dt), substeps
        self.name = plant.name()
        self.nx, self.nu = plant.numel_in("x"), plant.numel_in("u")
        if plant.numel_out(0) != self.nx:
            raise InvalidParameterError(f"plant {self.name!r}: output size {plant.numel_out(0)}"
                                        f" differs from its state size {self.nx}")
        self.has_t = "t" in names
        self.param_inputs = [n for n in names if n not in ROLES]
        self.param_labels: dict[str, tuple[str, ...]] = {}
        self.param_units: dict[str, tuple[str, ...]] = {}
        for nm in self.param_inputs:
            n = plant.numel_in(nm)
            port = info.input(nm) if info is not None else None
            self.param_labels[nm] = port.labels if port else tuple(f"{nm}[{i}]" for i in range(n))
            self.param_units[nm] = port.units if port else ("",) * n
        self.labels: dict[str, tuple[str, ...]] = {
            g: (info.input(g).labels if info else tuple(f"{g}[{i}]" for i in range(k)))
            for g, k in (("x", self.nx), ("u", self.nu))}
        self.units: dict[str, tuple[str, ...]] = {
            g: (info.input(g).units if info else ("",) * k)
            for g, k in (("x", self.nx), ("u", self.nu))}
        self.docs: dict[str, str] = {}
        if info is not None:
            for g in ("x", "u"):
                d = getattr(info.input(g), "docs", None)
                if d:
                    self.docs.update(zip(self.labels[g], d, strict=False))
        self.np = sum(plant.numel_in(n) for n in self.param_inputs)

        step = self._step_function()
        if backend == "vm":
            self.function, self.backend = step, "vm"
        else:
            self.function, built = compile_function(step, require=backend == "compiled")
            self.backend = built.backend
        #: the packed parameter vector every step uses (the step reads this memory)
        self.p: NDArray[np.float64] = np.ascontiguousarray(self.pack(params))
        self._x = np.zeros(self.nx)
        self._u = np.zeros(self.nu)
        self._t = np.zeros(1)
        self._out = np.zeros(self.nx)
        self._buf, self._trigger = self.function.buffer()
        # casadi's stubs say (i, buffer, size); the binding takes (i, buffer)
        for i, a in enumerate((self._x, self._u, self._t, self.p)):
            self._buf.set_arg(i, memoryview(a))  # type: ignore[call-arg, arg-type]
        self._buf.set_res(0, memoryview(self._out))  # type: ignore[call-arg, arg-type]

    def _step_function(self) -> ca.Function:
        x = ca.SX.sym("x", self.nx)
        u = ca.SX.sym("u", self.nu)
        t = ca.SX.sym("t", 1)
        P = ca.SX.sym("P", self.np)
        args: dict[str, ca.SX] = {"u": u}
        k = 0
        for nm in self.param_inputs:
            r, c = self.plant.size1_in(nm), self.plant.size2_in(nm)
            args[nm] = ca.reshape(P[k : k + r * c], r, c)
            k += r * c
        g = self.plant if self.plant.is_a("SXFunction") else self.plant.expand()

        def f(xx: ca.SX, tt: ca.SX) -> ca.SX:
            a = dict(args, x=xx)
            if self.has_t:
                a["t"] = tt
            return ca.vec(g.call(a)[g.name_out()[0]])

        h = self.dt / self.substeps
        xx = x
        for s in range(self.substeps):
            ts = t + s * h
            k1 = f(xx, ts)
            k2 = f(xx + h / 2 * k1, ts + h / 2)
            k3 = f(xx + h / 2 * k2, ts + h / 2)
            k4 = f(xx + h * k3, ts + h)
            xx = xx + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return ca.Function(f"slipwmr_step_{self.name}", [x, u, t, P], [ca.cse(xx)],
                           ["x", "u", "t", "P"], ["x_next"])

    def pack(self, params: Any = None) -> NDArray[np.float64]:
        """The packed parameter vector of ``params``.

        Args:
            params: ``None`` (the Sec. 4.1 defaults), a dict by label or dataclass
                field, a params dataclass, a list of those (applied in order), a
                full vector (one parameter input), or ``{input name: any of these}``.

        Raises:
            InvalidParameterError: unknown names, wrong sizes, broken rules.
        """
        if not self.param_inputs:
            if params:
                raise InvalidParameterError(f"plant {self.name!r} has no parameter inputs")
            return np.zeros(0)
        per: Mapping[str, Any]
        labels_all = {lb for lab in self.param_labels.values() for lb in lab}
        if isinstance(params, Mapping) and params and set(params) <= set(self.param_inputs) \
                and not set(params) & labels_all:
            per = params
        elif len(self.param_inputs) == 1:
            per = {self.param_inputs[0]: params}
        else:
            raise InvalidParameterError(
                f"plant {self.name!r} has several parameter inputs ({self.param_inputs}): "
                "pass {input name: values}")
        parts = []
        for nm in self.param_inputs:
            labels = self.param_labels[nm]
            src = per.get(nm)
            if isinstance(src, (list, tuple)) and src and not all(
                    isinstance(s, (int, float)) for s in src):
                v = named_params(labels, *src)
            elif src is None or isinstance(src, Mapping) or is_dataclass(src):
                v = named_params(labels, src)
            else:
                v = np.asarray(src, dtype=float).ravel()
                if v.size != len(labels):
                    raise InvalidParameterError(
                        f"parameter input {nm!r}: {v.size} values, expected {len(labels)} "
                        f"({', '.join(labels)})")
                if not np.isfinite(v).all():
                    raise InvalidParameterError(f"parameter input {nm!r}: non-finite values")
            parts.append(v)
        return np.concatenate(parts)

    def params(self) -> dict[str, dict[str, float]]:
        """The stepper's parameters (:attr:`p`) by input and label."""
        out: dict[str, dict[str, float]] = {}
        k = 0
        for nm in self.param_inputs:
            lab = self.param_labels[nm]
            out[nm] = {lb: float(v) for lb, v in zip(lab, self.p[k : k + len(lab)],
                                                       strict=True)}
            k += len(lab)
        return out

    def step(self, x: ArrayLike, u: ArrayLike, params: Any = None, t: float = 0.0
             ) -> NDArray[np.float64]:
        """One sample: integrate ``dt`` from ``x`` with ``u`` held; returns ``x_next``.

        Args:
            x: state, ``nx`` entries.
            u: held input, ``nu`` entries.
            params: ``None`` (the stepper's parameters) or as for :meth:`pack`, for
                this step only.
            t: the time at the start of the sample (used iff the plant has a ``t``
                input).

        Returns:
            A new array, the state at the end of the sample.

        Raises:
            InvalidParameterError: wrong sizes.
        """
        xa = np.asarray(x, dtype=float)
        ua = np.asarray(u, dtype=float)
        if xa.size != self.nx or ua.size != self.nu:
            raise InvalidParameterError(
                f"step: x has {xa.size} entries (expected {self.nx}), u has {ua.size} "
                f"(expected {self.nu})")
        self._x[:] = xa.ravel()
        self._u[:] = ua.ravel()
        self._t[0] = t
        saved = None
        if params is not None:
            saved = self.p.copy()
            self.p[:] = self.pack(params)
        try:
            self._trigger()
        finally:
            if saved is not None:
                self.p[:] = saved
        if self._buf.ret() != 0:
            raise SlipwmrError(f"evaluation of {self.function.name()!r} failed "
                               f"(return code {self._buf.ret()})")
        return self._out.copy()


# ---------------------------------------------------------------------------------------
# A Python loop around it
# ---------------------------------------------------------------------------------------


def run_python_loop(
    stepper: Stepper,
    controller: Callable[[float, NDArray[np.float64]], ArrayLike],
    x0: ArrayLike,
    t_final: float,
    *,
    params: Any = None,
    record_every: int = 1,
    signals: ca.Function | str | None = None,
    on_divergence: Literal["raise", "truncate"] = "raise",
    name: str = "python_loop",
) -> SimResult:
    """Run a numpy controller ``u = controller(t, x)`` through ``stepper``, sample by sample.

    Row ``k`` is laid out as the engine's: the state at ``t_k = k dt``, the input
    the controller computed from it (held over ``[t_k, t_k + dt)``) and the signals
    at both; the last row is at ``t_final``.

    Args:
        stepper: the plant's step.
        controller: ``(t, x) -> u`` (``nu`` numbers); called once per sample.
        x0: initial state.
        t_final: horizon [s], a multiple of ``stepper.dt * record_every``.
        params: parameters for the whole run (default the stepper's).
        record_every: record one row every this many samples.
        signals: optional ``(x, u, <params>) -> sig...`` Function (or an emitted
            one's name, e.g. ``"model_full_forces"``), recorded at each row.
        on_divergence: ``"raise"`` (:class:`~slipwmr.errors.DivergenceError` with
            the rows so far in ``partial``) or ``"truncate"``.
        name: the loop's name in ``meta``.

    Returns:
        The recorded rows; ``meta["wall_time_s"]`` is the loop's wall time.

    Raises:
        InvalidParameterError: bad horizon, sizes or a controller output of the
            wrong size.
        DivergenceError: a non-finite state or input, with ``on_divergence="raise"``.
    """
    from slipwmr import generated as gen

    if not (isinstance(record_every, int) and record_every >= 1):
        raise InvalidParameterError(f"record_every = {record_every!r}: must be an integer >= 1")
    dt = stepper.dt
    n = round(t_final / dt) if math.isfinite(t_final) else -1
    if n < 1 or abs(n * dt - t_final) > 1e-9 * max(1.0, abs(t_final)) or n % record_every:
        raise InvalidParameterError(
            f"t_final = {t_final}: must be a positive multiple of dt * record_every = "
            f"{dt * record_every}")
    x = np.asarray(x0, dtype=float).ravel().copy()
    if x.size != stepper.nx:
        raise InvalidParameterError(f"x0 has {x.size} entries, the plant {stepper.nx}")
    P = stepper.p.copy() if params is None else stepper.pack(params)
    sig_f: Any = None
    sig_labels: list[str] = []
    sig_units: list[str] = []
    if isinstance(signals, str):
        info = gen.describe(signals)
        sig_labels = [lb for o in info.outputs for lb in o.labels]
        sig_units = [un for o in info.outputs for un in o.units]
        signals = gen.load(signals)
    if signals is not None:
        sig_f = signals
        if not sig_labels:
            for j, nm in enumerate(sig_f.name_out()):
                k = sig_f.numel_out(j)
                sig_labels += [nm] if k == 1 else [f"{nm}[{i}]" for i in range(k)]
            sig_units = [""] * len(sig_labels)

    def sig_row(xk: NDArray[np.float64], uk: NDArray[np.float64]) -> NDArray[np.float64]:
        if sig_f is None:
            return np.zeros(0)
        args: dict[str, Any] = {"x": xk, "u": uk}
        k = 0
        for nm in stepper.param_inputs:
            m = stepper.plant.numel_in(nm)
            args[nm] = P[k : k + m]
            k += m
        out = sig_f.call({a: v for a, v in args.items() if a in sig_f.name_in()})
        return np.concatenate([np.asarray(out[o]).ravel() for o in sig_f.name_out()])

    rows_t: list[float] = []
    rows: list[NDArray[np.float64]] = []
    div = None
    saved = stepper.p.copy()
    stepper.p[:] = P
    t0 = time.perf_counter()
    try:
        for k in range(n + 1):
            tk = k * dt
            if not np.isfinite(x).all():  # the controller never sees a non-finite state
                div = Divergence(tk, x.copy(), "non-finite")
                break
            u = np.asarray(controller(tk, x.copy()), dtype=float).ravel()
            if u.size != stepper.nu:
                raise InvalidParameterError(
                    f"controller returned {u.size} values at t = {tk}, the plant takes "
                    f"{stepper.nu}")
            if not np.isfinite(u).all():
                div = Divergence(tk, x.copy(), "non-finite input")
                break
            if k % record_every == 0:
                rows_t.append(tk)
                rows.append(np.concatenate([x, u, sig_row(x, u)]))
            if k < n:
                x = stepper.step(x, u, None, tk)
    finally:
        stepper.p[:] = saved
    wall = time.perf_counter() - t0
    nx, nu = stepper.nx, stepper.nu
    table = np.array(rows).reshape(len(rows), nx + nu + len(sig_labels))
    meta: dict[str, Any] = {
        "loop": name, "dt_control": dt, "substeps": stepper.substeps,
        "record_every": record_every, "samples": n, "steps": n * stepper.substeps,
        "backend": f"python+{stepper.backend}", "wall_time_s": wall, "runs_in_call": 1,
        "params": {nm: dict(zip(stepper.param_labels[nm], P[s : s + len(lab)], strict=True))
                   for nm, lab, s in _offsets(stepper)},
    }
    if stepper.docs:
        meta["docs"] = dict(stepper.docs)
    names = {"x": stepper.labels["x"], "xc": (), "u": stepper.labels["u"],
             "sig": tuple(sig_labels)}
    units = {"x": stepper.units["x"], "xc": (), "u": stepper.units["u"],
             "sig": tuple(sig_units)}
    res = SimResult(
        t=np.array(rows_t, dtype=float), x=table[:, :nx], xc=np.zeros((len(rows), 0)),
        u=table[:, nx : nx + nu], sig=table[:, nx + nu :],
        names={g: names[g] for g in GROUPS if g in names},
        units={g: units[g] for g in GROUPS if g in units},
        meta=meta, divergence=div)
    if div is not None and on_divergence == "raise":
        raise DivergenceError(
            f"python loop diverged at t = {div.t:.9g} s ({div.reason}); {len(res)} good rows "
            "kept in .partial", t=div.t, state=div.state, partial=res)
    return res


def _offsets(stepper: Stepper) -> list[tuple[str, tuple[str, ...], int]]:
    out, k = [], 0
    for nm in stepper.param_inputs:
        lab = stepper.param_labels[nm]
        out.append((nm, lab, k))
        k += len(lab)
    return out
