"""Tests of the sampled-data closed-loop engine (slipwmr.engine, slipwmr.results).

No timings are asserted here; speed is the bench's business (python -m slipwmr.bench).
"""

from __future__ import annotations

import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from scipy.linalg import expm

import slipwmr.engine as E
from slipwmr.engine import (
    ClosedLoop,
    NonSmoothError,
    compile_function,
    find_compiler,
    simulate,
    simulate_batch,
    simulate_reference,
)
from slipwmr.errors import DivergenceError, InvalidParameterError
from slipwmr.results import SimResult

needs_cc = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")


@pytest.fixture(autouse=True)
def _private_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SLIPWMR_CACHE", str(tmp_path / "cache"))


# --- a linear plant under sampled-data PI state feedback, solvable exactly -------------
# x' = A x + B u, integral state xc' = r - C x, u = -K x + ki xc held over each sample.
A = np.array([[0.0, 1.0], [-4.0, -0.4]])
B = np.array([[0.0], [1.0]])
C = np.array([[1.0, 0.0]])
K = np.array([[1.5, 0.8]])
KI = 2.0
R = 0.7


def linear_loop() -> ClosedLoop:
    x = ca.SX.sym("x", 2)
    xc = ca.SX.sym("xc", 1)
    u = ca.SX.sym("u", 1)
    p = ca.SX.sym("p", 1)  # the reference r
    plant = ca.Function("plant", [x, u], [ca.mtimes(ca.DM(A), x) + ca.mtimes(ca.DM(B), u)],
                        ["x", "u"], ["xdot"])
    ctrl = ca.Function("ctrl", [x, xc], [-ca.mtimes(ca.DM(K), x) + KI * xc], ["x", "xc"], ["u"])
    cdyn = ca.Function("cdyn", [x, xc, u, p], [p - ca.mtimes(ca.DM(C), x)],
                       ["x", "xc", "u", "r"], ["xc_dot"])
    sig = ca.Function("sig", [x, xc, u], [x[0] - 0.0, u * x[1]], ["x", "xc", "u"],
                      ["pos", "power"])
    return ClosedLoop(plant, ctrl, cdyn, sig, labels={"x": ["q", "qd"], "xc": ["iq"],
                                                       "u": ["f"]},
                      units={"x": ["m", "m/s"], "xc": ["m*s"], "u": ["N"], "sig": ["m", "W"]})


def linear_exact(z0: np.ndarray, dt: float, n: int) -> np.ndarray:
    """Exact sample-instant states of the linear loop (block matrix exponential).

    With u and r constant on [t_k, t_k + dt), [z; u; 1]' = M [z; u; 1] is linear, so
    expm(M dt) maps [z_k; u_k; 1] to [z_{k+1}; u_k; 1] exactly.
    """
    Az = np.block([[A, np.zeros((2, 1))], [-C, np.zeros((1, 1))]])
    M = np.zeros((5, 5))
    M[:3, :3] = Az
    M[:3, 3:4] = np.vstack([B, [[0.0]]])
    M[2, 4] = R
    Ed = expm(M * dt)
    zs = [np.asarray(z0, float)]
    for _ in range(n):
        z = zs[-1]
        uk = float((-K @ z[:2])[0] + KI * z[2])
        zs.append(Ed[:3, :3] @ z + Ed[:3, 3] * uk + Ed[:3, 4])
    return np.array(zs)


def test_rk4_global_error_is_fourth_order() -> None:
    """Halving the RK4 sub-step divides the error against the exact sampled solution by 16."""
    loop = linear_loop()
    dt, n = 0.2, 25
    exact = linear_exact(np.array([1.0, 0.0, 0.0]), dt, n)
    errs = []
    for sub in (1, 2, 4):
        res = simulate(loop, [1.0, 0.0], [0.0], {"r": R}, n * dt, dt, sub, backend="vm")
        z = np.column_stack([res.x, res.xc])
        errs.append(np.abs(z - exact).max())
    r1, r2 = errs[0] / errs[1], errs[1] / errs[2]
    # O(h^4): ratio 2^4 = 16 up to higher-order terms (h up to 0.2 with |eig(A)| = 2)
    assert 13.0 < r1 < 19.0 and 14.5 < r2 < 17.5, (errs, r1, r2)
    assert errs[2] < 1e-5


def test_controller_state_is_integrated_with_the_plant() -> None:
    """xc follows the exact sampled-data solution, i.e. it is integrated in the sub-steps."""
    loop = linear_loop()
    dt, n = 0.05, 40
    res = simulate(loop, [0.3, -0.2], [0.1], {"r": R}, n * dt, dt, 8, backend="vm")
    exact = linear_exact(np.array([0.3, -0.2, 0.1]), dt, n)
    np.testing.assert_allclose(res.column("iq"), exact[:, 2], atol=1e-10)
    # integral action removes the steady-state error eventually
    long = simulate(loop, [0.3, -0.2], [0.1], {"r": R}, 40.0, 0.05, 4, record_every=100,
                    backend="vm")
    assert abs(long.final("q") - R) < 1e-3


def test_zero_order_hold_evaluates_the_controller_only_at_samples() -> None:
    """x' = u with u = x held: x_k = (1 + dt)^k exactly, not exp(t)."""
    x = ca.SX.sym("x")
    u = ca.SX.sym("u")
    loop = ClosedLoop(ca.Function("plant", [x, u], [u], ["x", "u"], ["xdot"]),
                      ca.Function("ctrl", [x], [x], ["x"], ["u"]))
    dt, n = 0.1, 20
    res = simulate(loop, [1.0], None, None, n * dt, dt, 3, backend="vm")
    k = np.arange(n + 1)
    np.testing.assert_allclose(res.x[:, 0], (1 + dt) ** k, rtol=1e-13)
    np.testing.assert_allclose(res.u[:, 0], res.x[:, 0], rtol=0)  # u_k computed from x_k
    assert abs(res.x[-1, 0] - math.exp(n * dt)) > 0.5  # a continuous controller would differ
    np.testing.assert_allclose(res.t, k * dt, rtol=0, atol=1e-15)


def test_record_every_subsamples_the_same_run() -> None:
    loop = linear_loop()
    full = simulate(loop, [1.0, 0.0], None, {"r": R}, 2.0, 0.01, 2, backend="vm")
    sub = simulate(loop, [1.0, 0.0], None, {"r": R}, 2.0, 0.01, 2, record_every=20,
                   backend="vm")
    np.testing.assert_allclose(sub.table(), full.table()[::20], rtol=0, atol=1e-14)
    with pytest.raises(InvalidParameterError):
        simulate(loop, [1.0, 0.0], None, {"r": R}, 2.0, 0.01, 2, record_every=30)


def blowup_loop() -> ClosedLoop:
    x = ca.SX.sym("x")
    u = ca.SX.sym("u")
    a = ca.SX.sym("a")
    return ClosedLoop(ca.Function("plant", [x, u, a], [a * x * x + u], ["x", "u", "a"],
                                  ["xdot"]),
                      ca.Function("ctrl", [x], [0 * x], ["x"], ["u"]),
                      labels={"x": ["s"]}, units={"x": ["m"]})


@pytest.mark.parametrize("backend", ["vm", pytest.param("compiled", marks=needs_cc)])
def test_divergence_raises_with_time_state_and_clean_partial(
    backend: E.Backend, tmp_path: Path
) -> None:
    """x' = x^2, x(0) = 1 blows up at t = 1; the run stops there without NaN rows."""
    loop = blowup_loop()
    with pytest.raises(DivergenceError) as ei:
        simulate(loop, [1.0], None, {"a": 1.0}, 2.0, 0.01, 4, backend=backend)
    err = ei.value
    assert 0.95 <= err.t <= 1.01
    part = err.partial
    assert isinstance(part, SimResult) and len(part) > 90
    assert np.isfinite(part.table()).all()
    assert part.t[-1] < err.t
    assert part.divergence is not None and part.divergence.t == err.t
    part.to_csv(tmp_path / "p.csv")
    assert "nan" not in (tmp_path / "p.csv").read_text().lower()


def test_bounds_count_as_divergence(tmp_path: Path) -> None:
    """x' = x from 1 leaves x <= 10 at t = ln 10; detection is on the recorded grid."""
    loop = blowup_loop()
    x = ca.SX.sym("x")
    u = ca.SX.sym("u")
    lin = ClosedLoop(ca.Function("plant", [x, u], [x + u], ["x", "u"], ["xdot"]),
                     loop.controller, labels={"x": ["s"]})
    with pytest.raises(DivergenceError) as ei:
        simulate(lin, [1.0], None, None, 5.0, 0.01, 4, bounds={"s": (-10.0, 10.0)},
                 backend="vm")
    assert math.log(10) <= ei.value.t <= math.log(10) + 0.01 + 1e-12
    assert ei.value.state[0] > 10.0
    assert ei.value.partial.x.max() <= 10.0
    res = simulate(lin, [1.0], None, None, 5.0, 0.01, 4, bounds={"s": (-10.0, 10.0)},
                   backend="vm", on_divergence="truncate")
    assert res.divergence is not None and res.divergence.reason == "bound s"
    with pytest.raises(InvalidParameterError):
        simulate(lin, [1.0], None, None, 1.0, 0.01, 4, bounds={"nope": (0, 1)})
    # starting outside the bounds: diverged at t = 0, an empty (but valid) partial result
    with pytest.raises(DivergenceError) as e0:
        simulate(lin, [11.0], None, None, 1.0, 0.01, 4, bounds={"s": (-10.0, 10.0)},
                 backend="vm")
    assert e0.value.t == 0.0 and len(e0.value.partial) == 0
    back = SimResult.from_npz(e0.value.partial.to_npz(tmp_path / "empty.npz"))
    assert len(back) == 0 and back.columns == e0.value.partial.columns


def test_csv_and_npz_round_trip_with_units(tmp_path: Path) -> None:
    loop = linear_loop()
    res = simulate(loop, [1.0, 0.0], None, {"r": R}, 1.0, 0.05, 2, backend="vm")
    assert res.columns == ("t", "q", "qd", "iq", "f", "pos", "power")
    path = res.to_csv(tmp_path / "run.csv")
    header = path.read_text().splitlines()[0]
    assert header == "t [s],q [m],qd [m/s],iq [m*s],f [N],pos [m],power [W]"
    names, units, data = SimResult.read_csv_table(path)
    assert names == list(res.columns) and units[1] == "m"
    np.testing.assert_array_equal(data, res.table())  # repr() round-trips doubles exactly
    back = SimResult.from_npz(res.to_npz(tmp_path / "run.npz"))
    np.testing.assert_array_equal(back.table(), res.table())
    assert back.names == res.names and back.units == res.units
    assert back.unit("power") == "W" and res.column("t") is res.t
    assert back.meta["params"] == {"r": {"r[0]": R}} and back.meta["substeps"] == 2


def test_batch_equals_loop_of_single_runs() -> None:
    loop = linear_loop()
    rng = np.random.default_rng(4)
    x0s = rng.uniform(-1, 1, (7, 2))
    rs = rng.uniform(0, 1, 7)
    batch = simulate_batch(loop, x0s, None, {"r": rs[:, None]}, 1.0, 0.02, 3, backend="vm",
                           n_threads=2)
    assert len(batch) == 7
    for j in range(7):
        one = simulate(loop, x0s[j], None, {"r": rs[j]}, 1.0, 0.02, 3, backend="vm")
        np.testing.assert_array_equal(batch[j].table(), one.table())
    # a list of parameter dicts with one shared initial state broadcasts too
    batch2 = simulate_batch(loop, x0s[0], None, [{"r": r} for r in rs[:3]], 1.0, 0.02, 3,
                            backend="vm")
    np.testing.assert_array_equal(batch2[2].table(), simulate(
        loop, x0s[0], None, {"r": rs[2]}, 1.0, 0.02, 3, backend="vm").table())


def test_batch_truncates_diverged_runs_individually() -> None:
    loop = blowup_loop()
    runs = simulate_batch(loop, [[1.0], [0.1], [2.0]], np.zeros((3, 0)), {"a": 1.0}, 1.5,
                          0.01, 4, backend="vm")
    assert runs[1].divergence is None and len(runs[1]) == 151
    assert runs[0].divergence is not None and runs[2].divergence is not None
    assert runs[2].divergence.t < runs[0].divergence.t
    with pytest.raises(DivergenceError):
        simulate_batch(loop, [[0.1], [2.0]], None, {"a": 1.0}, 1.5, 0.01, 4, backend="vm",
                       on_divergence="raise")


@needs_cc
def test_compiled_equals_vm() -> None:
    loop = linear_loop()
    args = ([0.5, -0.5], [0.2], {"r": R}, 3.0, 0.01, 5)
    vm = simulate(loop, *args, backend="vm")
    cc = simulate(loop, *args, backend="compiled")
    assert cc.meta["backend"] == "compiled" and vm.meta["backend"] == "vm"
    np.testing.assert_allclose(cc.table(), vm.table(), rtol=0, atol=1e-12)
    many = simulate_batch(loop, [[0.5, -0.5], [0.1, 0.0]], [0.2], {"r": R}, 3.0, 0.01, 5,
                          backend="compiled")
    np.testing.assert_allclose(many[0].table(), vm.table(), rtol=0, atol=1e-12)
    # one sub-step per sample: the VM graph unrolls blocks of samples, the C one folds
    vm1 = simulate(loop, *args[:5], 1, 10, backend="vm")
    cc1 = simulate(loop, *args[:5], 1, 10, backend="compiled")
    np.testing.assert_allclose(cc1.table(), vm1.table(), rtol=0, atol=1e-12)


@needs_cc
def test_second_build_is_a_cache_load() -> None:
    """A fresh loop with the same configuration loads the library built before."""
    first = linear_loop().build(3, 50, 2, "compiled")[1]
    second = linear_loop().build(3, 50, 2, "compiled")[1]
    assert not first.cache_hit and second.cache_hit
    assert second.library == first.library and first.library is not None
    assert first.library.parent == E.cache_dir()
    other = linear_loop().build(4, 50, 2, "compiled")[1]
    assert not other.cache_hit and other.library != first.library


@needs_cc
def test_a_rejected_optional_flag_is_dropped_not_a_fallback(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """A compiler that refuses an optional flag still gives a compiled library."""
    bogus = "-fslipwmr-no-such-flag"
    monkeypatch.setattr(E, "OPTIONAL_CFLAGS", frozenset({bogus}))
    f = linear_loop().horizon_function(linear_loop().kernels(1), 2, 1)
    fc, info = compile_function(f, cflags=("-O1", bogus, "-fPIC", "-shared"), require=True,
                                directory=tmp_path)
    assert info.backend == "compiled" and info.library is not None
    z0, Pd = np.array([1.0, 0.0, 0.0]), np.r_[R, 0.05]
    np.testing.assert_allclose(np.array(fc(z0, Pd)), np.array(f(z0, Pd)), rtol=0, atol=1e-14)
    monkeypatch.setattr(E, "OPTIONAL_CFLAGS", frozenset())
    with pytest.raises(E.SlipwmrError, match="compilation failed"):
        compile_function(f, cflags=("-O1", bogus, "-fPIC", "-shared"), require=True,
                         directory=tmp_path)


def test_without_compiler_falls_back_to_vm_and_warns_once(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(E, "find_compiler", lambda: None)
    monkeypatch.setattr(E, "_warned_vm", False)
    loop = linear_loop()
    with pytest.warns(RuntimeWarning, match="no C compiler"):
        res = simulate(loop, [1.0, 0.0], None, {"r": R}, 0.5, 0.05, 2)
    assert res.meta["backend"] == "vm"
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        simulate(linear_loop(), [1.0, 0.0], None, {"r": R}, 0.5, 0.05, 2)
    with pytest.raises(E.SlipwmrError):
        compile_function(loop.horizon_function(loop.kernels(1), 2, 1), require=True)


def pendulum_loop() -> ClosedLoop:
    """A smooth nonlinear loop: damped pendulum, PI + velocity feedback, filtered signal."""
    x = ca.SX.sym("x", 2)
    xc = ca.SX.sym("xc", 2)  # integral of error, low-pass filtered angle
    u = ca.SX.sym("u")
    p = ca.SX.sym("p", 3)  # g/l, damping, filter time constant
    plant = ca.Function("plant", [x, u, p], [ca.vertcat(x[1], -p[0] * ca.sin(x[0])
                                                         - p[1] * x[1] + u)],
                        ["x", "u", "p"], ["xdot"])
    ctrl = ca.Function("ctrl", [x, xc], [-3.0 * (xc[1] - 0.5) - 1.2 * x[1] - 1.0 * xc[0]],
                       ["x", "xc"], ["u"])
    cdyn = ca.Function("cdyn", [x, xc, u, p],
                       [ca.vertcat(xc[1] - 0.5, (x[0] - xc[1]) / p[2])],
                       ["x", "xc", "u", "p"], ["xc_dot"])
    return ClosedLoop(plant, ctrl, cdyn)


def test_reference_agrees_with_engine_within_the_rk4_error_estimate() -> None:
    """Engine vs CVODES reference, tolerance from the RK4 error itself.

    RK4's global error is e(h) = c h^4 + O(h^5), so y_h - y_{h/2} = (15/16) e(h):
    Richardson's estimate of the engine's error is 16/15 |y_h - y_{h/2}|. The
    reference runs at rtol 1e-11, atol 1e-13 (error ~1e-10 over this horizon), so the
    engine-vs-reference difference must be below 2x the Richardson estimate plus 1e-8.
    The same bound is then checked on the finer run, which is 16x tighter.
    """
    loop = pendulum_loop()
    args = ([1.0, 0.0], [0.0, 0.0], {"p": [9.81, 0.2, 0.05]}, 4.0, 0.02)
    ref = simulate_reference(loop, *args)
    coarse = simulate(loop, *args, 2, backend="vm")
    fine = simulate(loop, *args, 4, backend="vm")
    est = 16 / 15 * np.abs(coarse.table() - fine.table()).max()
    assert 1e-9 < est < 1e-3  # the estimate is meaningful (above the reference's error)
    d_coarse = np.abs(coarse.table() - ref.table()).max()
    d_fine = np.abs(fine.table() - ref.table()).max()
    assert d_coarse <= 2 * est + 1e-8
    assert d_fine <= 2 * est / 16 + 1e-8
    assert ref.meta["backend"] == "reference-cvodes"


def test_reference_refuses_switching_right_hand_sides() -> None:
    x = ca.SX.sym("x")
    u = ca.SX.sym("u")
    plant = ca.Function("plant", [x, u], [-ca.sign(x) + u], ["x", "u"], ["xdot"])
    loop = ClosedLoop(plant, ca.Function("ctrl", [x], [ca.sign(x)], ["x"], ["u"]))
    assert loop.discontinuities() == ["sign"]
    with pytest.raises(NonSmoothError, match="sign"):
        simulate_reference(loop, [1.0], None, None, 1.0, 0.1)
    # a switching *controller* is fine: it is held over each sample
    ok = ClosedLoop(ca.Function("plant", [x, u], [u], ["x", "u"], ["xdot"]), loop.controller)
    assert ok.discontinuities() == []
    simulate_reference(ok, [1.0], None, None, 1.0, 0.1)


def test_loop_validation_and_default_labels() -> None:
    loop = linear_loop()
    assert loop.params == {"r": (1, 1)}
    assert loop.columns[0] == "t"
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u")
    plant = ca.Function("plant", [x, u], [x * u], ["x", "u"], ["xdot"])
    sig = ca.Function("sig", [x, u], [x, u], ["x", "u"], ["v", "w"])
    lp = ClosedLoop(plant, ca.Function("c", [x], [x[0]], ["x"], ["u"]), signals=sig)
    assert lp.columns == ("t", "x[0]", "x[1]", "u[0]", "v[0]", "v[1]", "w")
    with pytest.raises(InvalidParameterError, match="duplicate"):
        ClosedLoop(plant, lp.controller, signals=sig, labels={"sig": ["a", "a", "b"]})
    with pytest.raises(InvalidParameterError):
        ClosedLoop(plant, ca.Function("c", [x], [x], ["x"], ["u"]))
    with pytest.raises(InvalidParameterError, match="missing"):
        loop.pack_params({})


def test_batch_progress_line_goes_to_stderr(capsys: pytest.CaptureFixture[str]) -> None:
    loop = linear_loop()
    x0s = np.tile([1.0, 0.0], (12, 1))
    simulate_batch(loop, x0s, None, {"r": R}, 0.2, 0.02, 1, backend="vm", n_threads=2,
                   progress=True)
    err = capsys.readouterr().err
    assert "12/12 runs" in err and err.endswith("\n")
    simulate_batch(loop, x0s, None, {"r": R}, 0.2, 0.02, 1, backend="vm", n_threads=2)
    assert capsys.readouterr().err == ""  # not a terminal: silent by default


def test_grid_must_be_whole_samples() -> None:
    loop = linear_loop()
    with pytest.raises(InvalidParameterError, match="multiple"):
        simulate(loop, [1.0, 0.0], None, {"r": R}, 1.0, 0.3, 1)
    with pytest.raises(InvalidParameterError):
        simulate(loop, [1.0, 0.0], None, {"r": R}, 1.0, 0.1, 0)
    with pytest.raises(InvalidParameterError, match="initial state"):
        simulate(loop, [1.0], None, {"r": R}, 1.0, 0.1, 1)


def test_full_plant_from_generated_runs_with_manifest_labels() -> None:
    """The engine on the real emitted plant (skipped until generated/ has it)."""
    import slipwmr

    try:
        names = slipwmr.functions()
    except slipwmr.SlipwmrError:
        names = []
    if "model_full_rhs" not in names:
        pytest.skip("generated/model_full_rhs not emitted yet")
    x = ca.SX.sym("x", 8)
    tau = ca.SX.sym("tau", 2)
    hold = ca.Function("hold", [x, tau], [tau], ["x", "tau"], ["u"])
    loop = ClosedLoop.from_generated("model_full_rhs", hold)
    info = slipwmr.describe("model_full_rhs")
    assert loop.labels["x"] == info.input("x").labels
    p = {"m": 17.0, "I": 0.537, "I_w": 0.0023, "b": 0.24, "d": 0.05, "r": 0.095,
         "K1x": 25.0, "K2x": 1.5, "K3x": 10.0, "K4x": 0.5, "K1y": 50.0, "K2y": 1.3,
         "K3y": 8.0, "K4y": 0.3, "eps_v": 0.01}
    pv = [p[s] for s in info.input("p").labels]
    x0 = [0, 0, 0, 0, 2.0, 2.0, 2.0 / 0.095, 2.0 / 0.095]
    res = simulate(loop, x0, None, {"p": pv, "tau": [0.4, 0.1]}, 0.2, 1e-3, 1, backend="vm")
    assert np.isfinite(res.table()).all() and res.final(loop.labels["x"][0]) > 0.3
    # the real plant is smooth (|v| regularised by sqrt(v^2 + eps_v^2)): the reference
    # applies; RK4 at h = 1e-3 s vs CVODES within twice the Richardson estimate (see the
    # pendulum test for the argument), plus the reference's own 1e-9
    args = (x0, None, {"p": pv, "tau": [0.4, 0.1]}, 0.5, 1e-3)
    assert loop.discontinuities() == []
    ref = simulate_reference(loop, *args, record_every=10)
    h1 = simulate(loop, *args, 1, record_every=10, backend="vm")
    h2 = simulate(loop, *args, 2, record_every=10, backend="vm")
    est = 16 / 15 * np.abs(h1.x - h2.x).max()
    assert np.abs(h1.x - ref.x).max() <= 2 * est + 1e-9


def test_engine_modules_import_without_sympy_or_scipy() -> None:
    """The engine is runtime (casadi + numpy); the bench imports its dev tools lazily."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in ('sympy', 'scipy', 'matplotlib', 'derive'):\n"
        "            raise ImportError('blocked ' + name)\n"
        "sys.meta_path.insert(0, Block())\n"
        "import slipwmr.engine, slipwmr.results\n"
    )
    root = Path(__file__).resolve().parent.parent
    proc = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True,
                          text=True)
    assert proc.returncode == 0, proc.stderr


def test_turning_loop_from_generated_vm_equals_compiled() -> None:
    """The Sec. 3.2 loop (observer sgn in xc_dot): VM == C, reference refuses it."""
    import slipwmr
    from benchmarks.bench import toolkit_gains, toolkit_params

    try:
        names = slipwmr.functions()
    except slipwmr.SlipwmrError:
        names = []
    need = ("turning_controller", "turning_controller_dynamics", "turning_signals")
    if not all(n in names for n in need):
        pytest.skip("generated/ has no turning functions yet")
    loop = ClosedLoop.from_generated("model_full_rhs", *need)
    p_full, gains = toolkit_params(), toolkit_gains()
    p = [p_full[s] for s in slipwmr.describe("model_full_rhs").input("p").labels]
    g = [gains[s] for s in slipwmr.describe("turning_controller").input("gains").labels]
    x0 = [0, 0, 0, 0, 2.0, 2.0, 2.0 / 0.095, 2.0 / 0.095]
    args = (x0, [0.0, 0.0, 0.0], {"p": p, "gains": g}, 0.02, 1e-4, 10, 10)
    vm = simulate(loop, *args, backend="vm")
    if find_compiler() is not None:
        cc = simulate(loop, *args, backend="compiled")
        np.testing.assert_allclose(cc.table(), vm.table(), rtol=0, atol=1e-9)
    assert "sign" in loop.discontinuities()
    with pytest.raises(NonSmoothError):
        simulate_reference(loop, *args[:5])


# --- issue 12.1 (engine parts) and the module docstring -----------------------------


def test_a_numpy_controller_is_refused_with_the_way_to_run_it() -> None:
    loop = linear_loop()
    with pytest.raises(InvalidParameterError, match="controller must be a casadi.Function; "
                       "for a numpy controller use slipwmr.stepper.Stepper"):
        ClosedLoop(loop.plant, lambda x: -x)  # type: ignore[arg-type]
    with pytest.raises(InvalidParameterError, match="plant must be a casadi.Function"):
        ClosedLoop(np.eye(2), loop.controller)  # type: ignore[arg-type]


class _Negate(ca.Callback):
    """A Python callback (not code-generatable): y = -x."""

    def __init__(self) -> None:
        ca.Callback.__init__(self)
        self.construct("negate", {})

    def get_n_in(self) -> int:
        return 1

    def get_n_out(self) -> int:
        return 1

    def eval(self, arg: list[ca.DM]) -> list[ca.DM]:
        return [-arg[0]]


def test_a_callback_controller_runs_in_the_vm_and_says_why_once(
    capfd: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(E, "_warned_callback", False)
    cb = _Negate()
    xm = ca.MX.sym("x")
    ctrl = ca.Function("cb_ctrl", [xm], [cb(xm)], ["x"], ["u"])
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    loop = ClosedLoop(ca.Function("plant", [x, u], [u], ["x", "u"], ["xdot"]), ctrl)
    assert loop.callbacks == ["negate"]
    with pytest.warns(RuntimeWarning, match="Callback negate.*cannot be code-generated"):
        res = simulate(loop, [1.0], None, None, 1.0, 0.1, 1)
    assert res.meta["backend"] == "vm"
    np.testing.assert_allclose(res.x[:, 0], 0.9 ** np.arange(11), rtol=1e-13)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # said once
        simulate(ClosedLoop(loop.plant, ctrl), [1.0], None, None, 1.0, 0.1, 2)
    with pytest.raises(InvalidParameterError, match="backend='vm'"):
        simulate(loop, [1.0], None, None, 1.0, 0.1, 3, backend="compiled")
    out = capfd.readouterr()
    assert "#error" not in out.out + out.err and "cannot be code generated" not in out.out


def test_parameters_by_entry_label() -> None:
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    p = ca.SX.sym("p", 3)
    plant = ca.Function("plant", [x, u, p], [-p[0] * x + p[1] * u + p[2]], ["x", "u", "p"],
                        ["xdot"])
    loop = ClosedLoop(plant, ca.Function("c", [x], [-x], ["x"], ["u"]),
                      labels={"p": ["m", "c", "f"]})
    by_label = loop.pack_params({"p": {"f": 3.0, "m": 10.0, "c": 2.0}})
    np.testing.assert_array_equal(by_label, [10.0, 2.0, 3.0])
    np.testing.assert_array_equal(by_label, loop.pack_params({"p": [10.0, 2.0, 3.0]}))
    with pytest.raises(InvalidParameterError, match="unknown entry 'mass'.*m, c, f"):
        loop.pack_params({"p": {"mass": 1.0, "m": 10.0, "c": 2.0, "f": 3.0}})
    with pytest.raises(InvalidParameterError, match="missing entr.*'c', 'f'"):
        loop.pack_params({"p": {"m": 10.0}})
    with pytest.raises(InvalidParameterError, match="not a number"):
        loop.pack_params({"p": {"m": "heavy", "c": 2.0, "f": 3.0}})
    a = simulate(loop, [1.0], None, {"p": {"m": 1.0, "c": 2.0, "f": 0.5}}, 0.5, 0.05, 1,
                 backend="vm")
    b = simulate(loop, [1.0], None, {"p": [1.0, 2.0, 0.5]}, 0.5, 0.05, 1, backend="vm")
    np.testing.assert_array_equal(a.table(), b.table())
    runs = simulate_batch(loop, [[1.0], [2.0]], None, {"p": {"m": 1.0, "c": 2.0, "f": 0.5}},
                          0.5, 0.05, 1, backend="vm")
    np.testing.assert_array_equal(runs[0].table(), a.table())


def test_port_docs_from_the_manifest_reach_the_result_meta() -> None:
    """The manifest's per-entry meanings (``PortInfo.docs``) reach ``loop.docs``, meta["docs"]."""
    import slipwmr
    from slipwmr import generated as gen

    info = gen.describe("model_full_rhs")
    x, tau = ca.SX.sym("x", 8), ca.SX.sym("tau", 2)
    hold = ca.Function("hold", [x, tau], [tau], ["x", "tau"], ["u"])
    loop = ClosedLoop.from_generated("model_full_rhs", hold, signals="model_full_forces")
    first = loop.labels["x"][0]
    assert loop.docs["x"] == info.input("x").docs and all(loop.docs["x"])
    assert len(loop.docs["sig"]) == loop.nsig
    assert loop.docs["p"] == info.input("p").docs
    assert "right wheel" in " ".join(loop.docs["x"])  # wheel 1 is the right wheel
    p = {lb: 1.0 for lb in loop.param_labels["p"]}
    res = simulate(loop, [0.0] * 8, None, {"p": p, "tau": [0.0, 0.0]}, 0.01, 1e-3, 1,
                   backend="vm")
    assert res.meta["docs"][first] == info.input("x").docs[0]
    assert set(res.meta["docs"]) == set(res.columns) - {"t"}
    # an overridden group has no manifest meanings any more
    lp2 = ClosedLoop.from_generated("model_full_rhs", hold, labels={"u": ["a", "b"]})
    assert "u" not in lp2.docs and "x" in lp2.docs
    assert slipwmr.describe("model_full_rhs").inputs == info.inputs


def test_the_module_docstring_example_runs(tmp_path: Path,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    """The example in slipwmr.engine's docstring, executed as written (in tmp_path)."""
    import textwrap

    import slipwmr

    if "model_full_forces" not in slipwmr.functions():
        pytest.skip("generated/ has no model_full_forces")
    lines = E.__doc__.split("::\n", 1)[1].splitlines()[1:]
    block = []
    for ln in lines:
        if ln and not ln.startswith("    "):
            break
        block.append(ln)
    monkeypatch.chdir(tmp_path)
    scope: dict[str, object] = {}
    exec(compile(textwrap.dedent("\n".join(block)), "engine-docstring", "exec"), scope)
    res = scope["res"]
    assert isinstance(res, SimResult) and len(res) == 201 and res.unit("F3") == "N"
    header = (tmp_path / "run.csv").read_text().splitlines()[0]
    assert header.startswith("t [s],") and "F3 [N]" in header
