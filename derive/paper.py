"""The paper's typeset forms, transcribed once, exactly as printed, and its errata as data.

Source: "Control of a Mobile Robot Subject to Wheel Slip" (``shared/paper/wheel-slip-paper.md``).
Every expression below is typed from the paper *as printed*, including whatever
looks wrong; nothing here is used at run time. :mod:`derive.check` holds each
:class:`Typeset` against the derivation named in ``derived`` and writes
``generated/paper_check.json`` and ``generated/PAPER_CHECK.md``.

An entry whose ``expected`` verdict is not ``"holds"`` carries an
:class:`Erratum` whose ``difference`` is *exactly* printed minus derived (after
the entry's substitutions); a test asserts it, so an erratum cannot silently
disappear or change.

Sections are delimited by ``# === Sec. ... ===`` banners; each section's entries go
in its own list (``SEC2``, ``SEC31``, ``SEC32``), collected by :func:`entries`.
"""

from __future__ import annotations

import importlib
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, TypeAlias

import sympy as sp

from derive import symbols as S

if TYPE_CHECKING:
    from derive import model as model_t

#: the derivation module whose results the Sec. 3.1 entries are held against (by name only)
_REGULATION = "derive.regulation"

Expr: TypeAlias = sp.Expr | sp.MatrixBase


@dataclass(frozen=True)
class Erratum:
    """A recorded discrepancy between the paper and the derivation.

    Attributes:
        difference: printed - derived, exactly (after the entry's substitutions).
        correct_form: the derived form, in words or as an expression string.
        consequence: what goes wrong if the printed form is used.
    """

    difference: Callable[[], Expr]
    correct_form: str
    consequence: str


@dataclass(frozen=True)
class Typeset:
    """One checked item: a typeset form and the derivation it must equal.

    Attributes:
        eq: the paper's label (``"1a"``, ``"11"``, ``"App.Minv"``, ``"s1"``).
        quantity: what it is (``"C"``, ``"z1_dot"``).
        printed: the transcription (lazy).
        derived: the derived expression it is held against (lazy).
        section: the paper section.
        simplifier: the cheapest simplifier expected to prove the identity
            (``"none"``, ``"expand"``, ``"cancel"``, ``"together"``, ``"trigsimp"``,
            ``"simplify"``).
        subs: substitutions applied to both sides before comparing (e.g. the
            manifold ``phi_dot = (v1-v2)/(2b)`` or ``A, B, D, E`` by their values).
        positive: symbols assumed positive for the comparison (e.g. ``v1`` where
            the paper's form assumes forward motion).
        domain: sampling ranges ``{symbol name: (lo, hi)}`` overriding the defaults.
        expected: the verdict we assert: ``"holds"``, ``"differs"``, ``"inconsistent"``.
        erratum: required unless ``expected == "holds"``.
        note: free text (assumptions, what the check shows).
        extra_units: units of symbols not in the table (e.g. ``A, B, D, E``).
    """

    eq: str
    quantity: str
    printed: Callable[[], Expr]
    derived: Callable[[], Expr]
    section: str
    simplifier: str = "expand"
    subs: Callable[[], dict[sp.Symbol, sp.Expr]] | None = None
    positive: tuple[str, ...] = ()
    domain: dict[str, tuple[float, float]] = field(default_factory=dict)
    expected: str = "holds"
    erratum: Erratum | None = None
    note: str = ""
    extra_units: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class Assumption:
    """An implicit assumption of the paper, made explicit.

    Attributes:
        topic: short title.
        statement: what we take it to be.
        evidence: which equations force this reading.
    """

    topic: str
    statement: str
    evidence: str


# Appendix constants as printed: "A = (md^2+I)/(mI), B = d/I, D = -b/I, E = 1/m"
A_app, B_app, D_app, E_app = sp.symbols("A B D E", real=True)
ABDE_UNITS = {"A": "1/kg", "B": "1/kg/m", "D": "1/kg/m", "E": "1/kg"}


def abde_printed() -> dict[sp.Symbol, sp.Expr]:
    """Appendix: ``A = (m d^2 + I)/(m I)``, ``B = d/I``, ``D = -b/I``, ``E = 1/m``."""
    m, I, b, d = S.m, S.I, S.b, S.d
    return {A_app: (m * d**2 + I) / (m * I), B_app: d / I, D_app: -b / I, E_app: 1 / m}


def _lm() -> model_t.LocalModel:
    """The derived Eq. 11 model (imported lazily: paper.py stays importable on its own)."""
    from derive import model

    return model.local_model()


def _manifold() -> dict[sp.Symbol, sp.Expr]:
    """``phi_dot = (v1 - v2)/(2b)``, Eqs. 3-4."""
    return {S.phi_dot: (S.v1 - S.v2) / (2 * S.b)}


# === Sec. 2: dynamic model (Eqs. 1-11) and the Appendix ===========================

def _eq1a() -> sp.Matrix:
    F1, F2, F3, phi, b, d = S.F1, S.F2, S.F3, S.phi, S.b, S.d
    return sp.Matrix([(F1 + F2) * sp.cos(phi) - F3 * sp.sin(phi),
                      (F1 + F2) * sp.sin(phi) + F3 * sp.cos(phi),
                      (F1 - F2) * b - F3 * d])


def _eq1b() -> sp.Matrix:
    # I_w th_i'' = tau_i - F_i r
    return sp.Matrix([(S.tau1 - S.F1 * S.r) / S.I_w, (S.tau2 - S.F2 * S.r) / S.I_w])


def _eq2() -> sp.Matrix:
    v = (S.v1 + S.v2) / 2
    return sp.Matrix([(S.r * S.th1_dot - S.v1) / S.v1, (S.r * S.th2_dot - S.v2) / S.v2,
                      sp.atan(S.eta_dot / v)])


def _eq3_5() -> sp.Matrix:
    c, s_ = sp.cos(S.phi), sp.sin(S.phi)
    return sp.Matrix([S.x_c_dot * c + S.y_c_dot * s_ + S.b * S.phi_dot,
                      S.x_c_dot * c + S.y_c_dot * s_ - S.b * S.phi_dot,
                      S.y_c_dot * c - S.x_c_dot * s_ - S.d * S.phi_dot])


def _eq6() -> sp.Expr:
    K1, K2, K3, K4, Sv, Sx = S.K1, S.K2, S.K3, S.K4, S.Sv, S.S
    return K1 * sp.sin(K2 * sp.atan(Sx * K3 + K4 * (sp.atan(Sx * K3) - Sx * K3))) + Sv


def _eq7_slope() -> sp.Expr:
    """Eq. 7 as printed, first factor (the Magic Formula slope at sr_i)."""
    K1, K2, K3, K4, sr = S.K1, S.K2, S.K3, S.K4, S.sr1
    inner = K3 * sr + K4 * (sp.atan(K3 * sr) - K3 * sr)
    return (K1 * K2 * sp.cos(K2 * sp.atan(inner)) * (K3 + K4 * (K3 / (1 + K3**2 * sr**2) - K3))
            / (1 + inner**2))


def _eq7_rate() -> sp.Expr:
    """Eq. 7 as printed, 2nd factor: (r v_i tau_i - F_i r^2 v_i - r I_w th_i' v_i)/(I_w v_i^2)."""
    r, v, tau, F, Iw, thd = S.r, S.v1, S.tau1, S.F1, S.I_w, S.th1_dot
    return (r * v * tau - F * r**2 * v - r * Iw * thd * v) / (Iw * v**2)


def _eq8() -> sp.Matrix:
    v = (S.v1 + S.v2) / 2
    return sp.Matrix([S.alpha * (S.r * S.th1_dot - S.v1) / S.v1,
                      S.alpha * (S.r * S.th2_dot - S.v2) / S.v2,
                      S.beta * S.eta_dot / v])


def _eq9() -> sp.Matrix:
    r, b = S.r, S.b
    return sp.Matrix([[r / 2, r / 2], [r / 2 / b, -r / 2 / b]])


def _eq10() -> sp.Matrix:
    c, s_, b = sp.cos(S.phi), sp.sin(S.phi), S.b
    R = sp.Matrix([[-s_, c, 0], [c, s_, 0], [0, 0, 1]])
    T = sp.Matrix([[1, 0, 0], [0, sp.Rational(1, 2), sp.Rational(1, 2)],
                   [0, sp.Rational(1, 2) / b, -sp.Rational(1, 2) / b]])
    return R * T


def _eq11_C() -> sp.Matrix:
    return S.m / 2 * S.phi_dot * sp.Matrix([[0, 1, 1], [-1, 0, 1], [-1, -1, 0]])


def _eq11_Minv_structure() -> sp.Matrix:
    A, B, D, E, b = A_app, B_app, D_app, E_app, S.b
    return sp.Matrix([[A, -b * B, b * B], [-b * B, E - b * D, E + b * D],
                      [b * B, E + b * D, E - b * D]])


def _app_M() -> sp.Matrix:
    m, I, b, d = S.m, S.I, S.b, S.d
    return sp.Matrix([
        [m, d * m / (2 * b), -d * m / (2 * b)],
        [d * m / (2 * b), (I + m * (d**2 + b**2)) / (4 * b**2),
         -(I + m * (d**2 - b**2)) / (4 * b**2)],
        [-d * m / (2 * b), -(I + m * (d**2 - b**2)) / (4 * b**2),
         (I + m * (d**2 + b**2)) / (4 * b**2)],
    ])


def _app_Minv_explicit() -> sp.Matrix:
    m, I, b, d = S.m, S.I, S.b, S.d
    return sp.Matrix([
        [(m * d**2 + I) / (m * I), -d * b / I, d * b / I],
        [-d * b / I, (m * b**2 + I) / (m * I), -(m * b**2 - I) / (m * I)],
        [d * b / I, -(m * b**2 - I) / (m * I), (m * b**2 + I) / (m * I)],
    ])


def _derived(name: str, *args: object) -> Callable[[], Expr]:
    def get() -> Expr:
        from derive import model

        return getattr(model, name)(*args)

    get.__name__ = name
    return get


def _sr1_subs() -> dict[sp.Symbol, sp.Expr]:
    return {S.sr1: (S.r * S.th1_dot - S.v1) / S.v1}


SEC2: list[Typeset] = [
    Typeset("1a", "body dynamics [m xc'', m yc'', I phi'']", _eq1a, _derived("newton_euler_eq1a"),
            "2", simplifier="expand"),
    Typeset("1b", "wheel spin theta_i''", _eq1b, _derived("wheel_spin_eq1b"), "2",
            simplifier="none"),
    Typeset("2", "slip ratios and slip angle (v_i > 0)", _eq2, _derived("slip_eq2", False), "2",
            simplifier="expand", positive=("v1", "v2"),
            note="As printed, the denominators are v_i and v; the derivation uses |v_i|, |v| "
                 "(regularised at run time by eps_v). They agree for forward motion."),
    Typeset("2", "slip ratio sr_1 (v_1 < 0)", lambda: _eq2()[0],
            lambda: _derived("slip_eq2", False)()[0], "2", simplifier="cancel",
            subs=lambda: {S.v1: -sp.Symbol("w_pos", positive=True)},
            domain={"w_pos": (0.1, 2.0)}, expected="differs",
            erratum=Erratum(
                difference=lambda: 2 * (S.r * S.th1_dot + sp.Symbol("w_pos", positive=True))
                / (-sp.Symbol("w_pos", positive=True)),
                correct_form="sr_i = (r th_i' - v_i)/|v_i|",
                consequence="With v_i < 0 (reversing, which the regulation task needs) the "
                            "printed sr_i has the wrong sign: a wheel spinning backwards faster "
                            "than it moves would be pushed forwards, i.e. traction would "
                            "accelerate the slip instead of opposing it."),
            extra_units={"w_pos": "m/s"}),
    Typeset("3-5", "v1, v2, eta_dot", _eq3_5, _derived("constraints_eq3_5"), "2",
            simplifier="expand"),
    Typeset("6", "Magic Formula F(S)", _eq6,
            lambda: _derived("magic_formula_eq6", S.S, S.K1, S.K2, S.K3, S.K4, S.Sv)(), "2",
            simplifier="none",
            note="Eq. 6 is the model itself (empirical); the check is that the emitted tyre "
                 "curves use exactly this form."),
    Typeset("7", "Magic Formula slope dF/dsr at sr_i (first factor)", _eq7_slope,
            lambda: _derived("traction_slope_eq7", S.sr1)(), "2", simplifier="cancel",
            note="Eq. 7 is the product of this slope and d sr_i/dt; they are checked apart."),
    Typeset("7", "slip-ratio rate d sr_i/dt (second factor)", _eq7_rate,
            _derived("slip_ratio_rate_eq7"), "2", simplifier="cancel", positive=("v1",),
            expected="differs",
            erratum=Erratum(
                difference=lambda: -S.r * S.th1_dot * (S.v1 - S.v1_dot) / S.v1**2,
                correct_form="d sr_i/dt = (r v_i tau_i - F_i r^2 v_i - r I_w th_i' v_i') "
                             "/ (I_w v_i^2): the last term has the wheel-centre acceleration "
                             "v_i', not v_i",
                consequence="The printed form is dimensionally inconsistent (its last term has "
                            "units kg m^4/s^2 against kg m^4/s^3) and makes the traction rate "
                            "depend on speed where it depends on acceleration; a wheel at "
                            "constant speed and torque balance would see its force drift. "
                            "slipwmr integrates Eqs. 1b, 2 and 6 directly and never uses Eq. 7 "
                            "at run time."),
            ),
    Typeset("8", "F1, F2 (linear longitudinal traction)", lambda: _eq8()[:2, :],
            lambda: _derived("linear_traction_eq8", False)()[:2, :], "2", positive=("v1", "v2"),
            simplifier="expand"),
    Typeset("8", "F3 (linear lateral traction) vs Eqs. 16/24/29/35/45/s2",
            lambda: _eq8()[2, 0],
            lambda: _derived("linear_traction_eq8", False, True)()[2, 0], "2",
            positive=("v1", "v2"), simplifier="cancel", expected="inconsistent",
            erratum=Erratum(
                difference=lambda: S.beta * S.eta_dot * (2 / (S.v1 + S.v2) - 1 / S.v1 - 1 / S.v2),
                correct_form="F3 = beta eta' (1/|v1| + 1/|v2|): each wheel carries "
                             "beta * atan(eta'/|v_i|), the axle force is their sum",
                consequence="Eq. 8 and the Sec. 3.1 derivation (Eq. 16 onwards) use different "
                            "lateral traction laws; for v1 = v2 the per-wheel form is twice Eq. 8. "
                            "slipwmr's design plant uses the per-wheel form, the one the "
                            "controller was derived with."),
            ),
    Typeset("9", "pure-rolling map [v, w] <- [th1', th2']", _eq9, _derived("pure_rolling_eq9"),
            "2", simplifier="none"),
    Typeset("10", "kinematics of P_o", _eq10, _derived("kinematics_eq10_matrix"), "2",
            simplifier="expand"),
    Typeset("App.M", "M", _app_M, lambda: _lm().M, "Appendix", simplifier="expand"),
    Typeset("App.Minv", "M^-1 (explicit)", _app_Minv_explicit, lambda: _lm().M_inv, "Appendix",
            simplifier="cancel"),
    Typeset("App.Minv", "M^-1 = [A -bB bB; -bB E-bD E+bD; bB E+bD E-bD]",
            _eq11_Minv_structure, lambda: _lm().M_inv, "Appendix", simplifier="cancel",
            subs=abde_printed, extra_units=ABDE_UNITS),
    Typeset("App.ABDE", "A, B, D, E",
            lambda: sp.Matrix(list(abde_printed().values())),
            lambda: sp.Matrix([_lm().A, _lm().B, _lm().D, _lm().E]), "Appendix",
            simplifier="cancel"),
    Typeset("11", "M v' = F - C v: M", _app_M, lambda: _lm().M, "3.1", simplifier="expand",
            note="Eq. 11 gives M only through the Appendix."),
    Typeset("11", "C(phi') v on phi' = (v1 - v2)/(2b)", lambda: _eq11_C() * sp.Matrix(
        [S.eta_dot, S.v1, S.v2]), lambda: _lm().C * sp.Matrix([S.eta_dot, S.v1, S.v2]), "3.1",
        simplifier="expand", subs=_manifold, expected="differs",
        erratum=Erratum(
            difference=lambda: sp.Matrix([0, (S.v1 - S.v2) / (2 * S.b) * S.m / 2 * S.v2
                                          * (1 - S.d / S.b),
                                          -(S.v1 - S.v2) / (2 * S.b) * S.m / 2 * S.v1
                                          * (1 - S.d / S.b)]),
            correct_form="C = (m/2) phi' [[0, 1, 1], [-1, 0, d/b], [-1, -d/b, 0]]",
            consequence="Rows 2-3 of the printed C hold 1 where d/b belongs (the printed form "
                        "is right only if d = b). Eqs. 19-20 inherit it, so the wheel speeds "
                        "computed from u1, u2 ask for the wrong forces: with Sec. 4.1 values "
                        "(d/b = 0.21) the printed gyroscopic coupling is 4.8x too large."),
    ),
    Typeset("11", "M^-1 (as printed in Eq. 11, via A, B, D, E)", _eq11_Minv_structure,
            lambda: _lm().M_inv, "3.1", simplifier="cancel", subs=abde_printed,
            extra_units=ABDE_UNITS),
]


ASSUMPTIONS: list[Assumption] = [
    Assumption("which wheel is wheel 1",
               "Wheel 1 is the right wheel (at -b along body y, x forward, y left).",
               "Eq. 3: v1 = ... + b phi' is the velocity of the point at -b y; Eq. 1a: (F1 - F2) b "
               "is the yaw moment of forward forces at -b y (F1) and +b y (F2)."),
    Assumption("where F3 acts",
               "F3 acts at the axle centre P_o, along body y; P_c lies d ahead of P_o.",
               "Eq. 1a: yaw moment -F3 d; Eq. 5: eta' is the lateral speed of P_o; Eq. 10: "
               "x_c = x_0 + d cos phi."),
    Assumption("one wheel's force or both",
               "F3 is the total lateral force of the axle. In Sec. 3.1 it is the sum of both "
               "wheels' forces, beta eta'/|v_i| each (Eqs. 16, 24, 29, 35, 45, s2); Eq. 8 as "
               "printed is a single beta eta'/v. In Sec. 3.2 the Magic Formula peak K1 is the "
               "axle's (both wheels).",
               "Eq. 16 has |v1|^-1 + |v2|^-1; Eq. 8 has 1/v (see the Eq. 8 entry)."),
    Assumption("what I_r is",
               "I_r in Eqs. 67-69 is I * r (robot yaw inertia times wheel radius), not a new "
               "inertia.", "Eq. 67 is Eq. 1a's yaw equation times r with F_i from Eq. 1b: only "
               "I_r = I r makes it dimensionally consistent (see the Eq. 67 entry)."),
    Assumption("slip sign conventions",
               "sr_i > 0 when the wheel surface moves faster than its centre (driving); "
               "sa = atan(eta'/|v|) > 0 when the axle slides to the left. Denominators are "
               "|v_i| (the printed v_i flips the traction sign when reversing). Lateral "
               "traction opposes sliding: beta < 0, and F3 = -Y(sa) for the Magic Formula Y.",
               "Eq. 2, Eq. 8 (beta < 0), Fig. 2."),
    Assumption("v = 0",
               "At rest (the paper's start, Sec. 4.1) both slip definitions are 0/0 and the "
               "linear lateral force beta eta'/|v| is unbounded for eta' != 0. slipwmr replaces "
               "|v| by sqrt(v^2 + eps_v^2) with a named parameter eps_v in every plant; the "
               "wheel-speed inverse of the traction law uses the same eps_v so the forces the "
               "controller asks for are produced exactly.",
               "Eq. 2, Eq. 8, Sec. 4.1 (v0 = 0)."),
    Assumption("robot inertia",
               "I is I_rz = 0.537 kg m^2 of Sec. 4.1, about P_c; I_wz (the wheels' inertia about "
               "the vertical axis) is not in any equation of the paper and is not used.",
               "Sec. 4.1 lists I_rz, I_wy, I_wz; Eqs. 1a-1b use only I and I_w."),
]


# === Sec. 3.1: regulation (Eqs. 12-51) ===============================================
# Transcribed from Sec. 3.1 as printed. A, B, D, E are the Appendix symbols
# (A_app, ...), replaced by their Appendix values (``abde_printed``) before comparing.
# The paper's reduced inputs "v1, v2" are S.nu1, S.nu2; the paper's
# "(|gamma1|^-1 + |gamma2|^-1)" inside A1, h1, h2 is written S.G_gamma (one symbol).

_x1_typo = sp.Symbol("x1", real=True)    # printed in gamma1', gamma2' (undefined; y1 meant)
_x10_typo = sp.Symbol("x10", real=True)  # printed in A2(t) (undefined; y10 meant)
_s1_sym, _s2_sym = sp.symbols("s_1 s_2", real=True)  # placeholders in Eqs. 46-47
SEC31_UNITS = {**ABDE_UNITS, "x1": "1", "x10": "1", "s_1": "N", "s_2": "N"}


def _bbd() -> sp.Expr:
    """``b B / D`` as printed."""
    return S.b * B_app / D_app


def _app_E() -> sp.Expr:
    """``A + b B B / D`` as printed."""
    return A_app + S.b * B_app * B_app / D_app


def _z_printed() -> tuple[sp.Expr, ...]:
    return S.z1, S.z2, S.z3, S.z4, S.z5, S.z6


def _eq12() -> sp.Matrix:
    c, s_ = sp.cos(S.phi), sp.sin(S.phi)
    mv = _app_M() * sp.Matrix([S.eta_dot, S.v1, S.v2])
    return sp.Matrix([-S.x0 * s_ + S.y0 * c - _bbd() * S.phi, S.x0 * c + S.y0 * s_, S.phi, *mv])


def _eq13_16() -> sp.Matrix:
    A, B, D, E, b, m, beta = A_app, B_app, D_app, E_app, S.b, S.m, S.beta
    z1, z2, z3, z4, z5, z6 = _z_printed()
    return sp.Matrix([
        (A + b * B * B / D + B * z2) * z4 + D * z2 * (z5 - z6),
        -B * (z1 + b * B / D * z3) * z4 + (E - D * z1 - b * B * z3) * z5
        + (E + D * z1 + b * B * z3) * z6,
        -B * z4 - D * z5 + D * z6,
        -(-B * z4 - D * (z5 - z6)) * m * E * (z5 + z6)
        + beta * (A * z4 - b * B * (z5 - z6))
        * (1 / sp.Abs(-b * B * z4 + E * (z5 + z6) - b * D * (z5 - z6))
           + 1 / sp.Abs(b * B * z4 + E * (z5 + z6) + b * D * (z5 - z6))),
    ])


def coriolis_printed_eq19_20() -> sp.Matrix:
    """Eqs. 19-20 as printed: ``u_i - F_i = [(m/2) phi' (eta' - v2), (m/2) phi' (eta' + v1)]``.

    Returned as ``[(C v)_2, (C v)_3] = F_i - u_i`` (the printed ``C`` of Eq. 11).
    """
    h = sp.Rational(1, 2) * S.m * S.phi_dot
    return sp.Matrix([-h * (S.eta_dot - S.v2), -h * (S.eta_dot + S.v1)])


def _eq19_20() -> sp.Matrix:
    h = sp.Rational(1, 2) * S.m * S.phi_dot
    return sp.Matrix([h * (S.eta_dot - S.v2) + S.alpha * (S.r * S.th1_dot - S.v1) / S.v1,
                      h * (S.eta_dot + S.v1) + S.alpha * (S.r * S.th2_dot - S.v2) / S.v2])


def _eq21_24() -> sp.Matrix:
    A, B, D, E, b, m, beta = A_app, B_app, D_app, E_app, S.b, S.m, S.beta
    z1, z2, z3, z4 = S.z1, S.z2, S.z3, S.z4
    n1, n2 = S.nu1, S.nu2
    return sp.Matrix([
        (A + b * B * B / D + B * z2) * z4 + D * z2 * n2,
        -B * (z1 + b * B * z3 / D) * z4 + E * n1 - D * (z1 + b * B * z3 / D) * n2,
        -B * z4 - D * n2,
        -(-B * z4 - D * n2) * m * E * n1 + beta * (A * z4 - b * B * n2)
        * (1 / sp.Abs(-b * B * z4 + E * n1 - b * D * n2)
           + 1 / sp.Abs(b * B * z4 + E * n1 + b * D * n2)),
    ])


def _eq25() -> sp.Matrix:
    return sp.Matrix([S.z3, S.z2, S.z1 / S.z3, S.z4 / S.z3])


def _eq26_29() -> sp.Matrix:
    A, B, D, E, b, m, beta = A_app, B_app, D_app, E_app, S.b, S.m, S.beta
    y1, x2, x3, x4, n1, n2 = S.y1, S.x2, S.x3, S.x4, S.nu1, S.nu2
    return sp.Matrix([
        -B * y1 * x4 - D * n2,
        E * n1 - B * (y1 * x3 + b * B * y1 / D) * y1 * x4 - D * (y1 * x3 + b * B * y1 / D) * n2,
        (A + b * B * B / D + B * x2) * x4 + D * x2 * n2 / y1 + x3 / y1 * (B * y1 * x4 + D * n2),
        -1 / y1 * (-B * y1 * x4 - D * n2) * m * E * n1
        + beta / y1 * (A * y1 * x4 - b * B * n2)
        * (1 / sp.Abs(-b * B * y1 * x4 + E * n1 - b * D * n2)
           + 1 / sp.Abs(b * B * y1 * x4 + E * n1 + b * D * n2))
        + x4 / y1 * (B * y1 * x4 + D * n2),
    ])


def _eq30_31() -> sp.Matrix:
    return sp.Matrix([(-S.l1 * S.x2 - S.l2 * S.x3) / E_app,
                      (S.k1 * S.y1 - B_app * S.y1 * S.x4) / D_app])


def _gamma12() -> tuple[sp.Expr, sp.Expr]:
    """After Eq. 35: ``gamma1 = -l1 x2 - l2 x3 - k1 b y1``, ``gamma2 = ... + k1 b y1``."""
    g = -S.l1 * S.x2 - S.l2 * S.x3
    return g - S.k1 * S.b * S.y1, g + S.k1 * S.b * S.y1


def _eq32_35() -> sp.Matrix:
    k1, l1, l2, m, beta, y1, x2, x3, x4 = (S.k1, S.l1, S.l2, S.m, S.beta, S.y1, S.x2, S.x3,
                                           S.x4)
    g1, g2 = _gamma12()
    return sp.Matrix([
        -k1 * y1,
        -l1 * x2 - l2 * x3 - k1 * (x3 + _bbd()) * y1**2,
        _app_E() * x4 + k1 * x2 + k1 * x3,
        -k1 * m * (l1 * x2 + l2 * x3) + k1 * x4
        + beta * (_app_E() * x4 - k1 * _bbd()) * (1 / sp.Abs(g1) + 1 / sp.Abs(g2)),
    ])


def _eq38_A1() -> sp.Matrix:
    k1, l1, l2, m = S.k1, S.l1, S.l2, S.m
    # row 3 as typeset: two entries, the first "-k1 l1 m - k1 l2 m", the last cell empty
    return sp.Matrix([[-l1, -l2, 0], [k1, k1, _app_E()],
                      [-k1 * l1 * m - k1 * l2 * m, k1 + S.beta * _app_E() * S.G_gamma, 0]])


def _eq38_A2() -> sp.Matrix:
    return sp.Matrix([[0, -S.k1 * _x10_typo**2 * sp.exp(-2 * S.k1 * S.t), 0],
                      [0, 0, 0], [0, 0, 0]])


def _eq39_h1() -> sp.Matrix:
    return sp.Matrix([-S.k1 * _bbd() * S.y10**2 * sp.exp(-2 * S.k1 * S.t), 0,
                      -S.k1 * S.beta * _bbd() * S.G_gamma])


def _hurwitz_printed() -> sp.Matrix:
    """After Eq. 39: "0 < l1 < l2 and k1 + beta (A + bBB/D) G < 0" as quantities > 0."""
    return sp.Matrix([S.l1, S.l2 - S.l1, -(S.k1 + S.beta * _app_E() * S.G_gamma)])


def _hurwitz_difference() -> sp.Matrix:
    """Printed minus Routh-Hurwitz ``[a2, a0, a2 a1 - a0]`` of A1, by hand (c = A1[3,3])."""
    k1, l1, l2 = S.k1, S.l1, S.l2
    c = k1 + S.beta * _app_E() * S.G_gamma
    a2 = l1 - k1 - c
    a1 = k1 * (2 * l2 - l1) + c * (k1 - l1)
    a0 = k1 * c * (l1 - l2)
    return sp.Matrix([l1 - a2, l2 - l1 - a0, -c - (a2 * a1 - a0)])


def _eq40_41() -> sp.Matrix:
    return sp.Matrix([(-S.l1 * S.z2 - S.l2 * S.z1 / S.z3) / E_app,
                      (S.k1 * S.z3 - B_app * S.z4) / D_app])


def _eq42_45() -> sp.Matrix:
    k1, l1, l2, m, beta, b = S.k1, S.l1, S.l2, S.m, S.beta, S.b
    z1, z2, z3, z4 = S.z1, S.z2, S.z3, S.z4
    g = -l1 * z2 - l2 * z1 / z3
    return sp.Matrix([
        _app_E() * z4 + k1 * z2 * z3,
        -l1 * z2 - l2 * z1 / z3 - k1 * z3 * (z1 + _bbd() * z3),
        -k1 * z3,
        k1 * z3 * m * g + beta * (_app_E() * z4 - k1 * _bbd() * z3)
        * (1 / sp.Abs(g - k1 * b * z3) + 1 / sp.Abs(g + k1 * b * z3)),
    ])


def s1_printed() -> sp.Expr:
    """s1 as printed after Eq. 47 (A, B, D, E symbols)."""
    A, B, D, E, b, l1, l2 = A_app, B_app, D_app, E_app, S.b, S.l1, S.l2
    z1, z2, z3, z4, z5, z6 = _z_printed()
    return 1 / E * (l1 * (-B * (z1 + b * B / D * z3) * z4 + E * (z5 + z6)
                          - (D * z1 + b * B * z3) * (z5 - z6))
                    + l2 / z3 * ((A + b * B * B / D + B * z2) * z4 + D * z2 * (z5 + z6))
                    + l2 * z1 / z3 * (B * z4 + D * (z5 - z6)))


def s2_printed() -> sp.Expr:
    """s2 as printed after Eq. 47 (A, B, D, E symbols)."""
    A, B, D, E, b, k1, m, beta = A_app, B_app, D_app, E_app, S.b, S.k1, S.m, S.beta
    z1, z2, z3, z4, z5, z6 = _z_printed()
    del z1, z2, z3
    return 1 / D * (-k1 * (B * z4 + D * (z5 - z6))
                    + B * (B * z4 + D * (z5 - z6)) * m * E * (z5 + z6)
                    - B * beta * (A * z4 - b * B * (z5 - z6))
                    * (1 / sp.Abs(-b * B * z4 + E * (z5 + z6) - b * D * (z5 - z6))
                       + 1 / sp.Abs(b * B * z4 + E * (z5 + z6) + b * D * (z5 - z6))))


def _zd123_printed() -> tuple[sp.Expr, sp.Expr, sp.Expr]:
    e = _eq13_16()
    return e[0], e[1], e[2]


def _s1_difference() -> sp.Expr:
    """By hand: printed s1 = -nu1' + (l2/E)(2 D z2 z6/z3 - z1 z3' (1/z3 - 1/z3^2)).

    ``nu1' = -(l1 z2' + l2 z1'/z3 - l2 z1 z3'/z3^2)/E`` is the true s1, so printed - true
    = -2 nu1' + extra: the sign is flipped, ``z5 + z6`` stands where ``z5 - z6`` belongs
    and ``z1/z3`` where ``z1/z3^2`` belongs.
    """
    z1d, z2d, z3d = _zd123_printed()
    z1, z2, z3, z6 = S.z1, S.z2, S.z3, S.z6
    l1, l2, D, E = S.l1, S.l2, D_app, E_app
    nu1_dot = -(l1 * z2d + l2 * z1d / z3 - l2 * z1 * z3d / z3**2) / E
    return -2 * nu1_dot + l2 / E * (2 * D * z2 * z6 / z3 - z1 * z3d * (1 / z3 - 1 / z3**2))


def _s2_difference() -> sp.Expr:
    """By hand: printed s2 - true s2 = (2/D) B (B z4 + D (z5 - z6)) m E (z5 + z6) (flipped sign)."""
    B, D, E = B_app, D_app, E_app
    return 2 / D * B * (B * S.z4 + D * (S.z5 - S.z6)) * S.m * E * (S.z5 + S.z6)


def _w_printed() -> sp.Matrix:
    return sp.Matrix([S.z5 + S.z6 + (S.l1 * S.z2 + S.l2 * S.z1 / S.z3) / E_app,
                      S.z5 - S.z6 - (S.k1 * S.z3 - B_app * S.z4) / D_app])


def _eq46_47() -> sp.Matrix:
    nu = _eq40_41()
    return sp.Matrix([-S.K * (S.z5 + S.z6 - nu[0]) + _s1_sym,
                      -S.L * (S.z5 - S.z6 - nu[1]) + _s2_sym])


def _exps() -> tuple[sp.Expr, sp.Expr, sp.Expr]:
    return sp.exp(-S.k1 * S.t), sp.exp(-S.L * S.t), sp.exp(-S.K * S.t)


def _r12_printed() -> tuple[sp.Expr, sp.Expr]:
    e1, eL, _ = _exps()
    k1, L, D, E, y10, w20 = S.k1, S.L, D_app, E_app, S.y10, S.w20
    r1 = -(y10 * e1 + E * w20 / (L - k1) * eL) * (k1 * y10 * e1 + L * D * w20 / (L - k1) * eL)
    r2 = D * (y10 * e1 + D * w20 / (L - k1) * eL) ** -1 * w20 * eL
    return r1, r2


def _y1_exact() -> sp.Expr:
    """By hand, Eq. 48 with w2 = w20 e^{-Lt}: y1 = (y10 - c) e^{-k1 t} + c e^{-L t}.

    ``c = D w20/(L - k1)``.
    """
    e1, eL, _ = _exps()
    c = D_app * S.w20 / (S.L - S.k1)
    return (S.y10 - c) * e1 + c * eL


def _r1_difference() -> sp.Expr:
    e1, eL, _ = _exps()
    c = D_app * S.w20 / (S.L - S.k1)
    r1p, _ = _r12_printed()
    true = -_y1_exact() * (S.k1 * (S.y10 - c) * e1 + S.L * c * eL)
    return r1p - true


def _r2_difference() -> sp.Expr:
    _, eL, _ = _exps()
    _, r2p = _r12_printed()
    return r2p - D_app * S.w20 * eL / _y1_exact()


def _eq49_A2t_structure() -> sp.Matrix:
    r1, r2 = _reg("r12_state")()
    m, l1, l2 = S.m, S.l1, S.l2
    return sp.Matrix([[0, r1, 0], [r2, r2, 0], [-l1 * m * r2, -l2 * m * r2, r2]])


def _eq49_h2() -> sp.Matrix:
    e1, eL, eK = _exps()
    k1, L, b, m, beta = S.k1, S.L, S.b, S.m, S.beta
    B, E, y10, w10, w20 = B_app, E_app, S.y10, S.w10, S.w20
    _, r2 = _r12_printed()
    return sp.Matrix([
        -k1 * _bbd() * y10**2 * e1**2 - b * B * y10 * w20 * sp.exp(-(L + k1) * S.t)
        + E * w10 * eK,
        0,
        m * E * w10 * eK * (k1 + r2) - beta * _bbd() * (k1 + r2) * S.G_gamma,
    ])


def _h2_difference() -> sp.Matrix:
    e1, eL, eK = _exps()
    k1, b, m, beta, B, E = S.k1, S.b, S.m, S.beta, B_app, E_app
    y1 = _y1_exact()
    r2_true = D_app * S.w20 * eL / y1
    _, r2p = _r12_printed()
    return sp.Matrix([
        -k1 * _bbd() * (S.y10**2 * e1**2 - y1**2) - b * B * S.w20 * eL * (S.y10 * e1 - y1),
        0,
        (m * E * S.w10 * eK - beta * _bbd() * S.G_gamma) * (r2p - r2_true),
    ])


def _gamma_prime_printed() -> sp.Matrix:
    _, eL, eK = _exps()
    k1, l1, l2, b, x2, x3 = S.k1, S.l1, S.l2, S.b, S.x2, S.x3
    E, D = E_app, D_app
    return sp.Matrix([
        l1 * x2 - l2 * x3 - k1 * b * _x1_typo + E * S.w10 * eK - b * D * S.w20 * eL,
        k1 * b * _x1_typo - l1 * x2 - l2 * x3 + E * S.w10 * eK + b * D * S.w20 * eL,
    ])


def _w_in_time() -> dict[sp.Symbol, sp.Expr]:
    _, eL, eK = _exps()
    return {S.w1: S.w10 * eK, S.w2: S.w20 * eL}


def _y10w10_printed() -> sp.Expr:
    return S.z3 * (S.z5 + S.z6 + S.l1 * S.z2 / E_app) + S.l2 * S.z1 / E_app


def _reg(name: str, *args: object) -> Callable[[], sp.Matrix]:
    """Name the ``derive.regulation`` derivation an entry is held against.

    Data flows one way: ``derive.regulation`` reads the printed forms here (the
    ``paper`` law), so this module never imports it; it names the counterpart
    (module and function) and :mod:`importlib` resolves it when a check runs.
    """
    def get() -> sp.Matrix:
        fn = getattr(importlib.import_module(_REGULATION), name)
        return fn(*args)  # type: ignore[no-any-return]

    get.__name__ = name
    return get


def _zc(name: str, *args: object) -> Callable[[], sp.Matrix]:
    def get() -> sp.Matrix:
        from derive import z_coordinates

        return getattr(z_coordinates, name)(*args)

    get.__name__ = name
    return get


def _sec31_consequence_offset() -> str:
    return ("The term is 1/|v1| + 1/|v2| and grows without bound as the robot stops "
            "(bounded only by the plant's eps_v regularisation). h1 (and h2) therefore do "
            "not vanish and the x-dynamics settle at an equilibrium x* != 0 "
            "(derive.regulation.quasi_steady_offset): with y1 = 0, x2* -> -(bB/D) l2/(l2 - l1) "
            "= d l2/(l2 - l1) and x4* -> (bB/D) k1 m = -k1 m d, i.e. z4 -> m d phi', the "
            "lateral momentum of P_c at zero lateral slip. The regime |beta| E G >> k1 holds "
            "for |v| << 2|beta|/(m k1) = 32 m/s, i.e. throughout Sec. 4.1. So the paper's "
            "law (and the derived one, which shares Eqs. 40-41) leaves a steady position "
            "error z2 = x0 = d l2/(l2 - l1) = 0.10 m along the final heading (Sec. 4.1 "
            "values). Our corrected law replaces z1 by z1 + (bB/D) z3 in nu1 (the lateral "
            "offset of P_o itself): x2* = -(bB/D) k1 l2/((l2 - l1)(k1 + beta E G)) -> 0. "
            "Simulation (slipwmr regulate, Sec. 4.1 start, eps_v = 1e-3, 200 s): the derived "
            "law ends at x0 = 0.0998 m, y0 = 0, phi = 2.6e-4 rad (never settles); the corrected "
            "law ends 0.19 mm from the goal and settles (1 cm, 0.01 rad) at 118.6 s, and "
            "reaches the goal from all 192 starts of a 4 m x 4 m x all-headings grid.")


def _sec31_abde(extra: dict[sp.Symbol, sp.Expr] | None = None
                ) -> Callable[[], dict[sp.Symbol, sp.Expr]]:
    def get() -> dict[sp.Symbol, sp.Expr]:
        return {**abde_printed(), **(extra or {})}

    return get


def _manifold_abde() -> dict[sp.Symbol, sp.Expr]:
    return {**abde_printed(), **_manifold()}


_POS_Z = {"z3": (0.2, 1.5), "z4": (-1.0, 1.0), "z5": (2.0, 6.0), "z6": (2.0, 6.0)}
_POS_NU = {"nu1": (4.0, 12.0), "nu2": (-0.5, 0.5), "z3": (0.2, 1.5)}

SEC31: list[Typeset] = [
    Typeset("12", "z = Z(x0, y0, phi, eta', v1, v2)", _eq12, _zc("z_of_state_eq12"), "3.1",
            simplifier="expand", subs=abde_printed, extra_units=SEC31_UNITS,
            note="(bB/D) = -d: z1 is the lateral coordinate of P_o plus d phi."),
    Typeset("13-16", "z1', z2', z3', z4' along Eq. 11", _eq13_16, _zc("zdot_eq13_16", "abs"),
            "3.1", simplifier="expand", subs=abde_printed, extra_units=SEC31_UNITS,
            domain=_POS_Z,
            note="Derived by the chain rule along Eqs. 10-11 (d/dt Mv = F - Cv); Eq. 16 uses the "
                 "per-wheel lateral force beta eta' (1/|v1| + 1/|v2|) (see Eq. 8)."),
    Typeset("17-18", "z5' = u1, z6' = u2 (definition of the new inputs)",
            lambda: sp.Matrix([S.u1, S.u2]),
            lambda: _zc("zdot_eq13_18", "abs")()[4:, :], "3.1", simplifier="none"),
    Typeset("19-20", "u1, u2 = (Mv)_2', (Mv)_3' with Eq. 8 forces", _eq19_20,
            _zc("u_eq19_20", False), "3.1", simplifier="expand", subs=_manifold,
            positive=("v1", "v2"), expected="differs",
            erratum=Erratum(
                difference=lambda: sp.Matrix([
                    S.m / 2 * (S.v1 - S.v2) / (2 * S.b) * S.v2 * (S.d / S.b - 1),
                    S.m / 2 * (S.v1 - S.v2) / (2 * S.b) * S.v1 * (1 - S.d / S.b)]),
                correct_form="u1 = F1 + (m/2) phi' (eta' - (d/b) v2), u2 = F2 + (m/2) phi' "
                             "(eta' + (d/b) v1), phi' = (v1 - v2)/(2b): the printed C of Eq. "
                             "11 carries through",
                consequence="A law that turns u1, u2 into forces with the printed Eqs. 19-20 "
                            "realises u_i + (Cv)_printed - (Cv)_derived instead of u_i: the "
                            "w-dynamics (50-51) get the residual -m(b-d) phi'^2 (w1) and "
                            "m (1 - d/b) phi' v (w2); see the Eq. 50-51 entry for the paper law."),
            ),
    Typeset("21-24", "reduced system with (nu1, nu2) = (z5 + z6, z5 - z6)", _eq21_24,
            _zc("reduced_system_eq21_24", "abs"), "3.1", simplifier="expand",
            subs=abde_printed, extra_units=SEC31_UNITS, domain=_POS_NU),
    Typeset("25", "sigma-process [y1, x2, x3, x4]", _eq25, _reg("sigma_of_z_eq25"), "3.1",
            simplifier="none", note="Definition; undefined on z3 = 0 (the set N)."),
    Typeset("26-29", "sigma-dynamics of the reduced system", _eq26_29,
            _reg("sigma_dynamics_eq26_29", "abs"), "3.1", simplifier="expand",
            subs=abde_printed, extra_units=SEC31_UNITS,
            domain={"nu1": (4.0, 12.0), "nu2": (-0.5, 0.5), "y1": (0.2, 1.5)}),
    Typeset("30-31", "reduced law nu1(x), nu2(x)", _eq30_31, _reg("law_sigma_eq30_31"), "3.1",
            simplifier="expand", subs=abde_printed, extra_units=SEC31_UNITS,
            note="The design choice itself; its effect is checked by Eqs. 32-35."),
    Typeset("32-35", "reduced closed loop in sigma-coordinates", _eq32_35,
            _reg("closed_loop_sigma_eq32_35", "abs"), "3.1", simplifier="expand",
            subs=abde_printed, extra_units=SEC31_UNITS),
    Typeset("38", "A1", _eq38_A1, lambda: _reg("x_dynamics_eq36_39")()[0], "3.1",
            simplifier="expand", subs=abde_printed, extra_units=SEC31_UNITS, expected="differs",
            erratum=Erratum(
                difference=lambda: sp.Matrix([
                    [0, 0, 0], [0, 0, 0],
                    [-S.k1 * S.l2 * S.m, S.k1 + S.beta * _app_E() * S.G_gamma
                     + S.k1 * S.l2 * S.m, -(S.k1 + S.beta * _app_E() * S.G_gamma)]]),
                correct_form="row 3 of A1 = [-k1 l1 m, -k1 l2 m, k1 + beta (A + bB^2/D) G], "
                             "G = |gamma1|^-1 + |gamma2|^-1 (the typeset row merges its first "
                             "two entries and shifts the third); note A + bB^2/D = 1/m",
                consequence="A1 as printed is singular and not the system matrix; the "
                            "stability claim must be read with the corrected row 3. A1 also "
                            "depends on the state through G (it is not a constant matrix), so "
                            "'Hurwitz A1' is a frozen-G statement."),
            note="G_gamma stands for the printed (|gamma1|^-1 + |gamma2|^-1)."),
    Typeset("38", "A2(t)", _eq38_A2, lambda: _reg("x_dynamics_eq36_39")()[1], "3.1",
            simplifier="expand", subs=abde_printed, extra_units=SEC31_UNITS, expected="differs",
            erratum=Erratum(
                difference=lambda: sp.Matrix([
                    [0, -S.k1 * (_x10_typo**2 - S.y10**2) * sp.exp(-2 * S.k1 * S.t), 0],
                    [0, 0, 0], [0, 0, 0]]),
                correct_form="A2(t)[1,2] = -k1 y10^2 exp(-2 k1 t)",
                consequence="Typo (x10 is not defined; y10 = z3(0) is meant); no effect on "
                            "the argument."),
            ),
    Typeset("39", "h1(t)", _eq39_h1, lambda: _reg("x_dynamics_eq36_39")()[2], "3.1",
            simplifier="expand", subs=abde_printed, extra_units=SEC31_UNITS),
    Typeset("39", "lateral factor |gamma1|^-1 + |gamma2|^-1 as z3 -> 0 ('will disappear')",
            lambda: sp.S.Zero,
            lambda: _reg("gamma_eq35")().subs(S.y1, 0).applyfunc(lambda g: 1 / sp.Abs(g))
            .dot(sp.Matrix([1, 1])), "3.1", simplifier="expand", extra_units=SEC31_UNITS,
            expected="differs",
            erratum=Erratum(
                difference=lambda: -2 / sp.Abs(S.l1 * S.x2 + S.l2 * S.x3),
                correct_form="at y1 = 0 the factor is 2/|l1 x2 + l2 x3| = 2/|v|, which grows "
                             "without bound as x -> 0 (the robot stops)",
                consequence=_sec31_consequence_offset()),
            ),
    Typeset("38-39", "Hurwitz condition '0 < l1 < l2 and k1 + beta (A + bBB/D) G < 0' vs "
            "Routh-Hurwitz [a2, a0, a2 a1 - a0] of A1", _hurwitz_printed,
            _reg("hurwitz_conditions_derived"), "3.1", simplifier="expand", subs=abde_printed,
            extra_units=SEC31_UNITS, expected="differs",
            erratum=Erratum(
                difference=_hurwitz_difference,
                correct_form="with c = k1 + beta G/m: a2 = l1 - k1 - c, a0 = k1 c (l1 - l2), "
                             "a2 a1 - a0 = (l1 - k1) k1 (2 l2 - l1) + (-c)(l1 - k1)^2 + (-c) k1 "
                             "l2 + c^2 (l1 - k1); A1 is Hurwitz if 0 < k1 < l1 < l2 and c < 0 "
                             "(the paper misses k1 < l1)",
                consequence="The printed condition is not sufficient: k1 = 10, l1 = 1, l2 = 2, "
                            "c = -0.1 satisfies it but a2 = -8.9 < 0 (A1 not Hurwitz). The "
                            "eigenvalues cannot be 'assigned arbitrarily': a0 = k1 c (l1 - l2) "
                            "ties them to the state through c. Sec. 4.1's gains (k1 = 0.044 < "
                            "l1 = 1 < l2 = 2) satisfy the corrected condition."),
            note="Compared as lists of quantities that must be positive; their units differ by "
                 "construction (the dimension column reports it), the verdict is about the "
                 "conditions."),
    Typeset("40-41", "nu1(z), nu2(z)", _eq40_41, _reg("nu_z", "derived"), "3.1",
            simplifier="expand", subs=abde_printed, extra_units=SEC31_UNITS),
    Typeset("42-45", "reduced closed loop in z", _eq42_45, _reg("closed_loop_z_eq42_45", "abs"),
            "3.1", simplifier="expand", subs=abde_printed, extra_units=SEC31_UNITS),
    Typeset("s1", "s1 = d nu1/dt along Eqs. 13-18", s1_printed,
            lambda: _reg("s_derived", "derived", "abs")()[0], "3.1", simplifier="expand",
            subs=abde_printed, extra_units=SEC31_UNITS, expected="differs",
            erratum=Erratum(
                difference=_s1_difference,
                correct_form="s1 = -(l1 z2' + l2 z1'/z3 - l2 z1 z3'/z3^2)/E with z1', z2', z3' "
                             "of Eqs. 13-15",
                consequence="The printed s1 is -nu1' with z5 + z6 for z5 - z6 in z1' and z1/z3 "
                            "for z1/z3^2: w1' = -K w1 + (s1_printed - nu1') fails (Eq. 50), "
                            "the forward-speed loop is driven by -2 nu1' plus junk; see the "
                            "Eq. 50-51 paper-law entry. Simulation (slipwmr regulate --law "
                            "paper, Sec. 4.1): the robot accelerates backwards; the wheel "
                            "speeds pass 10^4 rad/s at t = 0.43 s (v1 = -40 m/s at 0.5 s)."),
            ),
    Typeset("s2", "s2 = d nu2/dt along Eqs. 13-18", s2_printed,
            lambda: _reg("s_derived", "derived", "abs")()[1], "3.1", simplifier="expand",
            subs=abde_printed, extra_units=SEC31_UNITS, domain=_POS_Z, expected="differs",
            erratum=Erratum(
                difference=_s2_difference,
                correct_form="s2 = (k1 z3' - B z4')/D = (1/D)(-k1 (Bz4 + D(z5-z6)) - B (Bz4 + "
                             "D(z5-z6)) m E (z5+z6) - B beta (...)(...))",
                consequence="The sign of the m E term is flipped: w2' = -L w2 + (2B/D) (Bz4 + "
                            "D(z5 - z6)) m E (z5 + z6) = -L w2 - (2B/D) m phi' v: the heading loop "
                            "gets a residual proportional to yaw rate times forward speed."),
            ),
    Typeset("46-47", "u1 + u2, u1 - u2 of the law solved for u1, u2", _eq46_47,
            lambda: (lambda u: sp.Matrix([u[0] + u[1], u[0] - u[1]]))(
                _reg("u_eq46_47", _eq40_41().subs(abde_printed()),
                     sp.Matrix([_s1_sym, _s2_sym]))()),
            "3.1", simplifier="expand", subs=abde_printed, extra_units=SEC31_UNITS),
    Typeset("48", "y1' along the error system", lambda: -S.k1 * S.y1 - D_app * S.w2,
            lambda: _reg("error_system_eq48_49", "abs")()[0], "3.1", simplifier="expand",
            subs=abde_printed, extra_units=SEC31_UNITS),
    Typeset("49", "A2~ in terms of r1 = -y1 (k1 y1 + D w2), r2 = D w2/y1", _eq49_A2t_structure,
            lambda: _reg("error_matrices_eq49")()[1], "3.1", simplifier="expand",
            subs=abde_printed, extra_units=SEC31_UNITS,
            note="Eq. 49's A1 is Eq. 38's (the text says 'Eq. 37'), with G now 1/|gamma1'| + "
                 "1/|gamma2'|."),
    Typeset("49", "A1 of the error system = A1 of Eq. 38 (derived)",
            lambda: _reg("x_dynamics_eq36_39")()[0], lambda: _reg("error_matrices_eq49")()[0],
            "3.1", simplifier="expand", extra_units=SEC31_UNITS),
    Typeset("49", "r1(t)", lambda: _r12_printed()[0],
            lambda: _reg("in_time", _reg("r12_state")()[0])(), "3.1", simplifier="expand",
            subs=abde_printed, extra_units=SEC31_UNITS, domain={"L": (1.2, 2.0), "t": (0, 5)},
            expected="differs",
            erratum=Erratum(
                difference=_r1_difference,
                correct_form="r1 = -y1(t) (k1 (y10 - c) e^{-k1 t} + L c e^{-L t}), y1(t) = "
                             "(y10 - c) e^{-k1 t} + c e^{-L t}, c = D w20/(L - k1)",
                consequence="E stands where D belongs (the printed r1 is dimensionally "
                            "inconsistent: E w20 is a speed, y10 is dimensionless) and y1(t) "
                            "lacks -c e^{-k1 t} (so the printed y1(0) = y10 + c, not y10). r1 "
                            "still decays, so the "
                            "convergence argument survives; the formula cannot be used to "
                            "predict the transient."),
            ),
    Typeset("49", "r2(t)", lambda: _r12_printed()[1],
            lambda: _reg("in_time", _reg("r12_state")()[1])(), "3.1", simplifier="cancel",
            subs=abde_printed, extra_units=SEC31_UNITS, domain={"L": (1.2, 2.0), "t": (0, 5)},
            expected="differs",
            erratum=Erratum(
                difference=_r2_difference,
                correct_form="r2 = D w20 e^{-L t} / y1(t), y1(t) as for r1",
                consequence="The printed y1(t) misses -c e^{-k1 t}; where y10 w10 >= 0 fails "
                            "or c ~ y10 the true y1(t) can cross zero (r2 unbounded: the set "
                            "z3 = 0), which the printed form hides."),
            ),
    Typeset("49", "h2(t)", _eq49_h2,
            lambda: _reg("in_time", _reg("error_matrices_eq49")()[2])(), "3.1",
            simplifier="expand", subs=abde_printed, extra_units=SEC31_UNITS,
            domain={"L": (1.2, 2.0), "t": (0, 5)}, expected="differs",
            erratum=Erratum(
                difference=_h2_difference,
                correct_form="h2 = [-k1 (bB/D) y1^2 - bB y1 w2 + E w1, 0, (k1 + r2)(m E w1 - "
                             "beta (bB/D) G')] with the exact y1(t), r2(t)",
                consequence="Row 1 uses y10 e^{-k1 t} for y1; row 3 inherits r2's error. Like "
                            "h1, h2 does not vanish: G' = 1/|gamma1'| + 1/|gamma2'| grows as "
                            "the robot stops (see the Eq. 39 entry)."),
            ),
    Typeset("49", "gamma1', gamma2' (= v1, v2 along the error system)", _gamma_prime_printed,
            lambda: _reg("gamma_prime_eq49")().subs(_w_in_time()), "3.1", simplifier="expand",
            subs=abde_printed, extra_units=SEC31_UNITS, expected="differs",
            erratum=Erratum(
                difference=lambda: sp.Matrix([2 * S.l1 * S.x2 - S.k1 * S.b * (_x1_typo - S.y1),
                                              S.k1 * S.b * (_x1_typo - S.y1)]),
                correct_form="gamma1' = -l1 x2 - l2 x3 - k1 b y1 + E w1 - b D w2, gamma2' = "
                             "-l1 x2 - l2 x3 + k1 b y1 + E w1 + b D w2",
                consequence="Typos (x1 for y1; +l1 x2 for -l1 x2 in gamma1'); a law coded "
                            "from them would misjudge the lateral traction factor."),
            ),
    Typeset("50-51", "w1' = -K w1, w2' = -L w2 under the derived law",
            lambda: sp.Matrix([-S.K * S.w1, -S.L * S.w2]).subs(
                dict(zip((S.w1, S.w2), _reg("w_z", "derived")(), strict=True))),
            _reg("w_dot", "derived", "abs"), "3.1", simplifier="expand", domain=_POS_Z,
            note="Exact along Eqs. 13-18; also exact with eps_v (the runtime form)."),
    Typeset("50-51", "w1' = -K w1, w2' = -L w2 under the printed law (s1, s2, C as typeset)",
            lambda: sp.Matrix([-S.K * S.w1, -S.L * S.w2]).subs(
                dict(zip((S.w1, S.w2), _reg("w_z", "derived")(), strict=True))),
            _reg("w_dot", "paper", "abs"), "3.1", simplifier="expand", subs=abde_printed,
            domain=_POS_Z, extra_units=SEC31_UNITS, expected="differs",
            erratum=Erratum(
                difference=lambda: sp.Matrix([
                    -_s1_difference() + S.m * (S.b - S.d) * (-B_app * S.z4 - D_app * (
                        S.z5 - S.z6))**2,
                    -_s2_difference() - S.m * (1 - S.d / S.b) * (-B_app * S.z4 - D_app * (
                        S.z5 - S.z6)) * E_app * (S.z5 + S.z6)]),
                correct_form="use the derived s1, s2 and C (regulation_control_derived)",
                consequence="Under the typeset law w1' + K w1 = (s1_p - s1) - m (b - d) phi'^2 "
                            "and w2' + L w2 = (s2_p - s2) + m (1 - d/b) phi' v: neither error "
                            "decays, so the reduced-system argument never applies. Simulated from "
                            "the Sec. 4.1 start the typeset law diverges within 0.5 s; with "
                            "the derived s1, s2, C, w1 and w2 decay at exactly K and L "
                            "(fitted 0.5000 1/s)."),
            ),
    Typeset("y10w10", "y10 w10 = z30 (z50 + z60 + l1 z20/E) + l2 z10/E", _y10w10_printed,
            _reg("y10_w10_derived"), "3.1", simplifier="expand", subs=abde_printed,
            extra_units=SEC31_UNITS),
]


# === Sec. 3.2: turning (Eqs. 52-73) ==================================================

# --- Sec. 3.2 transcriptions (typed as printed) -------------------------------------


def _turning(name: str, *args: object) -> Callable[[], Expr]:
    def get() -> Expr:
        from derive import turning

        return getattr(turning, name)(*args)

    get.__name__ = name
    return get


def _observer(name: str, *args: object) -> Callable[[], Expr]:
    def get() -> Expr:
        from derive import observer

        return getattr(observer, name)(*args)

    get.__name__ = name
    return get


def _eq54_A() -> sp.Expr:
    """Eq. 54: A = -eta'/(m v)(F1+F2) + F3 (1/m + d^2/I) - phi'(v^2 + eta'^2 + d phi' eta')/v."""
    m, I, d, v, ed, pd = S.m, S.I, S.d, S.v, S.eta_dot, S.phi_dot
    return (-ed / (m * v) * (S.F1 + S.F2) + S.F3 * (1 / m + d**2 / I)
            - pd * (v**2 + ed**2 + d * pd * ed) / v)


def _eq55_B() -> sp.Expr:
    """Eq. 55: B = -d b/I."""
    return -S.d * S.b / S.I


def _eq52() -> sp.Expr:
    """Eq. 52 as printed."""
    m, I, b, d, v, ed, pd = S.m, S.I, S.b, S.d, S.v, S.eta_dot, S.phi_dot
    bracket = (-d * b * v / I * (S.F1 - S.F2) - ed / m * (S.F1 + S.F2)
               + S.F3 * (v / m + d**2 * v / I) - pd * (v**2 + ed**2 + d * pd * ed))
    return S.F3_dsa / (v**2 + ed**2) * bracket + S.F3_dt


def _G_printed() -> sp.Expr:
    return S.F3_dsa * S.v / (S.v**2 + S.eta_dot**2)


def _eq53() -> sp.Expr:
    """Eq. 53: de/dt = dF3/dsa v/(v^2+eta'^2) [A + B u1] + dF3/dt, u1 = F1 - F2."""
    return _G_printed() * (_eq54_A() + _eq55_B() * (S.F1 - S.F2)) + S.F3_dt


def _eq58() -> sp.Expr:
    """Eq. 58: ds/dt = dF3/dsa v/(v^2+eta'^2) [A + B u1] + dF3/dt + lam e (A kept as A_esc)."""
    return _G_printed() * (S.A_esc + _eq55_B() * S.u1) + S.F3_dt + S.lam * S.e


def _eq59_u1() -> sp.Expr:
    """Eq. 59: u1 = -B^-1 (A_bar + gamma Phi), A_bar = A - dA."""
    return -(S.A_esc - S.dA + S.gamma * S.Phi) / _eq55_B()


def _eq60() -> sp.Expr:
    """Eq. 60 as a margin: |G (delta_A + N)| - |G dA + dF3/dt + lam e| > 0."""
    G = _G_printed()
    return sp.Abs(G * (S.delta_A + S.N_esc)) - sp.Abs(G * S.dA + S.F3_dt + S.lam * S.e)


def _eq61() -> sp.Expr:
    """Eq. 61 as a margin: |dF3/dsa| v/(v^2+eta'^2) N - lam |e| > 0."""
    return sp.Abs(S.F3_dsa) * S.v / (S.v**2 + S.eta_dot**2) * S.N_esc - S.lam * sp.Abs(S.e)


def _eq62() -> sp.Expr:
    """Eq. 62: m v' = F1 + F2 + m phi'(eta' + d phi')."""
    return S.F1 + S.F2 + S.m * S.phi_dot * (S.eta_dot + S.d * S.phi_dot)


def _eq65() -> sp.Expr:
    """Eq. 65: ds/dt = u2/m + phi'(eta' + d phi')."""
    return S.u2 / S.m + S.phi_dot * (S.eta_dot + S.d * S.phi_dot)


def _eq66() -> sp.Expr:
    """Eq. 66: u2 = -m C_bar + m k sgn(s), C_bar = C - dC."""
    return -S.m * (S.C_v - S.dC) + S.m * S.k_v * sp.sign(S.s_v)


def _eq66_reaching() -> sp.Expr:
    from derive import turning

    return turning.speed_reaching_product(_eq66())


def _eq66_reaching_derived() -> sp.Expr:
    from derive import turning

    return turning.speed_reaching_product(turning.speed_law_eq66())


def _i_r() -> dict[sp.Symbol, sp.Expr]:
    """I_r = I r, the reading that makes Eqs. 67-71 consistent."""
    return {S.I_r: S.I * S.r}


def _i_r_is_i() -> dict[sp.Symbol, sp.Expr]:
    """I_r = I_rz = I (Sec. 4.1's robot inertia), the tempting reading."""
    return {S.I_r: S.I}


def _eq67_numer() -> sp.Expr:
    return ((S.tau1 - S.tau2) * S.b - S.F3 * S.r * S.d
            - S.I_w * S.b * (S.th1_ddot - S.th2_ddot))


def _eq67() -> sp.Expr:
    """Eq. 67 solved for phi'': I_r phi'' + I_w b (th1'' - th2'') = (tau1 - tau2) b - F3 r d."""
    return _eq67_numer() / S.I_r


def _eq68_coeff() -> sp.Expr:
    """Eq. 68: zeta = phi' + (I_w b/I_r)(th1' - th2'): the coefficient."""
    return S.I_w * S.b / S.I_r


def _eq68_rate() -> sp.Expr:
    """Eq. 68: I_r zeta' = (tau1 - tau2) b - F3 r d."""
    return ((S.tau1 - S.tau2) * S.b - S.F3 * S.r * S.d) / S.I_r


def _eq69() -> sp.Expr:
    """Eqs. 69-70: I_r zeta_hat' = (tau1 - tau2) b - V r d, V = -N sgn(zeta - zeta_hat)."""
    V = -S.N_obs * sp.sign(S.zeta - S.zeta_hat)
    return ((S.tau1 - S.tau2) * S.b - V * S.r * S.d) / S.I_r


def _eq71() -> sp.Expr:
    """Eq. 71: I_r zeta_bar' = -r d N sgn(zeta_bar) - r d F3."""
    return -S.r * S.d * S.N_obs * sp.sign(S.zeta - S.zeta_hat) - S.r * S.d * S.F3


def _eq73() -> sp.Expr:
    """Eq. 73: H(s) = 1/(T_f s + 1)."""
    return 1 / (S.T_f * S.s_lap + 1)


_NOTE_AB = ("The paper's A and B of Eqs. 53-55 are not the Appendix's A = (m d^2 + I)/(m I), "
            "B = d/I: the F3 coefficient of Eq. 54 is the Appendix's A and Eq. 55's B equals "
            "-b times the Appendix's B. Code names them A_esc, B_esc.")

SEC32: list[Typeset] = [
    Typeset("52", "dF3/dt along (1)-(5)", _eq52, _turning("lateral_force_rate_eq52"), "3.2.1",
            simplifier="cancel", positive=("v",),
            note="Derived by differentiating sa = atan(eta'/v) (v > 0, as printed) with "
                 "eta'', v' from Eq. 11; the plant's regularised sa = atan(eta'/sqrt(v^2 + "
                 "eps_v^2)) differs by O(eps_v^2)."),
    Typeset("53-55", "A (Eq. 54)", _eq54_A, _turning("esc_drift_eq54"), "3.2.1",
            simplifier="cancel", positive=("v",), note=_NOTE_AB),
    Typeset("53-55", "B (Eq. 55)", _eq55_B, _turning("esc_input_gain_eq55"), "3.2.1",
            simplifier="cancel"),
    Typeset("53-55", "de/dt with A, B as printed (Eq. 53)", _eq53,
            _turning("lateral_force_rate_eq52"), "3.2.1", simplifier="cancel",
            positive=("v",), note="e = F3 - F3_ref with F3_ref constant: de/dt = dF3/dt."),
    Typeset("56-59", "ds/dt (Eq. 58)", _eq58, _turning("sliding_rate_eq58"), "3.2.1",
            simplifier="expand", note="s = e + s_int, s_int' = lam e (the integral of Eq. 56 "
                                      "is the controller state s_int)."),
    Typeset("56-59", "de/dt on ds/dt = 0 (Eq. 57)", lambda: -S.lam * S.e,
            _turning("sliding_motion_eq57"), "3.2.1", simplifier="none",
            note="On the sliding motion e' = -lam e > 0 for e < 0: F3 climbs towards F3_ref "
                 "until the slope dF3/dsa is too small for Eq. 60; that is the extremum search."),
    Typeset("56-59", "u1 (Eq. 59)", _eq59_u1, _turning("esc_law_eq59"), "3.2.1",
            simplifier="cancel",
            note="The law holds; the paper's alpha = 0.5 (N, the unit of s) makes the loop "
                 "fragile. Simulated (Sec. 4.2, mu = 0.3, v = 2 m/s, observed F3, 1 kHz "
                 "control, gains of slipwmr.turning): no sliding surface is ever captured and "
                 "mean |F3| stays at 1.4 % of the peak (1.2 % at alpha = 1 N), because s "
                 "moves by more than alpha/2 during the loop's delay (force tracking ~1 ms, "
                 "filter T_f) and the observed force's ripple (~0.4 N) is comparable to "
                 "alpha/2. alpha = 2 N gives 99.8 %, our alpha = 0.1 mu m g (5 N) 99.75 %."),
    Typeset("56-59", "attracting surfaces s* - k alpha, climbing branch (dF3/dsa < 0)",
            lambda: sp.S.Zero, _turning("esc_attracting_offset", -1), "3.2.1",
            simplifier="none", expected="differs",
            erratum=Erratum(
                difference=lambda: -S.alpha_esc / 2,
                correct_form="s converges to k alpha + alpha/2 while dF3/dsa < 0 and to k alpha "
                             "while dF3/dsa > 0 (sgn of the jump of ds/dt across a zero of "
                             "sin(2 pi s/alpha) is -sgn(dF3/dsa) sgn(cos))",
                consequence="With lateral traction opposing slip (beta < 0 in Sec. 4.1, F3 = "
                            "-Y(sa)), dF3/dsa < 0 on the branch the ESC climbs, so the printed "
                            "'s converges to k alpha' holds only past the peak. Harmless for "
                            "the law (every attracting surface gives e' = -lam e), but an "
                            "implementation that initialises s on k alpha starts on a "
                            "repelling surface."),
            note="The paper's claim holds iff dF3/dsa > 0 (see the next item)."),
    Typeset("56-59", "attracting surfaces s* - k alpha, past the peak (dF3/dsa > 0)",
            lambda: sp.S.Zero, _turning("esc_attracting_offset", 1), "3.2.1",
            simplifier="none"),
    Typeset("60-61", "sliding existence margin (Eq. 60)", _eq60,
            _turning("existence_margin_eq60"), "3.2.1", simplifier="expand", positive=("v",),
            note="Derived as |coefficient of Phi in ds/dt| - |rest of ds/dt| under Eq. 59 "
                 "with gamma = delta_A + N."),
    Typeset("60-61", "sufficient margin, dF3/dt|t = 0 (Eq. 61)", _eq61,
            _turning("existence_margin_eq61"), "3.2.1", simplifier="expand", positive=("v",),
            note="Eq. 61 is sufficient (triangle inequality), not equivalent to Eq. 60."),
    Typeset("62-66", "m v' (Eq. 62)", _eq62, _turning("forward_speed_eq62"), "3.2.2",
            simplifier="expand"),
    Typeset("62-66", "m v' in u2 (Eq. 63)", lambda: S.u2 + S.m * S.phi_dot
            * (S.eta_dot + S.d * S.phi_dot), _turning("forward_speed_eq62"), "3.2.2",
            simplifier="expand", subs=lambda: {S.F1: S.u2 - S.F2}),
    Typeset("62-66", "ds/dt of s = v - v_r (Eq. 65)", _eq65, _turning("speed_rate_eq65"),
            "3.2.2", simplifier="expand"),
    Typeset("62-66", "C(phi', eta') (Eq. 65)", lambda: S.phi_dot * (S.eta_dot
            + S.d * S.phi_dot), _turning("speed_drift_eq65"), "3.2.2", simplifier="expand",
            note="The paper's C of Eq. 65 is not Eq. 11's C(phi'); the paper's mu in k = "
                 "delta_C + mu is not the friction coefficient; s of Eq. 64 is not s of Eq. 56."),
    Typeset("62-66", "u2 (Eq. 66)", _eq66, _turning("speed_law_eq66"), "3.2.2",
            simplifier="expand", expected="differs",
            erratum=Erratum(
                difference=lambda: 2 * S.m * S.k_v * sp.sign(S.s_v),
                correct_form="u2 = -m C_bar - m k sgn(s)",
                consequence="Under the printed law ds/dt = dC + k sgn(s), so s ds/dt = s dC + "
                            "k |s| >= (k - delta_C)|s| > 0: the speed error is driven away from "
                            "zero at rate >= k - delta_C; the robot speeds up or slows down "
                            "without bound instead of holding v_r. Simulated (slipwmr.turning, "
                            "controller 'eq66_printed', Sec. 4.2 scenario mu = 0.3, v_r = 2 "
                            "m/s, otherwise the derived loop): v falls to 1.75 m/s at 5 s and "
                            "to -0.15 m/s at 10 s (rms error 1.62 m/s), the turn is lost "
                            "(mean |F3| = 20 % of the peak) and the torques blow up as v "
                            "crosses 0 (rms 4.8e3 N m); with the derived sign the rms speed "
                            "error is 2.3e-4 m/s."),
            ),
    Typeset("62-66", "s ds/dt under u2 (Eqs. 65-66)", _eq66_reaching,
            _eq66_reaching_derived, "3.2.2",
            simplifier="expand", expected="differs",
            erratum=Erratum(
                difference=lambda: 2 * S.k_v * S.s_v * sp.sign(S.s_v),
                correct_form="s ds/dt = s dC - k |s| < 0 for k > delta_C",
                consequence="The printed law makes s ds/dt = s dC + k|s| > 0: a repelling, not "
                            "attracting, sliding surface."),
            ),
    Typeset("67-72", "phi'' from Eq. 67 (I_r = I r)", _eq67,
            _observer("yaw_acceleration_eq67"), "3.2.3", simplifier="cancel", subs=_i_r,
            note="Eq. 67 is the yaw row of Eq. 1a times r with F_i = (tau_i - I_w th_i'')/r "
                 "(Eq. 1b)."),
    Typeset("67-72", "phi'' from Eq. 67 read with I_r = I_rz = I (Sec. 4.1)", _eq67,
            _observer("yaw_acceleration_eq67"), "3.2.3", simplifier="cancel", subs=_i_r_is_i,
            expected="inconsistent",
            erratum=Erratum(
                difference=lambda: _eq67_numer() * (1 / S.I - 1 / (S.I * S.r)),
                correct_form="I_r = I r (units kg m^3); equivalently divide Eq. 67 by r: "
                             "I phi'' + (I_w b/r)(th1'' - th2'') = (tau1 - tau2) b/r - F3 d",
                consequence="With I_r read as the robot's inertia (I_rz = 0.537 kg m^2 of Sec. "
                            "4.1) Eq. 67 is dimensionally inconsistent (phi'' comes out in "
                            "m/s^2) and the observer's zeta, zeta_hat are off by the factor r = "
                            "0.095: the estimate of F3 would be scaled wrongly. slipwmr uses "
                            "I_r = I r."),
            ),
    Typeset("67-72", "zeta coefficient I_w b/I_r (Eq. 68)", _eq68_coeff,
            _observer("zeta_coefficient"), "3.2.3", simplifier="cancel", subs=_i_r,
            note="Derived as the unique coefficient that removes F1 - F2 from zeta'."),
    Typeset("67-72", "zeta' (Eq. 68)", _eq68_rate, _observer("zeta_rate_eq68"), "3.2.3",
            simplifier="cancel", subs=_i_r),
    Typeset("67-72", "zeta_hat' (Eqs. 69-70)", _eq69, _observer("observer_rate_eq69"), "3.2.3",
            simplifier="cancel", subs=_i_r),
    Typeset("67-72", "I_r zeta_bar' (Eq. 71)", _eq71, _observer("error_rate_eq71"), "3.2.3",
            simplifier="expand",
            note="zeta_bar zeta_bar' = -(r d/I_r)(N |zeta_bar| + F3 zeta_bar) < 0 iff N > |F3|: "
                 "the printed condition N > max|F3| is right."),
    Typeset("67-72", "V_eq (Eq. 72)", lambda: S.F3, _observer("equivalent_injection_eq72"),
            "3.2.3", simplifier="none"),
    Typeset("73", "H(s) of the filter state V_f' = (V - V_f)/T_f", _eq73,
            _observer("filter_transfer_eq73"), "3.2.3", simplifier="cancel"),
]

ASSUMPTIONS += [
    Assumption("sign of the lateral force in Sec. 3.2",
               "F3 = -Y(sa): the lateral force opposes the lateral slip, so dF3/dsa < 0 on the "
               "branch the ESC climbs; maximising F3 > 0 turns the robot left (counter-"
               "clockwise) with sa < 0.",
               "Sec. 4.1: beta = -12 < 0 (Eq. 8); Eq. 52's F3 (v/m + d^2 v/I) term."),
    Assumption("what the turning controller measures",
               "The controller reads eta', v1, v2 (slip is measurable, Sec. 2), phi' and the "
               "wheel spins; it never reads F3: it uses the observer's filtered estimate (Eq. "
               "73). In A_bar (Eq. 54) F1 + F2 is the asked-for u2.",
               "Sec. 3.2.3: 'The estimate of the lateral traction force out of the filter will "
               "be used in the ESC algorithm.'"),
]


def entries() -> list[Typeset]:
    """All checked items, in paper order."""
    return [*SEC2, *SEC31, *SEC32]


_RANGE_RE = re.compile(r"^(\d+)-(\d+)$")


def expand_eq(label: str) -> tuple[str, ...]:
    """Return the single equation numbers a paper-check label covers.

    ``"46-47"`` -> ``("46", "47")``, ``"13-16"`` -> ``("13", "14", "15", "16")``; other
    labels (``"1a"``, ``"App.Minv"``, ``"s1"``) stand for themselves. The manifest, the
    paper check's JSON and the equation index all use these single labels.
    """
    m = _RANGE_RE.match(label)
    if m is None:
        return (label,)
    lo, hi = int(m.group(1)), int(m.group(2))
    if hi <= lo:
        raise ValueError(f"equation range {label!r} is not increasing")
    return tuple(str(k) for k in range(lo, hi + 1))


def eq_label(label: str) -> str:
    """The one display style of a paper-check label: single numbers, ``"46, 47"``."""
    return ", ".join(expand_eq(label))
