"""Sec. 3.2 and 4.2: turning at the friction limit, end to end (``slipwmr turn``).

The closed loop is the full slip plant (``model_full_rhs``: Eqs. 1a, 1b, 2-6 with torque
inputs) under the sampled turning controller (``turning_controller``: the ESC of Eqs.
56-59 on the *observed* lateral force, the speed law of Eq. 66 with its sign corrected,
our Sec. 3.2.4 force-tracking torques), with the observer and the ESC integral as
continuous controller states (``turning_controller_dynamics``: Eqs. 56, 69-70, 73).

Tyre (issue 6, item 1). The paper gives no coefficients. We use the Magic Formula of
Eq. 6 with ``K1 = mu * normal load`` (``D = mu F_z``) and shape coefficients from
Pacejka's typical values: shape factor ``C = 1.3`` for lateral and ``C = 1.65`` for
longitudinal force, stiffness factor ``B = 10`` (the values commonly quoted from H. B.
Pacejka, *Tire and Vehicle Dynamics*, Butterworth-Heinemann; not re-checked against the
book here). The longitudinal ones lie inside the ranges of the Pacejka '94 parameter
guide, http://www.edy.es/dev/docs/pacejka-94-parameters-explained-a-comprehensive-guide/
(shape 1.4-1.8, curvature -20..1). Curvature ``E = -1`` lateral and ``E = 0``
longitudinal. Only ``K1`` depends on the ground:
the peak force is ``K1`` exactly (``derive.turning.tyre_peak_inner``): the lateral
peak is ``mu m g`` (axle) at ``|sa| = 0.186 rad``, the longitudinal peak
``mu m g / 2`` per wheel at ``sr = 0.140`` (:func:`tyre_peaks`).

Gains (issue 6, item 2), one documented rule in ``mu`` (:meth:`TurningGains.rule`), all
forces scaled by the friction force ``mu m g``:

* ``lam = 0.5`` 1/s (the paper's).
* ``alpha = 0.1 mu m g`` (5 N at ``mu = 0.3``). The paper's ``alpha = 0.5`` N is fragile:
  measured at ``mu = 0.3, v = 2``, the loop never captures a sliding surface and F3
  stays near 0 (mean |F3| = 2 % of the peak). The switching function's surfaces are
  ``alpha/2`` apart; the observed force carries a filter ripple of ~0.3-0.9 N and the
  loop (force tracking ~1 ms, filter ``T_f``) lets ``s`` move by ``(|G| gamma +
  lam |e|) * delay`` before the switching acts, so ``alpha/2`` must exceed both. With
  ``alpha`` proportional to the friction force the margin is the same on every ground.
* ``gamma = 0.2`` m/s^2: the switching amplitude of ``u1`` is ``gamma I/(b d) = 9 N``,
  below the wheels' longitudinal limit together with the steady ``u1 = F3 d/b``.
* ``F3_ref = 1.1 mu m g``: an upper bound of F3 (no tyre exceeds ``mu F_z``).
* ``k_v = 0.5`` m/s^2, ``N_obs = 1.5 mu m g`` (> max |F3|, Eq. 71), ``T_f = 5`` ms,
  ``F_lim = 0.9 mu m g / 2`` (below each wheel's longitudinal peak).

Sampling: control at 1 kHz, 10 RK4 sub-steps (the observer's switching runs at the
sub-step, 10 kHz).
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from slipwmr.errors import DivergenceError, InvalidParameterError
from slipwmr.outputs import atomic_output_dir, check_output_target, dumps_json
from slipwmr.params import (  # the dataclasses live in params; re-exported from here
    Config,
    RobotParams,
    check_work,
    fmt,
    fmt_num,
    full_plant_params,
    load_config,
    require,
)
from slipwmr.params import ReferenceGains as ReferenceGains
from slipwmr.params import TurningGains as TurningGains
from slipwmr.params import TurningSim as TurningSim
from slipwmr.params import TyreParams as TyreParams

__all__ = [
    "ReferenceGains",
    "TurnRun",
    "TurningGains",
    "TurningSim",
    "TyreParams",
    "add_parser",
    "full_plant_params",
    "grid",
    "run",
    "simulate_turn",
    "tyre_peaks",
]

CONTROLLERS: dict[str, str] = {
    "esc": "turning_controller",
    "eq66_printed": "turning_controller_eq66_printed",
    "sa_regulator": "turning_sa_regulator",
    "pure_rolling": "turning_pure_rolling",
}
#: controller states: ESC integral (Eq. 56), observer (Eq. 69), filtered F3 (Eq. 73)
XC_LABELS: tuple[str, ...] = ("s_int", "zeta_hat", "F3_hat")
XC_UNITS: tuple[str, ...] = ("N", "1/s", "N")
GRID_MU: tuple[float, ...] = (0.3, 0.5, 0.7)
GRID_SPEED: tuple[float, ...] = (1.0, 2.0, 3.0)
#: the fastest forward speed a turn may ask for [m/s] (a wheeled robot; keeps every
#: derived quantity, e.g. the radius limit ``m v^2 / F3_peak``, finite)
MAX_SPEED = 20.0
#: divergence bounds on recorded columns: a Sec. 4.1 robot turning at <= MAX_SPEED never
#: gets there (as regulation.BOUNDS); leaving them, or a non-finite row, is a divergence
BOUNDS: dict[str, tuple[float, float]] = {
    "x0": (-1e4, 1e4), "y0": (-1e4, 1e4), "eta_dot": (-50.0, 50.0), "v1": (-50.0, 50.0),
    "v2": (-50.0, 50.0), "th1_dot": (-1e4, 1e4), "th2_dot": (-1e4, 1e4),
    "tau1": (-1e4, 1e4), "tau2": (-1e4, 1e4),
}


# --- tyre -------------------------------------------------------------------------------


@dataclass(frozen=True)
class TyrePeaks:
    """Peaks of the tyre curves (computed from the emitted ``turning_tyre``).

    Attributes:
        f3_peak_N: lateral peak (axle, both wheels) [N].
        sa_peak: slip angle of the positive F3 peak (negative: left turn) [rad].
        sa_band: slip-angle interval where |F3| >= 97 % of the peak.
        fx_peak_N: longitudinal peak per wheel [N].
        sr_peak: slip ratio at the longitudinal peak.
    """

    f3_peak_N: float
    sa_peak: float
    sa_band: tuple[float, float]
    fx_peak_N: float
    sr_peak: float


def _tyre_fn() -> Any:
    from slipwmr.generated import load

    return load("turning_tyre")


def tyre_curves(tyre: TyreParams, robot: RobotParams, sa: ArrayLike, sr: ArrayLike
                ) -> NDArray[np.float64]:
    """Eq. 6: rows ``[F3(sa), Fx(sr), dF3/dsa, dFx/dsr]`` at the given slips (columns)."""
    from slipwmr.generated import describe

    f = _tyre_fn()
    pf = tyre.p_full(robot)
    p = np.array([pf[n] for n in describe("turning_tyre").input("p").labels])
    slips = np.vstack([np.atleast_1d(np.asarray(sa, float)),
                       np.atleast_1d(np.asarray(sr, float))])
    n = slips.shape[1]
    return np.asarray(f.map(n)(slips, np.tile(p[:, None], n)))


def _bisect(g: Any, lo: float, hi: float) -> float:
    """Root of ``g`` in ``[lo, hi]`` where ``g`` changes sign (60 halvings)."""
    glo = g(lo)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if (g(mid) > 0) == (glo > 0):
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def tyre_peaks(tyre: TyreParams, robot: RobotParams) -> TyrePeaks:
    """Peak forces and the slips at the peaks (bisection of the emitted slopes)."""
    s = np.linspace(0.0, 1.0, 20001)
    cur = tyre_curves(tyre, robot, -s, s)
    i3, ix = int(np.argmax(cur[0])), int(np.argmax(cur[1]))
    band = -s[cur[0] >= 0.97 * cur[0, i3]]
    lo3, hi3 = s[max(i3 - 1, 0)], s[min(i3 + 1, len(s) - 1)]
    lox, hix = s[max(ix - 1, 0)], s[min(ix + 1, len(s) - 1)]
    sa_abs = _bisect(lambda q: float(tyre_curves(tyre, robot, -q, q)[2, 0]), lo3, hi3)
    sr_pk = _bisect(lambda q: float(tyre_curves(tyre, robot, -q, q)[3, 0]), lox, hix)
    f3 = float(tyre_curves(tyre, robot, -sa_abs, sr_pk)[0, 0])
    fx = float(tyre_curves(tyre, robot, -sa_abs, sr_pk)[1, 0])
    return TyrePeaks(f3, -float(sa_abs), (float(band.min()), float(band.max())), fx,
                     float(sr_pk))


# --- simulation --------------------------------------------------------------------------


@dataclass
class TurnRun:
    """One turning run: its result, metrics and the parameters used."""

    result: Any
    metrics: dict[str, Any]
    controller: str
    tyre: TyreParams
    gains: TurningGains
    peaks: TyrePeaks
    extra: dict[str, Any] = field(default_factory=dict)


def circle_radius(x: NDArray[np.float64], y: NDArray[np.float64]) -> float:
    """Least-squares circle through the points (Kasa fit); the radius [m]."""
    A = np.c_[2 * x, 2 * y, np.ones_like(x)]
    sol, *_ = np.linalg.lstsq(A, x**2 + y**2, rcond=None)
    return float(np.sqrt(sol[2] + sol[0] ** 2 + sol[1] ** 2))


def _renamed(f: Any, names: Mapping[str, str]) -> Any:
    """``f`` with inputs renamed (``{"p": "p_model"}``), same outputs, same graph."""
    import casadi as ca

    syms = [ca.MX.sym(names.get(f.name_in(i), f.name_in(i)), f.sparsity_in(i))
            for i in range(f.n_in())]
    return ca.Function(f"{f.name()}_model", syms, f.call(syms),
                       [s.name() for s in syms], list(f.name_out()))


def _loop(controller: str, mismatch: bool = False) -> Any:
    """The turning closed loop of ``controller``.

    Args:
        controller: a key of :data:`CONTROLLERS`.
        mismatch: the controller (and its observer, the controller dynamics) reads its
            own parameter vector ``p_model`` while the plant and the recorded signals read
            ``p``: a controller designed for a robot or ground other than the real one.
    """
    from slipwmr import generated as gen
    from slipwmr.engine import ClosedLoop

    if controller not in CONTROLLERS:
        raise InvalidParameterError(f"controller = {controller!r}: must be one of "
                                    f"{sorted(CONTROLLERS)}")
    # xc columns are the states (the dynamics' outputs are their rates)
    if not mismatch:
        return ClosedLoop.from_generated("model_full_rhs", CONTROLLERS[controller],
                                         "turning_controller_dynamics", "turning_signals",
                                         labels={"xc": XC_LABELS}, units={"xc": XC_UNITS},
                                         name=f"turn_{controller}")
    rename = {"p": "p_model"}
    labels: dict[str, Sequence[str]] = {"xc": XC_LABELS}
    units: dict[str, Sequence[str]] = {"xc": XC_UNITS}
    for name in (CONTROLLERS[controller], "turning_controller_dynamics"):
        for port in gen.describe(name).inputs:
            labels[rename.get(port.name, port.name)] = port.labels
            units[rename.get(port.name, port.name)] = port.units
    for group in ("x", "u"):  # the plant's, from its manifest entry
        labels.pop(group, None)
        units.pop(group, None)
    return ClosedLoop.from_generated(
        "model_full_rhs", _renamed(gen.load(CONTROLLERS[controller]), rename),
        _renamed(gen.load("turning_controller_dynamics"), rename), "turning_signals",
        labels=labels, units=units, name=f"turn_{controller}_mismatch")


def simulate_turn(mu: float | None = None, speed: float = 2.0, *,
                  robot: RobotParams | None = None, tyre: TyreParams | None = None,
                  gains: TurningGains | None = None, sim: TurningSim | None = None,
                  controller: str = "esc", references: ReferenceGains | None = None,
                  model_robot: RobotParams | None = None,
                  model_tyre: TyreParams | None = None) -> TurnRun:
    """Sec. 4.2: start at ``[0, 0, 0]`` at ``speed``, hold ``speed``, turn at the limit.

    A run that leaves :data:`BOUNDS`, turns non-finite or ends before the horizon is
    truncated before the first bad row and flagged (``metrics["diverged"]``, the reason);
    its fitted quantities (radius, steady slip) are ``None``: never fitted from a few rows.

    Args:
        mu: friction coefficient; when given it replaces ``tyre.mu`` (default: the tyre's).
        speed: initial and desired forward speed [m/s], in ``(0, MAX_SPEED]``.
        robot, tyre, gains, sim, references: parameter sets (defaults: Sec. 4.1 robot,
            the module's tyre, :meth:`TurningGains.rule`).
        controller: ``"esc"`` (the paper's, corrected), ``"eq66_printed"`` (Eq. 66 as
            printed), ``"sa_regulator"`` or ``"pure_rolling"`` (references).
        model_robot, model_tyre: what the controller believes (default: the plant's).
            When either is given, the controller and observer read ``p_model`` built
            from them (:func:`_loop` with ``mismatch=True``); the default gains follow
            the rule of the model, and the references use the model's peaks.

    Raises:
        InvalidParameterError: a rule of the parameters is broken.
    """
    from slipwmr.engine import simulate

    require(math.isfinite(speed) and 0 < speed <= MAX_SPEED, "speed", speed,
             f"must lie in (0, {fmt(MAX_SPEED)}] m/s (the turning law divides by the forward "
             "speed, Eq. 54; faster is not a wheeled robot)")
    robot = robot or RobotParams()
    tyre = tyre or TyreParams()
    if mu is not None:
        tyre = replace(tyre, mu=mu)
    mismatch = model_robot is not None or model_tyre is not None
    m_robot = model_robot or robot
    m_tyre = model_tyre or tyre
    gains = gains or TurningGains.rule(m_tyre, m_robot)
    gains.check_against(m_tyre, m_robot)
    sim = sim or TurningSim()
    refs = references or ReferenceGains()
    peaks = tyre_peaks(tyre, robot)
    m_peaks = tyre_peaks(m_tyre, m_robot) if mismatch else peaks
    loop = _loop(controller, mismatch)
    params: dict[str, Any] = {"p": full_plant_params(robot, tyre),
                              "gains": gains.vector(speed)}
    if mismatch:
        params["p_model"] = full_plant_params(m_robot, m_tyre)
    radius_limit = m_robot.m * speed**2 / m_peaks.f3_peak_N
    extra: dict[str, Any] = {}
    if controller == "sa_regulator":
        params["gains_ref"] = [m_peaks.sa_peak, refs.k_sa]
        extra["sa_opt"] = m_peaks.sa_peak
    if controller == "pure_rolling":
        extra["radius_cmd_m"] = refs.radius_factor * radius_limit
        params["gains_pr"] = [speed, extra["radius_cmd_m"], refs.k_w]
    p_vec = {k: (np.array([v[n] for n in loop.param_labels[k]]) if isinstance(v, dict) else v)
             for k, v in params.items()}
    w0 = speed / robot.r
    x0 = [0.0, 0.0, 0.0, 0.0, speed, speed, w0, w0]
    xc0 = [0.0, 0.0, 0.0]  # zeta(x0) = 0: straight, equal wheel spins
    t0 = time.perf_counter()
    res = simulate(loop, x0, xc0, p_vec, sim.t_final, sim.dt, int(sim.substeps),
                   int(sim.record_every), BOUNDS, on_divergence="truncate")
    wall = time.perf_counter() - t0
    metrics = turning_metrics(res, tyre, robot, peaks, speed, wall, sim)
    metrics["controller"] = controller
    metrics["model_mismatch"] = mismatch
    metrics.update(extra)
    return TurnRun(res, metrics, controller, tyre, gains, peaks, extra)


#: fewest recorded rows a steady-state fit (radius, slip) uses
MIN_FIT_ROWS = 10


def divergence_of(res: Any, sim: TurningSim) -> tuple[str, float] | None:
    """``(reason, t)`` if the run diverged or ended before the horizon, else ``None``."""
    if res.divergence is not None:
        return str(res.divergence.reason), float(res.divergence.t)
    t_end = float(res.t[-1]) if len(res.t) else 0.0
    if t_end < sim.t_final - 0.5 * sim.dt * sim.record_every:
        return "ended before the horizon", t_end
    return None


def turning_metrics(res: Any, tyre: TyreParams, robot: RobotParams, peaks: TyrePeaks,
                    speed: float, wall: float, sim: TurningSim) -> dict[str, Any]:
    """Issue 6, item 3: the metrics of one run (``None`` where a diverged run has none)."""
    t = res.t
    div = divergence_of(res, sim)
    limit = robot.m * speed**2 / peaks.f3_peak_N
    lo, hi = min(peaks.sa_band), max(peaks.sa_band)
    base: dict[str, Any] = {
        "mu": tyre.mu,
        "speed_m_s": speed,
        "f3_peak_N": peaks.f3_peak_N,
        "sa_peak_rad": peaks.sa_peak,
        "sa_peak_band_rad": [lo, hi],
        "radius_limit_m": limit,
        "point_mass_radius_limit_m": speed**2 / (tyre.mu * robot.g),
        "wall_time_s": wall,
        "rows": int(len(t)),
        "steps": int(round(t[-1] / sim.dt)) if len(t) else 0,
        "rk4_steps": (int(round(t[-1] / sim.dt)) if len(t) else 0) * int(sim.substeps),
        "diverged": None if div is None else div[0],
        "diverged_at_s": None if div is None else div[1],
        "t_final_s": float(t[-1]) if len(t) else 0.0,
    }
    half = t >= t[-1] / 2 if len(t) else np.zeros(0, bool)
    if div is not None or int(half.sum()) < MIN_FIT_ROWS:
        # no steady state to fit: say so rather than fit a circle through a few rows
        for k in ("f3_steady_over_peak", "f3_min_over_peak_last_half", "steady_radius_m",
                  "radius_over_limit", "mean_speed_last_half_m_s",
                  "radius_limit_at_mean_speed_m", "steady_slip_angle_rad",
                  "steady_slip_angle_in_peak_band", "speed_rms_error_m_s",
                  "observer_rms_error_N", "torque_rms_Nm"):
            base[k] = None
        return base
    f3 = res.column("F3")
    sa = res.column("sa")
    radius = circle_radius(res.column("x_c")[half], res.column("y_c")[half])
    sa_steady = float(np.mean(sa[half]))
    v_mean = float(np.mean(res.column("v")[half]))
    return {
        **base,
        "f3_steady_over_peak": float(np.mean(np.abs(f3[half])) / peaks.f3_peak_N),
        "f3_min_over_peak_last_half": float(np.min(np.abs(f3[half])) / peaks.f3_peak_N),
        "steady_radius_m": radius,
        "radius_over_limit": radius / limit,
        "mean_speed_last_half_m_s": v_mean,
        "radius_limit_at_mean_speed_m": robot.m * v_mean**2 / peaks.f3_peak_N,
        "steady_slip_angle_rad": sa_steady,
        "steady_slip_angle_in_peak_band": bool(lo <= sa_steady <= hi),
        "speed_rms_error_m_s": float(np.sqrt(np.mean((res.column("v") - speed) ** 2))),
        "observer_rms_error_N": float(np.sqrt(np.mean(res.column("F3_obs_err") ** 2))),
        "torque_rms_Nm": float(np.sqrt(np.mean(res.u**2))),
    }


BARS: dict[str, str] = {
    "radius": "|steady_radius_m / radius_limit_m - 1| <= 0.03",
    "f3": "f3_steady_over_peak >= 0.97",
    "speed": "speed_rms_error_m_s < 0.01 speed",
    "observer": "observer_rms_error_N < 0.02 f3_peak_N",
}


def bars(metrics: Mapping[str, Any]) -> dict[str, bool]:
    """Issue 6, item 4: which bars a run meets (none, for a run without a steady state)."""
    if metrics.get("diverged") is not None or metrics.get("steady_radius_m") is None:
        return dict.fromkeys(BARS, False)
    return {
        "radius": abs(metrics["radius_over_limit"] - 1) <= 0.03,
        "f3": metrics["f3_steady_over_peak"] >= 0.97,
        "speed": metrics["speed_rms_error_m_s"] < 0.01 * metrics["speed_m_s"],
        "observer": metrics["observer_rms_error_N"] < 0.02 * metrics["f3_peak_N"],
    }


def grid(mus: Sequence[float] = GRID_MU, speeds: Sequence[float] = GRID_SPEED,
         **kwargs: Any) -> list[dict[str, Any]]:
    """Issue 6, item 4: metrics and bars on ``mu x speed`` (one rule, :meth:`TurningGains.rule`)."""
    out = []
    for mu in mus:
        for v in speeds:
            run_ = simulate_turn(mu, v, **kwargs)
            out.append({**run_.metrics, "bars": bars(run_.metrics)})
    return out


# --- CLI ---------------------------------------------------------------------------------


def add_parser(subparsers: Any) -> None:
    """Register ``slipwmr turn``."""
    p = subparsers.add_parser("turn", help="Sec. 3.2/4.2: turn at the friction limit (ESC)")
    p.add_argument("--mu", type=float, default=None,
                   help="friction coefficient (default: [tyre] mu of --params, else 0.3)")
    p.add_argument("--speed", type=float, default=2.0, help="initial and desired speed [m/s]")
    p.add_argument("--t-final", type=float, default=None,
                   help="horizon [s] (default: [sim] t_final of --params, else 10)")
    p.add_argument("--params", type=Path, default=None,
                   help="TOML file: [robot], [tyre], [turning] (gains), [references], [sim]")
    p.add_argument("--out", type=Path, default=Path("results/turn"), help="output folder")
    p.add_argument("--no-references", action="store_true",
                   help="skip the slip-angle regulator and pure-rolling references")
    p.add_argument("--no-plots", action="store_true", help="write csv/json only")
    p.add_argument("--grid", action="store_true",
                   help="also run mu in {0.3, 0.5, 0.7} x v in {1, 2, 3} m/s (grid.json)")
    p.add_argument("--world", choices=("ideal", "robot"), default="ideal",
                   help="ideal (the paper's loop, default) or robot (sampled control, "
                        "drive, sensors; TOML [control] [actuators] [sensors] "
                        "[controller_model] [estimator]; slipwmr.world)")
    from slipwmr.world.cli import add_arguments

    add_arguments(p)  # --estimator, --mc (robot world)
    p.set_defaults(func=run)


def _from_config(cfg: Config, mu: float | None) -> tuple[TyreParams, TurningGains | None]:
    """The tyre (``--mu`` replacing the file's) and the gains of ``[turning]``, validated."""
    tyre = cfg.tyre
    if mu is not None:
        require(math.isfinite(mu) and mu > 0, "mu", mu, "must be > 0 (a friction coefficient)")
        tyre = replace(tyre, mu=mu)
    return tyre, cfg.turning_gains(tyre)


def write_outputs(out: Path, mu: float, speed: float, *, robot: RobotParams,
                  tyre: TyreParams, gains: TurningGains | None, refs: ReferenceGains,
                  sim: TurningSim, references: bool = True, plots: bool = True,
                  with_grid: bool = False) -> dict[str, Any]:
    """Run the ESC turn (and references, grid); write figures, CSV and ``metrics.json``.

    ``out`` is replaced as a whole when everything is written
    (:func:`slipwmr.outputs.atomic_output_dir`). A diverging ESC run still writes its
    rows and metrics (whole); the caller decides the exit (``run`` raises).

    Returns:
        The metrics written to ``out/metrics.json`` (plus ``"grid"`` rows if run).
    """
    with atomic_output_dir(out) as tmp:
        return _write_into(tmp, mu, speed, robot=robot, tyre=tyre, gains=gains, refs=refs,
                           sim=sim, references=references, plots=plots, with_grid=with_grid)


def _write_into(out: Path, mu: float, speed: float, *, robot: RobotParams,
                tyre: TyreParams, gains: TurningGains | None, refs: ReferenceGains,
                sim: TurningSim, references: bool, plots: bool, with_grid: bool
                ) -> dict[str, Any]:
    main = simulate_turn(mu, speed, robot=robot, tyre=tyre, gains=gains, sim=sim,
                         references=refs)
    main.result.to_csv(out / "trajectory.csv")
    metrics: dict[str, Any] = dict(main.metrics)
    metrics["bars"] = bars(main.metrics)
    metrics["gains"] = asdict(main.gains)
    metrics["tyre"] = asdict(main.tyre)
    runs = {"esc": main}
    diverged = main.metrics["diverged"] is not None
    if references and not diverged:
        for name in ("sa_regulator", "pure_rolling"):
            runs[name] = simulate_turn(mu, speed, robot=robot, tyre=tyre, gains=gains,
                                       sim=sim, controller=name, references=refs)
        metrics["references"] = {k: r.metrics for k, r in runs.items() if k != "esc"}
    (out / "metrics.json").write_text(dumps_json(metrics))
    if with_grid and not diverged:
        rows = grid(robot=robot, tyre=tyre, sim=sim, references=refs)
        (out / "grid.json").write_text(dumps_json(rows))
        metrics["grid"] = rows
    if plots and not diverged:
        from slipwmr import plots_turning as pt

        pt.fig02_traction(out / "fig02_traction.png", {  # plots draw, turning computes
            mu_: (tyre_curves(replace(tyre, mu=mu_), robot, -pt.FIG02_SA, pt.FIG02_SR),
                  tyre_peaks(replace(tyre, mu=mu_), robot)) for mu_ in pt.FIG02_MUS})
        pt.fig08_trajectory(out / "fig08_trajectory.png", main)
        pt.fig09_lateral_slip(out / "fig09_lateral_slip.png", main)
        pt.fig10_lateral_force(out / "fig10_lateral_force.png", main)
        pt.fig11_wheel_torques(out / "fig11_wheel_torques.png", main)
        if len(runs) > 1:
            pt.fig12_references(out / "fig12_references.png", runs)
    return metrics


def reproduce(out: Path, note: Any = print) -> dict[str, Any]:
    """``slipwmr reproduce``'s turning part: Sec. 4.2, references, the grid, printed Eq. 66.

    Writes ``out/metrics.json``, ``out/grid.json``, ``out/trajectory.csv``, the figures,
    and ``out/speed_law_paper/`` (the printed speed law of Eq. 66, for the report), all
    into ``out`` as one atomic folder.

    Returns:
        ``{"main": metrics, "grid": rows, "speed_law_paper": metrics}``.
    """
    robot, tyre, refs, sim = RobotParams(), TyreParams(), ReferenceGains(), TurningSim()
    with atomic_output_dir(out) as tmp:
        metrics = _write_into(tmp, tyre.mu, 2.0, robot=robot, tyre=tyre, gains=None,
                              refs=refs, sim=sim, references=True, plots=True,
                              with_grid=True)
        if metrics["diverged"] is not None:
            raise DivergenceError(f"the Sec. 4.2 turn diverged ({metrics['diverged']})",
                                  t=float(metrics["diverged_at_s"]), state=None)
        rows = metrics.pop("grid")
        for r in rows:
            r["meets_bars"] = all(r["bars"].values())
        note(f"turn mu = {fmt(metrics['mu'])}, v = 2 m/s: |F3|/peak = "
             f"{fmt_num(metrics['f3_steady_over_peak'], '.4f')}, radius / limit = "
             f"{fmt_num(metrics['radius_over_limit'], '.4f')}; grid: "
             f"{sum(r['meets_bars'] for r in rows)}/{len(rows)} meet the bars")
        printed = simulate_turn(tyre.mu, 2.0, robot=robot, tyre=tyre, sim=sim,
                                controller="eq66_printed").metrics
        (tmp / "speed_law_paper").mkdir()
        (tmp / "speed_law_paper" / "metrics.json").write_text(dumps_json(printed))
    note("printed Eq. 66: " + (f"diverged at t = {fmt(printed['diverged_at_s'])} s "
                               f"({printed['diverged']})" if printed["diverged"] else
                               f"speed rms error {fmt(printed['speed_rms_error_m_s'])} m/s"))
    return {"main": metrics, "grid": rows, "speed_law_paper": printed}


def run(args: argparse.Namespace) -> int:
    """``slipwmr turn``: one run plus references; figures, ``trajectory.csv``, ``metrics.json``.

    Raises:
        InvalidParameterError: bad input (the CLI exits 2; nothing is written).
        DivergenceError: the ESC run diverged or ended early (after writing its rows and
            metrics, whole).
    """
    if args.world != "robot":
        from slipwmr.world.cli import check_ideal

        check_ideal(args)
    if args.world == "robot":
        from slipwmr.world.cli import turn

        check_output_target(args.out)
        return turn(args)
    cfg = load_config(args.params)
    tyre, gains = _from_config(cfg, args.mu)
    sim = cfg.turning_sim
    if args.t_final is not None:
        sim = replace(sim, t_final=float(args.t_final))
    require(math.isfinite(args.speed) and 0 < args.speed <= MAX_SPEED, "speed", args.speed,
            f"must lie in (0, {fmt(MAX_SPEED)}] m/s (the turning law divides by the forward "
            "speed, Eq. 54)")
    (gains or TurningGains.rule(tyre, cfg.robot)).check_against(tyre, cfg.robot)
    runs = (1 if args.no_references else 3) + (9 if getattr(args, "grid", False) else 0)
    check_work(sim.t_final * runs, sim.dt, sim.substeps, f"turn ({runs} runs, together)")
    check_output_target(args.out)
    out: Path = args.out
    metrics = write_outputs(out, tyre.mu, args.speed, robot=cfg.robot, tyre=tyre, gains=gains,
                            refs=cfg.references, sim=sim, references=not args.no_references,
                            plots=not args.no_plots, with_grid=getattr(args, "grid", False))
    m = metrics
    if m["diverged"] is not None:
        raise DivergenceError(
            f"turn: {m['diverged']}; {m['rows']} recorded row(s) before it and "
            f"metrics.json written to {out} (no radius is fitted from a diverging run)",
            t=float(m["diverged_at_s"]), state=None)
    if "grid" in metrics:
        rows = metrics["grid"]
        failed = [(r["mu"], r["speed_m_s"]) for r in rows if not all(r["bars"].values())]
        print(f"turn grid: {len(rows) - len(failed)}/{len(rows)} runs meet every bar"
              + (f"; failing (mu, v): {failed}" if failed else ""))
    print(f"turn: mu = {fmt(m['mu'])}, v = {fmt(m['speed_m_s'])} m/s: |F3|/peak = "
          f"{fmt_num(m['f3_steady_over_peak'], '.4f')}, radius "
          f"{fmt_num(m['steady_radius_m'], '.4f')} m (limit "
          f"{fmt_num(m['radius_limit_m'], '.4f')} m), speed rms "
          f"{fmt_num(m['speed_rms_error_m_s'], '.2e')} m/s, "
          f"observer rms {fmt_num(m['observer_rms_error_N'], '.3f')} N, wall "
          f"{m['wall_time_s']:.2f} s "
          f"-> {out}")
    return 0
