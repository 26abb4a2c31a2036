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
import json
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from slipwmr.errors import InvalidParameterError
from slipwmr.params import RobotParams, check_finite, load_toml, override, require

__all__ = [
    "ReferenceGains",
    "TurnRun",
    "TurningGains",
    "TurningSim",
    "TyreParams",
    "add_parser",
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


# --- parameters ------------------------------------------------------------------------


@dataclass(frozen=True)
class TyreParams:
    """Eq. 6 Magic Formula coefficients (see the module docstring for the source).

    Attributes:
        mu: friction coefficient; ``K1 = mu * normal load``.
        B_lat, C_lat, E_lat: lateral stiffness (per rad), shape and curvature factors.
        B_lon, C_lon, E_lon: longitudinal ones.
        eps_v: the plant's speed regularisation [m/s].
    """

    mu: float = 0.3
    B_lat: float = 10.0
    C_lat: float = 1.3
    E_lat: float = -1.0
    B_lon: float = 10.0
    C_lon: float = 1.65
    E_lon: float = 0.0
    eps_v: float = 1e-3

    def __post_init__(self) -> None:
        check_finite(self)
        require(self.mu > 0, "tyre.mu", self.mu, "must be > 0 (a friction coefficient)")
        require(self.mu <= 1.5, "tyre.mu", self.mu, "must be <= 1.5 (rubber on ground)")
        for lat in ("lat", "lon"):
            B, C, E = (getattr(self, f"{k}_{lat}") for k in "BCE")
            require(B > 0, f"tyre.B_{lat}", B, "must be > 0 (traction grows with slip)")
            require(1 < C < 2, f"tyre.C_{lat}", C,
                     "must lie in (1, 2): C > 1 gives the curve a peak, C < 2 keeps the force "
                     "from changing sign at large slip")
            require(E < 1, f"tyre.E_{lat}", E,
                     "must be < 1: E >= 1 makes the Magic Formula's inner argument "
                     "non-increasing in slip")
        require(self.eps_v > 0, "tyre.eps_v", self.eps_v, "must be > 0")

    def p_full(self, robot: RobotParams) -> dict[str, float]:
        """The ``p`` input of ``model_full_rhs`` by label (``K1y`` axle, ``K1x`` per wheel)."""
        w = robot.m * robot.g
        return {"m": robot.m, "I": robot.I, "I_w": robot.I_w, "b": robot.b, "d": robot.d,
                "r": robot.r, "K1x": self.mu * w / 2, "K2x": self.C_lon, "K3x": self.B_lon,
                "K4x": self.E_lon, "K1y": self.mu * w, "K2y": self.C_lat, "K3y": self.B_lat,
                "K4y": self.E_lat, "eps_v": self.eps_v}


@dataclass(frozen=True)
class TurningGains:
    """Gains of Eqs. 56-59, 66, 70, 73 and our Sec. 3.2.4 (names of ``derive.turning.G_TURN``).

    Attributes:
        lam: ESC integral gain [1/s] (Eq. 56).
        alpha: switching period [N] (Eq. 59).
        gamma: ESC switching gain [m/s^2] (Eq. 59).
        F3_ref: upper bound of F3 [N] (Eq. 53).
        k_v: speed switching gain [m/s^2] (Eq. 66).
        N_obs: observer gain [N] (Eq. 70), must exceed max |F3|.
        T_f: observer filter time constant [s] (Eq. 73).
        F_lim: force the tracking law may ask per wheel [N] (Sec. 3.2.4, ours).
    """

    lam: float = 0.5
    alpha: float = 5.0
    gamma: float = 0.2
    F3_ref: float = 55.0
    k_v: float = 0.5
    N_obs: float = 75.0
    T_f: float = 5e-3
    F_lim: float = 22.5

    def __post_init__(self) -> None:
        check_finite(self)
        for k, v in asdict(self).items():
            require(v > 0, f"turning.{k}", v, "must be > 0")

    @classmethod
    def rule(cls, tyre: TyreParams, robot: RobotParams) -> TurningGains:
        """The documented rule (module docstring): forces scale with ``mu m g``."""
        w = tyre.mu * robot.m * robot.g
        return cls(lam=0.5, alpha=0.1 * w, gamma=0.2, F3_ref=1.1 * w, k_v=0.5, N_obs=1.5 * w,
                   T_f=5e-3, F_lim=0.9 * w / 2)

    def check_against(self, tyre: TyreParams, robot: RobotParams) -> None:
        """The rules that involve the ground: observer and reference dominate the peak.

        Raises:
            InvalidParameterError: ``N_obs <= f3_peak`` (Eq. 71 needs ``N > max|F3|``),
                ``F3_ref <= f3_peak`` (Eq. 53: an upper bound), ``F_lim >= `` the
                longitudinal peak (the slip would run away).
        """
        f3p = tyre.mu * robot.m * robot.g
        require(self.N_obs > f3p, "turning.N_obs", self.N_obs,
                 f"must exceed the largest lateral force it must dominate, the tyre's peak "
                 f"{f3p:.4g} N (Eq. 71: N > max|F3|)")
        require(self.F3_ref > f3p, "turning.F3_ref", self.F3_ref,
                 f"must be an upper bound of F3, i.e. exceed the tyre's peak {f3p:.4g} N "
                 f"(Eq. 53)")
        require(self.F_lim < f3p / 2, "turning.F_lim", self.F_lim,
                 f"must stay below each wheel's longitudinal peak {f3p / 2:.4g} N (Sec. 3.2.4)")

    def vector(self, v_r: float) -> list[float]:
        """The ``gains`` input in ``G_TURN`` order."""
        return [self.lam, self.alpha, self.gamma, self.F3_ref, v_r, self.k_v, self.N_obs,
                self.T_f, self.F_lim]


@dataclass(frozen=True)
class ReferenceGains:
    """Reference controllers (issue 6, item 5).

    Attributes:
        k_sa: slip-angle regulator rate [1/s] (the optimum ``sa*`` is the tyre's peak).
        k_w: pure-rolling wheel-speed servo gain [N m s].
        radius_factor: the pure-rolling command asks for ``radius_factor * radius limit``.
    """

    k_sa: float = 20.0
    k_w: float = 1.0
    radius_factor: float = 0.8

    def __post_init__(self) -> None:
        check_finite(self)
        for k, v in asdict(self).items():
            require(v > 0, f"references.{k}", v, "must be > 0")


@dataclass(frozen=True)
class TurningSim:
    """Sampling of a turning run.

    Attributes:
        t_final: horizon [s].
        dt: control period [s].
        substeps: RK4 steps per control period.
        record_every: samples per recorded row.
    """

    t_final: float = 10.0
    dt: float = 1e-3
    substeps: float = 10
    record_every: float = 10

    def __post_init__(self) -> None:
        check_finite(self)
        require(self.t_final > 0, "sim.t_final", self.t_final, "must be > 0")
        require(0 < self.dt <= 2e-3, "sim.dt", self.dt,
                 "must lie in (0, 2 ms]: the force-tracking loop has a ~1 ms time constant")
        for k in ("substeps", "record_every"):
            v = getattr(self, k)
            require(v >= 1 and float(v).is_integer(), f"sim.{k}", v, "must be an integer >= 1")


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


def _loop(controller: str) -> Any:
    from slipwmr.engine import ClosedLoop

    if controller not in CONTROLLERS:
        raise InvalidParameterError(f"controller = {controller!r}: must be one of "
                                    f"{sorted(CONTROLLERS)}")
    # xc columns are the states (the dynamics' outputs are their rates)
    return ClosedLoop.from_generated("model_full_rhs", CONTROLLERS[controller],
                                     "turning_controller_dynamics", "turning_signals",
                                     labels={"xc": XC_LABELS}, units={"xc": XC_UNITS},
                                     name=f"turn_{controller}")


def simulate_turn(mu: float = 0.3, speed: float = 2.0, *, robot: RobotParams | None = None,
                  tyre: TyreParams | None = None, gains: TurningGains | None = None,
                  sim: TurningSim | None = None, controller: str = "esc",
                  references: ReferenceGains | None = None) -> TurnRun:
    """Sec. 4.2: start at ``[0, 0, 0]`` at ``speed``, hold ``speed``, turn at the limit.

    Args:
        mu: friction coefficient (overrides ``tyre.mu``).
        speed: initial and desired forward speed [m/s].
        robot, tyre, gains, sim, references: parameter sets (defaults: Sec. 4.1 robot,
            the module's tyre, :meth:`TurningGains.rule`).
        controller: ``"esc"`` (the paper's, corrected), ``"eq66_printed"`` (Eq. 66 as
            printed), ``"sa_regulator"`` or ``"pure_rolling"`` (references).

    Raises:
        InvalidParameterError: a rule of the parameters is broken.
    """
    from slipwmr.engine import simulate

    require(math.isfinite(speed) and speed > 0, "speed", speed,
             "must be > 0 (the turning law divides by the forward speed, Eq. 54)")
    robot = robot or RobotParams()
    tyre = replace(tyre or TyreParams(), mu=mu)
    gains = gains or TurningGains.rule(tyre, robot)
    gains.check_against(tyre, robot)
    sim = sim or TurningSim()
    refs = references or ReferenceGains()
    peaks = tyre_peaks(tyre, robot)
    loop = _loop(controller)
    params: dict[str, Any] = {"p": tyre.p_full(robot), "gains": gains.vector(speed)}
    radius_limit = robot.m * speed**2 / peaks.f3_peak_N
    extra: dict[str, Any] = {}
    if controller == "sa_regulator":
        params["gains_ref"] = [peaks.sa_peak, refs.k_sa]
        extra["sa_opt"] = peaks.sa_peak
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
                   int(sim.record_every), on_divergence="truncate")
    wall = time.perf_counter() - t0
    metrics = turning_metrics(res, tyre, robot, peaks, speed, wall, sim)
    metrics["controller"] = controller
    metrics.update(extra)
    return TurnRun(res, metrics, controller, tyre, gains, peaks, extra)


def turning_metrics(res: Any, tyre: TyreParams, robot: RobotParams, peaks: TyrePeaks,
                    speed: float, wall: float, sim: TurningSim) -> dict[str, Any]:
    """Issue 6, item 3: the metrics of one run."""
    t = res.t
    half = t >= t[-1] / 2
    f3 = res.column("F3")
    sa = res.column("sa")
    radius = circle_radius(res.column("x_c")[half], res.column("y_c")[half])
    lo, hi = min(peaks.sa_band), max(peaks.sa_band)
    sa_steady = float(np.mean(sa[half]))
    limit = robot.m * speed**2 / peaks.f3_peak_N
    return {
        "mu": tyre.mu,
        "speed_m_s": speed,
        "f3_peak_N": peaks.f3_peak_N,
        "sa_peak_rad": peaks.sa_peak,
        "sa_peak_band_rad": [lo, hi],
        "f3_steady_over_peak": float(np.mean(np.abs(f3[half])) / peaks.f3_peak_N),
        "f3_min_over_peak_last_half": float(np.min(np.abs(f3[half])) / peaks.f3_peak_N),
        "steady_radius_m": radius,
        "radius_limit_m": limit,
        "point_mass_radius_limit_m": speed**2 / (tyre.mu * robot.g),
        "radius_over_limit": radius / limit,
        "mean_speed_last_half_m_s": float(np.mean(res.column("v")[half])),
        "radius_limit_at_mean_speed_m": robot.m * float(np.mean(res.column("v")[half])) ** 2
        / peaks.f3_peak_N,
        "steady_slip_angle_rad": sa_steady,
        "steady_slip_angle_in_peak_band": bool(lo <= sa_steady <= hi),
        "speed_rms_error_m_s": float(np.sqrt(np.mean((res.column("v") - speed) ** 2))),
        "observer_rms_error_N": float(np.sqrt(np.mean(res.column("F3_obs_err") ** 2))),
        "torque_rms_Nm": float(np.sqrt(np.mean(res.u**2))),
        "wall_time_s": wall,
        "steps": int(round(t[-1] / sim.dt)),
        "rk4_steps": int(round(t[-1] / sim.dt)) * int(sim.substeps),
        "diverged": None if res.divergence is None else res.divergence.reason,
        "t_final_s": float(t[-1]),
    }


BARS: dict[str, str] = {
    "radius": "|steady_radius_m / radius_limit_m - 1| <= 0.03",
    "f3": "f3_steady_over_peak >= 0.97",
    "speed": "speed_rms_error_m_s < 0.01 speed",
    "observer": "observer_rms_error_N < 0.02 f3_peak_N",
}


def bars(metrics: Mapping[str, Any]) -> dict[str, bool]:
    """Issue 6, item 4: which bars a run meets."""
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
    p.add_argument("--t-final", type=float, default=10.0, help="horizon [s] (10)")
    p.add_argument("--params", type=Path, default=None,
                   help="TOML file: [robot], [tyre], [turning] (gains), [references], [sim]")
    p.add_argument("--out", type=Path, default=Path("results/turn"), help="output folder")
    p.add_argument("--no-references", action="store_true",
                   help="skip the slip-angle regulator and pure-rolling references")
    p.add_argument("--no-plots", action="store_true", help="write csv/json only")
    p.add_argument("--grid", action="store_true",
                   help="also run mu in {0.3, 0.5, 0.7} x v in {1, 2, 3} m/s (grid.json)")
    p.set_defaults(func=run)


def _from_toml(path: Path | None, mu: float | None) -> tuple[RobotParams, TyreParams,
                                                      TurningGains | None, ReferenceGains,
                                                      dict[str, Any]]:
    data = load_toml(path) if path is not None else {}
    known = {"robot", "tyre", "turning", "references", "sim", "traction", "regulation"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise InvalidParameterError(f"{path}: unknown section(s) {unknown}; known: "
                                    f"{sorted(known)}")
    robot = override(RobotParams(), data.get("robot"), "robot")
    tyre = override(TyreParams(), data.get("tyre"), "tyre")
    if mu is not None:
        require(math.isfinite(mu) and mu > 0, "mu", mu, "must be > 0 (a friction coefficient)")
        tyre = replace(tyre, mu=mu)
    gains = (override(TurningGains.rule(tyre, robot), data["turning"], "turning")
             if "turning" in data else None)
    refs = override(ReferenceGains(), data.get("references"), "references")
    return robot, tyre, gains, refs, dict(data.get("sim", {}))


def write_outputs(out: Path, mu: float, speed: float, *, robot: RobotParams,
                  tyre: TyreParams, gains: TurningGains | None, refs: ReferenceGains,
                  sim: TurningSim, references: bool = True, plots: bool = True,
                  with_grid: bool = False) -> dict[str, Any]:
    """Run the ESC turn (and references, grid) and write figures, CSV and ``metrics.json``.

    Returns:
        The metrics written to ``out/metrics.json`` (plus ``"grid"`` rows if run).
    """
    out.mkdir(parents=True, exist_ok=True)
    main = simulate_turn(mu, speed, robot=robot, tyre=tyre, gains=gains, sim=sim,
                         references=refs)
    main.result.to_csv(out / "trajectory.csv")
    metrics: dict[str, Any] = dict(main.metrics)
    metrics["bars"] = bars(main.metrics)
    metrics["gains"] = asdict(main.gains)
    metrics["tyre"] = asdict(main.tyre)
    runs = {"esc": main}
    if references:
        for name in ("sa_regulator", "pure_rolling"):
            runs[name] = simulate_turn(mu, speed, robot=robot, tyre=tyre, gains=gains,
                                       sim=sim, controller=name, references=refs)
        metrics["references"] = {k: r.metrics for k, r in runs.items() if k != "esc"}
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, sort_keys=True) + "\n")
    if with_grid:
        rows = grid(robot=robot, tyre=tyre, sim=sim, references=refs)
        (out / "grid.json").write_text(json.dumps(rows, indent=2, sort_keys=True) + "\n")
        metrics["grid"] = rows
    if plots:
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
    and ``out/speed_law_paper/`` (the printed speed law of Eq. 66, for the report).

    Returns:
        ``{"main": metrics, "grid": rows, "speed_law_paper": metrics}``.
    """
    robot, tyre, refs, sim = RobotParams(), TyreParams(), ReferenceGains(), TurningSim()
    metrics = write_outputs(out, tyre.mu, 2.0, robot=robot, tyre=tyre, gains=None, refs=refs,
                            sim=sim, with_grid=True)
    rows = metrics.pop("grid")
    for r in rows:
        r["meets_bars"] = all(r["bars"].values())
    note(f"turn mu = {metrics['mu']}, v = 2 m/s: |F3|/peak = {metrics['f3_steady_over_peak']:.4f}"
         f", radius / limit = {metrics['radius_over_limit']:.4f}; grid: "
         f"{sum(r['meets_bars'] for r in rows)}/{len(rows)} meet the bars")
    printed = simulate_turn(tyre.mu, 2.0, robot=robot, tyre=tyre, sim=sim,
                            controller="eq66_printed").metrics
    (out / "speed_law_paper").mkdir(exist_ok=True)
    (out / "speed_law_paper" / "metrics.json").write_text(
        json.dumps(printed, indent=2, sort_keys=True) + "\n")
    note(f"printed Eq. 66: speed rms error {printed['speed_rms_error_m_s']:.3g} m/s")
    return {"main": metrics, "grid": rows, "speed_law_paper": printed}


def run(args: argparse.Namespace) -> int:
    """``slipwmr turn``: one run plus references; figures, ``trajectory.csv``, ``metrics.json``."""
    robot, tyre, gains, refs, sim_over = _from_toml(args.params, args.mu)
    sim = override(TurningSim(t_final=args.t_final), sim_over, "sim")
    out: Path = args.out
    metrics = write_outputs(out, tyre.mu, args.speed, robot=robot, tyre=tyre, gains=gains,
                            refs=refs, sim=sim, references=not args.no_references,
                            plots=not args.no_plots, with_grid=getattr(args, "grid", False))
    if "grid" in metrics:
        rows = metrics["grid"]
        failed = [(r["mu"], r["speed_m_s"]) for r in rows if not all(r["bars"].values())]
        print(f"turn grid: {len(rows) - len(failed)}/{len(rows)} runs meet every bar"
              + (f"; failing (mu, v): {failed}" if failed else ""))
    m = metrics
    print(f"turn: mu = {m['mu']}, v = {m['speed_m_s']} m/s: |F3|/peak = "
          f"{m['f3_steady_over_peak']:.4f}, radius {m['steady_radius_m']:.4f} m (limit "
          f"{m['radius_limit_m']:.4f} m), speed rms {m['speed_rms_error_m_s']:.2e} m/s, "
          f"observer rms {m['observer_rms_error_N']:.3f} N, wall {m['wall_time_s']:.2f} s "
          f"-> {out}")
    return 0
