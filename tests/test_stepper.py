"""Tests of slipwmr.stepper: parameters by name, the compiled step, the Python loop."""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import slipwmr
from slipwmr.engine import ClosedLoop, simulate
from slipwmr.errors import DivergenceError, InvalidParameterError
from slipwmr.params import RobotParams
from slipwmr.stepper import Stepper, TyreParams, named_params, run_python_loop

P_FULL = slipwmr.describe("model_full_rhs").input("p").labels


@pytest.fixture(autouse=True)
def _private_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SLIPWMR_CACHE", str(tmp_path / "cache"))


def by_label(v: np.ndarray) -> dict[str, float]:
    return dict(zip(P_FULL, v.tolist(), strict=True))


def test_named_params_derive_friction_from_mass_and_mu() -> None:
    default = by_label(named_params(P_FULL))
    assert default == TyreParams().p_full(RobotParams())  # the Sec. 4.1 defaults
    rng = np.random.default_rng(3)
    for m, mu, g in rng.uniform((5, 0.1, 9.0), (40, 1.2, 10.0), (5, 3)):
        p = by_label(named_params(P_FULL, {"m": m, "mu": mu, "g": g}))
        assert p["m"] == m and p["K1y"] == pytest.approx(mu * m * g, rel=1e-15)
        assert p["K1x"] == pytest.approx(mu * m * g / 2, rel=1e-15)
    heavy = by_label(named_params(P_FULL, {"m": 34.0}))  # m alone moves the friction
    assert heavy["K1y"] == pytest.approx(2 * default["K1y"]) and heavy["I"] == default["I"]
    # dataclasses, dicts and their mix give the same vector; later sources win
    a = named_params(P_FULL, RobotParams(m=25.0, r=0.12), TyreParams(mu=0.8, B_lat=8.0))
    b = named_params(P_FULL, {"m": 25.0, "r": 0.12, "mu": 0.8, "B_lat": 8.0})
    c = named_params(P_FULL, {"m": 1.0}, RobotParams(m=25.0, r=0.12), {"mu": 0.8, "K3y": 8.0})
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, c)
    assert by_label(a)["K3y"] == 8.0 and by_label(a)["r"] == 0.12
    # an explicit label overrides what would be derived
    assert by_label(named_params(P_FULL, {"mu": 0.8, "K1x": 3.0}))["K1x"] == 3.0
    design = slipwmr.describe("model_design_rhs").input("p").labels
    pd_ = dict(zip(design, named_params(design, {"beta": -20.0, "m": 10.0}), strict=True))
    assert pd_["beta"] == -20.0 and pd_["alpha"] == 20.0 and pd_["m"] == 10.0


@pytest.mark.parametrize("src, match", [
    ({"mass": 3.0}, "unknown parameter 'mass'"),
    ({"m": -1.0}, "robot.m"),
    ({"mu": 0.0}, "tyre.mu"),
    ({"m": "heavy"}, "must be a number"),
    ({"K1x": float("nan")}, "finite"),
    ([1.0, 2.0], "dict or a params dataclass"),
])
def test_named_params_refuse_bad_input(src: object, match: str) -> None:
    with pytest.raises(InvalidParameterError, match=match):
        named_params(P_FULL, src)


def test_stepper_equals_the_engine_on_the_full_slip_plant() -> None:
    """Same RK4 arithmetic: the Stepper's loop reproduces simulate() to rounding."""
    params = {"m": 21.0, "mu": 0.6}
    st = Stepper("model_full_rhs", 2e-3, substeps=3, params=params)
    rng = np.random.default_rng(8)
    taus = rng.uniform(-0.5, 1.0, (2,))
    x = ca.SX.sym("x", 8)
    hold = ca.Function("hold", [x], [ca.DM(taus)], ["x"], ["u"])
    loop = ClosedLoop.from_generated("model_full_rhs", hold, signals="model_full_forces")
    x0 = np.array([0.1, -0.2, 0.3, 0.0, 0.8, 0.7, 0.8 / 0.095, 0.7 / 0.095])
    ref = simulate(loop, x0, None, {"p": named_params(P_FULL, params)}, 0.4, 2e-3, 3, 5)
    res = run_python_loop(st, lambda t, xk: taus, x0, 0.4, record_every=5,
                          signals="model_full_forces")
    assert res.columns == ref.columns and res.units == ref.units
    np.testing.assert_allclose(res.table(), ref.table(), rtol=0, atol=1e-12)
    assert abs(ref.final("phi") - x0[2]) > 1e-3  # the robot turned: the check is not vacuous
    vm = Stepper("model_full_rhs", 2e-3, substeps=3, params=[RobotParams(m=21.0),
                                                            TyreParams(mu=0.6)], backend="vm")
    np.testing.assert_array_equal(vm.p, st.p)
    np.testing.assert_array_equal(st.pack({"p": {"m": 21.0, "mu": 0.6}}), st.p)
    np.testing.assert_allclose(vm.step(x0, taus), st.step(x0, taus), rtol=0, atol=1e-12)
    assert vm.backend == "vm" and res.meta["backend"].startswith("python+")


def test_step_of_a_linear_plant_is_the_rk4_polynomial() -> None:
    """x' = A x + B u: one RK4 step is T4(hA) x + h (I + hA/2 + (hA)^2/6 + (hA)^3/24) B u."""
    rng = np.random.default_rng(5)
    A, B = rng.normal(size=(3, 3)), rng.normal(size=(3, 2))
    x, u, k = ca.SX.sym("x", 3), ca.SX.sym("u", 2), ca.SX.sym("k")
    plant = ca.Function("lin", [x, u, k], [k * (ca.mtimes(ca.DM(A), x) + ca.mtimes(ca.DM(B), u))],
                        ["x", "u", "k"], ["xdot"])
    dt, sub, kk = 0.05, 2, 1.3
    st = Stepper(plant, dt, substeps=sub, params=[kk])
    h, M = dt / sub, kk * A
    I3 = np.eye(3)
    T4 = I3 + h * M + (h * M) @ (h * M) / 2 + np.linalg.matrix_power(h * M, 3) / 6 \
        + np.linalg.matrix_power(h * M, 4) / 24
    S = h * (I3 + h * M / 2 + (h * M) @ (h * M) / 6 + np.linalg.matrix_power(h * M, 3) / 24)
    x0, u0 = rng.normal(size=3), rng.normal(size=2)
    want = x0
    for _ in range(sub):
        want = T4 @ want + S @ (kk * B @ u0)
    np.testing.assert_allclose(st.step(x0, u0), want, rtol=1e-13, atol=1e-14)
    # per-step parameters override, then the stepper's own come back
    np.testing.assert_allclose(st.step(x0, u0, params=[0.0]), x0, atol=0)
    np.testing.assert_allclose(st.step(x0, u0), want, rtol=1e-13, atol=1e-14)
    assert st.params() == {"k": {"k[0]": kk}}
    np.testing.assert_array_equal(st.pack({"k": [2.0]}), [2.0])  # by input name
    with pytest.raises(InvalidParameterError, match="expected 3"):
        st.step([1.0, 2.0], u0)
    with pytest.raises(InvalidParameterError, match="2 values, expected 1"):
        Stepper(plant, dt, params=[1.0, 2.0])


def test_time_input_is_the_stage_time() -> None:
    """x' = cos(t): RK4 with stage times integrates it to sin(t) at O(h^4)."""
    x, u, t = ca.SX.sym("x"), ca.SX.sym("u"), ca.SX.sym("t")
    st = Stepper(ca.Function("clock", [x, u, t], [ca.cos(t)], ["x", "u", "t"], ["xdot"]), 0.01)
    res = run_python_loop(st, lambda tk, xk: [0.0], [0.0], 2.0, record_every=20)
    np.testing.assert_allclose(res["x[0]"], np.sin(res.t), atol=1e-10)
    np.testing.assert_allclose(res.t, np.arange(11) * 0.2, atol=1e-15)


def test_python_loop_rows_divergence_and_refusals() -> None:
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    st = Stepper(ca.Function("sq", [x, u], [x * x + u], ["x", "u"], ["xdot"]), 0.05)
    seen: list[float] = []

    def ctrl(t: float, xk: np.ndarray) -> list[float]:
        seen.append(t)
        return [0.0]

    with pytest.raises(DivergenceError) as ei:  # x' = x^2 from 1 blows up at t = 1
        run_python_loop(st, ctrl, [1.0], 2.0)
    part = ei.value.partial
    # RK4 at h = 0.05 runs a little past the blow-up at t = 1 before overflowing
    assert 1.0 <= ei.value.t <= 1.3 and np.isfinite(part.x).all() and part.x[-1, 0] > 1e3
    np.testing.assert_allclose(seen, 0.05 * np.arange(len(seen)), atol=1e-12)
    assert len(seen) == len(part)  # the controller never saw the non-finite state
    nan_u = run_python_loop(st, lambda t, xk: [np.nan if t > 0.2 else 0.0], [0.1], 1.0,
                            on_divergence="truncate")
    assert nan_u.divergence.reason == "non-finite input" and nan_u.t[-1] == pytest.approx(0.2)
    trunc = run_python_loop(st, ctrl, [1.0], 2.0, on_divergence="truncate")
    assert trunc.divergence is not None and len(trunc) == len(part)
    ok = run_python_loop(st, lambda t, xk: [-xk[0] ** 2], [0.5], 1.0, record_every=4)
    assert len(ok) == 6 and ok.t[-1] == pytest.approx(1.0) and np.allclose(ok["x[0]"], 0.5)
    np.testing.assert_allclose(ok["u[0]"], -0.25)
    with pytest.raises(InvalidParameterError, match="returned 2 values"):
        run_python_loop(st, lambda t, xk: [0.0, 1.0], [0.0], 1.0)
    with pytest.raises(InvalidParameterError, match="multiple"):
        run_python_loop(st, ctrl, [0.0], 1.01)
    with pytest.raises(InvalidParameterError, match="no input named 'u'"):
        Stepper(ca.Function("f", [x], [x], ["x"], ["xdot"]), 0.1)
    with pytest.raises(InvalidParameterError, match="dt"):
        Stepper("model_full_rhs", 0.0)
