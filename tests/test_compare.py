"""Issue 16: the comparison's split, metrics and verdict logic (slipwmr.compare)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from slipwmr import compare


@pytest.mark.parametrize("world", compare.WORLD_NAMES)
def test_training_and_test_tasks_are_disjoint(world: str) -> None:
    size = compare.SIZES["full"][world]
    train, test = compare.split(size["train"], size["test"], world)
    assert len(test) >= 40  # >= 40 test tasks in the full version, in both worlds
    assert not {t.key() for t in train} & {t.key() for t in test}
    assert not {(t.start.x0, t.start.y0, t.start.phi0) for t in train} & {
        (t.start.x0, t.start.y0, t.start.phi0) for t in test}  # not even a shared start
    assert {t.regime for t in test} == set(compare.REGIMES[world])
    assert {t.world for t in train + test} == {world}


def test_regimes_differ_in_slip() -> None:
    ideal, robot = compare.REGIMES["ideal"], compare.REGIMES["robot"]
    assert ideal["low"].alpha < ideal["nominal"].alpha
    assert robot["low"].mu < robot["nominal"].mu
    assert robot["low"].B_lon < robot["nominal"].B_lon


def test_row_metrics_settle_rule() -> None:
    t = np.linspace(0.0, 10.0, 11)
    pos = np.array([1.0, 0.5, 0.2, 0.005, 0.02, 0.005, 0.004, 0.003, 0.002, 0.001, 0.001])
    phi = np.full(11, 0.001)
    w = np.full(11, 2.0)
    m = compare.row_metrics(t, pos, 0 * pos, phi, w, -w, False)
    assert m["success"] and m["settle_time_s"] == 5.0  # the last entry into the box
    assert m["peak_wheel_speed_rad_s"] == 2.0
    assert m["energy_rad2_s"] == pytest.approx(80.0)  # (4 + 4) rad^2/s^2 x 10 s
    assert not compare.row_metrics(t, pos, 0 * pos, phi, w, w, True)["success"]
    phi_off = phi.copy()
    phi_off[-1] = 0.02
    assert compare.row_metrics(t, pos, 0 * pos, phi_off, w, w, False)["settle_time_s"] is None
    wrapped = compare.row_metrics(t, pos, 0 * pos, phi + 2 * np.pi, w, w, False)
    assert wrapped["settle_time_s"] == 5.0  # parked at phi = 2 pi faces the goal's way
    assert wrapped["final_heading_error_rad"] == pytest.approx(0.001)


def _s(rate: float, settle: float | None) -> dict[str, Any]:
    return {"success_rate": rate, "median_settle_s": settle}


@pytest.mark.parametrize(("aware", "base", "worth"), [
    (_s(1.0, 10.0), _s(1.0, 20.0), True),    # as reliable, twice as fast
    (_s(1.0, 19.0), _s(1.0, 20.0), False),   # not 10 % faster
    (_s(0.5, 5.0), _s(1.0, 20.0), False),    # faster but fails more often
    (_s(1.0, 118.6), _s(1.0, 28.3), False),  # the Sec. 4.1 defaults' settle times
    (_s(0.5, 30.0), _s(0.0, None), True),    # the baseline never settles
    (_s(0.0, None), _s(0.0, None), False),   # nobody settles
])
def test_verdict_follows_the_stated_rule(aware: dict[str, Any], base: dict[str, Any],
                                         worth: bool) -> None:
    v = compare.verdicts({"r": {compare.SLIP_AWARE: aware, compare.BASELINE: base}})["r"]
    assert v["slip_aware_worth_it"] is worth
    assert v["median_settle_s"][compare.SLIP_AWARE] == aware["median_settle_s"]
    assert recompute(v) is worth


def recompute(v: dict[str, Any]) -> bool:
    """The rule recomputed from the recorded numbers of one verdict."""
    (law, a), = ((k, x) for k, x in v["median_settle_s"].items() if k != compare.BASELINE)
    b = v["median_settle_s"][compare.BASELINE]
    faster = (b is None and a is not None) or (
        a is not None and b is not None and a <= compare.SPEEDUP_RULE * b)
    rates = v["success_rate"]
    return bool(rates[law] >= rates[compare.BASELINE] and faster)


def test_every_slip_aware_law_gets_its_own_verdict() -> None:
    summ = {compare.SLIP_AWARE: _s(1.0, 30.0), compare.BASELINE: _s(1.0, 20.0),
            "nmpc": _s(1.0, 5.0)}
    v = compare.verdicts({"r": summ}, [compare.SLIP_AWARE, "nmpc"])["r"]
    assert v["slip_aware_worth_it"] is False  # the first law's verdict on top
    assert v["by_law"]["nmpc"]["slip_aware_worth_it"] is True
    assert all(recompute(x) is x["slip_aware_worth_it"] for x in v["by_law"].values())


def test_contenders_are_pluggable() -> None:
    cons = compare.contenders()
    assert {compare.SLIP_AWARE, compare.BASELINE} <= set(cons)
    assert cons[compare.SLIP_AWARE].slip_aware and not cons[compare.BASELINE].slip_aware
    try:
        import slipwmr.nmpc  # noqa: F401
    except ImportError:
        assert "nmpc" not in cons
    else:
        assert cons["nmpc"].slip_aware


def test_an_nmpc_with_the_agreed_signature_plugs_in(monkeypatch: Any) -> None:
    """A stand-in ``slipwmr.nmpc`` with the agreed signature joins and is mapped."""
    import sys
    import types

    calls: list[dict[str, Any]] = []

    def nmpc_regulate(start: Any, setup: Any = None, *, world: str = "ideal",
                      gains: Any = None, t_final: float = 60.0, rate_hz: float = 20.0
                      ) -> dict[str, Any]:
        calls.append({"world": world, "gains": gains, "t_final": t_final, "setup": setup})
        return {"success": True, "settle_time_s": 3.0, "final_pos_err_m": 1e-3,
                "final_phi_err_rad": 1e-3, "peak_wheel_speed_rad_s": 9.0, "energy": 12.0,
                "solve_time_p99_s": 0.01}

    fake = types.ModuleType("slipwmr.nmpc")
    fake.nmpc_regulate = nmpc_regulate  # type: ignore[attr-defined]
    fake.NMPC_GRID = {"q": (1.0, 2.0, 3.0), "r": (0.1, 0.2, 0.3)}  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "slipwmr.nmpc", fake)
    c = compare.contenders()["nmpc"]
    assert c.slip_aware and dict(c.grid) == fake.NMPC_GRID  # type: ignore[attr-defined]
    train, _ = compare.split(1, 1)
    tuned = compare.tune(c, "ideal", train, 60.0, 0.0)
    assert len(tuned["grid"]) == 9 and tuned["grid"][0]["success_rate"] == 1.0
    row = c.run("robot", [compare.Task(train[0].start, "nominal", "robot")],
                tuned["gains"], 150.0)[0]
    assert row["settle_time_s"] == 3.0 and row["energy_rad2_s"] == 12.0
    assert row["regime_applied"] is False  # no robot_cfg argument in the agreed signature
    assert calls[0]["setup"] is not None and calls[0]["t_final"] > 0
    assert calls[-1]["world"] == "robot" and calls[-1]["t_final"] == compare.NMPC_T_FINAL_S
    assert row["t_final_s"] == compare.NMPC_T_FINAL_S


def test_the_real_nmpc_receives_the_robot_world_regime() -> None:
    """slipwmr.nmpc takes ``robot_cfg``: the regime's tyre reaches its plant, and quick
    runs leave it out unless asked."""
    import inspect

    import slipwmr.nmpc as N

    assert "robot_cfg" in inspect.signature(N.nmpc_regulate).parameters
    assert "nmpc" in compare.contenders() and "nmpc" not in compare.contenders(False)


def test_tuning_picks_the_fastest_reliable_point_within_the_bound() -> None:
    def fake(world: str, tasks: Any, gains: dict[str, float], t_final: float
             ) -> list[dict[str, Any]]:
        a, b = gains["a"], gains["b"]
        return [{"success": a < 3, "settle_time_s": 10.0 / (a * b),
                 "peak_wheel_speed_rad_s": 20.0 * a * b} for _ in tasks]

    c = compare.Contender("fake", True, {"a": (1.0, 2.0, 3.0), "b": (1.0, 1.5)}, fake)
    tuned = compare.tune(c, "ideal", [None, None], w_max=60.0, t_final=1.0)  # type: ignore[list-item]
    assert tuned["gains"] == {"a": 2.0, "b": 1.5}  # a = 3 never succeeds; 2 x 1.5 = 60 fits
    assert len(tuned["grid"]) == 6


def _doc() -> dict[str, Any]:
    summ = {"success_rate": 1.0, "median_settle_s": 10.0, "median_settle_over_optimal": 5.0,
            "median_peak_wheel_speed_rad_s": 4.0, "median_energy_rad2_s": 30.0, "tasks": 2}
    world = {"description": "d", "train": [1], "test": [1, 2], "optimal": [{"t_opt_s": 2.0}],
             "contenders": {"corrected": {"gains": {}, "slip_aware": True},
                            "baseline": {"gains": {}, "slip_aware": False}},
             "summary": {"nominal": {"corrected": summ, "baseline": summ}},
             "verdicts": compare.verdicts({"nominal": {"corrected": summ, "baseline": summ}}),
             "lower_bound_violations": []}
    return {"mode": "quick", "bounds": {"w_max": 60.0, "tau_max": 8.0},
            "procedure": compare.PROCEDURE, "worlds": {"ideal": world, "robot": world}}


def test_report_section_renders_every_world_regime_and_verdict(tmp_path: Any) -> None:
    text, figs = compare.report_section(_doc())
    assert text.startswith("## Is slip-aware control worth it?")
    assert "### ideal world" in text and "### robot world" in text
    assert "| nominal | corrected | 100% |" in text
    assert "| ideal | nominal | corrected | 100% / 100% | 10 / 10 | no |" in text
    assert figs == []
    _, figs = compare.report_section(_doc(), tmp_path / "c.png")
    assert figs and (tmp_path / "c.png").stat().st_size > 0


def test_robot_world_baseline_block_runs() -> None:
    """The slip-ignorant law in the robot world (servo drive) parks from the Sec. 4.1 start."""
    from slipwmr.params import Start

    task = compare.Task(Start(), "nominal", "robot")
    row, = compare._robot_rows(compare.BASELINE, [task], {}, 40.0)
    assert not row["diverged"]
    assert row["final_position_error_m"] < 0.05
    assert 0 < row["peak_wheel_speed_rad_s"] < 60.0


@pytest.mark.slow
def test_quick_comparison_end_to_end(tmp_path: Any) -> None:
    """``slipwmr compare --quick``: both worlds, disjoint split, verdicts from the numbers."""
    import json

    from slipwmr.cli import main

    out = tmp_path / "c"
    assert main(["compare", "--quick", "--out", str(out)]) == 0
    doc = json.loads((out / "comparison.json").read_text())
    assert set(doc["worlds"]) == set(compare.WORLD_NAMES)
    for wd in doc["worlds"].values():
        key = [(t["start"]["x0"], t["start"]["y0"], t["start"]["phi0"], t["regime"])
               for t in wd["test"]]
        assert not set(key) & {(t["start"]["x0"], t["start"]["y0"], t["start"]["phi0"],
                                t["regime"]) for t in wd["train"]}
        for reg, v in wd["verdicts"].items():
            for law, lv in v["by_law"].items():
                s, b = wd["summary"][reg][law], wd["summary"][reg][compare.BASELINE]
                assert lv["success_rate"] == {law: s["success_rate"],
                                              compare.BASELINE: b["success_rate"]}
                assert recompute(lv) is lv["slip_aware_worth_it"]
        for law, c in wd["contenders"].items():  # per-task rows behind every summary
            for reg, by_law in wd["summary"].items():
                rows = [r for r in c["test"] if r["task"]["regime"] == reg]
                assert by_law[law]["success_rate"] == sum(r["success"] for r in rows) / len(rows)
    text = (out / "section.md").read_text()
    assert text.startswith("## Is slip-aware control worth it?")
    assert (out / "compare.png").stat().st_size > 0
    # the turning half: disjoint split, rule recomputed, per-task rows behind the summary
    from tests.test_compare_turning import recompute as recompute_turn

    turning = doc["turning"]
    assert set(turning["worlds"]) == set(compare.WORLD_NAMES)
    for wd in turning["worlds"].values():
        tkey = {(t["regime"], t["mu"], t["speed"]) for t in wd["train"]}
        assert not tkey & {(t["regime"], t["mu"], t["speed"]) for t in wd["test"]}
        assert all(o["radius_opt_m"] for o in wd["optimal"])
        for v in wd["verdicts"].values():
            for law, lv in v["by_law"].items():
                assert recompute_turn(lv, law) is lv["slip_aware_worth_it"]
        for c in wd["contenders"].values():
            for r in c["test"]:
                assert r["success"] == (r["speed_held"] and r["diverged"] is None
                                        and r["steady_radius_m"] is not None)
                if r["success"]:
                    assert r["radius_over_optimal"] >= 1.0  # never inside the optimum
    assert "### Turning: the tightest circle at a held speed" in text
    assert (out / "compare_turning.png").stat().st_size > 0
