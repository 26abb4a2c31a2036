"""The engine roles t, xd, w, early stopping, and the chunked horizon.

Each loop here has a closed-form answer, so every assertion is against an exact
(or RK4-exact) value, on both backends where a compiler exists.
"""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import slipwmr.engine as E
from slipwmr.engine import ClosedLoop, compile_function, find_compiler, simulate, simulate_batch
from slipwmr.errors import InvalidParameterError

needs_cc = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")
BACKENDS = ["vm", pytest.param("compiled", marks=needs_cc)]


@pytest.fixture(autouse=True)
def _private_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SLIPWMR_CACHE", str(tmp_path / "cache"))


def _sx(name: str, n: int = 1) -> ca.SX:
    return ca.SX.sym(name, n)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("substeps", [1, 3])
def test_time_input_reaches_controller_plant_and_signals(backend: E.Backend,
                                                         substeps: int) -> None:
    """x1' = u with u = t_k held; x2' = t^3 at the RK4 stage times; sig = t at the row.

    Exact: x1_n = dt^2 n(n-1)/2 (the held sample times summed), x2 = t^4/4 (RK4 on a
    pure quadrature is Simpson's rule, exact for cubics), sig == the t column.
    """
    x, u, t = _sx("x", 2), _sx("u"), _sx("t")
    plant = ca.Function("plant", [x, u, t], [ca.vertcat(u, t**3)], ["x", "u", "t"], ["xdot"])
    ctrl = ca.Function("ctrl", [x, t], [t], ["x", "t"], ["u"])
    sig = ca.Function("sig", [x, u, t], [t], ["x", "u", "t"], ["clock"])
    loop = ClosedLoop(plant, ctrl, signals=sig)
    assert loop.uses_t and loop.columns == ("t", "x[0]", "x[1]", "u[0]", "clock")
    dt, n = 0.01, 150
    res = simulate(loop, [0.0, 0.0], None, None, n * dt, dt, substeps, record_every=5,
                   backend=backend)
    k = np.arange(0, n + 1, 5)
    np.testing.assert_allclose(res.x[:, 0], dt**2 * k * (k - 1) / 2, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(res.x[:, 1], res.t**4 / 4, rtol=1e-11, atol=1e-15)
    np.testing.assert_allclose(res.column("clock"), res.t, rtol=1e-15, atol=0)
    np.testing.assert_allclose(res.u[:, 0], k * dt, rtol=1e-15, atol=0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_discrete_state_is_updated_at_samples(backend: E.Backend) -> None:
    """xd_{k+1} = xd_k + x_k with x' = 1: x_k = k dt, xd_k = xd0 + dt k(k-1)/2."""
    x, xd, u = _sx("x"), _sx("xd"), _sx("u")
    plant = ca.Function("plant", [x, u], [u], ["x", "u"], ["xdot"])
    ctrl = ca.Function("ctrl", [x, xd], [1 + 0 * x, xd + x], ["x", "xd"], ["u", "xd_next"])
    loop = ClosedLoop(plant, ctrl, labels={"xd": ["acc"]}, units={"xd": ["m"]})
    assert loop.nxd == 1 and loop.columns == ("t", "x[0]", "acc", "u[0]")
    dt, n = 0.1, 40
    res = simulate(loop, [0.0], None, None, n * dt, dt, 2, backend=backend, xd0=[5.0])
    k = np.arange(n + 1)
    np.testing.assert_allclose(res.x[:, 0], k * dt, rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(res.column("acc"), 5.0 + dt * k * (k - 1) / 2, rtol=1e-13)
    assert res.unit("acc") == "m" and res.xd.shape == (n + 1, 1)
    assert res.table().shape == (n + 1, 4)
    # batch: xd0 per run
    runs = simulate_batch(loop, [0.0], None, None, n * dt, dt, 2, backend=backend,
                          xd0=[[0.0], [1.0]])
    np.testing.assert_allclose(runs[1].column("acc") - runs[0].column("acc"), 1.0)
    with pytest.raises(InvalidParameterError, match="xd_next"):
        ClosedLoop(plant, ca.Function("c", [x, xd], [xd], ["x", "xd"], ["u"]))


@pytest.mark.parametrize("backend", BACKENDS)
def test_per_sample_input_w(backend: E.Backend) -> None:
    """x' = u with u = w_k: x_k = dt * (w_0 + ... + w_{k-1}); batch shared or per run."""
    x, u, w = _sx("x"), _sx("u"), _sx("w")
    plant = ca.Function("plant", [x, u], [u], ["x", "u"], ["xdot"])
    ctrl = ca.Function("ctrl", [x, w], [w], ["x", "w"], ["u"])
    loop = ClosedLoop(plant, ctrl)
    rng = np.random.default_rng(11)
    dt, n, re = 0.01, 120, 4
    W = rng.normal(size=(n, 1))
    res = simulate(loop, [0.0], None, None, n * dt, dt, 3, re, backend=backend, w=W)
    cum = np.concatenate([[0.0], np.cumsum(W[:, 0])]) * dt
    np.testing.assert_allclose(res.x[:, 0], cum[::re], rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(res.u[:-1, 0], W[::re, 0])
    assert res.u[-1, 0] == W[-1, 0]  # t_final row: the last row held
    W1 = np.vstack([W, [[7.0]]])  # one more row: seen by the row at t_final
    assert simulate(loop, [0.0], None, None, n * dt, dt, 3, re, backend=backend,
                    w=W1).u[-1, 0] == 7.0
    Wb = rng.normal(size=(3, n, 1))
    runs = simulate_batch(loop, [0.0], None, None, n * dt, dt, 3, re, backend=backend, w=Wb)
    for j in range(3):
        one = simulate(loop, [0.0], None, None, n * dt, dt, 3, re, backend=backend, w=Wb[j])
        np.testing.assert_array_equal(runs[j].table(), one.table())
    shared = simulate_batch(loop, np.zeros((2, 1)), None, None, n * dt, dt, 3, re,
                            backend=backend, w=W)
    np.testing.assert_array_equal(shared[1].table(), res.table())
    with pytest.raises(InvalidParameterError, match="one row per sample"):
        simulate(loop, [0.0], None, None, n * dt, dt, 3, re, w=W[:-1])
    with pytest.raises(InvalidParameterError, match="pass w="):
        simulate(loop, [0.0], None, None, n * dt, dt, 3, re)


def _ramp_loop() -> ClosedLoop:
    x, u, a = _sx("x"), _sx("u"), _sx("a")
    return ClosedLoop(ca.Function("plant", [x, u, a], [a + 0 * u], ["x", "u", "a"], ["xdot"]),
                      ca.Function("ctrl", [x], [0 * x], ["x"], ["u"]))


@pytest.mark.parametrize("backend", BACKENDS)
def test_stop_finishes_runs_early_and_drops_them(backend: E.Backend) -> None:
    """x' = a from 0 crosses 1 at t = 1/a; each run stops after the chunk where it did."""
    loop = _ramp_loop()
    rates = np.array([4.0, 1.0, 0.25])
    seen: list[int] = []

    def stop(t: np.ndarray, rows: np.ndarray) -> np.ndarray:
        assert rows.shape[1] == t.size and rows.shape[2] == loop.nrow
        seen.append(rows.shape[0])
        return rows[:, -1, 0] > 1.0

    dt, T = 0.01, 2.0
    runs = simulate_batch(loop, [0.0], None, {"a": rates[:, None]}, T, dt, 1, backend=backend,
                          stop=stop)
    full = simulate_batch(loop, [0.0], None, {"a": rates[:, None]}, T, dt, 1, backend=backend)
    assert seen[0] == 3 and seen[-1] == 1 and sorted(seen, reverse=True) == seen
    for j, a in enumerate(rates):
        n = len(runs[j])
        np.testing.assert_array_equal(runs[j].table(), full[j].table()[:n])  # a prefix
        if 1.0 / a < T:
            assert runs[j].x[-1, 0] > 1.0 and n < len(full[j])
            assert runs[j].meta["stopped_early_at_s"] == runs[j].t[-1]
            assert runs[j].x[-1, 0] - 1.0 < a * dt * max(E.CHUNK_SIZES)  # within one chunk
        else:
            assert "stopped_early_at_s" not in runs[j].meta and n == len(full[j])
    with pytest.raises(InvalidParameterError, match="flags"):
        simulate_batch(loop, [0.0], None, {"a": rates[:, None]}, T, dt, 1, backend=backend,
                       stop=lambda t, rows: [True])


@needs_cc
def test_every_t_final_uses_one_library_and_the_same_numbers(tmp_path: Path) -> None:
    """Issue 11.12b: the horizon is a loop count; a longer run extends a shorter one."""
    x, u = _sx("x"), _sx("u")
    loop = ClosedLoop(ca.Function("plant", [x, u], [-x + u], ["x", "u"], ["xdot"]),
                      ca.Function("ctrl", [x], [ca.sin(3 * x)], ["x"], ["u"]))
    runs = {T: simulate(loop, [1.0], None, None, T, 0.01, 2, 2, backend="compiled")
            for T in (0.02, 1.3, 2.7, 13.0)}
    libs = sorted(E.cache_dir().glob("*.so"))
    assert len(libs) == 1, libs
    for T in (0.02, 1.3, 2.7):
        n = len(runs[T])
        np.testing.assert_array_equal(runs[T].table(), runs[13.0].table()[:n])
    # the chunks compute exactly what the former whole-horizon call computed
    n_rec = 650
    H = loop.horizon_function(loop.kernels(2), n_rec, 2)
    Hc, _ = compile_function(H, require=True, directory=tmp_path)
    rows = np.asarray(Hc([1.0], [0.01]))
    np.testing.assert_array_equal(rows.T, runs[13.0].table()[:, 1:])
