"""Sec. 3.1 / 4.1: the sigma-process regulation law in closed loop on the slip plant.

The plant is the Sec. 3.1 design model (``model_design_rhs``: linear traction of
Eq. 8 with both slips, wheel-speed inputs, the named speed regularisation
``eps_v``). The laws are the emitted ``regulation_control_<law>`` functions:

* ``corrected`` (default, ours): the derived law with ``z1 -> z1 + (bB/D) z3`` in
  ``nu1`` (see ``derive.regulation.quasi_steady_offset``), run in three phases by the
  emitted ``regulation_control_phased``: a *pre-manoeuvre* (turn in place towards
  ``+-pi/2``, regular everywhere) where the sigma-process cannot start, the
  *sigma-process* itself, and *park* (the wheel momenta braked to 0) once the robot is
  within twice the sigma-process's own position floor of the goal. The switches are
  decided in the compiled graph from derived criteria (``regulation_phase_criteria``:
  the forward-speed demand vs the Hurwitz speed bound ``2 |beta|/(m k1)``, the heading
  rate vs ``k1 |phi|``, the distance vs the ``eps_v`` floor ``|x2*|``) and latched by two
  clocks, the loop's controller state ``xc = [t_sigma, t_park]``. Reaches the goal from
  every heading (``phi0 = 0`` included) and stays parked for ever (measured: 3.4 um,
  1.2e-5 rad at 2,000 s; the sigma-process alone left the goal by 17.9 m at 1,250 s).
* ``derived``: Eqs. 40-41, 46-47 with the derived ``s1, s2`` and ``C``; converges to
  a pose ``d l2/(l2 - l1)`` (10 cm) off the goal along the final heading (it passes
  the origin and settles beyond it), as the derivation predicts.
* ``paper``: the typeset ``s1, s2`` and Eqs. 19-20; diverges within a second.
* ``baseline``: a pure-rolling parking law (Eq. 9 inverted; ours) on the same plant.

Realisation: the paper's law is a continuous-time feedback, and it is simulated as
one: the controller is evaluated inside every RK4 stage (``plant(x) = f(x,
k(x))``). The recorded ``th1_dot, th2_dot`` are its values at the record instants.
A zero-order-hold realisation at 1 kHz is *not* equivalent at small ``eps_v``: the
held wheel speed makes the force follow the speed with rate ``alpha/eps_v`` (3300
1/s at ``eps_v = 1e-3``), faster than the hold, so the law's force cancellation is
degraded. Measured with the engine's sampled mode (RK4 sub-steps small enough to be
stable), corrected law, Sec. 4.1 start, 200 s: ``eps_v = 1e-2``, 1 kHz: 0.13 mm from
the goal; ``eps_v = 1e-3``, 1 kHz: 1.4-4 mm and ``phi`` overshoots through 0 (not
monotone); ``eps_v = 1e-3``, 100 Hz: 2.4 cm and ``phi = -0.014`` (fails the 1 cm /
0.01 rad bar). The continuous realisation converges as ``eps_v`` shrinks
(``tests/test_regulation.py::test_eps_independence``); :func:`auto_substeps` keeps
RK4 stable for the lateral slip rate ``|beta| (2/eps_v) A``.

Singular starts: for ``derived`` and ``paper``, ``z3 = phi = 0`` (the sigma-process is
undefined) raises :class:`SingularStateError`; ``corrected`` turns first and refuses only
starts too far for the sigma-process at any heading of its turn (:func:`check_start`).
``y10 w10 < 0`` is outside what the paper's proof
covers (its condition after Eq. 51 is sufficient, not necessary): such starts are
run and flagged (``metrics["inside_paper_condition"]``); every one of the 96 such
starts of the 192-pose grid reaches the goal with the corrected law.
``require_condition=True`` (``--require-condition``) refuses them instead.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from slipwmr.errors import DivergenceError, InvalidParameterError, SingularStateError
from slipwmr.outputs import atomic_output_dir, check_output_target, dumps_json
from slipwmr.params import (  # the dataclasses live in params; re-exported from here
    BaselineGains as BaselineGains,
)
from slipwmr.params import LinearTraction as LinearTraction
from slipwmr.params import RegulationGains as RegulationGains
from slipwmr.params import RegulationSim as RegulationSim
from slipwmr.params import RobotParams as RobotParams
from slipwmr.params import Setup as Setup
from slipwmr.params import Start as Start
from slipwmr.params import (
    check_work,
    fmt,
    load_config,
    vector,
)

LAWS: tuple[str, ...] = ("corrected", "derived", "paper")
DEFAULT_LAW = "corrected"
ALL_LAWS: tuple[str, ...] = (*LAWS, "baseline")
SETTLE_POS_M = 0.01
SETTLE_PHI_RAD = 0.01
#: divergence bounds on recorded columns (a physical robot of Sec. 4.1 never gets there)
BOUNDS: dict[str, tuple[float, float]] = {
    "x0": (-100.0, 100.0), "y0": (-100.0, 100.0), "v1": (-30.0, 30.0), "v2": (-30.0, 30.0),
    "eta_dot": (-30.0, 30.0), "th1_dot": (-1e4, 1e4), "th2_dot": (-1e4, 1e4),
}


def setup_from_toml(path: str | Path | None) -> Setup:
    """Read a parameter file (every section validated: :func:`slipwmr.params.load_config`).

    Raises:
        InvalidParameterError: unknown section or key, or a value breaking a rule.
    """
    return load_config(path).setup()


# --- loops ------------------------------------------------------------------------------


#: the emitted controller of each law (``corrected`` runs in phases, see the module notes)
CONTROLLERS: dict[str, str] = {"corrected": "regulation_control_phased",
                               "derived": "regulation_control_derived",
                               "paper": "regulation_control_paper",
                               "baseline": "regulation_baseline"}
#: the sigma-process law of each law, whose ``diag`` output gives the start diagnostics
#: (named in full so that ``slipwmr describe --eq 47`` finds the use)
SIGMA_LAWS: dict[str, str] = {"corrected": "regulation_control_corrected",
                              "derived": "regulation_control_derived",
                              "paper": "regulation_control_paper"}
#: the phase numbers recorded in the ``phase`` column of the corrected law
PHASES: dict[int, str] = {0: "pre-manoeuvre", 1: "sigma-process", 2: "park"}


@cache
def _loop(law: str, mismatch: bool = False) -> Any:
    """The closed loop of ``law`` (continuous-time law inside the plant).

    ``corrected`` uses ``regulation_control_phased``: its two phase clocks are the
    loop's controller state ``xc = [t_sigma, t_park]`` (integrated with the plant; the
    phase logic is inside the compiled graph).

    Args:
        law: one of :data:`ALL_LAWS`.
        mismatch: the controller reads its own parameter vector, input ``p_model``,
            while the plant reads ``p`` (model mismatch); default: both read ``p``.
    """
    import casadi as ca

    from slipwmr import generated as gen
    from slipwmr.engine import ClosedLoop

    rhs = gen.load("model_design_rhs")
    forces = gen.load("model_design_forces")
    info = gen.describe("model_design_rhs")
    x = ca.SX.sym("x", rhs.numel_in(0))
    u = ca.SX.sym("u", 2)
    p = ca.SX.sym("p", rhs.numel_in(2))
    pm = ca.SX.sym("p_model", rhs.numel_in(2)) if mismatch else p
    name = CONTROLLERS[law]
    ctl = gen.load(name)
    dinfo = gen.describe(name)
    gname, dname = ("gains_b", "diag_b") if law == "baseline" else ("gains", "diag")
    g = ca.SX.sym(gname, ctl.numel_in(gname))
    phased = "xc" in ctl.name_in()
    xc = ca.SX.sym("xc", ctl.numel_in("xc") if phased else 0)
    if phased:
        out = ctl(x=x, xc=xc, p=pm, gains=g)
        th, diag, xcd = out["th_dot"], out[dname], out["xc_dot"]
    else:
        th, diag = ctl(x, pm, g)
    ins = [x, xc] if phased else [x]
    nin = ["x", "xc"] if phased else ["x"]
    pin, pnm = ([p, pm], ["p", "p_model"]) if mismatch else ([p], ["p"])
    plant = ca.Function(f"reg_{law}_plant", [*ins, u, *pin, g], [rhs(x, th, p)],
                        [*nin, "u", *pnm, gname], ["xdot"])
    hold = ca.Function(f"reg_{law}_law", [*ins, *pin, g], [th], [*nin, *pnm, gname], ["u"])
    sig = ca.Function(f"reg_{law}_signals", [*ins, u, *pin, g], [diag, forces(x, th, p)],
                      [*nin, "u", *pnm, gname], [dname, "forces"])
    dyn = (ca.Function(f"reg_{law}_clocks", [x, xc, u, *pin, g], [xcd],
                       ["x", "xc", "u", *pnm, gname], ["xc_dot"]) if phased else None)
    dport = dinfo.output(dname)
    fport = gen.describe("model_design_forces").output("forces")
    labels: dict[str, Any] = {"x": info.input("x").labels, "u": info.input("u").labels,
                              "sig": [*dport.labels, *fport.labels],
                              "p": info.input("p").labels, gname: dinfo.input(gname).labels}
    units: dict[str, Any] = {"x": info.input("x").units, "u": info.input("u").units,
                             "sig": [*dport.units, *fport.units],
                             "p": info.input("p").units, gname: dinfo.input(gname).units}
    if phased:
        labels["xc"], units["xc"] = dinfo.input("xc").labels, dinfo.input("xc").units
    if mismatch:
        labels["p_model"], units["p_model"] = labels["p"], units["p"]
    return ClosedLoop(plant, hold, dyn, signals=sig, labels=labels, units=units,
                      name=f"reg_{law}{'_mm' if mismatch else ''}")


def param_vectors(setup: Setup, law: str, model: Setup | None = None
                  ) -> dict[str, NDArray[np.float64]]:
    """The ``p`` and gains vectors of ``law``, built by name from the manifest's labels.

    Args:
        setup: the plant's (and, without ``model``, the controller's) parameters.
        law: one of :data:`ALL_LAWS`.
        model: if given, the controller's own robot/traction parameters: the result
            then also holds ``p_model`` (for ``_loop(law, mismatch=True)``); the gains
            are always ``setup``'s.
    """
    from slipwmr import generated as gen

    labels = gen.describe("model_design_rhs").input("p").labels
    p = vector(labels, setup.robot, setup.traction)
    out: dict[str, NDArray[np.float64]] = {"p": p}
    if model is not None:
        out["p_model"] = vector(labels, model.robot, model.traction)
    if law == "baseline":
        out["gains_b"] = vector(gen.describe("regulation_baseline").input("gains_b").labels,
                                setup.baseline)
    else:
        out["gains"] = vector(gen.describe(CONTROLLERS[law]).input("gains").labels,
                              setup.gains)
    return out


def start_diagnostics(setup: Setup, start: Start, law: str = DEFAULT_LAW
                      ) -> dict[str, float]:
    """``z3``, ``w10``, ``w20`` and ``y10 w10`` (the condition after Eq. 51) of ``law``.

    Each law has its own ``w1 = z5 + z6 - nu1(z)`` (the corrected law changes ``nu1``), so
    the values come from that law's emitted diagnostics, the same ones the run records.
    """
    from slipwmr import generated as gen

    name = SIGMA_LAWS[law]
    labels = list(gen.describe(name).output("diag").labels)
    pv = param_vectors(setup, law)
    xs = start.state()
    diag = np.asarray(gen.load(name)(xs, pv["p"], pv["gains"])[1]).ravel()
    return {"z3": float(xs[2]), "w10": float(diag[labels.index("w1")]),
            "w20": float(diag[labels.index("w2")]),
            "y10_w10": float(diag[labels.index("y1w1")])}


def start_criteria(setup: Setup, state: NDArray[np.float64], law: str = DEFAULT_LAW
                   ) -> dict[str, float]:
    """The emitted phase criteria (``regulation_phase_criteria``) at ``state``.

    Returns:
        ``{"start_margin", "park_margin", "v_hurwitz", "park_floor"}``: the sigma-process
        may start where ``start_margin > 0``; the robot parks where ``park_margin >= 0``.
    """
    from slipwmr import generated as gen

    name = "regulation_phase_criteria"
    labels = list(gen.describe(name).output("criteria").labels)
    pv = param_vectors(setup, law)
    vals = np.asarray(gen.load(name)(state, pv["p"], pv["gains"])).ravel()
    return {k: float(v) for k, v in zip(labels, vals, strict=True)}


def premanoeuvre_target(state: NDArray[np.float64]) -> float:
    """The pre-manoeuvre's target heading (``derive.regulation.turn_target``): ``+-pi/2``."""
    return math.pi / 2 if state[2] >= 0 else -math.pi / 2


def _sigma_starts_at_once(setup: Setup, state: NDArray[np.float64]) -> bool:
    """Whether the phased law begins with the sigma-process at ``state`` (no pre-manoeuvre)."""
    c = start_criteria(setup, state)
    return c["start_margin"] > 0 and c["turn_margin"] >= 0


def check_start(setup: Setup, start: Start, law: str, require_condition: bool = False
                ) -> None:
    """Refuse starts outside what the law covers.

    ``corrected`` (phased): every heading is accepted, ``phi0 = 0`` included (the
    pre-manoeuvre turns the robot in place, towards ``+pi/2`` from exactly 0, until the
    sigma-process can start). Refused are only starts that need the pre-manoeuvre and
    whose start margin is not positive at its target heading ``+-pi/2`` either (the
    forward-speed demand stays above the Hurwitz speed bound ``v_H = 2 |beta|/(m k1)``:
    ``|P_o|`` beyond about ``v_H/(l1 + 2 l2/pi)``, 14 m with the Sec. 4.1 values; the
    turn would come to rest there and never hand over). ``derived``, ``paper``:
    ``phi0 = 0`` is refused.

    Raises:
        SingularStateError: as above, or, with ``require_condition``, ``y10 w10 < 0`` (the
            paper's condition after Eq. 51, evaluated at the start).
    """
    if law == "baseline":
        return
    xs = start.state()
    if law == "corrected":
        c = start_criteria(setup, xs)
        at_target = xs.copy()
        at_target[2] = premanoeuvre_target(xs)
        ct = start_criteria(setup, at_target)
        if c["start_margin"] <= 0 and c["park_margin"] < 0 and ct["start_margin"] <= 0:
            raise SingularStateError(
                f"start ({start.x0}, {start.y0}, {start.phi0}): the sigma-process cannot start "
                f"here, and at the pre-manoeuvre's target heading {at_target[2]:+.4g} rad its "
                f"forward-speed demand is still above the Hurwitz speed bound v_H = "
                f"{c['v_hurwitz']:.4g} m/s (start_margin {ct['start_margin']:.3g} <= 0): too "
                "far from the goal for this law; use --law baseline or start closer")
    elif abs(xs[2]) < 1e-9:
        raise SingularStateError(
            f"phi0 = {start.phi0}: the sigma-process (Eq. 25) divides by z3 = phi, which is 0 "
            f"at the start; law {law!r} has no pre-manoeuvre (--law corrected has) or use "
            "--law baseline")
    if require_condition:
        if law == "corrected" and not _sigma_starts_at_once(setup, xs):
            raise SingularStateError(
                f"start ({start.x0}, {start.y0}, {start.phi0}) needs the pre-manoeuvre: the "
                "paper's condition y10 w10 >= 0 (after Eq. 51) would apply where the "
                "sigma-process begins, which is not known before the run; drop "
                "--require-condition to run it")
        d = start_diagnostics(setup, start, law)
        if not d["y10_w10"] >= 0:
            raise SingularStateError(
                f"y10 w10 = {d['y10_w10']:.4g} < 0 at the start: outside the paper's condition "
                "y10 w10 >= 0 (after Eq. 51); drop --require-condition to run anyway (the "
                "condition is sufficient, not necessary)")


@dataclass
class RegulationRun:
    """One regulation run: its result, metrics and the setup it used."""

    law: str
    result: Any
    metrics: dict[str, Any]
    setup: Setup
    start: Start


def simulate_regulation(law: str = DEFAULT_LAW, start: Start | None = None,
                        setup: Setup | None = None, require_condition: bool = False
                        ) -> RegulationRun:
    """Sec. 4.1: run ``law`` from ``start`` (default the paper's) on the slip plant.

    Divergence never raises here: the result is truncated before the first bad row
    and ``metrics["diverged"]`` is set.

    Raises:
        InvalidParameterError: unknown law.
        SingularStateError: see :func:`check_start`.
    """
    from slipwmr.engine import simulate

    if law not in ALL_LAWS:
        raise InvalidParameterError(f"law = {law!r}: must be one of {list(ALL_LAWS)}")
    start = start or Start()
    setup = setup or Setup()
    check_start(setup, start, law, require_condition)
    sim = setup.sim
    sub = auto_substeps(setup, law)
    loop = _loop(law)
    pv = param_vectors(setup, law)
    res = simulate(loop, start.state(), None, pv, sim.t_final, sim.dt, sub, sim.record_every,
                   BOUNDS, on_divergence="truncate")
    if res.divergence is not None and sim.record_every > 1:
        res = _refine_divergence(loop, res, start, pv, sim, sub)
    m = metrics(res, law, setup, start)
    return RegulationRun(law, res, m, setup, start)


def _refine_divergence(loop: Any, res: Any, start: Start, pv: Mapping[str, Any],
                       sim: RegulationSim, sub: int) -> Any:
    """Resolve a divergence to the step: re-run only the last record interval at every step.

    The re-run starts from the last good recorded row (``[x; xc]``; the laws are
    time-invariant) and covers one record interval (``record_every`` steps), so its
    memory is that of ``record_every`` rows whatever the horizon. The returned result is
    the coarse rows up to the last good one followed by the fine rows after it,
    truncated before the first bad one.
    """
    from slipwmr.engine import simulate
    from slipwmr.results import SimResult

    if len(res):
        t0, z0 = float(res.t[-1]), np.concatenate([res.x[-1], res.xc[-1]])
    else:
        t0, z0 = 0.0, np.concatenate([start.state(), np.zeros(loop.nxc)])
    n = sim.record_every
    fine = simulate(loop, z0[: loop.nx], z0[loop.nx:], pv, n * sim.dt, sim.dt, sub, 1,
                    BOUNDS, on_divergence="truncate")
    keep = slice(1 if len(res) else 0, None)  # row 0 repeats the last good coarse row
    if fine.divergence is None:  # the coarse check saw what the fine one does not: keep it
        return res
    div = replace(fine.divergence, t=fine.divergence.t + t0)
    meta = dict(res.meta, refined_divergence={"from_t_s": t0, "rows": len(fine),
                                              "record_every": 1})
    return SimResult(t=np.concatenate([res.t, fine.t[keep] + t0]),
                     x=np.concatenate([res.x, fine.x[keep]]),
                     xc=np.concatenate([res.xc, fine.xc[keep]]),
                     u=np.concatenate([res.u, fine.u[keep]]),
                     sig=np.concatenate([res.sig, fine.sig[keep]]),
                     names=res.names, units=res.units, meta=meta, divergence=div)


def stiff_rate(setup: Setup, law: str) -> float:
    """Fastest plant rate at rest [1/s]: the slip forces' ``d F/d v`` times ``M^-1``.

    Lateral: ``|beta| (2/eps_v) A`` with ``A = (m d^2 + I)/(m I)`` (never cancelled: the
    lateral dynamics are the unactuated ones). Longitudinal: ``alpha/eps_v (m b^2 + I)/(m
    I)``, which the sigma-process laws cancel (they ask for forces) but the baseline's
    wheel-speed commands do not. (The park phase of the phased ``corrected`` law asks
    for forces too; holding the wheels at ``th' = 0`` instead would brake at this rate
    and, at one RK4 step per ms, oscillate: the parked robot crept 0.1 m by 2,000 s.)
    """
    rb, tr = setup.robot, setup.traction
    lat = abs(tr.beta) * 2.0 / tr.eps_v * (rb.m * rb.d**2 + rb.I) / (rb.m * rb.I)
    lon = tr.alpha / tr.eps_v * (rb.m * rb.b**2 + rb.I) / (rb.m * rb.I)
    return max(lat, lon) if law == "baseline" else lat


def auto_substeps(setup: Setup, law: str) -> int:
    """RK4 steps per ``dt`` keeping ``h * rate <= 2`` (RK4's real stability limit is 2.78)."""
    return max(setup.sim.substeps, math.ceil(stiff_rate(setup, law) * setup.sim.dt / 2.0))


def simulate_grid(starts: Sequence[Start], law: str = DEFAULT_LAW, setup: Setup | None = None,
                  require_condition: bool = False) -> list[dict[str, Any]]:
    """Run ``law`` from many starts in one batch; one metrics dict per start.

    Starts outside the law's coverage get ``{"refused": message}`` instead of metrics.
    """
    from slipwmr.engine import simulate_batch

    setup = setup or Setup()
    ok: list[Start] = []
    out: list[dict[str, Any]] = []
    for s_ in starts:
        try:
            check_start(setup, s_, law, require_condition)
            ok.append(s_)
            out.append({})
        except SingularStateError as exc:
            out.append({"start": asdict(s_), "refused": str(exc)})
    if ok:
        pv = param_vectors(setup, law)
        sim = setup.sim
        res = simulate_batch(_loop(law), np.stack([s_.state() for s_ in ok]), None, pv,
                             sim.t_final, sim.dt, auto_substeps(setup, law), sim.record_every,
                             BOUNDS,
                             on_divergence="truncate", progress=False)
        it = iter(zip(ok, res, strict=True))
        for i, o in enumerate(out):
            if not o:
                s_, r = next(it)
                out[i] = {"start": asdict(s_), **metrics(r, law, setup, s_)}
    return out


def grid_starts(n_xy: int = 5, n_heading: int = 8, half_width: float = 2.0) -> list[Start]:
    """``n_xy^2 - 1`` positions in the box (origin left out) x ``n_heading`` headings.

    Headings ``-pi + (k + 1/2) 2 pi / n``: every direction, none exactly 0 (``z3 = 0``).
    """
    xs = np.linspace(-half_width, half_width, n_xy)
    heads = [-math.pi + (k + 0.5) * 2 * math.pi / n_heading for k in range(n_heading)]
    return [Start(float(x), float(y), h) for x in xs for y in xs if (x, y) != (0.0, 0.0)
            for h in heads]


# --- metrics ----------------------------------------------------------------------------


def settle_time(t: NDArray[np.float64], pos: NDArray[np.float64], phi: NDArray[np.float64]
                 ) -> float | None:
    """First time from which the pose stays within the settle box; the heading is wrapped
    to (-pi, pi] like ``final_heading_error_rad`` (a robot parked at phi = 2 pi is at the
    goal: the comparison found the baseline doing so from some starts)."""
    wrapped = np.arctan2(np.sin(phi), np.cos(phi))
    inside = (pos < SETTLE_POS_M) & (np.abs(wrapped) < SETTLE_PHI_RAD)
    if not inside.size or not inside[-1]:
        return None
    outside = np.nonzero(~inside)[0]
    k = 0 if outside.size == 0 else int(outside[-1]) + 1
    return float(t[k])


def metrics(res: Any, law: str, setup: Setup, start: Start) -> dict[str, Any]:
    """Issue 5 metrics of one run (finite numbers only; ``None`` where undefined)."""
    t = res.t
    x0, y0, phi = res["x0"], res["y0"], res["phi"]
    pos = np.hypot(x0, y0)
    th = np.vstack([res["th1_dot"], res["th2_dot"]])
    dphi = np.diff(phi)
    sgn = math.copysign(1.0, phi[0]) if phi[0] != 0 else 1.0
    tol = 1e-9
    diverged = res.divergence is not None
    # y10 w10 where the sigma-process begins: row 0, or after a pre-manoeuvre the first
    # recorded row of the sigma-process
    y10w10 = None
    if "y1w1" in res and len(t):
        sig = np.nonzero(np.asarray(res["phase"]) >= 1)[0] if "phase" in res else np.arange(1)
        y10w10 = float(res["y1w1"][sig[0]]) if sig.size else None
    out: dict[str, Any] = {
        "law": law,
        "diverged": diverged,
        "diverged_at_s": float(res.divergence.t) if diverged else None,
        "divergence_reason": res.divergence.reason if diverged else None,
        "final_pose": [float(x0[-1]), float(y0[-1]), float(phi[-1])],
        "final_position_error_m": float(pos[-1]),
        "final_heading_error_rad": float(abs(math.atan2(math.sin(phi[-1]), math.cos(phi[-1])))),
        "settle_time_s": None if diverged else settle_time(t, pos, phi),
        "phi_monotone": bool(np.all(sgn * dphi <= tol) and np.all(sgn * phi >= -tol)),
        "max_wheel_speed_rad_s": float(np.max(np.abs(th))),
        "final_wheel_speed_rad_s": float(np.max(np.abs(th[:, -1]))),
        "max_abs_slip_ratio": float(max(np.max(np.abs(res["sr1"])), np.max(np.abs(res["sr2"])))),
        "max_lateral_slip_speed_m_s": float(np.max(np.abs(res["eta_dot"]))),
        "y10_w10": y10w10,
        "inside_paper_condition": None if y10w10 is None else bool(y10w10 >= 0),
        "wall_time_s": float(res.meta.get("wall_time_s", float("nan"))),
        "steps": int(round(t[-1] / res.meta["dt_control"]) * res.meta["substeps"]),
        "t_final_s": float(t[-1]),
        "eps_v": setup.traction.eps_v,
        "k1": setup.gains.k1, "K": setup.gains.K, "L": setup.gains.L,
        "start": asdict(start),
    }
    if "phase" in res:
        out.update(phase_metrics(res))
    if law != "baseline" and not diverged:
        out.update(decay_rates(res, setup))
    return out


def phase_metrics(res: Any) -> dict[str, Any]:
    """When the phased law's phases began (recorded rows; ``None``: never within the run).

    ``sigma_started_at_s``: end of the pre-manoeuvre (0 when it was not needed);
    ``parked_at_s``: start of the park phase; ``premanoeuvre``: whether one ran.
    """
    ph = np.asarray(res["phase"])
    t = res.t

    def first(k: int) -> float | None:
        idx = np.nonzero(ph >= k)[0]
        return float(t[idx[0]]) if idx.size else None

    return {"premanoeuvre": bool(ph.size and ph[0] == 0), "sigma_started_at_s": first(1),
            "parked_at_s": first(2)}


def decay_rates(res: Any, setup: Setup) -> dict[str, float | None]:
    """Fitted rates: ``-d ln|phi|/dt`` late in the run (Eq. 32: k1), ``-d ln|w_i|/dt`` (K, L).

    Fits use the rows where the quantity is above 1e-9 of its start (numerical floor)
    and, for ``phi``, ``t > 5/L`` (after the ``w2`` transient of Eq. 48).
    """
    t = res.t
    # the phased law: fit the sigma-process rows only (phi is held in the park phase and
    # turned, not decayed, in the pre-manoeuvre)
    on = (np.asarray(res["phase"]) == 1) if "phase" in res else np.ones(t.shape, bool)
    t_on = float(t[on][0]) if on.any() else 0.0

    def rate(y: NDArray[np.float64], t_min: float) -> float | None:
        a = np.abs(y)
        a0 = a[on][0] if on.any() else a[0]
        sel = on & (t >= t_on + t_min) & (a > 1e-9 * max(a0, 1e-300)) & (a > 1e-12)
        if sel.sum() < 5:
            return None
        return float(-np.polyfit(t[sel], np.log(a[sel]), 1)[0])

    g = setup.gains
    return {"phi_decay_rate_1_s": rate(res["phi"], 5.0 / g.L),
            "w1_decay_rate_1_s": rate(res["w1"], 0.0),
            "w2_decay_rate_1_s": rate(res["w2"], 0.0)}


# --- output -----------------------------------------------------------------------------


def write_outputs(runs: Mapping[str, RegulationRun], out_dir: Path, main: str,
                  plots: bool = True, comparison: bool = True) -> None:
    """Write ``trajectory.csv`` and ``metrics.json`` of ``main`` and the figures into ``out_dir``.

    ``out_dir`` is replaced as a whole, atomically (:func:`slipwmr.outputs.atomic_output_dir`):
    it never holds a half-written set nor a stale figure of an earlier run.
    """
    with atomic_output_dir(out_dir) as tmp:
        _write_into(runs, tmp, main, plots, comparison)


def _write_into(runs: Mapping[str, RegulationRun], tmp: Path, main: str, plots: bool,
                comparison: bool) -> None:
    run = runs[main]
    run.result.to_csv(tmp / "trajectory.csv")
    doc = dict(run.metrics)
    doc["others"] = {k: v.metrics for k, v in runs.items() if k != main}
    doc["setup"] = {k: asdict(v) for k, v in asdict_setup(run.setup).items()}
    (tmp / "metrics.json").write_text(dumps_json(doc))
    if plots:
        from slipwmr import plots_regulation as P

        P.all_figures(runs, main, tmp, comparison)


def asdict_setup(setup: Setup) -> dict[str, Any]:
    """The setup's parts by section name."""
    return {"robot": setup.robot, "traction": setup.traction, "regulation": setup.gains,
            "baseline": setup.baseline, "sim": setup.sim}


def reproduce(out: Path, note: Any = None, grid: bool = True) -> dict[str, Any]:
    """Sec. 4.1 with every law into ``out/<law>/`` (figures, csv, metrics), plus the grid.

    Args:
        out: target folder.
        note: optional ``callable(str)`` for progress lines.
        grid: also run the 192-start grid with the default law (``out/grid.json``).

    Returns:
        ``{"by_law": {law: metrics}, "default_law": DEFAULT_LAW, "grid": summary | None,
        "phase_figure": file name, "long_run": claim, "small_heading": claim}``; the last
        two are the numbers of :func:`phase_runs` (final errors, when the sigma-process
        began, when the robot parked, settle time).
    """
    say = note or (lambda _msg: None)
    runs = {law: simulate_regulation(law) for law in ALL_LAWS}
    by_law = {}
    for law, r in runs.items():
        pair = {law: r} if law == "baseline" else {law: r, "baseline": runs["baseline"]}
        write_outputs(pair, Path(out) / law, law, comparison=False)
        by_law[law] = r.metrics
        m = r.metrics
        say(f"{law}: " + (f"diverged at {m['diverged_at_s']:.3g} s" if m["diverged"] else
                          f"final position error {m['final_position_error_m']:.3g} m, heading "
                          f"{m['final_heading_error_rad']:.3g} rad, settle {m['settle_time_s']}"))
    from slipwmr import plots_regulation as P

    P.fig07b_baseline_comparison(runs, Path(out) / P.FIGURES[5])
    phases = phase_runs()
    P.fig08_phases({"Sec. 4.1 start, 2,000 s": phases["long_run"],
                    "start (1, 1, 1e-3), 400 s": phases["small_heading"]},
                   Path(out) / P.PHASE_FIGURE)
    phase_summary = {k: _phase_claim(r) for k, r in phases.items()}
    (Path(out) / "phases.json").write_text(json.dumps(phase_summary, indent=2) + "\n")
    for k, c in phase_summary.items():
        say(f"{k}: final position error {c['final_position_error_m']:.3g} m at "
            f"{c['t_final_s']:.0f} s, pre-manoeuvre until {c['sigma_started_at_s']} s, parked "
            f"at {c['parked_at_s']} s")
    summary = None
    if grid:
        res = simulate_grid(grid_starts(), DEFAULT_LAW)
        ok = [o for o in res if "refused" not in o]
        reach = [o for o in ok if not o["diverged"] and o["final_position_error_m"] <= 0.01
                 and o["final_heading_error_rad"] <= 0.01]
        summary = {"law": DEFAULT_LAW, "starts": len(res), "ran": len(ok),
                   "reached": len(reach),
                   "max_final_position_error_m": max(o["final_position_error_m"] for o in ok),
                   "max_final_heading_error_rad": max(o["final_heading_error_rad"] for o in ok),
                   "max_settle_time_s": max((o["settle_time_s"] or math.inf) for o in ok),
                   "outside_paper_condition": sum(not o["inside_paper_condition"] for o in ok)}
        Path(out).mkdir(parents=True, exist_ok=True)
        (Path(out) / "grid.json").write_text(json.dumps({"summary": summary, "runs": res},
                                                        indent=2, default=str) + "\n")
        say(f"grid: {len(reach)} of {len(res)} starts reach the goal")
    return {"by_law": by_law, "default_law": DEFAULT_LAW, "grid": summary,
            "phase_figure": P.PHASE_FIGURE, **phase_summary}


def phase_runs() -> dict[str, RegulationRun]:
    """The two runs that show the phases: Sec. 4.1 for 2,000 s, and (1, 1, 1e-3) for 400 s.

    Returns:
        ``{"long_run": run, "small_heading": run}`` (``corrected`` law).
    """
    long = Setup(sim=RegulationSim(t_final=2000.0, record_every=1000))
    small = Setup(sim=RegulationSim(t_final=400.0, record_every=100))
    return {"long_run": simulate_regulation(DEFAULT_LAW, Start(), long),
            "small_heading": simulate_regulation(DEFAULT_LAW, Start(1.0, 1.0, 1e-3), small)}


def _phase_claim(run: RegulationRun) -> dict[str, Any]:
    m = run.metrics
    keys = ("start", "t_final_s", "diverged", "final_position_error_m",
            "final_heading_error_rad", "settle_time_s", "premanoeuvre", "sigma_started_at_s",
            "parked_at_s", "max_wheel_speed_rad_s")
    return {k: m[k] for k in keys}


# --- CLI --------------------------------------------------------------------------------


def add_parser(subparsers: Any) -> None:
    """Register ``slipwmr regulate``."""
    p = subparsers.add_parser("regulate", help="Sec. 3.1/4.1: sigma-process regulation to the "
                                               "origin (Figs. 3-7)")
    p.add_argument("--x0", type=float, default=-2.0, help="start x of P_o [m] (-2)")
    p.add_argument("--y0", type=float, default=-1.0, help="start y of P_o [m] (-1)")
    p.add_argument("--phi0", type=float, default=math.pi / 2, help="start heading [rad] (pi/2)")
    p.add_argument("--t-final", type=float, default=None, help="horizon [s] (200)")
    p.add_argument("--law", choices=ALL_LAWS, default=DEFAULT_LAW,
                   help="corrected (default, ours), derived, paper, baseline")
    p.add_argument("--params", type=Path, default=None,
                   help="TOML: [robot] [traction] [regulation] [baseline] [sim]")
    p.add_argument("--out", type=Path, default=Path("results/regulate"), help="output folder")
    p.add_argument("--require-condition", action="store_true",
                   help="refuse starts with y10 w10 < 0 (outside the paper's condition)")
    p.add_argument("--no-baseline", action="store_true", help="skip the baseline run")
    p.add_argument("--no-plots", action="store_true", help="write csv/json only")
    p.add_argument("--world", choices=("ideal", "robot"), default="ideal",
                   help="ideal (the paper's loop, default) or robot (sampled control, "
                        "drive, sensors; TOML [control] [actuators] [sensors] "
                        "[controller_model] [estimator]; slipwmr.world)")
    from slipwmr.world.cli import add_arguments

    add_arguments(p)  # --estimator, --mc (robot world)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """``slipwmr regulate``: run, write outputs; 3 if the chosen law diverged.

    Raises:
        InvalidParameterError, SingularStateError: bad input (the CLI exits 2; nothing
            is written).
        DivergenceError: the chosen law diverged (after writing its rows and metrics).
    """
    if args.world != "robot":
        from slipwmr.world.cli import check_ideal

        check_ideal(args)
    if args.world == "robot":
        from slipwmr.world.cli import regulate

        check_output_target(args.out)
        return regulate(args)
    setup = setup_from_toml(args.params)
    if args.t_final is not None:
        setup = replace(setup, sim=replace(setup.sim, t_final=float(args.t_final)))
    start = Start(args.x0, args.y0, args.phi0)
    xs = start.state()
    for i, name in enumerate(("x0", "y0")):
        lo, hi = BOUNDS[name]
        if not lo < xs[i] < hi:
            raise InvalidParameterError(
                f"--{name} {fmt(xs[i])}: the start must lie inside the divergence bounds "
                f"({fmt(lo)}, {fmt(hi)}) m (a run leaving them counts as diverged)")
    for law in {args.law, *(() if args.no_baseline else ("baseline",))}:
        check_work(setup.sim.t_final, setup.sim.dt, auto_substeps(setup, law), f"law {law}")
    check_output_target(args.out)
    t0 = time.perf_counter()
    main = simulate_regulation(args.law, start, setup, require_condition=args.require_condition)
    runs = {args.law: main}
    if not args.no_baseline and args.law != "baseline":
        runs["baseline"] = simulate_regulation("baseline", start, setup)
    write_outputs(runs, args.out, args.law, plots=not args.no_plots)
    m = main.metrics
    print(f"regulate --law {args.law}: final position error {m['final_position_error_m']:.4g} m, "
          f"heading error {m['final_heading_error_rad']:.4g} rad, settle "
          f"{m['settle_time_s']} s, {time.perf_counter() - t0:.2f} s -> {args.out}")
    if m["diverged"]:
        res = main.result
        raise DivergenceError(
            f"law {args.law!r} diverged at t = {m['diverged_at_s']:.4g} s "
            f"({m['divergence_reason']}); {len(res)} rows before it and metrics.json written to "
            f"{args.out}", t=float(m["diverged_at_s"]), state=res.divergence.state, partial=res)
    return 0
