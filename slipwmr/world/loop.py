"""Run a :class:`~slipwmr.world.blocks.WorldLoop` on the engine (:mod:`slipwmr.engine`).

The robot world is one engine loop: the whole world state ``[x; xd]`` (plant state and
the blocks' discrete states) is the engine's discrete state ``xd``, advanced once per
tick by a *controller* built from :attr:`WorldLoop.tick` (the tick integrates the plant
itself, ``substeps`` RK4 steps), with the tick's noise row as the engine's ``w`` and
the loop's parameters as one parameter input ``P``. The engine's plant is a one-state
dummy with ``xdot = 0`` (the engine needs a plant state; it stays 0 and is dropped),
run with ``dt_control = ts`` and one RK4 step. The recorded row is the engine's row at
the first tick of each record (``w`` of that tick), the last one at ``t_final`` with
noise row ``n_ticks``: exactly :attr:`WorldLoop.rows`. So a run is the engine's chunked
runtime: one compiled library per loop structure and ``record_every`` whatever
``t_final``, rows streamed into one array, the engine's step and memory refusals.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from slipwmr.errors import InvalidParameterError
from slipwmr.results import Divergence, SimResult
from slipwmr.world.blocks import WorldLoop

MAX_TICKS = 50_000_000

DUMMY = "_engine_plant"
"""Label of the engine's one-state dummy plant (``xdot = 0``; not in the result)."""

_LOOPS: dict[str, Any] = {}


def structure_key(loop: WorldLoop) -> str:
    """Hash of the loop's tick and row Functions: equal for loops that differ only in
    parameters and initial states (those are inputs), so they share one compiled library."""
    h = hashlib.sha256()
    for f in (loop.tick, loop.rows):
        h.update(f.serialize().encode())
    h.update(f"{loop.ts!r}/{loop.substeps}".encode())
    return h.hexdigest()


def engine_loop(loop: WorldLoop) -> Any:
    """The :class:`slipwmr.engine.ClosedLoop` that runs ``loop`` (kept per structure).

    Controller ``(xd = [x; xd_world], w, t, P) -> (u, xd_next = [x_next; xd_world_next])``
    from :attr:`WorldLoop.tick`; signals from :attr:`WorldLoop.rows`; dummy plant.
    """
    from slipwmr.engine import ClosedLoop

    key = structure_key(loop)
    hit = _LOOPS.get(key)
    if hit is not None:
        return hit
    nx, nxd, nw, nu = loop.nx, loop.nxd, loop.nw, len(loop.labels["u"])
    z = ca.SX.sym("xd", nx + nxd)
    w = ca.SX.sym("w", nw)
    t = ca.SX.sym("t")
    P = ca.SX.sym("P", loop.P.size)
    x, xw = z[:nx], z[nx:]
    x1, xd1, u = loop.tick(x, xw, w, t, P)
    row = loop.rows(x, xw, w, t, P)
    uses_t = any(ca.depends_on(e, t) for e in (x1, xd1, u, row))
    ins = [z, w, P] if nw else [z, P]
    names = ["xd", "w", "P"] if nw else ["xd", "P"]
    if uses_t:
        ins, names = [*ins, t], [*names, "t"]
    ctrl = ca.Function(f"{loop.name}_ctrl", ins, [u, ca.vertcat(x1, xd1)], names,
                       ["u", "xd_next"])
    sig = ca.Function(f"{loop.name}_sig", ins, [row[nx + nxd + nu:]], names, ["sig"])
    xe, ue = ca.SX.sym("x", 1), ca.SX.sym("u", nu)
    plant = ca.Function(f"{loop.name}_hold", [xe, ue], [ca.SX.zeros(1)], ["x", "u"],
                        ["xdot"])
    labels = {"x": [DUMMY], "xd": [*loop.labels["x"], *loop.labels["xd"]],
              "u": list(loop.labels["u"]), "sig": list(loop.labels["sig"])}
    units = {"x": [""], "xd": [*loop.units["x"], *loop.units["xd"]],
             "u": list(loop.units["u"]), "sig": list(loop.units["sig"])}
    hit = _LOOPS[key] = ClosedLoop(plant, ctrl, signals=sig, labels=labels, units=units,
                                   name=loop.name)
    return hit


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
        ``xc`` group.

    Raises:
        InvalidParameterError: a grid, size or step count that does not fit (also the
            engine's step and memory refusals).
    """
    from slipwmr.engine import simulate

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
    noise = np.asarray(noise, dtype=float)
    if noise.shape != (n_ticks + 1, loop.nw):
        raise InvalidParameterError(f"noise shape {noise.shape}, expected "
                                    f"{(n_ticks + 1, loop.nw)}")
    x0 = np.asarray(x0, float).ravel()
    xd = loop.xd0 if xd0 is None else np.asarray(xd0, float)
    Pv = loop.P if P is None else np.asarray(P, float)
    eng = engine_loop(loop)
    res = simulate(eng, [0.0], None, {"P": Pv}, n_ticks * loop.ts, loop.ts, 1, record_every,
                   bounds, on_divergence="truncate", xd0=np.concatenate([x0, xd]),
                   w=noise if loop.nw else None)
    nx, nz = loop.nx, loop.nx + loop.nxd
    Z = res.xd if res.xd is not None else np.zeros((len(res.t), nz))
    t_all = np.arange(n_ticks // record_every + 1) * record_every * loop.ts  # as before
    t = t_all[:len(res.t)]
    div = None
    if res.divergence is not None:
        k = len(res.t)
        z = (np.concatenate([x0, xd]) if k == 0 else
             _advance(loop, Z[k - 1], noise, (k - 1) * record_every, record_every, Pv))
        div = Divergence(float(t_all[k]), z, res.divergence.reason)
    em = res.meta
    return SimResult(
        t=t, x=Z[:, :nx].copy(), xc=Z[:, nx:nz].copy(),
        u=res.u.copy(), sig=res.sig.copy(),
        names={"x": loop.labels["x"], "xc": loop.labels["xd"], "u": loop.labels["u"],
               "sig": loop.labels["sig"]},
        units={"x": loop.units["x"], "xc": loop.units["xd"], "u": loop.units["u"],
               "sig": loop.units["sig"]},
        meta={"loop": loop.name, "dt_control": loop.ts, "substeps": loop.substeps,
              "record_every": record_every, "samples": n_ticks,
              "steps": n_ticks * loop.substeps, "backend": em["backend"],
              "build_s": em["build_s"], "wall_time_s": em["wall_time_s"],
              "runs_in_call": 1, **(meta or {})},
        divergence=div)


def _advance(loop: WorldLoop, z: NDArray[np.float64], noise: NDArray[np.float64], k0: int,
             n: int, P: NDArray[np.float64]) -> NDArray[np.float64]:
    """World state ``[x; xd]`` after ``n`` ticks from ``z`` at tick ``k0`` (the state of
    the first bad row, which the engine's truncated result does not hold)."""
    x, xd = z[:loop.nx], z[loop.nx:]
    with np.errstate(all="ignore"):
        for k in range(k0, k0 + n):
            x1, xd1, _ = loop.tick(x, xd, noise[k], k * loop.ts, P)
            x, xd = np.asarray(x1).ravel(), np.asarray(xd1).ravel()
    return np.concatenate([x, xd])


def noise_rows(seed: int, n_ticks: int, nw: int, nw_act: int = 0) -> NDArray[np.float64]:
    """Standard-normal noise ``(n_ticks + 1, nw + nw_act)``: the sensors' ``nw`` columns
    from ``numpy.random.default_rng(seed)``, the actuators' ``nw_act`` from
    ``default_rng([seed, 1])`` (so a seed's sensor noise does not depend on the actuators)."""
    rows = np.random.default_rng(seed).standard_normal((n_ticks + 1, nw))
    if not nw_act:
        return rows
    act = np.random.default_rng([seed, 1]).standard_normal((n_ticks + 1, nw_act))
    return np.hstack([rows, act])


def loop_noise(loop: WorldLoop, seed: int, n_ticks: int) -> NDArray[np.float64]:
    """The noise rows of ``loop`` for ``seed`` (:func:`noise_rows` with its column split)."""
    return noise_rows(seed, n_ticks, *loop.noise_split)


def ticks(t_final: float, ts: float) -> int:
    """Ticks of a horizon (``t_final / ts`` rounded)."""
    return int(math.floor(t_final / ts + 0.5))
