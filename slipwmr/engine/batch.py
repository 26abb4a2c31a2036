"""Many runs at once: broadcasting, threads, progress, early stopping."""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Mapping, Sequence
from typing import Any, Literal, TypeAlias

import numpy as np
from numpy.typing import ArrayLike, NDArray

from slipwmr.engine.loop import Backend, ClosedLoop
from slipwmr.engine.run import (
    StopFn,
    _bounds_index,
    _grid,
    _initial,
    _Mapper,
    _raise_divergence,
    _results,
    _times,
    check_limits,
    run_chunks,
)
from slipwmr.errors import InvalidParameterError
from slipwmr.results import BatchResult

Params: TypeAlias = Mapping[str, Any] | ArrayLike | Sequence[Mapping[str, Any]] | None


def _param_rows(loop: ClosedLoop, p: Params) -> NDArray[np.float64]:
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
        p = {next(iter(loop.params)): p}
    per: dict[str, NDArray[np.float64]] = {}
    for nm, v in p.items():
        r, c = loop.params.get(nm, (1, 1))
        if isinstance(v, Mapping) and nm in loop.param_labels:  # by label, all runs
            per[nm] = np.asarray(loop._by_label(nm, v))[None, :]
            continue
        try:
            a = np.asarray(v, dtype=float)
        except (TypeError, ValueError) as e:
            raise InvalidParameterError(f"parameter input {nm!r}: not numbers: {e}") from None
        per[nm] = a.reshape(1, -1) if a.size == r * c else a.reshape(a.shape[0], -1)
    n = max(a.shape[0] for a in per.values())
    for nm, a in per.items():
        if a.shape[0] not in (1, n):
            raise InvalidParameterError(f"parameter {nm!r} has {a.shape[0]} runs, others {n}")
    return np.stack([loop.pack_params({nm: a[j % a.shape[0]] for nm, a in per.items()})
                     for j in range(n)])


def _rows_of(a: ArrayLike | None, n: int, what: str) -> NDArray[np.float64]:
    if a is None or n == 0:
        return np.zeros((1, n))
    try:
        return np.asarray(a, dtype=float).reshape(-1, n)
    except (TypeError, ValueError) as e:
        raise InvalidParameterError(f"{what}: {e}") from None


def _broadcast_runs(
    loop: ClosedLoop,
    x0: ArrayLike,
    xc0: ArrayLike | None,
    xd0: ArrayLike | None,
    p: Params,
    single: bool,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Carried initial states ``(n, ns)`` and parameter vectors ``(n, np)``."""
    if single:
        packed = loop.pack_params(p)  # type: ignore[arg-type]
        return _initial(loop, x0, xc0, xd0)[None, :], packed[None, :]
    X = _rows_of(x0, loop.nx, "x0")
    XC = _rows_of(xc0, loop.nxc, "xc0")
    XD = _rows_of(xd0, loop.nxd, "xd0")
    Ps = _param_rows(loop, p)
    n = max(X.shape[0], XC.shape[0], XD.shape[0], Ps.shape[0])
    for nm, a in (("x0", X), ("xc0", XC), ("xd0", XD), ("p", Ps)):
        if a.shape[0] not in (1, n):
            raise InvalidParameterError(f"{nm} has {a.shape[0]} runs, others have {n}")
    parts = [np.broadcast_to(a, (n, a.shape[1])) for a in (X, XC, XD)]
    parts.append(np.zeros((n, int(loop.uses_t))))
    return np.concatenate(parts, axis=1), np.broadcast_to(Ps, (n, loop.np)).copy()


def _exogenous(loop: ClosedLoop, w: ArrayLike | None, n_runs: int, n_samples: int,
               single: bool) -> NDArray[np.float64] | None:
    """``w`` as ``(runs or 1, rows, nw)`` with ``rows`` = ``n_samples`` or one more."""
    if not loop.nw:
        if w is not None:
            raise InvalidParameterError("w given, but no function of the loop has an input 'w'")
        return None
    if w is None:
        raise InvalidParameterError(
            f"the loop reads a per-sample input 'w' ({loop.nw} entries): pass w=, an array "
            f"({n_samples}, {loop.nw}) (one row per sample)"
        )
    try:
        a = np.asarray(w, dtype=float)
    except (TypeError, ValueError) as e:
        raise InvalidParameterError(f"w: {e}") from None
    if a.ndim == 1 and loop.nw == 1:
        a = a[:, None]
    if a.ndim == 2:
        a = a[None]
    if a.ndim != 3 or a.shape[2] != loop.nw or a.shape[1] not in (n_samples, n_samples + 1):
        raise InvalidParameterError(
            f"w has shape {np.shape(w)}; expected ({n_samples}, {loop.nw}) (shared) or "
            f"(runs, {n_samples}, {loop.nw}): one row per sample (optionally one more for "
            "the row at t_final)"
        )
    if (n_runs > 1 and a.shape[0] not in (1, n_runs)) or (single and a.shape[0] != 1):
        raise InvalidParameterError(f"w has {a.shape[0]} runs, the batch has {n_runs}")
    return a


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
    p: Params,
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
    xd0: ArrayLike | None = None,
    w: ArrayLike | None = None,
    stop: StopFn | None = None,
    _single: bool = False,
) -> BatchResult:
    """Run many closed loops (initial states and/or parameter sets) in parallel.

    Runs are broadcast: ``x0`` of shape ``(n, nx)`` or ``(nx,)``, ``xc0`` and
    ``xd0`` likewise, ``p`` a list of parameter dicts, a dict whose values have a
    leading run axis, or one parameter set for all runs. The chunk functions are
    mapped with ``casadi.Function.map(m, "thread", n_threads)`` over the active
    runs; a progress line is written to stderr for long batches when it is a
    terminal (the runs then go in groups).

    Args:
        loop, x0, xc0, p, t_final, dt_control, substeps, record_every, bounds,
            backend, xd0: as for :func:`simulate`.
        n_threads: worker threads; default ``os.cpu_count()``.
        on_divergence: ``"truncate"`` (default: diverged runs come back truncated
            with ``divergence`` set) or ``"raise"`` (the first diverged run raises).
        progress: force the progress line on/off; default: stderr is a terminal
            and the batch has more than ``4 * n_threads`` runs.
        w: per-sample exogenous input, ``(runs, n_samples, nw)`` or shared
            ``(n_samples, nw)`` (see :func:`simulate`).
        stop: ``stop(t, rows) -> finished``, called after each chunk of the horizon
            with the row times so far ``(n,)`` and ``rows`` ``(active_runs, n, nrow)``
            (columns ``x, xc, xd, u, sig`` as in :attr:`ClosedLoop.columns` without
            ``t``; the runs still going, in run order, of the current group); returns
            a bool per active run. Finished runs are not integrated further: their
            results end after the chunk, with ``meta["stopped_early_at_s"]``.

    Returns:
        A :class:`~slipwmr.results.BatchResult`: one :class:`SimResult` per run, in run
        order (views of one array; index or iterate it), stacked on demand into
        ``(runs, samples, columns)`` arrays with a validity mask, ``to_xarray()``,
        ``to_dataframe()``.

    Raises:
        DivergenceError: with ``on_divergence="raise"``.
        InvalidParameterError: inconsistent sizes, grid or parameters, or a batch
            that cannot fit (steps, memory).
    """
    n_samples, n_rec = _grid(t_final, dt_control, record_every)
    if int(substeps) != substeps or substeps < 1:
        raise InvalidParameterError(f"substeps must be an integer >= 1, got {substeps}")
    substeps, record_every = int(substeps), int(record_every)
    bidx = _bounds_index(loop, bounds)
    S0, P = _broadcast_runs(loop, x0, xc0, xd0, p, _single)
    n = S0.shape[0]
    W = _exogenous(loop, w, n, n_samples, _single)
    if W is not None and W.shape[0] > n:  # the runs come from w alone
        n = W.shape[0]
        S0, P = np.repeat(S0, n, axis=0), np.repeat(P, n, axis=0)
    est = check_limits(loop, n, n_samples, substeps, n_rec,
                       extra_bytes=0 if stop is None else (n_rec + 1) * loop.nrow * 8 * n)
    Pd = np.concatenate([P, np.full((n, 1), float(dt_control))], axis=1)
    t_build = time.perf_counter()
    built, info = loop.build(substeps, record_every, backend)
    t_run = time.perf_counter()
    t = _times(n_rec, record_every, dt_control)
    meta: dict[str, Any] = {"loop": loop.name, "dt_control": dt_control,
                            "substeps": substeps, "record_every": record_every,
                            "samples": n_samples, "steps": n_samples * substeps,
                            "backend": info.backend, "build_s": t_run - t_build,
                            "runs_in_call": n, "memory_estimate_bytes": est["bytes_needed"]}
    buf = np.empty((n, n_rec + 1, loop.nrow))
    threads = n_threads or os.cpu_count() or 1
    show = progress if progress is not None else (sys.stderr.isatty() and n > 4 * threads)
    group = n if not show or n == 1 else max(threads, min(n, 4 * threads, -(-n // 20)))
    bar = _Progress(n, bool(show) and n > 1)
    mapper = _Mapper(built, threads)
    ends = []
    for s in range(0, n, group):
        e = min(n, s + group)
        Wg = None if W is None else (W if W.shape[0] == 1 else W[s:e])
        ends += run_chunks(loop, built, S0[s:e], Pd[s:e], Wg, n_rec, t, buf[s:e], bidx,
                           threads=threads, stop=stop, mapper=mapper)
        bar.update(e)
    meta["wall_time_s"] = time.perf_counter() - t_run  # evaluation of all runs in the call
    metas = [dict(meta, params=loop.unpack_params(P[j])) for j in range(n)]
    results = _results(loop, buf, t, ends, metas)
    if on_divergence == "raise":
        for j, res in enumerate(results):
            if res.divergence is not None:
                _raise_divergence(res, None if _single else j)
    return BatchResult(results)
