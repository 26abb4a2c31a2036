"""The one symbol table of slipwmr: parameters, states, inputs and gains.

Every derive module takes its symbols from here, so a symbol means one thing
everywhere. Paper notation is kept (``z1..z6``, ``y1``, ``x2..x4``, ``gamma1``);
each symbol carries its unit (used by :mod:`derive.units` for the dimensional
check and by the manifest) and a LaTeX label for plots and reports.

Conventions (recorded in the paper check as implicit assumptions):

* Body frame at the axle centre ``P_o``: ``x`` forward, ``y`` to the left,
  yaw ``phi`` counter-clockwise. The centre of mass ``P_c`` lies a distance
  ``d`` *ahead* of ``P_o`` (Eq. 10: ``x_c = x_0 + d cos phi``).
* Wheel 1 is the **right** wheel (at ``-b`` along body ``y``): Eq. 3
  ``v1 = ... + b phi_dot`` and the yaw torque ``(F1 - F2) b`` of Eq. 1a both
  say so.
* ``F3`` is the total lateral force of the axle, acting at ``P_o`` along body
  ``y`` (yaw torque ``-F3 d``, Eq. 1a).
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp


@dataclass(frozen=True)
class Sym:
    """A symbol with its unit and label.

    Attributes:
        symbol: the SymPy symbol.
        unit: unit as a string understood by :mod:`derive.units` (``"kg*m^2"``).
        label: LaTeX label.
        doc: one-line meaning.
    """

    symbol: sp.Symbol
    unit: str
    label: str
    doc: str


_TABLE: dict[str, Sym] = {}


def _sym(name: str, unit: str, label: str, doc: str, **assumptions: bool) -> sp.Symbol:
    s = sp.Symbol(name, real=True, **assumptions)
    _TABLE[name] = Sym(s, unit, label, doc)
    return s


def info(name: str) -> Sym:
    """Return the table entry of symbol ``name``."""
    return _TABLE[name]


def unit_of(s: sp.Symbol) -> str:
    """Return the unit string of a table symbol."""
    return _TABLE[s.name].unit


def all_symbols() -> dict[str, Sym]:
    """Return a copy of the whole table."""
    return dict(_TABLE)


# --- robot parameters (Sec. 2, Fig. 1; values Sec. 4.1) -------------------
m = _sym("m", "kg", "m", "robot mass", positive=True)
I = _sym("I", "kg*m^2", "I", "robot yaw inertia about P_c (I_rz in Sec. 4.1)", positive=True)
I_w = _sym("I_w", "kg*m^2", "I_w", "wheel spin inertia about its axle (I_wy in Sec. 4.1)",
           positive=True)
b = _sym("b", "m", "b", "half track: wheel centre to P_o", positive=True)
d = _sym("d", "m", "d", "distance P_c ahead of P_o", positive=True)
r = _sym("r", "m", "r", "wheel radius", positive=True)

# --- linear traction (Eq. 8) -----------------------------------------------
alpha = _sym("alpha", "N", r"\alpha", "longitudinal traction slope dF_i/dsr_i (>0)")
beta = _sym("beta", "N", r"\beta", "lateral traction slope dF_3/dsa (<0)")

# --- Magic Formula (Eq. 6): lateral (y) and longitudinal (x) ----------------
K1y = _sym("K1y", "N", "K_{1}^{y}", "lateral MF peak factor (prop. to mu and load)")
K2y = _sym("K2y", "1", "K_{2}^{y}", "lateral MF shape factor")
K3y = _sym("K3y", "1/rad", "K_{3}^{y}", "lateral MF stiffness factor (per rad)")
K4y = _sym("K4y", "1", "K_{4}^{y}", "lateral MF curvature factor")
K1x = _sym("K1x", "N", "K_{1}^{x}", "longitudinal MF peak factor (prop. to mu and load)")
K2x = _sym("K2x", "1", "K_{2}^{x}", "longitudinal MF shape factor")
K3x = _sym("K3x", "1", "K_{3}^{x}", "longitudinal MF stiffness factor")
K4x = _sym("K4x", "1", "K_{4}^{x}", "longitudinal MF curvature factor")
Sv = _sym("Sv", "N", "S_v", "MF vertical shift")
# generic Magic Formula symbols for Eq. 6/7 as printed
K1 = _sym("K1", "N", "K_1", "MF peak factor")
K2 = _sym("K2", "1", "K_2", "MF shape factor")
K3 = _sym("K3", "1", "K_3", "MF stiffness factor")
K4 = _sym("K4", "1", "K_4", "MF curvature factor")
S = _sym("S", "1", "S", "MF argument: slip angle or slip ratio")

# --- regularisation (named, documented; see derive.model.speed_abs) ---------
eps_v = _sym("eps_v", "m/s", r"\epsilon_v",
             "speed regularisation: |v| -> sqrt(v^2 + eps_v^2) in slip denominators",
             positive=True)

# --- world-frame configuration and velocities -------------------------------
t = _sym("t", "s", "t", "time")
x_c = _sym("x_c", "m", "x_c", "centre of mass x")
y_c = _sym("y_c", "m", "y_c", "centre of mass y")
x0 = _sym("x0", "m", "x_0", "axle centre P_o x")
y0 = _sym("y0", "m", "y_0", "axle centre P_o y")
phi = _sym("phi", "rad", r"\varphi", "heading (yaw), counter-clockwise from world x")
x_c_dot = _sym("x_c_dot", "m/s", r"\dot x_c", "centre of mass x velocity")
y_c_dot = _sym("y_c_dot", "m/s", r"\dot y_c", "centre of mass y velocity")
phi_dot = _sym("phi_dot", "rad/s", r"\dot\varphi", "yaw rate (w in Eq. 9)")
x_c_ddot = _sym("x_c_ddot", "m/s^2", r"\ddot x_c", "centre of mass x acceleration")
y_c_ddot = _sym("y_c_ddot", "m/s^2", r"\ddot y_c", "centre of mass y acceleration")
phi_ddot = _sym("phi_ddot", "rad/s^2", r"\ddot\varphi", "yaw acceleration")

# --- local velocities (Eqs. 3-5, 11) -----------------------------------------
eta_dot = _sym("eta_dot", "m/s", r"\dot\eta", "lateral speed of P_o (and of each wheel centre)")
v1 = _sym("v1", "m/s", "v_1",
          "longitudinal speed of the wheel 1 centre (Wheel 1 is the right wheel)")
v2 = _sym("v2", "m/s", "v_2",
          "longitudinal speed of the wheel 2 centre (wheel 2 is the left wheel; "
          "Wheel 1 is the right wheel)")
v = _sym("v", "m/s", "v", "forward speed (v1+v2)/2")
eta_ddot = _sym("eta_ddot", "m/s^2", r"\ddot\eta", "lateral acceleration of P_o in the body frame")
v1_dot = _sym("v1_dot", "m/s^2", r"\dot v_1", "rate of v1 (Wheel 1 is the right wheel)")
v2_dot = _sym("v2_dot", "m/s^2", r"\dot v_2", "rate of v2 (wheel 2 is the left wheel; "
           "Wheel 1 is the right wheel)")
v_dot = _sym("v_dot", "m/s^2", r"\dot v", "forward acceleration")

# --- wheels (Eq. 1b) ---------------------------------------------------------
th1_dot = _sym("th1_dot", "rad/s", r"\dot\theta_1",
               "wheel 1 spin rate (Wheel 1 is the right wheel)")
th2_dot = _sym("th2_dot", "rad/s", r"\dot\theta_2",
               "wheel 2 spin rate (wheel 2 is the left wheel; Wheel 1 is the right wheel)")
th1_ddot = _sym("th1_ddot", "rad/s^2", r"\ddot\theta_1",
                "wheel 1 spin acceleration (Wheel 1 is the right wheel)")
th2_ddot = _sym("th2_ddot", "rad/s^2", r"\ddot\theta_2",
                "wheel 2 spin acceleration (wheel 2 is the left wheel; Wheel 1 is the right "
                "wheel)")
tau1 = _sym("tau1", "N*m", r"\tau_1", "wheel 1 drive torque (Wheel 1 is the right wheel)")
tau2 = _sym("tau2", "N*m", r"\tau_2", "wheel 2 drive torque (wheel 2 is the left wheel; "
             "Wheel 1 is the right wheel)")

# --- forces -----------------------------------------------------------------
F1 = _sym("F1", "N", "F_1", "longitudinal traction, wheel 1 (Wheel 1 is the right wheel)")
F2 = _sym("F2", "N", "F_2", "longitudinal traction, wheel 2 (wheel 2 is the left wheel; "
         "Wheel 1 is the right wheel)")
F3 = _sym("F3", "N", "F_3", "lateral traction of the axle at P_o")
sr1 = _sym("sr1", "1", "sr_1", "slip ratio, wheel 1 (Wheel 1 is the right wheel)")
sr2 = _sym("sr2", "1", "sr_2",
           "slip ratio, wheel 2 (wheel 2 is the left wheel; Wheel 1 is the right wheel)")
sa = _sym("sa", "rad", "sa", "slip angle of the axle at P_o")

# --- z-coordinates (Eq. 12) and sigma-process (Eq. 25) ----------------------
z1 = _sym("z1", "m", "z_1", "lateral coordinate of P_o in the body frame + d*phi")
z2 = _sym("z2", "m", "z_2", "longitudinal coordinate of P_o in the body frame")
z3 = _sym("z3", "rad", "z_3", "heading phi")
z4 = _sym("z4", "kg*m/s", "z_4", "(M v)_1, lateral momentum")
z5 = _sym("z5", "kg*m/s", "z_5", "(M v)_2")
z6 = _sym("z6", "kg*m/s", "z_6", "(M v)_3")
u1 = _sym("u1", "N", "u_1", "z5_dot (Eq. 17) in Sec. 3.1; F1 - F2 in Sec. 3.2")
u2 = _sym("u2", "N", "u_2", "z6_dot (Eq. 18) in Sec. 3.1; F1 + F2 in Sec. 3.2")
nu1 = _sym("nu1", "kg*m/s", r"\nu_1", "reduced-system input z5 + z6 (paper: v1)")
nu2 = _sym("nu2", "kg*m/s", r"\nu_2", "reduced-system input z5 - z6 (paper: v2)")
y1 = _sym("y1", "rad", "y_1", "sigma-process: z3")
x2 = _sym("x2", "m", "x_2", "sigma-process: z2")
x3 = _sym("x3", "m", "x_3", "sigma-process: z1/z3")
x4 = _sym("x4", "kg*m/s", "x_4", "sigma-process: z4/z3")
w1 = _sym("w1", "kg*m/s", "w_1", "error z5 + z6 - nu1(z)")
w2 = _sym("w2", "kg*m/s", "w_2", "error z5 - z6 - nu2(z)")
y10 = _sym("y10", "rad", "y_{10}", "y1 at t = 0")
w10 = _sym("w10", "kg*m/s", "w_{10}", "w1 at t = 0")
w20 = _sym("w20", "kg*m/s", "w_{20}", "w2 at t = 0")

# --- regulation gains (Sec. 3.1; values Sec. 4.1) ---------------------------
k1 = _sym("k1", "1/s", "k_1", "heading decay rate (Eq. 32)", positive=True)
l1 = _sym("l1", "1/s", "l_1", "x2 gain (Eq. 30)")
l2 = _sym("l2", "1/s", "l_2", "x3 gain (Eq. 30)")
K = _sym("K", "1/s", "K", "w1 decay rate (Eq. 50)", positive=True)
L = _sym("L", "1/s", "L", "w2 decay rate (Eq. 51)", positive=True)

# --- turning (Sec. 3.2) -----------------------------------------------------
F3_ref = _sym("F3_ref", "N", "F_3^r", "upper bound of F3 sought by the ESC (Eq. 53)")
e = _sym("e", "N", "e", "F3 - F3_ref")
s = _sym("s", "N", "s", "sliding variable (Eq. 56 / Eq. 64)")
lam = _sym("lam", "1/s", r"\lambda", "ESC integral gain (Eq. 56)", positive=True)
alpha_esc = _sym("alpha_esc", "N", r"\alpha_{ESC}", "period of the switching function (Eq. 59)",
                 positive=True)
gamma = _sym("gamma", "m/s^2", r"\gamma", "ESC switching gain delta_A + N (Eq. 59)",
             positive=True)
v_r = _sym("v_r", "m/s", "v_r", "desired forward speed (Eq. 64)")
k_v = _sym("k_v", "m/s^2", "k", "speed switching gain delta_C + mu (Eq. 66)", positive=True)
F3_dsa = _sym("F3_D_sa", "N", r"\partial F_3/\partial sa", "lateral traction slope at sa")
F3_dt = _sym("F3_D_t", "N/s", r"\partial F_3/\partial t", "explicit time dependence of F3")
A_esc = _sym("A_esc", "m/s^2", "A", "Eq. 54 drift term (paper's A, not the Appendix's)")
dA = _sym("dA", "m/s^2", r"\Delta A", "unknown part of A_esc")
delta_A = _sym("delta_A", "m/s^2", r"\delta A", "bound of |dA|", positive=True)
N_esc = _sym("N_esc", "m/s^2", "N", "ESC reaching margin (Eq. 59)", positive=True)

# --- observer (Sec. 3.2.3) ---------------------------------------------------
I_r = _sym("I_r", "kg*m^3", "I_r", "the paper's I_r in Eq. 67: equals I*r (see paper check)",
           positive=True)
zeta = _sym("zeta", "rad/s", r"\zeta", "phi_dot + I_w b/I_r (th1_dot - th2_dot) (Eq. 68)")
zeta_hat = _sym("zeta_hat", "rad/s", r"\hat\zeta", "observer state: estimate of zeta (Eq. 69)")
N_obs = _sym("N_obs", "N", "N", "observer switching gain (Eq. 70), > max|F3|", positive=True)
T_f = _sym("T_f", "s", "T_f", "observer low-pass time constant (Eq. 73)", positive=True)
V_f = _sym("V_f", "N", r"\hat F_3", "filtered observer output: estimate of F3 (Eq. 73)")

# --- parameter-vector orders (p_<group>) ---------------------------------------
#: Sec. 3.1 design plant: linear traction (Eq. 8), wheel-speed inputs.
P_DESIGN: tuple[sp.Symbol, ...] = (m, I, I_w, b, d, r, alpha, beta, eps_v)
#: Full plant: Magic Formula traction (Eq. 6), wheel spin dynamics (Eq. 1b), torque inputs.
P_FULL: tuple[sp.Symbol, ...] = (m, I, I_w, b, d, r, K1x, K2x, K3x, K4x, K1y, K2y, K3y, K4y,
                                 eps_v)
#: Regulation gains (Sec. 3.1, 4.1).
P_REG_GAINS: tuple[sp.Symbol, ...] = (k1, l1, l2, K, L)

#: Local-coordinates plant state (Eqs. 10-11): P_o pose and local velocities.
X_DESIGN: tuple[sp.Symbol, ...] = (x0, y0, phi, eta_dot, v1, v2)
#: Full plant state: adds the wheel spin rates (Eq. 1b).
X_FULL: tuple[sp.Symbol, ...] = (x0, y0, phi, eta_dot, v1, v2, th1_dot, th2_dot)
#: z-coordinates (Eq. 12).
Z: tuple[sp.Symbol, ...] = (z1, z2, z3, z4, z5, z6)

# --- turning (Sec. 3.2), appended by the turning vertical -------------------------
s_int = _sym("s_int", "N", r"\int\lambda e", "ESC integral state int_0^t lam e (Eq. 56)")
s_v = _sym("s_v", "m/s", "s_v", "speed sliding variable v - v_r (Eq. 64)")
Phi = _sym("Phi", "1", r"\Phi", "value of the periodic switching function (Eq. 59)")
C_v = _sym("C_v", "m/s^2", "C", "speed drift phi'(eta' + d phi') (Eq. 65; not Eq. 11's C)")
dC = _sym("dC", "m/s^2", r"\Delta C", "unknown part of C_v (Eq. 65)")
delta_C = _sym("delta_C", "m/s^2", r"\delta C", "bound of |dC| (Eq. 66)", positive=True)
F_lim = _sym("F_lim", "N", "F_{lim}", "longitudinal force the tracking law may ask per wheel",
             positive=True)
s_lap = _sym("s_lap", "1/s", "s", "Laplace variable (Eq. 73)")
sa_opt = _sym("sa_opt", "rad", "sa^*", "slip angle at the lateral peak (reference regulator)")
k_sa = _sym("k_sa", "1/s", "k_{sa}", "slip-angle regulator rate (reference)", positive=True)
R_cmd = _sym("R_cmd", "m", "R", "commanded turning radius (pure-rolling reference)",
             positive=True)
k_w = _sym("k_w", "N*m*s", "k_w", "wheel-speed servo gain (pure-rolling reference)",
           positive=True)

# --- Sec. 3.1 additions (regulation) ----------------------------------------------
#: the lateral-traction factor of Eqs. 35-39 kept as one symbol for the A1/h1 analysis
G_gamma = _sym("G_gamma", "s/m", r"G_\gamma",
               "1/|v1| + 1/|v2| = |gamma1|^-1 + |gamma2|^-1 (Eqs. 35-39)", positive=True)
#: pure-rolling parking baseline (ours; Aicardi et al. 1995 polar-coordinate law on Eq. 9)
kb_gamma = _sym("kb_gamma", "1/s", r"\gamma_b", "baseline forward gain v = gamma e cos(a)",
                positive=True)
kb_k = _sym("kb_k", "1/s", "k_b", "baseline heading gain", positive=True)
kb_h = _sym("kb_h", "1", "h_b", "baseline goal-direction weight", positive=True)
kb_stop = _sym("kb_stop", "m", "e_{stop}", "baseline stop radius: v = w = 0 inside it",
               positive=True)
#: baseline gains vector order
P_BASE_GAINS: tuple[sp.Symbol, ...] = (kb_gamma, kb_k, kb_h, kb_stop)

# --- meanings of output labels that are no table symbol ---------------------------
#: ``label`` or ``"<port>.<label>"`` (port-specific, wins) -> (unit, meaning); the
#: manifest, ``slipwmr.describe()`` and the C header take every output's unit and
#: meaning from here or from the table above (``<symbol>_dot`` is the rate of a symbol).
LABELS: dict[str, tuple[str, str]] = {
    "w": ("rad/s", "yaw rate of the pure-rolling unicycle (Eq. 9)"),
    "F3_hat": ("N", "observer estimate of F3 (filtered observer output, Eq. 73)"),
    "F3_obs_err": ("N", "observer estimate minus true lateral force F3"),
    "s_esc": ("N", "ESC sliding variable (Eq. 56)"),
    "C_bar": ("m/s^2", "nominal speed drift C - dC from the measured phi', eta' (Eq. 65)"),
    "A_bar": ("m/s^2", "nominal ESC drift A - dA with F3 -> its estimate (Eq. 54)"),
    "F1_d": ("N", "traction the turning law asks of wheel 1 (Wheel 1 is the right wheel)"),
    "F2_d": ("N", "traction the turning law asks of wheel 2 (wheel 2 is the left wheel; "
                  "Wheel 1 is the right wheel)"),
    "F1_cmd": ("N", "traction the regulation law asks of wheel 1 (Wheel 1 is the right wheel)"),
    "F2_cmd": ("N", "traction the regulation law asks of wheel 2 (wheel 2 is the left wheel; "
                    "Wheel 1 is the right wheel)"),
    "s1": ("N", "s1 = d nu1/dt along Eqs. 13-18 (after Eq. 47)"),
    "s2": ("N", "s2 = d nu2/dt along Eqs. 13-18 (after Eq. 47)"),
    "y1w1": ("kg*m/s", "product y1 w1 (sigma-process coupling of w1 into x4)"),
    "Fx": ("N", "longitudinal Magic Formula force of one wheel (Eq. 6)"),
    "Fx_D_sr": ("N", "slope dFx/dsr of the longitudinal Magic Formula (Eq. 6)"),
    "slip.sr": ("1", "slip ratio of one wheel (either wheel)"),
    "diag_b.e": ("m", "baseline: distance from P_o to the goal"),
    "diag_b.a": ("rad", "baseline: angle from the heading to the goal direction"),
    "diag_b.theta": ("rad", "baseline: angle of the goal direction from the goal's x axis"),
    "diag_b.v_cmd": ("m/s", "baseline forward speed command (Aicardi et al. 1995)"),
    "diag_b.w_cmd": ("rad/s", "baseline yaw-rate command (Aicardi et al. 1995)"),
    "start_margin": ("m/s", "phased law: v_H |z3| - |z3 E nu1|; the sigma-process may start "
                            "iff > 0 (Eqs. 38, 40; ours)"),
    "turn_margin": ("1/s", "phased law: k1 |z3| - |z3'|; the sigma-process may start only "
                           "where >= 0 (Eqs. 15, 48-49; ours)"),
    "park_margin": ("m", "phased law: 2 |x2*| - (|P_o| + b |phi|); park once >= 0 "
                         "(Eqs. 33-35; ours)"),
    "phase": ("1", "phase of the phased law: 0 pre-manoeuvre, 1 sigma-process, 2 park"),
    "v_hurwitz": ("m/s", "forward-speed bound 2|beta|/(m k1) below which A1 (Eq. 38) is "
                         "Hurwitz (ours)"),
    "park_floor": ("m", "|x2*|: position floor of the corrected sigma-process at rest "
                        "(Eqs. 33-35; ours)"),
    "t_sigma_dot": ("1", "rate of the sigma-process phase clock (1 once entered, latched)"),
    "t_park_dot": ("1", "rate of the park phase clock (1 once entered, latched)"),
    # the robot world (derive/robot.py, issue 13)
    "eta_dot.eta_dot_qs": ("m/s", "lateral slip speed on the slow manifold of the lateral "
                                  "mode (eta'' = 0 with Eq. 8), fed to the law (ours)"),
    "pre.done": ("1", "pre-manoeuvre finished: 1 once at the target heading and at rest"),
    "terminal.enter": ("1", "terminal phase condition: 1 once |phi| < phi_T and |P_o| < p_T"),
    "xo_next.V": ("N", "discrete observer injection (Eq. 70, one-step equivalent, "
                       "saturated at N_obs)"),
    "margins.jury_1": ("1", "Jury margin 1 of the sampled wheel-speed PI loop (> 0: stable)"),
    "margins.jury_2": ("1", "Jury margin 2 of the sampled wheel-speed PI loop (> 0: stable)"),
    "margins.jury_3": ("1", "Jury margin 3 of the sampled wheel-speed PI loop (> 0: stable)"),
    "margins.jury_4": ("1", "Jury margin 4 of the sampled wheel-speed PI loop (> 0: stable)"),
    "q.q1": ("rad", "quantised encoder angle of wheel 1 (Wheel 1 is the right wheel)"),
    "q.q2": ("rad", "quantised encoder angle of wheel 2 (wheel 2 is the left wheel; Wheel 1 "
                    "is the right wheel)"),
    "w_hat.w_hat1": ("rad/s", "encoder speed of wheel 1 by differencing (Wheel 1 is the "
                              "right wheel)"),
    "w_hat.w_hat2": ("rad/s", "encoder speed of wheel 2 by differencing (wheel 2 is the left "
                              "wheel; Wheel 1 is the right wheel)"),
    "imu.gyro": ("rad/s", "gyro reading: yaw rate + bias + white noise"),
    "imu.acc_x": ("m/s^2", "accelerometer reading, body x: specific force at its mounting "
                           "point + bias + noise"),
    "imu.acc_y": ("m/s^2", "accelerometer reading, body y: specific force at its mounting "
                           "point + bias + noise"),
    "pose.x0_m": ("m", "motion-capture reading of x0 (P_o) with white noise"),
    "pose.y0_m": ("m", "motion-capture reading of y0 (P_o) with white noise"),
    "pose.phi_m": ("rad", "motion-capture reading of the heading phi with white noise"),
    # the estimator's measurement models (derive/estimation.py, issue 15): port y
    "y.q1": ("rad", "encoder measurement: angle of wheel 1 (Wheel 1 is the right wheel)"),
    "y.q2": ("rad", "encoder measurement: angle of wheel 2 (wheel 2 is the left wheel; "
                    "Wheel 1 is the right wheel)"),
    "y.gyro": ("rad/s", "gyro measurement model: yaw rate + gyro bias"),
    "y.acc_x": ("m/s^2", "accelerometer measurement model, body x: specific force at its "
                         "mounting point"),
    "y.acc_y": ("m/s^2", "accelerometer measurement model, body y: specific force at its "
                         "mounting point"),
}
