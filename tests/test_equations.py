"""Issue 12 item 4: the equation index, and one test per key equation.

Each ``test_eqN_...`` evaluates the emitted artifact containing Eq. N at seeded points
and holds it against the derivation (the derive function cited for Eq. N, through its
SymPy expressions, lambdified); several also check an identity of the equation on the
artifact's own outputs. ``slipwmr describe --eq N`` lists these tests by their names.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from derive import emit, registry
from slipwmr import equations as eqx
from slipwmr import generated as gen
from slipwmr.errors import StaleGeneratedError, UnknownFunctionError

REPO = Path(__file__).resolve().parent.parent
COMMITTED = REPO / "generated"
SEED = 20261215


def _spec(name: str):  # type: ignore[no-untyped-def]
    return next(s for s in registry.all_specs() if s.name == name)


def _points(name: str, n: int = 12, seed: int = SEED) -> list[list[np.ndarray]]:
    f = gen.load(name)
    e = gen.manifest()["functions"][name]
    positive = {p["name"]: p.get("positive", []) for p in e["inputs"]}
    symbols = {p["name"]: p.get("symbols", []) for p in e["inputs"]}
    return emit.sample_points(f, n, seed, e.get("domain"), positive, symbols)


def _outputs(name: str, args: list[np.ndarray]) -> dict[str, float]:
    """The artifact's outputs at ``args``, by label."""
    f = gen.load(name)
    res = f.call([np.asarray(a, float) for a in args])
    info = gen.describe(name)
    out: dict[str, float] = {}
    for p, r in zip(info.outputs, res, strict=True):
        out.update(dict(zip(p.labels, np.asarray(r.full()).ravel(), strict=True)))
    return out


def _inputs(name: str, args: list[np.ndarray]) -> dict[str, float]:
    info = gen.describe(name)
    out: dict[str, float] = {}
    for p, a in zip(info.inputs, args, strict=True):
        out.update(dict(zip(p.labels, np.asarray(a, float).ravel(), strict=True)))
    return out


def agrees_with_derivation(name: str, n: int = 12) -> int:
    """Artifact ``name`` equals its spec's SymPy expressions at seeded points; return #points."""
    spec = _spec(name)
    syms = [s for p in spec.inputs for s in p.entries]
    exprs = [e for p in spec.outputs for e in p.entries]
    ref = sp.lambdify(syms, exprs, modules="numpy", cse=True)
    used = 0
    for args in _points(name, n):
        flat = np.concatenate([np.ravel(a) for a in args])
        with np.errstate(all="ignore"):
            want = np.array(ref(*flat), dtype=float).ravel()
        if not np.all(np.isfinite(want)):
            continue
        got = np.concatenate([np.asarray(r.full()).ravel()
                              for r in gen.load(name).call([np.asarray(a) for a in args])])
        scale = max(1.0, float(np.max(np.abs(want))))
        assert np.max(np.abs(got - want)) <= 1e-9 * scale, (name, args, got, want)
        used += 1
    assert used >= n // 2, f"{name}: only {used} finite points"
    return used


# --- one test per key equation ---------------------------------------------------------


def test_eq1b_eq2_eq6_full_plant_rhs() -> None:
    """Eqs. 1b, 2, 6: the full plant (wheel spin, slip, Magic Formula) as emitted."""
    agrees_with_derivation("model_full_rhs")


def test_eq2_eq6_full_plant_forces() -> None:
    """Eqs. 2, 6: slip ratios, slip angle and Magic Formula forces of the full plant."""
    agrees_with_derivation("model_full_forces")


def test_eq6_tyre_curves() -> None:
    agrees_with_derivation("turning_tyre")


def test_eq8_linear_traction_design_forces() -> None:
    agrees_with_derivation("model_design_forces")


def test_eq9_pure_rolling() -> None:
    agrees_with_derivation("model_pure_rolling")
    for args in _points("model_pure_rolling"):
        i, o = _inputs("model_pure_rolling", args), _outputs("model_pure_rolling", args)
        assert o["v"] == pytest.approx(i["r"] * (i["th1_dot"] + i["th2_dot"]) / 2, rel=1e-12)


def test_eq10_eq11_design_plant_rhs() -> None:
    agrees_with_derivation("model_design_rhs")
    for args in _points("model_design_rhs"):
        i, o = _inputs("model_design_rhs", args), _outputs("model_design_rhs", args)
        assert o["phi_dot"] == pytest.approx((i["v1"] - i["v2"]) / (2 * i["b"]), rel=1e-12)


def test_eq12_z_coordinates_round_trip() -> None:
    agrees_with_derivation("regulation_z")
    for args in _points("regulation_z"):
        z = _outputs("regulation_z", args)
        assert z["z3"] == pytest.approx(_inputs("regulation_z", args)["phi"], abs=1e-15)
        back = gen.load("regulation_state")(np.array(list(z.values())), args[1])
        np.testing.assert_allclose(np.ravel(back.full()), args[0], rtol=1e-9, atol=1e-12)


def test_eq13_eq20_zdot() -> None:
    """Eqs. 13-20: z-dynamics along the design plant."""
    agrees_with_derivation("regulation_zdot")


def test_eq25_sigma_process() -> None:
    agrees_with_derivation("regulation_sigma")
    for args in _points("regulation_sigma"):
        sig = _outputs("regulation_sigma", args)
        z = _outputs("regulation_z", args)
        assert sig["y1"] == pytest.approx(z["z3"], rel=1e-12)
        assert sig["x3"] == pytest.approx(z["z1"] / z["z3"], rel=1e-9)


def test_eq40_41_46_47_control_law() -> None:
    """Eqs. 40-41, 46-47: the regulation law; u1 + u2 = -K w1 + s1, u1 - u2 = -L w2 + s2."""
    agrees_with_derivation("regulation_control_derived", n=8)
    for args in _points("regulation_control_derived", n=8):
        i, d = _inputs("regulation_control_derived", args), _outputs(
            "regulation_control_derived", args)
        scale = max(1.0, abs(d["s1"]), abs(d["s2"]), abs(i["K"] * d["w1"]))
        assert d["u1"] + d["u2"] == pytest.approx(-i["K"] * d["w1"] + d["s1"], abs=1e-9 * scale)
        assert d["u1"] - d["u2"] == pytest.approx(-i["L"] * d["w2"] + d["s2"], abs=1e-9 * scale)


def test_eq48_51_errors_w() -> None:
    """Eqs. 48-51: the errors w1, w2 equal the control law's diagnostics."""
    agrees_with_derivation("regulation_w")
    for args in _points("regulation_w", n=6):
        w = _outputs("regulation_w", args)
        d = _outputs("regulation_control_derived", args)
        assert w["w1"] == pytest.approx(d["w1"], rel=1e-9, abs=1e-12)
        assert w["w2"] == pytest.approx(d["w2"], rel=1e-9, abs=1e-12)


def test_eq54_56_59_64_65_66_turning_laws() -> None:
    agrees_with_derivation("turning_laws")


def test_eq56_69_70_73_controller_dynamics() -> None:
    agrees_with_derivation("turning_controller_dynamics")


def test_eq68_zeta() -> None:
    agrees_with_derivation("observer_zeta")


# --- the index --------------------------------------------------------------------------


def test_find_equation_47_names_all_five_and_they_exist() -> None:
    info = eqx.find_equation("Eq. 47")
    assert info.label == "47"
    assert info.derived_in
    for site in info.derived_in:
        line = (REPO / site.file).read_text().splitlines()[site.line - 1]
        assert line.lstrip().startswith("def " + site.name.rsplit(".", 1)[-1]), (site, line)
    assert any(s.name == "derive.regulation.control_state" for s in info.derived_in)
    assert [p["verdict"] for p in info.paper_check] and all(
        p["verdict"] in ("holds", "differs", "inconsistent") for p in info.paper_check)
    names = set(gen.functions())
    assert set(info.artifacts) >= {"regulation_control_derived"} and set(info.artifacts) <= names
    assert info.runtime_uses
    for site in info.runtime_uses:
        assert (REPO / site.file).read_text().splitlines()[site.line - 1].strip()
    assert any(s.name == "test_eq40_41_46_47_control_law" and s.note == "named after it"
               for s in info.tests)


def test_runtime_use_of_an_explicit_name_is_found() -> None:
    info = eqx.find_equation("6")
    assert any(s.file == "slipwmr/turning.py" and "turning_tyre" in s.note
               for s in info.runtime_uses)


def test_hidden_f_string_names_are_reported_not_dropped(tmp_path: Path) -> None:
    src = 'def f(law):\n    return load(f"regulation_control_{law}")\n'
    import ast

    pat = ["".join(v.value if isinstance(v, ast.Constant) else "*" for v in n.values)
           for n in ast.walk(ast.parse(src)) if isinstance(n, ast.JoinedStr)]
    assert pat == ["regulation_control_*"]
    for site in eqx.find_equation("47").runtime_uses:
        text = (REPO / site.file).read_text().splitlines()[site.line - 1]
        assert ("hidden" in site.note) == ('f"' in text or "f'" in text), (site, text)


def test_f_string_dict_keys_are_not_uses() -> None:
    """``runs[f"regulation_{world}"]`` (world/report.py) looks up a table entry; it built no
    emitted name and was listed as a hidden use of Eq. 47's four laws."""
    sites = eqx.find_equation("47").runtime_uses
    assert sites and not [s for s in sites if s.file == "slipwmr/world/report.py"], sites
    pats = {(f, k, pat) for f, _, _, k, pat in eqx._runtime_names()}
    assert ("slipwmr/estimation.py", "f", "estimation_update_*") in pats  # a load(f"...") stays
    assert not [p for p in pats if p[0] == "slipwmr/world/report.py" and p[1] == "f"]


def test_labels_are_single_numbers_and_ranges_refused() -> None:
    labels = eqx.equation_labels()
    assert "46" in labels and "47" in labels and not [x for x in labels if "-" in x]
    assert eqx.normalize("(47)") == eqx.normalize("eq. 47") == "47"
    with pytest.raises(UnknownFunctionError):
        eqx.find_equation("46-47")
    with pytest.raises(UnknownFunctionError, match="unknown equation"):
        eqx.find_equation("999")


def test_named_labels_parse_test_names() -> None:
    assert eqx.named_labels("test_eq46_47_law") == ["46", "47"]
    assert eqx.named_labels("test_eq10_eq11_rhs") == ["10", "11"]
    assert eqx.named_labels("test_eq1b_spin") == ["1b"]
    assert eqx.named_labels("test_sweep_of_3_runs") == []


def test_index_is_verified_and_works_without_tests(tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    d = tmp_path / "g"
    shutil.copytree(COMMITTED, d)
    gen.clear_cache()
    monkeypatch.setattr(eqx, "_TESTS_DIR", tmp_path / "no_tests")  # as in an installed wheel
    info = eqx.find_equation("47", d)
    assert not info.tests_available and info.tests == ()
    assert "tests/ not present" in str(info)
    data = json.loads((d / eqx.FILE).read_text())
    data["equations"]["47"]["artifacts"] = []
    (d / eqx.FILE).write_text(json.dumps(data))
    with pytest.raises(StaleGeneratedError, match="equations.json.*hash mismatch"):
        eqx.find_equation("47", d)
    (d / eqx.FILE).unlink()
    with pytest.raises(StaleGeneratedError, match="missing file"):
        eqx.find_equation("47", d)
    gen.clear_cache()


def test_cli_describe_eq_47() -> None:
    r = subprocess.run([sys.executable, "-m", "slipwmr.cli", "describe", "--eq", "47"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    for part in ("derived in", "derive/regulation.py:", "paper check", "holds",
                 "artifacts", "regulation_control_derived", "runtime uses",
                 "slipwmr/regulation.py:", "tests", "test_eq40_41_46_47_control_law"):
        assert part in r.stdout, (part, r.stdout)
    bad = subprocess.run([sys.executable, "-m", "slipwmr.cli", "describe", "--eq", "999"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "unknown equation" in bad.stderr


def test_runtime_use_through_a_table_of_names_is_found() -> None:
    """Eq. 59's controller is reached through ``CONTROLLERS[controller]`` in turning.py."""
    uses = eqx.find_equation("59").runtime_uses
    via = [s for s in uses if s.note.startswith("via CONTROLLERS")]
    assert via and all(s.file == "slipwmr/turning.py" for s in via)
    assert any("from_generated" in (REPO / s.file).read_text().splitlines()[s.line - 1]
               for s in via)
