"""The paper check: every typeset item gets its expected verdict, errata match exactly."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from derive import check, paper

ENTRIES = paper.entries()
GENERATED = Path(__file__).resolve().parents[1] / "generated"


@pytest.mark.parametrize("entry", ENTRIES, ids=[f"{e.eq}:{e.quantity[:40]}" for e in ENTRIES])
def test_entry_verdict(entry: paper.Typeset) -> None:
    res = check.check_entry(entry)
    assert res.verdict == entry.expected, res
    assert res.ok, res.difference
    if entry.expected == "holds":
        assert res.proof not in ("", "none (difference is nonzero)")
        assert res.numeric_points >= 5 and res.numeric_max_abs_diff < 1e-9
    else:
        assert entry.erratum is not None and entry.erratum.consequence
        assert res.numeric_max_abs_diff > 1e-9  # the discrepancy is visible in numbers too


def test_every_equation_group_has_a_verdict() -> None:
    """Issue 2's list of equation groups: each has at least one checked item."""
    groups = {"1a", "1b", "2", "3-5", "6", "7", "8", "9", "10", "11", "App.M", "App.Minv"}
    have = {e.eq for e in ENTRIES}
    assert groups <= have, groups - have


def test_committed_report_lists_every_entry() -> None:
    items = json.loads((GENERATED / "paper_check.json").read_text())
    assert [(i["eq"], i["quantity"]) for i in items] == [(paper.eq_label(e.eq), e.quantity)
                                                         for e in ENTRIES]
    assert [tuple(i["equations"]) for i in items] == [paper.expand_eq(e.eq) for e in ENTRIES]
    for it in items:
        assert set(it) >= {"eq", "quantity", "verdict", "difference", "correct_form",
                           "consequence"}
        assert it["verdict"] in ("holds", "differs", "inconsistent")
        assert (it["difference"] == "") == (it["verdict"] == "holds")


def test_one_label_style_single_equation_numbers() -> None:
    assert paper.expand_eq("46-47") == ("46", "47")
    assert paper.expand_eq("13-16") == ("13", "14", "15", "16")
    assert paper.expand_eq("1a") == ("1a",) and paper.expand_eq("App.Minv") == ("App.Minv",)
    assert paper.eq_label("46-47") == "46, 47"
    items = json.loads((GENERATED / "paper_check.json").read_text())
    manifest = json.loads((GENERATED / "manifest.json").read_text())
    labels = [i["eq"] for i in items] + [q for e in manifest["functions"].values()
                                         for q in e["equations"]]
    assert not [lab for lab in labels if "-" in lab], "ranges must be expanded"


def test_paper_does_not_import_regulation() -> None:
    """Data flows one way: derive.regulation reads the printed forms; paper.py names it only."""
    import ast

    src = (Path(paper.__file__)).read_text()
    imported = {n.module for n in ast.walk(ast.parse(src)) if isinstance(n, ast.ImportFrom)}
    names = {a.name for n in ast.walk(ast.parse(src)) if isinstance(n, ast.ImportFrom)
             and n.module == "derive" for a in n.names}
    assert "derive.regulation" not in imported and "regulation" not in names
