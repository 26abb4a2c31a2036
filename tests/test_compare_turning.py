"""Issue 16, turning: split, optimum, success rule, robot-world reference and verdicts."""

from __future__ import annotations

from typing import Any

import pytest

from slipwmr import compare_turning as C
from slipwmr.optimal import Bounds


def test_training_and_test_tasks_are_disjoint_and_cover_both_regimes() -> None:
    size = C.SIZES["full"]
    n_test = 0
    for world in C.WORLD_NAMES:
        train, test = C.split(size["train"], size["test"], world)
        assert not {t.key() for t in train} & {t.key() for t in test}
        assert not {(t.mu, t.speed) for t in train} & {(t.mu, t.speed) for t in test}
        assert {t.regime for t in test} == set(C.REGIMES)
        for t in train + test:
            lo, hi = C.REGIMES[t.regime]["mu"]
            assert lo <= t.mu <= hi and C.SPEED_RANGE[0] <= t.speed <= C.SPEED_RANGE[1]
        n_test += len(test)
    assert n_test >= 40


def test_the_steady_turn_optimum_solves_on_every_task() -> None:
    """One guess left 7 of these 26 draws Infeasible_Problem_Detected; the best of five
    solves all, and the optimum is tighter than the F3-only tyre limit (it uses the
    wheels' drive forces too)."""
    train, test = C.split(3, 10, "ideal")
    for t in train + test:
        o = C.optimum(t, Bounds.robot_world())
        assert o["radius_opt_m"] is not None, (t, o)
        assert 0.6 < o["radius_opt_m"] / o["tyre_limit_radius_m"] < 1.0


def test_a_run_that_slows_down_is_not_a_success() -> None:
    """The pure-rolling reference asking for 0.8 x the tyre limit slides and loses 3 % of
    its speed: it turns tighter than the ESC law, but not at the set speed."""
    task = C.TurnTask("nominal", 0.3, 2.0)
    slow, = C._law_rows(C.BASELINE)([task], {"radius_factor": 0.8}, 10.0)
    esc, = C._law_rows("esc")([task], {}, 10.0)
    assert not slow["speed_held"] and not slow["success"]
    assert slow["radius_over_optimal"] is None  # no figure of merit for a failed task
    assert esc["success"] and esc["speed_held"]
    assert 1.0 <= esc["radius_over_optimal"] < 1.4  # the ESC law: 1.27 x the optimum


def test_pure_rolling_reference_runs_in_the_robot_world() -> None:
    """The reference as a robot-world block: the same servo at the same 1 kHz, so its
    circle is the ideal world's within 2 %."""
    task = C.TurnTask("nominal", 0.3, 2.0)
    grid = {"radius_factor": 1.1}
    ideal, = C._law_rows(C.BASELINE)([task], grid, 10.0)
    robot, = C._law_rows(C.BASELINE)([C.TurnTask("nominal", 0.3, 2.0, "robot")], grid, 10.0)
    assert ideal["success"] and robot["success"]
    assert robot["steady_radius_m"] == pytest.approx(ideal["steady_radius_m"], rel=0.02)


def _s(rate: float, ratio: float | None) -> dict[str, Any]:
    return {"success_rate": rate, "median_radius_over_optimal": ratio}


@pytest.mark.parametrize(("aware", "base", "worth"), [
    (_s(1.0, 1.2), _s(1.0, 1.5), True),     # as reliable, 20 % tighter
    (_s(1.0, 1.4), _s(1.0, 1.5), False),    # not 10 % tighter
    (_s(0.5, 1.1), _s(1.0, 1.5), False),    # tighter but fails more often
    (_s(0.5, 1.3), _s(0.0, None), True),    # the reference never holds its speed
    (_s(0.0, None), _s(0.0, None), False),  # nobody succeeds
])
def test_turning_verdict_follows_the_stated_rule(aware: dict[str, Any], base: dict[str, Any],
                                                 worth: bool) -> None:
    v = C.verdicts({"r": {"esc": aware, C.BASELINE: base}}, ["esc"])["r"]["by_law"]["esc"]
    assert v["slip_aware_worth_it"] is worth
    assert recompute(v, "esc") is worth


def recompute(v: dict[str, Any], law: str) -> bool:
    """The rule recomputed from the numbers a verdict records."""
    from slipwmr.compare import SPEEDUP_RULE

    a, b = v["median_radius_over_optimal"][law], v["median_radius_over_optimal"][C.BASELINE]
    tighter = (b is None and a is not None) or (
        a is not None and b is not None and a <= SPEEDUP_RULE * b)
    return bool(v["success_rate"][law] >= v["success_rate"][C.BASELINE] and tighter)
