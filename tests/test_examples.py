"""The scripts in examples/ run, with a short horizon, and do what their docstrings say."""

from __future__ import annotations

import ast
import io
import json
import math
import os
import re
import subprocess
import sys
import tokenize
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from slipwmr.results import SimResult

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def run_example(name: str, horizon: float, *args: str) -> str:
    env = dict(os.environ, SLIPWMR_EXAMPLE_T=str(horizon),
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.run([sys.executable, str(EXAMPLES / name), *args], capture_output=True,
                          text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def number(out: str, key: str) -> float:
    m = re.search(rf"{re.escape(key)}=(-?[0-9.eE+-]+)", out)
    assert m, f"{key}= not printed in:\n{out}"
    return float(m.group(1))


def user_code_lines(path: Path) -> int:
    """Physical lines holding code: docstrings, comments and blank lines left out."""
    src = path.read_text()
    doc_lines: set[int] = set()
    for node in ast.walk(ast.parse(src)):
        if isinstance(node, (ast.Module, ast.FunctionDef, ast.ClassDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) \
                    and isinstance(first.value.value, str):
                doc_lines |= set(range(first.lineno, first.end_lineno + 1))
    skip = {tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT,
            tokenize.ENCODING, tokenize.ENDMARKER}
    lines: set[int] = set()
    for tok in tokenize.generate_tokens(io.StringIO(src).readline):
        if tok.type not in skip:
            lines |= set(range(tok.start[0], tok.end[0] + 1))
    return len(lines - doc_lines)


def test_every_example_has_a_docstring_and_a_test() -> None:
    scripts = sorted(p.name for p in EXAMPLES.glob("*.py"))
    assert scripts == ["batch_table.py", "casadi_controller.py", "numpy_controller.py",
                       "own_robot.py"]
    for s in scripts:
        assert ast.get_docstring(ast.parse((EXAMPLES / s).read_text())), s
        assert f'"{s}"' in Path(__file__).read_text()


def test_casadi_controller_reaches_heading_and_speed() -> None:
    out = run_example("casadi_controller.py", 3.0)
    assert number(out, "t") == pytest.approx(3.0)
    assert abs(number(out, "speed") - 1.0) < 5e-3  # from 0.5 m/s
    assert abs(number(out, "phi") - 1.0) < 0.02  # from 0 rad
    assert 0 < number(out, "max|F3|") < 0.5 * 9.81 * 17.0  # below the tyre's peak mu m g
    assert user_code_lines(EXAMPLES / "casadi_controller.py") <= 25


def test_numpy_controller_agrees_with_the_casadi_one(tmp_path: Path) -> None:
    out = run_example("numpy_controller.py", 2.0, str(tmp_path))
    a = SimResult.read_csv(tmp_path / "casadi.csv")
    b = SimResult.read_csv(tmp_path / "numpy.csv")
    assert a.columns == b.columns and len(a) == len(b) == 201
    np.testing.assert_allclose(b.table(), a.table(), rtol=0, atol=1e-9)
    assert number(out, "max_abs_difference") <= 1e-9
    assert a.final("phi") > 0.9 and b.meta["backend"].startswith("python+")
    assert number(out, "slowdown") > 0  # measured and printed (its size is the bench's claim)


def test_own_robot_friction_follows_mass_and_mu() -> None:
    out = run_example("own_robot.py", 3.0)
    assert "dataclasses == dict: True" in out
    rows = {r["robot"]: r for r in (json.loads(line.split("robot: ", 1)[1])
                                    for line in out.splitlines() if line.startswith("robot: "))}
    assert set(rows) == {"sec4.1", "heavy", "heavy_grippy", "big_wheels"}
    for r in rows.values():
        assert r["K1y"] == pytest.approx(r["mu"] * r["m"] * 9.81, rel=1e-12)
        assert r["K1x"] == pytest.approx(r["K1y"] / 2, rel=1e-12)
        assert not r["diverged"] and abs(r["speed"] - 1.0) < 0.01 and r["phi"] > 0.8
        assert 0 < r["F3_use"] < 1
    assert rows["heavy"]["m"] == 25.0 and rows["big_wheels"]["r"] == 0.12
    assert rows["heavy"]["K1y"] / rows["sec4.1"]["K1y"] == pytest.approx(25 / 17)
    assert rows["heavy_grippy"]["K1y"] / rows["heavy"]["K1y"] == pytest.approx(0.8 / 0.5)
    assert rows["big_wheels"]["K1y"] == rows["sec4.1"]["K1y"]


def test_batch_table_writes_100_runs(tmp_path: Path) -> None:
    out = run_example("batch_table.py", 2.0, str(tmp_path))
    runs = pd.read_csv(tmp_path / "runs.csv", index_col=0)
    samples = pd.read_csv(tmp_path / "samples.csv", index_col=[0, 1])
    assert len(runs) == 100
    assert samples.index.names == ["run", "t [s]"] and "x0 [m]" in samples.columns
    assert len(samples) == runs["length [1]"].sum() == int(re.search(
        r"valid rows (\d+)", out).group(1))
    phi = next(c for c in runs.columns if c.startswith("phi_0 "))
    phif = next(c for c in runs.columns if c.startswith("phi_final "))
    assert runs[phi].between(-math.pi, math.pi).all() and runs[phi].std() > 1.0  # any heading
    assert runs["x0_0 [m]"].between(-2, 2).all() and runs["y0_0 [m]"].between(-2, 2).all()
    ok = ~runs["diverged []"].astype(bool)
    assert ok.sum() >= 90  # the corrected law from random starts at rest
    # the phased corrected law: runs in the sigma-process from t = 0 see their heading decay;
    # the few that start with the pre-manoeuvre turn in place towards +-pi/2 first
    sigma = ok & np.isclose(runs["t_sigma_final [s]"], runs["t_end [s]"])
    assert sigma.sum() >= 80
    assert (runs.loc[sigma, phif].abs() < runs.loc[sigma, phi].abs()).all()  # headings decay
    turning = ok & runs["phase_final [1]"].eq(0)
    assert ((runs.loc[turning, phif].abs() - math.pi / 2).abs()
            < (runs.loc[turning, phi].abs() - math.pi / 2).abs()).all()
    assert runs.loc[ok, "t_end [s]"].eq(2.0).all()
    first = samples.loc[0]
    assert first["x0 [m]"].iloc[0] == runs.loc[0, "x0_0 [m]"]
