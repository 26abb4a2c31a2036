"""The robot's world (issue 13): what sits between the paper's laws and a real robot.

Everything here is *ours* (the paper has none of it) and derived from the Sec. 2 model:

* :func:`traction_slopes`: the linear traction coefficients ``alpha, beta`` of the
  controller's model (Eq. 8) from the plant tyre's slopes at zero slip (Eq. 6
  differentiated at 0), matched to the design model's per-wheel lateral form.
* :func:`servo_law`: the wheel-speed PI servo (discrete, its own period ``Ts``,
  conditional-integration anti-windup at the torque limit, torque and wheel-speed
  saturation, optional first-order motor lag) that turns wheel-speed commands into
  motor torques; :func:`servo_stability_margins` its stability rule, derived from
  the characteristic polynomial of the sampled wheel (Jury's test).
* :func:`encoder`, :func:`imu`, :func:`mocap`: the sensors. Noise enters as
  standard-normal inputs ``n_*`` scaled by the sensor's ``sigma_*`` (the runtime
  draws them from a seeded generator).

Notes:
    (world) The closed loop that uses these (sampling, ZOH, delay, rates) is assembled
    in :mod:`slipwmr.world`; only the expressions live here.
"""

from __future__ import annotations

from functools import cache

import sympy as sp

from derive import model
from derive import symbols as S
from derive.spec import FunctionSpec, port

# --- symbols of the robot's world (registered in the one table) -----------------------
_sym = S._sym  # (world) the table's own constructor, so units and labels live in one place
Ts = _sym("Ts", "s", "T_s", "servo / sensor tick period", positive=True)
kp_w = _sym("kp_w", "N*m*s", "k_p", "wheel-speed servo proportional gain", positive=True)
ki_w = _sym("ki_w", "N*m", "k_i", "wheel-speed servo integral gain", positive=True)
tau_max = _sym("tau_max", "N*m", r"\tau_{max}", "motor torque limit", positive=True)
w_max = _sym("w_max", "rad/s", r"\omega_{max}", "wheel-speed limit", positive=True)
T_m = _sym("T_m", "s", "T_m", "motor first-order lag time constant (0: none)")
J_w = _sym("J_w", "kg*m^2", "J", "inertia the servo drives (wheel alone or loaded)",
           positive=True)
w_cmd1 = _sym("w_cmd1", "rad/s", r"\omega^c_1", "wheel 1 speed command")
w_cmd2 = _sym("w_cmd2", "rad/s", r"\omega^c_2", "wheel 2 speed command")
w_meas1 = _sym("w_meas1", "rad/s", r"\hat\omega_1", "wheel 1 measured speed")
w_meas2 = _sym("w_meas2", "rad/s", r"\hat\omega_2", "wheel 2 measured speed")
i_w1 = _sym("i_w1", "rad", "i_1", "servo 1 integral of the speed error")
i_w2 = _sym("i_w2", "rad", "i_2", "servo 2 integral of the speed error")
tau_a1 = _sym("tau_a1", "N*m", r"\tau^a_1", "wheel 1 applied (lagged) torque")
tau_a2 = _sym("tau_a2", "N*m", r"\tau^a_2", "wheel 2 applied (lagged) torque")
th1 = _sym("th1", "rad", r"\theta_1", "wheel 1 angle")
th2 = _sym("th2", "rad", r"\theta_2", "wheel 2 angle")
q1_prev = _sym("q1_prev", "rad", r"q_1^-", "wheel 1 encoder angle one tick ago")
q2_prev = _sym("q2_prev", "rad", r"q_2^-", "wheel 2 encoder angle one tick ago")
cpr = _sym("cpr", "1", "n_c", "encoder counts per wheel revolution", positive=True)
mx = _sym("mx", "m", "m_x", "IMU position ahead of P_o (body x)")
my = _sym("my", "m", "m_y", "IMU position left of P_o (body y)")
b_g = _sym("b_g", "rad/s", "b_g", "gyro bias")
sig_g = _sym("sig_g", "rad/s", r"\sigma_g", "gyro white-noise std per sample")
sig_a = _sym("sig_a", "m/s^2", r"\sigma_a", "accelerometer white-noise std per sample")
b_ax = _sym("b_ax", "m/s^2", "b_{ax}", "accelerometer x bias")
b_ay = _sym("b_ay", "m/s^2", "b_{ay}", "accelerometer y bias")
sig_p = _sym("sig_p", "m", r"\sigma_p", "motion-capture position noise std")
sig_h = _sym("sig_h", "rad", r"\sigma_\varphi", "motion-capture heading noise std")
n_g = _sym("n_g", "1", "n_g", "standard-normal gyro noise sample")
n_ax = _sym("n_ax", "1", "n_{ax}", "standard-normal accelerometer x noise sample")
n_ay = _sym("n_ay", "1", "n_{ay}", "standard-normal accelerometer y noise sample")
n_px = _sym("n_px", "1", "n_{px}", "standard-normal mocap x noise sample")
n_py = _sym("n_py", "1", "n_{py}", "standard-normal mocap y noise sample")
n_ph = _sym("n_ph", "1", r"n_\varphi", "standard-normal mocap heading noise sample")
zz = _sym("zz", "1", "z", "z-transform variable of the sampled servo loop")

#: servo parameter vector (order of the emitted ``p_servo`` input)
P_SERVO: tuple[sp.Symbol, ...] = (kp_w, ki_w, tau_max, w_max, T_m, Ts)
#: IMU parameter vector
P_IMU: tuple[sp.Symbol, ...] = (mx, my, b_g, sig_g, b_ax, b_ay, sig_a)


# --- (1a) traction coefficients of the controller's model -----------------------------


@cache
def traction_slopes() -> sp.Matrix:
    """Eqs. 6, 8: ``[alpha, beta]`` matching the plant tyre's slopes at zero slip.

    ``alpha = dX/dsr (0)`` (per wheel, Eq. 6 with the ``x`` coefficients). The design
    model's lateral force is ``beta eta' (1/|v1| + 1/|v2|)`` (summed over wheels), whose
    slope in ``sa`` at ``v1 = v2 = v`` (``eta' = v tan sa``) is ``2 beta``; the plant's is
    ``dF3/dsa (0) = -dY/dsa (0)``, so ``beta`` solves ``2 beta = dF3/dsa (0)``.
    """
    x = sp.Dummy("x", real=True)
    alpha = sp.simplify(sp.diff(model.tyre_longitudinal(x), x).subs(x, 0))
    lat_slope = sp.simplify(sp.diff(model.tyre_lateral(x), x).subs(x, 0))
    vv = sp.Symbol("vv", positive=True)
    sa_ = sp.Symbol("sa_", real=True)
    design_f3 = model.linear_traction_eq8()[2].subs({S.v1: vv, S.v2: vv,
                                                     S.eta_dot: vv * sp.tan(sa_)})
    design_slope = sp.simplify(sp.diff(design_f3, sa_).subs(sa_, 0))  # 2 beta
    beta = sp.solve(sp.Eq(design_slope, lat_slope), S.beta)[0]
    return sp.Matrix([alpha, sp.simplify(beta)])


# --- (1b) the wheel-speed servo ----------------------------------------------------------


def _clip(x: sp.Expr, lim: sp.Expr) -> sp.Expr:
    return sp.Min(sp.Max(x, -lim), lim)


def servo_law(w_cmd: sp.Expr, w_meas: sp.Expr, integ: sp.Expr, tau_prev: sp.Expr
              ) -> sp.Matrix:
    """One tick of the wheel-speed PI servo: ``[tau_applied, integ_next]``.

    ``w_ref = clip(w_cmd, w_max)``, ``e = w_ref - w_meas``, ``tau_u = kp e + ki i``,
    ``tau_c = clip(tau_u, tau_max)``; the integral ``i`` (rad) grows by ``Ts e`` unless
    the torque is saturated and ``e`` pushes further into the limit (conditional
    integration, the anti-windup). The motor lag is a first-order lag discretised by
    backward Euler, ``tau_a+ = tau_a + Ts/(T_m + Ts) (tau_c - tau_a)`` (``T_m = 0``: none).
    """
    e = _clip(w_cmd, w_max) - w_meas
    tau_u = kp_w * e + ki_w * integ
    tau_c = _clip(tau_u, tau_max)
    winding = sp.And(sp.Abs(tau_u) >= tau_max, e * tau_u > 0)
    integ_next = sp.Piecewise((integ, winding), (integ + Ts * e, True))
    tau_a = tau_prev + Ts / (T_m + Ts) * (tau_c - tau_prev)
    return sp.Matrix([tau_a, integ_next])


def torque_limit(tau_cmd: sp.Expr, tau_prev: sp.Expr) -> sp.Expr:
    """Torque command through the motor: ``tau_a + Ts/(T_m + Ts) (clip(tau, tau_max) - tau_a)``.

    The saturation and backward-Euler motor lag of :func:`servo_law` without the PI (for
    laws that command torques, Sec. 3.2).
    """
    return tau_prev + Ts / (T_m + Ts) * (_clip(tau_cmd, tau_max) - tau_prev)


@cache
def servo_characteristic_polynomial() -> sp.Poly:
    """The sampled servo loop's characteristic polynomial in ``z`` (unsaturated, no lag).

    Wheel ``J w' = tau`` under a held torque: ``w_{k+1} = w_k + Ts tau_k / J``. The speed
    is measured by differencing the encoder angle over one tick, which for a held torque is
    the mean ``(w_k + w_{k-1})/2``; the integral is ``i_{k+1} = i_k + Ts e_k``. With
    ``tau = kp e + ki i`` the loop ``1 + C(z) G(z) H(z) = 0``,
    ``C = kp + ki Ts/(z-1)``, ``G = Ts/(J (z-1))``, ``H = (z+1)/(2 z)``, cleared of
    denominators and made monic.
    """
    C = kp_w + ki_w * Ts / (zz - 1)
    G = Ts / (J_w * (zz - 1))
    H = (zz + 1) / (2 * zz)
    num = sp.numer(sp.together(1 + C * G * H))
    poly = sp.Poly(sp.expand(num), zz)
    return sp.Poly(sp.expand(poly.as_expr() / poly.LC()), zz)


@cache
def servo_stability_margins() -> sp.Matrix:
    """Jury's test of :func:`servo_characteristic_polynomial` (a cubic): four margins.

    For ``z^3 + a2 z^2 + a1 z + a0`` all roots lie inside the unit circle iff
    ``1 + a2 + a1 + a0 > 0``, ``1 - a2 + a1 - a0 > 0``, ``1 - |a0| > 0`` and
    ``1 - a0^2 - |a0 a2 - a1| > 0``. The servo is stable for inertia ``J`` iff all four
    margins are positive.
    """
    poly = servo_characteristic_polynomial()
    assert poly.degree() == 3
    _, a2, a1, a0 = (sp.simplify(c) for c in poly.all_coeffs())
    return sp.Matrix([sp.simplify(1 + a2 + a1 + a0), sp.simplify(1 - a2 + a1 - a0),
                      1 - sp.Abs(a0), sp.expand(1 - a0**2) - sp.Abs(sp.expand(a0 * a2 - a1))])


# --- the remedy: force commands through motor torque, and a terminal phase -----------------

phi_T = _sym("phi_T", "rad", r"\varphi_T", "terminal phase: heading below which it may start",
             positive=True)
p_T = _sym("p_T", "m", "p_T", "terminal phase: distance below which it may start", positive=True)
k_T = _sym("k_T", "1/s", "k_T", "terminal phase: parking rate (double pole)", positive=True)
F1c = _sym("F1c", "N", "F^c_1", "wheel 1 force command")
F2c = _sym("F2c", "N", "F^c_2", "wheel 2 force command")


@cache
def force_torque() -> sp.Matrix:
    """Eq. 1b solved for the torques that make the tyres give the commanded forces.

    ``tau_i = r F_i + I_w theta_i''`` with ``theta_i'' = v_i'/r`` (the wheel keeps its
    slip: ``r theta_i' - v_i`` constant) and ``v_i'`` from Eq. 11 under the commanded
    ``F1, F2`` and the design model's lateral force (Eq. 8). The cascade that replaces the
    law's wheel-speed commands (Eq. 8 inverted) on a robot whose wheel speeds are servoed:
    there the law's slips (1e-4 relative) drown in the servo's tracking error.
    """
    f3 = model.design_plant_forces()[2]
    acc = model.local_accelerations(sp.Matrix([f3, F1c, F2c]))
    return sp.Matrix([S.r * F1c + S.I_w * acc[1] / S.r, S.r * F2c + S.I_w * acc[2] / S.r])


@cache
def lateral_quasi_steady() -> sp.Expr:
    """The lateral slip speed at which the lateral acceleration vanishes (Eq. 11 row 1).

    ``eta'' = 0`` solved for ``eta'`` with the design model's lateral force (Eq. 8,
    ``beta eta' (1/|v1| + 1/|v2|)``) and the commanded ``F1, F2``: the slow manifold of the
    stiff lateral mode (rate ``~ 2 |beta| A / eps_v``). No sensor measures ``eta'``; this is
    what the law is fed in its place (``sensors.lateral_source = "model"``).
    """
    f3 = model.design_plant_forces()[2]
    acc = model.local_accelerations(sp.Matrix([f3, F1c, F2c]))[0]
    sol = sp.solve(acc, S.eta_dot)
    assert len(sol) == 1
    return sol[0]


phi_P = _sym("phi_P", "rad", r"\varphi_P", "pre-manoeuvre: target heading")
k_P = _sym("k_P", "1/s", "k_P", "pre-manoeuvre: turning rate (double pole)", positive=True)


def premanoeuvre() -> sp.Matrix:
    """The pre-manoeuvre: ``[done, F1, F2]``: turn in place to the heading ``phi_P``.

    Yaw row of Eq. 1a with the lateral force neglected (the robot turns in place):
    ``I phi'' = (F1 - F2) b`` with ``phi'' = k_P^2 (phi_P - phi) - 2 k_P phi'`` (critically
    damped), and ``F1 + F2 = -2 m k_P v`` holding the forward speed at 0; ``phi'`` and ``v``
    from Eqs. 3-4. ``done = 1`` once ``|phi_P - phi| < 0.02`` and ``|phi'| < 0.02 k_P``.
    The sigma-process divides by ``z3 = phi``: from a small heading its first commands are
    huge (measured in the robot world: 4 of 100 starts with ``|phi0| < 0.25`` diverge or
    stall); it starts well from ``|phi| = pi/2``, the paper's Sec. 4.1 heading.
    """
    yaw = (S.v1 - S.v2) / (2 * S.b)
    v = (S.v1 + S.v2) / 2
    acc = k_P**2 * (phi_P - S.phi) - 2 * k_P * yaw
    diff = S.I * acc / S.b
    total = -2 * S.m * k_P * v
    done = sp.Piecewise((1, sp.And(sp.Abs(phi_P - S.phi) < sp.Rational(1, 50),
                                   sp.Abs(yaw) < k_P / 50)), (0, True))
    return sp.Matrix([done, (total + diff) / 2, (total - diff) / 2])


def terminal_phase() -> sp.Matrix:
    """The terminal phase: ``[enter, F1, F2]``.

    ``enter = 1`` when ``|phi| < phi_T`` and ``sqrt(x0^2 + y0^2) < p_T`` (the runtime
    latches it). Its law parks the robot on its own line: ``F_i = -(m/2) (k_T^2 z2 +
    2 k_T v_i)`` with ``z2 = x0 cos phi + y0 sin phi`` (Eq. 12): equal position terms on
    both wheels (no yaw torque from them), each wheel damping its own speed, so with Eq. 11
    at small speeds ``z2`` obeys ``z2'' + 2 k_T z2' + k_T^2 z2 = 0`` (critically damped).
    It exists because the sigma-process divides by ``z3 = phi``: with a measured heading
    and speeds whose noise is comparable to ``phi`` near the goal, the law's
    ``x3 = z1/z3`` and ``x4 = z4/z3`` lose their sign and the robot overshoots.
    """
    from derive import z_coordinates as zc

    z2 = zc.z_of_state_eq12()[1]
    enter = sp.Piecewise((1, sp.And(sp.Abs(S.phi) < phi_T,
                                    sp.sqrt(S.x0**2 + S.y0**2) < p_T)), (0, True))
    return sp.Matrix([enter, -S.m / 2 * (k_T**2 * z2 + 2 * k_T * S.v1),
                      -S.m / 2 * (k_T**2 * z2 + 2 * k_T * S.v2)])


# --- a discrete-time correction of the turning observer (Eqs. 68-70, 73) ------------------

T_c = _sym("T_c", "s", "T_c", "control sample period", positive=True)
zeta_m = _sym("zeta_m", "rad/s", r"\zeta_m", "measured zeta (Eq. 68) at this sample")


@cache
def observer_discrete() -> sp.Matrix:
    """Eqs. 68-70, 73 for a sampled ``zeta``: ``[zeta_hat+, V_f+, V]``.

    The continuous observer's injection ``V = -N sgn(zeta - zeta_hat)`` needs ``zeta`` at
    every instant; sampled, ``zeta`` is a staircase and the switching turns each step into
    a burst of ``+-N`` that the filter passes. Its discrete equivalent: over one sample with
    the torques held, Eq. 68 gives ``zeta_{k+1} = zeta_k + T_c zeta_rate(tau_k, F3_avg)``,
    so the injection that lands the estimate on the new measurement is the ``V`` solving
    ``zeta_hat + T_c zeta_rate(tau, V) = zeta_m`` (the equivalent injection of Eq. 72 in
    one step), saturated at ``+-N`` as Eq. 70 is; then ``zeta_hat+`` follows Eq. 69 with that
    ``V`` and the filter (Eq. 73) is discretised by backward Euler.
    """
    from derive import observer

    V = sp.Symbol("V_obs", real=True)
    rate = observer.observer_rate_eq69(V)
    v_eq = sp.solve(sp.Eq(S.zeta_hat + T_c * rate, zeta_m), V)
    assert len(v_eq) == 1
    v_sat = sp.Min(sp.Max(v_eq[0], -S.N_obs), S.N_obs)
    zh = S.zeta_hat + T_c * rate.subs(V, v_sat)
    vf = S.V_f + T_c / (S.T_f + T_c) * (v_sat - S.V_f)
    return sp.Matrix([zh, vf, v_sat])


# --- (1c) sensors ----------------------------------------------------------------------------


def floor_closed(x: sp.Expr) -> sp.Expr:
    """``floor(x)`` in the translator's closed table: ``x - frac(x)``.

    ``frac(x) = (atan2(-sin 2 pi x, -cos 2 pi x) + pi) / (2 pi)`` (``atan2`` of the phase
    rotated by ``pi`` lands in ``(-pi, pi]``, i.e. ``frac`` in ``[0, 1)``). Exact to the
    rounding of ``sin``/``cos`` of ``2 pi x``: ~1e-16 |x| counts.
    """
    ph = 2 * sp.pi * x
    return x - (sp.atan2(-sp.sin(ph), -sp.cos(ph)) + sp.pi) / (2 * sp.pi)


def encoder(theta: sp.Expr, q_prev: sp.Expr) -> sp.Matrix:
    """Wheel encoder: ``[q, w_hat]``, the quantised angle and the speed by differencing.

    ``q = (2 pi / cpr) floor(theta cpr / (2 pi))``, ``w_hat = (q - q_prev) / Ts``.
    """
    q = 2 * sp.pi / cpr * floor_closed(theta * cpr / (2 * sp.pi))
    return sp.Matrix([q, (q - q_prev) / Ts])


@cache
def point_acceleration_body() -> sp.Matrix:
    """Body-frame acceleration of the point ``(mx, my)`` of the robot (from ``P_o``).

    Its body velocity ``v_P`` follows from :func:`derive.model.point_velocity_body` with
    Eqs. 3-5 inverted (``world_velocity_of_com``); in the rotating frame
    ``a_P = d v_P/dt + phi' e_z x v_P``, ``d/dt`` through ``eta', v1, v2`` by the chain
    rule with the derivatives of Eq. 11 left as ``eta'', v1', v2'``.
    """
    off = (model.OFFSETS["P_o"][0] + mx, my)
    vel = model.point_velocity_body(off)
    wc = model.world_velocity_of_com()
    vel = sp.simplify(vel.subs({S.x_c_dot: wc[0], S.y_c_dot: wc[1], S.phi_dot: wc[2]}))
    w = wc[2]
    dvel = vel.jacobian(model.VEL) * model.VEL_DOT
    acc = sp.Matrix([dvel[0] - w * vel[1], dvel[1] + w * vel[0]])
    return acc.applyfunc(sp.expand)


@cache
def imu() -> sp.Matrix:
    """IMU on the full plant: ``[gyro, acc_x, acc_y]`` (body frame, specific force).

    Gyro: ``phi' + b_g + sig_g n_g`` (``phi' = (v1 - v2)/(2 b)``, Eqs. 3-5). Accelerometer:
    :func:`point_acceleration_body` with ``eta'', v1', v2'`` from Eq. 11 on the full plant's
    forces (Eqs. 2, 6), plus bias and ``sig_a n``; planar motion, so gravity (along body
    ``z``) does not enter the two horizontal axes.
    """
    acc = point_acceleration_body()
    forces = model.full_plant_forces()
    dots = model.local_accelerations(sp.Matrix([forces[2], forces[0], forces[1]]))
    sub = dict(zip(list(model.VEL_DOT), list(dots), strict=True))
    acc = acc.xreplace(sub)
    yaw = model.world_velocity_of_com()[2]
    return sp.Matrix([yaw + b_g + sig_g * n_g, acc[0] + b_ax + sig_a * n_ax,
                      acc[1] + b_ay + sig_a * n_ay])


def mocap() -> sp.Matrix:
    """Motion capture of ``P_o``: ``[x0 + sig_p n_px, y0 + sig_p n_py, phi + sig_h n_ph]``."""
    return sp.Matrix([S.x0 + sig_p * n_px, S.y0 + sig_p * n_py, S.phi + sig_h * n_ph])


# --- emission --------------------------------------------------------------------------------


def emit_specs() -> list[FunctionSpec]:
    """The robot-world functions emitted into ``generated/``."""
    tyre = port("p", [S.K1x, S.K2x, S.K3x, S.K4x, S.K1y, S.K2y, S.K3y, S.K4y])
    ps = port("p_servo", list(P_SERVO))
    s1 = servo_law(w_cmd1, w_meas1, i_w1, tau_a1)
    s2 = servo_law(w_cmd2, w_meas2, i_w2, tau_a2)
    e1, e2 = encoder(th1, q1_prev), encoder(th2, q2_prev)
    xf = port("x", list(S.X_FULL))
    return [
        FunctionSpec("robot_traction", (tyre,),
                     (port("slopes", traction_slopes(), ["alpha", "beta"], ["N", "N"]),),
                     ("6", "8"), traction_slopes,
                     notes="ours: Eq. 8 coefficients from Eq. 6's slopes at zero slip"),
        FunctionSpec("robot_servo",
                     (port("w_cmd", [w_cmd1, w_cmd2]), port("w_meas", [w_meas1, w_meas2]),
                      port("xs", [i_w1, i_w2, tau_a1, tau_a2]), ps),
                     (port("tau", [s1[0], s2[0]], ["tau1", "tau2"], ["N*m", "N*m"]),
                      port("xs_next", [s1[1], s2[1], s1[0], s2[0]],
                           ["i_w1", "i_w2", "tau_a1", "tau_a2"], ["1", "1", "N*m", "N*m"])),
                     (), servo_law,
                     notes="ours: discrete PI at period Ts, conditional-integration "
                           "anti-windup, saturation, backward-Euler motor lag",
                     domain=(("T_m", 0.0, 0.05), ("Ts", 1e-4, 1e-2))),
        FunctionSpec("robot_torque",
                     (port("tau_cmd", [S.tau1, S.tau2]), port("tau_prev", [tau_a1, tau_a2]),
                      port("p", [tau_max, T_m, Ts])),
                     (port("tau", [torque_limit(S.tau1, tau_a1), torque_limit(S.tau2, tau_a2)],
                           ["tau1", "tau2"], ["N*m", "N*m"]),),
                     (), torque_limit, notes="ours: torque saturation and motor lag",
                     domain=(("T_m", 0.0, 0.05), ("Ts", 1e-4, 1e-2))),
        FunctionSpec("robot_force_torque",
                     (port("x", list(S.X_DESIGN)), port("F_cmd", [F1c, F2c]),
                      port("p", list(S.P_DESIGN))),
                     (port("tau", force_torque(), ["tau1", "tau2"], ["N*m", "N*m"]),),
                     ("1b", "8", "11"), force_torque,
                     notes="ours: the regulation law's forces as motor torques (cascade)",
                     domain=(("v1", 0.1, 2.0), ("v2", 0.1, 2.0), ("eps_v", 1e-3, 1e-1))),
        FunctionSpec("robot_lateral_qs",
                     (port("x", list(S.X_DESIGN)), port("F_cmd", [F1c, F2c]),
                      port("p", list(S.P_DESIGN))),
                     (port("eta_dot", [lateral_quasi_steady()], ["eta_dot_qs"], ["m/s"]),),
                     ("8", "11"), lateral_quasi_steady,
                     notes="ours: the slow manifold of the lateral mode, fed to the law"),
        FunctionSpec("robot_premanoeuvre",
                     (port("x", list(S.X_DESIGN)), port("p", [phi_P, k_P, S.m, S.I, S.b])),
                     (port("pre", premanoeuvre(), ["done", "F1", "F2"], ["1", "N", "N"]),),
                     ("1a", "3", "4"), premanoeuvre,
                     notes="ours: turn in place before the sigma-process from small headings"),
        FunctionSpec("robot_terminal",
                     (port("x", list(S.X_DESIGN)), port("p", [phi_T, p_T, k_T, S.m])),
                     (port("terminal", terminal_phase(), ["enter", "F1", "F2"],
                           ["1", "N", "N"]),),
                     (), terminal_phase,
                     notes="ours: latch condition and parking law near the goal"),
        FunctionSpec("robot_observer",
                     (port("zeta_m", [zeta_m]), port("xo", [S.zeta_hat, S.V_f]),
                      port("u", [S.tau1, S.tau2]), port("p", list(S.P_FULL)),
                      port("p_obs", [S.N_obs, S.T_f, T_c])),
                     (port("xo_next", observer_discrete(), ["zeta_hat", "F3_hat", "V"],
                           ["rad/s", "N", "N"]),),
                     ("68", "69", "70", "72", "73"), observer_discrete,
                     notes="ours: one-step equivalent injection, saturated at N"),
        FunctionSpec("robot_servo_margins",
                     (port("p", [kp_w, ki_w, Ts, J_w]),),
                     (port("margins", servo_stability_margins(),
                           ["jury_1", "jury_2", "jury_3", "jury_4"], ["1"] * 4),),
                     (), servo_stability_margins,
                     notes="ours: all > 0 iff the sampled servo loop is stable for inertia J"),
        FunctionSpec("robot_encoder",
                     (port("th", [th1, th2]), port("q_prev", [q1_prev, q2_prev]),
                      port("p", [cpr, Ts])),
                     (port("q", [e1[0], e2[0]], ["q1", "q2"], ["rad", "rad"]),
                      port("w_hat", [e1[1], e2[1]], ["w_hat1", "w_hat2"], ["rad/s", "rad/s"])),
                     (), encoder, notes="ours: quantised angle, speed by differencing",
                     domain=(("cpr", 64.0, 8192.0), ("Ts", 1e-4, 1e-2))),
        FunctionSpec("robot_imu",
                     (xf, port("u", [S.tau1, S.tau2]), port("p", list(S.P_FULL)),
                      port("p_imu", list(P_IMU)), port("n", [n_g, n_ax, n_ay])),
                     (port("imu", imu(), ["gyro", "acc_x", "acc_y"],
                           ["rad/s", "m/s^2", "m/s^2"]),),
                     ("3", "4", "5", "6", "11"), imu,
                     notes="ours: gyro and accelerometer (specific force at (mx, my))",
                     domain=(("v1", 0.5, 3.0), ("v2", 0.5, 3.0), ("eps_v", 1e-3, 1e-1))),
        FunctionSpec("robot_mocap",
                     (port("x", [S.x0, S.y0, S.phi]), port("p", [sig_p, sig_h]),
                      port("n", [n_px, n_py, n_ph])),
                     (port("pose", mocap(), ["x0_m", "y0_m", "phi_m"], ["m", "m", "rad"]),),
                     (), mocap, notes="ours: motion capture of P_o with white noise"),
    ]
