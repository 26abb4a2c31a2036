"""The robot world's parameter sets: ``[control] [actuators] [sensors] [controller_model]``.

Defaults are plausible for the Sec. 4.1 robot (17 kg, wheel radius 0.095 m, wheel inertia
0.0023 kg m^2) driven by two geared DC motors with a wheel-speed servo on the motor
driver, quadrature encoders, a MEMS IMU and a motion-capture system. Every rule raises
:class:`~slipwmr.errors.InvalidParameterError` naming the key and the rule; the servo
gains are checked against the derived Jury rule (``robot_servo_margins``) for the bare
wheel and for the wheel carrying its share of the robot.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any, TypeVar

from slipwmr.errors import InvalidParameterError
from slipwmr.params import RobotParams, check_finite, require

T = TypeVar("T")
MODES: tuple[str, ...] = ("sampled", "continuous")
WORLDS: tuple[str, ...] = ("ideal", "robot")
DRIVES: tuple[str, ...] = ("torque", "servo")
LATERAL: tuple[str, ...] = ("model", "zero", "truth")


def _ratio(fast: float, slow: float, what: str) -> int:
    """``fast / slow`` as an integer (the multi-rate loop ticks at the fastest rate)."""
    n = fast / slow
    require(abs(n - round(n)) < 1e-9 * n and round(n) >= 1, what, slow,
            f"must divide the servo tick rate {fast} Hz by an integer")
    return int(round(n))


@dataclass(frozen=True)
class Control:
    """``[control]``: how the law is realised.

    Attributes:
        rate_hz: law sampling rate [Hz]; ``0`` means the scenario's default (100 Hz
            regulation, 1 kHz turning). Must divide ``actuators.servo_rate_hz``.
        delay_samples: computation delay, 0 or 1 sample (the command computed at
            ``t_k`` is applied from ``t_{k+1}``).
        mode: ``"sampled"`` (ZOH at ``rate_hz``, the robot default) or ``"continuous"``
            (regulation, torque drive: the law's forces as torques evaluated inside every
            RK4 stage on the TRUE state: no sampling, no sensors, no delay; for comparison
            only, never the default).
        terminal: regulation only: latch into the terminal phase (``robot_terminal``:
            the robot parks on its own line, critically damped at ``terminal_rate``) once
            ``|phi| < terminal_heading`` and the distance is below ``terminal_distance``
            (both measured). ``0`` disables it.
        terminal_heading: [rad]; terminal_distance: [m]; terminal_rate: [1/s].
        premanoeuvre_heading: regulation only: a start with ``|phi0|`` below it first turns
            in place to ``+-pi/2`` (``robot_premanoeuvre``); 0 disables it [rad].
        premanoeuvre_rate: its turning rate (double pole) [1/s].
    """

    rate_hz: float = 0.0
    delay_samples: int = 1
    mode: str = "sampled"
    terminal: int = 1
    terminal_heading: float = 0.01
    terminal_distance: float = 0.05
    terminal_rate: float = 0.5
    premanoeuvre_heading: float = 0.5
    premanoeuvre_rate: float = 1.0

    def __post_init__(self) -> None:
        check_finite(self)
        require(self.rate_hz >= 0, "control.rate_hz", self.rate_hz,
                 "must be > 0 (0 selects the scenario default)")
        require(self.delay_samples in (0, 1), "control.delay_samples", self.delay_samples,
                 "must be 0 or 1")
        require(self.mode in MODES, "control.mode", self.mode, f"must be one of {list(MODES)}")
        require(self.terminal in (0, 1), "control.terminal", self.terminal, "must be 0 or 1")
        require(self.premanoeuvre_heading >= 0, "control.premanoeuvre_heading",
                self.premanoeuvre_heading, "must be >= 0 (0: no pre-manoeuvre)")
        for k in ("terminal_heading", "terminal_distance", "terminal_rate", "premanoeuvre_rate"):
            require(getattr(self, k) > 0, f"control.{k}", getattr(self, k), "must be > 0")


@dataclass(frozen=True)
class Actuators:
    """``[actuators]``: wheel-speed PI servo and motor limits (both wheels alike).

    Attributes:
        servo_rate_hz: servo tick rate [Hz] (also the sensors' base tick).
        kp: proportional gain [N m s/rad].
        ki: integral gain [N m/rad].
        tau_max: motor torque limit [N m] (> 0).
        w_max: wheel-speed limit [rad/s] (> 0; about 5.7 m/s at the wheel).
        motor_lag_s: first-order motor lag time constant [s] (0: none).
        drive: how the regulation law's command reaches the wheels: ``"torque"`` (its
            force commands as motor torques, ``robot_force_torque``: the cascade the robot
            world needs) or ``"servo"`` (its wheel-speed commands through the PI servo:
            measured to fail, see the README).
        torque_noise: motor torque disturbance, std per servo tick [N m] (>= 0): white from
            tick to tick, held over a tick, independent per wheel, added to the torque the
            motor delivers after saturation and lag (current-loop ripple, cogging, gear
            friction that the driver's torque does not report). The plant receives it; the
            driver reports (``tau_a``, what an estimator is fed) the torque without it. Its
            draws are the seed's second stream (``default_rng([seed, 1])``), so the sensor
            noise of a seed does not depend on it. Default 0.01 N m (0.125 % of
            ``tau_max``); 0 gives the noise-free motor of the first robot-world releases.
    """

    servo_rate_hz: float = 1000.0
    kp: float = 2.0
    ki: float = 40.0
    tau_max: float = 8.0
    w_max: float = 60.0
    motor_lag_s: float = 0.002
    drive: str = "torque"
    torque_noise: float = 0.01

    def __post_init__(self) -> None:
        check_finite(self)
        require(self.drive in DRIVES, "actuators.drive", self.drive,
                f"must be one of {list(DRIVES)}")
        require(self.servo_rate_hz > 0, "actuators.servo_rate_hz", self.servo_rate_hz,
                 "must be > 0")
        require(self.kp > 0, "actuators.kp", self.kp, "must be > 0")
        require(self.ki > 0, "actuators.ki", self.ki, "must be > 0")
        require(self.tau_max > 0, "actuators.tau_max", self.tau_max, "must be > 0")
        require(self.w_max > 0, "actuators.w_max", self.w_max, "must be > 0")
        require(self.motor_lag_s >= 0, "actuators.motor_lag_s", self.motor_lag_s,
                 "must be >= 0")
        require(self.torque_noise >= 0, "actuators.torque_noise", self.torque_noise,
                 "must be >= 0 (a std)")

    @property
    def ts(self) -> float:
        """Servo tick period [s]."""
        return 1.0 / self.servo_rate_hz

    def check_stable(self, robot: RobotParams) -> None:
        """The derived Jury rule (``robot_servo_margins``) for the bare and the loaded wheel.

        Raises:
            InvalidParameterError: a margin is <= 0 for ``J = I_w`` (wheel in the air) or
                ``J = I_w + m r^2 / 2`` (wheel carrying half the robot, pure rolling).
        """
        import numpy as np

        from slipwmr import generated as gen

        f = gen.load("robot_servo_margins")
        for what, J in (("bare wheel", robot.I_w),
                        ("loaded wheel", robot.I_w + robot.m * robot.r**2 / 2)):
            marg = np.asarray(f([self.kp, self.ki, self.ts, J])).ravel()
            if not np.all(marg > 0):
                raise InvalidParameterError(
                    f"actuators.kp = {self.kp}, ki = {self.ki} at {self.servo_rate_hz} Hz: the "
                    f"sampled wheel-speed servo is unstable for the {what} (J = {J:.4g} kg m^2; "
                    f"Jury margins {np.array2string(marg, precision=3)} must all be > 0; rule "
                    "derived in derive.robot.servo_stability_margins). Lower kp or ki, or raise "
                    "the servo rate")


@dataclass(frozen=True)
class Sensors:
    """``[sensors]``: encoders, IMU, motion capture, and the truth the law still needs.

    Attributes:
        encoder_cpr: encoder counts per wheel revolution: 2^20 (a 17-bit absolute encoder
            on the motor shaft behind an 8:1 gear). Measured: 4096 (a 1024-line quadrature
            encoder on the wheel) makes the turning observer fail (its speed steps of
            1.5 rad/s per 1 ms tick); regulation with the torque drive does not use it.
        gyro_bias: gyro bias [rad/s].
        gyro_noise: gyro white noise, std per servo tick [rad/s].
        acc_bias: accelerometer bias, both axes [m/s^2].
        acc_noise: accelerometer white noise, std per tick [m/s^2].
        imu_x, imu_y: IMU position from P_o in the body frame [m].
        mocap_rate_hz: motion-capture rate [Hz] (must divide the servo rate).
        mocap_pos_noise: position noise std [m].
        mocap_heading_noise: heading noise std [rad].
        velocity_noise: noise std per tick [m/s] added to the TRUE ``v1, v2`` that the
            sigma-process and turning laws need and no sensor measures (until an
            estimator exists): 1e-4 m/s. Measured: regulation still meets its bar at 1e-3
            from the Sec. 4.1 start; turning does not (F3 at 0.84 of the peak).
        lateral_source: where the law's lateral slip speed ``eta_dot`` comes from:
            ``"model"`` (default: the slow manifold of the controller's lateral dynamics,
            ``robot_lateral_qs``; regulation with the torque drive), ``"zero"`` (the
            controller assumes no lateral slip) or ``"truth"`` (TRUE value +
            ``lateral_noise``; what the turning law uses unless ``"zero"``).
            Measured: the sigma-process fails from the Sec. 4.1 start with ``"truth"`` and
            3e-4 m/s of noise (its model turns ``eta_dot`` into a lateral force with slope
            ``2 beta / eps_v``, 1.3e4 N/(m/s) here).
        lateral_noise: noise std per tick for ``lateral_source = "truth"`` [m/s].
        seed: seed of ``numpy.random.default_rng`` for every noise sample of a run.
    """

    encoder_cpr: float = 1048576.0
    gyro_bias: float = 1e-3
    gyro_noise: float = 3e-3
    acc_bias: float = 0.02
    acc_noise: float = 0.02
    imu_x: float = 0.0
    imu_y: float = 0.0
    mocap_rate_hz: float = 100.0
    mocap_pos_noise: float = 5e-4
    mocap_heading_noise: float = 1e-3
    velocity_noise: float = 1e-4
    lateral_source: str = "model"
    lateral_noise: float = 1e-4
    seed: int = 0

    def __post_init__(self) -> None:
        check_finite(self)
        require(self.encoder_cpr >= 1 and float(self.encoder_cpr).is_integer(),
                 "sensors.encoder_cpr", self.encoder_cpr, "must be a positive integer")
        require(self.mocap_rate_hz > 0, "sensors.mocap_rate_hz", self.mocap_rate_hz,
                 "must be > 0")
        for k in ("gyro_noise", "acc_noise", "mocap_pos_noise", "mocap_heading_noise",
                  "velocity_noise", "lateral_noise"):
            v = getattr(self, k)
            require(v >= 0, f"sensors.{k}", v, "must be >= 0 (a standard deviation)")
        require(self.lateral_source in LATERAL, "sensors.lateral_source",
                self.lateral_source, f"must be one of {list(LATERAL)}")
        require(float(self.seed).is_integer() and self.seed >= 0, "sensors.seed", self.seed,
                 "must be a non-negative integer")


@dataclass(frozen=True)
class ControllerModel:
    """``[controller_model]``: the model the law is designed with (NOT the plant).

    ``nan`` (the default) means "the plant's value": ``m, I, I_w, b, d, r`` from the
    plant's robot, ``alpha, beta`` from the plant tyre's slopes at zero slip
    (``robot_traction``), ``eps_v`` and ``mu`` from the plant tyre.
    """

    m: float = math.nan
    I: float = math.nan
    I_w: float = math.nan
    b: float = math.nan
    d: float = math.nan
    r: float = math.nan
    alpha: float = math.nan
    beta: float = math.nan
    eps_v: float = math.nan
    mu: float = math.nan

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if math.isnan(v):
                continue
            require(math.isfinite(v), f"controller_model.{f.name}", v, "must be finite")
            if f.name == "beta":
                require(v < 0, "controller_model.beta", v, "must be < 0 (opposes lateral slip)")
            else:
                require(v > 0, f"controller_model.{f.name}", v, "must be > 0")

    def given(self) -> dict[str, float]:
        """The values set explicitly (not ``nan``)."""
        return {k: v for k, v in asdict(self).items() if not math.isnan(v)}


@dataclass(frozen=True)
class World:
    """All robot-world settings of one run."""

    control: Control = field(default_factory=Control)
    actuators: Actuators = field(default_factory=Actuators)
    sensors: Sensors = field(default_factory=Sensors)
    controller_model: ControllerModel = field(default_factory=ControllerModel)

    def control_rate(self, default_hz: float) -> float:
        """The law's rate [Hz]: ``control.rate_hz`` or the scenario default."""
        return self.control.rate_hz or default_hz

    def check(self, robot: RobotParams, default_rate_hz: float) -> tuple[int, int]:
        """Cross-section rules; returns ticks per control sample and per mocap sample.

        Raises:
            InvalidParameterError: a rate that does not divide the servo rate, or an
                unstable servo (:meth:`Actuators.check_stable`).
        """
        self.actuators.check_stable(robot)
        fast = self.actuators.servo_rate_hz
        n_c = _ratio(fast, self.control_rate(default_rate_hz), "control.rate_hz")
        n_m = _ratio(fast, self.sensors.mocap_rate_hz, "sensors.mocap_rate_hz")
        return n_c, n_m

    def as_dict(self) -> dict[str, Any]:
        """The four sections by name (for ``metrics.json``)."""
        cm = {k: (None if isinstance(v, float) and math.isnan(v) else v)
              for k, v in asdict(self.controller_model).items()}
        return {"control": asdict(self.control), "actuators": asdict(self.actuators),
                "sensors": asdict(self.sensors), "controller_model": cm}


def _override(base: T, section: Mapping[str, Any] | None, name: str) -> T:
    if not section:
        return base
    known = {f.name: f for f in fields(base)}  # type: ignore[arg-type]
    unknown = sorted(set(section) - set(known))
    if unknown:
        raise InvalidParameterError(f"[{name}] has unknown key(s) {unknown}; known: "
                                    f"{sorted(known)}")
    vals: dict[str, Any] = {}
    for k, v in section.items():
        if k in ("mode", "drive", "lateral_source"):
            if not isinstance(v, str):
                raise InvalidParameterError(f"[{name}] mode = {v!r}: must be a string")
            vals[k] = v
            continue
        if not isinstance(v, (int, float)) or isinstance(v, bool):
            raise InvalidParameterError(f"[{name}] {k} = {v!r}: must be a number")
        if k in ("delay_samples", "seed", "terminal"):
            if not float(v).is_integer():
                raise InvalidParameterError(f"[{name}] {k} = {v!r}: must be an integer")
            vals[k] = int(v)
        else:
            vals[k] = float(v)
    return replace(base, **vals)  # type: ignore[type-var]


WORLD_SECTIONS: tuple[str, ...] = ("control", "actuators", "sensors", "controller_model")


def world_from_dict(data: Mapping[str, Mapping[str, Any]] | None) -> World:
    """Build :class:`World` from parsed TOML (other sections are ignored here).

    Raises:
        InvalidParameterError: an unknown key or a value breaking a rule.
    """
    data = data or {}
    return World(control=_override(Control(), data.get("control"), "control"),
                 actuators=_override(Actuators(), data.get("actuators"), "actuators"),
                 sensors=_override(Sensors(), data.get("sensors"), "sensors"),
                 controller_model=_override(ControllerModel(), data.get("controller_model"),
                                            "controller_model"))
