"""Sec. 3.1 (Eqs. 12-51): the derivation's key identities, symbolic and numeric.

The generic paper-check runner (tests/test_paper_check.py) asserts every SEC31
verdict and erratum difference; here the identities the closed loop relies on are
tested directly.
"""

from __future__ import annotations

import random

import pytest
import sympy as sp

from derive import check, paper
from derive import regulation as R
from derive import symbols as S
from derive import z_coordinates as zc

SEED = 31


def _point(exprs: list[sp.Expr], rng: random.Random) -> dict[sp.Symbol, float]:
    syms = set().union(*[e.free_symbols for e in exprs])
    pt = {}
    for s_ in syms:
        lo, hi = check.DOMAIN.get(s_.name, (0.1, 2.0) if s_.is_positive else (-1.0, 1.0))
        pt[s_] = rng.uniform(lo, hi)
    return pt


def test_sec31_covers_issue2_groups() -> None:
    groups = {"12", "13-16", "17-18", "19-20", "21-24", "25", "26-29", "30-31", "32-35", "38",
              "39", "38-39", "40-41", "42-45", "s1", "s2", "46-47", "48", "49", "50-51",
              "y10w10"}
    assert groups <= {e.eq for e in paper.SEC31}


def test_eq12_inverse_round_trip() -> None:
    """Eq. 12 and its inverse compose to the identity (symbolically)."""
    back = zc.to_z(zc.z_of_state_eq12())
    diff = (back - sp.Matrix(list(S.Z))).applyfunc(lambda e: sp.expand(sp.trigsimp(e)))
    assert diff == sp.zeros(6, 1)


def test_abde_identities() -> None:
    """A + b B^2/D = E = 1/m and b B/D = -d (used in the readable forms)."""
    A, B, D, E = zc.abde()
    assert sp.cancel(A + S.b * B**2 / D - E) == 0 and sp.cancel(E - 1 / S.m) == 0
    assert sp.cancel(S.b * B / D + S.d) == 0


@pytest.mark.parametrize("law", ["derived", "corrected"])
def test_w_decay_exact_under_derived_law(law: str) -> None:
    """Eqs. 50-51: w1' = -K w1, w2' = -L w2 exactly (expand), with |v| and with eps_v."""
    w = R.w_z(law)
    for lateral in ("abs", "eps"):
        wd = R.w_dot(law, lateral)
        target = sp.Matrix([-S.K * w[0], -S.L * w[1]])
        assert (wd - target).applyfunc(sp.expand) == sp.zeros(2, 1)


def test_w_decay_fails_under_paper_law_with_exact_residual() -> None:
    """Under the typeset law the residual is exactly the recorded erratum (negated)."""
    entry = next(e for e in paper.SEC31 if e.eq == "50-51" and "printed" in e.quantity)
    assert entry.erratum is not None
    w = R.w_z("derived")
    wd = R.w_dot("paper", "abs").subs(paper.abde_printed())
    resid = (wd - sp.Matrix([-S.K * w[0], -S.L * w[1]])).applyfunc(sp.expand)
    recorded = (-entry.erratum.difference()).subs(paper.abde_printed())
    assert (resid - recorded).applyfunc(sp.expand) == sp.zeros(2, 1)
    rng = random.Random(SEED)
    pt = _point(list(resid), rng)
    pt.update({S.z3: 0.7, S.z5: 3.0, S.z6: 2.5})
    assert abs(float(resid[0].subs(pt))) > 1e-6


def test_s_printed_minus_derived_numeric() -> None:
    """s1, s2 errata at seeded points: printed - derived equals the hand difference."""
    rng = random.Random(SEED)
    s_d = R.s_derived("derived", "abs")
    sub = paper.abde_printed()
    for printed, derived, diff in ((paper.s1_printed(), s_d[0], paper._s1_difference()),
                                   (paper.s2_printed(), s_d[1], paper._s2_difference())):
        p_, d_, e_ = (sp.sympify(x).subs(sub) for x in (printed, derived, diff))
        for _ in range(5):
            pt = _point([p_, d_], rng)
            pt.update({S.z3: rng.uniform(0.2, 1.5), S.z5: rng.uniform(2, 6),
                       S.z6: rng.uniform(2, 6)})
            val = float((p_ - d_ - e_).subs(pt))
            assert abs(val) < 1e-9 * max(1.0, abs(float(e_.subs(pt))))
            assert abs(float(e_.subs(pt))) > 1e-6


def test_reduced_closed_loop_y1_decays_at_k1() -> None:
    """Eq. 32: y1' = -k1 y1 (and Eq. 48 adds -D w2)."""
    assert sp.expand(R.closed_loop_sigma_eq32_35()[0] + S.k1 * S.y1) == 0
    _, _, D, _ = zc.abde()
    assert sp.expand(R.error_system_eq48_49("abs")[0] + S.k1 * S.y1 + D * S.w2) == 0


def test_hurwitz_counterexample() -> None:
    """The paper's condition holds but A1 is not Hurwitz (k1 = 10, l1 = 1, l2 = 2, c = -0.1)."""
    A1, _, _ = R.x_dynamics_eq36_39()
    k1, l1, l2, m = 10.0, 1.0, 2.0, 17.0
    c = -0.1
    G = (c - k1) * m / -12.0
    num = A1.subs({S.k1: k1, S.l1: l1, S.l2: l2, S.m: m, S.beta: -12.0, S.G_gamma: G})
    assert abs(float(num[2, 2]) - c) < 1e-12
    eig = [complex(e) for e in num.evalf().eigenvals()]
    assert max(e.real for e in eig) > 0
    # and with the corrected condition k1 < l1 (Sec. 4.1 gains) it is Hurwitz for c < 0
    for G in (10.0, 100.0, 1e4):
        num = A1.subs({S.k1: 0.044, S.l1: 1.0, S.l2: 2.0, S.m: m, S.beta: -12.0, S.G_gamma: G})
        assert max(complex(e).real for e in num.evalf().eigenvals()) < 0


def test_quasi_steady_offset() -> None:
    """The paper/derived law settles at x2 = d l2/(l2 - l1); the corrected law at 0."""
    der = R.quasi_steady_offset("derived")
    assert sp.simplify(der["x2_limit"] - S.d * S.l2 / (S.l2 - S.l1)) == 0
    assert sp.simplify(der["x4_limit"] + S.k1 * S.m * S.d) == 0
    cor = R.quasi_steady_offset("corrected")
    assert cor["x2_limit"] == 0
    val = float(der["x2_limit"].subs({S.d: 0.05, S.l1: 1, S.l2: 2}))
    assert abs(val - 0.1) < 1e-12


def test_corrected_law_is_the_smallest_change() -> None:
    """nu1 differs by exactly -l2 (bB/D)/E = l2 d m; nu2 is unchanged."""
    d = (R.nu_z("corrected") - R.nu_z("derived")).applyfunc(sp.cancel)
    assert d[1] == 0 and sp.cancel(d[0] - S.l2 * S.d * S.m) == 0


def test_control_functions_build() -> None:
    """Every emitted spec translates; the control functions have th_dot and diag ports."""
    from derive import emit

    for spec in zc.emit_specs() + R.emit_specs():
        f = emit.build_function(spec)
        assert f.name() == spec.name
        if spec.name == "regulation_control_phased":
            assert f.name_out() == ["th_dot", "xc_dot", "diag"] and "xc" in f.name_in()
        elif spec.name.startswith("regulation_control"):
            assert f.name_out() == ["th_dot", "diag"]


# --- phases of the corrected law (ours) ------------------------------------------------------

SEC41 = {S.m: 17.0, S.I: 0.537, S.I_w: 0.0023, S.b: 0.24, S.d: 0.05, S.r: 0.095,
         S.alpha: 20.0, S.beta: -12.0, S.eps_v: 1e-3, S.k1: 0.044, S.l1: 1.0, S.l2: 2.0,
         S.K: 0.5, S.L: 0.5}


def test_hurwitz_speed_bound() -> None:
    """v_H = 2|beta|/(m k1) makes A1's (3,3) entry vanish at G = 2/v; c < 0 below it."""
    vh = R.hurwitz_speed_bound()
    assert sp.simplify(vh + 2 * S.beta / (S.m * S.k1)) == 0
    c = R.a1_hurwitz()["c"]
    assert sp.simplify(c.subs(S.G_gamma, 2 / vh)) == 0
    rng = random.Random(SEED)
    for _ in range(5):
        pt = {S.beta: -rng.uniform(1, 20), S.m: rng.uniform(1, 30), S.k1: rng.uniform(0.01, 1)}
        v = float(vh.subs(pt))
        for f, sgn in ((0.9, -1), (1.1, 1)):
            assert sgn * float(c.subs(pt).subs(S.G_gamma, 2 / (f * v))) > 0


def test_start_margin_is_the_demand_bound() -> None:
    """z3 E nu1 is a polynomial (no 1/z3) and the margin is v_H|z3| - |z3 E nu1|."""
    _, _, _, E = zc.abde()
    dz = R.start_demand_times_z3()
    assert not any(isinstance(a, sp.Pow) and a.exp < 0 and a.base == S.z3
                   for a in sp.preorder_traversal(dz))
    assert sp.cancel(dz - E * R.nu_z("corrected")[0] * S.z3) == 0
    rng = random.Random(SEED)
    m = R.start_margin()
    for _ in range(5):
        pt = {**SEC41, S.z1: rng.uniform(-3, 3), S.z2: rng.uniform(-3, 3),
              S.z3: rng.uniform(-1, 1)}
        demand = -(pt[S.l1] * pt[S.z2] + pt[S.l2] * (pt[S.z1] - pt[S.d] * pt[S.z3]) / pt[S.z3])
        want = 2 * 12.0 / (17.0 * 0.044) * abs(pt[S.z3]) - abs(pt[S.z3] * demand)
        assert abs(float(m.subs(pt)) - want) < 1e-9 * max(1.0, abs(want))
    assert m.subs({S.z3: 0}).subs(SEC41).subs({S.z1: 0.3, S.z2: 1.0}) < 0  # never on z3 = 0


def test_turn_margin_is_heading_rate() -> None:
    """Eq. 15 in the state is phi' = (v1 - v2)/(2b); r2 = D w2/y1 = -(z3'/z3 + k1)."""
    z3dot = zc.to_state(zc.zdot_eq13_16("eps")[2])
    assert sp.simplify(z3dot - (S.v1 - S.v2) / (2 * S.b)) == 0
    _, _, D, _ = zc.abde()
    w2 = R.w_z("corrected")[1]
    r2 = D * w2 / S.z3
    assert sp.simplify(r2 + (zc.zdot_eq13_16("eps")[2] / S.z3 + S.k1)) == 0
    rng = random.Random(SEED)
    tm = zc.to_state(R.turn_margin())
    for _ in range(5):
        pt = {**SEC41, S.x0: rng.uniform(-2, 2), S.y0: rng.uniform(-2, 2),
              S.phi: rng.uniform(-1, 1), S.eta_dot: rng.uniform(-1, 1),
              S.v1: rng.uniform(-1, 1), S.v2: rng.uniform(-1, 1)}
        want = 0.044 * abs(pt[S.phi]) - abs(pt[S.v1] - pt[S.v2]) / 0.48
        assert abs(float(tm.subs(pt)) - want) < 1e-12


def test_park_floor_and_rate() -> None:
    """|x2*| at G = 2/eps_v (3.12 um, Sec. 4.1) and the lateral braking rate 2|beta| A/eps_v."""
    fl = R.park_floor()
    qs = R.quasi_steady_offset("corrected")["x2"].subs(S.G_gamma, 2 / S.eps_v)
    closed = -S.d * S.k1 * S.l2 * S.m * S.eps_v / ((S.l2 - S.l1) * (2 * S.beta
                                                                  + S.eps_v * S.k1 * S.m))
    assert sp.simplify(qs - closed) == 0
    rng = random.Random(SEED)
    for _ in range(5):
        pt = {S.d: rng.uniform(0.01, 0.2), S.k1: rng.uniform(0.01, 0.5), S.l1: 1.0,
              S.l2: rng.uniform(1.5, 4), S.m: rng.uniform(1, 30),
              S.eps_v: 10 ** rng.uniform(-4, -1), S.beta: -rng.uniform(1, 20)}
        assert abs(float(fl.subs(pt)) - abs(float(closed.subs(pt)))) < 1e-15
    val = float(fl.subs(SEC41))
    hand = 0.05 * 0.044 * 2 / ((2 - 1) * (2 * 12.0 / (17.0 * 1e-3) - 0.044))
    assert abs(val - hand) < 1e-15 and abs(val - 3.1168e-6) < 1e-9
    A, _, _, _ = zc.abde()
    lam = R.park_rate()
    assert sp.simplify(lam + 2 * S.beta * A / S.eps_v) == 0
    assert abs(float(lam.subs(SEC41)) - 1523.4965) < 1e-3


@pytest.mark.parametrize("lateral", ["abs", "eps"])
def test_premanoeuvre_w_decay_exact(lateral: str) -> None:
    """Eqs. 50-51 for the turn in place: w1' = -K w1, w2' = -L w2 exactly."""
    w = R.w_premanoeuvre()
    wd = R.w_dot_premanoeuvre(lateral)
    assert (wd - sp.Matrix([-S.K * w[0], -S.L * w[1]])).applyfunc(sp.expand) == sp.zeros(2, 1)


def _phased_numeric() -> tuple[object, ...]:
    from slipwmr import generated as gen

    f = gen.load("regulation_control_phased")
    cor = gen.load("regulation_control_corrected")
    zdot = gen.load("regulation_zdot")
    zf = gen.load("regulation_z")
    p = [SEC41[s_] for s_ in S.P_DESIGN]
    g = [SEC41[s_] for s_ in S.P_REG_GAINS]
    return f, cor, zdot, zf, p, g


def test_phased_control_numeric() -> None:
    """The emitted phased law at seeded states: each phase's wheel speeds do what they claim."""
    import numpy as np

    f, cor, zdot, zf, p, g = _phased_numeric()
    rng = np.random.default_rng(SEED)
    lam = float(R.park_rate().subs(SEC41))
    for _ in range(8):
        x = [*rng.uniform(-2, 2, 2), rng.uniform(0.2, 1.5), *rng.uniform(-0.5, 0.5, 3)]
        # sigma-process (latched): exactly the corrected law
        out = f(x=x, xc=[1.0, 0.0], p=p, gains=g)
        assert np.allclose(np.asarray(out["th_dot"]).ravel(),
                           np.asarray(cor(x, p, g)[0]).ravel(), rtol=1e-12, atol=1e-12)
        assert float(out["diag"][-1]) == 1.0
        # park: (z5 + z6)' = -lam (z5 + z6), (z5 - z6)' = -lam (z5 - z6) on the plant
        th = np.asarray(f(x=x, xc=[1.0, 1.0], p=p, gains=g)["th_dot"]).ravel()
        z = np.asarray(zf(x, p)).ravel()
        zd = np.asarray(zdot(x, th, p)).ravel()
        assert np.allclose([zd[4] + zd[5], zd[4] - zd[5]],
                           [-lam * (z[4] + z[5]), -lam * (z[4] - z[5])], rtol=1e-9, atol=1e-9)
        # pre-manoeuvre (not latched, start margin < 0 at a tiny heading): w1 = z5 + z6 decays
        xs = [x[0], x[1], 1e-4, *x[3:]]
        out = f(x=xs, xc=[0.0, 0.0], p=p, gains=g)
        assert float(out["diag"][-1]) == 0.0 and float(out["diag"][-4]) < 0
        th = np.asarray(out["th_dot"]).ravel()
        z = np.asarray(zf(xs, p)).ravel()
        zd = np.asarray(zdot(xs, th, p)).ravel()
        assert abs(zd[4] + zd[5] + 0.5 * (z[4] + z[5])) < 1e-9 * max(1.0, abs(z[4] + z[5]))
        assert np.isfinite(np.asarray(f(x=[x[0], x[1], 0.0, *x[3:]], xc=[0.0, 0.0], p=p,
                                        gains=g)["diag"])).all()  # z3 = 0: finite diag
