"""Sec. 2 and the Appendix: the WMR subject to wheel slip, derived from first principles.

Everything here is *derived*: rigid-body kinematics of the points ``P_c``, ``P_o``
and the wheel centres, Newton-Euler for the body, torque balance for the wheels,
and then the change to local velocities that gives Eq. 11. The paper's typeset
forms live in :mod:`derive.paper` and are only compared against these.

Notes:
    (lead) Wheel 1 is the right wheel, ``F3`` is the axle's total lateral force
    at ``P_o``, and ``P_c`` is ``d`` ahead of ``P_o``: the signs of Eqs. 1a, 3-5
    and 10 fix these (see :mod:`derive.symbols`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import sympy as sp

from derive import symbols as S
from derive.spec import FunctionSpec, port

# --- rigid-body geometry ------------------------------------------------------


def rotation(angle: sp.Expr) -> sp.Matrix:
    """Planar rotation body -> world."""
    return sp.Matrix([[sp.cos(angle), -sp.sin(angle)], [sp.sin(angle), sp.cos(angle)]])


def _time_functions() -> tuple[sp.Function, sp.Function, sp.Function]:
    t = S.t
    return sp.Function("xc")(t), sp.Function("yc")(t), sp.Function("ph")(t)


#: body-frame offsets from P_c of the points of Fig. 1
OFFSETS: dict[str, tuple[sp.Expr, sp.Expr]] = {
    "P_o": (-S.d, sp.S.Zero),
    "wheel1": (-S.d, -S.b),
    "wheel2": (-S.d, S.b),
}


def point_velocity_body(offset: tuple[sp.Expr, sp.Expr]) -> sp.Matrix:
    """Body-frame velocity of a point of the robot at ``offset`` from ``P_c``.

    Returns ``R(phi)^T d/dt (r_c + R(phi) rho)`` in terms of ``x_c_dot, y_c_dot,
    phi, phi_dot``.
    """
    xc, yc, ph = _time_functions()
    rho = sp.Matrix(offset)
    pos = sp.Matrix([xc, yc]) + rotation(ph) * rho
    vel_world = pos.diff(S.t)
    vel_body = rotation(ph).T * vel_world
    return _to_symbols(sp.simplify(vel_body))


def _to_symbols(expr: sp.Basic) -> sp.Basic:
    """Replace the time functions and their derivatives by table symbols."""
    xc, yc, ph = _time_functions()
    t = S.t
    reps = {
        xc.diff(t, 2): S.x_c_ddot, yc.diff(t, 2): S.y_c_ddot, ph.diff(t, 2): S.phi_ddot,
        xc.diff(t): S.x_c_dot, yc.diff(t): S.y_c_dot, ph.diff(t): S.phi_dot,
        xc: S.x_c, yc: S.y_c, ph: S.phi,
    }
    return expr.subs(reps)


# --- Eq. 1a, 1b: Newton-Euler -------------------------------------------------


def newton_euler_eq1a() -> sp.Matrix:
    """Eq. 1a: body dynamics ``[m x_c'', m y_c'', I phi'']`` as sums of applied forces.

    Forces are applied in the body frame: ``F1`` along body x at wheel 1, ``F2``
    along body x at wheel 2, ``F3`` along body y at ``P_o``. The yaw moment about
    ``P_c`` of a force ``f`` at offset ``rho`` is ``rho_x f_y - rho_y f_x``.

    Returns:
        Column ``[(F1+F2) cos - F3 sin, (F1+F2) sin + F3 cos, (F1-F2) b - F3 d]``
        as derived, i.e. the right-hand sides of Eq. 1a.
    """
    loads = [("wheel1", sp.Matrix([S.F1, 0])), ("wheel2", sp.Matrix([S.F2, 0])),
             ("P_o", sp.Matrix([0, S.F3]))]
    force_world = sp.zeros(2, 1)
    moment = sp.S.Zero
    for where, f_body in loads:
        rx, ry = OFFSETS[where]
        force_world += rotation(S.phi) * f_body
        moment += rx * f_body[1] - ry * f_body[0]
    return sp.Matrix([sp.expand(force_world[0]), sp.expand(force_world[1]), sp.expand(moment)])


def wheel_spin_eq1b() -> sp.Matrix:
    """Eq. 1b: wheel spin accelerations ``theta_i''`` from torque balance.

    The contact force ``F_i`` (forward on the robot) acts backwards on the wheel at
    lever arm ``r``: ``I_w theta_i'' = tau_i - F_i r``.

    Returns:
        ``[th1_ddot, th2_ddot]``.
    """
    return sp.Matrix([(S.tau1 - S.F1 * S.r) / S.I_w, (S.tau2 - S.F2 * S.r) / S.I_w])


# --- Eqs. 3-5: slip-permitting velocity definitions ----------------------------


@cache
def constraints_eq3_5() -> sp.Matrix:
    """Eqs. 3-5: ``[v1, v2, eta_dot]`` from the world-frame velocity of ``P_c``.

    ``v_i`` is the body-x velocity of wheel centre ``i``; ``eta_dot`` the body-y
    velocity of ``P_o`` (equal for both wheel centres, which lie on the axle).
    """
    vw1 = point_velocity_body(OFFSETS["wheel1"])
    vw2 = point_velocity_body(OFFSETS["wheel2"])
    vo = point_velocity_body(OFFSETS["P_o"])
    assert sp.simplify(vw1[1] - vo[1]) == 0 and sp.simplify(vw2[1] - vo[1]) == 0
    return sp.Matrix([sp.expand(vw1[0]), sp.expand(vw2[0]), sp.expand(vo[1])])


# --- Eq. 2: slip ----------------------------------------------------------------


def speed_abs(speed: sp.Expr, regularised: bool = True) -> sp.Expr:
    """|speed| in slip denominators: ``sqrt(speed^2 + eps_v^2)`` when regularised.

    The slip definitions of Eq. 2 divide by the wheel speed and are 0/0 at rest
    (the paper's own start state, Sec. 4.1). ``eps_v`` is the one named
    regularisation of the model; it is a parameter of every emitted plant.
    The denominators use |v| (not v as printed): with ``v < 0`` the printed
    ``(r theta' - v)/v`` gives a traction force pointing the wrong way.
    """
    if regularised:
        return sp.sqrt(speed**2 + S.eps_v**2)
    return sp.Abs(speed)


def slip_eq2(regularised: bool = False, printed_sign: bool = False) -> sp.Matrix:
    """Eq. 2: ``[sr1, sr2, sa]`` from wheel spin and local velocities.

    Args:
        regularised: use :func:`speed_abs` with ``eps_v`` in the denominators.
        printed_sign: divide by ``v_i`` (as printed) instead of ``|v_i|``.
    """
    vv = (S.v1 + S.v2) / 2

    def den(x: sp.Expr) -> sp.Expr:
        return x if printed_sign else speed_abs(x, regularised)

    return sp.Matrix([(S.r * S.th1_dot - S.v1) / den(S.v1),
                      (S.r * S.th2_dot - S.v2) / den(S.v2),
                      sp.atan(S.eta_dot / den(vv))])


# --- Eq. 6, 7: Magic Formula and traction rate --------------------------------


def magic_formula_eq6(arg: sp.Expr, k1: sp.Expr = S.K1, k2: sp.Expr = S.K2,
                      k3: sp.Expr = S.K3, k4: sp.Expr = S.K4,
                      sv: sp.Expr = sp.S.Zero) -> sp.Expr:
    """Eq. 6: ``F = K1 sin(K2 atan(S K3 + K4 (atan(S K3) - S K3))) + Sv``."""
    return k1 * sp.sin(k2 * sp.atan(arg * k3 + k4 * (sp.atan(arg * k3) - arg * k3))) + sv


def traction_slope_eq7(arg: sp.Expr = S.S) -> sp.Expr:
    """Eq. 7, first factor: ``dF/dS`` of the Magic Formula (Eq. 6) at ``S = arg``."""
    x = sp.Dummy("x", real=True)
    return sp.diff(magic_formula_eq6(x), x).subs(x, arg)


def slip_ratio_rate_eq7() -> sp.Expr:
    """Eq. 7, second factor: ``d sr_1/dt`` along Eq. 1b (wheel 1; printed sign convention, v > 0).

    ``sr(t) = (r theta'(t) - v(t)) / v(t)`` differentiated in time, ``theta''``
    replaced by Eq. 1b; contains ``v1_dot``, the wheel-centre acceleration.
    """
    th = sp.Function("th_dot")(S.t)
    vt = sp.Function("v_t")(S.t)
    rate = ((S.r * th - vt) / vt).diff(S.t)
    rate = rate.subs({th.diff(S.t): wheel_spin_eq1b()[0], vt.diff(S.t): S.v1_dot})
    return sp.together(rate.subs({th: S.th1_dot, vt: S.v1}))


def traction_rate_eq7() -> sp.Expr:
    """Eq. 7: ``dF_1/dt = dF/dsr (sr_1) * d sr_1/dt``: Eq. 6 differentiated through 2 and 1b."""
    return traction_slope_eq7(S.sr1) * slip_ratio_rate_eq7()


# --- Eq. 8: linear traction --------------------------------------------------


def linear_traction_eq8(regularised: bool = False, per_wheel_lateral: bool = True
                        ) -> sp.Matrix:
    """Eq. 8: ``[F1, F2, F3]`` linear in slip: ``F_i = alpha sr_i``, ``F3 = beta sa``.

    Args:
        regularised: use ``eps_v`` in the slip denominators.
        per_wheel_lateral: ``F3`` is the sum of both wheels' lateral forces, each
            ``beta * eta_dot / |v_i|`` (the form Eqs. 16, 24, 29, 35, 45 and s2 use).
            ``False`` gives Eq. 8 as printed, ``beta * eta_dot / v`` with ``v`` the
            mean speed. The two are different models (see the paper check).
    """
    sr1, sr2, _ = slip_eq2(regularised)
    if per_wheel_lateral:
        f3 = S.beta * S.eta_dot * (1 / speed_abs(S.v1, regularised)
                                   + 1 / speed_abs(S.v2, regularised))
    else:
        f3 = S.beta * S.eta_dot / speed_abs((S.v1 + S.v2) / 2, regularised)
    return sp.Matrix([S.alpha * sr1, S.alpha * sr2, f3])


def wheel_speed_for_force(force: sp.Expr, vi: sp.Expr, regularised: bool = True) -> sp.Expr:
    """Eq. 8 inverted: the wheel spin rate that makes wheel force ``force`` at speed ``vi``.

    ``F = alpha (r theta' - v)/|v|_eps``  =>  ``theta' = (v + F |v|_eps / alpha) / r``.
    """
    th = sp.Symbol("th", real=True)
    sol = sp.solve(sp.Eq(S.alpha * (S.r * th - vi) / speed_abs(vi, regularised), force), th)
    assert len(sol) == 1
    return sp.simplify(sol[0])


# --- Eq. 9: pure rolling -------------------------------------------------------


def pure_rolling_eq9() -> sp.Matrix:
    """Eq. 9: ``[v, w]`` from wheel spin under pure rolling (``sr_i = 0``, ``eta_dot = 0``).

    With ``sr_i = 0``, ``v_i = r theta_i'``; Eqs. 3-4 give ``v = (v1+v2)/2`` and
    ``w = phi_dot = (v1 - v2)/(2b)``.

    Returns:
        The 2x2 map ``[[dv/dth1, dv/dth2], [dw/dth1, dw/dth2]]``.
    """
    c = constraints_eq3_5()
    # forward speed of P_o is x_c_dot cos + y_c_dot sin; solve for it and phi_dot
    vf = sp.Symbol("vf")
    eqs = [sp.Eq(e.subs(S.x_c_dot * sp.cos(S.phi) + S.y_c_dot * sp.sin(S.phi), vf), rhs)
           for e, rhs in ((c[0], S.r * S.th1_dot), (c[1], S.r * S.th2_dot))]
    sol = sp.solve(eqs, [vf, S.phi_dot], dict=True)[0]
    out = sp.Matrix([sol[vf], sol[S.phi_dot]])
    return out.jacobian([S.th1_dot, S.th2_dot])


# --- Eq. 10: kinematics of P_o ----------------------------------------------------


@cache
def world_velocity_of_com() -> sp.Matrix:
    """Eqs. 3-5 inverted: ``[x_c_dot, y_c_dot, phi_dot]`` from ``phi`` and ``[eta_dot, v1, v2]``."""
    c = constraints_eq3_5()
    sol = sp.solve([sp.Eq(c[0], S.v1), sp.Eq(c[1], S.v2), sp.Eq(c[2], S.eta_dot)],
                   [S.x_c_dot, S.y_c_dot, S.phi_dot], dict=True)[0]
    return sp.Matrix([sp.simplify(sol[S.x_c_dot]), sp.simplify(sol[S.y_c_dot]),
                      sp.simplify(sol[S.phi_dot])])


@cache
def kinematics_eq10() -> sp.Matrix:
    """Eq. 10: ``[x0_dot, y0_dot, phi_dot]`` of ``P_o`` from ``[eta_dot, v1, v2]``.

    ``P_o = P_c - d (cos phi, sin phi)``, differentiated, with Eqs. 3-5 inverted.
    """
    wc = world_velocity_of_com()
    x0_dot = wc[0] + S.d * sp.sin(S.phi) * wc[2]
    y0_dot = wc[1] - S.d * sp.cos(S.phi) * wc[2]
    return sp.Matrix([sp.simplify(x0_dot), sp.simplify(y0_dot), wc[2]])


def kinematics_eq10_matrix() -> sp.Matrix:
    """Eq. 10 as the 3x3 map ``[eta_dot, v1, v2] -> [x0_dot, y0_dot, phi_dot]``."""
    return sp.simplify(kinematics_eq10().jacobian([S.eta_dot, S.v1, S.v2]))


# --- Eq. 11 and the Appendix ---------------------------------------------------------


@dataclass(frozen=True)
class LocalModel:
    """Eq. 11: ``M v' + C(phi') v = F`` with ``v = [eta', v1, v2]``, ``F = [F3, F1, F2]``.

    Attributes:
        M: inertia matrix (Appendix).
        C: ``C(phi_dot)``, linear in the explicit yaw rate ``phi_dot``.
        M_inv: inverse of ``M`` (Appendix).
        A, B, D, E: the Appendix constants with ``M_inv`` of the printed structure.
    """

    M: sp.Matrix
    C: sp.Matrix
    M_inv: sp.Matrix
    A: sp.Expr
    B: sp.Expr
    D: sp.Expr
    E: sp.Expr


VEL = sp.Matrix([S.eta_dot, S.v1, S.v2])
VEL_DOT = sp.Matrix([S.eta_ddot, S.v1_dot, S.v2_dot])
FORCE = sp.Matrix([S.F3, S.F1, S.F2])


@cache
def local_model() -> LocalModel:
    """Eq. 11: derive ``M``, ``C(phi_dot)``, ``M^-1`` and ``A, B, D, E`` from Eqs. 1a, 3-5.

    The world-frame velocity of ``P_c`` is written in local velocities
    ``[eta_dot(t), v1(t), v2(t)]`` and ``phi(t)``, differentiated in time (the
    chain rule's ``phi'`` is kept as the symbol ``phi_dot``: that is the ``phi'``
    of ``C(phi')``), substituted in Eq. 1a and solved for ``[F3, F1, F2]``.
    ``M`` is the Jacobian of ``F`` in ``v'``; ``C v`` the remainder.

    Note:
        (lead) ``C`` is not unique as a matrix: ``phi_dot = (v1-v2)/(2b)`` lets one
        move terms between columns. This form is the one the chain rule gives; the
        paper check compares ``C v`` on the manifold ``phi_dot = (v1-v2)/(2b)``.
    """
    t = S.t
    eta_f, v1_f, v2_f, ph = (sp.Function(n)(t) for n in ("eta_f", "v1_f", "v2_f", "ph"))
    wc = world_velocity_of_com()
    sub_t = {S.eta_dot: eta_f, S.v1: v1_f, S.v2: v2_f, S.phi: ph}
    xc_dot_t, yc_dot_t = wc[0].subs(sub_t), wc[1].subs(sub_t)
    # the yaw rate is phi'(t); by Eqs. 3-5 it equals wc[2] = (v1-v2)/(2b)
    phd_t = wc[2].subs(sub_t)
    acc = {
        S.x_c_ddot: xc_dot_t.diff(t), S.y_c_ddot: yc_dot_t.diff(t), S.phi_ddot: phd_t.diff(t),
    }
    back = {eta_f.diff(t): S.eta_ddot, v1_f.diff(t): S.v1_dot, v2_f.diff(t): S.v2_dot,
            ph.diff(t): S.phi_dot}
    lhs = sp.Matrix([S.m * acc[S.x_c_ddot], S.m * acc[S.y_c_ddot], S.I * acc[S.phi_ddot]])
    lhs = lhs.subs(back).subs({eta_f: S.eta_dot, v1_f: S.v1, v2_f: S.v2, ph: S.phi})
    rhs = newton_euler_eq1a()
    sol = sp.solve(list(lhs - rhs), [S.F3, S.F1, S.F2], dict=True)[0]
    F = sp.Matrix([sp.expand(sp.simplify(sol[S.F3])), sp.expand(sp.simplify(sol[S.F1])),
                   sp.expand(sp.simplify(sol[S.F2]))])
    M = F.jacobian(VEL_DOT).applyfunc(sp.factor)
    Cv = (F - M * VEL_DOT).applyfunc(sp.expand)
    # C(phi_dot): Cv is linear in phi_dot and in v
    C = (Cv.jacobian(VEL)).applyfunc(sp.factor)
    assert (C * VEL - Cv).applyfunc(sp.expand) == sp.zeros(3, 1)
    M_inv = M.inv().applyfunc(sp.factor)
    A = M_inv[0, 0]
    B = sp.factor(-M_inv[0, 1] / S.b)
    E = sp.factor((M_inv[1, 1] + M_inv[1, 2]) / 2)
    D = sp.factor((M_inv[1, 2] - M_inv[1, 1]) / (2 * S.b))
    return LocalModel(M=M, C=C, M_inv=M_inv, A=A, B=B, D=D, E=E)


def minv_structure() -> sp.Matrix:
    """Appendix: the printed structure of ``M^-1`` in terms of ``A, B, D, E``."""
    A, B, D, E = sp.symbols("A B D E")
    return sp.Matrix([[A, -S.b * B, S.b * B], [-S.b * B, E - S.b * D, E + S.b * D],
                      [S.b * B, E + S.b * D, E - S.b * D]])


def kinetic_energy() -> sp.Expr:
    """Kinetic energy of the body in local velocities (for an independent check of ``M``).

    ``T = m |v_c|^2 / 2 + I phi'^2 / 2``, with ``v_c`` the velocity of ``P_c``:
    ``M = d^2 T / dv^2`` must equal the ``M`` of :func:`local_model`.
    """
    wc = world_velocity_of_com()
    return sp.expand(sp.trigsimp(S.m * (wc[0] ** 2 + wc[1] ** 2) / 2 + S.I * wc[2] ** 2 / 2))


def local_accelerations(force: sp.Matrix) -> sp.Matrix:
    """Eq. 11 solved: ``v' = M^-1 (F - C(phi_dot) v)`` with ``phi_dot = (v1 - v2)/(2b)``."""
    lm = local_model()
    yaw = world_velocity_of_com()[2]
    return (lm.M_inv * (force - lm.C.subs(S.phi_dot, yaw) * VEL)).applyfunc(sp.expand)


# --- plants ------------------------------------------------------------------------


# Modal coordinates of the evaluation form (local to this module, substituted back).
_V = sp.Symbol("v_mean__", real=True)
_W = sp.Symbol("yaw_rate__", real=True)
_SIGMA = sp.Symbol("F_sum__", real=True)
_DELTA = sp.Symbol("F_diff__", real=True)


def plant_rhs_as_derived(with_spin: bool = True) -> sp.Matrix:
    """Eqs. 10, 11 (and 1b) as derived: ``[kinematics_eq10(); local_accelerations(FORCE);
    wheel_spin_eq1b()]``, the forces ``F1, F2, F3`` left as symbols.

    Args:
        with_spin: append Eq. 1b's wheel spin rates (full plant) or not (design plant).
    """
    spin = list(wheel_spin_eq1b()) if with_spin else []
    return sp.Matrix([*kinematics_eq10(), *local_accelerations(FORCE), *spin])


@cache
def plant_rhs_in_forces(with_spin: bool = True) -> sp.Matrix:
    """Eqs. 10, 11 (and 1b): the state derivative with the forces left as symbols.

    The form emitted for evaluation: :func:`plant_rhs_as_derived` rearranged, equal
    to it identically (the tests prove it), chosen so that a plant costs fewer
    operations per right-hand-side call:

    * the forces stay symbols until the end, so each tyre force is one shared
      sub-expression (expanding ``M^-1 F`` with the Magic Formula inside gave
      two structurally different copies of each longitudinal force, one in the
      chassis and one in the wheel-spin equation, which CSE cannot merge);
    * the velocities are written in the mean speed ``V = (v1 + v2)/2`` and the
      yaw rate ``W = (v1 - v2)/(2b)`` (Eqs. 3-5), the traction in ``F1 + F2`` and
      ``F1 - F2``, and each result collected in those with factored
      coefficients (``d (v1 - v2)^2 / (4 b^2)`` becomes ``d W^2``, and so on).

    On ``model_full_rhs`` this takes 180 CasADi instructions down to 124.

    Args:
        with_spin: append Eq. 1b's wheel spin rates (full plant) or not (design plant).
    """
    to_modal = {S.v1: _V + S.b * _W, S.v2: _V - S.b * _W,
                S.F1: (_SIGMA + _DELTA) / 2, S.F2: (_SIGMA - _DELTA) / 2}
    back = {_V: (S.v1 + S.v2) / 2, _W: (S.v1 - S.v2) / (2 * S.b),
            _SIGMA: S.F1 + S.F2, _DELTA: S.F1 - S.F2}

    def modal(e: sp.Expr, by: list[sp.Symbol]) -> sp.Expr:
        return sp.collect(sp.expand(e.subs(to_modal)), by, sp.factor).xreplace(back)

    derived = plant_rhs_as_derived(with_spin)
    kin = [modal(e, [_V, S.eta_dot]) for e in derived[:3]]
    acc = [modal(e, [_SIGMA, _DELTA, S.F3]) for e in derived[3:6]]
    return sp.Matrix([*kin, *acc, *derived[6:]])


def _forces_as(forces: sp.Matrix) -> dict[sp.Symbol, sp.Expr]:
    """``{F1, F2, F3}`` -> the first three entries of a ``*_plant_forces()`` vector."""
    return {S.F1: forces[0], S.F2: forces[1], S.F3: forces[2]}


@cache
def design_plant_forces() -> sp.Matrix:
    """Eqs. 2, 8: ``[F1, F2, F3, sr1, sr2, sa]`` of the Sec. 3.1 design plant.

    Linear traction, ``|v|`` regularised by ``eps_v``, lateral force summed over
    both wheels (the form the Sec. 3.1 controller is derived with).
    """
    f = linear_traction_eq8(regularised=True)
    sl = slip_eq2(regularised=True)
    return sp.Matrix([f[0], f[1], f[2], sl[0], sl[1], sl[2]])


@cache
def design_plant_rhs() -> sp.Matrix:
    """Eqs. 8, 10, 11: state derivative of the Sec. 3.1 design plant.

    State ``[x0, y0, phi, eta_dot, v1, v2]``, inputs ``[th1_dot, th2_dot]`` (wheel
    spin rates, the inputs Sec. 3.1 designs), parameters ``P_DESIGN``.
    """
    return plant_rhs_in_forces(with_spin=False).xreplace(_forces_as(design_plant_forces()))


def tyre_lateral(sa: sp.Expr) -> sp.Expr:
    """Eq. 6 (lateral): ``F3 = -Y(sa)``, the Magic Formula with the ``y`` coefficients.

    The sign makes ``F3`` oppose the lateral slip (as ``beta < 0`` does in Eq. 8);
    ``K1y`` is the axle's peak lateral force (both wheels).
    """
    return -magic_formula_eq6(sa, S.K1y, S.K2y, S.K3y, S.K4y)


def tyre_longitudinal(sr: sp.Expr) -> sp.Expr:
    """Eq. 6 (longitudinal): ``F_i = X(sr_i)``, the Magic Formula with the ``x`` coefficients."""
    return magic_formula_eq6(sr, S.K1x, S.K2x, S.K3x, S.K4x)


@cache
def full_plant_forces() -> sp.Matrix:
    """Eqs. 2, 6: ``[F1, F2, F3, sr1, sr2, sa]`` of the full plant (Magic Formula traction)."""
    sl = slip_eq2(regularised=True)
    return sp.Matrix([tyre_longitudinal(sl[0]), tyre_longitudinal(sl[1]),
                      tyre_lateral(sl[2]), sl[0], sl[1], sl[2]])


@cache
def full_plant_rhs() -> sp.Matrix:
    """Eqs. 1b, 2, 6, 10, 11: state derivative of the full plant.

    State ``[x0, y0, phi, eta_dot, v1, v2, th1_dot, th2_dot]``, inputs
    ``[tau1, tau2]``, parameters ``P_FULL``.
    """
    return plant_rhs_in_forces(with_spin=True).xreplace(_forces_as(full_plant_forces()))


# --- emission ------------------------------------------------------------------------

_FORCE_LABELS = ["F1", "F2", "F3", "sr1", "sr2", "sa"]
_FORCE_UNITS = ["N", "N", "N", "1", "1", "1"]


def _xdot_units(states: tuple[sp.Symbol, ...]) -> list[str]:
    table = {"m": "m/s", "1": "1/s", "m/s": "m/s^2", "1/s": "1/s^2", "rad": "rad/s",
             "rad/s": "rad/s^2"}
    return [table[S.unit_of(s_)] for s_ in states]


def emit_specs() -> list[FunctionSpec]:
    """The model functions emitted into ``generated/``."""
    xd = port("x", list(S.X_DESIGN))
    xf = port("x", list(S.X_FULL))
    ud = port("u", [S.th1_dot, S.th2_dot])
    uf = port("u", [S.tau1, S.tau2])
    pd = port("p", list(S.P_DESIGN))
    pf = port("p", list(S.P_FULL))
    dots = [f"{s_.name}_dot" if not s_.name.endswith("_dot") else s_.name.replace("_dot", "_ddot")
            for s_ in S.X_FULL]
    return [
        FunctionSpec("model_design_rhs", (xd, ud, pd),
                     (port("xdot", design_plant_rhs(), dots[:6], _xdot_units(S.X_DESIGN)),),
                     ("8", "10", "11"), design_plant_rhs,
                     notes="linear traction, lateral force summed over wheels, |v| -> "
                           "sqrt(v^2+eps_v^2)"),
        FunctionSpec("model_design_forces", (xd, ud, pd),
                     (port("forces", design_plant_forces(), _FORCE_LABELS, _FORCE_UNITS),),
                     ("2", "8"), design_plant_forces),
        FunctionSpec("model_full_rhs", (xf, uf, pf),
                     (port("xdot", full_plant_rhs(), dots, _xdot_units(S.X_FULL)),),
                     ("1b", "2", "6", "10", "11"), full_plant_rhs,
                     notes="Magic Formula traction, |v| -> sqrt(v^2+eps_v^2)"),
        FunctionSpec("model_full_forces", (xf, pf),
                     (port("forces", full_plant_forces(), _FORCE_LABELS, _FORCE_UNITS),),
                     ("2", "6"), full_plant_forces),
        FunctionSpec("model_pure_rolling", (port("u", [S.th1_dot, S.th2_dot]),
                                            port("p", [S.b, S.r])),
                     (port("vw", pure_rolling_eq9() * sp.Matrix([S.th1_dot, S.th2_dot]),
                           ["v", "w"], ["m/s", "1/s"]),),
                     ("9",), pure_rolling_eq9),
    ]
