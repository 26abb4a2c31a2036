"""The README's two commands on a fresh machine: a clone, a new virtual environment, nothing else.

Slow: it installs from PyPI into a new venv. It runs what `make reproduce` runs
(`pip install -e .`, then `slipwmr reproduce --out results/`) and the first half of
`make test` (`pip install -e '.[test]'`, then pytest collecting the whole suite and running
the thin-runtime tests in the clone); running the whole suite a second time inside
the suite would only double CI time.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FIGURES = [f"fig{n:02d}_" for n in range(2, 12)]


def _run(cmd: list[str], cwd: Path, env: dict[str, str], timeout: float) -> str:
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"{cmd} failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n" \
                                 f"{proc.stderr[-3000:]}"
    return proc.stdout + proc.stderr


@pytest.mark.slow
def test_readme_commands_on_a_fresh_clone(tmp_path: Path) -> None:
    if shutil.which("git") is None:
        pytest.skip("git is needed to clone the repository")
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    if head.returncode != 0:
        pytest.skip("not a git checkout")
    clone = tmp_path / "clone"
    env = {k: v for k, v in os.environ.items() if not k.startswith(("VIRTUAL_ENV", "PYTHON"))}
    env.update(SLIPWMR_CACHE=str(tmp_path / "cache"))
    env.pop("SLIPWMR_GENERATED", None)
    _run(["git", "clone", "-q", str(ROOT), str(clone)], tmp_path, env, 120)
    venv = clone / ".venv"
    _run([sys.executable, "-m", "venv", str(venv)], clone, env, 120)
    py = str(venv / "bin" / "python")
    _run([py, "-m", "pip", "install", "-q", "-e", "."], clone, env, 900)
    # the README's first command, as it is (its .venv is the one made above)
    _run(["make", "reproduce"], clone, env, 900)
    out = clone / "results" / "reproduce"
    pngs = [p.name for p in out.rglob("*.png")]
    for prefix in FIGURES:
        assert any(n.startswith(prefix) for n in pngs), f"no {prefix}*.png in {sorted(pngs)}"
    for name in ("report.md", "report.html"):
        assert (out / name).stat().st_size > 0
    metrics = list(out.rglob("metrics.json"))
    assert {p.parent.name for p in metrics} >= {"regulation", "turning"} or len(metrics) >= 2
    for p in metrics:
        json.loads(p.read_text())
    assert list((out / "regulation").rglob("*.csv")) and list((out / "turning").rglob("*.csv"))
    # make test: the extras install and the suite collects; the thin-runtime checks pass
    _run([py, "-m", "pip", "install", "-q", "-e", ".[test]"], clone, env, 900)
    collected = _run([py, "-m", "pytest", "--collect-only", "-q"], clone, env, 600)
    assert "error" not in collected.lower().split("\n")[-2]
    _run([py, "-m", "pytest", "-q", "tests/test_thin_runtime.py"], clone, env, 600)
