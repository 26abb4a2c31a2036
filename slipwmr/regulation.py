"""Sec. 3.1 / 4.1: the sigma-process regulation law in closed loop on the slip plant.

The plant is the Sec. 3.1 design model (``model_design_rhs``: linear traction of
Eq. 8 with both slips, wheel-speed inputs, the named speed regularisation
``eps_v``). The laws are the emitted ``regulation_control_<law>`` functions:

* ``corrected`` (default, ours): the derived law with ``z1 -> z1 + (bB/D) z3`` in
  ``nu1`` (see ``derive.regulation.quasi_steady_offset``); reaches the goal.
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

Singular starts: ``z3 = phi = 0`` (the sigma-process is undefined) raises
:class:`SingularStateError`. ``y10 w10 < 0`` is outside what the paper's proof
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
    LinearTraction as LinearTraction,
    RegulationGains as RegulationGains,
    RegulationSim as RegulationSim,
    RobotParams as RobotParams,
    Setup as Setup,
    Start as Start,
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


@cache
def _loop(law: str) -> Any:
    """The closed loop of ``law`` (continuous-time law inside the plant)."""
    import casadi as ca

    from slipwmr import generated as gen
    from slipwmr.engine import ClosedLoop

    rhs = gen.load("model_design_rhs")
    forces = gen.load("model_design_forces")
    info = gen.describe("model_design_rhs")
    x = ca.SX.sym("x", rhs.numel_in(0))
    u = ca.SX.sym("u", 2)
    p = ca.SX.sym("p", rhs.numel_in(2))
    if law == "baseline":
        ctl = gen.load("regulation_baseline")
        g = ca.SX.sym("gains_b", ctl.numel_in(2))
        gname, dname = "gains_b", "diag_b"
        dinfo = gen.describe("regulation_baseline")
    else:
        ctl = gen.load(f"regulation_control_{law}")
        g = ca.SX.sym("gains", ctl.numel_in(2))
        gname, dname = "gains", "diag"
        dinfo = gen.describe(f"regulation_control_{law}")
    th, diag = ctl(x, p, g)
    plant = ca.Function(f"reg_{law}_plant", [x, u, p, g], [rhs(x, th, p)],
                        ["x", "u", "p", gname], ["xdot"])
    hold = ca.Function(f"reg_{law}_law", [x, p, g], [th], ["x", "p", gname], ["u"])
    sig = ca.Function(f"reg_{law}_signals", [x, u, p, g], [diag, forces(x, th, p)],
                      ["x", "u", "p", gname], [dname, "forces"])
    dport = dinfo.output(dname)
    fport = gen.describe("model_design_forces").output("forces")
    labels = {"x": info.input("x").labels, "u": info.input("u").labels,
              "sig": [*dport.labels, *fport.labels],
              "p": info.input("p").labels, gname: dinfo.input(gname).labels}
    units = {"x": info.input("x").units, "u": info.input("u").units,
             "sig": [*dport.units, *fport.units],
             "p": info.input("p").units, gname: dinfo.input(gname).units}
    return ClosedLoop(plant, hold, signals=sig, labels=labels, units=units, name=f"reg_{law}")


def param_vectors(setup: Setup, law: str) -> dict[str, NDArray[np.float64]]:
    """The ``p`` and gains vectors of ``law``, built by name from the manifest's labels."""
    from slipwmr import generated as gen

    p = vector(gen.describe("model_design_rhs").input("p").labels, setup.robot, setup.traction)
    if law == "baseline":
        return {"p": p, "gains_b": vector(gen.describe("regulation_baseline").input(
            "gains_b").labels, setup.baseline)}
    return {"p": p, "gains": vector(gen.describe(f"regulation_control_{law}").input(
        "gains").labels, setup.gains)}


def start_diagnostics(setup: Setup, start: Start, law: str = DEFAULT_LAW
                      ) -> dict[str, float]:
    """``z3``, ``w10``, ``w20`` and ``y10 w10`` (the condition after Eq. 51) of ``law``.

    Each law has its own ``w1 = z5 + z6 - nu1(z)`` (the corrected law changes ``nu1``), so
    the values come from that law's emitted diagnostics, the same ones the run records.
    """
    from slipwmr import generated as gen

    name = f"regulation_control_{law}"
    labels = list(gen.describe(name).output("diag").labels)
    pv = param_vectors(setup, law)
    xs = start.state()
    diag = np.asarray(gen.load(name)(xs, pv["p"], pv["gains"])[1]).ravel()
    return {"z3": float(xs[2]), "w10": float(diag[labels.index("w1")]),
            "w20": float(diag[labels.index("w2")]),
            "y10_w10": float(diag[labels.index("y1w1")])}


def check_start(setup: Setup, start: Start, law: str, require_condition: bool = False
                ) -> None:
    """Refuse starts outside what the sigma-process law covers.

    Raises:
        SingularStateError: ``phi0 = 0`` (``z3 = 0``, Eq. 25 undefined), or, with
            ``require_condition``, ``y10 w10 < 0`` (the paper's condition after Eq. 51).
    """
    if law == "baseline":
        return
    xs = start.state()
    if abs(xs[2]) < 1e-9:
        raise SingularStateError(
            f"phi0 = {start.phi0}: the sigma-process (Eq. 25) divides by z3 = phi, which is 0 "
            "at the start; turn the robot first (any nonzero heading) or use --law baseline")
    if require_condition:
        d = start_diagnostics(setup, start, law)
        if d["y10_w10"] < 0:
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
        # keep every step up to the divergence (the rows a user needs to see it happen)
        t_end = min(sim.t_final, res.divergence.t + sim.dt * sim.record_every)
        n = max(1, round(t_end / sim.dt))
        res = simulate(loop, start.state(), None, pv, n * sim.dt, sim.dt, sub, 1, BOUNDS,
                       on_divergence="truncate")
    m = metrics(res, law, setup, start)
    return RegulationRun(law, res, m, setup, start)


def stiff_rate(setup: Setup, law: str) -> float:
    """Fastest plant rate at rest [1/s]: the slip forces' ``d F/d v`` times ``M^-1``.

    Lateral: ``|beta| (2/eps_v) A`` with ``A = (m d^2 + I)/(m I)`` (never cancelled: the
    lateral dynamics are the unactuated ones). Longitudinal: ``alpha/eps_v (m b^2 + I)/(m
    I)``, which the sigma-process laws cancel (they ask for forces) but the baseline's
    wheel-speed commands do not.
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


def _settle_time(t: NDArray[np.float64], pos: NDArray[np.float64], phi: NDArray[np.float64]
                 ) -> float | None:
    inside = (pos < SETTLE_POS_M) & (np.abs(phi) < SETTLE_PHI_RAD)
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
    out: dict[str, Any] = {
        "law": law,
        "diverged": diverged,
        "diverged_at_s": float(res.divergence.t) if diverged else None,
        "divergence_reason": res.divergence.reason if diverged else None,
        "final_pose": [float(x0[-1]), float(y0[-1]), float(phi[-1])],
        "final_position_error_m": float(pos[-1]),
        "final_heading_error_rad": float(abs(math.atan2(math.sin(phi[-1]), math.cos(phi[-1])))),
        "settle_time_s": None if diverged else _settle_time(t, pos, phi),
        "phi_monotone": bool(np.all(sgn * dphi <= tol) and np.all(sgn * phi >= -tol)),
        "max_wheel_speed_rad_s": float(np.max(np.abs(th))),
        "final_wheel_speed_rad_s": float(np.max(np.abs(th[:, -1]))),
        "max_abs_slip_ratio": float(max(np.max(np.abs(res["sr1"])), np.max(np.abs(res["sr2"])))),
        "max_lateral_slip_speed_m_s": float(np.max(np.abs(res["eta_dot"]))),
        "y10_w10": float(res["y1w1"][0]) if "y1w1" in res else None,
        "inside_paper_condition": bool(res["y1w1"][0] >= 0) if "y1w1" in res else None,
        "wall_time_s": float(res.meta.get("wall_time_s", float("nan"))),
        "steps": int(round(t[-1] / res.meta["dt_control"]) * res.meta["substeps"]),
        "t_final_s": float(t[-1]),
        "eps_v": setup.traction.eps_v,
        "k1": setup.gains.k1, "K": setup.gains.K, "L": setup.gains.L,
        "start": asdict(start),
    }
    if law != "baseline" and not diverged:
        out.update(decay_rates(res, setup))
    return out


def decay_rates(res: Any, setup: Setup) -> dict[str, float | None]:
    """Fitted rates: ``-d ln|phi|/dt`` late in the run (Eq. 32: k1), ``-d ln|w_i|/dt`` (K, L).

    Fits use the rows where the quantity is above 1e-9 of its start (numerical floor)
    and, for ``phi``, ``t > 5/L`` (after the ``w2`` transient of Eq. 48).
    """
    t = res.t

    def rate(y: NDArray[np.float64], t_min: float) -> float | None:
        a = np.abs(y)
        sel = (t >= t_min) & (a > 1e-9 * max(a[0], 1e-300)) & (a > 1e-12)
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
        ``{"by_law": {law: metrics}, "default_law": DEFAULT_LAW, "grid": summary | None}``.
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
    return {"by_law": by_law, "default_law": DEFAULT_LAW, "grid": summary}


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
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """``slipwmr regulate``: run, write outputs; 3 if the chosen law diverged.

    Raises:
        InvalidParameterError, SingularStateError: bad input (the CLI exits 2; nothing
            is written).
        DivergenceError: the chosen law diverged (after writing its rows and metrics).
    """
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
