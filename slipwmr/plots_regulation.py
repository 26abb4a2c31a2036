"""Figures of the regulation runs (the paper's Figs. 3-7, plus a baseline comparison).

matplotlib is imported inside the functions only (the runtime stays thin). Axis
labels take their units from the result columns, which come from the manifest.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from slipwmr.plotting import pyplot

FIGURES = ("fig03_trajectory.png", "fig04_configuration.png", "fig05_lateral_slip.png",
           "fig06_longitudinal_slip.png", "fig07_wheel_speeds.png",
           "fig07b_baseline_comparison.png")


def _label(res: Any, col: str, name: str | None = None) -> str:
    return f"{name or col} [{res.unit(col)}]"


def _save(fig: Any, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    pyplot().close(fig)


def fig03_trajectory(runs: Mapping[str, Any], main: str, path: Path) -> None:
    """Fig. 3: the path of ``P_o`` (all runs; the main law solid)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 5))
    for name, run in runs.items():
        r = run.result
        ax.plot(r["x0"], r["y0"], "-" if name == main else "--", label=name)
    r = runs[main].result
    ax.plot(r["x0"][0], r["y0"][0], "ko", label="start")
    ax.plot(0, 0, "k*", ms=12, label="goal")
    ax.set_xlabel(_label(r, "x0")), ax.set_ylabel(_label(r, "y0"))
    ax.set_aspect("equal", adjustable="datalim"), ax.grid(True), ax.legend()
    ax.set_title("Fig. 3: WMR trajectory")
    _save(fig, path)


def fig04_configuration(runs: Mapping[str, Any], main: str, path: Path) -> None:
    """Fig. 4: ``x0, y0, phi`` against time."""
    plt = pyplot()
    r = runs[main].result
    fig, ax = plt.subplots(figsize=(7, 4))
    for col in ("x0", "y0", "phi"):
        ax.plot(r.t, r[col], label=_label(r, col))
    ax.set_xlabel("t [s]"), ax.grid(True), ax.legend()
    ax.set_title(f"Fig. 4: configuration ({main})")
    _save(fig, path)


def fig05_lateral_slip(runs: Mapping[str, Any], main: str, path: Path) -> None:
    """Fig. 5: lateral slip speed ``eta'``."""
    plt = pyplot()
    r = runs[main].result
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(r.t, r["eta_dot"])
    ax.set_xlabel("t [s]"), ax.set_ylabel(_label(r, "eta_dot", "lateral slip speed eta'"))
    ax.grid(True), ax.set_title(f"Fig. 5: lateral slip speed ({main})")
    _save(fig, path)


def fig06_longitudinal_slip(runs: Mapping[str, Any], main: str, path: Path, r_wheel: float
                            ) -> None:
    """Fig. 6: longitudinal slip speeds ``r th_i' - v_i`` of both wheels."""
    plt = pyplot()
    r = runs[main].result
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for i, side in ((1, "wheel 1 (right)"), (2, "wheel 2 (left)")):
        ax.plot(r.t, r_wheel * r[f"th{i}_dot"] - r[f"v{i}"], label=side)
    ax.set_xlabel("t [s]"), ax.set_ylabel("r th_i' - v_i [m/s]"), ax.grid(True), ax.legend()
    ax.set_title(f"Fig. 6: longitudinal slip speeds ({main})")
    _save(fig, path)


def fig07_wheel_speeds(runs: Mapping[str, Any], main: str, path: Path) -> None:
    """Fig. 7: the inputs ``th1', th2'``."""
    plt = pyplot()
    r = runs[main].result
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for col in ("th1_dot", "th2_dot"):
        ax.plot(r.t, r[col], label=_label(r, col))
    ax.set_xlabel("t [s]"), ax.grid(True), ax.legend()
    ax.set_title(f"Fig. 7: wheel-speed inputs ({main})")
    _save(fig, path)


def fig07b_baseline_comparison(runs: Mapping[str, Any], path: Path) -> None:
    """Side by side: position error and |phi| of every run (log scale), with the settle band."""
    plt = pyplot()
    fig, axs = plt.subplots(1, 2, figsize=(11, 4))
    for name, run in runs.items():
        r = run.result
        axs[0].semilogy(r.t, np.maximum(np.hypot(r["x0"], r["y0"]), 1e-12), label=name)
        axs[1].semilogy(r.t, np.maximum(np.abs(r["phi"]), 1e-12), label=name)
    axs[0].axhline(0.01, color="k", lw=0.8, ls=":"), axs[1].axhline(0.01, color="k", lw=0.8,
                                                                      ls=":")
    axs[0].set_ylabel("|P_o| [m]"), axs[1].set_ylabel("|phi| [rad]")
    for ax in axs:
        ax.set_xlabel("t [s]"), ax.grid(True, which="both"), ax.legend()
    fig.suptitle("sigma-process laws vs pure-rolling baseline on the slip plant")
    _save(fig, path)


PHASE_FIGURE = "fig08_phases.png"
_PHASE_COLOURS = {0: "tab:orange", 1: "tab:blue", 2: "tab:green"}


def fig08_phases(runs: Mapping[str, Any], path: Path) -> None:
    """The phased corrected law: ``|P_o|`` and ``|phi|`` (log) with the phases shaded.

    Args:
        runs: titled runs of the ``corrected`` law (e.g. ``{"Sec. 4.1 start, 2000 s": run,
            "phi0 = 1e-3": run}``), one row of panels each.
        path: target file.
    """
    from slipwmr.regulation import PHASES, SETTLE_PHI_RAD, SETTLE_POS_M

    plt = pyplot()
    fig, axs = plt.subplots(len(runs), 2, figsize=(11, 3.6 * len(runs)), squeeze=False)
    for row, (title, run) in zip(axs, runs.items(), strict=True):
        r = run.result
        ph = np.asarray(r["phase"])
        for ax, y, lab, band in ((row[0], np.hypot(r["x0"], r["y0"]), "|P_o| [m]", SETTLE_POS_M),
                                 (row[1], np.abs(r["phi"]), "|phi| [rad]", SETTLE_PHI_RAD)):
            ax.semilogy(r.t, np.maximum(y, 1e-12), "k-", lw=1.2)
            for k, name in PHASES.items():
                on = ph == k
                if on.any():
                    ax.fill_between(r.t, 1e-12, 1e2, where=on, color=_PHASE_COLOURS[k],
                                    alpha=0.18, lw=0, label=name)
            ax.axhline(band, color="k", lw=0.8, ls=":")
            ax.set_ylim(1e-9, 10), ax.set_xlabel("t [s]"), ax.set_ylabel(lab)
            ax.grid(True, which="major"), ax.set_title(title, fontsize=9)
        row[0].legend(loc="upper right", fontsize=8)
    fig.suptitle("corrected law: pre-manoeuvre, sigma-process, park")
    _save(fig, path)


def all_figures(runs: Mapping[str, Any], main: str, out: Path, comparison: bool = True
                ) -> list[Path]:
    """Write the figures of :data:`FIGURES` into ``out``; return the paths.

    Args:
        runs: the runs to draw, by law.
        main: the law drawn solid (and the only one in Figs. 4-7).
        out: target folder.
        comparison: also draw the comparison figure (``reproduce`` draws it once for
            every law instead).
    """
    out = Path(out)
    paths = [out / f for f in FIGURES]
    fig03_trajectory(runs, main, paths[0])
    fig04_configuration(runs, main, paths[1])
    fig05_lateral_slip(runs, main, paths[2])
    fig06_longitudinal_slip(runs, main, paths[3], runs[main].setup.robot.r)
    fig07_wheel_speeds(runs, main, paths[4])
    if not comparison:
        return paths[:5]
    fig07b_baseline_comparison(runs, paths[5])
    return paths
