"""Issue 11 items 9-12: the manifest's metadata, the paper check and derive/ are covered.

Each test tampers a copy of the committed ``generated/`` the way a careless user would
(swap two labels, edit a verdict, delete a file, edit derive/ without regenerating) and
asserts the refusal names what changed.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from slipwmr import generated as gen
from slipwmr.errors import StaleGeneratedError, UnknownFunctionError

REPO = Path(__file__).resolve().parent.parent
COMMITTED = REPO / "generated"


@pytest.fixture()
def copy(tmp_path: Path) -> Path:
    d = tmp_path / "g"
    shutil.copytree(COMMITTED, d)
    gen.clear_cache()
    yield d
    gen.clear_cache()


def _edit_manifest(d: Path, edit: object) -> None:
    m = json.loads((d / "manifest.json").read_text())
    edit(m)  # type: ignore[operator]
    (d / "manifest.json").write_text(json.dumps(m, indent=2, sort_keys=True))


def _swap_m_and_I(m: dict) -> None:
    """The issue's edit, on the function the reproduction loaded (model_full_rhs)."""
    for e in (m["functions"]["model_full_rhs"],):
        for p in e["inputs"]:
            lab = p["labels"]
            if "m" in lab and "I" in lab:
                i, j = lab.index("m"), lab.index("I")
                lab[i], lab[j] = lab[j], lab[i]


def test_committed_manifest_is_sealed() -> None:
    gen.clear_cache()
    m = gen.manifest(COMMITTED)
    assert m["manifest_sha256"] == gen.digest({k: v for k, v in m.items()
                                               if k != "manifest_sha256"})
    for e in m["functions"].values():
        assert e["meta_sha256"] == gen.metadata_hashes(e)


def test_swapped_labels_of_m_and_I_are_refused_naming_what(copy: Path) -> None:
    _edit_manifest(copy, _swap_m_and_I)
    with pytest.raises(StaleGeneratedError) as info:
        gen.load("model_full_rhs", copy)
    msg = str(info.value)
    assert info.value.cause == "manifest edited"
    assert "model_full_rhs (inputs.p.labels)" in msg and "make derive" in msg


@pytest.mark.parametrize("what, edit", [
    ("inputs.p.units", lambda m: m["functions"]["model_full_rhs"]["inputs"][2]["units"]
     .reverse()),
    ("inputs.order", lambda m: m["functions"]["model_full_rhs"]["inputs"].reverse()),
    ("equations", lambda m: m["functions"]["turning_controller"]["equations"].append("99")),
    ("outputs.xdot.docs", lambda m: m["functions"]["model_full_rhs"]["outputs"][0]["docs"]
     .__setitem__(0, "made up")),
])
def test_each_metadata_field_is_covered(copy: Path, what: str, edit: object) -> None:
    _edit_manifest(copy, edit)
    with pytest.raises(StaleGeneratedError, match=re.escape(what)):
        gen.functions(copy)


def test_resealed_edit_of_a_hash_record_is_still_refused(copy: Path) -> None:
    def edit(m: dict) -> None:
        _swap_m_and_I(m)
        for e in m["functions"].values():  # re-hash the entries but not the whole
            e["meta_sha256"] = gen.metadata_hashes(e)
    _edit_manifest(copy, edit)
    with pytest.raises(StaleGeneratedError, match="manifest as a whole"):
        gen.describe("model_full_rhs", copy)


def test_paper_check_edit_and_deletion_are_refused(copy: Path) -> None:
    items = gen.paper_check(copy)
    assert items and all("verdict" in i for i in items)
    path = copy / "paper_check.json"
    edited = json.loads(path.read_text())
    edited[3]["verdict"] = "holds"
    path.write_text(json.dumps(edited, indent=2, sort_keys=True))
    with pytest.raises(StaleGeneratedError, match=r"paper_check\.json.*hash mismatch"):
        gen.paper_check(copy)
    path.unlink()
    with pytest.raises(StaleGeneratedError, match=r"paper_check\.json.*missing file"):
        gen.paper_check(copy)


def _cli(*args: str, env_dir: Path | None = None) -> subprocess.CompletedProcess[str]:
    import os

    env = dict(os.environ)
    if env_dir is not None:
        env[gen.ENV_VAR] = str(env_dir)
    return subprocess.run([sys.executable, "-m", "slipwmr.cli", *args], capture_output=True,
                          text=True, env=env, timeout=120)


def test_cli_paper_check_exits_4_on_edit_and_deletion(copy: Path) -> None:
    ok = _cli("paper-check", env_dir=copy)
    assert ok.returncode == 0, ok.stderr
    path = copy / "paper_check.json"
    edited = json.loads(path.read_text())
    for it in edited:
        it["verdict"] = "holds"
    path.write_text(json.dumps(edited))
    bad = _cli("paper-check", env_dir=copy)
    assert bad.returncode == 4 and "hash mismatch" in bad.stderr and "hold" not in bad.stdout
    assert "Traceback" not in bad.stderr
    path.unlink()
    gone = _cli("paper-check", env_dir=copy)
    assert gone.returncode == 4 and "missing file" in gone.stderr, gone.stderr
    assert "Traceback" not in gone.stderr


def test_cli_swapped_labels_exit_4(copy: Path) -> None:
    _edit_manifest(copy, _swap_m_and_I)
    r = _cli("describe", "model_full_rhs", env_dir=copy)
    assert r.returncode == 4 and "inputs.p.labels" in r.stderr, r.stderr


def test_describe_bogus_exits_2() -> None:
    with pytest.raises(UnknownFunctionError, match="unknown function 'bogus'"):
        gen.describe("bogus")
    r = _cli("describe", "bogus")
    assert r.returncode == 2, r.stderr
    assert "bogus" in r.stderr and "Traceback" not in r.stderr


def test_edited_derive_source_warns_once_from_a_checkout(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    derive_copy = tmp_path / "derive"
    shutil.copytree(REPO / "derive", derive_copy,
                    ignore=shutil.ignore_patterns("__pycache__"))
    data = gen.manifest(COMMITTED)
    assert gen.stale_derive_sources(data, derive_copy) == []
    with (derive_copy / "model.py").open("a") as fh:
        fh.write("\n# edited without make derive\n")
    monkeypatch.setattr(gen, "_DERIVE_DIR", derive_copy)
    monkeypatch.setattr(gen, "_derive_checked", [])
    gen.clear_cache()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gen.manifest(COMMITTED)
        gen.clear_cache()
        gen.manifest(COMMITTED)  # a second read in the same process says nothing
    stale = [w for w in caught if issubclass(w.category, gen.StaleDeriveWarning)]
    assert len(stale) == 1
    assert "model.py (edited)" in str(stale[0].message)
    assert "make derive" in str(stale[0].message)


def test_no_derive_dir_says_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(gen, "_DERIVE_DIR", tmp_path / "no_derive_here")
    monkeypatch.setattr(gen, "_derive_checked", [])
    gen.clear_cache()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gen.manifest(COMMITTED)
    gen.clear_cache()


def test_checkout_derive_matches_committed_manifest() -> None:
    assert gen.stale_derive_sources(gen.manifest(COMMITTED), REPO / "derive") == [], (
        "derive/ differs from generated/manifest.json: run `make derive`")
