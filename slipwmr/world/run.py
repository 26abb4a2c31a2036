"""``simulate_regulation`` / ``simulate_turn`` with ``world="ideal" | "robot"``.

``world="ideal"`` calls today's :func:`slipwmr.regulation.simulate_regulation` and
:func:`slipwmr.turning.simulate_turn` unchanged (bit for bit). ``world="robot"`` assembles
the robot's loop from blocks (:mod:`slipwmr.world.scenarios`) and returns the same run
objects and metrics, plus ``world``, ``control_rate_hz``, the four settings sections, the
sensor sources, and (``error_estimate=True``) the step-halving integration-error estimate.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from slipwmr.errors import InvalidParameterError
from slipwmr.params import RobotParams
from slipwmr.world import scenarios as sc
from slipwmr.world.blocks import Block, WorldLoop, assemble
from slipwmr.world.loop import loop_noise, run
from slipwmr.world.params import WORLDS, World

REGULATION_RATE_HZ = 100.0
TURNING_RATE_HZ = 1000.0
#: the robot world's default plant speed regularisation [m/s] (see RobotRegulation)
ROBOT_EPS_V = 0.05


def _check_world(world: str) -> None:
    if world not in WORLDS:
        raise InvalidParameterError(f"world = {world!r}: must be one of {list(WORLDS)}")


# --- regulation ---------------------------------------------------------------------------


@dataclass(frozen=True)
class RobotRegulation:
    """A regulation run in the robot world.

    Attributes:
        robot: the PLANT's geometry and inertia.
        tyre: the plant's Magic Formula tyre (``slipwmr.turning.TyreParams``); its
            ``eps_v`` defaults to :data:`ROBOT_EPS_V` = 5 cm/s here: the full plant's
            wheel-spin mode at rest has rate ``alpha r^2/(eps_v I_w)`` (1.6e6 1/s at
            ``eps_v = 1 mm/s``: 1e8 RK4 steps for one 200 s run); 5 cm/s is a tyre's
            low-speed relaxation range and keeps it at 3.3e4 1/s.
        gains: the law's gains (``slipwmr.params.RegulationGains``).
        world: ``[control] [actuators] [sensors] [controller_model]``.
        t_final: horizon [s]; record_every: ticks per recorded row.
        substep_factor: RK4 sub-steps per tick = factor x the stability minimum.
    """

    robot: RobotParams = field(default_factory=RobotParams)
    tyre: Any = None
    gains: Any = None
    world: World = field(default_factory=World)
    t_final: float = 200.0
    record_every: int = 100
    substep_factor: float = 1.0

    def resolved(self) -> RobotRegulation:
        """Defaults filled in (tyre with :data:`ROBOT_EPS_V`, Sec. 4.1 gains)."""
        from slipwmr.params import RegulationGains
        from slipwmr.turning import TyreParams

        return replace(self, tyre=self.tyre or TyreParams(eps_v=ROBOT_EPS_V),
                       gains=self.gains or RegulationGains())


def plant_and_model(cfg: RobotRegulation, w: World
                    ) -> tuple[dict[str, float], dict[str, float], float, int]:
    """What every regulation loop of the robot world derives from a resolved ``cfg`` in ``w``.

    Returns:
        The plant's parameters (``p_full`` by label), the controller's model
        (:func:`slipwmr.world.scenarios.controller_model`), the plant's stiff rate at zero
        slip [1/s] and the RK4 sub-steps per tick it needs.
    """
    p_full = cfg.tyre.p_full(cfg.robot)
    model = sc.controller_model(w, cfg.robot, p_full, cfg.tyre.eps_v)
    slopes = sc.controller_model(World(), cfg.robot, p_full, cfg.tyre.eps_v)
    rate = sc.stiff_rate(p_full, (slopes["alpha"], slopes["beta"]))
    return p_full, model, rate, sc.substeps_for(rate, w.actuators.ts, cfg.substep_factor)


def regulation_loop(law: str, cfg: RobotRegulation, x_start: np.ndarray,
                    swap: Mapping[str, Block] | None = None) -> tuple[WorldLoop, dict[str, Any]]:
    """Assemble the robot world's regulation loop (blocks in ``swap`` replace defaults).

    Returns:
        The loop and a description (model parameters, rates, substeps).
    """
    from slipwmr.regulation import LAWS

    if law not in (*LAWS, "phased"):
        raise InvalidParameterError(f"law = {law!r}: the robot world runs "
                                    f"{[*LAWS, 'phased']}")
    if law == "phased" and cfg.world.actuators.drive == "servo":
        raise InvalidParameterError("law 'phased' runs with actuators.drive = 'torque' only")
    cfg = cfg.resolved()
    w = cfg.world
    n_c, n_m = w.check(cfg.robot, REGULATION_RATE_HZ)
    p_full, model, rate, sub = plant_and_model(cfg, w)
    blocks = {
        "plant": sc.full_plant(p_full),
        "sensors": sc.robot_sensors(w, p_full, n_m, x_start),
        "estimator": sc.pass_through_estimator(),
    }
    c = w.control
    cont = c.mode == "continuous"
    if cont:  # the law inside every RK4 stage: one tick per sample, no computation delay
        n_c, c = 1, replace(c, delay_samples=0)
    if w.actuators.drive == "servo":
        blocks["controller"] = sc.regulation_controller(law, model, asdict(cfg.gains), n_c,
                                                        c.delay_samples)
        blocks["actuators"] = sc.wheel_speed_servo(w)
    else:
        blocks["controller"] = sc.regulation_force_controller(
            law, model, asdict(cfg.gains), n_c, c.delay_samples,
            (c.terminal, c.terminal_heading, c.terminal_distance, c.terminal_rate),
            lateral_model=w.sensors.lateral_source == "model", t_control=n_c * w.actuators.ts,
            pre=(float(abs(x_start[2]) < c.premanoeuvre_heading),
                 math.copysign(math.pi / 2, x_start[2]), c.premanoeuvre_rate))
        blocks["actuators"] = sc.force_drive(w, model)
    blocks.update(swap or {})
    loop = assemble(**blocks, ts=w.actuators.ts, substeps=sub, continuous=cont,
                    name=f"world_reg_{law}" + ("_continuous" if cont else ""))
    return loop, {"controller_model": model, "n_control_ticks": n_c, "n_mocap_ticks": n_m,
                  "stiff_rate_1_s": rate}


def simulate_regulation(law: str = "corrected", start: Any = None, setup: Any = None, *,
                        world: str = "robot", robot_cfg: RobotRegulation | None = None,
                        error_estimate: bool = False,
                        swap: Mapping[str, Block] | None = None) -> Any:
    """Sec. 4.1 regulation in the ideal or the robot world.

    Args:
        law: ``corrected`` (default), ``derived``, ``paper`` (``baseline``: ideal only).
        start: ``slipwmr.regulation.Start`` (default the paper's).
        setup: ideal world only: ``slipwmr.regulation.Setup``.
        world: ``"ideal"`` (today's loop, unchanged) or ``"robot"``.
        robot_cfg: robot world settings (default :class:`RobotRegulation`).
        error_estimate: also run at half the RK4 step and report the difference.
        swap: blocks replacing the defaults by role (``{"sensors": my_block}``).

    Returns:
        ``slipwmr.regulation.RegulationRun``; robot-world metrics add ``world``,
        ``control_rate_hz``, ``settings``, ``sources`` and ``integration_error_estimate``.
    """
    from slipwmr import regulation as R

    _check_world(world)
    start = start or R.Start()
    if world == "ideal":
        run_ = R.simulate_regulation(law, start, setup)
        run_.metrics.update({"world": "ideal", "control_rate_hz": None})
        return run_
    cfg = (robot_cfg or RobotRegulation()).resolved()
    xs = start.state()
    x0 = np.array([*xs, 0.0, 0.0, 0.0, 0.0])
    if abs(xs[2]) < 1e-9:
        raise R.SingularStateError(f"phi0 = {start.phi0}: the sigma-process divides by z3 = phi")
    res, loop, info = _regulation_result(law, cfg, x0, swap)
    model = info["controller_model"]
    ideal_setup = R.Setup(robot=sc.robot_of(model, cfg.robot), traction=sc.linear_traction(model),
                          gains=cfg.gains)
    m = R.metrics(res, law, ideal_setup, start)
    m.update(_world_fields(cfg.world, REGULATION_RATE_HZ, loop, info))
    m["plant"] = {"robot": asdict(cfg.robot), "tyre": asdict(cfg.tyre)}
    if error_estimate:
        half, _, _ = _regulation_result(law, replace(cfg, substep_factor=2 * cfg.substep_factor),
                                        x0, swap, substeps=2 * loop.substeps)
        mh = R.metrics(half, law, ideal_setup, start)
        m["integration_error_estimate"] = _halving(res, half, m, mh, (
            "final_position_error_m", "final_heading_error_rad"))
    else:
        m["integration_error_estimate"] = None
    return R.RegulationRun(law, res, m, ideal_setup, start)


def _regulation_result(law: str, cfg: RobotRegulation, x0: np.ndarray,
                       swap: Mapping[str, Block] | None, substeps: int | None = None
                       ) -> tuple[Any, WorldLoop, dict[str, Any]]:
    from slipwmr.regulation import BOUNDS

    loop, info = regulation_loop(law, cfg, x0, swap)
    if substeps is not None and substeps != loop.substeps:
        loop = assemble(**loop.blocks, ts=loop.ts, substeps=substeps, name=loop.name,
                        continuous=loop.continuous)
    n_ticks = round(cfg.t_final / loop.ts)
    noise = loop_noise(loop, int(cfg.world.sensors.seed), n_ticks)
    res = run(loop, x0, cfg.t_final, cfg.record_every, noise, bounds=BOUNDS,
              meta={"world": "robot"})
    return res, loop, info


def _world_fields(w: World, default_rate: float, loop: WorldLoop, info: Mapping[str, Any]
                  ) -> dict[str, Any]:
    cont = w.control.mode == "continuous"  # the law inside the RK4 stages: no rate, no delay
    return {"world": "robot", "control_rate_hz": None if cont else w.control_rate(default_rate),
            "control_delay_samples": 0 if cont else w.control.delay_samples,
            "control_mode": w.control.mode,
            "tick_hz": 1.0 / loop.ts, "rk4_substeps_per_tick": loop.substeps,
            "settings": w.as_dict(), "sources": loop.sources,
            "controller_model_used": dict(info["controller_model"]),
            "stiff_rate_1_s": info.get("stiff_rate_1_s")}


def _halving(res: Any, half: Any, m: Mapping[str, Any], mh: Mapping[str, Any],
             keys: Sequence[str]) -> dict[str, Any]:
    """Step halving: same run at h and h/2; differences of the final states and metrics."""
    n = min(len(res), len(half))
    dx = np.abs(res.x[n - 1] - half.x[n - 1])
    return {"method": "same run at RK4 step h and h/2 (same sampling, same noise)",
            "h_s": res.meta["dt_control"] / res.meta["substeps"],
            "final_state_abs_diff": {k: float(v) for k, v in
                                     zip(res.names["x"], dx, strict=True)},
            "final_position_diff_m": float(math.hypot(*(res.x[n - 1, :2] - half.x[n - 1, :2]))),
            "final_heading_diff_rad": float(abs(res.x[n - 1, 2] - half.x[n - 1, 2])),
            "metrics_diff": {k: (None if m.get(k) is None or mh.get(k) is None
                                 else float(abs(m[k] - mh[k]))) for k in keys}}


# --- turning -----------------------------------------------------------------------------


@dataclass(frozen=True)
class RobotTurning:
    """A turning run in the robot world.

    Attributes:
        robot: the plant's geometry and inertia; world: the four settings sections.
        sim: ``slipwmr.turning.TurningSim`` (``t_final``, ``record_every``; the tick
            is the servo rate, the RK4 sub-steps ``sim.substeps`` per tick).
        gains: ``slipwmr.turning.TurningGains`` (default the rule at the controller's mu).
        euler_substeps: 0 (default): the discrete-time observer ``robot_observer``;
            ``n > 0``: the continuous observer by ``n`` forward-Euler steps per sample.
        observer_filter_s: the observer filter's ``T_f`` in the robot world (replaces the
            ideal world's 5 ms unless ``gains`` is given): the sampled observer
            differentiates the measured ``zeta`` once per sample, and 50 ms averages its
            noise (measured: 5 ms leaves 39 N rms of observer error at 1e-4 m/s of speed
            noise, 50 ms 1.3 N).
        alpha_min_N: a floor on the ESC switching period ``alpha`` of the gain rule
            (``0.1 mu m g``; replaced unless ``gains`` is given): the sampled observer's
            F3 error does not shrink with mu, and below the floor the law stops climbing.
            Measured (1 kHz, ``T_f`` 50 ms, B = 10): at the rule's alpha the turn stayed at
            12-42 x the tyre limit for mu = 0.1 (1-3 m/s) and mu = 0.2 (2-3 m/s), |F3|
            3-6 % of the peak; with 5 N (the rule's value at mu = 0.3, where the robot
            world was validated) 1.015-1.044 x and |F3| >= 0.985 x the peak on the same
            six runs. At mu >= 0.3 the rule is above the floor and nothing changes.
    """

    robot: RobotParams = field(default_factory=RobotParams)
    world: World = field(default_factory=World)
    sim: Any = None
    gains: Any = None
    euler_substeps: int = 0
    observer_filter_s: float = 0.05
    alpha_min_N: float = 5.0

    def turning_gains(self, tyre: Any, robot: RobotParams) -> Any:
        """The ESC law's gains in this world: the rule at the controller's tyre, with
        :attr:`observer_filter_s` and the :attr:`alpha_min_N` floor (``gains`` if given)."""
        from slipwmr import turning as T

        if self.gains is not None:
            return self.gains
        rule = T.TurningGains.rule(tyre, robot)
        return replace(rule, T_f=self.observer_filter_s, alpha=max(rule.alpha, self.alpha_min_N))


def simulate_turn(mu: float = 0.3, speed: float = 2.0, *, world: str = "robot",
                  controller: str = "esc", robot_cfg: RobotTurning | None = None,
                  error_estimate: bool = False, swap: Mapping[str, Block] | None = None,
                  **ideal_kwargs: Any) -> Any:
    """Sec. 4.2 turning in the ideal or the robot world.

    ``controller``: ``esc``, ``eq66_printed`` or the slip-ignorant ``pure_rolling``
    reference (wheel-speed servo to Eq. 9's pure-rolling speeds for ``radius_factor`` x the
    controller model's tyre limit, :class:`slipwmr.turning.ReferenceGains`). Robot world:
    ``tyre=`` (its ``mu`` replaced by ``mu``) and ``references=`` are its only keyword
    options besides the named ones; the ideal world takes those of
    :func:`slipwmr.turning.simulate_turn`.

    Returns:
        ``slipwmr.turning.TurnRun``; robot-world metrics add the world fields.
    """
    from slipwmr import turning as T

    _check_world(world)
    if world == "ideal":
        run_ = T.simulate_turn(mu, speed, controller=controller, **ideal_kwargs)
        run_.metrics.update({"world": "ideal", "control_rate_hz": 1.0 / (
            ideal_kwargs.get("sim") or T.TurningSim()).dt})
        return run_
    if controller not in ("esc", "eq66_printed", "pure_rolling"):
        raise InvalidParameterError(f"controller = {controller!r}: the robot world runs "
                                    "'esc', 'eq66_printed' and 'pure_rolling'")
    if not (math.isfinite(speed) and speed > 0):
        raise InvalidParameterError(f"speed = {speed!r}: must be > 0")
    cfg = robot_cfg or RobotTurning()
    sim = cfg.sim or T.TurningSim()
    tyre = replace(ideal_kwargs.pop("tyre", None) or T.TyreParams(), mu=mu)
    robot = cfg.robot
    w = cfg.world
    cm = w.controller_model.given()
    ctl_tyre = replace(tyre, mu=cm.get("mu", mu), eps_v=cm.get("eps_v", tyre.eps_v))
    ctl_robot = replace(robot, **{k: cm[k] for k in ("m", "I", "I_w", "b", "d", "r") if k in cm})
    gains = cfg.turning_gains(ctl_tyre, ctl_robot)
    peaks = T.tyre_peaks(tyre, robot)
    extra: dict[str, Any] = {}
    if controller == "pure_rolling":  # the model's tyre limit, as in the ideal world
        refs = ideal_kwargs.pop("references", None) or T.ReferenceGains()
        m_peaks = T.tyre_peaks(ctl_tyre, ctl_robot)
        extra["radius_cmd_m"] = refs.radius_factor * ctl_robot.m * speed**2 / m_peaks.f3_peak_N
        extra["gains_pr"] = [speed, extra["radius_cmd_m"], refs.k_w]
    if ideal_kwargs:
        raise InvalidParameterError(f"{sorted(ideal_kwargs)}: options of the ideal world "
                                    "(robot world: robot_cfg, tyre, references)")
    res, loop, info = _turn_result(controller, cfg, tyre, ctl_tyre, ctl_robot, gains, speed,
                                   int(sim.substeps), swap, extra.get("gains_pr"))
    wall = res.meta["wall_time_s"]
    tsim = replace(sim, dt=loop.ts, substeps=loop.substeps)
    m = T.turning_metrics(res, tyre, robot, peaks, speed, wall, tsim)
    m["controller"] = controller
    if "radius_cmd_m" in extra:
        m["radius_cmd_m"] = extra["radius_cmd_m"]
    m["bars_robot"] = turning_bars(m)
    m.update(_world_fields(w, TURNING_RATE_HZ, loop, info))
    if error_estimate:
        half, _, _ = _turn_result(controller, cfg, tyre, ctl_tyre, ctl_robot, gains, speed,
                                  2 * loop.substeps, swap, extra.get("gains_pr"))
        mh = T.turning_metrics(half, tyre, robot, peaks, speed, wall, tsim)
        est = _halving(res, half, m, mh, ("steady_radius_m", "f3_steady_over_peak"))
        est["radius_rel_diff"] = abs(m["steady_radius_m"] - mh["steady_radius_m"]) / m[
            "steady_radius_m"]
        m["integration_error_estimate"] = est
    else:
        m["integration_error_estimate"] = None
    return T.TurnRun(res, m, controller, tyre, gains, peaks, {"world": "robot"})


def turning_bars(m: Mapping[str, Any]) -> dict[str, bool]:
    """Issue 13's turning bars: radius <= 1.05 x the tyre limit, |F3| >= 0.95 x peak.

    Plus the speed held (rms error < 1 % of it, the ideal world's bar): a robot that slows
    down turns inside the limit at its set speed and would meet the radius bar for free.
    """
    def ok(key: str, test: Any) -> bool:  # a run without the metric (diverged) fails it
        v = m.get(key)
        return v is not None and bool(test(v))

    return {"radius": ok("radius_over_limit", lambda v: v <= 1.05),
            "f3": ok("f3_steady_over_peak", lambda v: v >= 0.95),
            "speed": ok("speed_rms_error_m_s", lambda v: v < 0.01 * m["speed_m_s"])}


def _turn_result(controller: str, cfg: RobotTurning, tyre: Any, ctl_tyre: Any,
                 ctl_robot: RobotParams, gains: Any, speed: float, substeps: int,
                 swap: Mapping[str, Block] | None, gains_pr: Any = None
                 ) -> tuple[Any, WorldLoop, dict[str, Any]]:
    from slipwmr import turning as T

    w = cfg.world
    if w.sensors.lateral_source == "model":
        # the slow manifold is the LINEAR design model's; turning runs at the tyre's peak,
        # where it does not hold: the turning law reads the truth + lateral_noise instead
        w = replace(w, sensors=replace(w.sensors, lateral_source="truth"))
    robot = cfg.robot
    sim = cfg.sim or T.TurningSim()
    n_c, n_m = w.check(robot, TURNING_RATE_HZ)
    if w.control.mode == "continuous":
        raise InvalidParameterError("control.mode = 'continuous' does not apply to turning: "
                                    "its law is sampled in every world")
    p_full = tyre.p_full(robot)
    p_model = ctl_tyre.p_full(ctl_robot)
    w0 = speed / robot.r
    x0 = np.array([0.0, 0.0, 0.0, 0.0, speed, speed, w0, w0, 0.0, 0.0])
    # the torque that holds the wheels' spin against rolling resistance is ~0 at the start
    blocks = {
        "plant": sc.full_plant(p_full, with_forces=False),
        "sensors": sc.robot_sensors(w, p_full, n_m, x0),
        "estimator": sc.pass_through_estimator(),
        "controller": sc.turning_controller(controller, p_model, np.asarray(
            gains.vector(speed)), n_c, w.control.delay_samples, n_c * w.actuators.ts,
            np.zeros(3), cfg.euler_substeps,
            None if gains_pr is None else np.asarray(gains_pr, float)),
        "actuators": sc.torque_drive(w),
    }
    blocks.update(swap or {})
    loop = assemble(**blocks, ts=w.actuators.ts, substeps=substeps, continuous=False,
                    name=f"world_turn_{controller}")
    n_ticks = round(sim.t_final / loop.ts)
    noise = loop_noise(loop, int(w.sensors.seed), n_ticks)
    t0 = time.perf_counter()
    res = run(loop, x0, sim.t_final, int(sim.record_every), noise, meta={"world": "robot"})
    res.meta["wall_time_s"] = time.perf_counter() - t0  # type: ignore[index]
    return res, loop, {"controller_model": p_model, "n_control_ticks": n_c,
                       "n_mocap_ticks": n_m}


def grid_starts_robot(n: int = 100, half_width: float = 2.0, seed: int = 13) -> list[Any]:
    """The robot world's start grid: ``n`` seeded starts, ``x, y ~ U(-w, w)``, every heading.

    Positions uniform in the box, headings uniform in ``(-pi, pi]`` (none within 1e-3 of 0,
    where the sigma-process is undefined), from ``numpy.random.default_rng(seed)``.
    """
    from slipwmr.regulation import Start

    rng = np.random.default_rng(seed)
    out: list[Any] = []
    while len(out) < n:
        x, y = rng.uniform(-half_width, half_width, 2)
        h = rng.uniform(-math.pi, math.pi)
        if abs(h) > 1e-3:
            out.append(Start(float(x), float(y), float(h)))
    return out
