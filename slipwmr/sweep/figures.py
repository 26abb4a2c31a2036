"""Sweep figures (``DIR/figures/``), drawn from the stored Dataset only.

* regulation, axes ``start.x0`` and ``start.y0``: region-of-attraction maps, one panel
  per heading (``start.phi0``), top row coloured by outcome, bottom row by settle time,
  with the paper's ``y10 w10 >= 0`` region (after Eq. 51) hatched over them;
* turning, axes ``tyre.mu`` and ``turning.speed``: maps of radius / limit and |F3| / peak;
* every axis (mismatch axes in particular): success rate and the key metric against it
  (mean over the other axes).

The set is written into a temporary folder and moved in whole.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from slipwmr.plotting import pyplot
from slipwmr.sweep.spec import SweepSpec

OUTCOME_COLOURS = {"reached": "#2e7d32", "ended_elsewhere": "#f9a825", "diverged": "#c62828",
                   "refused": "#9e9e9e", "held": "#2e7d32", "missed": "#f9a825"}
SUCCESS = {"regulate": "reached", "turn": "held"}
KEY_METRIC = {"regulate": "final_position_error_m", "turn": "radius_over_limit"}


def _reduce_to(da: Any, keep: list[str]) -> Any:
    """Select index 0 of every dim not in ``keep`` (maps show one slice; named in titles)."""
    return da.isel({d: 0 for d in da.dims if d not in keep})


def roa_maps(ds: Any, path: Path) -> bool:
    """Regions of attraction in x0-y0, one panel per heading."""
    from matplotlib.colors import BoundaryNorm, ListedColormap

    if "start.x0" not in ds.dims or "start.y0" not in ds.dims:
        return False
    plt = pyplot()
    names = str(ds["outcome"].attrs["flag_meanings"]).split()
    heads = ds["start.phi0"].values if "start.phi0" in ds.dims else [None]
    keep = ["start.x0", "start.y0"] + (["start.phi0"] if "start.phi0" in ds.dims else [])
    n = len(heads)
    fig, axs = plt.subplots(2, n, figsize=(3.2 * n + 1.2, 6.4), squeeze=False,
                            constrained_layout=True)
    cmap = ListedColormap([OUTCOME_COLOURS[k] for k in names])
    norm = BoundaryNorm(np.arange(-0.5, len(names) + 0.5), len(names))
    x = ds["start.x0"].values
    y = ds["start.y0"].values
    stv = ds["settle_time_s"].values
    tmin, tmax = ((float(np.nanmin(stv)), float(np.nanmax(stv))) if np.isfinite(stv).any()
                  else (0.0, 1.0))
    im0 = im1 = None
    for k, h in enumerate(heads):
        sel = {} if h is None else {"start.phi0": k}
        sub = _reduce_to(ds.isel(sel), keep)
        oc = sub["outcome"].transpose("start.y0", "start.x0").values.astype(float)
        oc[oc < 0] = np.nan
        st = sub["settle_time_s"].transpose("start.y0", "start.x0").values
        yw = sub["y10_w10"].transpose("start.y0", "start.x0").values
        im0 = axs[0, k].pcolormesh(x, y, oc, cmap=cmap, norm=norm, shading="nearest")
        im1 = axs[1, k].pcolormesh(x, y, st, cmap="viridis", vmin=tmin,
                                   vmax=max(tmax, tmin + 1e-9), shading="nearest")
        for ax in axs[:, k]:
            if np.isfinite(yw).any() and len(x) > 1 and len(y) > 1:
                ok = np.where(np.isfinite(yw), (yw >= 0).astype(float), np.nan)
                ax.contourf(x, y, ok, levels=[0.5, 1.5], colors="none", hatches=["//"])
                ax.contour(x, y, np.nan_to_num(yw, nan=0.0), levels=[0.0], colors="k",
                           linewidths=0.8)
            ax.set_aspect("equal")
            ax.set_xlabel("x0 [m]")
        title = "" if h is None else f"phi0 = {float(h):.3g} rad"
        axs[0, k].set_title(title)
        axs[0, k].set_ylabel("y0 [m]")
        axs[1, k].set_ylabel("y0 [m]")
    if im0 is not None:
        cb = fig.colorbar(im0, ax=axs[0, :].tolist(), ticks=range(len(names)))
        cb.ax.set_yticklabels(names)
        fig.colorbar(im1, ax=axs[1, :].tolist(), label="settle time [s]")
    fig.suptitle(f"{ds.attrs.get('law')}: outcome (top), settle time (bottom); hatched: "
                 "y10 w10 >= 0 (paper's condition), line: y10 w10 = 0")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def turning_maps(ds: Any, path: Path) -> bool:
    """mu x speed maps of radius / limit and |F3| / peak."""
    if "tyre.mu" not in ds.dims or "turning.speed" not in ds.dims:
        return False
    plt = pyplot()
    keep = ["tyre.mu", "turning.speed"]
    sub = _reduce_to(ds, keep)
    mu, v = ds["tyre.mu"].values, ds["turning.speed"].values
    fig, axs = plt.subplots(1, 2, figsize=(10, 4.2), constrained_layout=True)
    for ax, var, lab, lim in ((axs[0], "radius_over_limit", "radius / limit", (0.9, 1.1)),
                              (axs[1], "f3_steady_over_peak", "|F3| / peak", (0.9, 1.0))):
        z = sub[var].transpose("turning.speed", "tyre.mu").values
        im = ax.pcolormesh(mu, v, z, shading="nearest", cmap="coolwarm" if var.startswith(
            "radius") else "viridis", vmin=lim[0], vmax=lim[1])
        fig.colorbar(im, ax=ax, label=lab)
        ax.set_xlabel("mu")
        ax.set_ylabel("speed [m/s]")
        ax.set_title(lab)
    fig.suptitle(f"turning ({ds.attrs.get('law')}): the turn at the friction limit")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def axis_curves(ds: Any, spec: SweepSpec, out: Path) -> list[str]:
    """Success rate and key metric against each axis (mean over the others)."""
    plt = pyplot()
    names = str(ds["outcome"].attrs["flag_meanings"]).split()
    ok_code = names.index(SUCCESS[spec.scenario])
    key = KEY_METRIC[spec.scenario]
    written = []
    oc = ds["outcome"]
    for a in spec.axes:
        if spec.design == "grid":
            others = [d for d in ds["outcome"].dims if d != a.dim]
            xv = ds[a.dim].values
            computed = (oc >= 0)
            rate = ((oc == ok_code).sum(others) / computed.sum(others).clip(min=1)).values
            km = ds[key].median(others, skipna=True).values
        else:
            xv_all = ds[a.name].values
            order = np.argsort(xv_all)
            bins = np.array_split(order, min(20, len(order)))
            xv = np.array([xv_all[b].mean() for b in bins])
            occ = oc.values
            rate = np.array([np.mean(occ[b] == ok_code) for b in bins])
            kv = ds[key].values
            km = np.array([np.nanmedian(kv[b]) if np.isfinite(kv[b]).any() else np.nan
                           for b in bins])
        fig, ax = plt.subplots(figsize=(6, 3.8), constrained_layout=True)
        xs = 100 * xv if a.mismatch else xv
        ax.plot(xs, 100 * rate, "o-", color="#2e7d32")
        ax.set_ylim(-3, 103)
        ax.set_ylabel(f"{SUCCESS[spec.scenario]} [% of runs]")
        ax.set_xlabel(f"plant {a.section}.{a.key} error [%] (controller nominal)"
                      if a.mismatch else a.name)
        ax2 = ax.twinx()
        ax2.plot(xs, km, "s--", color="#1565c0")
        ax2.set_ylabel(f"median {key} [{ds[key].attrs.get('units', '')}]", color="#1565c0")
        if key.endswith("_m"):
            ax2.set_yscale("log")
        ax.set_title(f"{spec.scenario} ({spec.law}): against {a.name}")
        fname = f"vs_{a.name.replace('.', '_')}.png"
        fig.savefig(out / fname, dpi=110)
        plt.close(fig)
        written.append(fname)
    return written


def write_figures(out: str | Path, spec: SweepSpec) -> list[str]:
    """Write the sweep's figures into ``out/figures/`` (whole or not at all)."""
    from slipwmr.sweep.run import open_sweep

    out = Path(out)
    ds = open_sweep(out).load()
    tmp = Path(tempfile.mkdtemp(prefix=".figures.", dir=out))
    try:
        names = []
        if spec.scenario == "regulate" and spec.design == "grid" and roa_maps(
                ds, tmp / "region_of_attraction.png"):
            names.append("region_of_attraction.png")
        if spec.scenario == "turn" and spec.design == "grid" and turning_maps(
                ds, tmp / "turning_map.png"):
            names.append("turning_map.png")
        names += axis_curves(ds, spec, tmp)
        final = out / "figures"
        old = None
        if final.exists():
            old = out / f".figures.old.{os.getpid()}"
            os.replace(final, old)
        os.replace(tmp, final)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        return names
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
