"""Issue 12, item 7: the report is organised for a reader, and its verdicts are computed.

Fast tests build reports from given metrics (the builders) and small image files
(the layout); the slow ones read one ``slipwmr reproduce`` run
(``tests/reproduced_once.py``).
"""

from __future__ import annotations

import ast
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from reproduced_once import reproduced

from slipwmr import report as R

ROOT = Path(__file__).resolve().parents[1]


def _reach(err: float = 1e-4) -> dict[str, object]:
    return {"diverged": False, "final_position_error_m": err, "final_heading_error_rad": err,
            "phi_monotone": True, "max_wheel_speed_rad_s": 3.0}


# --- verdicts are computed from the metrics -------------------------------------------


@pytest.mark.parametrize("paper, ours, verdict", [
    (_reach(), _reach(), R.HOLDS),
    ({"diverged": True, "diverged_at_s": 0.4}, _reach(), R.CORRECTED),
    ({"diverged": True, "diverged_at_s": 0.4}, _reach(0.1), R.FAILS),
])
def test_regulation_verdicts_follow_the_metrics(paper: dict[str, object],
                                                ours: dict[str, object], verdict: str) -> None:
    rows = R.regulation_claims({"paper": paper, "corrected": ours}, "corrected")
    assert rows[0].verdict == verdict
    assert {r.part for r in rows} == {"regulation"}
    assert "regulation/paper/fig03_trajectory.png" in rows[0].figures
    assert "regulation/corrected/fig03_trajectory.png" in rows[0].figures
    assert f"regulation/corrected/{R.ANIM_REGULATION}" in rows[0].figures


def test_turning_verdicts_follow_the_metrics() -> None:
    main = {"f3_steady_over_peak": 0.99, "steady_radius_m": 1.37, "radius_limit_m": 1.36,
            "observer_rms_error_N": 0.3, "f3_peak_N": 50.0, "speed_rms_error_m_s": 1e-4,
            "speed_m_s": 2.0}
    printed = {"diverged": None, "speed_rms_error_m_s": 1.6}
    rows = R.turning_claims(main, [{"meets_bars": True}, {"meets_bars": False}], printed)
    assert [r.verdict for r in rows] == [R.CORRECTED, R.HOLDS, R.CORRECTED, R.FAILS]
    wide = R.turning_claims({**main, "steady_radius_m": 2.0}, None, printed)
    assert wide[0].verdict == R.FAILS  # radius 47 % off the limit
    assert f"turning/{R.ANIM_TURNING}" in rows[0].figures
    assert rows[1].figures == ("turning/fig10_lateral_force.png",)


# --- layout: claims with their figures, further figures, index ----------------------------


def _png(path: Path, seed: int) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    Image.fromarray(rng.integers(0, 255, (20, 30, 3), dtype=np.uint8)).save(path)
    return path


def _layout_case(tmp_path: Path) -> tuple[list[R.Claim], list[Path]]:
    figs = [_png(tmp_path / "regulation/paper/fig03_trajectory.png", 0),
            _png(tmp_path / "regulation/paper/fig05_lateral_slip.png", 1),
            _png(tmp_path / "turning/fig10_lateral_force.png", 2),
            _png(tmp_path / "world/fig_new_thing.png", 3)]
    rows = [
        R.Claim("first claim", "3.1", "measured 1", R.HOLDS, "m.json", "regulation",
                ("regulation/paper/fig03_trajectory.png", "regulation/paper/missing.png")),
        R.Claim("second claim, on |F3|", "3.2", "measured 2", R.FAILS, "t.json", "turning",
                ("turning/fig10_lateral_force.png",)),
        R.Claim("third claim", "3.2", "measured 3", R.CORRECTED, "t.json", "turning",
                ("turning/fig10_lateral_force.png",)),
        R.Claim("a new part's claim", "ours", "measured 4", R.HOLDS, "w.json", "new part"),
    ]
    return rows, figs


def test_layout_places_every_figure_once_in_the_index(tmp_path: Path) -> None:
    rows, figs = _layout_case(tmp_path)
    (tmp_path / ".hidden.png").write_bytes(b"")  # e.g. a temporary file: not a figure
    assert R.figure_files(tmp_path) == sorted(figs)
    (tmp_path / ".hidden.png").unlink()
    errata = [{"eq": "2", "quantity": "sr", "verdict": "differs", "consequence": "sign"}]
    md_path, html_path = R.write(tmp_path, rows, figs, errata)
    md, page = md_path.read_text(), html_path.read_text()
    # verdict summary first, then the parts in PARTS order, a new part appended, the index
    heads = re.findall(r"^## (.*)$", md, flags=re.M)
    assert heads == ["Verdicts at a glance", "1. Regulation to a point (Sec. 3.1, 4.1)",
                     "2. Turning at the friction limit (Sec. 3.2, 4.2)", "3. new part",
                     "4. Other results", "Index of figures"]
    # claim numbers are part.claim; each claim lists its verdict
    for n, c in (("1.1", rows[0]), ("2.1", rows[1]), ("2.2", rows[2]), ("3.1", rows[3])):
        assert f"### {n} {c.claim}" in md and f"id='claim-{n}'" in page
    # table cells escape "|"
    assert "| [2.1](#claim-2.1) | second claim, on \\|F3\\| | 3.2 | **fails** |" in md
    # the figure cited by two claims has one number and is drawn beside both
    assert md.count("![Figure 4: fig10_lateral_force](turning/fig10_lateral_force.png)") == 2
    assert page.count("id='figure-4'") == 1
    # a cited file that does not exist is said so, not silently dropped
    assert "regulation/paper/missing.png) was not written by this run" in md
    # uncited figures go under their part's "Further figures"; unknown folders under Other
    reg = md.split("\n## 1. ")[1].split("\n## 2. ")[0]
    assert "Further figures of this part" in reg and "fig05_lateral_slip.png" in reg
    other = md.split("\n## 4. Other results")[1].split("\n## Index")[0]
    assert "world/fig_new_thing.png" in other and "no caption: add one" in other
    # the index lists each figure once, with the paper's figure number where there is one
    index = md.split("## Index of figures")[1]
    rels = re.findall(r"`([^`]+)`", index)
    assert sorted(rels) == sorted({*(f.relative_to(tmp_path).as_posix() for f in figs),
                                   "regulation/paper/missing.png"})
    assert "| Fig. 3 | claim 1.1 |" in index and "| Fig. 10 | claim 2.1, claim 2.2 |" in index
    # captions say what to look at and the paper's figure
    assert "Look at: where each path ends" in md and "the paper's Fig. 3" in md
    # html: images embedded, verdict classes distinguish the three verdicts
    assert page.count("src='data:image/png;base64,") == 5
    assert "claim v-holds-only-after-correction" in page and "claim v-fails" in page
    assert "<b>Eq. 2</b>" not in page  # no paper-check claim, so no paper-check part
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_every_figure_kind_has_a_caption() -> None:
    from slipwmr import plots_regulation

    stems = {Path(f).stem for f in plots_regulation.FIGURES}
    src = (ROOT / "slipwmr" / "plots_turning.py").read_text()
    stems |= set(re.findall(r"def (fig\d+\w*)\(", src))
    stems |= {Path(R.ANIM_REGULATION).stem, Path(R.ANIM_TURNING).stem}
    assert stems - set(R.CAPTIONS) == set()
    for stem, info in R.CAPTIONS.items():
        assert info.title and info.look_at, stem
        m = re.match(r"fig(\d+)_", stem)
        if info.paper_fig is not None:
            assert m is not None and info.paper_fig == f"Fig. {int(m[1])}", stem


def test_plots_turning_does_not_import_turning() -> None:
    tree = ast.parse((ROOT / "slipwmr" / "plots_turning.py").read_text())
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            imported.add(node.module)
            imported |= {f"{node.module}.{a.name}" for a in node.names}
        elif isinstance(node, ast.Import):
            imported |= {a.name for a in node.names}
    assert not any(m.startswith("slipwmr.turning") for m in imported), imported
    code = ("import sys, slipwmr.plots_turning; "
            "assert 'slipwmr.turning' not in sys.modules, 'plots_turning imported turning'")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


# --- the reproduce report -----------------------------------------------------------------


@pytest.fixture(scope="module")
def rep(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return reproduced(tmp_path_factory)


@pytest.mark.slow
def test_reproduce_writes_two_animations_of_50_frames(rep: Path) -> None:
    for rel in (f"regulation/corrected/{R.ANIM_REGULATION}", f"turning/{R.ANIM_TURNING}"):
        with Image.open(rep / rel) as im:
            assert im.format == "GIF" and im.n_frames >= 50, rel
            im.seek(0)
            first = np.asarray(im.convert("RGB"), dtype=float)
            im.seek(im.n_frames - 1)
            last = np.asarray(im.convert("RGB"), dtype=float)
        assert first.std() > 10 and np.mean(np.any(first != last, axis=2)) > 0.002, rel
    timings = json.loads((rep / "timings.json").read_text())
    assert any(k.startswith("animations") for k in timings)


@pytest.mark.slow
def test_reproduce_report_cites_every_figure_and_embeds_it(rep: Path) -> None:
    md, page = (rep / "report.md").read_text(), (rep / "report.html").read_text()
    files = sorted(p.relative_to(rep).as_posix() for p in rep.rglob("*")
                   if p.suffix in (".png", ".gif"))
    index = md.split("## Index of figures")[1]
    assert sorted(re.findall(r"`([^`]+)`", index)) == files
    assert "was not written by this run" not in md
    claims = json.loads((rep / "claims.json").read_text())
    for c in claims:
        for rel in c["figures"]:
            assert (rep / rel).is_file(), rel
    # each claim of the paper's figures has them beside it
    cited = {rel for c in claims for rel in c["figures"]}
    assert {"regulation/corrected/fig03_trajectory.png", "turning/fig08_trajectory.png",
            "turning/fig10_lateral_force.png", f"turning/{R.ANIM_TURNING}"} <= cited
    # every image of the index is embedded once or more in the HTML
    assert page.count("<img ") >= len(files)
    assert page.count("src='data:image/gif;base64,") == 2


@pytest.mark.slow
def test_reproduce_verdicts_are_recomputed_from_the_files(rep: Path) -> None:
    """The verdicts in claims.json and report.md follow from the files on disk."""
    items = json.loads((ROOT / "generated" / "paper_check.json").read_text())
    by_law = {p.parent.name: json.loads(p.read_text())
              for p in sorted((rep / "regulation").glob("*/metrics.json"))}
    main = json.loads((rep / "turning" / "metrics.json").read_text())
    grid = json.loads((rep / "turning" / "grid.json").read_text())
    for g in grid:
        g["meets_bars"] = all(g["bars"].values())
    printed = json.loads((rep / "turning" / "speed_law_paper" / "metrics.json").read_text())
    phases = json.loads((rep / "regulation" / "phases.json").read_text())
    rows = [*R.paper_check_claim(items), *R.regulation_claims(by_law, "corrected"),
            *R.phase_claims(phases["long_run"], phases["small_heading"]),
            *R.turning_claims(main, grid, printed),
            *R.robot_world_claims(json.loads((rep / "robot_world" / "summary.json").read_text()))]
    claims = json.loads((rep / "claims.json").read_text())
    assert [(c["claim"], c["verdict"]) for c in claims] == [(r.claim, r.verdict) for r in rows]
    md = (rep / "report.md").read_text()
    for r in rows:
        assert f"| {R._cell(r.claim)} | {R._cell(r.section)} | **{r.verdict}** |" in md
        assert f"- **verdict: {r.verdict}**" in md
    # what the paper's Sec. 4 runs give today (the report must not hide a change)
    verdicts = {c["claim"]: c["verdict"] for c in claims}
    assert verdicts["The lateral-traction observer tracks the actual force"] == R.HOLDS
    assert (verdicts["The σ-process law drives the robot from [-2, -1, π/2] at rest to the "
                     "origin"] == R.CORRECTED)


# --- issue 16: "Is slip-aware control worth it?" ----------------------------------------


def _comparison_doc() -> dict[str, object]:
    from slipwmr import compare

    def s(rate: float, settle: float | None) -> dict[str, object]:
        return {"success_rate": rate, "median_settle_s": settle, "tasks": 4,
                "median_settle_over_optimal": None, "median_peak_wheel_speed_rad_s": 5.0,
                "median_energy_rad2_s": 10.0}

    summaries = {"ideal": {"nominal": {"corrected": s(1.0, 10.0), "baseline": s(1.0, 30.0)},
                           "low": {"corrected": s(0.5, 10.0), "baseline": s(1.0, 30.0)}},
                 "robot": {"nominal": {"corrected": s(0.0, None), "baseline": s(1.0, 40.0)}}}
    worlds = {}
    for w, summ in summaries.items():
        worlds[w] = {"description": w, "train": [1], "test": [1, 2],
                     "contenders": {"corrected": {"gains": {}, "slip_aware": True},
                                    "baseline": {"gains": {}, "slip_aware": False}},
                     "optimal": [{"t_opt_s": 1.3}, {"t_opt_s": None}],
                     "lower_bound_violations": [] if w == "ideal" else [{"law": "baseline"}],
                     "summary": summ, "verdicts": compare.verdicts(summ)}
    return {"mode": "full", "bounds": {"w_max": 60.0, "tau_max": 8.0},
            "procedure": compare.PROCEDURE, "worlds": worlds}


def test_comparison_verdicts_follow_the_numbers() -> None:
    from slipwmr import compare

    doc = _comparison_doc()
    rows = R.comparison_claims(doc)
    worth = [r for r in rows if "worth it" in r.claim]
    assert [r.verdict for r in worth] == [R.HOLDS, R.FAILS, R.FAILS]
    assert {r.part for r in rows} == {"comparison"}
    assert worth[0].figures == ("comparison/compare.png",)
    # the verdict is recomputed from the recorded numbers by the stated rule
    for v in compare.verdict_rows(doc):
        a, b = v["median_settle_s"][v["law"]], v["median_settle_s"][compare.BASELINE]
        faster = (b is None and a is not None) or (
            a is not None and b is not None and a <= compare.SPEEDUP_RULE * b)
        rate_ok = v["success_rate"][v["law"]] >= v["success_rate"][compare.BASELINE]
        assert v["worth_it"] is (rate_ok and faster)
    bound = [r for r in rows if "lower bound" in r.claim]
    assert [r.verdict for r in bound] == [R.HOLDS, R.FAILS]  # the robot world's violation
    table = "\n".join(R.comparison_table(doc))
    assert table.startswith("## Is slip-aware control worth it?")
    assert "| ideal | nominal | corrected | 100% / 100% | 10 / 30 | yes |" in table
    assert "| robot | nominal | corrected | 0% / 100% | - / 40 | no |" in table
