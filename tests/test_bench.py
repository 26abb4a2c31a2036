"""Smoke test of the bench (figures are not asserted: speed is not a test's business)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from benchmarks import bench
from slipwmr.engine import find_compiler


@pytest.mark.slow
@pytest.mark.skipif(find_compiler() is None, reason="the C floor needs a C compiler")
def test_bench_writes_every_case(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    assert bench.main(["--json", str(out), "--repeats", "1", "--batch", "10", "--scenario",
                       "open-loop", "--batch-repeats", "1", "--baseline-budget", "20"]) == 0
    rep = json.loads(out.read_text())
    names = [c["name"] for c in rep["cases"]]
    for want in ("engine_compiled", "engine_vm", "c_floor", "baseline_solve_ivp_rk45_lambdify",
                 "import_slipwmr", "compile_first_call", "cached_load"):
        assert want in names
    assert any(n.startswith("batch_10_") for n in names)
    for c in rep["cases"]:
        assert set(c) >= {"name", "median_s", "ratio_to_c", "ratio_to_baseline",
                          "max_final_state_diff_vs_c"}
    by = {c["name"]: c for c in rep["cases"]}
    # same scheme, same arithmetic: the compiled engine reproduces the C floor
    assert by["engine_compiled"]["max_final_state_diff_vs_c"] <= 1e-9
    assert by["engine_vm"]["max_final_state_diff_vs_c"] <= 1e-9
    assert rep["machine"]["cores"] >= 1
    # the one-thread batch runs the same runs; the census counts the VM's own graph
    one = by["batch_10_compiled_1_thread"]
    assert one["parallel_speedup"] > 0 and one["repeats"] == 1
    assert one["max_final_state_diff_vs_c"] <= 1e-9
    v = rep["vm_census"]
    assert v["instructions_per_sample"] >= v["libm_calls_per_sample"] + v["arithmetic_per_sample"]
    assert v["libm_calls_per_sample"] > 0 and v["vm_ns_per_instruction"] > 0
    cs = rep["c_step_api"]  # the C closed loop of examples/c, timed per control step
    assert cs["ns_per_control_step"] > 0 and cs["samples"] == 10000 and cs["substeps"] == 10


def test_bench_is_not_in_the_runtime_package() -> None:
    import slipwmr

    assert not (Path(slipwmr.__file__).parent / "bench.py").exists()
    assert Path(bench.__file__).parent.name == "benchmarks"
    assert "derive" not in bench.__name__ and bench.__name__ == "benchmarks.bench"


@pytest.fixture(scope="module")
def turning_sc() -> bench.Scenario:
    return bench.scenario("turning")


def test_no_retyped_parameters() -> None:
    # the bench keeps no numbers of its own: its parameter sets are the toolkit's
    import slipwmr
    from slipwmr.params import RobotParams
    from slipwmr.turning import TurningGains, TyreParams

    src = Path(bench.__file__).read_text()
    assert "BENCH_P_FULL: dict" not in src and "BENCH_G_TURN: dict" not in src
    tyre, robot = TyreParams(), RobotParams()
    assert bench.toolkit_params() == tyre.p_full(robot)
    labels = slipwmr.describe("turning_controller").input("gains").labels
    gains = bench.toolkit_gains()
    assert [gains[n] for n in labels] == TurningGains.rule(tyre, robot).vector(2.0)


def test_turning_scenario_is_slipwmr_turns_loop(turning_sc: bench.Scenario) -> None:
    import numpy as np

    from slipwmr.params import RobotParams
    from slipwmr.turning import TurningGains, TurningSim, TyreParams, _loop

    sc, robot, sim = turning_sc, RobotParams(), TurningSim()
    tyre = TyreParams(mu=0.3)
    loop = sc.loop
    assert {k: f.name() for k, f in loop.functions.items()} == {
        k: f.name() for k, f in _loop("esc").functions.items()}
    pf = tyre.p_full(robot)
    assert list(sc.p["p"]) == [pf[n] for n in loop.param_labels["p"]]
    assert list(sc.p["gains"]) == TurningGains.rule(tyre, robot).vector(2.0)
    assert (sc.dt_control, sc.substeps, sc.record_every) == (
        sim.dt, int(sim.substeps), int(sim.record_every))
    w0 = 2.0 / robot.r
    assert list(sc.z0) == [0.0, 0.0, 0.0, 0.0, 2.0, 2.0, w0, w0, 0.0, 0.0, 0.0]
    # batch run j is simulate_turn(mu_j, v_j): tyre through TyreParams(mu=...), gains by rule
    for j in (0, 1, 999):
        mu, v = sc.batch_p[j]["p"][loop.param_labels["p"].index("K1y")] / (
            robot.m * robot.g), sc.batch_z0[j, 4]
        t = TyreParams(mu=mu)
        assert np.allclose(sc.batch_p[j]["p"], [t.p_full(robot)[n]
                                               for n in loop.param_labels["p"]], rtol=1e-15)
        assert np.allclose(sc.batch_p[j]["gains"], TurningGains.rule(t, robot).vector(v),
                           rtol=1e-14)
        assert list(sc.batch_z0[j]) == [0.0, 0.0, 0.0, 0.0, v, v, v / robot.r, v / robot.r,
                                        0.0, 0.0, 0.0]


@pytest.mark.slow
def test_turning_scenario_reproduces_simulate_turn(turning_sc: bench.Scenario) -> None:
    import numpy as np

    from slipwmr.engine import simulate
    from slipwmr.turning import TurningSim, simulate_turn

    sc = turning_sc
    nx = sc.loop.nx
    got = simulate(sc.loop, sc.z0[:nx], sc.z0[nx:], sc.p, sc.t_final, sc.dt_control,
                   sc.substeps, sc.record_every).final_state()
    want = simulate_turn(0.3, 2.0, sim=TurningSim(t_final=sc.t_final)).result.final_state()
    assert np.array_equal(got, want)
    # the lambdified Python loop (same numbers, same scheme) agrees to rounding
    assert sc.py_rk4 is not None
    assert np.abs(sc.py_rk4(sc.z0, sc.p) - got).max() <= 1e-9 * max(1.0, np.abs(got).max())


def test_open_loop_uses_toolkit_parameters() -> None:
    from slipwmr.params import RobotParams
    from slipwmr.turning import TyreParams

    sc = bench.open_loop_scenario()
    pf = TyreParams().p_full(RobotParams())
    assert list(sc.p["p"]) == [pf[n] for n in sc.loop.param_labels["p"]]
