"""Regulation and turning, each assembled from robot-world blocks.

Every block is built from emitted functions (``model_full_rhs``, ``robot_servo``,
``robot_encoder``, ``robot_imu``, ``robot_mocap``, ``robot_torque``,
``regulation_control_<law>``, ``turning_controller``, ...). The builders are public, so a
user can build the default blocks, replace one, and call
:func:`slipwmr.world.blocks.assemble` (README: "swap a block").
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from slipwmr import generated as gen
from slipwmr.errors import InvalidParameterError
from slipwmr.params import LinearTraction, RobotParams
from slipwmr.world.blocks import Block
from slipwmr.world.params import World

X_LABELS: tuple[str, ...] = ("x0", "y0", "phi", "eta_dot", "v1", "v2", "th1_dot", "th2_dot",
                             "th1", "th2")
X_UNITS: tuple[str, ...] = ("m", "m", "1", "m/s", "m/s", "m/s", "1/s", "1/s", "1", "1")
Y_LABELS: tuple[str, ...] = ("x0_m", "y0_m", "phi_m", "eta_dot_m", "v1_m", "v2_m", "w_hat1",
                             "w_hat2", "gyro", "acc_x", "acc_y")
Y_UNITS: tuple[str, ...] = ("m", "m", "1", "m/s", "m/s", "m/s", "1/s", "1/s", "1/s", "m/s^2",
                            "m/s^2")
NOISE_LABELS: tuple[str, ...] = ("n_g", "n_ax", "n_ay", "n_px", "n_py", "n_ph", "n_eta",
                                 "n_v1", "n_v2")


def _vec(name: str, port: str, values: Mapping[str, float]) -> NDArray[np.float64]:
    labels = gen.describe(name).input(port).labels
    missing = [k for k in labels if k not in values]
    if missing:
        raise InvalidParameterError(f"{name}.{port}: no value for {missing}")
    return np.array([float(values[k]) for k in labels])



# --- plant -------------------------------------------------------------------------------


def full_plant(p_full: Mapping[str, float], with_forces: bool = True) -> Block:
    """The full plant (Eqs. 1b, 2, 6, 10, 11; ``model_full_rhs``) plus the wheel angles.

    State ``[x0, y0, phi, eta', v1, v2, th1', th2', th1, th2]`` (the angles feed the
    encoders); input the applied torques; signals the tyre forces and slips (unless
    ``with_forces`` is false: the turning law's own signals carry them).
    """
    rhs, forces = gen.load("model_full_rhs"), gen.load("model_full_forces")
    x, u = ca.SX.sym("x", 10), ca.SX.sym("u", 2)
    p = ca.SX.sym("p_plant", rhs.numel_in(2))
    fn = ca.Function("plant", [x, u, p], [ca.vertcat(rhs(x[:8], u, p), x[6], x[7])],
                     ["x", "u", "p_plant"], ["xdot"])
    sig = ca.Function("plant_sig", [x, p], [forces(x[:8], p)], ["x", "p_plant"], ["forces"])
    fport = gen.describe("model_full_forces").output("forces")
    return Block("plant", fn, _vec("model_full_rhs", "p", p_full), state_labels=X_LABELS,
                 state_units=X_UNITS, out_labels=X_LABELS, out_units=X_UNITS,
                 signals=sig if with_forces else None,
                 signal_labels=tuple(fport.labels) if with_forces else (),
                 signal_units=tuple(fport.units) if with_forces else (),
                 doc="full slip plant (Magic Formula tyres, wheel spin) + wheel angles")


# --- sensors -----------------------------------------------------------------------------


def robot_sensors(world: World, p_full: Mapping[str, float], n_mocap: int,
                  x_start: NDArray[np.float64]) -> Block:
    """Encoders, IMU, motion capture, and the true slip velocities with noise.

    Per tick: encoder angles quantised and differenced (``robot_encoder``), IMU at the
    tick (``robot_imu``, with the torques applied in the previous tick), motion capture
    every ``n_mocap`` ticks and held in between (``robot_mocap``), and ``eta', v1, v2`` =
    TRUE values + ``velocity_noise`` white noise (no sensor measures them).
    """
    s, a = world.sensors, world.actuators
    enc, imu, moc = gen.load("robot_encoder"), gen.load("robot_imu"), gen.load("robot_mocap")
    npf = gen.load("model_full_rhs").numel_in(2)
    x, xs = ca.SX.sym("x", 10), ca.SX.sym("xs", 6)
    up, w = ca.SX.sym("u_prev", 2), ca.SX.sym("n", len(NOISE_LABELS))
    p = ca.SX.sym("p_sens", 14 + npf)
    cpr, ts, sig_p, sig_h, mx, my, b_g, sig_g, b_ax, b_ay, sig_a, sig_v, n_m, sig_l = (
        p[i] for i in range(14))
    pf = p[14:]
    q, w_hat = enc(x[8:10], xs[0:2], ca.vertcat(cpr, ts))
    reading = imu(x[:8], up, pf, ca.vertcat(mx, my, b_g, sig_g, b_ax, b_ay, sig_a), w[0:3])
    take = xs[2] < 0.5
    pose = ca.if_else(take, moc(x[0:3], ca.vertcat(sig_p, sig_h), w[3:6]), xs[3:6])
    count = ca.if_else(xs[2] + 1 >= n_m - 0.5, 0, xs[2] + 1)
    eta = x[3] if s.lateral_source == "truth" else ca.SX(0)  # "model": the law replaces it
    vel = ca.vertcat(eta, x[4:6]) + ca.vertcat(sig_l, sig_v, sig_v) * w[6:9]
    y = ca.vertcat(pose, vel, w_hat, reading)
    fn = ca.Function("sensors", [x, xs, up, w, p], [y, ca.vertcat(q, count, pose)],
                     ["x", "xs", "u_prev", "n", "p_sens"], ["y", "xs_next"])
    lat_noise = s.lateral_noise if s.lateral_source == "truth" else 0.0
    pv = np.array([s.encoder_cpr, a.ts, s.mocap_pos_noise, s.mocap_heading_noise, s.imu_x,
                   s.imu_y, s.gyro_bias, s.gyro_noise, s.acc_bias, s.acc_bias, s.acc_noise,
                   s.velocity_noise, n_mocap, lat_noise, *_vec("model_full_rhs", "p", p_full)])
    # the encoders' previous reading as if the wheels had turned at their start speed
    th_prev = x_start[8:10] - x_start[6:8] * a.ts
    q_prev = np.asarray(enc(th_prev, [0.0, 0.0], [s.encoder_cpr, a.ts])[0]).ravel()
    xs0 = np.array([*q_prev, 0.0, *x_start[0:3]])
    sources = {
        "x0, y0, phi": f"motion capture at {s.mocap_rate_hz:g} Hz (noise {s.mocap_pos_noise:g} m,"
                       f" {s.mocap_heading_noise:g} rad), held between frames",
        "v1, v2": f"TRUE plant state + white noise {s.velocity_noise:g} m/s per tick (no "
                  "sensor measures the wheel-centre speeds; no estimator yet)",
        "eta_dot": {"zero": "assumed 0 by the controller (no sensor measures it)",
                    "model": "the controller model's slow manifold (robot_lateral_qs) at the "
                             "measured v1, v2 and the last force command (no sensor measures "
                             "it)",
                    "truth": f"TRUE plant state + white noise {s.lateral_noise:g} m/s per "
                             "tick"}[s.lateral_source],
        "th1_dot, th2_dot": f"wheel encoders, {s.encoder_cpr:g} counts/rev, differenced at "
                            f"{a.servo_rate_hz:g} Hz",
        "gyro, acc_x, acc_y": "IMU at the servo tick (recorded; no law reads it until an "
                              "estimator exists)",
    }
    return Block("sensors", fn, pv, xs0, ("q1_prev", "q2_prev", "mocap_count", "x0_held",
                                          "y0_held", "phi_held"),
                 ("1", "1", "1", "m", "m", "1"), Y_LABELS, Y_UNITS, NOISE_LABELS,
                 sources=sources, doc="encoders, IMU, motion capture, noisy true velocities")


def pass_through_estimator() -> Block:
    """``xhat = [x0_m, y0_m, phi_m, eta'_m, v1_m, v2_m, w_hat1, w_hat2]`` (X_FULL order)."""
    y = ca.SX.sym("y", len(Y_LABELS))
    fn = ca.Function("estimator", [y], [y[0:8]], ["y"], ["xhat"])
    return Block("estimator", fn, doc="pass-through: each quantity from its sensor")


# --- controllers -------------------------------------------------------------------------


def _hold(run: Any, new: Any, hold: Any, buf: Any, delay: int) -> tuple[Any, Any]:
    """ZOH with an optional one-sample delay: (applied command, next buffer)."""
    if delay:
        return ca.if_else(run, buf, hold), ca.if_else(run, new, buf)
    return ca.if_else(run, new, hold), buf


#: the emitted law of each regulation law name (named in full, so ``slipwmr describe --eq``
#: finds the uses; ``phased`` is the ideal world's phased corrected law)
REGULATION_LAWS: dict[str, str] = {"corrected": "regulation_control_corrected",
                                   "derived": "regulation_control_derived",
                                   "paper": "regulation_control_paper",
                                   "phased": "regulation_control_phased",
                                   "baseline": "regulation_baseline"}
#: the emitted controller of each turning controller name
TURNING_CONTROLLERS: dict[str, str] = {"esc": "turning_controller",
                                       "eq66_printed": "turning_controller_eq66_printed",
                                       "pure_rolling": "turning_pure_rolling"}


def regulation_controller(law: str, p_design: Mapping[str, float], gains: Mapping[str, float],
                          n_control: int, delay: int) -> Block:
    """The emitted law of ``law`` (:data:`REGULATION_LAWS`, the pure-rolling ``baseline``
    included) sampled every ``n_control`` ticks, ZOH, optional delay.

    State ``[count, w_cmd1, w_cmd2, buf1, buf2]``; output the applied wheel-speed commands.
    ``gains`` fill the law's gains port (``gains``, or the baseline's ``gains_b``).
    """
    name = REGULATION_LAWS[law]
    ctl = gen.load(name)
    gains_port, diag_port = ctl.name_in(2), ctl.name_out(1)
    npd, ng = ctl.numel_in(1), ctl.numel_in(2)
    xhat, xk = ca.SX.sym("xhat", 8), ca.SX.sym("xk", 5)
    p = ca.SX.sym("p_ctl", npd + ng + 1)
    th, diag = ctl(xhat[:6], p[:npd], p[npd:npd + ng])
    run = xk[0] < 0.5
    out, buf = _hold(run, th, xk[1:3], xk[3:5], delay)
    count = ca.if_else(xk[0] + 1 >= p[npd + ng] - 0.5, 0, xk[0] + 1)
    fn = ca.Function("controller", [xhat, xk, p], [out, ca.vertcat(count, out, buf)],
                     ["xhat", "xk", "p_ctl"], ["cmd", "xk_next"])
    sig = ca.Function("controller_sig", [xhat, p], [diag], ["xhat", "p_ctl"], ["diag"])
    dport = gen.describe(name).output(diag_port)
    pv = np.array([*_vec(name, "p", p_design), *_vec(name, gains_port, gains), n_control])
    return Block("controller", fn, pv, np.zeros(5),
                 ("ctl_count", "w_cmd1", "w_cmd2", "w_buf1", "w_buf2"),
                 ("1", "rad/s", "rad/s", "rad/s", "rad/s"), ("w_ref1", "w_ref2"),
                 ("rad/s", "rad/s"), signals=sig, signal_labels=tuple(dport.labels),
                 signal_units=tuple(dport.units),
                 doc="pure-rolling baseline, sampled" if law == "baseline" else
                 f"{law} law, sampled")


def regulation_force_controller(law: str, p_design: Mapping[str, float],
                                gains: Mapping[str, float], n_control: int, delay: int,
                                terminal: tuple[int, float, float, float],
                                lateral_model: bool = True, t_control: float = 0.01,
                                pre: tuple[float, float, float] = (0.0, 0.0, 1.0)) -> Block:
    """The law's FORCE commands (``F1_cmd, F2_cmd`` of ``regulation_control_<law>``), sampled.

    With ``terminal = (on, heading, distance, rate)`` the block latches into the terminal
    phase (``robot_terminal``) the first sample the measured pose is inside the box and
    from then on asks for the braking forces. With ``lateral_model`` the law is fed the
    lateral slip speed of the slow manifold (``robot_lateral_qs`` at the measured ``v1, v2``
    and the last force command) instead of the sensors' ``eta_dot``. With
    ``pre = (active, target, rate)``, ``active = 1`` starts with the pre-manoeuvre
    (``robot_premanoeuvre``: turn in place to ``target``) until it reports done.
    State ``[count, F1, F2, buf1, buf2, latched, pre_active, pre_target, clocks...]``.
    """
    name = REGULATION_LAWS[law]  # "phased": the ideal world's phased corrected law
    ctl, term = gen.load(name), gen.load("robot_terminal")
    phased = "xc" in ctl.name_in()  # the phased corrected law: its clocks join xk
    nxc = ctl.numel_in("xc") if phased else 0
    npd, ng = ctl.numel_in("p"), ctl.numel_in("gains")
    labels = list(gen.describe(name).output("diag").labels)
    i1, i2 = labels.index("F1_cmd"), labels.index("F2_cmd")
    xhat, xk = ca.SX.sym("xhat", 8), ca.SX.sym("xk", 8 + nxc)
    p = ca.SX.sym("p_ctl", npd + ng + 7)
    pd, g = p[:npd], p[npd:npd + ng]
    n_c, on, ph_t, p_t, k_t, t_c, k_pre = (p[npd + ng + i] for i in range(7))
    x6 = xhat[:6]
    if lateral_model:
        eta = gen.load("robot_lateral_qs")(x6, xk[1:3], pd)
        x6 = ca.vertcat(xhat[0:3], eta, xhat[4:6])
    clocks = xk[8:8 + nxc]
    if phased:
        res = ctl(x=x6, xc=clocks, p=pd, gains=g)
        diag = res["diag"]
        clocks_next = ca.if_else(xk[0] < 0.5, clocks + t_c * res["xc_dot"], clocks)
    else:
        _, diag = ctl(x6, pd, g)
        clocks_next = clocks
    pl = list(gen.describe(name).input("p").labels)
    m, inertia, b = pd[pl.index("m")], pd[pl.index("I")], pd[pl.index("b")]
    tout = term(x6, ca.vertcat(ph_t, p_t, k_t, m))
    pout = gen.load("robot_premanoeuvre")(x6, ca.vertcat(xk[7], k_pre, m, inertia, b))
    run = xk[0] < 0.5
    pre_on = xk[6] > 0.5
    pre_next = ca.if_else(ca.logic_and(run, pout[0] > 0.5), 0, xk[6])
    latched = ca.logic_or(xk[5] > 0.5, ca.logic_and(ca.logic_and(run, ca.logic_not(pre_on)),
                                                    ca.logic_and(on > 0.5, tout[0] > 0.5)))
    force = ca.if_else(latched, tout[1:3], ca.if_else(pre_on, pout[1:3],
                                                      ca.vertcat(diag[i1], diag[i2])))
    if phased:
        clocks_next = ca.if_else(pre_on, clocks, clocks_next)
    out, buf = _hold(run, force, xk[1:3], xk[3:5], delay)
    count = ca.if_else(xk[0] + 1 >= n_c - 0.5, 0, xk[0] + 1)
    fn = ca.Function("controller", [xhat, xk, p],
                     [out, ca.vertcat(count, out, buf, ca.if_else(latched, 1, 0), pre_next,
                                      xk[7], clocks_next)],
                     ["xhat", "xk", "p_ctl"], ["cmd", "xk_next"])
    sig = ca.Function("controller_sig", [xhat, xk, p], [diag], ["xhat", "xk", "p_ctl"],
                      ["diag"])
    dport = gen.describe(name).output("diag")
    pv = np.array([*_vec(name, "p", p_design), *_vec(name, "gains", gains), n_control,
                   *terminal, t_control, pre[2]])
    clock_lab = tuple(gen.describe(name).input("xc").labels) if phased else ()
    clock_units = tuple(gen.describe(name).input("xc").units) if phased else ()
    return Block("controller", fn, pv, np.array([0.0] * 6 + [pre[0], pre[1]] + [0.0] * nxc),
                 ("ctl_count", "F_cmd1", "F_cmd2", "F_buf1", "F_buf2", "terminal",
                  "premanoeuvre", "pre_target", *clock_lab),
                 ("1", "N", "N", "N", "N", "1", "1", "1", *clock_units), ("F_ref1", "F_ref2"),
                 ("N", "N"),
                 signals=sig, signal_labels=tuple(dport.labels),
                 signal_units=tuple(dport.units),
                 doc=f"{law} law's force commands, sampled, terminal phase")


def turning_controller(controller: str, p_model: Mapping[str, float], gains: NDArray[np.float64],
                       n_control: int, delay: int, t_control: float, xc0: NDArray[np.float64],
                       euler_substeps: int = 10,
                       gains_pr: NDArray[np.float64] | None = None) -> Block:
    """The turning law sampled every ``n_control`` ticks, with its observer sampled too.

    ``controller = "pure_rolling"`` (the slip-ignorant reference ``turning_pure_rolling``,
    ``gains_pr = [v_r, R_cmd, k_w]``) runs in the same block: its torques replace the ESC
    law's, the observer and the recorded signals (at ``gains``) are the same, as in the
    ideal world's loop of that reference.

    ``turning_controller`` gives the torques from the measured state and the controller
    states ``[s_int, zeta_hat, F3_hat]``. ``euler_substeps = 0`` (default): the observer
    is the discrete-time correction ``robot_observer`` (one-step equivalent injection,
    saturated at ``N``), updated with each new measurement before the law runs; ``> 0``:
    the continuous observer by that many forward-Euler steps per sample on the held
    measurements (measured to fail: the held ``zeta`` turns the switching into bursts).
    State ``[count, tau1, tau2, buf1, buf2, xc]``.
    """
    reference = controller == "pure_rolling"
    if reference != (gains_pr is not None):
        raise InvalidParameterError("gains_pr [v_r, R_cmd, k_w] is given with, and only "
                                    "with, controller 'pure_rolling'")
    law = gen.load(TURNING_CONTROLLERS[controller])
    ctl = gen.load(TURNING_CONTROLLERS["esc"]) if reference else law
    dyn = gen.load("turning_controller_dynamics")
    npf, ng = ctl.numel_in(2), ctl.numel_in(3)
    npr = law.numel_in(2) if reference else 0
    xhat, xk = ca.SX.sym("xhat", 8), ca.SX.sym("xk", 8)
    p = ca.SX.sym("p_ctl", npf + ng + 1 + npr)
    pm, g, n_c = p[:npf], p[npf:npf + ng], p[npf + ng]

    def torques(xh: Any, xc_: Any) -> Any:
        return law(xh, pm, p[npf + ng + 1:]) if reference else law(xh, xc_, pm, g)

    xc = xk[5:8]
    run = xk[0] < 0.5
    if euler_substeps > 0:
        tau = torques(xhat, xc)
        h = t_control / euler_substeps
        xc_new = xc
        for _ in range(euler_substeps):
            xc_new = xc_new + h * dyn(xhat, xc_new, tau, pm, g)
    else:  # the discrete-time observer (robot_observer), then the law on its estimate
        zeta_m = gen.load("observer_zeta")(xhat, pm)
        gl = list(gen.describe("turning_controller").input("gains").labels)
        pobs = ca.vertcat(g[gl.index("N_obs")], g[gl.index("T_f")], t_control)
        obs = gen.load("robot_observer")(zeta_m, xc[1:3], xk[1:3], pm, pobs)
        s_rate = dyn(xhat, xc, xk[1:3], pm, g)[0]
        xc_new = ca.vertcat(xc[0] + t_control * s_rate, obs[0], obs[1])
        tau = torques(xhat, xc_new)
    out, buf = _hold(run, tau, xk[1:3], xk[3:5], delay)
    xc_next = ca.if_else(run, xc_new, xc)
    count = ca.if_else(xk[0] + 1 >= n_c - 0.5, 0, xk[0] + 1)
    fn = ca.Function("controller", [xhat, xk, p], [out, ca.vertcat(count, out, buf, xc_next)],
                     ["xhat", "xk", "p_ctl"], ["cmd", "xk_next"])
    sigf = gen.load("turning_signals")
    x, u, pp = ca.SX.sym("x", 10), ca.SX.sym("u", 2), ca.SX.sym("p_plant", npf)
    xk2, p2 = ca.SX.sym("xk", 8), ca.SX.sym("p_ctl", npf + ng + 1 + npr)
    sig = ca.Function("controller_sig", [x, xk2, u, pp, p2],
                      [sigf(x[:8], xk2[5:8], u, pp, p2[npf:npf + ng])],
                      ["x", "xk", "u", "p_plant", "p_ctl"], ["sig"])
    sport = gen.describe("turning_signals").output("sig")
    pv = np.array([*_vec("turning_controller", "p", p_model), *gains, n_control,
                   *([] if gains_pr is None else gains_pr)])
    return Block("controller", fn, pv, np.array([0.0, 0.0, 0.0, 0.0, 0.0, *xc0]),
                 ("ctl_count", "tau_cmd1", "tau_cmd2", "tau_buf1", "tau_buf2", "s_int",
                  "zeta_hat", "F3_hat"), ("1", "N*m", "N*m", "N*m", "N*m", "N", "1/s", "N"),
                 ("tau_ref1", "tau_ref2"), ("N*m", "N*m"), signals=sig,
                 signal_labels=tuple(sport.labels), signal_units=tuple(sport.units),
                 doc=f"turning law ({controller}), sampled; states by forward Euler")


# --- actuators ---------------------------------------------------------------------------


#: the actuators' noise inputs (standard normal, one per wheel): the torque disturbance
TORQUE_NOISE_LABELS: tuple[str, ...] = ("n_tau1", "n_tau2")


def wheel_speed_servo(world: World) -> Block:
    """``robot_servo``: PI on the encoder speed, anti-windup, saturation, motor lag; the
    plant receives the torque plus the disturbance (``actuators.torque_noise``)."""
    a = world.actuators
    servo = gen.load("robot_servo")
    cmd, y, xa = ca.SX.sym("cmd", 2), ca.SX.sym("y", len(Y_LABELS)), ca.SX.sym("xa", 4)
    w = ca.SX.sym("w", 2)
    p = ca.SX.sym("p_act", 7)
    tau, xa_next = servo(cmd, y[6:8], xa, p[:6])
    fn = ca.Function("actuators", [cmd, y, xa, w, p], [tau + p[6] * w, xa_next],
                     ["cmd", "y", "xa", "w", "p_act"], ["u", "xa_next"])
    pv = _vec("robot_servo", "p_servo", {"kp_w": a.kp, "ki_w": a.ki, "tau_max": a.tau_max,
                                         "w_max": a.w_max, "T_m": a.motor_lag_s, "Ts": a.ts})
    return Block("actuators", fn, np.append(pv, a.torque_noise), np.zeros(4),
                 ("i_w1", "i_w2", "tau_a1", "tau_a2"),
                 ("1", "1", "N*m", "N*m"), ("tau1", "tau2"), ("N*m", "N*m"),
                 noise_labels=TORQUE_NOISE_LABELS,
                 sources={"servo speed feedback": "wheel encoders"},
                 doc=f"wheel-speed PI servo, saturated, motor lag, torque disturbance "
                     f"{a.torque_noise:g} N m")


def force_drive(world: World, p_design: Mapping[str, float]) -> Block:
    """Force commands -> torques (``robot_force_torque``, on the measured state and the
    controller's model), then saturation and motor lag (``robot_torque``); the plant
    receives the torque plus the disturbance (``actuators.torque_noise``)."""
    a = world.actuators
    ft, f = gen.load("robot_force_torque"), gen.load("robot_torque")
    npd = ft.numel_in(2)
    cmd, y, xa = ca.SX.sym("cmd", 2), ca.SX.sym("y", len(Y_LABELS)), ca.SX.sym("xa", 2)
    w = ca.SX.sym("w", 2)
    p = ca.SX.sym("p_act", 4 + npd)
    tau = f(ft(y[0:6], cmd, p[4:]), xa, p[:3])
    fn = ca.Function("actuators", [cmd, y, xa, w, p], [tau + p[3] * w, tau],
                     ["cmd", "y", "xa", "w", "p_act"], ["u", "xa_next"])
    pv = np.array([*_vec("robot_torque", "p", {"tau_max": a.tau_max, "T_m": a.motor_lag_s,
                                               "Ts": a.ts}), a.torque_noise,
                   *_vec("robot_force_torque", "p", p_design)])
    return Block("actuators", fn, pv, np.zeros(2), ("tau_a1", "tau_a2"), ("N*m", "N*m"),
                 ("tau1", "tau2"), ("N*m", "N*m"), noise_labels=TORQUE_NOISE_LABELS,
                 doc=f"force commands as motor torques (Eq. 1b), saturated, motor lag, torque "
                     f"disturbance {a.torque_noise:g} N m")


def torque_drive(world: World, tau0: NDArray[np.float64] | None = None) -> Block:
    """``robot_torque``: torque commands saturated and lagged; the plant receives the torque
    plus the disturbance (``actuators.torque_noise``)."""
    a = world.actuators
    f = gen.load("robot_torque")
    cmd, y, xa = ca.SX.sym("cmd", 2), ca.SX.sym("y", len(Y_LABELS)), ca.SX.sym("xa", 2)
    w = ca.SX.sym("w", 2)
    p = ca.SX.sym("p_act", 4)
    tau = f(cmd, xa, p[:3])
    fn = ca.Function("actuators", [cmd, y, xa, w, p], [tau + p[3] * w, tau],
                     ["cmd", "y", "xa", "w", "p_act"], ["u", "xa_next"])
    pv = _vec("robot_torque", "p", {"tau_max": a.tau_max, "T_m": a.motor_lag_s, "Ts": a.ts})
    return Block("actuators", fn, np.append(pv, a.torque_noise),
                 np.zeros(2) if tau0 is None else np.asarray(tau0, float),
                 ("tau_a1", "tau_a2"), ("N*m", "N*m"), ("tau1", "tau2"), ("N*m", "N*m"),
                 noise_labels=TORQUE_NOISE_LABELS,
                 doc=f"torque saturation and motor lag, torque disturbance "
                     f"{a.torque_noise:g} N m")


# --- controller model --------------------------------------------------------------------


def controller_model(world: World, robot: RobotParams, tyre_p: Mapping[str, float],
                     eps_v: float) -> dict[str, float]:
    """The law's model parameters: ``[controller_model]`` where given, else the plant's.

    ``alpha, beta`` default to the plant tyre's slopes at zero slip (``robot_traction``).
    """
    slopes = np.asarray(gen.load("robot_traction")(_vec("robot_traction", "p", tyre_p))).ravel()
    base = {"m": robot.m, "I": robot.I, "I_w": robot.I_w, "b": robot.b, "d": robot.d,
            "r": robot.r, "alpha": float(slopes[0]), "beta": float(slopes[1]), "eps_v": eps_v}
    base.update(world.controller_model.given())
    return base


def linear_traction(model: Mapping[str, float]) -> LinearTraction:
    """The controller model's traction as a :class:`LinearTraction` (for the metrics)."""
    return LinearTraction(alpha=model["alpha"], beta=model["beta"], eps_v=model["eps_v"])


def robot_of(model: Mapping[str, float], robot: RobotParams) -> RobotParams:
    """The controller model's geometry and inertia as :class:`RobotParams`."""
    return replace(robot, **{k: model[k] for k in ("m", "I", "I_w", "b", "d", "r")})


def stiff_rate(p_full: Mapping[str, float], tyre_slopes: tuple[float, float]) -> float:
    """Fastest plant rate at rest [1/s]: wheel spin against the tyre, and the lateral slip.

    Wheel: ``alpha r^2 / (eps_v I_w)`` (the tyre's slip damping on the wheel's inertia);
    lateral: ``|2 beta| / eps_v (m d^2 + I)/(m I)``.
    """
    alpha, beta = tyre_slopes
    m, I, Iw, d, r, eps = (p_full[k] for k in ("m", "I", "I_w", "d", "r", "eps_v"))
    wheel = alpha * r**2 / (eps * Iw) + alpha / eps * 2.0 / m
    lat = 2 * abs(beta) / eps * (m * d**2 + I) / (m * I)
    return max(wheel, lat)


def substeps_for(rate: float, ts: float, factor: float = 1.0) -> int:
    """RK4 steps per tick keeping ``h rate <= 2`` (RK4's real limit is 2.78), times ``factor``."""
    return max(1, math.ceil(rate * ts / 2.0 * factor))
