"""The runtime never imports SymPy (or matplotlib at import), and stays fast to import."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from toy_specs import toy_specs

from derive import emit

REPO = Path(__file__).resolve().parent.parent

BLOCK_SYMPY = textwrap.dedent("""
    import sys

    class _BlockSympy:
        def find_spec(self, name, path=None, target=None):
            if name == "sympy" or name.startswith("sympy."):
                raise ImportError(f"thin runtime: import of {name} is forbidden")
            return None

    sys.meta_path.insert(0, _BlockSympy())
""")

EVALUATE_ALL = BLOCK_SYMPY + textwrap.dedent("""
    import json, time
    t0 = time.perf_counter()
    import slipwmr
    import_s = time.perf_counter() - t0
    assert "matplotlib" not in sys.modules, "import slipwmr pulled in matplotlib"
    assert "sympy" not in sys.modules
    import numpy as np
    from slipwmr import generated as gen

    rng = np.random.default_rng(11)
    report = {"import_s": import_s, "evaluated": []}
    m = gen.manifest()
    for name in slipwmr.functions():
        f = slipwmr.load(name)
        entry = m["functions"][name]
        dom = entry.get("domain", {})
        args = []
        for port in entry["inputs"]:
            vals = []
            for sym, pos in zip(port["symbols"], port["positive"]):
                lo, hi = dom.get(sym, (0.1, 2.0) if pos else (-1.0, 1.0))
                vals.append(rng.uniform(lo, hi))
            args.append(np.array(vals))
        out = f.call(args)
        for i, o in enumerate(out):
            arr = np.asarray(o.full())
            assert np.all(np.isfinite(arr)), (name, f.name_out(i), arr)
        report["evaluated"].append(name)
    assert "sympy" not in sys.modules
    print(json.dumps(report))
""")


def _run(code: str, env_extra: dict[str, str] | None = None) -> dict[str, object]:
    env = dict(os.environ)
    env.update(env_extra or {})
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True,
                          text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


def test_blocker_really_blocks_sympy() -> None:
    proc = subprocess.run([sys.executable, "-c", BLOCK_SYMPY + "import sympy"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0 and "forbidden" in proc.stderr


def test_committed_functions_load_and_evaluate_without_sympy() -> None:
    if not (REPO / "generated" / "manifest.json").exists():
        pytest.fail("generated/manifest.json is missing: run `make derive`")
    report = _run(EVALUATE_ALL, {"SLIPWMR_GENERATED": str(REPO / "generated")})
    names = json.loads((REPO / "generated" / "manifest.json").read_text())["functions"]
    assert sorted(report["evaluated"]) == sorted(names)  # type: ignore[arg-type]


def test_toy_functions_load_and_evaluate_without_sympy(tmp_path: Path) -> None:
    emit.emit(toy_specs(), tmp_path, paper_check=False)
    report = _run(EVALUATE_ALL, {"SLIPWMR_GENERATED": str(tmp_path)})
    assert report["evaluated"] == ["toy_law", "toy_ratio"]


def test_import_is_fast_and_light() -> None:
    code = textwrap.dedent("""
        import json, sys, time
        t0 = time.perf_counter()
        import slipwmr
        dt = time.perf_counter() - t0
        print(json.dumps({"import_s": dt, "heavy": [m for m in ("matplotlib", "sympy", "scipy")
                                                    if m in sys.modules]}))
    """)
    report = _run(code)
    assert report["heavy"] == []
    assert report["import_s"] < 0.5, report  # type: ignore[operator]


def test_every_runtime_module_imports_without_sympy() -> None:
    code = BLOCK_SYMPY + textwrap.dedent("""
        import importlib, json, pkgutil
        import slipwmr
        names = sorted(m.name for m in pkgutil.walk_packages(slipwmr.__path__, "slipwmr.")
                       if not m.name.startswith("slipwmr._generated"))
        for name in names:
            importlib.import_module(name)
        assert "sympy" not in sys.modules
        print(json.dumps({"modules": names}))
    """)
    report = _run(code)
    assert "slipwmr.generated" in report["modules"]  # type: ignore[operator]


def test_installed_layout_has_no_derive_or_bench_and_still_answers(tmp_path: Path) -> None:
    """Issue 12 item 8: what pyproject installs (setuptools build_py: the wheel's layout).

    No top-level ``derive`` or ``benchmarks``, no ``slipwmr/bench.py``; generated/ ships
    as ``slipwmr/_generated`` with the equation index and the C step API; from there,
    outside the checkout, ``describe --eq 47`` and ``paper-check`` answer and nothing
    warns about derive/ (there is none to compare).
    """
    build = tmp_path / "site"
    proc = subprocess.run([sys.executable, "-c", "import setuptools; setuptools.setup()", "-q",
                           "build_py", "--build-lib", str(build)], cwd=REPO,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in build.iterdir()) == ["slipwmr"]
    assert not (build / "slipwmr" / "bench.py").exists()
    g = build / "slipwmr" / "_generated"
    for rel in ("manifest.json", "equations.json", "paper_check.json", "c/slipwmr_step.h",
                "c/slipwmr_step.c", "c/slipwmr_generated.h"):
        assert (g / rel).is_file(), rel
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "SLIPWMR_GENERATED")}
    env["PYTHONPATH"] = str(build)
    run = tmp_path / "elsewhere"
    run.mkdir()
    code = BLOCK_SYMPY + textwrap.dedent("""
        import warnings
        warnings.simplefilter("error")
        import slipwmr
        from slipwmr import cli
        assert slipwmr.__file__.startswith(sys.argv[1]), slipwmr.__file__
        rc = cli.main(["describe", "--eq", "47"]) + cli.main(["paper-check"])
        import importlib.util, os
        for top in ("derive", "benchmarks"):  # (the test venv may hold another checkout's)
            spec = importlib.util.find_spec(top)
            origin = spec and (spec.origin or "".join(spec.submodule_search_locations or ()))
            assert not (origin or "").startswith(sys.argv[1]), (top, origin)
        sys.exit(rc)
    """)
    proc = subprocess.run([sys.executable, "-c", code, str(build)], cwd=run, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "regulation_control_derived" in proc.stdout and "holds" in proc.stdout
    assert "tests/ not present" in proc.stdout and "slipwmr/regulation.py:" in proc.stdout
