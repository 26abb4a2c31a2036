"""Tests of slipwmr.results: BatchResult stacking and masking, table exports, file round trips."""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from slipwmr.engine import ClosedLoop, simulate_batch
from slipwmr.errors import InvalidParameterError
from slipwmr.results import BatchResult, Divergence, SimResult, sidecar_path

NAMES = {"x": ("q", "qd"), "xc": ("iq",), "u": ("f",), "sig": ("pos",)}
UNITS = {"x": ("m", "m/s"), "xc": ("m*s",), "u": ("N",), "sig": ("m",)}
DOCS = {"q": "position of the cart", "f": "force on the cart"}
META = {"loop": "toy", "dt_control": 0.1, "record_every": 1, "samples": 5, "substeps": 1,
        "docs": DOCS}


def run(n: int, seed: int, div: bool = False, **meta: object) -> SimResult:
    """A result of ``n`` rows on the grid ``t = 0.1 k``, seeded values."""
    rng = np.random.default_rng(seed)
    arr = {g: rng.normal(size=(n, len(NAMES[g]))) for g in NAMES}
    d = Divergence(0.1 * n, np.array([np.inf, 0.0, 1.0]), "non-finite") if div else None
    return SimResult(t=0.1 * np.arange(n), **arr, names=NAMES, units=UNITS,
                     meta={**META, **meta, "params": {"r": {"r[0]": float(seed)}}}, divergence=d)


def test_batch_stacks_pads_and_masks_runs_of_different_lengths() -> None:
    runs = [run(6, 1), run(3, 2, div=True), run(6, 3), run(0, 4, div=True),
            run(4, 5, stopped_early_at_s=0.3)]
    b = BatchResult(runs)
    assert isinstance(b, Sequence) and len(b) == 5 and b.runs == 5 and b.samples == 6
    assert b[1] is runs[1] and list(b) == runs and [len(r) for r in b] == [6, 3, 6, 0, 4]
    assert isinstance(b[1:3], BatchResult) and b[1:3][0] is runs[1]
    np.testing.assert_allclose(b.t, 0.1 * np.arange(6))
    assert b.x.shape == (5, 6, 2) and b.xc.shape == (5, 6, 1) and b.values.shape == (5, 6, 5)
    np.testing.assert_array_equal(b.lengths, [6, 3, 6, 0, 4])
    np.testing.assert_array_equal(b.valid, np.arange(6)[None, :] < b.lengths[:, None])
    for j, r in enumerate(runs):  # valid rows are the run's rows, the rest NaN
        np.testing.assert_array_equal(b.x[j, : len(r)], r.x)
        assert np.isnan(b.values[j, len(r):]).all()
        np.testing.assert_array_equal(b.column("qd")[j, : len(r)], r["qd"])
    assert b.values[0, 2, 3] == runs[0]["f"][2]  # columns[1:] order: q, qd, iq, f, pos
    np.testing.assert_array_equal(b.diverged, [False, True, False, True, False])
    np.testing.assert_allclose(b.divergence_t, [np.nan, 0.3, np.nan, 0.0, np.nan])
    np.testing.assert_allclose(b.stopped_at, [np.nan, np.nan, np.nan, np.nan, 0.3])
    np.testing.assert_array_equal(b.complete, [True, False, True, False, False])
    np.testing.assert_allclose(b.final("q"), [runs[0]["q"][-1], runs[1]["q"][-1],
                                              runs[2]["q"][-1], np.nan, runs[4]["q"][-1]])
    np.testing.assert_allclose(b.params()["r.r[0]"], [1, 2, 3, 4, 5])
    assert b.unit("qd") == "m/s" and b.columns == runs[0].columns


def test_batch_grid_comes_from_meta_when_every_run_ended_early() -> None:
    b = BatchResult([run(2, 1, div=True), run(4, 2, div=True)])
    np.testing.assert_allclose(b.t, 0.1 * np.arange(6))  # samples = 5 in META: 6 rows
    assert b.valid.sum() == 6 and not b.complete.any()


def test_batch_refuses_mixed_loops_and_grids() -> None:
    other = SimResult(t=np.zeros(1), x=np.zeros((1, 1)), xc=np.zeros((1, 0)),
                      u=np.zeros((1, 0)), sig=np.zeros((1, 0)),
                      names={"x": ("a",), "xc": (), "u": (), "sig": ()},
                      units={"x": ("m",), "xc": (), "u": (), "sig": ()})
    with pytest.raises(InvalidParameterError, match="one loop"):
        BatchResult([run(3, 1), other])
    r = run(3, 2)
    shifted = SimResult(t=r.t + 0.05, x=r.x, xc=r.xc, u=r.u, sig=r.sig, names=NAMES,
                        units=UNITS, meta=META)
    with pytest.raises(InvalidParameterError, match="grid"):
        BatchResult([run(3, 1), shifted])
    with pytest.raises(InvalidParameterError, match="at least one"):
        BatchResult([])


def test_simresult_to_xarray_and_dataframe_carry_units_and_meanings() -> None:
    r = run(4, 7, div=True)
    ds = r.to_xarray()
    assert ds["q"].dims == ("time",) and ds["q"].attrs["units"] == "m"
    assert ds["q"].attrs["long_name"] == "q" and ds["q"].attrs["description"] == DOCS["q"]
    assert ds["iq"].attrs["group"] == "xc" and "description" not in ds["iq"].attrs
    assert ds["time"].attrs["units"] == "s"
    np.testing.assert_array_equal(ds["pos"].values, r["pos"])
    assert ds.attrs["diverged"] == 1 and ds.attrs["divergence_t"] == pytest.approx(0.4)
    assert ds.attrs["loop"] == "toy" and "params_json" in ds.attrs
    df = r.to_dataframe()
    assert list(df.columns) == list(r.columns[1:]) and df.index.name == "t"
    np.testing.assert_array_equal(df["qd"].to_numpy(), r["qd"])
    assert df.attrs["units"]["f"] == "N" and df.attrs["divergence"]["reason"] == "non-finite"


def test_batch_to_xarray_and_dataframe() -> None:
    runs = [run(6, 1), run(3, 2, div=True), run(6, 3)]
    b = BatchResult(runs)
    ds = b.to_xarray()
    assert ds["q"].dims == ("run", "time") and ds["q"].shape == (3, 6)
    assert ds["q"].attrs["units"] == "m" and ds["f"].attrs["description"] == DOCS["f"]
    np.testing.assert_array_equal(ds["valid"].values, b.valid)
    np.testing.assert_array_equal(ds["qd"].values, b.column("qd"))
    np.testing.assert_allclose(ds["divergence_t"].values, [np.nan, 0.3, np.nan])
    np.testing.assert_array_equal(ds["q_0"].values, [r["q"][0] for r in runs])
    np.testing.assert_allclose(ds["param.r.r[0]"].values, [1, 2, 3])
    assert ds.attrs["loop"] == "toy" and ds["divergence_t"].attrs["units"] == "s"
    df = b.to_dataframe()
    assert len(df) == 15 and df.index.names == ["run", "t"]  # masked rows left out
    np.testing.assert_array_equal(df.loc[1]["pos"].to_numpy(), runs[1]["pos"])
    assert df.attrs["units"]["qd"] == "m/s"
    s = b.to_dataframe(summary=True)
    assert len(s) == 3 and list(s["length"]) == [6, 3, 6] and list(s["diverged"]) == [0, 1, 0]
    assert s.loc[1, "q_final"] == runs[1]["q"][-1] and s.loc[2, "t_end"] == pytest.approx(0.5)
    assert s.attrs["units"]["q_final"] == "m" and s.attrs["units"]["divergence_t"] == "s"


def test_missing_pandas_names_the_tables_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas -> ImportError
    with pytest.raises(ImportError, match=r"pip install slipwmr\[tables\]"):
        run(3, 1).to_dataframe()
    with pytest.raises(ImportError, match=r"pip install slipwmr\[tables\]"):
        BatchResult([run(3, 1)]).to_dataframe()


def test_read_csv_returns_the_whole_result(tmp_path: Path) -> None:
    r = run(5, 9, div=True)
    p = r.to_csv(tmp_path / "run.csv")
    assert sidecar_path(p).exists()
    back = SimResult.read_csv(p)
    assert isinstance(back, SimResult) and back.names == r.names and back.units == r.units
    np.testing.assert_array_equal(back.table(), r.table())  # repr() round-trips doubles
    assert back.divergence is not None and back.divergence.t == r.divergence.t
    assert back.divergence.reason == "non-finite" and np.isinf(back.divergence.state[0])
    assert back.meta["docs"] == DOCS and back.meta["params"] == {"r": {"r[0]": 9.0}}
    names, units, data = SimResult.read_csv_table(p)
    assert names == list(r.columns) and units[1] == "m" and data.shape == (5, 6)
    sidecar_path(p).unlink()
    with pytest.raises(InvalidParameterError, match="groups="):
        SimResult.read_csv(p)
    again = SimResult.read_csv(p, groups=NAMES)
    np.testing.assert_array_equal(again.x, r.x)
    assert again.divergence is None and again.unit("qd") == "m/s"
    with pytest.raises(InvalidParameterError, match="differ"):
        SimResult.read_csv(p, groups={"x": ("q",), "u": ("f",)})


def test_from_npz_keeps_divergence_and_meta(tmp_path: Path) -> None:
    r = run(4, 3, div=True)
    back = SimResult.from_npz(r.to_npz(tmp_path / "run"))
    np.testing.assert_array_equal(back.table(), r.table())
    assert back.divergence is not None and back.divergence.t == r.divergence.t
    np.testing.assert_array_equal(back.divergence.state, r.divergence.state)
    assert back.divergence.reason == r.divergence.reason and back.meta["docs"] == DOCS
    clean = SimResult.from_npz(run(4, 3).to_npz(tmp_path / "clean.npz"))
    assert clean.divergence is None


def test_engine_batch_masks_exactly_the_runs_that_left_their_bounds() -> None:
    """x' = a x from x0 = 1 leaves |x| <= 10 at t = ln(10) / a; runs with a <= 0 stay."""
    x, u, a = ca.SX.sym("x"), ca.SX.sym("u"), ca.SX.sym("a")
    plant = ca.Function("plant", [x, u, a], [a * x + u], ["x", "u", "a"], ["xdot"])
    ctrl = ca.Function("ctrl", [x], [ca.SX(0)], ["x"], ["u"])
    loop = ClosedLoop(plant, ctrl, labels={"x": ["s"], "a": ["a"]}, units={"x": ["m"]})
    rates = np.array([2.0, -1.0, 1.0, 0.0, 4.0])
    b = BatchResult(simulate_batch(loop, [1.0], None, {"a": rates[:, None]}, 3.0, 0.01, 4,
                                   bounds={"s": (-10.0, 10.0)}, backend="vm", progress=False))
    np.testing.assert_array_equal(b.diverged, rates > 0)
    expect = np.where(rates > 0, np.log(10) / np.where(rates > 0, rates, 1), np.nan)
    ok = rates > 0
    assert np.all(b.divergence_t[ok] >= expect[ok]) and np.all(
        b.divergence_t[ok] <= expect[ok] + 0.01 + 1e-12)
    assert np.isnan(b.divergence_t[~ok]).all() and b.complete.tolist() == (~ok).tolist()
    assert np.nanmax(np.abs(b.column("s"))) <= 10.0 and b.samples == 301
    np.testing.assert_allclose(b.params()["a.a"], rates)
    np.testing.assert_allclose(b.final("s")[1], math.exp(-3.0), rtol=1e-9)


def test_engine_batch_with_stop_and_discrete_state_stacks_into_a_table() -> None:
    """x' = u, u = 1 from x0 = c; a stop rule ends runs at x > 1: they stop at t ~ 1 - c."""
    x, u, xd = ca.SX.sym("x"), ca.SX.sym("u"), ca.SX.sym("xd")
    plant = ca.Function("plant", [x, u], [u], ["x", "u"], ["xdot"])
    ctrl = ca.Function("ctrl", [x, xd], [ca.SX(1), xd + 1], ["x", "xd"], ["u", "xd_next"])
    loop = ClosedLoop(plant, ctrl, labels={"x": ["s"], "xd": ["count"]},
                      units={"x": ["m"], "xd": ["1"]})
    c = np.array([0.0, 0.5, -5.0])
    b = BatchResult(simulate_batch(loop, c[:, None], None, None, 2.0, 0.01, 1, backend="vm",
                                   stop=lambda t, rows: rows[:, -1, 0] > 1.0, progress=False))
    stopped = ~np.isnan(b.stopped_at)
    np.testing.assert_array_equal(stopped, [True, True, False])
    assert np.all(b.stopped_at[:2] >= 1.0 - c[:2] - 1e-9) and np.all(b.stopped_at[:2] <= 2.0)
    assert b.complete.tolist() == [False, False, True] and b.samples == 201
    np.testing.assert_allclose(b.column("count")[2], np.arange(201))  # xd counts samples
    assert b.xd.shape == (3, 201, 1) and np.isnan(b.xd[0, -1, 0])
    ds = b.to_xarray()
    assert ds["count"].attrs["group"] == "xd" and ds["count"].attrs["units"] == "1"
    np.testing.assert_allclose(ds["stopped_early_at_s"].values, b.stopped_at)
    df = b.to_dataframe(summary=True)
    np.testing.assert_allclose(df["count_final"], b.final("count"))
