"""Sec. 3.1, Eqs. 25-51: the sigma-process regulation law, derived, and our corrected law.

Built on :mod:`derive.z_coordinates` (Eqs. 12-24). Each quantity is derived from
the z-dynamics; the paper's typeset forms are in :mod:`derive.paper` (``SEC31``)
and are only compared against these, except in :func:`law_paper`, which *uses* the
transcriptions so that the typeset law can be simulated (it is typed only once).

Three laws are emitted (``regulation_control_<law>``):

* ``paper``: Eqs. 40-41, 46-47 with the printed ``s1, s2`` and the printed ``C``
  of Eqs. 19-20 (Eq. 11).
* ``derived``: the same design with the derivation's ``s1 = d nu1/dt``,
  ``s2 = d nu2/dt`` along Eqs. 13-18 and the derived ``C``.
* ``corrected`` (ours, not the paper's): ``derived`` with ``x3 = z1/z3`` replaced by
  ``(z1 + (b B/D) z3)/z3`` in ``nu1``, i.e. the lateral offset of the *axle centre*
  ``P_o`` divided by the heading. See :func:`quasi_steady_offset` for why.

Notes:
    (regulation) Singular sets. The sigma-process (Eq. 25) and every law are
    undefined on ``z3 = 0`` (heading zero); no regularisation of ``1/z3`` is used:
    the runtime refuses ``z3 = 0`` with ``SingularStateError``. The slip
    denominators ``|v_i|`` (zero at rest, the paper's start) use the model's named
    ``eps_v`` (``sqrt(v^2 + eps_v^2)``) in the plant, in ``s2`` and in the inversion
    of the traction law, so the forces the law asks for are produced exactly.

    (regulation) ``A + b B^2/D = E = 1/m`` and ``b B/D = -d`` hold identically
    (Appendix values); the analysis below uses them where they make a result
    readable and says so.

    (regulation) Phases of the corrected law (ours; ``regulation_control_phased``,
    criteria in ``regulation_phase_criteria``). The sigma-process is run only where it
    is well posed, and stopped when it has nothing left to gain:

    1. *Pre-manoeuvre* until :func:`start_margin` > 0 and :func:`turn_margin` >= 0. The
       start margin compares the forward speed the law drives to, ``|E nu1|`` (Eq. 40;
       ``(v1 + v2)/2 = E (z5 + z6)``), with the speed below which A1's (3,3) entry is
       negative, ``v_H = 2 |beta|/(m k1)`` (:func:`hurwitz_speed_bound`: the paper's
       "upper bound for the forward speed" after Eq. 39, made explicit). The turn
       margin keeps Eq. 49's perturbation ``r2 = D w2/y1 = -(z3'/z3 + k1)`` as small as
       from rest. The manoeuvre is Eqs. 46-47 with ``nu = [0, (k1 (z3 - phi_t) - B z4)/D]``
       (:func:`nu_premanoeuvre`): ``w1, w2`` still decay at ``K, L`` exactly; it turns
       the robot in place towards ``phi_t = +-pi/2`` with no ``1/z3``, and hands over
       at ``|phi| ~ pi/4`` (~16 s + the ``w2`` lag from a small heading).
    2. *Sigma-process* (the corrected law, unchanged). The handover cannot make ``phi``
       cross 0 (Eq. 48 solved; :func:`phased_control`).
    3. *Park* once :func:`park_margin` >= 0: ``|P_o| + b |phi| <= 2 |x2*|``, where
       ``|x2*|`` (:func:`park_floor`, Eqs. 33-35 at ``G = 2/eps_v``) is the position the
       sigma-process settles at on the ``eps_v`` plant (3.1 um). :func:`park_control`
       brakes the momenta (Eqs. 46-47 with ``nu = 0`` at the lateral slip's own rate,
       :func:`park_rate`); rest is an exact equilibrium for every pose and the law does
       not read the pose, so the robot stays where it parked for ever.

    Cost: none in settle time where no pre-manoeuvre is needed (the trajectory is the
    sigma-process's until it parks at ~270 s, long after the 118.6 s settle); the
    pre-manoeuvre costs ~18 s and hands over at ``|phi| ~ pi/4``.
"""

from __future__ import annotations

from functools import cache

import sympy as sp

from derive import model
from derive import symbols as S
from derive import z_coordinates as zc
from derive.spec import FunctionSpec, port

LAWS = ("paper", "derived", "corrected")
SIGMA = (S.y1, S.x2, S.x3, S.x4)
XVEC = sp.Matrix([S.x2, S.x3, S.x4])


def _abde() -> tuple[sp.Expr, sp.Expr, sp.Expr, sp.Expr]:
    return zc.abde()


# --- Eqs. 25-29: sigma-process -------------------------------------------------------


def sigma_of_z_eq25() -> sp.Matrix:
    """Eq. 25: ``[y1, x2, x3, x4] = [z3, z2, z1/z3, z4/z3]`` (undefined on ``z3 = 0``)."""
    return sp.Matrix([S.z3, S.z2, S.z1 / S.z3, S.z4 / S.z3])


def z_of_sigma() -> dict[sp.Symbol, sp.Expr]:
    """Eq. 25 inverted on ``z3 != 0``: ``z1 = x3 y1, z2 = x2, z3 = y1, z4 = x4 y1``."""
    return {S.z1: S.x3 * S.y1, S.z2: S.x2, S.z3: S.y1, S.z4: S.x4 * S.y1}


def _to_sigma(e: sp.Expr) -> sp.Expr:
    return sp.expand(e.subs(z_of_sigma(), simultaneous=True))


@cache
def sigma_dynamics_eq26_29(lateral: str = "abs") -> sp.Matrix:
    """Eqs. 26-29: ``[y1', x2', x3', x4']`` of the reduced system (21-24) in sigma-coordinates.

    Chain rule on Eq. 25: ``x3' = z1'/z3 - z1 z3'/z3^2``, ``x4' = z4'/z3 - z4 z3'/z3^2``;
    then ``z`` replaced by Eq. 25 inverted. Inputs ``nu1, nu2`` stay symbolic.
    """
    zd = zc.reduced_system_eq21_24(lateral)
    z1d, z2d, z3d, z4d = zd
    out = [z3d, z2d, z1d / S.z3 - S.z1 * z3d / S.z3**2, z4d / S.z3 - S.z4 * z3d / S.z3**2]
    return sp.Matrix([_to_sigma(e) for e in out])


# --- Eqs. 30-31, 40-41: the reduced law ------------------------------------------------


def law_sigma_eq30_31() -> sp.Matrix:
    """Eqs. 30-31: ``nu1 = (-l1 x2 - l2 x3)/E``, ``nu2 = (k1 y1 - B y1 x4)/D``."""
    _, B, D, E = _abde()
    return sp.Matrix([(-S.l1 * S.x2 - S.l2 * S.x3) / E, (S.k1 * S.y1 - B * S.y1 * S.x4) / D])


def nu_z(law: str = "derived") -> sp.Matrix:
    """Eqs. 40-41: ``[nu1(z), nu2(z)]``; ``corrected`` (ours): ``z1 -> z1 + (bB/D) z3`` in nu1.

    ``paper`` and ``derived`` share Eqs. 40-41 (Eq. 30-31 with Eq. 25 substituted).
    ``corrected``: ``nu1 = (-l1 z2 - l2 (z1 + (b B/D) z3)/z3)/E``; ``z1 + (bB/D) z3 =
    -x0 sin phi + y0 cos phi`` is the lateral coordinate of ``P_o`` itself.
    """
    _, B, D, E = _abde()
    lat = S.z1 + S.b * B / D * S.z3 if law == "corrected" else S.z1
    if law not in LAWS:
        raise ValueError(f"law must be one of {LAWS}, not {law!r}")
    return sp.Matrix([(-S.l1 * S.z2 - S.l2 * lat / S.z3) / E, (S.k1 * S.z3 - B * S.z4) / D])


def nu_z_eq40_41() -> sp.Matrix:
    """Eqs. 40-41: Eqs. 30-31 with Eq. 25 substituted (derived by substitution)."""
    inv = {S.y1: S.z3, S.x2: S.z2, S.x3: S.z1 / S.z3, S.x4: S.z4 / S.z3}
    return law_sigma_eq30_31().subs(inv, simultaneous=True)


def gamma_eq35() -> sp.Matrix:
    """Eq. 35: ``[gamma1, gamma2] = [v1, v2]`` along the reduced closed loop (sigma-coordinates).

    ``v = M^-1 [z4, z5, z6]`` with ``z5 +/- z6 = nu1, nu2`` of Eqs. 30-31.
    """
    vel = zc.state_of_z()[3:, :]
    sub = {**zc.nu_substitution()}
    nu = law_sigma_eq30_31()
    g = vel.subs(sub).subs({S.nu1: nu[0], S.nu2: nu[1]})
    return sp.Matrix([_to_sigma(g[1]), _to_sigma(g[2])])


@cache
def closed_loop_sigma_eq32_35(lateral: str = "abs") -> sp.Matrix:
    """Eqs. 32-35: the reduced closed loop, Eqs. 26-29 with Eqs. 30-31 (``expand``)."""
    nu = law_sigma_eq30_31()
    return sigma_dynamics_eq26_29(lateral).subs({S.nu1: nu[0], S.nu2: nu[1]}).applyfunc(sp.expand)


# --- Eqs. 36-39: A1, A2(t), h1(t) ------------------------------------------------------


def y1_of_t_eq32() -> sp.Expr:
    """Eq. 32 solved: ``y1(t) = y10 exp(-k1 t)``."""
    return S.y10 * sp.exp(-S.k1 * S.t)


@cache
def x_dynamics_eq36_39() -> tuple[sp.Matrix, sp.Matrix, sp.Matrix]:
    """Eqs. 36-39: ``x' = (A1 + A2(t)) x + h1(t)`` with ``x = [x2, x3, x4]`` (derived).

    Eqs. 33-35 with the lateral factor kept as the symbol ``G_gamma`` (it depends on
    the state: ``G_gamma = 1/|v1| + 1/|v2|``, not a constant). ``A1`` is the Jacobian at
    ``y1 = 0``, ``A2`` the rest of the Jacobian with ``y1 = y10 exp(-k1 t)``, ``h1``
    the value at ``x = 0``.

    Returns:
        ``(A1, A2, h1)``.
    """
    xd = closed_loop_sigma_eq32_35("G")[1:, :]
    J = xd.jacobian(XVEC).applyfunc(sp.expand)
    A1 = J.subs(S.y1, 0)
    yt = y1_of_t_eq32()
    A2 = (J - A1).subs(S.y1, yt).applyfunc(sp.expand)
    h1 = xd.subs({S.x2: 0, S.x3: 0, S.x4: 0}).subs(S.y1, yt).applyfunc(sp.expand)
    assert (J * XVEC + xd.subs({S.x2: 0, S.x3: 0, S.x4: 0}) - xd).applyfunc(sp.expand) == \
        sp.zeros(3, 1), "x-dynamics not affine in x"
    return A1, A2, h1


def a1_hurwitz() -> dict[str, sp.Expr]:
    """Eq. 38 and the Hurwitz claim after Eq. 39: Routh-Hurwitz for ``A1``.

    ``det(s I - A1) = s^3 + a2 s^2 + a1 s + a0``; ``A1`` is Hurwitz iff ``a2 > 0``,
    ``a0 > 0`` and ``a2 a1 - a0 > 0``. With ``c = k1 + beta (A + bB^2/D) G_gamma``
    (the (3,3) entry) and ``A + bB^2/D = 1/m`` one finds ``a0 = k1 c (l1 - l2)``,
    ``a2 = l1 - k1 - c``, ``a1 = k1 (2 l2 - l1) + c (k1 - l1)``.

    Returns:
        ``{"charpoly", "a2", "a1", "a0", "routh", "c"}`` (``routh = a2 a1 - a0``).
    """
    A1, _, _ = x_dynamics_eq36_39()
    s_ = sp.Symbol("s")
    cp = sp.Poly(sp.expand((s_ * sp.eye(3) - A1).det()), s_)
    coeffs = cp.all_coeffs()
    assert coeffs[0] == 1
    a2, a1, a0 = (sp.expand(c) for c in coeffs[1:])
    return {"charpoly": cp.as_expr(), "a2": a2, "a1": a1, "a0": a0,
            "routh": sp.expand(a2 * a1 - a0), "c": A1[2, 2]}


def hurwitz_conditions_derived() -> sp.Matrix:
    """Eq. 38: the Routh-Hurwitz quantities ``[a2, a0, a2 a1 - a0]`` of ``A1`` (all must be > 0)."""
    h = a1_hurwitz()
    return sp.Matrix([h["a2"], h["a0"], h["routh"]])


# --- Eqs. 42-45: reduced closed loop in z ---------------------------------------------------


@cache
def closed_loop_z_eq42_45(lateral: str = "abs") -> sp.Matrix:
    """Eqs. 42-45: Eqs. 21-24 with Eqs. 40-41 (``expand``)."""
    nu = nu_z("derived")
    return zc.reduced_system_eq21_24(lateral).subs({S.nu1: nu[0], S.nu2: nu[1]}).applyfunc(
        sp.expand)


# --- s1, s2, Eqs. 46-47 --------------------------------------------------------------------


@cache
def s_derived(law: str = "derived", lateral: str = "abs") -> sp.Matrix:
    """s1, s2 (after Eq. 47): ``d nu1/dt``, ``d nu2/dt`` along Eqs. 13-18, in ``z``.

    ``nu`` depends on ``z1..z4`` only, so ``s = (d nu/d z_{1..4}) z'_{1..4}`` with
    ``z'`` from Eqs. 13-16; these make ``w' = -K w1, -L w2`` exact (Eqs. 50-51).
    """
    nu = nu_z(law)
    zd = zc.zdot_eq13_16(lateral)
    zs = sp.Matrix([S.z1, S.z2, S.z3, S.z4])
    return (nu.jacobian(zs) * zd).applyfunc(sp.expand)


def w_z(law: str = "derived") -> sp.Matrix:
    """Eqs. 48-51: ``w1 = z5 + z6 - nu1(z)``, ``w2 = z5 - z6 - nu2(z)``."""
    nu = nu_z(law)
    return sp.Matrix([S.z5 + S.z6 - nu[0], S.z5 - S.z6 - nu[1]])


def u_eq46_47(nu: sp.Matrix, s12: sp.Matrix) -> sp.Matrix:
    """Eqs. 46-47 solved for ``[u1, u2]``.

    ``u1 + u2 = -K (z5 + z6 - nu1) + s1``, ``u1 - u2 = -L (z5 - z6 - nu2) + s2``.
    """
    p_ = -S.K * (S.z5 + S.z6 - nu[0]) + s12[0]
    q_ = -S.L * (S.z5 - S.z6 - nu[1]) + s12[1]
    return sp.Matrix([(p_ + q_) / 2, (p_ - q_) / 2])


def s_paper_runtime() -> sp.Matrix:
    """s1, s2 as printed (:mod:`derive.paper`), Appendix values, ``|.|`` regularised (``eps_v``)."""
    from derive import paper

    e = sp.Matrix([paper.s1_printed(), paper.s2_printed()]).subs(paper.abde_printed())
    return e.replace(sp.Abs, lambda a: sp.sqrt(a**2 + S.eps_v**2))


def coriolis_paper() -> sp.Matrix:
    """Eqs. 19-20 as printed: ``F_i = u_i - [(m/2) phi' (eta' - v2), (m/2) phi' (eta' + v1)]``.

    Returned as the printed ``[(C v)_2, (C v)_3]`` on ``phi' = (v1 - v2)/(2b)``.
    """
    from derive import paper

    cv = paper.coriolis_printed_eq19_20()
    return cv.subs(S.phi_dot, model.world_velocity_of_com()[2])


@cache
def law_z(law: str) -> tuple[sp.Matrix, sp.Matrix, sp.Matrix]:
    """Eqs. 46-47: the complete law in ``z`` for run time: ``(nu, s, u)``, ``eps_v`` in ``|v|``."""
    nu = nu_z(law)
    s12 = s_paper_runtime() if law == "paper" else s_derived(law, "eps")
    return nu, s12, u_eq46_47(nu, s12)


@cache
def control_state(law: str) -> tuple[sp.Matrix, sp.Matrix]:
    """Eqs. 46-47 mapped to the robot's inputs: ``(th_dot, diag)`` in the design state.

    ``F_i = u_i + (C v)_{i+1}`` (derived ``C``; the printed one for ``paper``), then
    ``th_i' = (v_i + F_i sqrt(v_i^2 + eps_v^2)/alpha)/r`` (Eq. 8 inverted with the
    plant's ``eps_v``, :func:`derive.model.wheel_speed_for_force`).

    Returns:
        ``th_dot = [th1', th2']`` and ``diag`` (see :data:`DIAG_LABELS`).
    """
    nu, s12, u = law_z(law)
    w = w_z(law)
    cv = coriolis_paper() if law == "paper" else zc.coriolis_terms()
    back = dict(zip(S.Z, zc.z_of_state_eq12(), strict=True))
    nu_x, s_x, u_x, w_x = (e.subs(back, simultaneous=True) for e in (nu, s12, u, w))
    F = sp.Matrix([u_x[0] + cv[0], u_x[1] + cv[1]])
    th = sp.Matrix([model.wheel_speed_for_force(S.F1, S.v1).subs(S.F1, F[0]),
                    model.wheel_speed_for_force(S.F2, S.v2).subs(S.F2, F[1])])
    gsum = 1 / model.speed_abs(S.v1) + 1 / model.speed_abs(S.v2)
    zz = zc.z_of_state_eq12()
    diag = sp.Matrix([*zz, *nu_x, *w_x, *s_x, *u_x, *F, gsum, zz[0] / zz[2], zz[3] / zz[2],
                      zz[2] * w_x[0]])
    return th, diag


DIAG_LABELS = ["z1", "z2", "z3", "z4", "z5", "z6", "nu1", "nu2", "w1", "w2", "s1", "s2",
               "u1", "u2", "F1_cmd", "F2_cmd", "G_gamma", "x3", "x4", "y1w1"]
DIAG_UNITS = ["m", "m", "1", "kg*m/s", "kg*m/s", "kg*m/s", "kg*m/s", "kg*m/s", "kg*m/s",
              "kg*m/s", "N", "N", "N", "N", "N", "N", "s/m", "m", "kg*m/s", "kg*m/s"]


# --- Eqs. 48-51: error system ---------------------------------------------------------------


@cache
def w_dot(law: str = "derived", lateral: str = "abs") -> sp.Matrix:
    """Eqs. 50-51: ``[w1', w2']`` along Eqs. 13-18 under ``law``, in ``z`` (``u`` realised).

    For ``paper`` the realised ``u`` is what the robot gets: the printed ``C`` is used
    to turn ``u`` into forces, the true ``C`` acts, so ``u_real = u_cmd + (Cv)_paper -
    (Cv)_derived``.
    """
    nu = nu_z(law)
    if law == "paper":
        from derive import paper

        s12 = sp.Matrix([paper.s1_printed(), paper.s2_printed()]).subs(paper.abde_printed())
        dc = zc.to_z(coriolis_paper() - zc.coriolis_terms())
    else:
        s12 = s_derived(law, lateral)
        dc = sp.zeros(2, 1)
    u = u_eq46_47(nu, s12) + dc
    zd = zc.zdot_eq13_16(lateral)
    zs = sp.Matrix([S.z1, S.z2, S.z3, S.z4, S.z5, S.z6])
    zfull = sp.Matrix([*zd, *u])
    return (w_z(law).jacobian(zs) * zfull).applyfunc(lambda e: sp.expand(sp.trigsimp(
        sp.expand(e))))


def w_of_sigma() -> dict[sp.Symbol, sp.Expr]:
    """Eqs. 48-51: ``nu1 = w1 + nu1(x)``, ``nu2 = w2 + nu2(x)`` in the sigma-dynamics."""
    nu = law_sigma_eq30_31()
    return {S.nu1: S.w1 + nu[0], S.nu2: S.w2 + nu[1]}


@cache
def error_system_eq48_49(lateral: str = "G") -> sp.Matrix:
    """Eqs. 48-49: ``[y1', x2', x3', x4']`` with ``z5 +/- z6 = w_i + nu_i`` (``expand``)."""
    return sigma_dynamics_eq26_29(lateral).subs(w_of_sigma()).applyfunc(sp.expand)


def y1_of_t_eq48() -> sp.Expr:
    """Eq. 48 solved with ``w2 = w20 exp(-L t)``: ``y1 = (y10 - c) e^{-k1 t} + c e^{-L t}``.

    ``c = D w20/(L - k1)``; ``L != k1``.
    """
    _, _, D, _ = _abde()
    c = D * S.w20 / (S.L - S.k1)
    return (S.y10 - c) * sp.exp(-S.k1 * S.t) + c * sp.exp(-S.L * S.t)


def r12_state() -> tuple[sp.Expr, sp.Expr]:
    """Eq. 49: ``r1 = -y1 (k1 y1 + D w2)``, ``r2 = D w2 / y1`` in the state (derived)."""
    _, _, D, _ = _abde()
    return -S.y1 * (S.k1 * S.y1 + D * S.w2), D * S.w2 / S.y1


@cache
def error_matrices_eq49() -> tuple[sp.Matrix, sp.Matrix, sp.Matrix]:
    """Eq. 49: ``x' = (A1 + A2~) x + h2`` derived: ``(A1 (with G_gamma), A2~, h2)`` in the state.

    ``A1`` is Eq. 38's (the Jacobian at ``y1 = w1 = w2 = 0``); ``G_gamma`` now stands for
    ``1/|gamma1'| + 1/|gamma2'|``.
    """
    xd = error_system_eq48_49("G")[1:, :]
    J = xd.jacobian(XVEC).applyfunc(sp.expand)
    at0 = {S.x2: 0, S.x3: 0, S.x4: 0}
    assert (J * XVEC + xd.subs(at0) - xd).applyfunc(sp.expand) == sp.zeros(3, 1)
    A1 = J.subs({S.y1: 0, S.w1: 0, S.w2: 0})
    return A1, (J - A1).applyfunc(sp.expand), xd.subs(at0).applyfunc(sp.expand)


def in_time(e: sp.Expr | sp.MatrixBase) -> sp.Expr | sp.MatrixBase:
    """Eqs. 48-51 along the solution: ``w1 = w10 e^{-K t}``, ``w2 = w20 e^{-L t}``, y1 of Eq. 48."""
    return e.subs({S.w1: S.w10 * sp.exp(-S.K * S.t), S.w2: S.w20 * sp.exp(-S.L * S.t),
                   S.y1: y1_of_t_eq48()}, simultaneous=True)


def gamma_prime_eq49() -> sp.Matrix:
    """Eq. 49: ``[gamma1', gamma2'] = [v1, v2]`` along the error system, in the state."""
    vel = zc.state_of_z()[3:, :]
    g = vel.subs(zc.nu_substitution()).subs(w_of_sigma())
    return sp.Matrix([_to_sigma(g[1]), _to_sigma(g[2])])


def y10_w10_derived() -> sp.Expr:
    """Condition after Eq. 51: ``y10 w10 = z30 (z50 + z60 - nu1(z0))`` in ``z`` (at ``t = 0``)."""
    return sp.expand(S.z3 * w_z("derived")[0])


# --- our analysis: why the paper's law stops short ------------------------------------------


def quasi_steady_offset(law: str = "derived") -> dict[str, sp.Expr]:
    """Eqs. 33-35 (ours): equilibrium of the x-dynamics at ``y1 = 0``, and as ``G_gamma -> oo``.

    The paper says ``|gamma1|^-1 + |gamma2|^-1`` vanishes as ``z3 -> 0``; it is
    ``1/|v1| + 1/|v2|`` and *grows* as the robot stops. With ``y1 = 0`` the
    x-dynamics are ``x' = A1 x + h1`` with ``h1 = [0, 0, -k1 beta (bB/D) G]``, whose
    equilibrium is not ``x = 0``. As ``G -> oo`` (``|beta| E G >> k1`` already for
    ``|v| << 2 |beta|/(m k1)``, i.e. throughout Sec. 4.1) it tends to
    ``x2* = -(bB/D) l2/(l2 - l1) = d l2/(l2 - l1)``: a steady position error ``z2 = x2``
    along the heading (0.10 m with the Sec. 4.1 values). Replacing ``z1`` by ``z1 +
    (bB/D) z3`` in ``nu1`` (the ``corrected`` law) moves the equilibrium to
    ``x2* = -(bB/D) k1 l2 / ((l2 - l1)(k1 + beta E G))``, which tends to 0.

    Returns:
        ``{"x2", "x3", "x4", "x2_limit", "x4_limit"}``.
    """
    _, B, D, E = _abde()
    nu = law_sigma_eq30_31()
    if law == "corrected":
        nu = sp.Matrix([nu[0] - S.l2 * S.b * B / D / E, nu[1]])
    xd = sigma_dynamics_eq26_29("G").subs({S.nu1: nu[0], S.nu2: nu[1]})[1:, :]
    xd = xd.applyfunc(sp.expand).subs(S.y1, 0)
    sol = sp.solve(list(xd), [S.x2, S.x3, S.x4], dict=True)
    assert len(sol) == 1
    out = {k.name: sp.factor(v) for k, v in sol[0].items()}
    out["x2_limit"] = sp.factor(sp.limit(out["x2"], S.G_gamma, sp.oo))
    out["x4_limit"] = sp.factor(sp.limit(out["x4"], S.G_gamma, sp.oo))
    return out


# --- phases of the corrected law (ours): pre-manoeuvre, sigma-process, park ------------------
#
# The sigma-process (Eq. 25) divides by z3 = phi. Two consequences, both measured
# (issue 11): (1) from a small heading the forward-speed demand E nu1 = -(l1 z2 +
# l2 x3) is huge (x3 = lateral offset / phi) and the run leaves every bound within
# milliseconds; (2) along a converging run phi = phi0 e^{-k1 t} reaches ~1e-19 by
# 1000 s and the law, evaluated in double precision, is driven by rounding (w1 sits
# on a 2^-56 floor from 300 s on) until the robot leaves the goal. The corrected law
# is therefore run in three phases, all decided in-graph from the state and two
# latch clocks (see :func:`phased_control`):
#
#   pre-manoeuvre (turn in place, regular everywhere) -> sigma-process -> park (hold).

t_sigma = S._sym("t_sigma", "s", r"t_\sigma",
                 "phase clock: time since the sigma-process phase began (0: not yet)")
t_park = S._sym("t_park", "s", r"t_{park}", "phase clock: time since the park phase began "
                "(0: not yet)")
PHASE_CLOCKS: tuple[sp.Symbol, ...] = (t_sigma, t_park)
_v = sp.Symbol("v_fwd", positive=True)


def hurwitz_speed_bound() -> sp.Expr:
    """Eq. 38 (ours): the forward speed ``v_H`` below which the (3,3) entry ``c`` of A1 is < 0.

    ``c = k1 + beta (A + bB^2/D) G_gamma`` with ``G_gamma = 1/|v1| + 1/|v2| >= 2/v`` (AM-HM,
    ``v = (|v1| + |v2|)/2``); ``c = 0`` at ``G_gamma = 2/v`` gives ``v_H = 2 |beta| E / k1``
    (``= 2 |beta|/(m k1)``, 32 m/s with the Sec. 4.1 values). This is the paper's own
    "upper bound for the WMR's forward speed" (after Eq. 39) made explicit: below it the
    Routh-Hurwitz conditions of A1 hold for the Sec. 4.1 gains (``k1 < l1 < l2``).
    """
    c = a1_hurwitz()["c"]
    sol = sp.solve(sp.Eq(c.subs(S.G_gamma, 2 / _v), 0), _v)
    assert len(sol) == 1, sol
    return sp.simplify(sol[0])


def start_demand_times_z3() -> sp.Expr:
    """Eqs. 40, 30 (ours): ``z3 E nu1(z)`` of the corrected law, regular on ``z3 = 0``.

    ``E nu1`` is the forward speed ``(v1 + v2)/2 = E (z5 + z6)`` the sigma-process drives
    the robot to (Eq. 50: ``w1 -> 0``). Multiplied by ``z3`` it is a polynomial in ``z``:
    ``-(l1 z2 z3 + l2 (z1 + (bB/D) z3))``.
    """
    _, _, _, E = _abde()
    return sp.expand(sp.cancel(E * nu_z("corrected")[0] * S.z3))


def start_margin() -> sp.Expr:
    """Eqs. 38, 40 (ours): ``v_H |z3| - |z3 E nu1(z)|``; the sigma-process may start iff > 0.

    ``> 0`` iff ``z3 != 0`` and the forward-speed demand ``|E nu1(z)|`` of the corrected law
    is below the Hurwitz speed bound :func:`hurwitz_speed_bound`. Regular everywhere (no
    division by ``z3``); exactly 0 on ``z3 = 0``, so a zero heading never starts it.
    Measured (200 s, 112 random starts): every start with demand <= 94 m/s reached the
    goal, every one with demand >= 124 m/s diverged; the bound (32 m/s) keeps a factor ~3.
    """
    return hurwitz_speed_bound() * sp.Abs(S.z3) - sp.Abs(start_demand_times_z3())


def park_floor() -> sp.Expr:
    """Eqs. 33-35 (ours): ``|x2*|`` of the corrected law at rest, ``G_gamma = 2/eps_v``.

    :func:`quasi_steady_offset` ("corrected") at the largest lateral factor the plant has
    (``1/|v|_eps`` is at most ``1/eps_v`` per wheel): the position error along the heading
    at which the sigma-process settles as ``phi -> 0`` (3.1 um with the Sec. 4.1 values).
    Beyond it the sigma-process only shrinks ``phi`` (and ``1/z3`` grows).
    """
    x2 = quasi_steady_offset("corrected")["x2"].subs(S.G_gamma, 2 / S.eps_v)
    return sp.Abs(sp.factor(x2))


def park_margin() -> sp.Expr:
    """Eqs. 33-35 (ours): ``2 |x2*| - (|P_o| + b |phi|)``; park (hold) once it is >= 0.

    ``|P_o| + b |phi|`` bounds the distance of both wheel contact points from where they
    are with the robot parked at the goal. Under the sigma-process it tends to ``|x2*|``
    (:func:`park_floor`), so the threshold ``2 |x2*|`` ("within the floor plus one floor")
    is reached in finite time from every converging start; it is 6.2 um / 2.6e-5 rad with
    the Sec. 4.1 values, far inside the 1 cm / 0.01 rad bar.
    """
    rho = sp.sqrt(S.x0**2 + S.y0**2)
    return 2 * park_floor() - (rho + S.b * sp.Abs(S.phi))


def turn_margin() -> sp.Expr:
    """Eqs. 15, 48-49 (ours): ``k1 |z3| - |z3'|``; the sigma-process may start only where >= 0.

    Eq. 49's ``r2 = D w2/y1`` enters ``A2~`` (the perturbation of A1) and, with Eq. 15,
    ``r2 = -(z3'/z3 + k1)``. From rest (the paper's starts) ``r2 = -k1``. While the robot
    turns, ``|z3'/z3|`` can be far larger (the pre-manoeuvre's turn: ``k1 pi/2 / z3``), and
    Eq. 28's ``D x2 v2/y1`` then drives ``x3`` at that rate: measured, a handover at
    ``phi = -1e-3`` while turning threw the robot 30 m. ``|z3'| <= k1 |z3|`` keeps
    ``|r2 + k1| <= k1``: the sigma-process starts no harder than from rest.
    """
    z3dot = zc.zdot_eq13_16("eps")[2]
    return S.k1 * sp.Abs(S.z3) - sp.Abs(z3dot)


def turn_target() -> sp.Expr:
    """Pre-manoeuvre target heading (ours): ``pi/2`` for ``phi >= 0``, ``-pi/2`` otherwise.

    The turn ``z3' -> -k1 (z3 - phi_t)`` (:func:`nu_premanoeuvre`) meets :func:`turn_margin`
    once ``|phi_t - z3| <= |z3|``, i.e. at ``|phi| >= pi/4`` (about ``ln 2/k1`` = 16 s from a
    small heading), and comes to rest at ``phi_t``, where the turn margin holds in the
    limit. There ``|z3 E nu1| <= (l1 pi/2 + l2) |P_o|``, so the start margin is positive
    for ``|P_o| < v_H/(l1 + 2 l2/pi)`` (14 m with the Sec. 4.1 values; the runtime refuses
    starts whose start margin at ``phi_t`` is not positive). From ``|phi| > pi/2`` the turn
    runs back towards ``+-pi/2``.
    """
    return sp.Piecewise((sp.pi / 2, S.phi >= 0), (-sp.pi / 2, True))


_PHI_T = sp.Symbol("phi_t", real=True)


def nu_premanoeuvre() -> sp.Matrix:
    """Eqs. 30-31 reshaped (ours): turn in place: ``nu1 = 0``, ``nu2 = (k1 (z3 - phi_t) - B z4)/D``.

    With ``w -> 0`` (Eqs. 46-47 with these nu) the forward momentum ``z5 + z6`` is held
    at 0 and Eq. 15 becomes ``z3' = -k1 (z3 - phi_t) - D w2``: the heading turns towards
    ``phi_t`` at rate ``k1``, the robot's point ``P_o`` does not drive. No ``1/z3``.
    ``phi_t`` is piecewise constant (:func:`turn_target`); it is a symbol here.
    """
    _, B, D, _ = _abde()
    return sp.Matrix([sp.S.Zero, (S.k1 * (S.z3 - _PHI_T) - B * S.z4) / D])


@cache
def s_premanoeuvre(lateral: str = "eps") -> sp.Matrix:
    """s1, s2 of the pre-manoeuvre: ``d nu/dt`` along Eqs. 13-18 (as :func:`s_derived`)."""
    nu = nu_premanoeuvre()
    zs = sp.Matrix([S.z1, S.z2, S.z3, S.z4])
    return (nu.jacobian(zs) * zc.zdot_eq13_16(lateral)).applyfunc(sp.expand)


def w_premanoeuvre() -> sp.Matrix:
    """Eqs. 48-51 for the pre-manoeuvre: ``[z5 + z6, z5 - z6 - nu2_pre(z)]``."""
    nu = nu_premanoeuvre()
    return sp.Matrix([S.z5 + S.z6 - nu[0], S.z5 - S.z6 - nu[1]])


@cache
def w_dot_premanoeuvre(lateral: str = "abs") -> sp.Matrix:
    """Eqs. 50-51 for the pre-manoeuvre: ``[w1', w2']`` along Eqs. 13-18 (``= -K w1, -L w2``)."""
    u = u_eq46_47(nu_premanoeuvre(), s_premanoeuvre(lateral))
    zs = sp.Matrix([S.z1, S.z2, S.z3, S.z4, S.z5, S.z6])
    zfull = sp.Matrix([*zc.zdot_eq13_16(lateral), *u])
    return (w_premanoeuvre().jacobian(zs) * zfull).applyfunc(
        lambda e: sp.expand(sp.trigsimp(sp.expand(e))))


#: Park-phase speed floor [m/s] (numerics, ours): ``2^-256``; see :func:`park_control`.
PARK_SPEED_FLOOR = sp.Integer(2) ** -256


def _wheel_speeds(u: sp.Matrix, floor: sp.Expr | None = None) -> sp.Matrix:
    """Eqs. 19-20, 8: ``u`` (derived ``C``) -> forces -> wheel speeds, in the design state.

    With ``floor``, wheel ``i`` is asked for no force (``th_i' = v_i/r``) while
    ``|v_i| <= floor``.
    """
    cv = zc.coriolis_terms()
    back = dict(zip(S.Z, zc.z_of_state_eq12(), strict=True))
    u_x = u.subs(back, simultaneous=True)
    F = sp.Matrix([u_x[0] + cv[0], u_x[1] + cv[1]])
    if floor is not None:
        F = sp.Matrix([sp.Piecewise((F[0], sp.Abs(S.v1) > floor), (0, True)),
                       sp.Piecewise((F[1], sp.Abs(S.v2) > floor), (0, True))])
    return sp.Matrix([model.wheel_speed_for_force(S.F1, S.v1).subs(S.F1, F[0]),
                      model.wheel_speed_for_force(S.F2, S.v2).subs(S.F2, F[1])])


@cache
def premanoeuvre_control() -> sp.Matrix:
    """Eqs. 46-47, 19-20, 8 with :func:`nu_premanoeuvre`: the turn-in-place wheel speeds."""
    u = u_eq46_47(nu_premanoeuvre(), s_premanoeuvre("eps"))
    return _wheel_speeds(u).subs(_PHI_T, turn_target())


@cache
def park_control() -> sp.Matrix:
    """Eqs. 46-47 with ``nu = s = 0`` (ours): the park law, regular everywhere.

    ``u1 + u2 = -lam (z5 + z6)``, ``u1 - u2 = -lam (z5 - z6)`` with ``lam`` =
    :func:`park_rate`: the wheel momenta decay at ``lam`` (Eqs. 50-51 with ``nu = 0``), the
    lateral momentum ``z4`` is braked by the lateral traction (Eq. 16, the same rate at
    rest). It does not read the pose,
    so nothing in it can grow as ``phi -> 0``; at rest (``eta' = v1 = v2 = 0``) it
    commands ``th' = 0`` and the plant's right-hand side is exactly 0, for any pose. The
    robot coasts ``|P_o'|/lam`` at most (``|P_o'| ~ k1 |P_o|`` at the switch). It asks
    for forces (like Eqs. 46-47 do), so the stiff longitudinal slip rate ``alpha/eps_v`` is
    cancelled; holding the wheels at ``th' = 0`` would not cancel it (see
    ``slipwmr.regulation.stiff_rate``).

    Numerics: below :data:`PARK_SPEED_FLOOR` (``2^-256`` m/s) a wheel is asked for no
    force and coasts. Without it the speeds decay into subnormal doubles, where the
    commanded force ``F eps_v/alpha`` underflows to 0 and the speeds stick at +-4.9e-324
    m/s; subnormal arithmetic then made the 2,000 s run 30x slower (measured). At the
    floor every product of up to four speeds in the plant and the law is still a normal
    double; the robot's drift is below 1e-77 m/s (1e-60 m in a billion years).
    """
    lam = park_rate()
    u = u_eq46_47(sp.zeros(2, 1), sp.zeros(2, 1)).subs({S.K: lam, S.L: lam})
    return _wheel_speeds(u, PARK_SPEED_FLOOR)


def park_rate() -> sp.Expr:
    """Eq. 16 (ours): the lateral slip's braking rate at rest, ``-d z4'/d z4 = 2 |beta| A/eps_v``.

    ``z4' = beta (A z4 - ...) G_gamma`` (Eq. 16) with ``G_gamma = 2/eps_v`` at rest (the
    plant's ``|v|_eps``). The park law brakes the wheel momenta at this same rate: the
    integrator is already sized for it (:func:`slipwmr.regulation.auto_substeps`), and
    the momenta cross the floating-point range to exactly 0 within milliseconds (at
    ``K = 0.5`` they would spend ~70 s in subnormal numbers, 100x slower arithmetic).
    """
    zd4 = zc.zdot_eq13_16("G")[3]
    rate = -sp.diff(zd4, S.z4).subs({S.z5: 0, S.z6: 0, S.z4: 0}).subs(S.G_gamma, 2 / S.eps_v)
    return sp.factor(sp.simplify(rate))


def _in_state(e: sp.Expr) -> sp.Expr:
    return e.subs(dict(zip(S.Z, zc.z_of_state_eq12(), strict=True)), simultaneous=True)


PHASE_DIAG_LABELS = ["start_margin", "turn_margin", "park_margin", "phase"]
PHASE_DIAG_UNITS = ["m/s", "1/s", "m", "1"]


@cache
def phased_control() -> tuple[sp.Matrix, sp.Matrix, sp.Matrix]:
    """The corrected law in phases (ours): ``(th_dot, xc_dot, diag)`` in ``(x, [t_sigma, t_park])``.

    * sigma-process (``regulation_control_corrected``) once :func:`start_margin` > 0 and
      :func:`turn_margin` >= 0 (or ``t_sigma > 0``: latched);
    * pre-manoeuvre (:func:`premanoeuvre_control`) before that;
    * park (:func:`park_control`, the momenta braked to 0) once :func:`park_margin` >= 0
      (or ``t_park > 0``).

    Latches: ``t_sigma' = 1`` while the sigma-process (or park) is on, else 0; ``t_park'``
    likewise; the clocks never decrease, so a phase once entered is never left (no
    chattering on a criterion's boundary). Why park keeps the robot parked for ever:
    the park law brakes the momenta ``z5 +/- z6`` at rates ``K, L`` and the lateral
    traction brakes ``z4``; the set ``{eta' = v1 = v2 = 0}`` is an exact equilibrium for
    any pose, the law does not read the pose, and the robot coasts at most ``|P_o'|/lam``
    (~1e-10 m with ``|P_o'| ~ k1 |P_o|`` at the switch, :func:`park_rate`).

    Why the handover to the sigma-process never makes ``phi`` cross 0: it happens with
    ``|z3'| <= k1 |z3|`` (:func:`turn_margin`), so Eq. 48's ``q = -D w20 = z3' + k1 z3``
    has the sign of ``z3`` (or is 0), and Eq. 48 solved, ``y1 = y10 e^{-k1 t} + c (e^{-L t}
    - e^{-k1 t})`` with ``c = -q/(L - k1)``, adds a term of the sign of ``y10`` for every
    ``L != k1``: ``|y1| >= |y10| e^{-k1 t} > 0``.

    ``diag`` is the corrected law's (Eqs. 40-51 quantities; reported as 0 where ``z3 = 0``,
    where they are undefined) followed by ``start_margin``, ``turn_margin``,
    ``park_margin``, ``phase`` (0 pre-manoeuvre, 1 sigma-process, 2 park).
    """
    th_sig, diag_sig = control_state("corrected")
    th_pre = premanoeuvre_control()
    th_park = park_control()
    m_start = _in_state(start_margin())
    m_turn = _in_state(turn_margin())
    m_park = park_margin()
    sig_on = sp.Or(sp.StrictGreaterThan(t_sigma, 0),
                   sp.And(sp.StrictGreaterThan(m_start, 0), sp.GreaterThan(m_turn, 0)))
    park_on = sp.Or(sp.StrictGreaterThan(t_park, 0), sp.GreaterThan(m_park, 0))
    th = sp.Matrix([sp.Piecewise((th_park[i], park_on), (th_sig[i], sig_on), (th_pre[i], True))
                    for i in range(2)])
    xc_dot = sp.Matrix([sp.Piecewise((sp.S.One, sp.Or(sig_on, park_on)), (sp.S.Zero, True)),
                        sp.Piecewise((sp.S.One, park_on), (sp.S.Zero, True))])
    phase = sp.Piecewise((2, park_on), (1, sig_on), (0, True))
    diag = sp.Matrix([sp.Piecewise((sp.S.Zero, sp.Eq(S.phi, 0)), (d, True)) for d in diag_sig]
                     + [m_start, m_turn, m_park, phase])
    return th, xc_dot, diag


def phase_criteria() -> sp.Matrix:
    """``[start_margin, turn_margin, park_margin, v_H, |x2*|]`` in the design state."""
    return sp.Matrix([_in_state(start_margin()), _in_state(turn_margin()), park_margin(),
                      hurwitz_speed_bound(), park_floor()])


# --- emission --------------------------------------------------------------------------------


def emit_specs() -> list[FunctionSpec]:
    """The Eq. 25-51 functions emitted into ``generated/``."""
    xd = port("x", list(S.X_DESIGN))
    pd = port("p", list(S.P_DESIGN))
    gains = port("gains", list(S.P_REG_GAINS))
    dom = (("phi", 0.2, 1.5),)
    notes = {
        "paper": "typeset s1, s2 and C of Eqs. 19-20 (derive.paper); |.| -> sqrt(.^2+eps_v^2); "
                 "singular on z3 = 0",
        "derived": "derived s1, s2, C; singular on z3 = 0",
        "corrected": "ours: derived law with z1 -> z1 + (bB/D) z3 in nu1; singular on z3 = 0",
    }
    specs = []
    for law in LAWS:
        th, diag = control_state(law)
        specs.append(FunctionSpec(
            f"regulation_control_{law}", (xd, pd, gains),
            (port("th_dot", th, ["th1_dot", "th2_dot"], ["1/s", "1/s"]),
             port("diag", diag, DIAG_LABELS, DIAG_UNITS)),
            ("40", "41", "46", "47", "19", "20", "8"), control_state, notes=notes[law],
            tags=("regulation", law), domain=dom))
    w_x = w_z("derived").subs(dict(zip(S.Z, zc.z_of_state_eq12(), strict=True)),
                              simultaneous=True)
    specs.append(FunctionSpec(
        "regulation_w", (xd, pd, gains), (port("w", w_x, ["w1", "w2"], ["kg*m/s", "kg*m/s"]),),
        ("48", "49", "50", "51"), w_z, notes="paper/derived w; singular on z3 = 0", domain=dom))
    sig = sigma_of_z_eq25().subs(dict(zip(S.Z, zc.z_of_state_eq12(), strict=True)),
                                 simultaneous=True)
    specs.append(FunctionSpec(
        "regulation_sigma", (xd, pd), (port("sigma", sig, ["y1", "x2", "x3", "x4"],
                                            ["1", "m", "m", "kg*m/s"]),),
        ("25",), sigma_of_z_eq25, notes="singular on z3 = 0", domain=dom))
    xcp = port("xc", list(PHASE_CLOCKS))
    th, xcd, diag = phased_control()
    specs.append(FunctionSpec(
        "regulation_control_phased", (xd, xcp, pd, gains),
        (port("th_dot", th, ["th1_dot", "th2_dot"], ["1/s", "1/s"]),
         port("xc_dot", xcd, ["t_sigma_dot", "t_park_dot"], ["1", "1"]),
         port("diag", diag, DIAG_LABELS + PHASE_DIAG_LABELS, DIAG_UNITS + PHASE_DIAG_UNITS)),
        ("38", "40", "41", "46", "47", "19", "20", "8"), phased_control,
        notes="ours: corrected law in phases (pre-manoeuvre turn in place / sigma-process / "
              "park: momenta braked by Eqs. 46-47 with nu = 0), switched in-graph on "
              "start_margin > 0 and turn_margin >= 0, then park_margin >= 0; latched by the "
              "clocks xc",
        tags=("regulation", "corrected", "phased"), domain=dom))
    specs.append(FunctionSpec(
        "regulation_phase_criteria", (xd, pd, gains),
        (port("criteria", phase_criteria(), ["start_margin", "turn_margin", "park_margin",
                                             "v_hurwitz", "park_floor"],
              ["m/s", "1/s", "m", "m/s", "m"]),),
        ("38", "40", "33", "34", "35"), phase_criteria,
        notes="ours: the phase-switch criteria of regulation_control_phased", domain=dom))
    specs.append(_baseline_spec())
    return specs


# --- baseline: a classical pure-rolling parking law (ours, not the paper's) ------------------


def baseline_control() -> tuple[sp.Matrix, sp.Matrix]:
    """Eq. 9 (ours): pure-rolling parking baseline, wheel speeds from ``[v, w]`` by Eq. 9 inverted.

    Polar-coordinate law of Aicardi et al. (1995) for the unicycle ``P_o``:
    ``e = |P_o|``, ``theta = atan2(-y0, -x0)``, ``a = theta - phi`` (wrapped),
    ``v = gamma e cos a``, ``w = k a + gamma (cos a sin a / a)(a + h theta)``; then
    ``[th1', th2'] = (Eq. 9)^-1 [v, w]``. It ignores slip entirely: run on the slip
    plant it shows what modelling slip buys. ``sin a / a`` is 1 at ``a = 0``. Inside
    the named stop radius ``kb_stop`` the robot is commanded to stand still: at
    ``e = 0`` the polar angles are undefined, and a slip-induced overshoot through
    the goal flips ``theta`` by pi and makes the law spin the robot.

    Returns:
        ``th_dot`` and ``diag = [e, a, theta, v, w]``.
    """
    x0, y0, ph = S.x0, S.y0, S.phi
    e = sp.sqrt(x0**2 + y0**2)
    th = sp.atan2(-y0, -x0)
    a = sp.atan2(sp.sin(th - ph), sp.cos(th - ph))
    sinc = sp.Piecewise((sp.S.One, sp.Eq(a, 0)), (sp.sin(a) / a, True))
    v = S.kb_gamma * e * sp.cos(a)
    w = S.kb_k * a + S.kb_gamma * sp.cos(a) * sinc * (a + S.kb_h * th)
    inv = model.pure_rolling_eq9().inv().applyfunc(sp.simplify)
    run = sp.Piecewise((sp.S.Zero, e < S.kb_stop), (sp.S.One, True))
    th_dot = inv * sp.Matrix([v, w]) * run
    return th_dot, sp.Matrix([e, a, th, v, w])


def _baseline_spec() -> FunctionSpec:
    th, diag = baseline_control()
    return FunctionSpec(
        "regulation_baseline", (port("x", list(S.X_DESIGN)), port("p", list(S.P_DESIGN)),
                                port("gains_b", list(S.P_BASE_GAINS))),
        (port("th_dot", th, ["th1_dot", "th2_dot"], ["1/s", "1/s"]),
         port("diag_b", diag, ["e", "a", "theta", "v_cmd", "w_cmd"],
              ["m", "1", "1", "m/s", "1/s"])),
        ("9",), baseline_control, notes="ours: pure-rolling parking baseline (Aicardi 1995)",
        tags=("regulation", "baseline"))
