"""Issue 16: the comparison's split and verdict logic (slipwmr.compare)."""

from __future__ import annotations

from typing import Any

import pytest

from slipwmr import compare


def test_training_and_test_tasks_are_disjoint() -> None:
    train, test = compare.split(4, 20)
    assert len(test) == 40  # >= 40 test tasks in the full version
    assert not {t.key() for t in train} & {t.key() for t in test}
    assert {t.regime for t in test} == set(compare.REGIMES)


def _s(rate: float, settle: float | None) -> dict[str, Any]:
    return {"success_rate": rate, "median_settle_s": settle}


@pytest.mark.parametrize(("aware", "base", "worth"), [
    (_s(1.0, 10.0), _s(1.0, 20.0), True),    # as reliable, twice as fast
    (_s(1.0, 19.0), _s(1.0, 20.0), False),   # not 10 % faster
    (_s(0.5, 5.0), _s(1.0, 20.0), False),    # faster but fails more often
    (_s(1.0, 118.6), _s(1.0, 28.3), False),  # the Sec. 4.1 defaults' settle times
    (_s(0.5, 30.0), _s(0.0, None), True),    # the baseline never settles
])
def test_verdict_follows_the_stated_rule(aware: dict[str, Any], base: dict[str, Any],
                                         worth: bool) -> None:
    v = compare.verdicts({"r": {compare.SLIP_AWARE: aware, compare.BASELINE: base}})["r"]
    assert v["slip_aware_worth_it"] is worth
    assert v["median_settle_s"][compare.SLIP_AWARE] == aware["median_settle_s"]
    # the rule recomputed from the recorded numbers gives the recorded verdict
    a, b = v["median_settle_s"][compare.SLIP_AWARE], v["median_settle_s"][compare.BASELINE]
    faster = (b is None and a is not None) or (
        a is not None and b is not None and a <= compare.SPEEDUP_RULE * b)
    rates = v["success_rate"]
    assert v["slip_aware_worth_it"] is (rates[compare.SLIP_AWARE] >= rates[compare.BASELINE]
                                        and faster)


def test_report_section_renders_every_regime_and_verdict() -> None:
    summ = {"success_rate": 1.0, "median_settle_s": 10.0, "median_settle_over_optimal": 5.0,
            "median_peak_wheel_speed_rad_s": 4.0, "median_energy_rad2_s": 30.0, "tasks": 2}
    doc = {"world": "ideal", "bounds": {"w_max": 60.0}, "train": [1], "test": [1, 2],
           "summary": {"nominal": {"corrected": summ, "baseline": summ}},
           "verdicts": compare.verdicts({"nominal": {"corrected": summ, "baseline": summ}}),
           "lower_bound_violations": []}
    text, figs = compare.report_section(doc)
    assert text.startswith("## Is slip-aware control worth it?")
    assert "| nominal | corrected | 100% |" in text and "not worth it" in text
    assert figs == []
