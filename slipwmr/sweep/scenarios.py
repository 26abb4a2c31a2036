"""Per-scenario planning (spec -> validated runs) and chunk execution (runs -> metrics).

:func:`plan` builds every run's parameter dataclasses (that is the validation) and
groups the runs by compiled configuration. :func:`compute_chunk` takes a plain,
picklable payload (so a Dask worker can run it) and returns one array per metric.

Mismatch loops: the controller reads ``p_model``, the plant (and the recorded forces)
read ``p``. They are the scenarios' own ``_loop(..., mismatch=True)``
(:func:`regulation_loop`, :func:`turning_loop`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import cache, lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from slipwmr.errors import InvalidParameterError, SingularStateError
from slipwmr.sweep.spec import SweepSpec

#: outcome codes stored in the Dataset (``flag_values`` / ``flag_meanings``)
REG_OUTCOMES: tuple[str, ...] = ("reached", "ended_elsewhere", "diverged", "refused")
TURN_OUTCOMES: tuple[str, ...] = ("held", "missed", "diverged")
NOT_RUN = -1

#: (name, unit, description) of the per-run variables
REG_VARS: tuple[tuple[str, str, str], ...] = (
    ("final_position_error_m", "m", "|P_o| at the last recorded row"),
    ("final_heading_error_rad", "rad", "|phi| wrapped, at the last recorded row"),
    ("settle_time_s", "s", "entry into |P_o| < 1 cm, |phi| < 0.01 rad for good (NaN: never)"),
    ("diverged_at_s", "s", "first recorded row out of the bounds / non-finite (NaN: none)"),
    ("max_wheel_speed_rad_s", "rad/s", "max |th_i_dot| over the run"),
    ("max_abs_slip_ratio", "1", "max |sr_i| over the run"),
    ("y10_w10", "1", "y1 w1 at the start (the condition after Eq. 51 is >= 0)"),
    ("stopped_at_s", "s", "time of the last integrated row (< t_final: stopped early)"),
)
TURN_VARS: tuple[tuple[str, str, str], ...] = (
    ("f3_steady_over_peak", "1", "mean |F3| over the last half / tyre peak"),
    ("radius_over_limit", "1", "steady radius / limit m v^2 / F3_peak"),
    ("speed_rms_error_m_s", "m/s", "rms of v - v_r"),
    ("observer_rms_error_N", "N", "rms of the observer's F3 error"),
    ("steady_radius_m", "m", "least-squares circle over the last half"),
    ("radius_limit_m", "m", "m v^2 / F3_peak"),
    ("steady_slip_angle_rad", "rad", "mean slip angle over the last half"),
    ("diverged_at_s", "s", "first recorded row non-finite (NaN: none)"),
)


# --- loops --------------------------------------------------------------------------------


@cache
def regulation_loop(law: str, mismatch: bool) -> Any:
    """The regulation loop of ``law``; with ``mismatch`` the law reads ``p_model``.

    :func:`slipwmr.regulation._loop` itself (one loop, one compile cache per law).
    """
    from slipwmr import regulation as R

    return R._loop(law, mismatch=True) if mismatch else R._loop(law)


@cache
def turning_loop(controller: str, mismatch: bool) -> Any:
    """The turning loop; with ``mismatch`` controller and observer read ``p_model``."""
    from slipwmr import turning as T

    return T._loop(controller, mismatch=True) if mismatch else T._loop(controller)


# --- plan ---------------------------------------------------------------------------------


@dataclass
class Group:
    """Runs of one chunk that share a compiled configuration."""

    key: tuple[Any, ...]
    index: list[int] = field(default_factory=list)  # positions within the chunk
    x0: list[NDArray[np.float64]] = field(default_factory=list)
    xc0: list[NDArray[np.float64]] = field(default_factory=list)
    params: list[dict[str, NDArray[np.float64]]] = field(default_factory=list)
    ctx: list[Any] = field(default_factory=list)


@dataclass
class RunPlan:
    """One run: its configuration key, initial state, parameter vectors, metric context."""

    key: tuple[Any, ...] | None
    x0: NDArray[np.float64] | None = None
    xc0: NDArray[np.float64] | None = None
    params: dict[str, NDArray[np.float64]] | None = None
    ctx: Any = None
    refused: str | None = None


def _apply(obj: Any, values: Mapping[str, float], where: str, context: str) -> Any:
    if not values:
        return obj
    try:
        return replace(obj, **values)
    except InvalidParameterError as exc:
        raise InvalidParameterError(f"sweep spec: {exc} (at {context})") from None
    except TypeError as exc:
        raise InvalidParameterError(f"sweep spec: [{where}] {exc} (at {context})") from None


def _by_section(spec: SweepSpec, values: Mapping[str, float], mismatch: bool
                ) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    for a in spec.axes:
        if a.mismatch == mismatch:
            v = values[a.name]
            if a.section == "sim" and a.key in ("record_every", "substeps"):
                v = int(round(v))
            out.setdefault(a.section, {})[a.key] = v
    return out


def _ctx_str(values: Mapping[str, float]) -> str:
    return ", ".join(f"{k} = {v:.6g}" for k, v in values.items())


def _mismatch_apply(obj: Any, rel: Mapping[str, float], section: str, context: str) -> Any:
    scaled = {k: getattr(obj, k) * (1.0 + e) for k, e in rel.items()}
    return _apply(obj, scaled, f"mismatch.{section}", context)


def plan_regulation(spec: SweepSpec) -> list[RunPlan]:
    """Validate and describe every regulation run (C order over the spec's shape)."""
    from slipwmr import generated as gen
    from slipwmr import regulation as R

    base = R.setup_from_toml(spec.params)
    try:
        base = replace(base, sim=replace(base.sim, t_final=spec.t_final))
    except InvalidParameterError as exc:
        raise InvalidParameterError(f"sweep spec: t_final: {exc}") from None
    law = spec.law
    mismatch = any(a.mismatch for a in spec.axes)
    plabels = gen.describe("model_design_rhs").input("p").labels
    gname = "gains_b" if law == "baseline" else "gains"
    gfun = R.CONTROLLERS[law]  # the law's own emitted controller (its gains' labels)
    glabels = gen.describe(gfun).input(gname).labels
    # the fast path needs every label to be a field of the sections (else param_vectors)
    fields_ = {*vars(base.robot), *vars(base.traction),
               *vars(base.baseline if law == "baseline" else base.gains)}
    fast = set(plabels) | set(glabels) <= fields_ and set(
        R.param_vectors(base, law)) == {"p", gname}
    out = []
    for i in range(spec.n_runs):
        values = spec.run_values(i)
        ctx = _ctx_str(values)
        sec = _by_section(spec, values, False)
        mis = _by_section(spec, values, True)
        start = _apply(R.Start(), sec.get("start", {}), "start", ctx)
        model = R.Setup(robot=_apply(base.robot, sec.get("robot", {}), "robot", ctx),
                        traction=_apply(base.traction, sec.get("traction", {}), "traction", ctx),
                        gains=_apply(base.gains, sec.get("regulation", {}), "regulation", ctx),
                        baseline=_apply(base.baseline, sec.get("baseline", {}), "baseline", ctx),
                        sim=_apply(base.sim, sec.get("sim", {}), "sim", ctx))
        plant = replace(model,
                        robot=_mismatch_apply(model.robot, mis.get("robot", {}), "robot", ctx),
                        traction=_mismatch_apply(model.traction, mis.get("traction", {}),
                                                 "traction", ctx))
        sim = model.sim
        try:
            R.check_start(model, start, law, spec.require_condition)
        except SingularStateError as exc:
            out.append(RunPlan(None, refused=str(exc)))
            continue
        key = ("regulate", law, mismatch, R.auto_substeps(plant, law), sim.dt,
               sim.record_every, sim.t_final)
        if fast:  # the two vectors by label (what param_vectors does, without its look-ups)
            vals = {**{k: float(v) for k, v in vars(plant.robot).items()},
                    **{k: float(v) for k, v in vars(plant.traction).items()}}
            gsrc = model.baseline if law == "baseline" else model.gains
            params = {"p": np.array([vals[n] for n in plabels]),
                      gname: np.array([float(getattr(gsrc, n)) for n in glabels])}
            pm = np.array([float({**vars(model.robot), **vars(model.traction)}[n])
                           for n in plabels])
        else:
            params = {k: np.asarray(v, float) for k, v in R.param_vectors(model, law).items()}
            pm = params["p"]
            params["p"] = np.asarray(R.param_vectors(plant, law)["p"], float)
        if mismatch:
            params["p_model"] = pm
        out.append(RunPlan(key, start.state(), None, params, (model, start)))
    return out


@lru_cache(maxsize=4096)
def _peaks(tyre: Any, robot: Any) -> Any:
    from slipwmr.turning import tyre_peaks

    return tyre_peaks(tyre, robot)


def _turn_base(spec: SweepSpec) -> tuple[Any, Any, dict[str, Any] | None, Any, Any]:
    from slipwmr import params as PR

    cfg = PR.load_config(spec.params)  # one reader for every command's sections
    sim = _apply(cfg.turning_sim, {"t_final": spec.t_final}, "sim", "t_final")
    return (cfg.robot, cfg.tyre, dict(cfg.turning_overrides) or None, cfg.references, sim)


def _p_full(tyre: Any, robot: Any) -> dict[str, float]:
    """``model_full_rhs``'s ``p`` by label."""
    from slipwmr import params as PR

    return dict(PR.full_plant_params(robot, tyre))


def plan_turning(spec: SweepSpec) -> list[RunPlan]:
    """Validate and describe every turning run (C order over the spec's shape)."""
    from slipwmr import generated as gen
    from slipwmr import turning as T
    from slipwmr.params import override, require

    robot0, tyre0, gains_over, refs0, sim0 = _turn_base(spec)
    labels = tuple(gen.describe("model_full_rhs").input("p").labels)
    mismatch = any(a.mismatch for a in spec.axes)
    ctl = spec.law
    out = []
    for i in range(spec.n_runs):
        values = spec.run_values(i)
        ctx = _ctx_str(values)
        sec = _by_section(spec, values, False)
        mis = _by_section(spec, values, True)
        robot = _apply(robot0, sec.get("robot", {}), "robot", ctx)
        tyre = _apply(tyre0, sec.get("tyre", {}), "tyre", ctx)
        refs = _apply(refs0, sec.get("references", {}), "references", ctx)
        sim = _apply(sim0, sec.get("sim", {}), "sim", ctx)
        tg = dict(sec.get("turning", {}))
        speed = float(tg.pop("speed", 2.0))
        try:
            require(math.isfinite(speed) and speed > 0, "turning.speed", speed,
                    "must be > 0 (the turning law divides by the forward speed, Eq. 54)")
            gains = T.TurningGains.rule(tyre, robot)
            if gains_over:
                gains = override(gains, gains_over, "turning")
            gains = replace(gains, **tg)
            gains.check_against(tyre, robot)
        except InvalidParameterError as exc:
            raise InvalidParameterError(f"sweep spec: {exc} (at {ctx})") from None
        p_robot = _mismatch_apply(robot, mis.get("robot", {}), "robot", ctx)
        p_tyre = _mismatch_apply(tyre, mis.get("tyre", {}), "tyre", ctx)
        p_truth = _p_full(p_tyre, p_robot)
        p_model = _p_full(tyre, robot)
        params = {"p": np.array([p_truth[n] for n in labels]),
                  "gains": np.array(gains.vector(speed), float)}
        if mismatch:
            params["p_model"] = np.array([p_model[n] for n in labels])
        peaks_model = _peaks(tyre, robot)
        if ctl == "sa_regulator":
            params["gains_ref"] = np.array([peaks_model.sa_peak, refs.k_sa])
        if ctl == "pure_rolling":
            limit = robot.m * speed**2 / peaks_model.f3_peak_N
            params["gains_pr"] = np.array([speed, refs.radius_factor * limit, refs.k_w])
        w0 = speed / p_robot.r
        x0 = np.array([0.0, 0.0, 0.0, 0.0, speed, speed, w0, w0])
        key = ("turn", ctl, mismatch, int(sim.substeps), sim.dt, int(sim.record_every),
               sim.t_final)
        ctx_run = (p_tyre, p_robot, _peaks(p_tyre, p_robot), speed, sim, labels)
        out.append(RunPlan(key, x0, np.zeros(3), params, ctx_run))
    return out


def plan(spec: SweepSpec) -> list[RunPlan]:
    """Every run of ``spec``, validated (raises before anything is written)."""
    return plan_regulation(spec) if spec.scenario == "regulate" else plan_turning(spec)


def payload(spec: SweepSpec, runs: Sequence[RunPlan], chunk_id: int) -> dict[str, Any]:
    """The picklable work item of one chunk: its runs grouped by configuration."""
    groups: dict[tuple[Any, ...], Group] = {}
    refused: list[tuple[int, str]] = []
    for j, r in enumerate(runs):
        if r.key is None:
            refused.append((j, r.refused or "refused"))
            continue
        g = groups.setdefault(r.key, Group(r.key))
        g.index.append(j)
        assert r.x0 is not None and r.params is not None
        g.x0.append(r.x0)
        g.xc0.append(r.xc0 if r.xc0 is not None else np.zeros(0))
        g.params.append(r.params)
        g.ctx.append(r.ctx)
    return {"chunk": chunk_id, "n": len(runs), "scenario": spec.scenario,
            "stop": (spec.stop.enabled, spec.stop.hold_s, spec.stop.segment_s),
            "refused": refused,
            "groups": [{"key": g.key, "index": g.index, "x0": np.stack(g.x0),
                        "xc0": np.stack(g.xc0),
                        "params": {k: np.stack([p[k] for p in g.params]) for k in g.params[0]},
                        "ctx": g.ctx} for g in groups.values()]}


# --- execution ----------------------------------------------------------------------------


def regulation_stop(loop: Any, hold_s: float, dt_row: float
                    ) -> Callable[[float, NDArray[np.float64]], NDArray[np.bool_]]:
    """The early-stop predicate of the engine contract for regulation runs.

    ``stop(t, rows)`` with ``rows`` of shape ``(runs, n_rows_so_far, nrow)`` returns
    which runs are settled: every row of the last ``hold_s`` within the goal tolerance
    (``|P_o| < SETTLE_POS_M``, ``|phi| < SETTLE_PHI_RAD``) or a non-finite row.
    """
    from slipwmr.regulation import SETTLE_PHI_RAD, SETTLE_POS_M
    from slipwmr.results import GROUPS

    names = [n for g in GROUPS for n in loop.labels.get(g, ())]
    ix, iy, ip = names.index("x0"), names.index("y0"), names.index("phi")
    k = int(math.ceil(hold_s / dt_row - 1e-9)) + 1

    def stop(t: float, rows: NDArray[np.float64]) -> NDArray[np.bool_]:
        bad = ~np.isfinite(rows).all(axis=(1, 2))
        if rows.shape[1] < k:
            return bad
        tail = rows[:, -k:, :]
        with np.errstate(invalid="ignore"):
            phi = tail[..., ip]  # wrapped, as the settle time wraps it
            inside = ((np.hypot(tail[..., ix], tail[..., iy]) < SETTLE_POS_M)
                      & (np.abs(np.arctan2(np.sin(phi), np.cos(phi))) < SETTLE_PHI_RAD)
                      ).all(axis=1)
        return inside | bad

    return stop


def _concat(pieces: Sequence[tuple[float, Any]], meta_extra: Mapping[str, Any]) -> Any:
    """Join consecutive segment results (each starting at its offset) into one result."""
    from slipwmr.results import GROUPS, Divergence, SimResult

    first = pieces[0][1]
    parts: dict[str, list[NDArray[np.float64]]] = {g: [] for g in ("t", *GROUPS)}
    div = None
    wall = 0.0
    for n, (t0, r) in enumerate(pieces):
        s = 0 if n == 0 else 1  # the first row repeats the previous segment's last
        parts["t"].append(r.t[s:] + t0)
        for g in GROUPS:
            parts[g].append(getattr(r, g)[s:])
        wall += float(r.meta.get("wall_time_s", 0.0))
        if r.divergence is not None:
            d = r.divergence
            div = Divergence(d.t + t0, d.state, d.reason)
    meta = dict(first.meta, wall_time_s=wall, **meta_extra)
    return SimResult(t=np.concatenate(parts["t"]),
                     **{g: np.concatenate(parts[g]) for g in GROUPS},
                     names=first.names, units=first.units, meta=meta, divergence=div)


USE_ENGINE_STOP = True
"""Use the engine's ``stop=`` when it has it (else: segments of ``segment_s``)."""


@cache
def engine_has_stop() -> bool:
    """Whether :func:`slipwmr.engine.simulate_batch` takes ``stop=`` (the engine contract)."""
    import inspect

    from slipwmr.engine import simulate_batch

    return "stop" in inspect.signature(simulate_batch).parameters


def run_segmented(loop: Any, X0: NDArray[np.float64], XC0: NDArray[np.float64] | None,
                  P: Mapping[str, NDArray[np.float64]], t_final: float, dt: float,
                  substeps: int, record_every: int, bounds: Any,
                  stop: Callable[[float, NDArray[np.float64]], NDArray[np.bool_]] | None,
                  segment_s: float, n_threads: int) -> list[Any]:
    """Integrate a batch in segments; runs that ``stop`` (or diverge) are not continued.

    When the engine has the contract's ``simulate_batch(..., stop=)``, that does the
    work in one call instead. Continuing from a segment's last row is exact: the rows
    are the states at sample instants, and the controller is re-evaluated at every
    sample anyway.
    """
    from slipwmr.engine import simulate_batch
    from slipwmr.results import GROUPS

    if stop is not None and USE_ENGINE_STOP and engine_has_stop():
        return list(simulate_batch(loop, X0, XC0, dict(P), t_final, dt, substeps,
                                   record_every, bounds, on_divergence="truncate",
                                   progress=False, n_threads=n_threads, stop=stop))
    n = X0.shape[0]
    row_dt = dt * record_every
    n_rows = int(round(t_final / row_dt))
    seg_rows = n_rows if stop is None else max(1, min(n_rows, int(round(segment_s / row_dt))))
    X = X0.copy()
    nxc, nxd = loop.nxc, int(getattr(loop, "nxd", 0))
    XC = (None if nxc == 0 else np.zeros((n, nxc)) if XC0 is None or XC0.shape[1] == 0
          else XC0.copy())
    XD = None if nxd == 0 else np.zeros((n, nxd))  # the engine's default xd0
    pieces: list[list[tuple[float, Any]]] = [[] for _ in range(n)]
    active = np.arange(n)
    done_rows = 0
    stopped_at: dict[int, float] = {}
    while active.size and done_rows < n_rows:
        rows = min(seg_rows, n_rows - done_rows)
        t0 = done_rows * row_dt
        kw: dict[str, Any] = {} if XD is None else {"xd0": XD[active]}
        res = simulate_batch(loop, X[active], None if XC is None else XC[active],
                             {k: v[active] for k, v in P.items()}, rows * row_dt, dt,
                             substeps, record_every, bounds, on_divergence="truncate",
                             progress=False, n_threads=n_threads, **kw)
        done_rows += rows
        finished = np.zeros(active.size, bool)
        live = []
        for j, (i, r) in enumerate(zip(active, res, strict=True)):
            pieces[i].append((t0, r))
            if r.divergence is not None:
                finished[j] = True
            else:
                live.append(j)
                X[i] = r.x[-1]
                if XC is not None:
                    XC[i] = r.xc[-1]
                if XD is not None and r.xd is not None:
                    XD[i] = r.xd[-1]
        if stop is not None and live and done_rows < n_rows:
            sel = [active[j] for j in live]
            hist = np.stack([np.concatenate([np.hstack([getattr(p, g) for g in GROUPS])[s:]
                                             for s, (_, p) in ((0 if m == 0 else 1, q)
                                                               for m, q in enumerate(pieces[i]))])
                             for i in sel])
            hit = stop(done_rows * row_dt, hist)
            for j, h in zip(live, hit, strict=True):
                if h:
                    finished[j] = True
                    stopped_at[int(active[j])] = done_rows * row_dt
        active = active[~finished]
    return [_concat(pieces[i], {"stopped_early_at_s": stopped_at.get(i)}) for i in range(n)]


def _reg_outcome(m: Mapping[str, Any]) -> int:
    from slipwmr.regulation import SETTLE_PHI_RAD, SETTLE_POS_M

    if m["diverged"]:
        return REG_OUTCOMES.index("diverged")
    if m["final_position_error_m"] <= SETTLE_POS_M and (
            m["final_heading_error_rad"] <= SETTLE_PHI_RAD):
        return REG_OUTCOMES.index("reached")
    return REG_OUTCOMES.index("ended_elsewhere")


def _nan(v: Any) -> float:
    return float("nan") if v is None else float(v)


def _compute_regulation(pl: Mapping[str, Any], n_threads: int) -> dict[str, NDArray[Any]]:
    from slipwmr import regulation as R

    n = pl["n"]
    out: dict[str, NDArray[Any]] = {k: np.full(n, np.nan) for k, _, _ in REG_VARS}
    out["outcome"] = np.full(n, NOT_RUN, np.int8)
    out["inside_paper_condition"] = np.full(n, -1, np.int8)
    for j, _msg in pl["refused"]:
        out["outcome"][j] = REG_OUTCOMES.index("refused")
    enabled, hold_s, segment_s = pl["stop"]
    for g in pl["groups"]:
        _, law, mismatch, sub, dt, rec, t_final = g["key"]
        loop = regulation_loop(law, mismatch)
        stop = regulation_stop(loop, hold_s, dt * rec) if enabled else None
        res = run_segmented(loop, g["x0"], None, g["params"], t_final, dt, sub, rec,
                            R.BOUNDS, stop, segment_s, n_threads)
        for j, r, (setup, start) in zip(g["index"], res, g["ctx"], strict=True):
            m = R.metrics(r, law, setup, start)
            out["outcome"][j] = _reg_outcome(m)
            for k, _, _ in REG_VARS:
                if k == "stopped_at_s":
                    out[k][j] = float(r.t[-1])
                else:
                    out[k][j] = _nan(m.get(k))
            ipc = m.get("inside_paper_condition")
            out["inside_paper_condition"][j] = -1 if ipc is None else int(bool(ipc))
    return out


def _compute_turning(pl: Mapping[str, Any], n_threads: int) -> dict[str, NDArray[Any]]:
    from slipwmr import turning as T

    n = pl["n"]
    out: dict[str, NDArray[Any]] = {k: np.full(n, np.nan) for k, _, _ in TURN_VARS}
    out["outcome"] = np.full(n, NOT_RUN, np.int8)
    for g in pl["groups"]:
        _, ctl, mismatch, sub, dt, rec, t_final = g["key"]
        loop = turning_loop(ctl, mismatch)
        labels = g["ctx"][0][5]
        if tuple(loop.param_labels["p"]) != labels:
            raise InvalidParameterError(f"turning loop p labels {loop.param_labels['p']} "
                                        f"differ from TyreParams.p_full's {labels}")
        res = run_segmented(loop, g["x0"], g["xc0"], g["params"], t_final, dt, sub, rec,
                            getattr(T, "BOUNDS", None), None, t_final, n_threads)
        for j, r, (tyre, robot, peaks, speed, sim, _) in zip(g["index"], res, g["ctx"],
                                                              strict=True):
            if r.divergence is not None or len(r.t) < 4:
                out["outcome"][j] = TURN_OUTCOMES.index("diverged")
                out["diverged_at_s"][j] = float(r.divergence.t) if r.divergence else np.nan
                continue
            m = T.turning_metrics(r, tyre, robot, peaks, speed, 0.0, sim)
            for k, _, _ in TURN_VARS:
                if k != "diverged_at_s":
                    out[k][j] = _nan(m.get(k))
            ok = all(T.bars(m).values())
            out["outcome"][j] = TURN_OUTCOMES.index("held" if ok else "missed")
    return out


def compute_chunk(pl: Mapping[str, Any], n_threads: int = 1) -> dict[str, Any]:
    """Run one chunk (a Dask task or a local call); metric arrays in chunk run order."""
    t0 = time.perf_counter()
    if pl["scenario"] == "regulate":
        out = _compute_regulation(pl, n_threads)
    else:
        out = _compute_turning(pl, n_threads)
    return {"chunk": pl["chunk"], "data": out, "wall_s": time.perf_counter() - t0}
