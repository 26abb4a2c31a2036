"""Validated, frozen parameter sets (Sec. 4.1 defaults) and their TOML form.

Every parameter dataclass lives here (robot, traction, regulation and baseline gains,
start, sampling; tyre, turning and reference gains), re-exported by the modules that use
them. Each validates itself on construction and raises
:class:`slipwmr.errors.InvalidParameterError` naming the parameter and the rule (values
shown by :func:`fmt`). Derived dependencies are computed by name:
:func:`full_plant_params` builds the full plant's ``p`` with the friction of
:func:`friction`. :func:`load_config` reads a whole parameter file and validates every
section against every rule, whichever command reads it.
Parameter *vectors* for the emitted functions are built by name from the
manifest's input labels (:func:`vector`), so the order lives in one place
(``derive/symbols.py``, recorded in ``generated/manifest.json``).

A TOML file may override any field; sections are ``[robot]``, ``[traction]``,
``[regulation]`` and any section a closed loop adds (e.g. ``[turning]``)::

    [robot]
    m = 17.0
    [regulation]
    k1 = 0.044
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, ClassVar, TypeVar

import numpy as np
from numpy.typing import NDArray

from slipwmr.errors import InvalidParameterError

T = TypeVar("T")

#: the largest magnitude any parameter may have: beyond it derived quantities (products of
#: a few parameters, squares of speeds) leave the float range or stop meaning a robot
MAX_MAGNITUDE = 1e9


def fmt(value: object) -> str:
    """A value as messages show it: numbers with 6 significant digits, never 300 digits.

    ``fmt(10**300) == "1e+300"``; ``fmt(0.1) == "0.1"``; other values by ``repr`` (cut to
    60 characters).
    """
    if isinstance(value, bool):
        return repr(value)
    if isinstance(value, (int, float, np.integer, np.floating)):
        try:
            return f"{float(value):.6g}"
        except OverflowError:
            digits = str(abs(int(value)))
            sign = "-" if int(value) < 0 else ""
            mantissa = f"{digits[0]}.{digits[1:6]}".rstrip("0").rstrip(".")
            return f"{sign}{mantissa}e+{len(digits) - 1}"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def check_finite(obj: object) -> None:
    """Raise :class:`InvalidParameterError` unless every numeric field of ``obj`` is finite
    and at most :data:`MAX_MAGNITUDE` in magnitude."""
    for f in fields(obj):  # type: ignore[arg-type]
        val = getattr(obj, f.name)
        if isinstance(val, bool) or not isinstance(val, (int, float)):
            continue
        name = f"{_SECTION.get(type(obj).__name__, type(obj).__name__)}.{f.name}"
        if not math.isfinite(val):
            raise InvalidParameterError(f"{name} = {fmt(val)}: must be finite")
        if abs(val) > MAX_MAGNITUDE:
            raise InvalidParameterError(
                f"{name} = {fmt(val)}: must be at most {fmt(MAX_MAGNITUDE)} in magnitude "
                "(larger values overflow the quantities derived from it)")


def fmt_num(value: float | None, spec: str = ".4g") -> str:
    """``format(value, spec)``, or ``"n/a"`` for a metric that is undefined (``None``)."""
    return "n/a" if value is None else format(value, spec)


def require(cond: bool, name: str, value: object, rule: str) -> None:
    """Raise :class:`InvalidParameterError` naming ``name``, ``value``, ``rule`` unless ``cond``."""
    if not cond:
        raise InvalidParameterError(f"{name} = {fmt(value)}: {rule}")


#: the most work one command-line run may ask for (issue 11.4): control samples and RK4
#: steps. The Sec. 4.1 run is 2e5 samples; a 2,000 s regulation run 2e6.
MAX_SAMPLES = 5e6
MAX_RK4_STEPS = 1e8


def check_work(t_final: float, dt: float, substeps: float, what: str) -> None:
    """Refuse a run whose sample or RK4-step count exceeds :data:`MAX_SAMPLES` /
    :data:`MAX_RK4_STEPS`, naming the numbers (before anything is compiled or run).

    Raises:
        InvalidParameterError: the run is too long or too finely stepped.
    """
    samples = t_final / dt
    steps = samples * substeps
    if not (samples <= MAX_SAMPLES and steps <= MAX_RK4_STEPS):
        raise InvalidParameterError(
            f"{what}: t_final / dt = {fmt(samples)} samples x {fmt(substeps)} RK4 sub-steps "
            f"= {fmt(steps)} steps; a run may take at most {fmt(MAX_SAMPLES)} samples and "
            f"{fmt(MAX_RK4_STEPS)} steps (shorten t_final, or raise dt or eps_v)")


def require_range(obj: object, ranges: Mapping[str, tuple[float, float]], section: str,
                  why: str) -> None:
    """Raise :class:`InvalidParameterError` unless ``lo <= obj.<name> <= hi`` for each entry."""
    for name, (lo, hi) in ranges.items():
        val = getattr(obj, name)
        require(lo <= val <= hi, f"{section}.{name}", val,
                f"must lie in [{fmt(lo)}, {fmt(hi)}] ({why})")


@dataclass(frozen=True)
class RobotParams:
    """Robot geometry and inertia (Fig. 1; values of Sec. 4.1).

    Attributes:
        m: mass [kg].
        I: yaw inertia about P_c, the paper's I_rz [kg m^2].
        I_w: wheel spin inertia, the paper's I_wy [kg m^2].
        b: half track, wheel centre to P_o [m].
        d: distance of P_c ahead of P_o [m].
        r: wheel radius [m].
        g: gravity [m/s^2] (normal load of the tyre model).
    """

    m: float = 17.0
    I: float = 0.537
    I_w: float = 0.0023
    b: float = 0.24
    d: float = 0.05
    r: float = 0.095
    g: float = 9.81

    #: physical ranges: a wheeled robot from a toy to a car; outside them the stiff slip
    #: rates (and the RK4 steps they need) or the forces leave any sensible range
    RANGES: ClassVar[dict[str, tuple[float, float]]] = {
        "m": (1e-3, 1e4), "I": (1e-6, 1e4), "I_w": (1e-9, 1e2), "b": (1e-3, 10.0),
        "r": (1e-3, 10.0), "g": (1e-3, 100.0), "d": (0.0, 10.0)}

    def __post_init__(self) -> None:
        check_finite(self)
        for name in ("m", "I", "I_w", "b", "r", "g"):
            require(getattr(self, name) > 0, f"robot.{name}", getattr(self, name),
                     "must be > 0 (a mass, inertia, length or gravity)")
        require(self.d >= 0, "robot.d", self.d,
                 "must be >= 0 (P_c lies ahead of or on the axle; see derive/symbols.py)")
        require_range(self, self.RANGES, "robot", "a wheeled robot's mass, inertia or size")


@dataclass(frozen=True)
class LinearTraction:
    """Linear traction of Eq. 8 (Sec. 4.1: alpha = 20, beta = -12).

    Attributes:
        alpha: longitudinal slope dF_i/dsr_i [N], > 0.
        beta: lateral slope dF_3/dsa per wheel [N], < 0 (traction opposes sliding).
        eps_v: the named speed regularisation |v| -> sqrt(v^2 + eps_v^2) [m/s], > 0.
    """

    alpha: float = 20.0
    beta: float = -12.0
    eps_v: float = 1e-3

    def __post_init__(self) -> None:
        check_finite(self)
        require(self.alpha > 0, "traction.alpha", self.alpha,
                 "must be > 0 (Eq. 8: traction grows with slip ratio)")
        require(self.beta < 0, "traction.beta", self.beta,
                 "must be < 0 (Eq. 8: lateral traction opposes lateral slip)")
        require(1e-9 <= self.eps_v <= 1.0, "traction.eps_v", self.eps_v,
                 "must lie in [1e-09, 1] m/s (it regularises the 0/0 of the slip definitions "
                 "at rest)")


@dataclass(frozen=True)
class RegulationGains:
    """Gains of the Sec. 3.1 law (values of Sec. 4.1).

    Attributes:
        k1: heading decay rate, Eq. 32 [1/s], > 0.
        l1, l2: Eq. 30 gains [1/s], the paper requires 0 < l1 < l2.
        K: w1 decay rate, Eq. 50 [1/s]; the paper requires K > k1.
        L: w2 decay rate, Eq. 51 [1/s], > 0 and != k1 (r1(t), r2(t) divide by L - k1).
    """

    k1: float = 0.044
    l1: float = 1.0
    l2: float = 2.0
    K: float = 0.5
    L: float = 0.5

    def __post_init__(self) -> None:
        check_finite(self)
        require(self.k1 > 0, "regulation.k1", self.k1, "must be > 0 (Eq. 32)")
        require(0 < self.l1 < self.l2, "regulation.l1", self.l1,
                 f"the paper requires 0 < l1 < l2 (l2 = {fmt(self.l2)}) for A1 to be Hurwitz")
        require(self.K > self.k1, "regulation.K", self.K,
                 f"the paper requires K > k1 (k1 = {fmt(self.k1)}) (Sec. 3.1, after Eq. 51)")
        require(self.L > 0, "regulation.L", self.L, "must be > 0 (Eq. 51)")
        require(abs(self.L - self.k1) > 1e-12, "regulation.L", self.L,
                 f"must differ from k1 = {fmt(self.k1)}: r1(t), r2(t) divide by L - k1")


@dataclass(frozen=True)
class BaselineGains:
    """Gains of the pure-rolling parking baseline (ours; Aicardi et al. 1995).

    Attributes:
        kb_gamma: forward gain [1/s], > 0.
        kb_k: heading gain [1/s], > 0.
        kb_h: goal-direction weight [-], > 0.
        kb_stop: stop radius [m], > 0: inside it the wheels are stopped.
    """

    kb_gamma: float = 0.2
    kb_k: float = 0.6
    kb_h: float = 2.0
    kb_stop: float = 1e-3

    def __post_init__(self) -> None:
        check_finite(self)
        for name in ("kb_gamma", "kb_k", "kb_h", "kb_stop"):
            val = getattr(self, name)
            require(val > 0, f"baseline.{name}", val, "must be > 0")


@dataclass(frozen=True)
class Start:
    """Sec. 4.1: the initial pose of ``P_o``, at rest (``v0 = w0 = 0``).

    Attributes:
        x0, y0: position [m].
        phi0: heading [rad]; wrapped into (-pi, pi] (the same physical pose).
    """

    x0: float = -2.0
    y0: float = -1.0
    phi0: float = math.pi / 2

    def __post_init__(self) -> None:
        for name in ("x0", "y0", "phi0"):
            val = getattr(self, name)
            require(isinstance(val, (int, float)) and not isinstance(val, bool)
                    and math.isfinite(val), f"start.{name}", val, "must be a finite number")
        check_finite(self)

    def state(self) -> NDArray[np.float64]:
        """``[x0, y0, phi, eta', v1, v2]`` at rest, heading wrapped into (-pi, pi]."""
        phi = math.atan2(math.sin(self.phi0), math.cos(self.phi0))
        return np.array([self.x0, self.y0, phi, 0.0, 0.0, 0.0])


@dataclass(frozen=True)
class RegulationSim:
    """Integration settings of a regulation run.

    Attributes:
        t_final: horizon [s], a multiple of ``dt * record_every``.
        dt: RK4 step [s] (the law is evaluated in every stage).
        record_every: steps per recorded row.
        substeps: RK4 steps per step (baseline only needs more at tiny ``eps_v``).
    """

    t_final: float = 200.0
    dt: float = 1e-3
    record_every: int = 100
    substeps: int = 1

    def __post_init__(self) -> None:
        check_finite(self)
        require(self.t_final > 0, "sim.t_final", self.t_final, "must be > 0")
        require(self.dt > 0, "sim.dt", self.dt, "must be > 0")
        for k in ("record_every", "substeps"):
            v = getattr(self, k)
            require(isinstance(v, int) and not isinstance(v, bool) and v >= 1, f"sim.{k}", v,
                    "must be an integer >= 1")
        require(self.dt <= self.t_final, "sim.dt", self.dt,
                f"must not exceed the horizon t_final = {fmt(self.t_final)} s")
        n = self.t_final / (self.dt * self.record_every)
        require(abs(n - round(n)) < 1e-9 * max(1.0, n), "sim.t_final", self.t_final,
                f"must be a multiple of dt * record_every = {fmt(self.dt * self.record_every)}")


@dataclass(frozen=True)
class Setup:
    """Everything a regulation run needs (validated on construction)."""

    robot: RobotParams = field(default_factory=RobotParams)
    traction: LinearTraction = field(default_factory=LinearTraction)
    gains: RegulationGains = field(default_factory=RegulationGains)
    baseline: BaselineGains = field(default_factory=BaselineGains)
    sim: RegulationSim = field(default_factory=RegulationSim)


@dataclass(frozen=True)
class TyreParams:
    """Eq. 6 Magic Formula coefficients (see :mod:`slipwmr.turning` for the source).

    Attributes:
        mu: friction coefficient; ``K1 = mu * normal load`` (:func:`full_plant_params`).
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
        require(1e-9 <= self.eps_v <= 1.0, "tyre.eps_v", self.eps_v,
                "must lie in [1e-09, 1] m/s (the speed regularisation of the slips)")

    def p_full(self, robot: RobotParams) -> dict[str, float]:
        """The ``p`` input of ``model_full_rhs`` by label (:func:`full_plant_params`)."""
        return full_plant_params(robot, self)


def friction(robot: RobotParams, tyre: TyreParams) -> dict[str, float]:
    """Eq. 6's peak forces from the ground: ``K1x = mu m g / 2`` per wheel, ``K1y = mu m g``.

    The normal load is ``m g`` on the axle, split evenly between the two wheels; the
    lateral force acts on the axle (both wheels), the longitudinal one per wheel.
    """
    w = tyre.mu * robot.m * robot.g
    return {"K1x": w / 2, "K1y": w}


def full_plant_params(robot: RobotParams, tyre: TyreParams) -> dict[str, float]:
    """The ``p`` input of ``model_full_rhs`` (and every turning function) by label.

    The friction entries are derived (:func:`friction`), so changing ``m`` or ``mu``
    changes the peak forces; the Magic Formula's shape entries come from ``tyre``.
    """
    return {"m": robot.m, "I": robot.I, "I_w": robot.I_w, "b": robot.b, "d": robot.d,
            "r": robot.r, **friction(robot, tyre), "K2x": tyre.C_lon, "K3x": tyre.B_lon,
            "K4x": tyre.E_lon, "K2y": tyre.C_lat, "K3y": tyre.B_lat, "K4y": tyre.E_lat,
            "eps_v": tyre.eps_v}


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
        """The documented rule (:mod:`slipwmr.turning`): forces scale with ``mu m g``."""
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
                 f"{fmt(f3p)} N (Eq. 71: N > max|F3|)")
        require(self.F3_ref > f3p, "turning.F3_ref", self.F3_ref,
                 f"must be an upper bound of F3, i.e. exceed the tyre's peak {fmt(f3p)} N "
                 f"(Eq. 53)")
        require(self.F_lim < f3p / 2, "turning.F_lim", self.F_lim,
                 f"must stay below each wheel's longitudinal peak {fmt(f3p / 2)} N "
                 "(Sec. 3.2.4)")

    def vector(self, v_r: float) -> list[float]:
        """The ``gains`` input in ``G_TURN`` order."""
        return [self.lam, self.alpha, self.gamma, self.F3_ref, v_r, self.k_v, self.N_obs,
                self.T_f, self.F_lim]


@dataclass(frozen=True)
class ReferenceGains:
    """Reference controllers of the turning scenario (issue 6, item 5).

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
        require(self.t_final >= 2 * self.dt * self.record_every, "sim.t_final", self.t_final,
                f"must span at least two recorded rows (2 dt record_every = "
                f"{fmt(2 * self.dt * self.record_every)} s)")


#: the section name of each parameter class (messages and TOML)
_SECTION: dict[str, str] = {
    "RobotParams": "robot", "LinearTraction": "traction", "RegulationGains": "regulation",
    "BaselineGains": "baseline", "Start": "start", "RegulationSim": "sim",
    "TyreParams": "tyre", "TurningGains": "turning", "ReferenceGains": "references",
    "TurningSim": "sim"}


def vector(labels: Sequence[str], *sources: object, extra: Mapping[str, float] | None = None
           ) -> np.ndarray:
    """Build a parameter vector in the order ``labels`` from dataclasses and a mapping.

    Args:
        labels: the input labels of an emitted function's parameter port
            (``slipwmr.describe(name).input("p").labels``).
        sources: dataclass instances whose fields supply values by name.
        extra: further values by name (override the dataclasses).

    Raises:
        InvalidParameterError: a label has no value.
    """
    values: dict[str, float] = {}
    for src in sources:
        values.update({k: float(v) for k, v in asdict(src).items()})  # type: ignore[call-overload]
    values.update({k: float(v) for k, v in (extra or {}).items()})
    missing = [name for name in labels if name not in values]
    if missing:
        raise InvalidParameterError(f"no value for parameter(s) {missing}")
    return np.array([values[name] for name in labels], dtype=float)


def load_toml(path: str | Path) -> dict[str, dict[str, Any]]:
    """Read a parameter file (UTF-8 TOML); every top-level entry must be a table.

    Raises:
        InvalidParameterError: unreadable or not UTF-8, not TOML, or a non-table entry.
    """
    if not Path(path).is_file():
        raise InvalidParameterError(f"cannot read parameter file {path}: "
                                    + ("not a regular file" if Path(path).exists()
                                       else "no such file"))
    try:
        data = tomllib.loads(Path(path).read_bytes().decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise InvalidParameterError(f"parameter file {path} is not UTF-8 text (byte "
                                    f"{exc.start}: {exc.reason})") from exc
    except (OSError, tomllib.TOMLDecodeError, RecursionError) as exc:
        raise InvalidParameterError(f"cannot read parameter file {path}: "
                                    f"{fmt(str(exc))}") from exc
    for key, val in data.items():
        if not isinstance(val, dict):
            raise InvalidParameterError(f"{path}: top-level key {key!r} must be a [table]")
    return data


def _coerce(value: Any, kind: str, where: str) -> float | int:
    """A TOML value as the field's type (``float`` accepts integers), else a clear error."""
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise InvalidParameterError(f"{where} = {fmt(value)}: must be an integer")
        require(abs(value) <= MAX_MAGNITUDE, where, value,
                f"must be at most {fmt(MAX_MAGNITUDE)} in magnitude")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InvalidParameterError(f"{where} = {fmt(value)}: must be a number")
    try:
        return float(value)
    except OverflowError:
        raise InvalidParameterError(f"{where} = {fmt(value)}: out of the float range") from None


def override(base: T, section: Mapping[str, Any] | None, name: str) -> T:
    """Return ``base`` with fields from ``section`` replaced (type-checked, validated again).

    Raises:
        InvalidParameterError: unknown field or a value of the wrong type or range.
    """
    if not section:
        return base
    if not isinstance(section, Mapping):
        raise InvalidParameterError(f"[{name}] must be a table, not {fmt(section)}")
    kinds = {f.name: str(f.type) for f in fields(base)}  # type: ignore[arg-type]
    unknown = sorted(set(section) - set(kinds))
    if unknown:
        raise InvalidParameterError(f"[{name}] has unknown key(s) {unknown}; known: "
                                    f"{sorted(kinds)}")
    vals = {k: _coerce(v, kinds[k], f"{name}.{k}") for k, v in section.items()}
    return replace(base, **vals)  # type: ignore[type-var]


#: every section a parameter file may hold, with the command(s) that use it
SECTIONS: dict[str, str] = {
    "robot": "regulate, turn", "traction": "regulate", "regulation": "regulate",
    "baseline": "regulate", "sim": "regulate, turn", "tyre": "turn", "turning": "turn",
    "references": "turn",
    # the robot world (slipwmr.world.params, issue 13): read by `--world robot`
    "control": "regulate, turn (--world robot)", "actuators": "regulate, turn (--world robot)",
    "sensors": "regulate, turn (--world robot)",
    "controller_model": "regulate, turn (--world robot)",
    # the EKF's tuning (slipwmr.estimation, issue 15): read by `--world robot --estimator ekf`
    "estimator": "regulate, turn (--world robot)"}


@dataclass(frozen=True)
class Config:
    """A whole parameter file, every section built and validated (:func:`load_config`).

    Attributes:
        robot, traction, regulation, baseline, tyre, references: the sections.
        regulation_sim, turning_sim: ``[sim]`` read by each command's rules (both valid).
        turning_overrides: the ``[turning]`` entries (the gains are the rule of the
            tyre in use with these replaced: :meth:`turning_gains`).
    """

    robot: RobotParams = field(default_factory=RobotParams)
    traction: LinearTraction = field(default_factory=LinearTraction)
    regulation: RegulationGains = field(default_factory=RegulationGains)
    baseline: BaselineGains = field(default_factory=BaselineGains)
    regulation_sim: RegulationSim = field(default_factory=RegulationSim)
    tyre: TyreParams = field(default_factory=TyreParams)
    references: ReferenceGains = field(default_factory=ReferenceGains)
    turning_sim: TurningSim = field(default_factory=TurningSim)
    turning_overrides: Mapping[str, float] = field(default_factory=dict)

    def turning_gains(self, tyre: TyreParams | None = None) -> TurningGains | None:
        """``[turning]`` on top of :meth:`TurningGains.rule` (``None`` without the section).

        Raises:
            InvalidParameterError: a gain breaks a rule, also against ``tyre``'s peak.
        """
        if not self.turning_overrides:
            return None
        tyre = tyre or self.tyre
        gains = override(TurningGains.rule(tyre, self.robot), self.turning_overrides,
                         "turning")
        gains.check_against(tyre, self.robot)
        return gains

    def setup(self) -> Setup:
        """The regulation part."""
        return Setup(robot=self.robot, traction=self.traction, gains=self.regulation,
                     baseline=self.baseline, sim=self.regulation_sim)


def load_config(path: str | Path | None) -> Config:
    """Read a parameter file and validate every section against every rule.

    Whichever command reads the file, each section is checked (``[tyre] mu = -0.5``
    is refused by ``regulate`` too): a file either works for every command or for none.

    Raises:
        InvalidParameterError: unknown section or key, a value of the wrong type, or a
            value breaking a rule (the message names the key and the rule).
    """
    return config_from_dict(load_toml(path) if path is not None else {}, path)


def config_from_dict(data: Mapping[str, Any], path: str | Path | None = None) -> Config:
    """:func:`load_config` on a file already read (``path`` names it in messages).

    Raises:
        InvalidParameterError: as :func:`load_config`.
    """
    unknown = sorted(set(data) - set(SECTIONS))
    if unknown:
        raise InvalidParameterError(f"{path}: unknown section(s) {unknown}; known: "
                                    f"{sorted(SECTIONS)}")
    robot = override(RobotParams(), data.get("robot"), "robot")
    tyre = override(TyreParams(), data.get("tyre"), "tyre")
    sim = data.get("sim") or {}
    cfg = Config(robot=robot,
                 traction=override(LinearTraction(), data.get("traction"), "traction"),
                 regulation=override(RegulationGains(), data.get("regulation"), "regulation"),
                 baseline=override(BaselineGains(), data.get("baseline"), "baseline"),
                 regulation_sim=override(RegulationSim(), sim, "sim"),
                 tyre=tyre,
                 references=override(ReferenceGains(), data.get("references"), "references"),
                 turning_sim=override(TurningSim(), sim, "sim"),
                 turning_overrides=dict(data.get("turning") or {}))
    cfg.turning_gains()
    if any(k in data for k in ("control", "actuators", "sensors", "controller_model")):
        from slipwmr.world.params import world_from_dict

        world_from_dict(data)  # the robot world's sections obey their rules for every command
    if "estimator" in data:
        from slipwmr.estimation import tuning_from_dict

        tuning_from_dict(data["estimator"])  # the EKF's tuning obeys its rules likewise
    return cfg
