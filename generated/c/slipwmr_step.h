/* slipwmr_step.h: the closed-loop step API of the turning loop, on the CasADi functions
 * of slipwmr_generated.h. Written by `make derive` (derive/c_step.py).
 * Do NOT modify by hand.
 *
 * z = [x; xc]: plant state x (8, model_full_rhs) and controller state xc (3).
 * One control period (slipwmr_turning_step) is what slipwmr.engine.simulate runs:
 *   u = turning_controller(x, xc, p, gains) at the sample, held;
 *   substeps classical RK4 steps of h = dt/substeps of
 *   dz/dt = [model_full_rhs(x, u, p); turning_controller_dynamics(x, xc, u, p, gains)].
 * Fixed memory: one slipwmr_turning_work per caller (static arrays sized from
 * CasADi's *_SZ_* constants); no allocation in a step; x_next may alias x.
 * Every function returns 0 on success, nonzero if a CasADi call failed or an
 * argument is invalid (dt <= 0, substeps < 1).
 *
 * x (plant state):
 *     [0] x0 [m]: axle centre P_o x
 *     [1] y0 [m]: axle centre P_o y
 *     [2] phi [rad]: heading (yaw), counter-clockwise from world x
 *     [3] eta_dot [m/s]: lateral speed of P_o (and of each wheel centre)
 *     [4] v1 [m/s]: longitudinal speed of the wheel 1 centre (Wheel 1 is the right wheel)
 *     [5] v2 [m/s]: longitudinal speed of the wheel 2 centre (wheel 2 is the left wheel; Wheel 1 is the right wheel)
 *     [6] th1_dot [rad/s]: wheel 1 spin rate (Wheel 1 is the right wheel)
 *     [7] th2_dot [rad/s]: wheel 2 spin rate (wheel 2 is the left wheel; Wheel 1 is the right wheel)
 * xc (controller state):
 *     [0] s_int [N]: ESC integral state int_0^t lam e (Eq. 56)
 *     [1] zeta_hat [rad/s]: observer state: estimate of zeta (Eq. 69)
 *     [2] V_f [N]: filtered observer output: estimate of F3 (Eq. 73)
 * u (held input):
 *     [0] tau1 [N*m]: wheel 1 drive torque (Wheel 1 is the right wheel)
 *     [1] tau2 [N*m]: wheel 2 drive torque (wheel 2 is the left wheel; Wheel 1 is the right wheel)
 * p (plant parameters):
 *     [0] m [kg]: robot mass
 *     [1] I [kg*m^2]: robot yaw inertia about P_c (I_rz in Sec. 4.1)
 *     [2] I_w [kg*m^2]: wheel spin inertia about its axle (I_wy in Sec. 4.1)
 *     [3] b [m]: half track: wheel centre to P_o
 *     [4] d [m]: distance P_c ahead of P_o
 *     [5] r [m]: wheel radius
 *     [6] K1x [N]: longitudinal MF peak factor (prop. to mu and load)
 *     [7] K2x [1]: longitudinal MF shape factor
 *     [8] K3x [1]: longitudinal MF stiffness factor
 *     [9] K4x [1]: longitudinal MF curvature factor
 *     [10] K1y [N]: lateral MF peak factor (prop. to mu and load)
 *     [11] K2y [1]: lateral MF shape factor
 *     [12] K3y [1/rad]: lateral MF stiffness factor (per rad)
 *     [13] K4y [1]: lateral MF curvature factor
 *     [14] eps_v [m/s]: speed regularisation: |v| -> sqrt(v^2 + eps_v^2) in slip denominators
 * gains (controller gains):
 *     [0] lam [1/s]: ESC integral gain (Eq. 56)
 *     [1] alpha_esc [N]: period of the switching function (Eq. 59)
 *     [2] gamma [m/s^2]: ESC switching gain delta_A + N (Eq. 59)
 *     [3] F3_ref [N]: upper bound of F3 sought by the ESC (Eq. 53)
 *     [4] v_r [m/s]: desired forward speed (Eq. 64)
 *     [5] k_v [m/s^2]: speed switching gain delta_C + mu (Eq. 66)
 *     [6] N_obs [N]: observer switching gain (Eq. 70), > max|F3|
 *     [7] T_f [s]: observer low-pass time constant (Eq. 73)
 *     [8] F_lim [N]: longitudinal force the tracking law may ask per wheel
 */
#ifndef SLIPWMR_STEP_TURNING_H
#define SLIPWMR_STEP_TURNING_H

#include "slipwmr_generated.h"

#ifdef __cplusplus
extern "C" {
#endif

#ifndef SLIPWMR_MAX
#define SLIPWMR_MAX(a, b) ((a) > (b) ? (a) : (b))
#endif
#define SLIPWMR_TURNING_NX 8
#define SLIPWMR_TURNING_NXC 3
#define SLIPWMR_TURNING_NZ 11
#define SLIPWMR_TURNING_NU 2
#define SLIPWMR_TURNING_NP 15
#define SLIPWMR_TURNING_NGAINS 9
#define SLIPWMR_TURNING_SZ_ARG SLIPWMR_MAX(SLIPWMR_MAX(model_full_rhs_SZ_ARG, turning_controller_SZ_ARG), turning_controller_dynamics_SZ_ARG)
#define SLIPWMR_TURNING_SZ_RES SLIPWMR_MAX(SLIPWMR_MAX(model_full_rhs_SZ_RES, turning_controller_SZ_RES), turning_controller_dynamics_SZ_RES)
#define SLIPWMR_TURNING_SZ_IW SLIPWMR_MAX(SLIPWMR_MAX(SLIPWMR_MAX(model_full_rhs_SZ_IW, turning_controller_SZ_IW), turning_controller_dynamics_SZ_IW), 1)
#define SLIPWMR_TURNING_SZ_W SLIPWMR_MAX(SLIPWMR_MAX(SLIPWMR_MAX(model_full_rhs_SZ_W, turning_controller_SZ_W), turning_controller_dynamics_SZ_W), 1)

/* Work memory of the turning loop: owned by the caller, reused by every step. */
typedef struct {
  const casadi_real *arg[SLIPWMR_TURNING_SZ_ARG];
  casadi_real *res[SLIPWMR_TURNING_SZ_RES];
  casadi_int iw[SLIPWMR_TURNING_SZ_IW];
  casadi_real w[SLIPWMR_TURNING_SZ_W];
  casadi_real z[SLIPWMR_TURNING_NZ], zt[SLIPWMR_TURNING_NZ];
  casadi_real k1[SLIPWMR_TURNING_NZ], k2[SLIPWMR_TURNING_NZ], k3[SLIPWMR_TURNING_NZ], k4[SLIPWMR_TURNING_NZ];
} slipwmr_turning_work;

/* 0 if the static work arrays cover the sizes CasADi's *_work functions report. */
int slipwmr_turning_work_check(void);

/* u = turning_controller(z[0:NX], z[NX:NZ], p, gains): the controller at a sample. */
int slipwmr_turning_control(const casadi_real *z, const casadi_real *p,
    const casadi_real *gains, casadi_real *u, slipwmr_turning_work *wk);

/* zdot = [model_full_rhs; turning_controller_dynamics] at (z, u): the integrated right-hand side. */
int slipwmr_turning_rhs(const casadi_real *z, const casadi_real *u,
    const casadi_real *p, const casadi_real *gains, casadi_real *zdot,
    slipwmr_turning_work *wk);

/* One control period of length dt: the controller at (x, xc), its output u held
 * over substeps RK4 steps; writes x_next, xc_next and u (the input applied). */
int slipwmr_turning_step(const casadi_real *x, const casadi_real *xc,
    const casadi_real *p, const casadi_real *gains, casadi_real dt, int substeps,
    casadi_real *x_next, casadi_real *xc_next, casadi_real *u,
    slipwmr_turning_work *wk);

#ifdef __cplusplus
}
#endif

#endif /* SLIPWMR_STEP_TURNING_H */
