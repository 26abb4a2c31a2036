"""Figures of the turning task (paper Figs. 2, 8-11, and our reference comparison).

matplotlib is imported inside each function (Agg backend), so importing this module
costs nothing; labels and units come from the run's columns.

Data flows one way: :mod:`slipwmr.turning` computes (runs, tyre curves, peaks) and
passes them in; this module only draws and never imports :mod:`slipwmr.turning`.
The runs it draws are anything shaped like :class:`slipwmr.turning.TurnRun`
(:class:`TurnRunLike`).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from slipwmr.params import fmt_num
from slipwmr.plotting import pyplot

#: Fig. 2's friction coefficients and slip grids: the caller evaluates the tyre curves
#: (``slipwmr.turning.tyre_curves(tyre, robot, -FIG02_SA, FIG02_SR)``) on them
FIG02_MUS: tuple[float, ...] = (0.7, 0.3)
FIG02_SA: NDArray[np.float64] = np.linspace(0.0, 0.6, 601)
FIG02_SR: NDArray[np.float64] = np.linspace(0.0, 1.0, 601)


class PeaksLike(Protocol):
    """What the figures read of :class:`slipwmr.turning.TyrePeaks`."""

    @property
    def f3_peak_N(self) -> float: ...
    @property
    def sa_peak(self) -> float: ...
    @property
    def sa_band(self) -> tuple[float, float]: ...
    @property
    def fx_peak_N(self) -> float: ...
    @property
    def sr_peak(self) -> float: ...


class TurnRunLike(Protocol):
    """What the figures read of :class:`slipwmr.turning.TurnRun`."""

    @property
    def result(self) -> Any: ...
    @property
    def metrics(self) -> dict[str, Any]: ...
    @property
    def tyre(self) -> Any: ...
    @property
    def peaks(self) -> PeaksLike: ...


def _save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    pyplot().close(fig)
    return path


def _label(run: TurnRunLike, name: str) -> str:
    unit = run.result.unit(name)
    return f"{name} [{unit}]" if unit else name


def fig02_traction(path: Path, curves: Mapping[float, tuple[NDArray[np.float64], PeaksLike]]
                   ) -> Path:
    """Fig. 2: (a) lateral traction vs slip angle, (b) longitudinal vs slip ratio, per mu.

    Args:
        path: the PNG to write.
        curves: per friction coefficient, the tyre curves evaluated on
            ``(-FIG02_SA, FIG02_SR)`` (rows ``F3, Fx, ...`` of
            ``slipwmr.turning.tyre_curves``) and the peaks (``tyre_peaks``).
    """
    plt = pyplot()
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    sa, sr = FIG02_SA, FIG02_SR
    for mu, (cur, pk) in curves.items():
        a.plot(np.degrees(sa), cur[0], label=f"mu = {mu}")
        a.plot(np.degrees(-pk.sa_peak), pk.f3_peak_N, "k.", ms=8)
        b.plot(sr, cur[1], label=f"mu = {mu}")
        b.plot(pk.sr_peak, pk.fx_peak_N, "k.", ms=8)
    a.set(xlabel="|sa| [deg]", ylabel="F3 (axle, both wheels) [N]",
          title="a: lateral traction (peak marked)")
    b.set(xlabel="sr", ylabel="F_i (one wheel) [N]", title="b: longitudinal traction")
    for ax in (a, b):
        ax.grid(True)
        ax.legend()
    return _save(fig, path)


def fig08_trajectory(path: Path, run: TurnRunLike) -> Path:
    """Fig. 8: path of the centre of mass, with the tyre-limit circle for comparison."""
    plt = pyplot()
    res = run.result
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    ax.plot(res.column("x_c"), res.column("y_c"), label="centre of mass")
    R = run.metrics["radius_limit_m"]
    th = np.linspace(0, 2 * np.pi, 400)
    ax.plot(R * np.sin(th), R * (1 - np.cos(th)), "k--", lw=0.8,
            label=f"limit circle m v^2/F3_peak = {R:.3f} m")
    ax.set(xlabel=_label(run, "x_c"), ylabel=_label(run, "y_c"), aspect="equal",
           title=f"turning, mu = {run.tyre.mu}, v = {run.metrics['speed_m_s']} m/s")
    ax.grid(True)
    ax.legend(loc="lower right", fontsize=8)
    return _save(fig, path)


def fig09_lateral_slip(path: Path, run: TurnRunLike) -> Path:
    """Fig. 9: lateral slip speed and slip angle, with the optimum slip angle."""
    plt = pyplot()
    res = run.result
    fig, (a, b) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    a.plot(res.t, res.column("eta_dot"))
    a.set(ylabel=_label(run, "eta_dot"), title="lateral slip speed")
    b.plot(res.t, res.column("sa"), label="sa")
    b.axhline(run.peaks.sa_peak, color="k", ls="--", lw=0.8, label="sa at the F3 peak")
    b.axhspan(*run.peaks.sa_band, color="0.85", label="|F3| >= 97 % of peak")
    b.set(xlabel="t [s]", ylabel="sa [rad]")
    b.legend(fontsize=8)
    for ax in (a, b):
        ax.grid(True)
    return _save(fig, path)


def fig10_lateral_force(path: Path, run: TurnRunLike) -> Path:
    """Fig. 10: actual and observed lateral traction, with the tyre's peak."""
    plt = pyplot()
    res = run.result
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(res.t, res.column("F3"), label="actual F3")
    ax.plot(res.t, res.column("F3_hat"), "--", label="observed F3 (filter output, Eq. 73)")
    ax.axhline(run.peaks.f3_peak_N, color="k", ls=":", label="tyre peak")
    ax.set(xlabel="t [s]", ylabel="F3 [N]", title="lateral traction force")
    ax.grid(True)
    ax.legend(fontsize=8)
    return _save(fig, path)


def fig11_wheel_torques(path: Path, run: TurnRunLike) -> Path:
    """Fig. 11: wheel torques (held per control sample)."""
    plt = pyplot()
    res = run.result
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(res.t, res.u[:, 0], label="tau1 (right wheel)")
    ax.plot(res.t, res.u[:, 1], label="tau2 (left wheel)")
    ax.set(xlabel="t [s]", ylabel="torque [N m]", title="wheel torques")
    ax.grid(True)
    ax.legend(fontsize=8)
    return _save(fig, path)


def fig12_references(path: Path, runs: Mapping[str, TurnRunLike]) -> Path:
    """Ours: ESC vs the known-optimal slip-angle regulator vs the pure-rolling command."""
    plt = pyplot()
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.8))
    for name, run in runs.items():
        res = run.result
        m = run.metrics
        a.plot(res.column("x_c"), res.column("y_c"),
               label=f"{name}: R = {fmt_num(m['steady_radius_m'], '.3f')} m")
        b.plot(res.t, res.column("F3") / m["f3_peak_N"], label=name)
    first = next(iter(runs.values()))
    if "pure_rolling" in runs:
        rc = runs["pure_rolling"].metrics["radius_cmd_m"]
        th = np.linspace(0, 2 * np.pi, 400)
        a.plot(rc * np.sin(th), rc * (1 - np.cos(th)), "k:", lw=0.8,
               label=f"pure-rolling command R = {rc:.3f} m")
    a.set(xlabel="x_c [m]", ylabel="y_c [m]", aspect="equal",
          title=f"paths (limit {first.metrics['radius_limit_m']:.3f} m)")
    b.set(xlabel="t [s]", ylabel="F3 / peak", title="lateral force / tyre peak")
    for ax in (a, b):
        ax.grid(True)
        ax.legend(fontsize=8)
    return _save(fig, path)
