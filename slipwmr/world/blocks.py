"""Blocks of the robot's world and the one function that chains them into a loop.

A closed loop is ``plant <- actuators <- controller <- estimator <- sensors``. Each block
is a :class:`Block`: a CasADi Function with named ports (built from emitted functions of
``generated/``), its own discrete state, parameter vector and labels. :func:`assemble`
wires the blocks by port name into a :class:`WorldLoop`: one *tick* (the servo / sensor
period ``Ts``) is

1. ``sensors(x, xs, u_prev, n, p_sens) -> (y, xs+)``: readings from the true plant state
   (``n``: this tick's standard-normal noise row);
2. ``estimator(y) -> xhat``: what the law is fed (pass-through until the estimation issue);
3. ``controller(xhat, xk, p_ctl) -> (cmd, xk+)``: the law, run every ``N_c`` ticks and held
   (zero-order hold), optionally one sample late;
4. ``actuators(cmd, y, xa, [n_a,] p_act) -> (u, xa+)``: servo / saturation / motor lag; the
   last two entries of ``xa`` are always the torques the motor driver reports (``u_prev``
   of the next tick); ``u``, what the plant receives, adds the torque disturbance when the
   block has noise inputs (``n_a``: this tick's standard-normal row of the actuators);
5. ``plant(x, u, p_plant) -> xdot``: integrated over the tick by ``substeps`` RK4 steps with
   ``u`` held.

The noise row of a tick is ``w = [n; n_a]`` (sensors' columns first). The discrete state
``xd = [xs; xk; xa]`` and the noise ``w`` are exactly the engine
contract's roles ``xd`` and ``w`` (COMMON.md); :meth:`WorldLoop.tick` is the contract's
``controller(x, xd, w, t) -> (u, xd_next)``. To swap a block, build your own
:class:`Block` with the same ports and pass it to :func:`assemble` (see the README).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from slipwmr.errors import InvalidParameterError


@dataclass(frozen=True)
class Block:
    """One block of the loop.

    Attributes:
        name: block name (``"plant"``, ``"sensors"``, ...).
        fn: the CasADi Function (ports named as in the module docstring).
        params: parameter vector of the block (the ``p_*`` input) [values].
        state0: initial discrete state of the block.
        state_labels, state_units: names and units of the discrete state.
        out_labels, out_units: names and units of the main output (``y``, ``xhat``,
            ``cmd``, ``u`` or ``xdot``).
        noise_labels: names of the standard-normal noise inputs (sensors and actuators;
            an actuators block with noise inputs takes them before ``p_act``).
        signals: optional Function ``(x, u, p_plant) -> sig`` (plant) or
            ``(xhat, p_ctl) -> sig`` (controller) recorded at every row.
        signal_labels, signal_units: names and units of ``signals``' output.
        sources: for each quantity the law reads, where it came from (for the output).
        doc: one line saying what the block is.
    """

    name: str
    fn: ca.Function
    params: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    state0: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    state_labels: tuple[str, ...] = ()
    state_units: tuple[str, ...] = ()
    out_labels: tuple[str, ...] = ()
    out_units: tuple[str, ...] = ()
    noise_labels: tuple[str, ...] = ()
    signals: ca.Function | None = None
    signal_labels: tuple[str, ...] = ()
    signal_units: tuple[str, ...] = ()
    sources: Mapping[str, str] = field(default_factory=dict)
    doc: str = ""


@dataclass(frozen=True)
class WorldLoop:
    """A closed loop of blocks, ready to run (:func:`slipwmr.world.loop.run`).

    Attributes:
        name: loop name (cache file names).
        blocks: the blocks by role.
        tick: ``(x, xd, w, t, P) -> (x_next, xd_next, u)``: one servo tick.
        rows: ``(x, xd, w, t, P) -> row``: the recorded row at a tick.
        nx, nxd, nw, nP: sizes (``nw``: the sensors' noise columns, then the actuators').
        P: the packed parameter vector (all blocks' ``params``).
        xd0: initial discrete state.
        labels, units: per group ``x``, ``xd``, ``u``, ``sig``.
        ts: tick period [s]; substeps: RK4 steps per tick.
    """

    name: str
    blocks: Mapping[str, Block]
    tick: ca.Function
    rows: ca.Function
    nx: int
    nxd: int
    nw: int
    P: NDArray[np.float64]
    xd0: NDArray[np.float64]
    labels: Mapping[str, tuple[str, ...]]
    units: Mapping[str, tuple[str, ...]]
    ts: float
    substeps: int
    continuous: bool = False

    @property
    def noise_split(self) -> tuple[int, int]:
        """``(sensor columns, actuator columns)`` of the noise row (from the blocks' labels)."""
        na = len(self.blocks["actuators"].noise_labels)
        return self.nw - na, na

    @property
    def sources(self) -> dict[str, str]:
        """Which sensor (or the truth, with which noise) each quantity the law reads came from."""
        out: dict[str, str] = {}
        for b in self.blocks.values():
            out.update(b.sources)
        return out


def _rk4(f: Any, x: Any, h: float, n: int) -> Any:
    for _ in range(n):
        k1 = f(x)
        k2 = f(x + h / 2 * k1)
        k3 = f(x + h / 2 * k2)
        k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def assemble(plant: Block, actuators: Block, controller: Block, estimator: Block,
             sensors: Block, *, ts: float, substeps: int, name: str = "world",
             continuous: bool = False) -> WorldLoop:
    """Chain the five blocks into one tick Function (see the module docstring).

    Args:
        plant, actuators, controller, estimator, sensors: the blocks.
        ts: tick period [s] (the servo / sensor period).
        substeps: RK4 steps per tick.
        name: loop name.
        continuous: ``mode = "continuous"``: estimator, controller and actuators are
            evaluated inside every RK4 stage, on the stage's TRUE plant state (the first
            ``nx - 2`` entries of ``y`` replaced by ``x[:nx-2]``: pose, slip and wheel
            speeds; the rest of ``y``, e.g. the IMU, as sensed at the tick); their
            discrete states advance once per tick, from the true state at the tick. The
            controller must then be built with one tick per sample and no delay. The
            sensors still run and are recorded, but the law does not read them.

    Raises:
        InvalidParameterError: ports that do not fit together.
    """
    blocks = {"plant": plant, "actuators": actuators, "controller": controller,
              "estimator": estimator, "sensors": sensors}
    nx = plant.fn.numel_in("x")
    ns, nk, na = (b.state0.size for b in (sensors, controller, actuators))
    ne = estimator.state0.size  # (H hook) a stateful estimator: fn(y, xe, u_prev, p_est)
    nxd = ns + nk + na + ne
    nw_s, nw_a = len(sensors.noise_labels), len(actuators.noise_labels)
    nw = nw_s + nw_a
    sizes = [b.params.size for b in (plant, actuators, controller, sensors, estimator)]
    P = np.concatenate([plant.params, actuators.params, controller.params, sensors.params,
                        estimator.params])
    x = ca.SX.sym("x", nx)
    xd = ca.SX.sym("xd", nxd)
    w = ca.SX.sym("w", nw)
    t = ca.SX.sym("t")
    Ps = ca.SX.sym("P", P.size)
    off = np.cumsum([0, *sizes])
    pp, pa, pc, psn, pe = (Ps[int(off[i]):int(off[i + 1])] for i in range(5))
    xs, xk, xa, xe = xd[:ns], xd[ns:ns + nk], xd[ns + nk:ns + nk + na], xd[ns + nk + na:]
    if na < 2:
        raise InvalidParameterError("actuator state must end with the applied torques")
    u_prev = xa[na - 2:]
    y_sensed, xs_next = sensors.fn(x, xs, u_prev, w[:nw_s], psn)
    w_act = [w[nw_s:]] if nw_a else []
    n_true = nx - 2  # the plant state less the wheel angles

    def chain(yy: Any) -> tuple[Any, Any, Any, Any, Any, Any]:
        if ne:
            xh, xe_n = estimator.fn(yy, xe, u_prev, pe)
        else:
            xh, xe_n = estimator.fn(yy), ca.SX(0, 1)
        c, xk_n = controller.fn(xh, xk, pc)
        uu, xa_n = actuators.fn(c, yy, xa, *w_act, pa)
        return xh, xe_n, c, xk_n, uu, xa_n

    def truth(z: Any) -> Any:
        return ca.vertcat(z[:n_true], y_sensed[n_true:])

    y = truth(x) if continuous else y_sensed
    xhat, xe_next, cmd, xk_next, u, xa_next = chain(y)
    if not continuous:
        x_next = _rk4(lambda z: plant.fn(z, u, pp), x, ts / substeps, substeps)
    else:
        x_next = _rk4(lambda z: plant.fn(z, chain(truth(z))[4], pp), x, ts / substeps,
                      substeps)
    xd_next = ca.vertcat(xs_next, xk_next, xa_next, xe_next)
    tick = ca.Function(f"{name}_tick", [x, xd, w, t, Ps], [x_next, xd_next, u],
                       ["x", "xd", "w", "t", "P"], ["x_next", "xd_next", "u"])
    sig = [y_sensed, cmd]
    sig_labels = [*sensors.out_labels, *controller.out_labels]
    sig_units = [*sensors.out_units, *controller.out_units]
    avail = {"x": x, "u": u, "xhat": xhat, "xk": xk, "xd": xd, "y": y, "p_plant": pp,
             "p_ctl": pc, "p_act": pa, "p_sens": psn}
    for b in (plant, controller):
        if b.signals is not None:
            res = b.signals.call({k: v for k, v in avail.items() if k in b.signals.name_in()})
            sig.extend(res[n] for n in b.signals.name_out())
            sig_labels += b.signal_labels
            sig_units += b.signal_units
    row = ca.vertcat(x, xd, u, *sig)
    rows = ca.Function(f"{name}_row", [x, xd, w, t, Ps], [row], ["x", "xd", "w", "t", "P"],
                       ["row"])
    xd_labels = (*sensors.state_labels, *controller.state_labels, *actuators.state_labels,
                 *estimator.state_labels)
    xd_units = (*sensors.state_units, *controller.state_units, *actuators.state_units,
                *estimator.state_units)
    labels = {"x": tuple(plant.state_labels), "xd": xd_labels,
              "u": tuple(actuators.out_labels), "sig": tuple(sig_labels)}
    units = {"x": tuple(plant.state_units), "xd": xd_units, "u": tuple(actuators.out_units),
             "sig": tuple(sig_units)}
    seen: set[str] = set()
    for g in ("x", "xd", "u", "sig"):
        if len(labels[g]) != len(units[g]):
            raise InvalidParameterError(f"group {g}: {len(labels[g])} labels, "
                                        f"{len(units[g])} units")
        for lab in labels[g]:
            if lab in seen:
                raise InvalidParameterError(f"column {lab!r} appears twice in the loop")
            seen.add(lab)
    n_expected = {"x": nx, "xd": nxd, "u": u.numel()}
    for g, n in n_expected.items():
        if len(labels[g]) != n:
            raise InvalidParameterError(f"group {g}: {len(labels[g])} labels for {n} entries")
    xd0 = np.concatenate([sensors.state0, controller.state0, actuators.state0,
                          estimator.state0])
    return WorldLoop(name, blocks, tick, rows, nx, nxd, nw, P, xd0, labels, units, ts,
                     substeps, continuous)


def names_in(fn: ca.Function) -> Sequence[str]:
    """Input names of ``fn`` (for the block docs)."""
    return [fn.name_in(i) for i in range(fn.n_in())]
