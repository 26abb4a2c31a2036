"""Issue 11 (deliver): a property-based fuzz of the CLI and the parameter loader.

Random values of every option and TOML key (non-numbers, huge, tiny, negative, NaN,
inf, 300-digit integers, unknown keys and sections), random corruptions of a TOML
file (truncation, flipped bytes, bytes that are not UTF-8, duplicated lines), and
random interrupt times (SIGINT or SIGTERM to a subprocess after a random delay).

Property: the exit code is 0, 2, 3 or 4 (130 for an interrupt); stderr never holds a
traceback and an error is one line; a written CSV/JSON holds no NaN or inf; an output
folder is whole (marker, metrics.json, trajectory.csv) or absent, and no temporary
folder is left beside it; an interrupted run leaves the previous result byte for byte.

Bounded in time: every draw is seeded (``derandomize``), horizons are short, and a
*valid* value of a key that sets the amount of work (horizon, step, sub-steps, the
stiffness of the slip dynamics) is replaced by a cheap valid one, so each example
costs well under a second; values outside the rules are kept (they must be refused).
The default examples run in well under 90 s on 2 cores; the ``slow`` variants do more.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from slipwmr import cli
from slipwmr.errors import InvalidParameterError
from slipwmr.outputs import MARKER
from slipwmr.params import load_config
from tests.test_cli import default_sigint

#: every key of every section, with its default (the cheap valid value)
KEYS: dict[str, dict[str, Any]] = {
    "robot": {"m": 17.0, "I": 0.537, "I_w": 0.0023, "b": 0.24, "d": 0.05, "r": 0.095,
              "g": 9.81},
    "traction": {"alpha": 20.0, "beta": -12.0, "eps_v": 1e-3},
    "regulation": {"k1": 0.044, "l1": 1.0, "l2": 2.0, "K": 0.5, "L": 0.5},
    "baseline": {"kb_gamma": 0.2, "kb_k": 0.6, "kb_h": 2.0, "kb_stop": 1e-3},
    "sim": {"t_final": 0.5, "dt": 1e-3, "record_every": 10, "substeps": 1},
    "tyre": {"mu": 0.3, "B_lat": 10.0, "C_lat": 1.3, "E_lat": -1.0, "B_lon": 10.0,
             "C_lon": 1.65, "E_lon": 0.0, "eps_v": 1e-3},
    "turning": {"lam": 0.5, "alpha": 5.0, "gamma": 0.2, "F3_ref": 55.0, "k_v": 0.5,
                "N_obs": 75.0, "T_f": 5e-3, "F_lim": 22.5},
    "references": {"k_sa": 20.0, "k_w": 1.0, "radius_factor": 0.8},
}
#: keys whose valid values set the work of a run (kept only when refused)
WORK_KEYS = {("sim", k) for k in KEYS["sim"]} | {
    ("robot", k) for k in ("m", "I", "I_w", "d", "b", "r", "g")} | {
    ("traction", k) for k in ("alpha", "beta", "eps_v")} | {("tyre", "eps_v")}
EXITS = {0, 2, 3, 4}

WILD = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**400), max_value=10**400),
    st.sampled_from([0, -1, 1e-300, 5e-324, 1e300, 1e308, 10**300, -0.0, 1e9, 1e10]),
    st.text(max_size=6), st.booleans(), st.lists(st.integers(0, 3), max_size=2),
)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else
                                              "-inf" if v == -math.inf else repr(v))
    if isinstance(v, str):
        return json.dumps(v)
    return str(v).replace("(", "[").replace(")", "]")


def _refused(section: str, key: str, value: Any, tmp: Path) -> bool:
    f = tmp / "probe.toml"
    f.write_text(f"[{section}]\n{key} = {_toml_value(value)}\n")
    try:
        load_config(f)
    except InvalidParameterError:
        return True
    return False


@st.composite
def toml_text(draw: st.DrawFn, tmp: Path) -> str:
    """A parameter file: a few sections, each with a few keys, wild or near-default values."""
    lines: list[str] = []
    for section in draw(st.lists(st.sampled_from([*KEYS, "bogus"]), max_size=3, unique=True)):
        lines.append(f"[{section}]")
        keys = KEYS.get(section, {"x": 1.0})
        for key in draw(st.lists(st.sampled_from([*keys, "unknown_key"]), max_size=3,
                                 unique=True)):
            default = keys.get(key, 1.0)
            if draw(st.integers(0, 3)) == 3:
                value: Any = draw(WILD)
                if (section, key) in WORK_KEYS and not _refused(section, key, value, tmp):
                    value = default  # valid but possibly costly: use the cheap value
            elif isinstance(default, int):
                value = default
            else:
                value = default * draw(st.floats(0.5, 2.0))
            lines.append(f"{key} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"


@st.composite
def corrupted(draw: st.DrawFn, text: str) -> bytes:
    """``text`` as bytes, perhaps truncated, with flipped, inserted or repeated bytes."""
    data = bytearray(text.encode())
    for _ in range(draw(st.integers(0, 3)) if draw(st.integers(0, 2)) == 2 else 0):
        kind = draw(st.sampled_from(["truncate", "flip", "insert", "repeat"]))
        pos = draw(st.integers(0, max(len(data) - 1, 0)))
        if kind == "truncate":
            del data[pos:]
        elif kind == "flip" and data:
            data[pos] ^= draw(st.integers(1, 255))
        elif kind == "insert":
            data[pos:pos] = draw(st.sampled_from([b"\xff", b"\x00", b"\xc3(", b"=", b"[",
                                                  b"\n[robot]\n", b"\"", b"1e400"]))
        elif data:
            end = data.find(b"\n", pos)
            data[pos:pos] = data[pos:end + 1 if end >= 0 else len(data)]
    return bytes(data)


def _option(draw: st.DrawFn, good: st.SearchStrategy[float],
            costly: Callable[[float], bool] = lambda v: False) -> str:
    """An option's text: wild or good; a value the CLI reads (as ``float``) and would run
    at a cost (``costly``) is replaced by a good one."""
    v = draw(WILD) if draw(st.integers(0, 4)) == 4 else draw(good)
    text = v if isinstance(v, str) else draw(st.sampled_from([repr(v), str(v)]))
    try:
        parsed = float(text)
    except ValueError:
        return text
    return repr(draw(good)) if costly(parsed) else text


@st.composite
def argv_of(draw: st.DrawFn, tmp: Path) -> list[str]:
    """A ``regulate`` or ``turn`` command line with random options and parameter file."""
    cmd = draw(st.sampled_from(["regulate", "turn"]))
    argv = [cmd, "--no-plots"]
    argv += ["--t-final", _option(draw, st.sampled_from([0.2, 0.5, 1.0]),
                                  lambda v: math.isfinite(v) and v > 2.0)]
    if cmd == "regulate":
        for opt in ("--x0", "--y0", "--phi0"):
            if draw(st.booleans()):
                argv += [opt, _option(draw, st.floats(-3, 3))]
        argv += draw(st.sampled_from([[], ["--no-baseline"], ["--require-condition"]]))
        argv += draw(st.sampled_from([[], ["--law", "paper"], ["--law", "baseline"],
                                      ["--law", "derived"]]))
    else:
        for opt in ("--mu", "--speed"):
            if draw(st.booleans()):
                argv += [opt, _option(draw, st.floats(0.1, 3.0))]
        argv += draw(st.sampled_from([["--no-references"], []]))
    if draw(st.booleans()):
        f = tmp / "p.toml"
        f.write_bytes(draw(corrupted(draw(toml_text(tmp)))))
        argv += ["--params", str(f)]
    if draw(st.integers(0, 19)) == 19:
        argv += [draw(st.sampled_from(["--bogus", "--x0", "--law=nope"]))]
    return argv


def _no_nan_files(out: Path) -> None:
    for f in out.rglob("*.json"):
        json.loads(f.read_text(), parse_constant=lambda c, f=f: pytest.fail(f"{f}: {c}"))
    for f in out.rglob("*.csv"):
        with f.open() as fh:
            rows = list(csv.reader(fh))
        assert len(rows) >= 2, f
        for row in rows[1:]:
            assert all(math.isfinite(float(c)) for c in row), (f, row)


def _check_outputs(tmp: Path, out: Path, rc: int) -> None:
    assert not [p for p in tmp.iterdir() if p.name.startswith(f".{out.name}.")], \
        "a temporary folder was left"
    if rc in (0, 3):
        assert (out / MARKER).is_file() and (out / "metrics.json").is_file()
        assert (out / "trajectory.csv").is_file()
        _no_nan_files(out)
    else:
        assert not out.exists(), f"exit {rc} but {out} was written"


def _run_in_process(argv: list[str]) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            rc = cli.main(argv)
        except SystemExit as exc:  # argparse: usage + one error line, exit 2
            rc = int(exc.code or 0)
    return rc, err.getvalue()


def _fuzz_once(tmp: Path, argv: list[str]) -> None:
    out = tmp / "out"
    rc, err = _run_in_process([*argv, "--out", str(out)])
    assert rc in EXITS, (argv, rc, err)
    assert "Traceback" not in err, (argv, err)
    if rc != 0:
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert lines and lines[-1].startswith("slipwmr"), (argv, err)
        if not lines[0].startswith("usage:"):
            assert len(lines) == 1, (argv, err)
    _check_outputs(tmp, out, rc)
    if out.exists():
        import shutil

        shutil.rmtree(out)


FUZZ = settings(max_examples=80, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
                                       HealthCheck.data_too_large])


@FUZZ
@given(data=st.data())
def test_fuzz_cli(tmp_path: Path, data: st.DataObject) -> None:
    tmp = tmp_path / f"e{time.monotonic_ns()}"
    tmp.mkdir()
    _fuzz_once(tmp, data.draw(argv_of(tmp)))


@pytest.mark.slow
@settings(FUZZ, max_examples=250)
@given(data=st.data())
def test_fuzz_cli_more(tmp_path: Path, data: st.DataObject) -> None:
    tmp = tmp_path / f"e{time.monotonic_ns()}"
    tmp.mkdir()
    _fuzz_once(tmp, data.draw(argv_of(tmp)))


@settings(FUZZ, max_examples=200)
@given(data=st.data())
def test_fuzz_loader(tmp_path: Path, data: st.DataObject) -> None:
    """The loader alone: a config or InvalidParameterError, nothing else, never NaN."""
    tmp = tmp_path / f"e{time.monotonic_ns()}"
    tmp.mkdir()
    f = tmp / "p.toml"
    f.write_bytes(data.draw(corrupted(data.draw(toml_text(tmp)))))
    try:
        cfg = load_config(f)
    except InvalidParameterError as exc:
        msg = str(exc)
        assert "\n" not in msg.strip() or msg.count("\n") < 3
        assert "0" * 30 not in msg
        return
    for part in (cfg.robot, cfg.traction, cfg.regulation, cfg.baseline, cfg.tyre,
                 cfg.references, cfg.regulation_sim, cfg.turning_sim):
        for v in vars(part).values():
            assert math.isfinite(v)


# --- interrupts ----------------------------------------------------------------------


def _interrupt_once(tmp: Path, sig: int, delay: float) -> None:
    out = tmp / "out"
    assert cli.main(["turn", "--t-final", "0.2", "--no-plots", "--no-references",
                     "--out", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.Popen([sys.executable, "-m", "slipwmr.cli", "turn", "--t-final", "3",
                             "--out", str(out)], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            preexec_fn=default_sigint)
    deadline = time.monotonic() + 60
    # wait until the run has begun (the temporary folder exists) or finished
    while proc.poll() is None and not any(p.name.startswith(".out.tmp-") for p in tmp.iterdir()):
        assert time.monotonic() < deadline
        time.sleep(0.01)
    time.sleep(delay)
    if proc.poll() is None:
        proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode in (0, 130), (proc.returncode, err)
    assert "Traceback" not in err, err
    _check_outputs(tmp, out, 0)
    after = {p.name: p.read_bytes() for p in out.iterdir()}
    # the previous result byte for byte, or (the signal came after the swap, or the run
    # finished first) the new one, whole
    assert after == before or "fig08_trajectory.png" in after


@settings(FUZZ, max_examples=4)
@given(sig=st.sampled_from([signal.SIGINT, signal.SIGTERM]), delay=st.floats(0.0, 3.0))
def test_fuzz_interrupts(tmp_path: Path, sig: int, delay: float) -> None:
    tmp = tmp_path / f"e{time.monotonic_ns()}"
    tmp.mkdir()
    _interrupt_once(tmp, sig, delay)


@pytest.mark.slow
@settings(FUZZ, max_examples=20)
@given(sig=st.sampled_from([signal.SIGINT, signal.SIGTERM]), delay=st.floats(0.0, 6.0))
def test_fuzz_interrupts_more(tmp_path: Path, sig: int, delay: float) -> None:
    tmp = tmp_path / f"e{time.monotonic_ns()}"
    tmp.mkdir()
    _interrupt_once(tmp, sig, delay)
