"""The sweep spec: a TOML file naming a scenario, a law and the axes to sweep.

Example (issue 14: a 25 x 25 x 3 grid of starts)::

    scenario = "regulate"        # or "turn"
    law = "corrected"            # regulate: corrected | derived | paper | baseline
    t_final = 200.0              # horizon [s]
    # params = "base.toml"       # optional base parameter file (relative to the spec)
    # design = "grid"            # "grid" (product of the axes) or "random" (zipped samples)
    [axes]
    "start.x0" = { linspace = [-3.0, 3.0, 25] }
    "start.y0" = { linspace = [-3.0, 3.0, 25] }
    "start.phi0" = [0.5, 1.5, 2.5]

An axis is any parameter of the scenario by its dotted TOML name (``section.key``):

* ``regulate``: ``start.{x0,y0,phi0}``, ``robot.*``, ``traction.*``, ``regulation.*``
  (gains), ``baseline.*``, ``sim.{dt,record_every,substeps}``;
* ``turn``: ``robot.*``, ``tyre.*``, ``turning.*`` (gains, plus ``turning.speed``, the
  initial and desired speed), ``references.*``, ``sim.{dt,substeps,record_every}``.

``mismatch.<section>.<key>`` axes (sections ``robot``, ``traction``, ``tyre``) are
*relative* errors of the plant's parameter: the plant gets ``nominal * (1 + e)``, the
controller keeps the nominal value. Values: a list, ``{ linspace = [a, b, n] }``, or a
seeded draw ``{ uniform = [a, b], n = N, seed = S }`` / ``{ normal = [mean, sd], n = N,
seed = S }``. Early stopping (regulation): ``[stop] enabled = true, hold_s = 10.0,
segment_s = 10.0`` (defaults): a run that has stayed within the goal tolerance for
``hold_s`` at a segment boundary, or diverged, is not integrated further.

Every value is validated by building the scenario's parameter dataclasses for every run
before anything is written; a bad spec raises :class:`InvalidParameterError` with a
one-line message naming the axis.
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from slipwmr.errors import InvalidParameterError

SCENARIOS: tuple[str, ...] = ("regulate", "turn")
DESIGNS: tuple[str, ...] = ("grid", "random")
MISMATCH_SECTIONS: dict[str, tuple[str, ...]] = {
    "regulate": ("robot", "traction"),
    "turn": ("robot", "tyre"),
}
TOP_KEYS = {"scenario", "law", "controller", "params", "t_final", "design", "axes", "stop",
            "chunk_runs", "require_condition"}
SIM_AXES: dict[str, tuple[str, ...]] = {
    "regulate": ("dt", "record_every", "substeps"),
    "turn": ("dt", "substeps", "record_every"),
}
MAX_RUNS = 50_000_000


def _sections(scenario: str) -> dict[str, type]:
    """Dataclass per TOML section of ``scenario`` (the names validated against)."""
    from slipwmr.params import LinearTraction, RegulationGains, RobotParams

    if scenario == "regulate":
        from slipwmr.regulation import BaselineGains, Start

        return {"start": Start, "robot": RobotParams, "traction": LinearTraction,
                "regulation": RegulationGains, "baseline": BaselineGains}
    from slipwmr.turning import ReferenceGains, TurningGains, TyreParams

    return {"robot": RobotParams, "tyre": TyreParams, "turning": TurningGains,
            "references": ReferenceGains}


@dataclass(frozen=True)
class Axis:
    """One sweep axis.

    Attributes:
        name: the dotted name as written in the spec (also the Dataset's dimension).
        section, key: the parameter it sets.
        values: its values (float64).
        mismatch: a relative error of the plant's parameter (controller keeps nominal).
    """

    name: str
    section: str
    key: str
    values: NDArray[np.float64]
    mismatch: bool = False

    @property
    def dim(self) -> str:
        """Dimension name in the Dataset (dots kept: xarray accepts any string)."""
        return self.name


@dataclass(frozen=True)
class StopRule:
    """Early stopping (regulation).

    Attributes:
        enabled: stop settled and diverged runs early.
        hold_s: a run counts as settled after this long inside the goal tolerance [s].
        segment_s: the horizon is integrated in segments of this length [s]; the rule is
            checked at segment ends.
    """

    enabled: bool = True
    hold_s: float = 10.0
    segment_s: float = 10.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.hold_s) and self.hold_s > 0):
            raise InvalidParameterError(f"stop.hold_s = {self.hold_s!r}: must be > 0")
        if not (math.isfinite(self.segment_s) and self.segment_s > 0):
            raise InvalidParameterError(f"stop.segment_s = {self.segment_s!r}: must be > 0")


@dataclass(frozen=True)
class SweepSpec:
    """A parsed, validated sweep spec.

    Attributes:
        scenario: ``"regulate"`` or ``"turn"``.
        law: the regulation law or turning controller.
        t_final: horizon [s].
        design: ``"grid"`` or ``"random"``.
        axes: the axes in spec order.
        params: base parameter file (absolute) or ``None``.
        stop: early stopping rule.
        chunk_runs: target runs per chunk.
        require_condition: regulation: refuse starts with ``y10 w10 < 0``.
        source: the spec as a plain dict (stored in the Dataset's attributes).
    """

    scenario: str
    law: str
    t_final: float
    design: str
    axes: tuple[Axis, ...]
    params: Path | None = None
    stop: StopRule = field(default_factory=StopRule)
    chunk_runs: int = 64
    require_condition: bool = False
    source: dict[str, Any] = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, ...]:
        """Run array shape: axis lengths (grid) or ``(n,)`` (random)."""
        if self.design == "random":
            return (len(self.axes[0].values),)
        return tuple(len(a.values) for a in self.axes)

    @property
    def dims(self) -> tuple[str, ...]:
        """Dataset dimensions."""
        return ("run",) if self.design == "random" else tuple(a.dim for a in self.axes)

    @property
    def n_runs(self) -> int:
        """Number of runs."""
        return int(np.prod(self.shape))

    def run_values(self, flat: int) -> dict[str, float]:
        """Axis values of run ``flat`` (C order over :attr:`shape`) by axis name."""
        if self.design == "random":
            return {a.name: float(a.values[flat]) for a in self.axes}
        idx = np.unravel_index(flat, self.shape)
        return {a.name: float(a.values[i]) for a, i in zip(self.axes, idx, strict=True)}

    def to_json(self) -> str:
        """The spec as canonical JSON (what the Dataset stores and resume compares)."""
        return json.dumps(self.source, sort_keys=True, default=str)


def _bad(name: str, msg: str) -> InvalidParameterError:
    return InvalidParameterError(f"axis {name!r}: {msg}")


def _number(name: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise _bad(name, f"{v!r} is not a finite number")
    return float(v)


def _count(name: str, what: str, v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < 1:
        raise _bad(name, f"{what} = {v!r} must be an integer >= 1")
    if v > MAX_RUNS:
        raise _bad(name, f"{what} = {v} is more than {MAX_RUNS}")
    return v


def axis_values(name: str, raw: Any) -> NDArray[np.float64]:
    """The values of one axis from its TOML form.

    Raises:
        InvalidParameterError: an empty axis, a malformed form, a non-finite value.
    """
    if isinstance(raw, list):
        if not raw:
            raise _bad(name, "empty list of values")
        return np.array([_number(name, v) for v in raw])
    if not isinstance(raw, dict):
        raise _bad(name, f"{raw!r}: give a list, {{ linspace = [a, b, n] }}, "
                         "{ uniform = [a, b], n = N, seed = S } or { normal = [mean, sd], "
                         "n = N, seed = S }")
    kinds = [k for k in ("linspace", "uniform", "normal") if k in raw]
    if len(kinds) != 1:
        raise _bad(name, f"needs exactly one of linspace, uniform, normal; got {sorted(raw)}")
    kind = kinds[0]
    args = raw[kind]
    if kind == "linspace":
        extra = sorted(set(raw) - {"linspace"})
        if extra:
            raise _bad(name, f"unknown key(s) {extra} next to linspace")
        if not isinstance(args, list) or len(args) != 3:
            raise _bad(name, f"linspace = {args!r}: must be [start, stop, n]")
        a, b = _number(name, args[0]), _number(name, args[1])
        if isinstance(args[2], int) and not isinstance(args[2], bool) and args[2] == 0:
            raise _bad(name, "empty axis (linspace with n = 0)")
        return np.linspace(a, b, _count(name, "n", args[2]))
    extra = sorted(set(raw) - {kind, "n", "seed"})
    if extra:
        raise _bad(name, f"unknown key(s) {extra} next to {kind}")
    if not isinstance(args, list) or len(args) != 2:
        raise _bad(name, f"{kind} = {args!r}: must be two numbers")
    a, b = _number(name, args[0]), _number(name, args[1])
    if "n" not in raw or "seed" not in raw:
        raise _bad(name, f"{kind} needs n = N and seed = S (every random draw is seeded)")
    if raw["n"] == 0:
        raise _bad(name, "empty axis (n = 0)")
    n = _count(name, "n", raw["n"])
    seed = raw["seed"]
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise _bad(name, f"seed = {seed!r} must be an integer >= 0")
    rng = np.random.default_rng(seed)
    if kind == "uniform":
        if not a < b:
            raise _bad(name, f"uniform = [{a}, {b}]: needs a < b")
        return rng.uniform(a, b, n)
    if not b > 0:
        raise _bad(name, f"normal = [{a}, {b}]: the standard deviation must be > 0")
    return rng.normal(a, b, n)


def _split(scenario: str, name: str) -> tuple[str, str, bool]:
    parts = name.split(".")
    mismatch = parts[0] == "mismatch"
    if mismatch:
        parts = parts[1:]
    if len(parts) != 2:
        raise _bad(name, "must be 'section.key' or 'mismatch.section.key'")
    section, key = parts
    secs = _sections(scenario)
    if mismatch:
        allowed = MISMATCH_SECTIONS[scenario]
        if section not in allowed:
            raise _bad(name, f"mismatch axes set plant parameters of {list(allowed)}")
    if section == "sim":
        if key not in SIM_AXES[scenario]:
            raise _bad(name, f"unknown parameter; sim axes are {list(SIM_AXES[scenario])} "
                             "(the horizon is the spec's t_final)")
        return section, key, mismatch
    if scenario == "turn" and section == "turning" and key == "speed":
        return section, key, mismatch
    if section not in secs:
        known = sorted([*secs, "sim"])
        raise _bad(name, f"unknown section {section!r}; known for {scenario}: {known}")
    known_keys = [f.name for f in fields(secs[section])]
    if scenario == "turn" and section == "turning":
        known_keys.append("speed")
    if key not in known_keys:
        raise _bad(name, f"unknown parameter {key!r} of [{section}]; known: {known_keys}")
    return section, key, mismatch


def parse_spec(data: dict[str, Any], base_dir: Path | None = None) -> SweepSpec:
    """Parse a spec given as a dict (the TOML's content).

    Args:
        data: the TOML content.
        base_dir: folder the ``params`` path is relative to (default: cwd).

    Raises:
        InvalidParameterError: anything wrong (one line, naming it).
    """
    unknown = sorted(set(data) - TOP_KEYS)
    if unknown:
        raise InvalidParameterError(f"sweep spec: unknown key(s) {unknown}; known: "
                                    f"{sorted(TOP_KEYS)}")
    scenario = data.get("scenario")
    if scenario not in SCENARIOS:
        raise InvalidParameterError(f"sweep spec: scenario = {scenario!r}: must be one of "
                                    f"{list(SCENARIOS)}")
    if scenario == "regulate":
        from slipwmr.regulation import ALL_LAWS, DEFAULT_LAW

        law = data.get("law", data.get("controller", DEFAULT_LAW))
        if law not in ALL_LAWS:
            raise InvalidParameterError(f"sweep spec: law = {law!r}: must be one of "
                                        f"{list(ALL_LAWS)}")
        t_default = 200.0
    else:
        from slipwmr.turning import CONTROLLERS

        law = data.get("controller", data.get("law", "esc"))
        if law not in CONTROLLERS:
            raise InvalidParameterError(f"sweep spec: controller = {law!r}: must be one of "
                                        f"{sorted(CONTROLLERS)}")
        t_default = 10.0
    t_final = data.get("t_final", t_default)
    if isinstance(t_final, bool) or not isinstance(t_final, (int, float)) or not (
            math.isfinite(t_final) and t_final > 0):
        raise InvalidParameterError(f"sweep spec: t_final = {t_final!r}: must be > 0 [s]")
    design = data.get("design", "grid")
    if design not in DESIGNS:
        raise InvalidParameterError(f"sweep spec: design = {design!r}: must be one of "
                                    f"{list(DESIGNS)}")
    params = data.get("params")
    ppath: Path | None = None
    if params is not None:
        if not isinstance(params, str):
            raise InvalidParameterError(f"sweep spec: params = {params!r}: must be a path")
        ppath = Path(params)
        if not ppath.is_absolute():
            ppath = (base_dir or Path.cwd()) / ppath
        if not ppath.is_file():
            raise InvalidParameterError(f"sweep spec: params = {params!r}: no such file "
                                        f"{ppath}")
    chunk = data.get("chunk_runs", 64)
    if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
        raise InvalidParameterError(f"sweep spec: chunk_runs = {chunk!r}: must be an "
                                    "integer >= 1")
    req = data.get("require_condition", False)
    if not isinstance(req, bool):
        raise InvalidParameterError(f"sweep spec: require_condition = {req!r}: must be "
                                    "true or false")
    stop_raw = data.get("stop", {})
    if not isinstance(stop_raw, dict) or set(stop_raw) - {"enabled", "hold_s", "segment_s"}:
        raise InvalidParameterError(f"sweep spec: [stop] = {stop_raw!r}: keys are enabled, "
                                    "hold_s, segment_s")
    try:
        stop = StopRule(**{k: (v if k == "enabled" else float(v)) for k, v in stop_raw.items()})
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(f"sweep spec: [stop]: {exc}") from exc
    raw_axes = data.get("axes")
    if not isinstance(raw_axes, dict) or not raw_axes:
        raise InvalidParameterError("sweep spec: [axes] is missing or empty: name at least "
                                    "one axis")
    axes = []
    for name, raw in raw_axes.items():
        section, key, mismatch = _split(scenario, name)
        vals = axis_values(name, raw)
        if section == "sim" and key in ("record_every", "substeps"):
            if not all(float(v).is_integer() and v >= 1 for v in vals):
                raise _bad(name, "values must be integers >= 1")
        if mismatch and not np.all(vals > -1):
            raise _bad(name, "a relative error must be > -1 (the plant value is nominal * "
                             "(1 + e))")
        axes.append(Axis(name, section, key, vals, mismatch))
    keys = [(a.section, a.key, a.mismatch) for a in axes]
    if len(set(keys)) != len(keys):
        raise InvalidParameterError("sweep spec: two axes set the same parameter")
    if design == "random":
        ns = {a.name: len(a.values) for a in axes}
        if len(set(ns.values())) != 1:
            raise InvalidParameterError(f"sweep spec: design = 'random' zips the axes, so "
                                        f"they need the same number of values; got {ns}")
    spec = SweepSpec(scenario, law, float(t_final), design, tuple(axes), ppath, stop, chunk,
                     req, source=json.loads(json.dumps(data, default=str)))
    if spec.n_runs > MAX_RUNS:
        raise InvalidParameterError(f"sweep spec: {spec.n_runs} runs is more than {MAX_RUNS}")
    return spec


def load_spec(path: str | Path) -> SweepSpec:
    """Read and validate a spec file (see the module docstring).

    Raises:
        InvalidParameterError: unreadable file or anything :func:`parse_spec` rejects.
    """
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise InvalidParameterError(f"cannot read sweep spec {p}: "
                                    f"{str(exc).splitlines()[0]}") from exc
    return parse_spec(data, p.resolve().parent)
