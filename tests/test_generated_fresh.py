"""generated/ is fresh, and the staleness detectors fire both ways.

The committed tree must equal a regeneration (``python -m derive --check``). Each
detector is tested on an untouched tree (it loads) and on a tampered copy (a flipped
byte, a missing file, a missing manifest, a faked casadi version, a changed
expression), and each failure must name the file and the cause.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import casadi as ca
import pytest
import sympy as sp
from toy_specs import toy_specs

from derive import emit, registry
from derive.spec import FunctionSpec, Port
from slipwmr import generated as gen
from slipwmr.errors import StaleGeneratedError, UnknownFunctionError

REPO = Path(__file__).resolve().parent.parent
COMMITTED = REPO / "generated"


@pytest.fixture(scope="module")
def toy_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("toy_generated")
    emit.emit(toy_specs(), out, paper_check=False)
    return out


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    gen.clear_cache()
    return dst


@pytest.mark.slow
def test_committed_generated_is_fresh() -> None:
    proc = subprocess.run([sys.executable, "-m", "derive", "--check"], cwd=REPO,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr


@pytest.mark.slow
def test_check_cli_fails_on_tampered_copy_and_says_make_derive(tmp_path: Path) -> None:
    _need_committed()
    d = _copy(COMMITTED, tmp_path / "g")
    victim = sorted(d.glob("*.casadi"))[0]
    data = bytearray(victim.read_bytes())
    data[-1] ^= 1
    victim.write_bytes(bytes(data))
    (d / "leftover_old.casadi").write_bytes(b"stale")
    proc = subprocess.run([sys.executable, "-m", "derive", "--check", "--out", str(d)],
                          cwd=REPO, capture_output=True, text=True, timeout=600)
    assert proc.returncode != 0
    assert "make derive" in proc.stderr
    assert victim.name in proc.stderr
    assert "leftover_old.casadi: stale" in proc.stderr


def _need_committed() -> None:
    if not (COMMITTED / emit.MANIFEST).exists():
        pytest.fail("generated/manifest.json is missing: run `make derive`")


def test_untouched_committed_tree_loads() -> None:
    _need_committed()
    gen.clear_cache()
    gen.verify(COMMITTED)
    names = gen.functions(COMMITTED)
    assert names == sorted([s.name for s in registry.all_specs()]
                           + [c.name for c in registry.all_composed()])  # type: ignore[attr-defined]
    for name in names:
        f = gen.load(name, COMMITTED)
        assert f.name() == name
        info = gen.describe(name, COMMITTED)
        assert [p.name for p in info.inputs] == [f.name_in(i) for i in range(f.n_in())]


def test_untouched_toy_tree_loads(toy_dir: Path) -> None:
    gen.clear_cache()
    gen.verify(toy_dir)
    assert gen.functions(toy_dir) == ["toy_law", "toy_ratio"]
    f = gen.load("toy_ratio", toy_dir)
    assert float(f([0.5, 1.0], [1.0])[0][0]) == pytest.approx(2.0)
    assert gen.load("toy_ratio", toy_dir) is f  # cached
    info = gen.describe("toy_law", toy_dir)
    assert info.equations == ("T1",)
    assert info.docline.startswith("Toy law")
    assert info.input("q").units == ("m", "m")


def test_flipped_byte_raises_naming_file_and_cause(toy_dir: Path, tmp_path: Path) -> None:
    d = _copy(toy_dir, tmp_path / "g")
    victim = d / "toy_law.casadi"
    data = bytearray(victim.read_bytes())
    data[len(data) // 2] ^= 0x01
    victim.write_bytes(bytes(data))
    with pytest.raises(StaleGeneratedError) as info:
        gen.load("toy_law", d)
    msg = str(info.value)
    assert "toy_law.casadi" in msg and "hash mismatch" in msg and "make derive" in msg
    assert info.value.cause == "hash mismatch"
    gen.load("toy_ratio", d)  # the untouched neighbour still loads
    kinds = {(f.path, f.kind) for f in emit.compare_dirs(d, toy_dir)}
    assert ("toy_law.casadi", "edited") in kinds


def test_missing_file_raises(toy_dir: Path, tmp_path: Path) -> None:
    d = _copy(toy_dir, tmp_path / "g")
    (d / "toy_ratio.casadi").unlink()
    with pytest.raises(StaleGeneratedError, match=r"toy_ratio\.casadi.*missing file.*make derive"):
        gen.load("toy_ratio", d)


def test_missing_manifest_raises(toy_dir: Path, tmp_path: Path) -> None:
    d = _copy(toy_dir, tmp_path / "g")
    (d / "manifest.json").unlink()
    with pytest.raises(StaleGeneratedError, match=r"manifest\.json.*manifest missing.*make derive"):
        gen.load("toy_ratio", d)


def test_env_var_overrides_location(toy_dir: Path, monkeypatch: pytest.MonkeyPatch,
                                    tmp_path: Path) -> None:
    monkeypatch.setenv(gen.ENV_VAR, str(toy_dir))
    assert gen.generated_dir() == toy_dir.resolve()
    monkeypatch.setenv(gen.ENV_VAR, str(tmp_path / "nowhere"))
    with pytest.raises(StaleGeneratedError, match="manifest missing"):
        gen.generated_dir()


def test_faked_casadi_version_raises_naming_both(toy_dir: Path, tmp_path: Path) -> None:
    d = _copy(toy_dir, tmp_path / "g")
    m = json.loads((d / "manifest.json").read_text())
    m["tools"]["casadi"] = "3.1.4"
    gen.seal(m)  # as if sealed by a derive run with another casadi
    (d / "manifest.json").write_text(json.dumps(m, indent=2, sort_keys=True))
    with pytest.raises(StaleGeneratedError) as info:
        gen.load("toy_law", d)
    msg = str(info.value)
    assert "3.1.4" in msg and ca.__version__ in msg and "make derive" in msg
    assert info.value.cause == "casadi version"


def test_unknown_function_raises(toy_dir: Path) -> None:
    with pytest.raises(UnknownFunctionError, match="unknown function 'toy_nope'"):
        gen.load("toy_nope", toy_dir)


def test_regeneration_is_byte_identical(toy_dir: Path, tmp_path: Path) -> None:
    again = tmp_path / "again"
    emit.emit(toy_specs(), again, paper_check=False)
    assert emit.compare_dirs(toy_dir, again) == []


def test_changed_expression_is_reported_as_math_changed(toy_dir: Path, tmp_path: Path) -> None:
    changed = tmp_path / "changed"
    emit.emit(toy_specs(scale=sp.Integer(2)), changed, paper_check=False)
    findings = emit.compare_dirs(toy_dir, changed)
    kinds = {(f.path, f.kind) for f in findings}
    assert ("toy_ratio.casadi", "math changed") in kinds
    assert ("toy_law.casadi", "math changed") not in kinds
    manifest_diff = next(f for f in findings if f.kind == "manifest")
    assert "functions.toy_ratio.expr_sha256" in manifest_diff.detail


def test_same_math_other_bytes_is_reported_as_tool_only(toy_dir: Path, tmp_path: Path) -> None:
    d = _copy(toy_dir, tmp_path / "g")
    f = ca.Function.load(str(toy_dir / "toy_ratio.casadi"))
    q, p = ca.SX.sym("q", 2), ca.SX.sym("p", 1)
    same_math = ca.Function("toy_ratio", [q, p], [(f(q, p) * 2) / 2], ["q", "p"], ["r"])
    same_math.save(str(d / "toy_ratio.casadi"))  # x*2/2 is exact in binary floating point
    m = json.loads((d / "manifest.json").read_text())  # as if committed by another tool
    m["functions"]["toy_ratio"]["sha256"] = emit.sha256_file(d / "toy_ratio.casadi")
    gen.seal(m)
    (d / "manifest.json").write_text(json.dumps(m, indent=2, sort_keys=True))
    assert (d / "toy_ratio.casadi").read_bytes() != (toy_dir / "toy_ratio.casadi").read_bytes()
    findings = emit.compare_dirs(d, toy_dir)
    assert [(f.path, f.kind) for f in findings if f.path.endswith(".casadi")] == [
        ("toy_ratio.casadi", "tool only")]


def test_changed_registry_expression_vs_committed_is_math_changed(tmp_path: Path) -> None:
    _need_committed()
    specs = registry.all_specs()
    if not specs:
        pytest.fail("registry is empty")
    spec = specs[0]
    out0 = spec.outputs[0]
    bumped = Port(out0.name, (out0.entries[0] + sp.Rational(1, 3),) + out0.entries[1:],
                  out0.labels, out0.units)
    mutated = FunctionSpec(spec.name, spec.inputs, (bumped,) + spec.outputs[1:], spec.equations,
                           spec.derive_fn, spec.notes, spec.tags, spec.domain)
    fresh = tmp_path / "fresh"
    emit.emit([mutated if s.name == spec.name else s for s in specs], fresh, paper_check=False)
    findings = emit.compare_dirs(COMMITTED, fresh)
    assert (f"{spec.name}.casadi", "math changed") in {(f.path, f.kind) for f in findings}


def test_sync_removes_stale_files(tmp_path: Path) -> None:
    from derive.__main__ import sync_dir

    src, dst = tmp_path / "src", tmp_path / "dst"
    (src / "c").mkdir(parents=True)
    (src / "a_b.casadi").write_bytes(b"new")
    (src / "c" / "x.c").write_bytes(b"c")
    (dst / "old").mkdir(parents=True)
    (dst / "a_b.casadi").write_bytes(b"old")
    (dst / "gone_f.casadi").write_bytes(b"stale")
    (dst / "old" / "y.h").write_bytes(b"stale")
    sync_dir(src, dst)
    assert sorted(p.relative_to(dst).as_posix() for p in dst.rglob("*")) == [
        "a_b.casadi", "c", "c/x.c"]
    assert (dst / "a_b.casadi").read_bytes() == b"new"


def test_invalid_manifest_raises(toy_dir: Path, tmp_path: Path) -> None:
    d = _copy(toy_dir, tmp_path / "g")
    (d / "manifest.json").write_text("{not json")
    with pytest.raises(StaleGeneratedError, match=r"manifest invalid.*make derive"):
        gen.functions(d)
    m = json.loads((toy_dir / "manifest.json").read_text())
    del m["functions"]["toy_law"]["sha256"]
    (d / "manifest.json").write_text(json.dumps(m))
    gen.clear_cache()
    with pytest.raises(StaleGeneratedError, match=r"toy_law.*sha256"):
        gen.load("toy_ratio", d)
