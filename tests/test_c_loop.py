"""Issue 12 item 5: the Sec. 4.2 turning loop in C matches the Python engine to 1e-12.

``examples/c`` is built with its own Makefile (``-std=c99 -Wall -Wextra -Werror``) on the
generated C bundle and its step API, run on a parameter file written from the same
Python run (:mod:`write_params`), and its final state compared with the engine's.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent
EXAMPLE = REPO / "examples" / "c"
sys.path.insert(0, str(EXAMPLE))

from write_params import params_text  # noqa: E402

STRICT = "-std=c99 -O2 -Wall -Wextra -Werror"


@pytest.fixture(scope="module")
def exe(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if shutil.which("make") is None or shutil.which("cc") is None:
        pytest.fail("make and a C compiler are needed to build examples/c")
    out = tmp_path_factory.mktemp("c_loop")
    proc = subprocess.run(["make", "-C", str(EXAMPLE), f"OUT={out}", f"CFLAGS={STRICT}"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert STRICT in proc.stdout  # the Makefile really compiled with the strict flags
    return out / "turning_loop"


def _run(exe: Path, params: Path, *extra: str) -> dict[str, np.ndarray]:
    proc = subprocess.run([str(exe), str(params), *extra], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    out = {}
    for line in proc.stdout.splitlines():
        key, *vals = line.split()
        if re.fullmatch(r"[-+0-9.eE]+", vals[0] if vals else ""):
            out[key] = np.array([float(v) for v in vals])
    return out


def test_c_loop_final_state_matches_the_python_engine(exe: Path, tmp_path: Path) -> None:
    text, res = params_text(t_final=0.5)
    params = tmp_path / "turn.params"
    params.write_text(text)
    c = _run(exe, params)
    assert c["t"][0] == pytest.approx(res.t[-1], abs=1e-15)
    z_c = np.concatenate([c["x"], c["xc"]])
    z_py = np.concatenate([res.x[-1], res.xc[-1]])
    assert np.all(np.isfinite(z_py)) and np.max(np.abs(z_py - np.concatenate(
        [res.x[0], res.xc[0]]))) > 0.1  # the loop moved: a real comparison
    err = np.max(np.abs(z_c - z_py) / np.maximum(1.0, np.abs(z_py)))
    assert err <= 1e-12, (z_c, z_py)
    assert c["ns_per_control_step"][0] > 0


def test_committed_sec42_params_are_fresh() -> None:
    text, _ = params_text(t_final=0.5)
    committed = (EXAMPLE / "sec42.params").read_text().splitlines()
    fresh = text.splitlines()
    keep = ("dt ", "substeps ", "x ", "xc ", "p ", "gains ")
    assert [ln for ln in committed if ln.startswith(keep)] == [
        ln for ln in fresh if ln.startswith(keep)], "rerun examples/c/write_params.py"
    assert "n_samples 1 10000.0" in committed  # Sec. 4.2: 10 s at 1 kHz


def test_c_loop_refuses_a_bad_parameter_file(exe: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad.params"
    bad.write_text("n_samples 1 10\ndt 1 0.001\nsubsteps 1 10\nx 3 1 2 3\n")
    proc = subprocess.run([str(exe), str(bad)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "expected 'x 8" in proc.stderr
    proc = subprocess.run([str(exe), str(tmp_path / "missing")], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2 and "cannot open" in proc.stderr


def test_step_api_header_is_documented_and_fixed_memory() -> None:
    h = (REPO / "generated" / "c" / "slipwmr_step.h").read_text()
    c = (REPO / "generated" / "c" / "slipwmr_step.c").read_text()
    assert "Do NOT modify by hand" in h and "Wheel 1 is the right wheel" in h
    for sym in ("slipwmr_turning_step", "slipwmr_turning_control", "slipwmr_turning_rhs",
                "slipwmr_turning_work_check", "model_full_rhs_SZ_W"):
        assert sym in h
    assert not re.search(r"\b(malloc|calloc|realloc|free)\s*\(", c)
