"""``slipwmr reproduce --full``'s sweeps (issue 14, item 5), with computed summaries.

* regulation regions of attraction of ``derived``, ``corrected`` and ``baseline`` on a
  25 x 25 x 8 pose grid on +-3 m (headings ``-pi + (k + 1/2) pi/4``, none 0);
* the turning map ``mu in [0.2, 1.0] x v in [0.5, 4] m/s``, 12 x 12;
* the mismatch sweep: the corrected law from the Sec. 4.1 start with the plant's mass,
  inertia and traction coefficients (``alpha``, ``beta``) each off by -40 ... +40 %
  (9 values each, one at a time) and all four together (200 seeded uniform draws),
  while the controller keeps the nominal values.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from slipwmr.sweep.run import open_sweep, outcome_names, run
from slipwmr.sweep.spec import parse_spec

ROA_LAWS: tuple[str, ...] = ("derived", "corrected", "baseline")
MISMATCH_PARAMS: tuple[str, ...] = ("robot.m", "robot.I", "traction.alpha", "traction.beta")


def roa_spec(law: str, n_xy: int = 25, n_heading: int = 8, half: float = 3.0,
             t_final: float = 200.0) -> dict[str, Any]:
    """The region-of-attraction spec of ``law`` (as a TOML-shaped dict)."""
    heads = [-math.pi + (k + 0.5) * 2 * math.pi / n_heading for k in range(n_heading)]
    return {"scenario": "regulate", "law": law, "t_final": t_final, "chunk_runs": 200,
            "axes": {"start.x0": {"linspace": [-half, half, n_xy]},
                     "start.y0": {"linspace": [-half, half, n_xy]},
                     "start.phi0": heads}}


def turning_spec(n: int = 12, t_final: float = 10.0) -> dict[str, Any]:
    """The turning map spec: ``mu x speed``."""
    return {"scenario": "turn", "controller": "esc", "t_final": t_final, "chunk_runs": 12,
            "axes": {"tyre.mu": {"linspace": [0.2, 1.0, n]},
                     "turning.speed": {"linspace": [0.5, 4.0, n]}}}


def mismatch_specs(n: int = 9, n_joint: int = 200, rel: float = 0.4,
                   t_final: float = 200.0) -> dict[str, dict[str, Any]]:
    """One spec per mismatched parameter, and a joint random one."""
    out = {}
    for name in MISMATCH_PARAMS:
        out[name.replace(".", "_")] = {
            "scenario": "regulate", "law": "corrected", "t_final": t_final,
            "axes": {f"mismatch.{name}": {"linspace": [-rel, rel, n]}}}
    out["joint"] = {"scenario": "regulate", "law": "corrected", "t_final": t_final,
                    "design": "random",
                    "axes": {f"mismatch.{name}": {"uniform": [-rel, rel], "n": n_joint,
                                                  "seed": 14 + k}
                             for k, name in enumerate(MISMATCH_PARAMS)}}
    return out


def _counts(ds: Any) -> dict[str, int]:
    names = outcome_names(ds)
    oc = np.asarray(ds["outcome"].values).ravel()
    return {n: int(np.sum(oc == i)) for i, n in enumerate(names)}


def _roa_summary(ds: Any) -> dict[str, Any]:
    names = outcome_names(ds)
    oc = np.asarray(ds["outcome"].values)
    ipc = np.asarray(ds["inside_paper_condition"].values)
    reached = oc == names.index("reached")
    inside = ipc == 1
    miss = np.argwhere(inside & ~reached)
    dims = list(ds["outcome"].dims)
    missed = [{d: float(ds[d].values[i]) for d, i in zip(dims, idx, strict=True)}
              | {"outcome": names[int(oc[tuple(idx)])]} for idx in miss[:50]]
    st = np.asarray(ds["settle_time_s"].values)
    return {"counts": _counts(ds), "runs": int(oc.size),
            "inside_paper_condition": int(inside.sum()),
            "reached_inside_condition": int((inside & reached).sum()),
            "reached_outside_condition": int(((ipc == 0) & reached).sum()),
            "outside_condition": int((ipc == 0).sum()),
            "inside_condition_not_reached": missed,
            "inside_condition_not_reached_count": int(len(miss)),
            "median_settle_time_s": float(np.nanmedian(st)) if np.isfinite(st).any() else None,
            "max_settle_time_s": float(np.nanmax(st)) if np.isfinite(st).any() else None,
            "max_final_position_error_m_reached": float(np.max(
                np.asarray(ds["final_position_error_m"].values)[reached])) if reached.any()
            else None}


def _turn_summary(ds: Any) -> dict[str, Any]:
    r = np.asarray(ds["radius_over_limit"].values)
    f = np.asarray(ds["f3_steady_over_peak"].values)
    names = outcome_names(ds)
    oc = np.asarray(ds["outcome"].values)
    held = oc == names.index("held")
    mu, v = ds["tyre.mu"].values, ds["turning.speed"].values
    fail = [{"tyre.mu": float(mu[i]), "turning.speed": float(v[j])}
            for i, j in np.argwhere(~held)]
    return {"counts": _counts(ds), "runs": int(oc.size),
            "radius_over_limit_range": [float(np.nanmin(r)), float(np.nanmax(r))],
            "f3_steady_over_peak_range": [float(np.nanmin(f)), float(np.nanmax(f))],
            "missed_bars_at": fail[:50]}


def _mismatch_summary(ds: Any, axis: str | None) -> dict[str, Any]:
    names = outcome_names(ds)
    oc = np.asarray(ds["outcome"].values).ravel()
    ok = oc == names.index("reached")
    out: dict[str, Any] = {"counts": _counts(ds), "runs": int(oc.size),
                           "success_rate": float(ok.mean())}
    if axis is not None:
        err = np.asarray(ds[axis].values).ravel()
        fe = np.asarray(ds["final_position_error_m"].values).ravel()
        out["by_error"] = [{"relative_error": float(e), "outcome": names[int(o)],
                            "final_position_error_m": float(f)}
                           for e, o, f in zip(err, oc, fe, strict=True)]
        out["reached_error_range"] = ([float(err[ok].min()), float(err[ok].max())]
                                      if ok.any() else None)
    return out


def reproduce_full(out: str | Path, note: Callable[[str], None] | None = None
                   ) -> dict[str, Any]:
    """Run the ``--full`` sweeps into ``out/`` and return their computed summaries.

    Writes ``out/roa_<law>/``, ``out/turning_map/``, ``out/mismatch_<param>/`` (each a
    sweep folder) and ``out/summary.json`` (the returned dict).
    """
    say = note or print
    out = Path(out)
    t0 = time.perf_counter()
    res: dict[str, Any] = {"roa": {}, "mismatch": {}}
    for law in ROA_LAWS:
        d = out / f"roa_{law}"
        s = run(parse_spec(roa_spec(law)), d, resume=(d / "sweep.zarr").exists(), note=say)
        ds = open_sweep(d)
        res["roa"][law] = {**_roa_summary(ds), "wall_time_s": s["wall_time_s"],
                           "runs_per_s": s["runs_per_s"]}
        ds.close()
        r = res["roa"][law]
        say(f"roa {law}: {r['counts']}; inside the paper's condition "
            f"{r['reached_inside_condition']}/{r['inside_paper_condition']} reached")
    d = out / "turning_map"
    s = run(parse_spec(turning_spec()), d, resume=(d / "sweep.zarr").exists(), note=say)
    ds = open_sweep(d)
    res["turning"] = {**_turn_summary(ds), "wall_time_s": s["wall_time_s"]}
    ds.close()
    say(f"turning map: {res['turning']['counts']}")
    for name, sp in mismatch_specs().items():
        d = out / f"mismatch_{name}"
        s = run(parse_spec(sp), d, resume=(d / "sweep.zarr").exists(), note=say)
        ds = open_sweep(d)
        axis = None if name == "joint" else next(iter(sp["axes"]))
        res["mismatch"][name] = {**_mismatch_summary(ds, axis), "wall_time_s": s["wall_time_s"]}
        ds.close()
        say(f"mismatch {name}: success rate {res['mismatch'][name]['success_rate']:.2f}")
    res["wall_time_s"] = time.perf_counter() - t0
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / ".summary.json.tmp"
    tmp.write_text(json.dumps(res, indent=2, sort_keys=True, default=str) + "\n")
    tmp.replace(out / "summary.json")
    return res
