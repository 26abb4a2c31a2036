"""Issue 11.8: the compile cache survives truncation, corruption, deletion, unwritable
folders and concurrent builds, and never hands a bad library to dlopen.

Loads of damaged libraries run in a subprocess: loading a truncated ELF used to kill
the process with a Bus error (rc 135), which must not take pytest with it.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

import pytest

import slipwmr.engine as E
import slipwmr.engine.compile as C

pytestmark = pytest.mark.skipif(E.find_compiler() is None, reason="no C compiler")

ROOT = Path(__file__).resolve().parent.parent

SCRIPT = """
import json, sys, warnings
import casadi as ca
from slipwmr.engine import ClosedLoop, simulate
x, u, k = ca.SX.sym("x"), ca.SX.sym("u"), ca.SX.sym("k")
loop = ClosedLoop(ca.Function("plant", [x, u, k], [-k * x + u], ["x", "u", "k"], ["xdot"]),
                  ca.Function("ctrl", [x], [0.5 * ca.sin(x)], ["x"], ["u"]), name="cachetest")
with warnings.catch_warnings(record=True) as ws:
    warnings.simplefilter("always")
    res = simulate(loop, [1.0], None, {"k": 2.0}, 0.5, 0.01, 2)
    info = loop.build(2, 1, "auto")[1]
print(json.dumps({"backend": res.meta["backend"], "hit": info.cache_hit,
                  "lib": str(info.library), "final": res.final("x[0]"),
                  "warnings": [str(w.message) for w in ws]}))
"""


def run_script(cache: Path | str, **env: str) -> dict:
    proc = subprocess.run([sys.executable, "-c", SCRIPT], cwd=ROOT, capture_output=True,
                          text=True, env={**os.environ, "PYTHONPATH": str(ROOT),
                                          "SLIPWMR_CACHE": str(cache), **env}, timeout=300)
    assert proc.returncode == 0, (proc.returncode, proc.stderr[-2000:])
    assert "Traceback" not in proc.stderr, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def libraries(d: Path) -> list[Path]:
    return sorted(d.glob("*.so"))


def assert_one_valid(d: Path) -> Path:
    libs = libraries(d)
    assert len(libs) == 1, libs
    name = libs[0].name
    assert name.endswith(f"-{hashlib.sha256(libs[0].read_bytes()).hexdigest()}.so"), name
    return libs[0]


@pytest.fixture(autouse=True)
def _fresh_flags(monkeypatch: pytest.MonkeyPatch) -> None:
    for flag in ("_warned_vm", "_warned_tmp"):
        monkeypatch.setattr(C, flag, False)
    monkeypatch.setattr(C, "_tmp_cache", None)


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """A clean build (its cache in ``"dir"``): the numbers every other run must reproduce."""
    d = tmp_path_factory.mktemp("ref")
    out = run_script(d)
    assert out["backend"] == "compiled" and not out["hit"] and not out["warnings"]
    assert out["lib"] == str(assert_one_valid(d))
    return {**out, "dir": d}


@pytest.mark.parametrize("damage", ["half", "empty", "flipped", "deleted"])
def test_a_damaged_library_is_rebuilt_never_loaded(tmp_path: Path, reference: dict,
                                                   damage: str) -> None:
    cache = tmp_path / "cache"
    shutil.copytree(reference["dir"], cache)
    lib = assert_one_valid(cache)
    data = lib.read_bytes()
    if damage == "half":
        lib.write_bytes(data[: len(data) // 2])
    elif damage == "empty":
        lib.write_bytes(b"")
    elif damage == "flipped":
        i = len(data) // 2
        lib.write_bytes(data[:i] + bytes([data[i] ^ 0xFF]) + data[i + 1 :])
    else:
        lib.unlink()
    again = run_script(cache)
    assert again["backend"] == "compiled" and not again["hit"], again
    assert again["final"] == reference["final"] and not again["warnings"]
    assert_one_valid(cache)


def test_a_valid_library_is_loaded_not_rebuilt(tmp_path: Path, reference: dict) -> None:
    cache = tmp_path / "cache"
    shutil.copytree(reference["dir"], cache)
    out = run_script(cache)
    assert out["hit"] and out["lib"] == str(assert_one_valid(cache))


def test_four_concurrent_compiles_leave_one_library(tmp_path: Path, reference: dict) -> None:
    cache = tmp_path / "cache"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "SLIPWMR_CACHE": str(cache)}
    procs = [subprocess.Popen([sys.executable, "-c", SCRIPT], cwd=ROOT, env=env, text=True,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE)
             for _ in range(4)]
    outs = []
    for p in procs:
        so, se = p.communicate(timeout=300)
        assert p.returncode == 0, se[-2000:]
        outs.append(json.loads(so.strip().splitlines()[-1]))
    assert all(o["backend"] == "compiled" and o["final"] == reference["final"] for o in outs)
    assert sum(not o["hit"] for o in outs) == 1, outs  # compiled once, loaded three times
    lib = assert_one_valid(cache)
    assert {o["lib"] for o in outs} == {str(lib)}
    assert not [p for p in cache.iterdir() if p.is_dir()]  # no temporary build folders left


def test_cache_naming_a_file_falls_back_to_a_temporary_cache(tmp_path: Path,
                                                             reference: dict) -> None:
    f = tmp_path / "not-a-dir"
    f.write_text("x")
    out = run_script(f)
    assert out["backend"] == "compiled" and out["final"] == reference["final"]
    assert len(out["warnings"]) == 1 and "temporary cache" in out["warnings"][0]
    assert not Path(out["lib"]).is_relative_to(f) and f.read_text() == "x"


def _unwritable_dir(tmp_path: Path) -> Path:
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o555)
    try:
        (d / "probe").write_text("")
    except OSError:
        return d
    (d / "probe").unlink()  # root ignores modes: a read-only kernel file system instead
    for cand in (Path("/sys/kernel"), Path("/proc/self")):
        try:
            tempfile.mkdtemp(dir=cand)
        except OSError:
            if cand.is_dir():
                return cand
    pytest.skip("no unwritable directory available")


def test_an_unwritable_cache_falls_back_once(tmp_path: Path, reference: dict) -> None:
    d = _unwritable_dir(tmp_path)
    out = run_script(d)
    assert out["backend"] == "compiled" and out["final"] == reference["final"]
    assert len(out["warnings"]) == 1 and "temporary cache" in out["warnings"][0], out
    assert not Path(out["lib"]).is_relative_to(d)


def test_without_any_writable_cache_the_vm_runs_and_says_so_once(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import casadi as ca

    f = tmp_path / "file"
    f.write_text("")
    monkeypatch.setenv("SLIPWMR_CACHE", str(f))
    monkeypatch.setattr(tempfile, "tempdir", str(f))  # mkdtemp() now fails too
    x = ca.SX.sym("x")
    g = ca.Function("double_it", [x], [2 * x])
    with warnings.catch_warnings(record=True) as ws:
        warnings.simplefilter("always")
        got, info = E.compile_function(g)
        got2, info2 = E.compile_function(ca.Function("triple_it", [x], [3 * x]))
    assert info.backend == "vm" and info2.backend == "vm" and float(got(2.0)) == 4.0
    msgs = [str(w.message) for w in ws]
    assert sum("temporary cache" in m for m in msgs) <= 1
    assert sum("running the CasADi VM" in m for m in msgs) == 1, msgs
    with pytest.raises(E.SlipwmrError, match="cache"):
        E.compile_function(g, require=True)
