"""Issue 11.5-11.6, 12.1: parameter files are validated whole, values typed, messages short."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from slipwmr import regulation as R
from slipwmr import turning as T
from slipwmr.errors import InvalidParameterError
from slipwmr.params import (
    BaselineGains,
    ReferenceGains,
    RegulationSim,
    RobotParams,
    Setup,
    Start,
    TurningGains,
    TurningSim,
    TyreParams,
    fmt,
    load_config,
)


def _file(tmp_path: Path, text: str | bytes) -> Path:
    f = tmp_path / "p.toml"
    f.write_bytes(text if isinstance(text, bytes) else text.encode())
    return f


def test_dataclasses_live_in_params_and_are_re_exported() -> None:
    for cls in (BaselineGains, Start, RegulationSim, Setup):
        assert getattr(R, cls.__name__) is cls and cls.__module__ == "slipwmr.params"
    for cls in (TyreParams, TurningGains, ReferenceGains, TurningSim):
        assert getattr(T, cls.__name__) is cls and cls.__module__ == "slipwmr.params"


def test_fmt() -> None:
    assert fmt(10**300) == "1e+300"
    assert fmt(-(10**400)) == "-1e+400"
    assert fmt(0.1) == "0.1" and fmt(1e-7) == "1e-07" and fmt(float("nan")) == "nan"
    assert fmt(True) == "True" and len(fmt("x" * 500)) <= 60


@pytest.mark.parametrize("text, word", [
    ("[tyre]\nmu = -0.5\n", "tyre.mu"),            # a turning section, read by regulate too
    ("[traction]\nbeta = 5\n", "traction.beta"),   # a regulation section, read by turn too
    ("[turning]\nN_obs = 10.0\n", "N_obs"),
    ("[references]\nk_sa = -1\n", "references.k_sa"),
    ("[baseline]\nkb_k = 0\n", "baseline.kb_k"),
    ("[sim]\nt_final = \"long\"\n", "sim.t_final"),
    ("[sim]\nrecord_every = 2.5\n", "sim.record_every"),
    ("[sim]\ndt = 0.005\n", "sim.dt"),              # turning's rule, for regulate too
    ("[robot]\nm = 1e308\n", "robot.m"),
    ("[robot]\nm = 1" + "0" * 300 + "\n", "1e+300"),
    ("[robot]\nm = 1" + "0" * 400 + "\n", "robot.m"),
    ("[robot]\nm = nan\n", "robot.m"),
    ("[robot]\nI = inf\n", "robot.I"),
    ("[robot]\nm = true\n", "robot.m"),
    ("[robot]\nm = [1, 2]\n", "robot.m"),
    ("[robot]\nr = 1e-9\n", "robot.r"),
    ("[robot]\nbogus = 1\n", "bogus"),
    ("[bogus]\nx = 1\n", "bogus"),
    ("robot = 3\n", "robot"),
    ("[robot\nm = 1\n", "cannot read"),
])
def test_every_section_is_validated(tmp_path: Path, text: str, word: str) -> None:
    with pytest.raises(InvalidParameterError, match=word.replace("+", r"\+")) as info:
        load_config(_file(tmp_path, text))
    assert len(str(info.value)) < 400 and "0" * 20 not in str(info.value)
    # both commands refuse the same file
    with pytest.raises(InvalidParameterError):
        R.setup_from_toml(_file(tmp_path, text))


def test_non_utf8_file(tmp_path: Path) -> None:
    with pytest.raises(InvalidParameterError, match="not UTF-8"):
        load_config(_file(tmp_path, b"[robot]\nm = 1\xff\n"))


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InvalidParameterError, match="cannot read"):
        load_config(tmp_path / "none.toml")


def test_valid_file_builds_every_section(tmp_path: Path) -> None:
    cfg = load_config(_file(tmp_path, "[robot]\nm = 20\n[tyre]\nmu = 0.5\n[sim]\nt_final = 2\n"
                                      "record_every = 10\n[turning]\nlam = 0.7\n"))
    assert cfg.robot.m == 20.0 and cfg.tyre.mu == 0.5
    assert cfg.regulation_sim.t_final == 2.0 and cfg.regulation_sim.record_every == 10
    assert cfg.turning_sim.t_final == 2.0 and cfg.turning_sim.record_every == 10
    g = cfg.turning_gains()
    assert g is not None and g.lam == 0.7
    assert g.N_obs == pytest.approx(1.5 * 0.5 * 20 * 9.81)  # the rule of the file's tyre
    assert cfg.setup().robot.m == 20.0
    assert load_config(None) == load_config(_file(tmp_path, ""))


@pytest.mark.parametrize("kw", [{"m": 1e-9}, {"m": 1e5}, {"b": 100.0}, {"g": 1e3}])
def test_robot_ranges(kw: dict[str, float]) -> None:
    with pytest.raises(InvalidParameterError, match="must lie in"):
        RobotParams(**kw)


def test_start_and_sim_finite() -> None:
    with pytest.raises(InvalidParameterError):
        Start(math.inf, 0.0, 1.0)
    with pytest.raises(InvalidParameterError):
        RegulationSim(t_final=1e300)
    with pytest.raises(InvalidParameterError, match="integer"):
        RegulationSim(record_every=True)  # type: ignore[arg-type]
