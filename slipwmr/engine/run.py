"""Running a closed loop: the time grid, limits, the chunked runtime, results.

A run is a sequence of calls of the configuration's chunk functions
(:mod:`.kernels`), each carrying the state on from the previous one; the recorded
rows are streamed chunk by chunk into one preallocated ``(runs, rows, nrow)`` array,
and the results are views of it. After every chunk the new rows are checked:
a run whose rows turn non-finite or leave their bounds is finished there (its result
is truncated before the first bad row) and is not integrated further, and an
optional ``stop`` callable may finish runs early.

Before anything runs, the work asked for is checked against :data:`MAX_STEPS` and
the memory it needs against the machine's (:func:`memory_available`,
:data:`MEMORY_LIMIT_BYTES`): a run that cannot fit is refused with the numbers.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from slipwmr.engine.kernels import CHUNK_SIZES, Built
from slipwmr.engine.loop import Backend, ClosedLoop
from slipwmr.errors import DivergenceError, InvalidParameterError, SlipwmrError
from slipwmr.results import Divergence, SimResult

StopFn = Callable[[NDArray[np.float64], NDArray[np.float64]], ArrayLike]
"""``stop(t, rows) -> finished`` (see :func:`slipwmr.engine.simulate_batch`)."""

MAX_STEPS: int = 10**10
"""Most RK4 steps one run may ask for (samples x substeps).

The compiled full slip plant takes ~0.65 us per RK4 step (``slipwmr turn``: 1e5
steps in 65 ms), so 1e10 steps is about 2 hours of one core per run: anything beyond
is a typo (``dt = 1e-9`` over 200 s asks for 2e11 samples), not a simulation."""

MEMORY_LIMIT_BYTES: int | None = None
"""Memory a call may plan to use; ``None``: :data:`MEMORY_FRACTION` of what is free."""

MEMORY_FRACTION = 0.8
"""Share of the machine's available memory a call may plan to use."""

CHUNK_BYTES = 64 * 2**20
"""Working-buffer budget of one chunk call (all its runs): caps the records per call."""


def _fmt(v: float) -> str:
    """A number readable in a message: ``1e+300``, not 300 digits."""
    return f"{float(v):.4g}"


def memory_available() -> int:
    """Bytes of memory available to a new allocation (``MemAvailable``), or total RAM."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (OSError, ValueError, AttributeError):
        return 2**62


def memory_limit() -> int:
    """Bytes a call may plan to use: the module limit, capped by the free memory."""
    free = int(MEMORY_FRACTION * memory_available())
    return free if MEMORY_LIMIT_BYTES is None else min(int(MEMORY_LIMIT_BYTES), free)


def _grid(t_final: float, dt_control: float, record_every: int) -> tuple[int, int]:
    """``(samples, records)`` of a horizon; refuses a grid that is not whole."""
    try:
        t_final, dt_control = float(t_final), float(dt_control)
    except (TypeError, ValueError):
        raise InvalidParameterError(
            f"t_final and dt_control must be numbers, got {t_final!r}, {dt_control!r}"
        ) from None
    if not (dt_control > 0 and math.isfinite(dt_control)):
        raise InvalidParameterError(f"dt_control must be positive, got {_fmt(dt_control)}")
    if not (t_final > 0 and math.isfinite(t_final)):
        raise InvalidParameterError(f"t_final must be positive and finite, got {_fmt(t_final)}")
    if int(record_every) != record_every or record_every < 1:
        raise InvalidParameterError(f"record_every must be an integer >= 1, got {record_every}")
    ratio = t_final / dt_control
    if not ratio < 2.0**53:
        raise InvalidParameterError(
            f"t_final / dt_control = {_fmt(ratio)} samples (t_final = {_fmt(t_final)} s, "
            f"dt_control = {_fmt(dt_control)} s): more than the {MAX_STEPS:.0e} steps a run "
            "may take"
        )
    n = round(ratio)
    if n < 1 or abs(n * dt_control - t_final) > 1e-9 * max(1.0, abs(t_final)):
        raise InvalidParameterError(
            f"t_final = {_fmt(t_final)} is not a positive multiple of dt_control = "
            f"{_fmt(dt_control)}"
        )
    if n % record_every:
        raise InvalidParameterError(
            f"{n} samples are not a multiple of record_every = {record_every}"
        )
    return n, n // int(record_every)


def check_limits(loop: ClosedLoop, n_runs: int, n_samples: int, substeps: int, n_rec: int,
                 extra_bytes: int = 0) -> dict[str, float]:
    """Refuse a call whose steps or memory cannot fit; return the estimate.

    Memory: the recorded rows (``(n_rec + 1) x nrow x 8`` bytes per run) plus the
    chunk working buffers (:data:`CHUNK_BYTES` at most) and ``extra_bytes``.

    Raises:
        InvalidParameterError: more than :data:`MAX_STEPS` RK4 steps per run, or
            more memory than :func:`memory_limit`; the message has the numbers.
    """
    steps = n_samples * substeps
    if steps > MAX_STEPS:
        raise InvalidParameterError(
            f"the run asks for {_fmt(steps)} RK4 steps ({_fmt(n_samples)} samples x "
            f"{substeps} substeps); the limit is {_fmt(MAX_STEPS)} per run "
            "(slipwmr.engine.MAX_STEPS): use a coarser dt_control or a shorter t_final"
        )
    rows = n_rec + 1
    rec_bytes = float(rows) * (loop.nrow + 1) * 8 * n_runs
    work = min(float(CHUNK_BYTES), 3.0 * n_runs * max(CHUNK_SIZES) * loop.nrow * 8)
    need = rec_bytes + work + extra_bytes
    limit = memory_limit()
    if need > limit:
        which = ("slipwmr.engine.MEMORY_LIMIT_BYTES" if MEMORY_LIMIT_BYTES is not None
                 and MEMORY_LIMIT_BYTES < MEMORY_FRACTION * memory_available()
                 else f"{MEMORY_FRACTION:.0%} of the available memory")
        raise InvalidParameterError(
            f"the run needs {need / 2**30:.3g} GiB ({_fmt(rows)} recorded rows x "
            f"{loop.nrow + 1} columns x 8 bytes x {n_runs} run{'s' * (n_runs != 1)}, plus "
            f"working buffers; {_fmt(steps)} RK4 steps per run) but {limit / 2**30:.3g} GiB "
            f"may be used ({which}; {memory_available() / 2**30:.3g} GiB available): record "
            "fewer rows (a larger record_every), fewer runs or a shorter t_final"
        )
    return {"bytes_needed": need, "bytes_limit": float(limit), "rows": float(rows),
            "steps_per_run": float(steps)}


def _times(n_rec: int, record_every: int, dt_control: float) -> NDArray[np.float64]:
    return np.arange(n_rec + 1, dtype=np.float64) * float(record_every * dt_control)


def _bounds_index(
    loop: ClosedLoop, bounds: Mapping[str, tuple[float, float]] | None
) -> list[tuple[int, float, float, str]]:
    out = []
    names = [n for g in ("x", "xc", "xd", "u", "sig") for n in loop.labels[g]]
    for nm, (lo, hi) in (bounds or {}).items():
        if nm not in names:
            raise InvalidParameterError(f"bound on unknown column {nm!r}")
        out.append((names.index(nm), float(lo), float(hi), nm))
    return out


def _first_bad(rows: NDArray[np.float64], bidx: list[tuple[int, float, float, str]]
               ) -> tuple[int, str]:
    """Index of the first bad row of ``rows`` ``(n, nrow)`` and why (``n``, "" if none)."""
    bad = ~np.isfinite(rows).all(axis=1)
    first, reason = (int(np.argmax(bad)), "non-finite") if bad.any() else (bad.size, "")
    for i, lo, hi, nm in bidx:  # the earliest row out of any bound (finite rows only)
        with np.errstate(invalid="ignore"):
            out = ~((rows[:first, i] >= lo) & (rows[:first, i] <= hi))
        if out.any():
            first, reason = int(np.argmax(out)), f"bound {nm}"
    return first, reason


def _any_bad(rows: NDArray[np.float64], bidx: list[tuple[int, float, float, str]]
             ) -> NDArray[np.bool_]:
    """Per run of ``rows`` ``(m, n, nrow)``: does it hold a bad row?"""
    bad = ~np.isfinite(rows).all(axis=(1, 2))
    for i, lo, hi, _ in bidx:
        with np.errstate(invalid="ignore"):
            bad |= ~((rows[:, :, i] >= lo) & (rows[:, :, i] <= hi)).all(axis=1)
    return bad


def _results(loop: ClosedLoop, buf: NDArray[np.float64], t: NDArray[np.float64],
             ends: Sequence[tuple[int, Divergence | None, float | None]],
             metas: Sequence[dict[str, Any]]) -> list[SimResult]:
    """Results as views of ``buf`` ``(runs, rows, nrow)``, each ending where it ended."""
    a, b, c, d = loop.nx, loop.nz, loop.nz + loop.nxd, loop.nz + loop.nxd + loop.nu
    out = []
    meanings = loop.meanings()
    for j, (k, div, stopped) in enumerate(ends):
        rows = buf[j, :k]
        meta = dict(metas[j])
        if stopped is not None:
            meta["stopped_early_at_s"] = stopped
        if meanings:
            meta["docs"] = meanings
        out.append(SimResult(
            t=t[:k], x=rows[:, :a], xc=rows[:, a:b], xd=rows[:, b:c], u=rows[:, c:d],
            sig=rows[:, d:], names=loop.labels, units=loop.units, meta=meta, divergence=div,
        ))
    return out


def _to_result(loop: ClosedLoop, rows: NDArray[np.float64], t: NDArray[np.float64],
               bidx: list[tuple[int, float, float, str]], meta: dict[str, Any]) -> SimResult:
    """Rows ``(nrow, n)`` of a whole run -> result, truncated before the first bad row."""
    r = np.ascontiguousarray(rows.T)
    k, reason = _first_bad(r, bidx)
    div = Divergence(float(t[k]), r[k, : loop.nz].copy(), reason) if k < r.shape[0] else None
    return _results(loop, r[None], t, [(k, div, None)], [meta])[0]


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


def _call(f: ca.Function, args: Sequence[NDArray[np.float64]],
          outs: Sequence[NDArray[np.float64]]) -> None:
    """Evaluate ``f`` on C-contiguous arrays without DM conversions.

    CasADi's ``FunctionBuffer`` reads and writes column-major memory directly; a
    C-ordered ``(cols, rows)`` array is exactly that.
    """
    buf, trigger = f.buffer()
    # casadi's stubs say (i, buffer, size); the binding takes (i, buffer) and checks size
    for i, a in enumerate(args):
        buf.set_arg(i, memoryview(a))  # type: ignore[call-arg, arg-type]
    for i, o in enumerate(outs):
        buf.set_res(i, memoryview(o))  # type: ignore[call-arg, arg-type]
    trigger()
    if buf.ret() != 0:
        raise SlipwmrError(f"evaluation of {f.name()!r} failed (return code {buf.ret()})")


class _Mapper:
    """Chunk functions mapped over ``m`` runs (``"thread"``), memoised by ``(K, m)``."""

    def __init__(self, built: Built, threads: int) -> None:
        self.built, self.threads = built, threads
        self.maps: dict[tuple[int, int], ca.Function] = {}

    def get(self, K: int | None, m: int) -> ca.Function:
        f = self.built.last if K is None else self.built.chunks[K]
        if m == 1:
            return f
        key = (-1 if K is None else K, m)
        if key not in self.maps:
            self.maps[key] = f.map(m, "thread", min(self.threads, m))
        return self.maps[key]


def _w_slice(W: NDArray[np.float64] | None, runs: NDArray[np.intp], s0: int, s1: int,
             nw: int) -> list[NDArray[np.float64]]:
    """Exogenous input rows ``[s0, s1)`` of the given runs, ``(m, s1 - s0, nw)``."""
    if W is None:
        return []
    n = W.shape[1]
    idx = np.minimum(np.arange(s0, s1), n - 1)  # past the last row: the last row, held
    if W.shape[0] == 1:
        part = np.broadcast_to(W[0, idx], (runs.size, s1 - s0, nw))
    else:
        part = W[runs][:, idx]
    return [np.ascontiguousarray(part)]


def run_chunks(
    loop: ClosedLoop,
    built: Built,
    S0: NDArray[np.float64],
    Pd: NDArray[np.float64],
    W: NDArray[np.float64] | None,
    n_rec: int,
    t: NDArray[np.float64],
    buf: NDArray[np.float64],
    bidx: list[tuple[int, float, float, str]],
    *,
    threads: int = 1,
    stop: StopFn | None = None,
    mapper: _Mapper | None = None,
) -> list[tuple[int, Divergence | None, float | None]]:
    """Run ``m`` runs chunk by chunk, streaming rows into ``buf`` ``(m, n_rec + 1, nrow)``.

    Args:
        loop, built: the loop and its chunk functions.
        S0: carried initial states ``(m, ns)``.
        Pd: ``[P; dt]`` per run, ``(m, np + 1)``.
        W: exogenous inputs ``(m or 1, n_samples[+1], nw)`` or ``None``.
        n_rec: records (the last row, at ``n_rec``, comes from ``built.last``).
        t: the row times ``(n_rec + 1,)``.
        buf: the destination.
        bidx: bounds (see :func:`_bounds_index`).
        threads: worker threads of the mapped calls.
        stop: ``stop(t, rows) -> finished`` after each chunk (see :func:`simulate_batch`).
        mapper: memoised mapped functions (shared by the groups of one batch).

    Returns:
        Per run: ``(rows kept, divergence or None, stopped-early time or None)``.
    """
    m = S0.shape[0]
    nrow, ns, re = loop.nrow, loop.ns, built.record_every
    mp = mapper or _Mapper(built, threads)
    ends: list[tuple[int, Divergence | None, float | None] | None] = [None] * m
    active = np.arange(m)
    S = np.ascontiguousarray(S0, dtype=float)
    P = np.ascontiguousarray(Pd, dtype=float)
    r0 = 0
    kmax = max(1, CHUNK_BYTES // max(1, 3 * m * nrow * 8))
    while active.size:
        ma = active.size
        left = n_rec - r0
        if left > 0:
            K = max([k for k in CHUNK_SIZES if k <= min(left, kmax)] or [1])
            rows = np.empty((ma, K, nrow))
            z_end = np.empty((ma, ns))
            w = _w_slice(W, active, r0 * re, (r0 + K) * re, loop.nw)
            _call(mp.get(K, ma), [S, P, *w], [rows, z_end])
        else:  # the row at t_final
            K = 1
            rows = np.empty((ma, 1, nrow))
            w = _w_slice(W, active, r0 * re, r0 * re + 1, loop.nw)
            _call(mp.get(None, ma), [S, P, *[a[:, 0] for a in w]], [rows[:, 0]])
            z_end = S
        buf[active, r0 : r0 + K] = rows
        keep = np.ones(ma, dtype=bool)
        for i in np.nonzero(_any_bad(rows, bidx))[0]:
            k, reason = _first_bad(rows[i], bidx)
            j = int(active[i])
            ends[j] = (r0 + k, Divergence(float(t[r0 + k]), rows[i, k, : loop.nz].copy(),
                                          reason), None)
            keep[i] = False
        r1 = r0 + K
        if stop is not None and keep.any():
            live = active[keep]
            view = buf[:, :r1] if live.size == m else buf[live, :r1]
            done = np.asarray(stop(t[:r1], view), dtype=bool).reshape(-1)
            if done.shape != (live.size,):
                raise InvalidParameterError(
                    f"stop returned {done.shape[0]} flags for {live.size} active runs"
                )
            pos = np.nonzero(keep)[0]
            for i_live in np.nonzero(done)[0]:
                ends[int(live[i_live])] = (r1, None,
                                           float(t[r1 - 1]) if r1 < n_rec + 1 else None)
                keep[pos[i_live]] = False
        if r1 == n_rec + 1:
            for j in active[keep]:
                ends[int(j)] = (n_rec + 1, None, None)
            break
        active = active[keep]
        S = np.ascontiguousarray(z_end[keep])
        P = np.ascontiguousarray(P[keep])
        r0 = r1
    return [e if e is not None else (n_rec + 1, None, None) for e in ends]


def _initial(loop: ClosedLoop, x0: ArrayLike, xc0: ArrayLike | None,
             xd0: ArrayLike | None = None) -> NDArray[np.float64]:
    """The carried initial state ``[x; xc; xd; k = 0]`` of one run."""
    x = np.asarray(x0, dtype=float).ravel()
    xc = np.zeros(loop.nxc) if xc0 is None else np.asarray(xc0, dtype=float).ravel()
    xd = np.zeros(loop.nxd) if xd0 is None else np.asarray(xd0, dtype=float).ravel()
    if x.size != loop.nx or xc.size != loop.nxc or xd.size != loop.nxd:
        raise InvalidParameterError(
            f"initial state sizes x {x.size}, xc {xc.size}, xd {xd.size}; expected "
            f"{loop.nx}, {loop.nxc}, {loop.nxd}"
        )
    return np.concatenate([x, xc, xd, np.zeros(int(loop.uses_t))])


def simulate(
    loop: ClosedLoop,
    x0: ArrayLike,
    xc0: ArrayLike | None,
    p: Mapping[str, Any] | ArrayLike | None,
    t_final: float,
    dt_control: float,
    substeps: int,
    record_every: int = 1,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    *,
    backend: Backend = "auto",
    on_divergence: Literal["raise", "truncate"] = "raise",
    xd0: ArrayLike | None = None,
    w: ArrayLike | None = None,
) -> SimResult:
    """Run one sampled-data closed loop over ``[0, t_final]``.

    The run is a few calls of compiled chunk functions (one library per loop,
    ``substeps`` and ``record_every``, whatever ``t_final``).

    Args:
        loop: the closed loop.
        x0: initial plant state.
        xc0: initial controller state (``None``: zeros).
        p: parameter inputs by name (see :meth:`ClosedLoop.pack_params`).
        t_final: horizon [s], a multiple of ``dt_control * record_every``.
        dt_control: control period [s]; the controller output is held over it.
        substeps: RK4 steps per control period.
        record_every: record one row every this many samples.
        bounds: ``{column: (lo, hi)}`` on any x, xc, xd, u or sig column; leaving
            them counts as divergence. Bounds and finiteness are checked on the
            recorded rows, so an excursion that starts and ends between two records
            is not seen (non-finite values propagate, so those always are); use
            ``record_every=1`` for strict bounds.
        backend: ``"compiled"`` (raise without a compiler), ``"vm"`` or ``"auto"``.
        on_divergence: ``"raise"`` or ``"truncate"`` (return the truncated result
            with :attr:`SimResult.divergence` set).
        xd0: initial discrete controller state (``None``: zeros).
        w: per-sample exogenous input, ``(n_samples, nw)``: sample ``k`` sees row
            ``k``; the row recorded at ``t_final`` sees row ``n_samples`` when ``w``
            has ``n_samples + 1`` rows, else the last row (held).

    Returns:
        The recorded rows at ``t = 0, record_every * dt, ..., t_final``.

    Raises:
        DivergenceError: a row is non-finite or out of bounds (``partial`` holds
            the rows before it; no non-finite row is ever kept).
        InvalidParameterError: inconsistent sizes, grid or parameters, or a run
            that cannot fit (steps, memory).
    """
    from slipwmr.engine.batch import simulate_batch

    return simulate_batch(
        loop, x0, xc0, p, t_final, dt_control, substeps, record_every, bounds,
        backend=backend, on_divergence=on_divergence, progress=False, xd0=xd0, w=w,
        _single=True,
    )[0]
