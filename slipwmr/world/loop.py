"""Run a :class:`~slipwmr.world.blocks.WorldLoop` over a horizon in one compiled call.

The horizon Function is a ``mapaccum`` over recorded rows of a ``fold`` over the ticks
between rows, the same shape as :mod:`slipwmr.engine`'s horizon, with the contract's roles
``xd`` (discrete state, updated at every tick) and ``w`` (one noise row per tick). It is
compiled with :func:`slipwmr.engine.compile_function` (on-disk cache) and called once.

Note:
    (world) Until the engine itself accepts ``t``, ``xd`` and ``w`` (helper A's branch),
    this module is the runner of the robot world; the tick Function has exactly the
    contract's ``controller(x, xd, w, t) -> (u, xd_next)`` shape, so moving it onto the
    engine is a change of caller, not of the loop.
"""

from __future__ import annotations

import hashlib
import math
import time
from collections.abc import Mapping
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from slipwmr.errors import InvalidParameterError
from slipwmr.results import Divergence, SimResult
from slipwmr.world.blocks import WorldLoop

MAX_TICKS = 50_000_000


_HORIZONS: dict[tuple[str, int, int], ca.Function] = {}


def structure_key(loop: WorldLoop) -> str:
    """Hash of the loop's tick and row Functions: equal for loops that differ only in
    parameters and initial states (those are inputs), so they share one compiled horizon."""
    h = hashlib.sha256()
    for f in (loop.tick, loop.rows):
        h.update(f.serialize().encode())
    h.update(f"{loop.ts!r}/{loop.substeps}".encode())
    return h.hexdigest()


def _horizon(loop: WorldLoop, record_every: int, n_rows: int) -> ca.Function:
    """The compiled horizon of ``loop`` (kept per structure, rows and ticks per row)."""
    key = (structure_key(loop), record_every, n_rows)
    hit = _HORIZONS.get(key)
    if hit is None:
        hit = _HORIZONS[key] = _build_horizon(loop, record_every, n_rows)
    return hit


def _build_horizon(loop: WorldLoop, record_every: int, n_rows: int) -> ca.Function:
    from slipwmr.engine import compile_function

    nz = loop.nx + loop.nxd + 1
    z = ca.SX.sym("z", nz)
    wk = ca.SX.sym("w", loop.nw)
    P = ca.SX.sym("P", loop.P.size)
    x, xd, t = z[:loop.nx], z[loop.nx:loop.nx + loop.nxd], z[nz - 1]
    x1, xd1, _ = loop.tick(x, xd, wk, t, P)
    step = ca.Function("step", [z, wk, P], [ca.vertcat(x1, xd1, t + loop.ts)])
    Wb = ca.MX.sym("Wb", loop.nw, record_every)
    zb = ca.MX.sym("zb", nz)
    Pb = ca.MX.sym("Pb", loop.P.size)
    z_end = step.fold(record_every)(zb, Wb, Pb)
    w0 = Wb[:, 0] if loop.nw else ca.MX(0, 1)
    row = loop.rows(zb[:loop.nx], zb[loop.nx:loop.nx + loop.nxd], w0, zb[nz - 1], Pb)
    blk = ca.Function("blk", [zb, Wb, Pb], [z_end, row])
    hor = blk.mapaccum(f"{loop.name}_horizon", n_rows)
    f, _ = compile_function(hor)
    return f


def run(loop: WorldLoop, x0: NDArray[np.float64], t_final: float, record_every: int,
        noise: NDArray[np.float64], *, xd0: NDArray[np.float64] | None = None,
        P: NDArray[np.float64] | None = None,
        bounds: Mapping[str, tuple[float, float]] | None = None,
        meta: Mapping[str, Any] | None = None) -> SimResult:
    """Run ``loop`` from ``x0`` over ``[0, t_final]``; one row every ``record_every`` ticks.

    Args:
        loop: the assembled loop.
        x0: initial plant state.
        t_final: horizon [s], a multiple of ``loop.ts * record_every``.
        record_every: ticks per recorded row.
        noise: standard-normal noise, shape ``(ticks + 1, loop.nw)`` (row ``k`` for tick
            ``k``, the last for the final row).
        xd0: initial discrete state (default the blocks' ``state0``).
        P: parameter vector (default ``loop.P``).
        bounds: ``{column: (lo, hi)}``; leaving them truncates the result (divergence).
        meta: extra entries for :attr:`SimResult.meta`.

    Returns:
        The rows at ``t = 0, record_every ts, ..., t_final``; ``xd`` is the result's
        ``xc`` group (the engine's ``xd`` group once it exists).

    Raises:
        InvalidParameterError: a grid, size or step count that does not fit.
    """
    n_ticks = round(t_final / loop.ts)
    if n_ticks < 1 or abs(n_ticks * loop.ts - t_final) > 1e-9 * max(1.0, t_final):
        raise InvalidParameterError(f"t_final = {t_final} is not a multiple of the tick "
                                    f"{loop.ts}")
    if n_ticks % record_every:
        raise InvalidParameterError(f"{n_ticks} ticks are not a multiple of record_every = "
                                    f"{record_every}")
    if n_ticks * loop.substeps > MAX_TICKS * 10:
        raise InvalidParameterError(f"{n_ticks} ticks x {loop.substeps} RK4 steps: too many "
                                    f"(limit {MAX_TICKS * 10})")
    n_rows = n_ticks // record_every
    noise = np.asarray(noise, dtype=float)
    if noise.shape != (n_ticks + 1, loop.nw):
        raise InvalidParameterError(f"noise shape {noise.shape}, expected "
                                    f"{(n_ticks + 1, loop.nw)}")
    xd = loop.xd0 if xd0 is None else np.asarray(xd0, float)
    Pv = loop.P if P is None else np.asarray(P, float)
    t0 = time.perf_counter()
    hor = _horizon(loop, record_every, n_rows)
    build = time.perf_counter() - t0
    z0 = np.concatenate([np.asarray(x0, float), xd, [0.0]])
    W = noise[:n_ticks].T if loop.nw else np.zeros((0, n_ticks))
    t1 = time.perf_counter()
    z_end, rows = hor(z0, W, Pv)
    wall = time.perf_counter() - t1
    z_end = np.asarray(z_end)[:, -1]  # mapaccum returns every block's end state
    rows = np.asarray(rows)
    last = np.asarray(loop.rows(z_end[:loop.nx], z_end[loop.nx:loop.nx + loop.nxd],
                                noise[n_ticks], z_end[-1], Pv)).reshape(-1, 1)
    rows = np.hstack([rows, last])
    t = np.arange(n_rows + 1) * record_every * loop.ts
    return _result(loop, rows, t, bounds, {
        "loop": loop.name, "dt_control": loop.ts, "substeps": loop.substeps,
        "record_every": record_every, "samples": n_ticks,
        "steps": n_ticks * loop.substeps, "backend": "compiled" if isinstance(
            hor, ca.Function) else "vm", "build_s": build, "wall_time_s": wall,
        "runs_in_call": 1, **(meta or {})})


def _result(loop: WorldLoop, rows: NDArray[np.float64], t: NDArray[np.float64],
            bounds: Mapping[str, tuple[float, float]] | None, meta: dict[str, Any]
            ) -> SimResult:
    names = [n for g in ("x", "xd", "u", "sig") for n in loop.labels[g]]
    bad = ~np.isfinite(rows).all(axis=0)
    first, reason = (int(np.argmax(bad)), "non-finite") if bad.any() else (bad.size, "")
    for nm, (lo, hi) in (bounds or {}).items():
        if nm not in names:
            raise InvalidParameterError(f"bound on unknown column {nm!r}")
        i = names.index(nm)
        with np.errstate(invalid="ignore"):
            out = ~((rows[i, :first] >= lo) & (rows[i, :first] <= hi))
        if out.any():
            first, reason = int(np.argmax(out)), f"bound {nm}"
    div = None
    if first < bad.size:
        div = Divergence(float(t[first]), rows[:loop.nx + loop.nxd, first].copy(), reason)
        rows, t = rows[:, :first], t[:first]
    a, b = loop.nx, loop.nx + loop.nxd
    c = b + len(loop.labels["u"])
    return SimResult(t=t.copy(), x=rows[:a].T.copy(), xc=rows[a:b].T.copy(),
                     u=rows[b:c].T.copy(), sig=rows[c:].T.copy(),
                     names={"x": loop.labels["x"], "xc": loop.labels["xd"],
                            "u": loop.labels["u"], "sig": loop.labels["sig"]},
                     units={"x": loop.units["x"], "xc": loop.units["xd"],
                            "u": loop.units["u"], "sig": loop.units["sig"]},
                     meta=meta, divergence=div)


def noise_rows(seed: int, n_ticks: int, nw: int) -> NDArray[np.float64]:
    """Standard-normal noise ``(n_ticks + 1, nw)`` from ``numpy.random.default_rng(seed)``."""
    return np.random.default_rng(seed).standard_normal((n_ticks + 1, nw))


def ticks(t_final: float, ts: float) -> int:
    """Ticks of a horizon (``t_final / ts`` rounded)."""
    return int(math.floor(t_final / ts + 0.5))
