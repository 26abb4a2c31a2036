"""Issue 12 item 3: every symbol's unit and meaning reaches the manifest, describe() and C.

The meanings are written once, in ``derive/symbols.py``; these tests follow them to the
manifest (``docs`` parallel to ``labels``), :func:`slipwmr.describe` (``PortInfo.docs``),
``slipwmr describe NAME`` and the comments of the C header.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import sympy as sp

from derive import spec as spec_mod
from derive import symbols as S
from derive import units as U
from slipwmr import generated as gen

REPO = Path(__file__).resolve().parent.parent
HEADER = REPO / "generated" / "c" / "slipwmr_generated.h"
WHEEL_SYMBOLS = ("v1", "v2", "th1_dot", "th2_dot", "tau1", "tau2", "F1", "F2", "sr1", "sr2")


def _infos() -> list[gen.FunctionInfo]:
    gen.clear_cache()
    return [gen.describe(n) for n in gen.functions()]


def test_every_entry_has_a_meaning_parallel_to_its_labels() -> None:
    for info in _infos():
        for p in info.inputs + info.outputs:
            assert len(p.docs) == len(p.labels) == len(p.units) == p.shape[0], (info.name, p)
            empty = [lab for lab, doc in zip(p.labels, p.docs, strict=True) if not doc.strip()]
            assert not empty, f"{info.name}.{p.name}: no meaning for {empty}"


def test_input_meanings_are_the_symbol_table_docs() -> None:
    table = S.all_symbols()
    info = gen.describe("model_full_rhs")
    for p in info.inputs:
        for lab, unit, doc in zip(p.labels, p.units, p.docs, strict=True):
            assert (unit, doc) == (table[lab].unit, table[lab].doc)


def test_angles_are_in_rad_everywhere() -> None:
    expect = {"phi": "rad", "sa": "rad", "z3": "rad", "y1": "rad", "phi_dot": "rad/s",
              "th1_dot": "rad/s", "th2_ddot": "rad/s^2", "zeta": "rad/s", "K3y": "1/rad",
              # the robot world's and the estimator's angles and angular rates too
              "th1": "rad", "q1": "rad", "phi_P": "rad", "phi_m": "rad", "gyro": "rad/s",
              "w_hat1": "rad/s", "w_max": "rad/s", "zeta_hat": "rad/s"}
    seen: dict[str, set[str]] = {}
    for info in _infos():
        for p in info.inputs + info.outputs:
            for lab, unit in zip(p.labels, p.units, strict=True):
                seen.setdefault(lab, set()).add(unit)
    for lab, unit in expect.items():
        assert seen[lab] == {unit}, (lab, seen[lab])


def test_rad_is_dimensionless_in_the_dimensional_analysis() -> None:
    assert U.parse("rad") == U.ONE
    assert U.parse("rad/s") == U.parse("1/s")
    assert U.dim(S.phi + S.sa) == U.ONE
    assert U.dim(S.K3y * S.sa) == U.ONE  # the Magic Formula argument
    assert U.dim(sp.sin(S.phi) * S.v) == U.parse("m/s")
    with pytest.raises(U.DimensionError):
        U.dim(S.phi + S.x0)


def test_wheel_1_is_the_right_wheel_in_the_wheel_docs() -> None:
    for name in WHEEL_SYMBOLS:
        assert "Wheel 1 is the right wheel" in S.info(name).doc, name
    info = gen.describe("model_full_rhs")
    docs = dict(zip(info.input("x").labels, info.input("x").docs, strict=True))
    assert "Wheel 1 is the right wheel" in docs["v1"]


def test_meaning_refuses_unknown_labels_and_wrong_units() -> None:
    with pytest.raises(spec_mod.MeaningError, match="no meaning"):
        spec_mod.port("out", [S.x0 * 2], ["made_up_quantity"], ["m"])
    with pytest.raises(spec_mod.MeaningError, match=r"declared \[m\]"):
        spec_mod.port("out", [S.phi_dot], ["phi_dot"], ["m"])
    p = spec_mod.port("out", [S.phi_dot], ["phi_dot"], ["1/s"])  # same dimension: table wins
    assert p.units == ("rad/s",) and p.docs == (S.info("phi_dot").doc,)


def test_c_header_documents_every_function_entry() -> None:
    text = HEADER.read_text()
    assert "Do NOT modify by hand" in text
    for info in _infos():
        start = text.index(f"/* {info.name}: {info.docline}")
        block = text[start:text.index(f"int {info.name}(const casadi_real** arg", start)]
        assert f"paper equations: {', '.join(info.equations)}" in block
        for p in info.inputs + info.outputs:
            for i, (lab, unit, doc) in enumerate(zip(p.labels, p.units, p.docs, strict=True)):
                assert f"[{i}] {lab} [{unit}]: {doc.replace('*/', '* /')}" in block


def test_cli_describe_prints_units_and_meanings() -> None:
    r = subprocess.run([sys.executable, "-m", "slipwmr.cli", "describe", "model_full_rhs"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "th1_dot [rad/s]: wheel 1 spin rate (Wheel 1 is the right wheel)" in r.stdout
    assert "m [kg]: robot mass" in r.stdout
