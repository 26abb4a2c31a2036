"""Sweeps (issue 14): spec parsing and rejection, chunking, storage, resume, Dask, early stop.

Small grids and short horizons; the speed claims live in ``benchmarks/sweep.py``.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from slipwmr.cli import main
from slipwmr.errors import InvalidParameterError
from slipwmr.sweep import open_sweep, outcome_names, parse_spec, run
from slipwmr.sweep.run import block_shape, chunks

ISSUE_EXAMPLE = """
scenario = "regulate"
law = "corrected"
t_final = 200.0
[axes]
"start.x0" = { linspace = [-3.0, 3.0, 25] }
"start.y0" = { linspace = [-3.0, 3.0, 25] }
"start.phi0" = [0.5, 1.5, 2.5]
"""


def _reg(axes: dict[str, Any], t_final: float = 20.0, **kw: Any) -> dict[str, Any]:
    return {"scenario": "regulate", "law": "corrected", "t_final": t_final, "axes": axes, **kw}


def _same(a: Any, b: Any) -> None:
    assert set(a.data_vars) == set(b.data_vars)
    for k in a.data_vars:
        np.testing.assert_array_equal(a[k].values, b[k].values, err_msg=k)


# --- spec -----------------------------------------------------------------------------------


def test_issue_example_parses_to_25x25x3(tmp_path: Path) -> None:
    import tomllib

    spec = parse_spec(tomllib.loads(ISSUE_EXAMPLE))
    assert spec.shape == (25, 25, 3) and spec.n_runs == 1875
    assert spec.dims == ("start.x0", "start.y0", "start.phi0")
    np.testing.assert_allclose(spec.axes[0].values, np.linspace(-3, 3, 25))
    assert spec.run_values(1874) == {"start.x0": 3.0, "start.y0": 3.0, "start.phi0": 2.5}
    blocks = chunks(spec.shape, block_shape(spec.shape, spec.chunk_runs))
    assert all(math.prod(c.shape) <= spec.chunk_runs for c in blocks)


def test_random_axes_are_seeded_and_zipped() -> None:
    axes = {"mismatch.robot.m": {"uniform": [-0.4, 0.4], "n": 7, "seed": 3},
            "start.phi0": {"normal": [1.0, 0.2], "n": 7, "seed": 4}}
    a, b = parse_spec(_reg(axes, design="random")), parse_spec(_reg(axes, design="random"))
    assert a.shape == (7,) and a.dims == ("run",)
    np.testing.assert_array_equal(a.axes[0].values, b.axes[0].values)
    np.testing.assert_array_equal(a.axes[0].values,
                                  np.random.default_rng(3).uniform(-0.4, 0.4, 7))
    assert np.all(np.abs(a.axes[0].values) <= 0.4) and a.axes[0].mismatch


@pytest.mark.parametrize(("axes", "extra", "needle"), [
    ({"start.z0": [1.0]}, {}, "start.z0"),
    ({"tyre.mu": [0.3]}, {}, "tyre.mu"),
    ({"robot.mass": [1.0]}, {}, "robot.mass"),
    ({"start.x0": []}, {}, "start.x0"),
    ({"start.x0": {"linspace": [0.0, 1.0, 0]}}, {}, "start.x0"),
    ({"robot.m": [17.0, -1.0]}, {}, "robot.m"),
    ({"regulation.K": [0.5, 0.01]}, {}, "regulation.K"),
    ({"traction.beta": {"linspace": [-12.0, 3.0, 4]}}, {}, "traction.beta"),
    ({"start.x0": {"uniform": [0.0, 1.0], "n": 4}}, {}, "seed"),
    ({"mismatch.robot.m": [-1.0, 0.0]}, {}, "mismatch.robot.m"),
    ({"mismatch.regulation.k1": [0.1]}, {}, "mismatch.regulation.k1"),
    ({"start.x0": [1.0, 2.0], "start.y0": [1.0]}, {"design": "random"}, "same number"),
    ({"start.x0": ["a"]}, {}, "start.x0"),
    ({"start.x0": [1.0]}, {"colour": "red"}, "colour"),
    ({"start.x0": [1.0]}, {"law": "fastest"}, "fastest"),
])
def test_bad_spec_raises_one_line_and_writes_nothing(tmp_path: Path, axes: dict[str, Any],
                                                     extra: dict[str, Any], needle: str) -> None:
    out = tmp_path / "out"
    with pytest.raises(InvalidParameterError) as exc:
        run(parse_spec(_reg(axes, **extra)), out)
    msg = str(exc.value)
    assert needle in msg and "\n" not in msg
    assert not out.exists()


def test_cli_bad_spec_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec = tmp_path / "bad.toml"
    spec.write_text('scenario = "regulate"\n[axes]\n"robot.wheels" = [2.0]\n')
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert "robot.wheels" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_chunks_cover_every_run_once() -> None:
    shape = (5, 4, 3)
    block = block_shape(shape, 7)
    assert block == (1, 2, 3)
    cs = chunks(shape, block)
    allruns = np.concatenate([c.runs for c in cs])
    np.testing.assert_array_equal(np.sort(allruns), np.arange(60))
    c = cs[1]
    idx = np.unravel_index(c.runs, shape)
    for d, s in enumerate(c.region):
        assert idx[d].min() == s.start and idx[d].max() == s.stop - 1


# --- runs -----------------------------------------------------------------------------------


def test_sweep_matches_single_runs_and_refuses_z3_zero(tmp_path: Path) -> None:
    from slipwmr import regulation as R

    # the derived law (no pre-manoeuvre) refuses phi0 = 0: z3 = 0 in the sigma-process
    spec = parse_spec(_reg({"start.x0": [-2.0, 1.0], "start.phi0": [0.0, 1.2]},
                           stop={"enabled": False}, law="derived"))
    s = run(spec, tmp_path / "o", figures=False)
    ds = open_sweep(tmp_path / "o")
    names = outcome_names(ds)
    assert s["counts"]["refused"] == 2 and s["chunks_computed"] == s["chunks"]
    assert ds["outcome"].values[0, 0] == names.index("refused")
    setup = R.Setup(sim=R.RegulationSim(t_final=20.0))
    for i, x0 in enumerate([-2.0, 1.0]):
        m = R.simulate_regulation("derived", R.Start(x0, -1.0, 1.2), setup).metrics
        for k in ("final_position_error_m", "final_heading_error_rad", "max_wheel_speed_rad_s",
                  "max_abs_slip_ratio", "y10_w10"):
            assert ds[k].values[i, 1] == pytest.approx(m[k], rel=1e-12, abs=1e-15), k
    assert ds["final_position_error_m"].attrs["units"] == "m"
    for k in ("slipwmr_version", "git_commit", "generated_manifest_sha256", "casadi_version",
              "sweep_spec"):
        assert ds.attrs[k]


def test_mismatch_zero_error_is_the_nominal_run(tmp_path: Path) -> None:
    s_nom = parse_spec(_reg({"start.x0": [-2.0]}, stop={"enabled": False}))
    s_mis = parse_spec(_reg({"mismatch.robot.m": [-0.4, 0.0, 0.4]}, stop={"enabled": False}))
    run(s_nom, tmp_path / "n", figures=False)
    run(s_mis, tmp_path / "m", figures=False)
    a, b = open_sweep(tmp_path / "n"), open_sweep(tmp_path / "m")
    ref = float(a["final_position_error_m"].values[0])
    got = b["final_position_error_m"].values
    assert got[1] == pytest.approx(ref, rel=1e-10)
    assert abs(got[0] - ref) > 1e-6 and abs(got[2] - ref) > 1e-6  # the plant's mass matters


@pytest.mark.parametrize("engine_stop", [True, False], ids=["engine-stop", "segments"])
def test_early_stop_against_full_horizon(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                         engine_stop: bool) -> None:
    """Same outcome; final errors both within the goal tolerance (1 cm, 0.01 rad)."""
    from slipwmr.sweep import scenarios

    monkeypatch.setattr(scenarios, "USE_ENGINE_STOP", engine_stop)
    axes = {"start.x0": [-2.0, 1.5], "start.y0": [-1.0, 1.0]}
    run(parse_spec(_reg(axes, 200.0)), tmp_path / "e", figures=False)
    run(parse_spec(_reg(axes, 200.0, stop={"enabled": False})), tmp_path / "f", figures=False)
    e, f = open_sweep(tmp_path / "e"), open_sweep(tmp_path / "f")
    np.testing.assert_array_equal(e["outcome"].values, f["outcome"].values)
    assert np.all(e["outcome"].values == outcome_names(e).index("reached"))
    assert np.all(e["stopped_at_s"].values < 200.0) and np.all(f["stopped_at_s"].values == 200.0)
    for k, tol in (("final_position_error_m", 0.01), ("final_heading_error_rad", 0.01)):
        assert np.all(e[k].values <= tol) and np.all(f[k].values <= tol)
    np.testing.assert_allclose(e["settle_time_s"].values, f["settle_time_s"].values, atol=1e-9)
    np.testing.assert_array_equal(e["max_wheel_speed_rad_s"].values,
                                  f["max_wheel_speed_rad_s"].values)


def test_turning_sweep_matches_single_run(tmp_path: Path) -> None:
    from slipwmr import turning as T

    spec = parse_spec({"scenario": "turn", "t_final": 2.0,
                       "axes": {"tyre.mu": [0.3, 0.6], "turning.speed": [2.0]}})
    run(spec, tmp_path / "t", figures=False)
    ds = open_sweep(tmp_path / "t")
    m = T.simulate_turn(0.6, 2.0, sim=T.TurningSim(t_final=2.0)).metrics
    for k in ("radius_over_limit", "f3_steady_over_peak", "speed_rms_error_m_s",
              "observer_rms_error_N"):
        assert ds[k].values[1, 0] == pytest.approx(m[k], rel=1e-12), k


SPEC_CRASH = {"start.x0": [-2.0, -1.0, 1.0], "start.y0": [-1.0, 1.0], "start.phi0": [1.0, 2.0]}

CRASH_SCRIPT = textwrap.dedent("""
    import os, signal, sys
    from slipwmr.sweep import parse_spec, run as R
    M = sys.modules["slipwmr.sweep.run"]  # the package attribute "run" is the function
    orig, n = M._write_chunk, [0]
    def write(group, chunk, data):
        n[0] += 1
        if n[0] == 3:  # the third chunk: data written, killed before its marker
            for name, arr in data.items():
                group[name][chunk.region] = arr.reshape(chunk.shape)
            os.kill(os.getpid(), signal.SIGKILL)
        orig(group, chunk, data)
    M._write_chunk = write
    spec = parse_spec({"scenario": "regulate", "law": "corrected", "t_final": 10.0,
                       "chunk_runs": 2,
                       "axes": %r})
    R(spec, sys.argv[1], figures=False, threads=1)
""") % (SPEC_CRASH,)


def test_resume_after_sigkill_equals_uninterrupted(tmp_path: Path) -> None:
    out = tmp_path / "crash"
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    p = subprocess.run([sys.executable, "-c", CRASH_SCRIPT, str(out)], env=env,
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == -signal.SIGKILL, p.stderr
    spec = parse_spec(_reg(SPEC_CRASH, 10.0, chunk_runs=2))
    with pytest.raises(InvalidParameterError, match="--resume"):
        run(spec, out)
    done = open_sweep(out)["chunk_done"].values
    assert done.sum() == 2 and done.size == 6
    s = run(spec, out, resume=True, figures=False)
    assert s["chunks_computed"] == 4
    s2 = run(spec, out, resume=True, figures=False)
    assert s2["chunks_computed"] == 0 and s2["runs"] == 12
    run(spec, tmp_path / "clean", figures=False)
    _same(open_sweep(out), open_sweep(tmp_path / "clean"))
    other = parse_spec(_reg(SPEC_CRASH, 20.0, chunk_runs=2))
    with pytest.raises(InvalidParameterError, match="different spec"):
        run(other, out, resume=True)


def test_dask_local_cluster_equals_local(tmp_path: Path) -> None:
    pytest.importorskip("distributed")
    spec = parse_spec(_reg({"start.x0": [-2.0, 1.0, 2.0], "start.phi0": [0.0, 1.0]}, 10.0,
                           chunk_runs=2))
    run(spec, tmp_path / "local", figures=False)
    s = run(spec, tmp_path / "dask", dask="local:2", figures=True)
    assert s["workers"] == 2 and s["chunks_computed"] == 3
    _same(open_sweep(tmp_path / "local"), open_sweep(tmp_path / "dask"))
    assert (tmp_path / "dask" / "figures" / "vs_start_x0.png").is_file()


def test_turning_mismatch_zero_error_is_nominal(tmp_path: Path) -> None:
    base = {"scenario": "turn", "t_final": 1.0}
    run(parse_spec({**base, "axes": {"tyre.mu": [0.4]}}), tmp_path / "n", figures=False)
    run(parse_spec({**base, "axes": {"tyre.mu": [0.4], "mismatch.tyre.mu": [0.0, 0.3]}}),
        tmp_path / "m", figures=False)
    a, b = open_sweep(tmp_path / "n"), open_sweep(tmp_path / "m")
    ref = a["radius_over_limit"].values[0]
    got = b["radius_over_limit"].values[0]
    assert got[0] == pytest.approx(ref, rel=1e-10)
    assert abs(got[1] - ref) > 1e-3  # a more grippy plant than the controller assumes


def test_random_design_has_run_dim(tmp_path: Path) -> None:
    axes = {"start.x0": {"uniform": [-2.0, 2.0], "n": 3, "seed": 1},
            "start.phi0": {"uniform": [0.5, 2.5], "n": 3, "seed": 2}}
    spec = parse_spec(_reg(axes, 10.0, design="random"))
    s = run(spec, tmp_path / "r")
    ds = open_sweep(tmp_path / "r")
    assert ds["outcome"].dims == ("run",) and s["runs"] == 3
    np.testing.assert_array_equal(ds["start.x0"].values, spec.axes[0].values)
    assert np.all(ds["outcome"].values >= 0)
    assert (tmp_path / "r" / "figures" / "vs_start_phi0.png").is_file()


@pytest.mark.slow
def test_reproduce_full_small(tmp_path: Path) -> None:
    """The --full sweeps end to end at toy sizes; the section states the computed counts."""
    from slipwmr.sweep.reproduce import describe, reproduce_full

    res = reproduce_full(tmp_path, note=lambda _m: None, n_xy=2, n_heading=2, n_turn=2,
                         n_mismatch=2, n_joint=2, t_final=5.0, turn_t_final=0.5)
    assert set(res["roa"]) == {"derived", "corrected", "baseline"}
    for r in res["roa"].values():
        assert r["runs"] == 8 and sum(r["counts"].values()) == 8
    assert res["turning"]["runs"] == 4 and len(res["mismatch"]) == 5
    text = describe(res)
    c = res["roa"]["corrected"]["counts"]
    assert f"{c['reached']} reach the goal" in text
    assert (tmp_path / "roa_corrected" / "figures" / "region_of_attraction.png").is_file()
    assert (tmp_path / "summary.json").is_file()


@pytest.mark.slow
def test_reproduce_full_puts_the_sweeps_in_the_report(tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    """`reproduce --full` runs the sweeps (toy sizes here) and the report's sweeps part
    carries their claims, figures and verdicts computed from sweeps/summary.json; the
    comparison step runs too (its quick, ideal-world size here: the full one takes ~18 min)
    and lands in the report's comparison part."""
    import functools
    import json

    import slipwmr.sweep.reproduce as sweep_reproduce
    from slipwmr import compare, report
    from slipwmr.reproduce import run_reproduce
    from slipwmr.sweep.reproduce import reproduce_full

    small = functools.partial(reproduce_full, n_xy=2, n_heading=2, n_turn=2, n_mismatch=2,
                              n_joint=2, t_final=5.0, turn_t_final=0.5)
    monkeypatch.setattr(sweep_reproduce, "reproduce_full", small)
    monkeypatch.setattr(compare, "reproduce", functools.partial(
        compare.reproduce, quick=True, worlds=("ideal",)))
    out = tmp_path / "rep"
    run_reproduce(out, full=True)
    res = json.loads((out / "sweeps" / "summary.json").read_text())
    rows = report.sweep_claims(res)
    assert [r.part for r in rows] == ["sweeps"] * 3
    claims = json.loads((out / "claims.json").read_text())
    assert [(c["claim"], c["verdict"]) for c in claims if c["part"] == "sweeps"] == [
        (r.claim, r.verdict) for r in rows]
    md = (out / "report.md").read_text()
    assert "sweeps/roa_corrected/figures/region_of_attraction.png" in md
    cmp_doc = json.loads((out / "comparison" / "comparison.json").read_text())
    assert cmp_doc["mode"] == "quick" and list(cmp_doc["worlds"]) == ["ideal"]
    assert [c["verdict"] for c in claims if c["part"] == "comparison"] == [
        r.verdict for r in report.comparison_claims(cmp_doc)]
    for r in rows:
        for f in r.figures:
            assert (out / f).is_file(), f
