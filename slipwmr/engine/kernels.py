"""Graphs of a run: RK4 samples, VM unrolling, the chunk functions of a horizon.

One control sample evaluates the controller once at the carried state
``S = [x; xc; xd; k]`` (``k``, the sample counter, only when a function reads ``t``;
``t_k = k dt``), holds ``u`` (and ``xd``, ``w_k``) over ``substeps`` RK4 steps of
``h = dt / substeps`` (stage times ``t_k + j h + {0, h/2, h/2, h}``) and updates
``xd`` to the controller's ``xd_next``. A *record* runs ``record_every`` samples and
emits the row at its first instant; a *chunk* is a ``mapaccum`` of ``K`` records:
``chunk_K(S0, Pd[, W]) -> (rows, S_end)``.

The horizon length is a runtime loop count: one library holds the chunk functions
for every ``K`` in :data:`CHUNK_SIZES` (plus ``last``, the row at ``t_final``), and
:func:`slipwmr.engine.run.run_chunks` covers ``n_rec`` records greedily with them,
so every ``t_final`` uses the same compiled code. The arithmetic of a chunk is the
arithmetic of the former whole-horizon call (:func:`horizon_function`, still used by
the bench): results are bit-for-bit the same.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING

import casadi as ca

from slipwmr.engine.compile import BuildInfo, compile_functions
from slipwmr.engine.loop import Backend, _part
from slipwmr.errors import InvalidParameterError

if TYPE_CHECKING:
    from slipwmr.engine.loop import ClosedLoop

UNROLL_MAX = 1
"""Sub-steps up to this count are unrolled into one SX expression; more use a fold.

Measured on the full slip plant: a fold of one RK4 step runs as fast as the unrolled
expression (within noise) and compiles 3x faster, so only substeps == 1 is unrolled."""

VM_UNROLL_INSTRUCTIONS = 20_000
"""VM only: unroll samples into one SX block up to this many instructions."""

CHUNK_SIZES: tuple[int, ...] = (1, 4, 16, 64, 256, 1024)
"""Records per chunk function; a horizon is covered greedily, largest first.

Powers of 4, so a remainder needs at most 3 calls of each smaller size (at most 15
calls besides the full 1024-record chunks). Measured on the turning loop
(``slipwmr turn``, 1001 rows, 10 calls): the same run time as the former
one-call horizon within noise (see /work/notes or the README's engine section)."""

_warned_callback = False


@dataclass(frozen=True)
class Kernels:
    """Pieces of a run: ``q(Pd) -> Q``, ``sample(S, Q[, w]) -> (S_next, Q)``, ``row``.

    Attributes:
        q: hoisted parameter-only quantities.
        sample: ``block`` control samples (controller once per sample, held, RK4).
        row: the recorded row ``[x; xc; xd; u; sig]`` at ``S`` (``row(S, Q[, w])``).
        block: samples per call of ``sample``.
    """

    q: ca.Function
    sample: ca.Function
    row: ca.Function
    block: int


@dataclass(frozen=True)
class Built:
    """The functions one configuration (loop, substeps, record_every, backend) runs.

    Attributes:
        chunks: ``{K: chunk_K}``, ``chunk_K(S0, Pd[, W]) -> (rows (nrow, K), S_end)``.
        last: ``last(S, Pd[, w]) -> row``, the row at the final instant.
        record_every: samples per record.
        info: how the functions were obtained.
    """

    chunks: dict[int, ca.Function]
    last: ca.Function
    record_every: int
    info: BuildInfo


def kernels(loop: ClosedLoop, substeps: int, unroll_block: int = 1, hoist: bool = False,
            unroll_substeps: bool = False) -> Kernels:
    """The building blocks of a run: ``q(Pd) -> Q``, one sample, the recorded row.

    With ``hoist``, every sub-expression that depends on the parameters
    ``Pd = [P; dt]`` alone (``1/m``, ``h/6``, products of Magic Formula
    coefficients, ...) is extracted with ``casadi.extract_parametric`` into
    ``Q = q(Pd)``, computed once per call instead of once per RK4 stage; the
    arithmetic is otherwise unchanged.

    Args:
        loop: the closed loop.
        substeps: RK4 steps per sample.
        unroll_block: samples unrolled into one SX block (the VM's per-call overhead
            is then paid once per block, not once per sample). Loops with a ``w``
            input use blocks of one sample.
        hoist: extract parameter-only work into ``Q`` (else ``Q = Pd``). Measured on
            the full slip plant: 10 % faster in the VM, 4 % slower compiled (the
            longer pass-through vector costs more than the C compiler's own hoisting
            leaves to gain), so :func:`build` hoists for the VM only.
        unroll_substeps: unroll all sub-steps into one SX expression (VM builds;
            compiled builds unroll only up to :data:`UNROLL_MAX`).
    """
    rhs, ctrl, row = loop.canonical()
    nz, nxd, nw, ut = loop.nz, loop.nxd, loop.nw, loop.uses_t
    S = ca.SX.sym("z", loop.ns)
    Pd = ca.SX.sym("Pd", loop.np + 1)
    P, dt = _part(Pd, 0, loop.np), Pd[loop.np]
    w = ca.SX.sym("w", nw)
    z = S if loop.ns == nz else S[:nz]
    xd = _part(S, nz, nz + nxd)
    kk = S[nz + nxd] if ut else ca.SX(0)
    t_k = kk * dt if ut else ca.SX(0)
    # one RK4 step from t_k + j h (symbols: zs, us, xds, ws, tks, jjs)
    zs = S if loop.ns == nz else ca.SX.sym("z", nz)
    us = ca.SX.sym("u", loop.nu)
    xds = ca.SX.sym("xd", nxd)
    tks = ca.SX.sym("tk")
    jjs = ca.SX.sym("j")
    h = dt / substeps
    tj = tks + jjs * h if ut else ca.SX(0)
    k1 = rhs(zs, us, P, xds, w, tj)
    k2 = rhs(zs + h / 2 * k1, us, P, xds, w, tj + h / 2 if ut else tj)
    k3 = rhs(zs + h / 2 * k2, us, P, xds, w, tj + h / 2 if ut else tj)
    k4 = rhs(zs + h * k3, us, P, xds, w, tj + h if ut else tj)
    z_next = zs + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    u_e, xdn_e = ctrl(z, P, xd, w, t_k)
    row_e = row(z, P, xd, w, t_k)
    tail = [xdn_e] + ([kk + 1] if ut else [])
    if substeps <= UNROLL_MAX or unroll_substeps:
        step = ca.Function("rk4", [zs, us, Pd, xds, w, tks, jjs], [z_next])
        zz = z
        for j in range(substeps):
            zz = step(zz, u_e, Pd, xd, w, t_k, j)
        step_e, uses_fold = (zz if loop.ns == nz else ca.vertcat(zz, *tail)), False
    else:
        step_e, uses_fold = z_next, True
    exprs = [step_e, u_e, row_e]
    if uses_fold and loop.ns != nz:
        exprs += [ca.vertcat(*tail), t_k]
    if hoist:
        rets, syms, pars = ca.extract_parametric(exprs, Pd, {"extract_trivial": True})
        Q = ca.vertcat(*syms) if syms else ca.SX(0, 1)
        q_e = ca.vertcat(*pars) if pars else ca.SX(0, 1)
    else:
        rets, Q, q_e = exprs, Pd, Pd
    nq = Q.numel()
    win = [w] if nw else []
    qfun = ca.Function("q", [Pd], [q_e], ["Pd"], ["Q"])
    rowq = ca.Function("row", [S, Q, *win], [rets[2]], ["z", "Q", *(["w"] if nw else [])],
                       ["row"])
    io = (["z", "Q", *(["w"] if nw else [])], ["z_next", "Q_next"])
    if not uses_fold:
        sample = ca.Function("sample", [S, Q, *win], [ca.cse(rets[0]), Q], *io)
        if unroll_block > 1 and not nw:
            zz = S
            for _ in range(unroll_block):
                zz = sample(zz, Q)[0]
            sample = ca.Function("block", [S, Q], [ca.cse(zz), Q], *io)
        else:
            unroll_block = 1
    else:
        held = [us] + ([xds] if nxd else []) + win + ([tks] if ut else [])
        hold = held[0] if len(held) == 1 else ca.vertcat(*held)
        # fold accumulates its first input only (the others are broadcast): the
        # sub-step counter j rides with the state
        zj_in = ca.vertcat(zs, jjs) if ut else zs
        zj_out = ca.vertcat(rets[0], jjs + 1) if ut else rets[0]
        step3 = ca.Function("rk4", [zj_in, hold, Q], [zj_out, hold, Q])
        inner = step3.fold(substeps)
        Sm = ca.MX.sym("z", loop.ns)
        qm = ca.MX.sym("Q", nq)
        wm = [ca.MX.sym("w", nw)] if nw else []
        if loop.ns == nz and len(held) == 1:  # the plain loop: the former graph exactly
            uq = ca.Function("ctrl", [S, Q], [rets[1]])
            zn = inner(Sm, uq(Sm, qm), qm)[0]
            sample = ca.Function("sample", [Sm, qm], [zn, qm], *io)
        else:
            uq = ca.Function("ctrl", [S, Q, *win], [rets[1], *rets[3:]] if len(rets) > 3
                             else [rets[1], ca.SX(0, 1), ca.SX(0, 1)])
            u_m, tail_m, tk_m = uq(Sm, qm, *wm)
            zm = Sm if loop.ns == nz else Sm[:nz]
            hparts = [u_m] + ([Sm[nz : nz + nxd]] if nxd else []) + wm + ([tk_m] if ut else [])
            zj0 = ca.vertcat(zm, 0) if ut else zm
            zn = inner(zj0, ca.vertcat(*hparts), qm)[0]
            zn = zn[:nz] if ut else zn
            sample = ca.Function("sample", [Sm, qm, *wm], [ca.vertcat(zn, tail_m), qm], *io)
        unroll_block = 1
    return Kernels(qfun, sample, rowq, max(unroll_block, 1))


def record_function(loop: ClosedLoop, kern: Kernels, record_every: int) -> ca.Function:
    """One record: ``rec(S, Q[, W]) -> (S after record_every samples, Q, row at S)``.

    ``W`` is ``(nw, record_every)``: the exogenous input of each sample of the record.
    """
    if record_every % kern.block:
        raise InvalidParameterError("record_every must be a multiple of the unrolled block")
    reps = record_every // kern.block
    Sm = ca.MX.sym("z", loop.ns)
    qm = ca.MX.sym("Q", kern.q.numel_out(0))
    if not loop.nw:
        block = kern.sample if reps == 1 else kern.sample.fold(reps)
        rec = ca.Function("rec", [Sm, qm], [block(Sm, qm)[0], qm, kern.row(Sm, qm)])
        if kern.sample.is_a("SXFunction") and reps == 1:
            rec = rec.expand()
        return rec
    Wm = ca.MX.sym("w", loop.nw, record_every)
    if reps == 1:
        Sn = kern.sample(Sm, qm, Wm)[0]
    else:
        Sn = kern.sample.mapaccum("blk", reps, [0, 1], [0, 1])(Sm, qm, Wm)[0][:, -1]
    return ca.Function("rec", [Sm, qm, Wm], [Sn, qm, kern.row(Sm, qm, Wm[:, 0])])


def chunk_function(loop: ClosedLoop, kern: Kernels, rec: ca.Function, K: int, name: str
                   ) -> ca.Function:
    """``K`` records: ``(z0, Pd[, w]) -> (rows (nrow, K), z_end)``."""
    acc = rec.mapaccum("acc", K, [0, 1], [0, 1])
    S0 = ca.MX.sym("z0", loop.ns)
    Pd = ca.MX.sym("Pd", loop.np + 1)
    Q = kern.q(Pd)
    if loop.nw:
        W = ca.MX.sym("w", loop.nw, K * (rec.size2_in(2)))
        Ss, _, rows = acc(S0, Q, W)
        ins, names = [S0, Pd, W], ["z0", "Pd", "w"]
    else:
        Ss, _, rows = acc(S0, Q)
        ins, names = [S0, Pd], ["z0", "Pd"]
    return ca.Function(name, ins, [rows, Ss[:, -1]], names, ["rows", "z_end"])


def last_function(loop: ClosedLoop, kern: Kernels, name: str) -> ca.Function:
    """The row at a state: ``(z, Pd[, w]) -> row``."""
    S = ca.MX.sym("z", loop.ns)
    Pd = ca.MX.sym("Pd", loop.np + 1)
    wm = [ca.MX.sym("w", loop.nw)] if loop.nw else []
    return ca.Function(name, [S, Pd, *wm], [kern.row(S, kern.q(Pd), *wm)],
                       ["z", "Pd", *(["w"] if loop.nw else [])], ["row"])


def horizon_function(loop: ClosedLoop, kern: Kernels, n_rec: int, record_every: int,
                     name: str = "slipwmr_horizon") -> ca.Function:
    """A whole run as one call: ``(z0, Pd[, w]) -> rows`` of shape ``(nrow, n_rec + 1)``.

    Column ``k`` is the row at ``t = k * record_every * dt``. ``Q = q(Pd)`` is
    computed once; an inner fold runs the samples between two records, an outer
    mapaccum records one row per block. ``w`` (loops with a ``w`` input) is
    ``(nw, n_rec * record_every + 1)``. The engine runs chunks of this graph
    (:func:`chunk_function`); the bench compiles it whole.
    """
    rec = record_function(loop, kern, record_every)
    acc = rec.mapaccum("acc", n_rec, [0, 1], [0, 1])
    z0 = ca.MX.sym("z0", loop.ns)
    Pd = ca.MX.sym("Pd", loop.np + 1)
    Q = kern.q(Pd)
    if loop.nw:
        W = ca.MX.sym("w", loop.nw, n_rec * record_every + 1)
        zs, _, rows = acc(z0, Q, W[:, : n_rec * record_every])
        last = kern.row(zs[:, -1], Q, W[:, -1])
        return ca.Function(name, [z0, Pd, W], [ca.horzcat(rows, last)], ["z0", "Pd", "w"],
                           ["rows"])
    zs, _, rows = acc(z0, Q)
    last = kern.row(zs[:, -1], Q)
    return ca.Function(name, [z0, Pd], [ca.horzcat(rows, last)], ["z0", "Pd"], ["rows"])


def vm_sample_kernels(loop: ClosedLoop, substeps: int) -> tuple[Kernels, bool]:
    """The VM's one-sample kernels (hoisted) and whether the sub-steps are unrolled.

    Sub-steps are unrolled into one SX graph when it stays within
    :data:`VM_UNROLL_INSTRUCTIONS`; :func:`build` then unrolls whole samples too.
    """
    k1 = kernels(loop, 1, hoist=True)
    unroll = substeps * k1.sample.n_instructions() <= VM_UNROLL_INSTRUCTIONS
    return kernels(loop, substeps, hoist=True, unroll_substeps=unroll), unroll


def _chunk_set(loop: ClosedLoop, kern: Kernels, record_every: int, prefix: str
               ) -> list[ca.Function]:
    rec = record_function(loop, kern, record_every)
    fs = [chunk_function(loop, kern, rec, K, f"{prefix}_chunk{K}") for K in CHUNK_SIZES]
    return [*fs, last_function(loop, kern, f"{prefix}_last")]


def build(loop: ClosedLoop, substeps: int, record_every: int, backend: Backend = "auto"
          ) -> tuple[Built, BuildInfo]:
    """The (possibly compiled) chunk functions of a configuration, memoised on ``loop``.

    The compiled graph folds single samples (small C, fast compile); the VM graph
    unrolls up to :data:`VM_UNROLL_INSTRUCTIONS` instructions of samples per block.
    A loop that calls a ``casadi.Callback`` cannot be compiled: ``"compiled"`` is
    refused, ``"auto"`` runs the VM and says so once.

    Raises:
        InvalidParameterError: ``backend="compiled"`` for a loop with a callback.
    """
    global _warned_callback
    key = (substeps, record_every, backend)
    if key in loop._cache:
        b = loop._cache[key]
        return b, b.info
    if substeps < 1:
        raise InvalidParameterError(f"substeps must be >= 1, got {substeps}")
    t0 = time.perf_counter()
    if loop.callbacks and backend != "vm":
        why = (f"loop {loop.name!r} calls casadi.Callback {', '.join(loop.callbacks)}, which "
               "cannot be code-generated (it calls back into Python)")
        if backend == "compiled":
            raise InvalidParameterError(f"{why}: use backend='vm' (or 'auto')")
        if not _warned_callback:
            warnings.warn(f"slipwmr: {why}; running the CasADi VM for it", RuntimeWarning,
                          stacklevel=4)
            _warned_callback = True
        backend = "vm"
    if backend != "vm":
        fs = _chunk_set(loop, kernels(loop, substeps), record_every, "slipwmr")
        got, info = compile_functions(fs, require=backend == "compiled", name="slipwmr_chunks")
        if info.backend == "compiled":
            b = Built({K: f for K, f in zip(CHUNK_SIZES, got, strict=False)}, got[-1],
                      record_every, info)
            loop._cache[key] = b
            return b, info
    # VM: unroll sub-steps, then whole samples, up to VM_UNROLL_INSTRUCTIONS per block
    k1, unroll = vm_sample_kernels(loop, substeps)
    per = k1.sample.n_instructions() if k1.sample.is_a("SXFunction") else 0
    blk = 1
    if per and not loop.nw:
        blk = max(c for c in range(1, record_every + 1)
                  if record_every % c == 0 and (c == 1 or c * per <= VM_UNROLL_INSTRUCTIONS))
    kern = kernels(loop, substeps, blk, hoist=True, unroll_substeps=unroll) if blk > 1 else k1
    fs = _chunk_set(loop, kern, record_every, "slipwmr")
    info = BuildInfo("vm", None, False, time.perf_counter() - t0)
    b = Built(dict(zip(CHUNK_SIZES, fs, strict=False)), fs[-1], record_every, info)
    loop._cache[key] = b
    return b, info
