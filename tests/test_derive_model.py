"""Sec. 2 and the Appendix: each derived identity checked symbolically and at seeded points."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from derive import model, units
from derive import symbols as S

RNG = np.random.default_rng(20261213)
PAR = {S.m: 17.0, S.I: 0.537, S.I_w: 0.0023, S.b: 0.24, S.d: 0.05, S.r: 0.095,
       S.alpha: 20.0, S.beta: -12.0, S.eps_v: 1e-3}


def test_mass_matrix_equals_hessian_of_kinetic_energy() -> None:
    """M of Eq. 11 (from Newton-Euler) equals d^2T/dv^2 (from the kinetic energy)."""
    lm = model.local_model()
    T = model.kinetic_energy()
    H = sp.hessian(T, [S.eta_dot, S.v1, S.v2])
    assert (H - lm.M).applyfunc(sp.cancel) == sp.zeros(3, 3)


def test_minv_is_inverse_and_has_appendix_structure() -> None:
    lm = model.local_model()
    assert (lm.M * lm.M_inv).applyfunc(sp.cancel) == sp.eye(3)
    A, B, D, E = sp.symbols("A B D E")
    struct = model.minv_structure().subs({A: lm.A, B: lm.B, D: lm.D, E: lm.E})
    assert (struct - lm.M_inv).applyfunc(sp.cancel) == sp.zeros(3, 3)


def test_gyroscopic_term_does_no_work() -> None:
    """v^T C v = 0: C only redistributes kinetic energy (a physical sanity check of C)."""
    lm = model.local_model()
    vv = model.VEL
    assert sp.expand((vv.T * lm.C * vv)[0]) == 0


@pytest.mark.parametrize("seed", range(5))
def test_local_model_matches_world_newton_euler(seed: int) -> None:
    """Eq. 11 vs Eq. 1a at random states: local accelerations from the design plant equal
    the time derivatives of Eqs. 3-5 evaluated with world-frame accelerations of Eq. 1a."""
    rng = np.random.default_rng(seed)
    x = dict(zip(S.X_DESIGN, [*rng.uniform(-2, 2, 2), rng.uniform(-3, 3),
                              rng.uniform(-0.3, 0.3), *rng.uniform(0.2, 2.0, 2)], strict=False))
    u = {S.th1_dot: rng.uniform(2, 20), S.th2_dot: rng.uniform(2, 20)}
    vals = {**x, **u, **PAR}
    xdot = np.array(model.design_plant_rhs().subs(vals).evalf(), dtype=float).ravel()
    F1, F2, F3 = (float(f) for f in model.design_plant_forces()[:3, 0].subs(vals).evalf())
    m, I, b, d = 17.0, 0.537, 0.24, 0.05
    phi = float(x[S.phi])
    # world velocity of P_c from the state (independent: plain numpy, Eqs. 3-5 inverted)
    fwd = (float(x[S.v1]) + float(x[S.v2])) / 2
    om = (float(x[S.v1]) - float(x[S.v2])) / (2 * b)
    lat_c = float(x[S.eta_dot]) + d * om
    xcd = fwd * np.cos(phi) - lat_c * np.sin(phi)
    ycd = fwd * np.sin(phi) + lat_c * np.cos(phi)
    # Eq. 1a
    xcdd = ((F1 + F2) * np.cos(phi) - F3 * np.sin(phi)) / m
    ycdd = ((F1 + F2) * np.sin(phi) + F3 * np.cos(phi)) / m
    phdd = ((F1 - F2) * b - F3 * d) / I
    # differentiate Eqs. 3-5 in time
    c, s = np.cos(phi), np.sin(phi)
    fwd_dot = xcdd * c + ycdd * s + om * (-xcd * s + ycd * c)
    v1d, v2d = fwd_dot + b * phdd, fwd_dot - b * phdd
    etad = ycdd * c - xcdd * s - om * (ycd * s + xcd * c) - d * phdd
    np.testing.assert_allclose(xdot[3:], [etad, v1d, v2d], rtol=1e-10, atol=1e-10)
    # kinematics of P_o
    np.testing.assert_allclose(xdot[:2], [xcd + d * np.sin(phi) * om, ycd - d * np.cos(phi) * om],
                               rtol=1e-12, atol=1e-12)


def test_wheel_speed_inverse_produces_requested_force() -> None:
    th = model.wheel_speed_for_force(S.F1, S.v1)
    f = model.linear_traction_eq8(regularised=True)[0].subs(S.th1_dot, th)
    assert sp.simplify(f - S.F1) == 0
    rng = np.random.default_rng(1)
    for _ in range(5):
        vals = {S.F1: rng.uniform(-5, 5), S.v1: rng.uniform(-1, 1), **PAR}
        assert abs(float(f.subs(vals)) - float(vals[S.F1])) < 1e-9


def test_slip_ratio_rate_against_central_difference() -> None:
    """d sr/dt (Eq. 7, second factor) vs a central difference along Eq. 1b."""
    rate = model.slip_ratio_rate_eq7()
    vals = {S.r: 0.095, S.I_w: 0.0023, S.tau1: 0.7, S.F1: 3.0, S.th1_dot: 12.0, S.v1: 1.1,
            S.v1_dot: 0.4}
    h = 1e-6
    thdd = (0.7 - 3.0 * 0.095) / 0.0023

    def sr(dt: float) -> float:
        return (0.095 * (12.0 + thdd * dt) - (1.1 + 0.4 * dt)) / (1.1 + 0.4 * dt)

    fd = (sr(h) - sr(-h)) / (2 * h)
    assert abs(float(rate.subs(vals)) - fd) < 1e-6


def test_traction_slope_against_central_difference() -> None:
    vals = {S.K1: 60.0, S.K2: 1.5, S.K3: 10.0, S.K4: -0.5}
    f = sp.lambdify(S.S, model.magic_formula_eq6(S.S).subs(vals))
    slope = sp.lambdify(S.S, model.traction_slope_eq7().subs(vals))
    for s0 in (-0.3, 0.02, 0.1, 0.5):
        fd = (f(s0 + 1e-6) - f(s0 - 1e-6)) / 2e-6
        assert abs(slope(s0) - fd) < 1e-5 * max(1, abs(fd))


def test_plants_are_dimensionally_consistent() -> None:
    units.check_matrix(model.design_plant_rhs(), ["m/s", "m/s", "1/s", "m/s^2", "m/s^2", "m/s^2"])
    units.check_matrix(model.full_plant_rhs(),
                       ["m/s", "m/s", "1/s", "m/s^2", "m/s^2", "m/s^2", "1/s^2", "1/s^2"])


def test_regularisation_limit() -> None:
    """As eps_v -> 0 the regularised slip ratio tends to the |v| form (away from v = 0)."""
    sr_reg = model.slip_eq2(regularised=True)[0]
    sr_abs = model.slip_eq2(regularised=False)[0]
    vals = {S.r: 0.095, S.th1_dot: 5.0, S.v1: -0.4}
    errs = [abs(float((sr_reg - sr_abs).subs({**vals, S.eps_v: e}))) for e in (1e-1, 1e-2, 1e-3)]
    assert errs[0] > errs[1] > errs[2] and errs[2] < 1e-4


def _flat_plant_rhs(f: sp.Matrix) -> sp.Matrix:
    """The plant as emitted before the modal form: kinematics, ``M^-1 (F - C v)``
    expanded with the tyre forces ``f = [F1, F2, F3, ...]`` already inside, Eq. 1b."""
    return sp.Matrix([*model.kinematics_eq10(),
                      *model.local_accelerations(sp.Matrix([f[2], f[0], f[1]])),
                      *model.wheel_spin_eq1b().subs({S.F1: f[0], S.F2: f[1]})])


def test_evaluation_form_equals_flat_derivation() -> None:
    """The emitted arrangement (modal coordinates, forces as symbols) is the same function."""
    diff = model.plant_rhs_in_forces(with_spin=True) - model.plant_rhs_as_derived()
    assert diff.applyfunc(lambda e: sp.cancel(sp.expand(e))) == sp.zeros(8, 1)
    assert model.plant_rhs_in_forces(with_spin=False) == model.plant_rhs_in_forces()[:6, :]
    assert model.full_plant_rhs().free_symbols.isdisjoint({S.F1, S.F2, S.F3})
    # numeric twin at seeded points, on the Magic Formula plant
    flat = _flat_plant_rhs(model.full_plant_forces())
    syms = [*S.X_FULL, S.tau1, S.tau2, *S.P_FULL]
    lam_new = sp.lambdify(syms, list(model.full_plant_rhs()), "math")
    lam_old = sp.lambdify(syms, list(flat), "math")
    for _ in range(20):
        vals = [*RNG.uniform(-2, 2, 8), *RNG.uniform(-1, 1, 2), *RNG.uniform(0.05, 3, 15)]
        new, old = np.array(lam_new(*vals)), np.array(lam_old(*vals))
        assert np.allclose(new, old, rtol=1e-11, atol=1e-11), (vals, new - old)


def test_evaluation_form_is_leaner() -> None:
    """The reason the arrangement exists: fewer CasADi instructions per call (180 -> 124)."""
    import casadi as ca

    from derive.to_casadi import translate

    syms = [*S.X_FULL, S.tau1, S.tau2, *S.P_FULL]
    sx = {s_: ca.SX.sym(s_.name) for s_ in syms}

    def count(exprs: sp.Matrix) -> int:
        out = ca.vertcat(*translate(list(exprs), sx))
        return ca.Function("f", [ca.vertcat(*sx.values())], [out]).n_instructions()

    assert count(model.full_plant_rhs()) <= 0.75 * count(_flat_plant_rhs(model.full_plant_forces()))
