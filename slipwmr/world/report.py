"""The report's robot-world section (issue 13, item 8; ours).

:func:`robot_world_section` runs the default regulation law (``corrected``) from the
Sec. 4.1 start and the turning ESC of Sec. 4.2 (mu 0.3, 2 m/s) in the ideal and in the
robot world, and finds by bisection, for each law, the slowest control rate and the
largest sensor-noise scale at which it still meets its bar:

- regulation: final position error <= 2 cm and heading error <= 0.02 rad (200 s);
- turning: :func:`slipwmr.world.run.turning_bars` (radius <= 1.05 x the tyre limit,
  |F3| >= 0.95 x peak, speed held) at mu 0.3, v 2 m/s.

The control rate is ``servo_rate_hz / n`` with an integer ``n`` (the robot world's rule:
the law's rate divides the servo tick), bisected on ``n`` on a log scale between the
default rate (which passes) and 1 Hz. The noise scale multiplies every white-noise
standard deviation of ``[sensors]`` (gyro, accelerometer, motion capture position and
heading, ``velocity_noise``, ``lateral_noise``; not the biases or the encoder
resolution), bisected on a log scale in ``[1, 100]``. Bisection assumes that the bar,
once missed, stays missed at slower rates and larger noise; the trials are written out
so that the assumption can be read off them.

Files (``out/robot_world/``): ``regulation_ideal.json``, ``regulation_robot.json``,
``turning_ideal.json``, ``turning_robot.json`` (the runs' metrics), ``limits.json``
(the bisection: limits, brackets, trials, the tolerance), ``summary.json`` (what
:func:`slipwmr.report.robot_world_claims` reads) and ``fig_world_comparison.png``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from slipwmr.errors import SlipwmrError
from slipwmr.outputs import dumps_json
from slipwmr.world import run as W
from slipwmr.world.params import Control, Sensors, World

#: the white-noise standard deviations the noise scale multiplies
NOISE_FIELDS: tuple[str, ...] = ("gyro_noise", "acc_noise", "mocap_pos_noise",
                                 "mocap_heading_noise", "velocity_noise", "lateral_noise")
#: regulation bar (issue 13): final position [m] and heading [rad] error
REG_BAR_M, REG_BAR_RAD = 0.02, 0.02
#: turning scenario of the bars
TURN_MU, TURN_SPEED = 0.3, 2.0
#: bisection: steps per limit, the slowest rate tried [Hz], the noise-scale range
BISECT_STEPS = 5
SLOWEST_RATE_HZ = 1.0
NOISE_RANGE = (1.0, 100.0)
FOLDER = "robot_world"
FIGURE = "fig_world_comparison.png"

Note = Callable[[str], None]


def scaled_sensors(scale: float, base: Sensors | None = None) -> Sensors:
    """``base`` (default ``Sensors()``) with every white-noise std times ``scale``."""
    s = base or Sensors()
    return replace(s, **{k: scale * getattr(s, k) for k in NOISE_FIELDS})


def regulation_ok(m: Mapping[str, Any]) -> bool:
    """Regulation's bar: <= 2 cm and <= 0.02 rad from the goal at the end, no divergence."""
    pe, he = m.get("final_position_error_m"), m.get("final_heading_error_rad")
    return bool(not m.get("diverged") and pe is not None and he is not None
                and math.isfinite(pe) and math.isfinite(he)
                and pe <= REG_BAR_M and he <= REG_BAR_RAD)


def turning_ok(m: Mapping[str, Any]) -> bool:
    """Turning's bar: every entry of :func:`slipwmr.world.run.turning_bars`, no divergence."""
    return bool(not m.get("diverged") and all(W.turning_bars(m).values()))


def _reg(world: World | None = None, ideal: bool = False) -> Any:
    if ideal:
        return W.simulate_regulation("corrected", world="ideal")
    return W.simulate_regulation("corrected", world="robot",
                                 robot_cfg=W.RobotRegulation(world=world or World()))


def _turn(world: World | None = None, ideal: bool = False) -> Any:
    if ideal:
        return W.simulate_turn(TURN_MU, TURN_SPEED, world="ideal")
    return W.simulate_turn(TURN_MU, TURN_SPEED, world="robot",
                           robot_cfg=W.RobotTurning(world=world or World()))


def _key_metrics(m: Mapping[str, Any], scenario: str) -> dict[str, Any]:
    keys = (("final_position_error_m", "final_heading_error_rad") if scenario == "regulation"
            else ("radius_over_limit", "f3_steady_over_peak", "speed_rms_error_m_s"))
    return {k: m.get(k) for k in (*keys, "diverged")}


def _trial(scenario: str, world: World) -> tuple[bool, dict[str, Any]]:
    """One robot-world run; a refused or failed run (typed error) misses the bar."""
    try:
        run_ = _reg(world) if scenario == "regulation" else _turn(world)
    except SlipwmrError as e:
        return False, {"error": f"{type(e).__name__}: {e}"}
    m = run_.metrics
    ok = regulation_ok(m) if scenario == "regulation" else turning_ok(m)
    return ok, _key_metrics(m, scenario)


def bisect(passes: Callable[[float], tuple[bool, dict[str, Any]]], good: float, bad: float,
           steps: int, snap: Callable[[float], float] = float) -> dict[str, Any]:
    """Log-scale bisection between a passing ``good`` and a (presumed) failing ``bad``.

    ``bad`` is tried first; if it passes, the limit is not bracketed and is reported as
    ``bad`` (at least). Each step tries the geometric mean, snapped by ``snap``; it stops
    after ``steps`` trials or when the snapped mean equals an end.

    Returns:
        ``limit`` (the last passing value), ``bracket`` [last pass, first fail],
        ``bracketed``, ``ratio`` (fail / pass, the tolerance reached) and ``trials``.
    """
    trials: list[dict[str, Any]] = []

    def _try(v: float) -> bool:
        ok, info = passes(v)
        trials.append({"value": v, "meets_bar": ok, **info})
        return ok

    if _try(bad):
        return {"limit": bad, "bracket": [bad, None], "bracketed": False, "ratio": None,
                "trials": trials}
    for _ in range(steps):
        mid = snap(math.sqrt(good * bad))
        if mid in (good, bad):
            break
        if _try(mid):
            good = mid
        else:
            bad = mid
    return {"limit": good, "bracket": [good, bad], "bracketed": True,
            "ratio": max(good, bad) / min(good, bad), "trials": trials}


def _rate_limit(scenario: str, default_hz: float, steps: int) -> dict[str, Any]:
    servo = World().actuators.servo_rate_hz

    def snap(v: float) -> float:  # a rate the robot world accepts: servo / integer
        return servo / max(1, round(servo / v))

    res = bisect(lambda hz: _trial(scenario, World(control=Control(rate_hz=hz))),
                 default_hz, SLOWEST_RATE_HZ, steps, snap)
    res["unit"] = "Hz"
    return res


def _noise_limit(scenario: str, steps: int) -> dict[str, Any]:
    res = bisect(lambda s: _trial(scenario, World(sensors=scaled_sensors(s))),
                 NOISE_RANGE[0], NOISE_RANGE[1], steps, lambda v: float(f"{v:.3g}"))
    res["unit"] = "x default noise"
    return res


def _write(path: Path, doc: Any) -> None:
    path.write_text(dumps_json(doc))


def figure(out: Path, runs: Mapping[str, Any], peak_n: float, limit_m: float) -> Path:
    """``fig_world_comparison.png``: the four runs side by side (ideal vs robot)."""
    from slipwmr.plotting import pyplot

    plt = pyplot()

    fig, ax = plt.subplots(2, 2, figsize=(10, 7), constrained_layout=True)
    style: dict[str, dict[str, Any]] = {"ideal": {"color": "C0"},
                                        "robot": {"color": "C3", "alpha": 0.8}}
    for world in ("ideal", "robot"):
        r = runs[f"regulation_{world}"].result
        ax[0, 0].semilogy(r.t, np.hypot(r["x0"], r["y0"]) + 1e-9, label=world, **style[world])
        ax[0, 1].semilogy(r.t, np.abs(r["phi"]) + 1e-9, label=world, **style[world])
        t = runs[f"turning_{world}"].result
        ax[1, 0].plot(t.t, np.abs(t["F3"]) / peak_n, label=world, **style[world])
        rad = t["v"] / np.maximum(np.abs(t["phi_dot"]), 1e-6)
        ax[1, 1].plot(t.t, rad / limit_m, label=world, **style[world])
    ax[0, 0].axhline(REG_BAR_M, color="k", ls=":", label="bar 2 cm")
    ax[0, 1].axhline(REG_BAR_RAD, color="k", ls=":", label="bar 0.02 rad")
    ax[1, 0].axhline(0.95, color="k", ls=":", label="bar 0.95")
    ax[1, 1].axhline(1.05, color="k", ls=":", label="bar 1.05")
    ax[1, 1].set_ylim(0.0, 3.0)
    for a, title, yl in ((ax[0, 0], "(a) regulation: |P_o| (corrected law)", "m"),
                         (ax[0, 1], "(b) regulation: |phi|", "rad"),
                         (ax[1, 0], f"(c) turning: |F3| / peak (mu {TURN_MU}, {TURN_SPEED} m/s)",
                          "-"),
                         (ax[1, 1], "(d) turning: radius v/|phi'| / tyre limit", "-")):
        a.set_title(title, fontsize=10)
        a.set_xlabel("t [s]")
        a.set_ylabel(yl)
        a.legend(fontsize=8)
    path = out / FIGURE
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def robot_world_section(out: Path, note: Note | None = None,
                        steps: int = BISECT_STEPS) -> dict[str, Any]:
    """Run the side-by-side comparison and the bisections; write ``out/robot_world/``.

    Args:
        out: the report folder (the files go to ``out/robot_world/``).
        note: progress lines (e.g. ``reproduce``'s); default silent.
        steps: bisection steps per limit.

    Returns:
        The contents of ``summary.json`` (:func:`load_summary`).
    """
    say = note or (lambda _s: None)
    d = out / FOLDER
    d.mkdir(parents=True, exist_ok=True)
    t0, c0 = time.perf_counter(), time.process_time()
    runs = {"regulation_ideal": _reg(ideal=True), "regulation_robot": _reg(),
            "turning_ideal": _turn(ideal=True), "turning_robot": _turn()}
    for name, r in runs.items():
        _write(d / f"{name}.json", r.metrics)
    side: dict[str, Any] = {}
    for name, r in runs.items():
        scenario, world = name.split("_")
        m = r.metrics
        ok = regulation_ok(m) if scenario == "regulation" else turning_ok(m)
        side.setdefault(scenario, {})[world] = {**_key_metrics(m, scenario), "meets_bar": ok,
                                                "control_rate_hz": m.get("control_rate_hz")}
    say("robot world: " + "; ".join(
        f"{s} {w} {'meets' if v['meets_bar'] else 'misses'} its bar"
        for s, ws in side.items() for w, v in ws.items()))
    tm = runs["turning_ideal"].metrics
    fig = figure(d, runs, float(tm["f3_peak_N"]), float(tm["radius_limit_m"]))
    limits: dict[str, Any] = {}
    for scenario, default_hz in (("regulation", W.REGULATION_RATE_HZ),
                                 ("turning", W.TURNING_RATE_HZ)):
        if not side[scenario]["robot"]["meets_bar"]:
            limits[scenario] = {"rate": None, "noise": None,
                                "why": "misses its bar at the robot world's defaults"}
            continue
        limits[scenario] = {"rate": _rate_limit(scenario, default_hz, steps),
                            "noise": _noise_limit(scenario, steps)}
        say(f"robot world: {scenario} slowest rate {limits[scenario]['rate']['limit']:.4g} Hz, "
            f"largest noise x{limits[scenario]['noise']['limit']:.3g}")
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    doc_limits = {
        "method": (f"log-scale bisection, {steps} steps after the far end; the rate is "
                   "servo_rate_hz / n with an integer n, from the default rate to "
                   f"{SLOWEST_RATE_HZ:g} Hz; the noise scale multiplies "
                   f"{', '.join(NOISE_FIELDS)} in [{NOISE_RANGE[0]:g}, {NOISE_RANGE[1]:g}]; "
                   "tolerance: the bracket's ratio ('ratio')"),
        "bars": {"regulation": f"final position <= {REG_BAR_M} m and heading <= "
                               f"{REG_BAR_RAD} rad from the Sec. 4.1 start (200 s)",
                 "turning": f"radius <= 1.05 x limit, |F3| >= 0.95 x peak, speed held, at mu "
                            f"{TURN_MU}, v {TURN_SPEED} m/s"},
        "default_noise": {k: getattr(Sensors(), k) for k in NOISE_FIELDS},
        **limits}
    _write(d / "limits.json", doc_limits)
    summary = {"side_by_side": side, "limits": {k: {q: (None if v[q] is None else {
        kk: v[q][kk] for kk in ("limit", "bracket", "bracketed", "ratio", "unit")})
        for q in ("rate", "noise")} for k, v in limits.items()},
        "settings": {"regulation_robot": runs["regulation_robot"].metrics.get("settings"),
                     "turning_robot_rate_hz": runs["turning_robot"].metrics.get(
                         "control_rate_hz")},
        "figure": f"{FOLDER}/{fig.name}", "wall_s": wall, "cpu_s": cpu}
    _write(d / "summary.json", summary)
    say(f"robot world: {wall:.1f} s wall, {cpu:.1f} s CPU")
    return load_summary(out)


def load_summary(out: Path) -> dict[str, Any]:
    """``out/robot_world/summary.json`` as written by :func:`robot_world_section`."""
    import json

    doc: dict[str, Any] = json.loads((out / FOLDER / "summary.json").read_text())
    return doc


__all__ = ["NOISE_FIELDS", "bisect", "figure", "load_summary", "regulation_ok",
           "robot_world_section", "scaled_sensors", "turning_ok"]
