"""Sampled-data closed-loop simulation engine, built from CasADi Functions.

The loop runs the way a robot runs its controller: the controller is evaluated at
the sample instants ``t_k = k dt`` and its output is held (zero-order hold) until
the next sample; between samples the plant and the continuous controller states
(integrators, filters, observers) are integrated together with ``substeps``
fixed-step RK4 steps of length ``h = dt / substeps``. Switching controllers
(Sec. 3.2 of the paper: ``sgn sin(2 pi s / alpha)``, Eqs. 59, 66, 70) therefore
switch only at sample instants, and the RK4 sub-steps always see a right-hand
side that is smooth in time as long as the plant itself has no switching.

A run is a few calls of *chunk* functions, each a ``mapaccum`` of ``K`` records (a
record: an inner ``fold`` over ``record_every`` samples, then one recorded row),
carrying the state from call to call; the horizon length is a runtime loop count,
so one compiled library serves every ``t_final``. The chunk functions are
compiled to C (:func:`compile_functions`: CasADi ``CodeGenerator`` + the system C
compiler, loaded with ``casadi.external``) and cached on disk, hash-checked before
every load. Without a compiler the engine falls back to CasADi's VM and says so
once. The VM gives the same numbers but is about 5.5x slower than compiled C on
the full slip plant: it pays a dispatch of ~8 ns for every SX instruction, and a
turning sample has ~10 arithmetic instructions per libm call (``python -m
slipwmr.bench`` prints the census).

Roles of Function inputs are given by their names: ``x`` (plant state), ``xc``
(continuous controller state), ``xd`` (discrete controller state), ``u`` (held
input), ``w`` (per-sample exogenous input, e.g. seeded sensor noise) and ``t``
(time: the sample instant for the controller, the RK4 stage time for the plant and
controller dynamics, the row time for signals). Every other input is a *parameter
input* (``p``, ``gains``, ``v_r``, ...): constant over a run, supplied by name, and
shared by every Function that has an input of that name.

Signatures (inputs in any order, matched by name; ``xd``, ``w``, ``t`` optional):

* ``plant(x, u, <params>) -> xdot``
* ``controller(x, xc, xd, w, t, <params>) -> u [, xd_next]``: at sample ``k``,
  ``u_k, xd_{k+1} = controller(x_k, xc_k, xd_k, w_k, t_k, params)``
* ``controller_dynamics(x, xc, u, <params>) -> xc_dot`` (optional)
* ``signals(x, xc, u, <params>) -> sig...`` (optional; all outputs are recorded)

Example (the full slip plant under held wheel torques, forces recorded)::

    import casadi as ca
    from slipwmr.engine import ClosedLoop, simulate

    x, tau = ca.SX.sym("x", 8), ca.SX.sym("tau", 2)
    hold = ca.Function("hold", [x, tau], [tau], ["x", "tau"], ["u"])
    loop = ClosedLoop.from_generated("model_full_rhs", hold, signals="model_full_forces")
    p = {"m": 17.0, "I": 0.537, "I_w": 0.0023, "b": 0.24, "d": 0.05, "r": 0.095,
         "K1x": 25.0, "K2x": 1.5, "K3x": 10.0, "K4x": 0.5, "K1y": 50.0, "K2y": 1.3,
         "K3y": 8.0, "K4y": 0.3, "eps_v": 0.01}      # entries of input "p" by label
    x0 = [0, 0, 0, 0, 2.0, 2.0, 2.0 / 0.095, 2.0 / 0.095]  # rolling at 2 m/s
    res = simulate(loop, x0, None, {"p": p, "tau": [0.4, 0.1]}, t_final=2.0,
                   dt_control=1e-3, substeps=1, record_every=10)
    res.column("F3"), res.unit("F3")   # lateral force [N]
    res.to_csv("run.csv")              # header "t [s],x [m],..."

Reference mode (:func:`simulate_reference`) integrates the same functions with
CVODES (BDF, variable step) sample by sample, restarting the integrator at every
sample instant, so the held input is constant on every integration interval. It
refuses (:class:`NonSmoothError`) a right-hand side that contains discontinuous
operations (``sign``, ``if_else``, comparisons, ``floor``, ...): a variable-step
solver must not be handed raw switching. Smooth the plant with a named width in
``derive/`` and emit that variant to validate it.

Modules: :mod:`.loop` (``ClosedLoop``: roles, validation, labels, parameters),
:mod:`.kernels` (RK4 samples, VM unrolling, chunk graphs), :mod:`.compile`
(C compilation and the cache), :mod:`.run` (grid, limits, chunked runtime,
``simulate``), :mod:`.batch` (``simulate_batch``: broadcasting, threads, early
stop), :mod:`.reference` (CVODES). Settings live where they are used and may be
set here too (``slipwmr.engine.MAX_STEPS = ...`` sets ``slipwmr.engine.run.MAX_STEPS``).
"""

from __future__ import annotations

import sys
import types
from typing import Any

from slipwmr.engine import batch as _batch
from slipwmr.engine import compile as _compile
from slipwmr.engine import kernels as _kernels
from slipwmr.engine import loop as _loop
from slipwmr.engine import reference as _reference
from slipwmr.engine import run as _run
from slipwmr.engine.batch import simulate_batch
from slipwmr.engine.compile import (
    DEFAULT_CFLAGS,
    OPTIONAL_CFLAGS,
    BuildInfo,
    cache_dir,
    compile_function,
    compile_functions,
    find_compiler,
)
from slipwmr.engine.kernels import (
    CHUNK_SIZES,
    UNROLL_MAX,
    VM_UNROLL_INSTRUCTIONS,
    Built,
    Kernels,
)
from slipwmr.engine.loop import ROLES, XD_NEXT, Backend, ClosedLoop
from slipwmr.engine.reference import NonSmoothError, simulate_reference
from slipwmr.engine.run import (
    CHUNK_BYTES,
    MAX_STEPS,
    MEMORY_FRACTION,
    MEMORY_LIMIT_BYTES,
    _grid,
    _times,
    check_limits,
    memory_available,
    memory_limit,
    simulate,
)
from slipwmr.errors import DivergenceError, InvalidParameterError, SlipwmrError

__all__ = [
    "CHUNK_SIZES",
    "DEFAULT_CFLAGS",
    "MAX_STEPS",
    "MEMORY_LIMIT_BYTES",
    "ROLES",
    "XD_NEXT",
    "Backend",
    "BuildInfo",
    "Built",
    "ClosedLoop",
    "DivergenceError",
    "InvalidParameterError",
    "Kernels",
    "NonSmoothError",
    "SlipwmrError",
    "cache_dir",
    "check_limits",
    "compile_function",
    "compile_functions",
    "find_compiler",
    "memory_available",
    "memory_limit",
    "simulate",
    "simulate_batch",
    "simulate_reference",
]

#: Settings and hooks defined in a submodule; setting one on this package sets it there
#: (so ``monkeypatch.setattr(slipwmr.engine, "find_compiler", ...)`` reaches the code).
_OWNER: dict[str, types.ModuleType] = {
    "find_compiler": _compile, "DEFAULT_CFLAGS": _compile, "OPTIONAL_CFLAGS": _compile,
    "_warned_vm": _compile, "_warned_tmp": _compile, "_tmp_cache": _compile,
    "cache_dir": _compile,
    "CHUNK_SIZES": _kernels, "UNROLL_MAX": _kernels, "VM_UNROLL_INSTRUCTIONS": _kernels,
    "_warned_callback": _kernels,
    "MAX_STEPS": _run, "MEMORY_LIMIT_BYTES": _run, "MEMORY_FRACTION": _run,
    "CHUNK_BYTES": _run, "memory_available": _run,
}
#: Flags of a submodule, mirrored here (a copy: read them from the submodule) so
#: tests can reset them with ``monkeypatch.setattr(slipwmr.engine, "_warned_vm", False)``.
_warned_vm = _compile._warned_vm
_warned_tmp = _compile._warned_tmp
_tmp_cache = _compile._tmp_cache
_warned_callback = _kernels._warned_callback

_ = (_batch, _loop, _reference, _times, DivergenceError, InvalidParameterError, _grid,
     MEMORY_FRACTION, CHUNK_BYTES, OPTIONAL_CFLAGS, UNROLL_MAX, VM_UNROLL_INSTRUCTIONS)


class _Engine(types.ModuleType):
    """The package module: setting a submodule's setting sets it in that submodule."""

    def __setattr__(self, name: str, value: Any) -> None:
        owner = _OWNER.get(name)
        if owner is not None:
            setattr(owner, name, value)
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Engine
