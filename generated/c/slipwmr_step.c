#include "slipwmr_step.h"
/* slipwmr_step.c: the turning loop's step API (see slipwmr_step.h). Written by
 * `make derive` (derive/c_step.py). Do NOT modify by hand. */

static int call_plant(const casadi_real *z, const casadi_real *u, const casadi_real *p,
    const casadi_real *gains, casadi_real *out, slipwmr_turning_work *wk) {
  (void)gains;
  wk->arg[0] = z;
  wk->arg[1] = u;
  wk->arg[2] = p;
  wk->res[0] = out;
  return model_full_rhs(wk->arg, wk->res, wk->iw, wk->w, 0);
}

static int call_dynamics(const casadi_real *z, const casadi_real *u,
    const casadi_real *p, const casadi_real *gains, casadi_real *out,
    slipwmr_turning_work *wk) {
  wk->arg[0] = z;
  wk->arg[1] = z + SLIPWMR_TURNING_NX;
  wk->arg[2] = u;
  wk->arg[3] = p;
  wk->arg[4] = gains;
  wk->res[0] = out;
  return turning_controller_dynamics(wk->arg, wk->res, wk->iw, wk->w, 0);
}

int slipwmr_turning_work_check(void) {
  casadi_int a, r, i, w;
  if (model_full_rhs_work(&a, &r, &i, &w) || a > SLIPWMR_TURNING_SZ_ARG || r > SLIPWMR_TURNING_SZ_RES
      || i > SLIPWMR_TURNING_SZ_IW || w > SLIPWMR_TURNING_SZ_W) return 1;
  if (turning_controller_work(&a, &r, &i, &w) || a > SLIPWMR_TURNING_SZ_ARG || r > SLIPWMR_TURNING_SZ_RES
      || i > SLIPWMR_TURNING_SZ_IW || w > SLIPWMR_TURNING_SZ_W) return 1;
  if (turning_controller_dynamics_work(&a, &r, &i, &w) || a > SLIPWMR_TURNING_SZ_ARG || r > SLIPWMR_TURNING_SZ_RES
      || i > SLIPWMR_TURNING_SZ_IW || w > SLIPWMR_TURNING_SZ_W) return 1;
  return 0;
}

int slipwmr_turning_control(const casadi_real *z, const casadi_real *p,
    const casadi_real *gains, casadi_real *u, slipwmr_turning_work *wk) {
  wk->arg[0] = z;
  wk->arg[1] = z + SLIPWMR_TURNING_NX;
  wk->arg[2] = p;
  wk->arg[3] = gains;
  wk->res[0] = u;
  return turning_controller(wk->arg, wk->res, wk->iw, wk->w, 0);
}

int slipwmr_turning_rhs(const casadi_real *z, const casadi_real *u,
    const casadi_real *p, const casadi_real *gains, casadi_real *zdot,
    slipwmr_turning_work *wk) {
  if (call_plant(z, u, p, gains, zdot, wk)) return 1;
  return call_dynamics(z, u, p, gains, zdot + SLIPWMR_TURNING_NX, wk);
}

int slipwmr_turning_step(const casadi_real *x, const casadi_real *xc,
    const casadi_real *p, const casadi_real *gains, casadi_real dt, int substeps,
    casadi_real *x_next, casadi_real *xc_next, casadi_real *u,
    slipwmr_turning_work *wk) {
  casadi_real *z = wk->z, *zt = wk->zt;
  casadi_real *k1 = wk->k1, *k2 = wk->k2, *k3 = wk->k3, *k4 = wk->k4;
  casadi_real h, h2, h6;
  int s, i;
  if (!(dt > 0) || substeps < 1) return 2;
  for (i = 0; i < SLIPWMR_TURNING_NX; ++i) z[i] = x[i];
  for (i = 0; i < SLIPWMR_TURNING_NXC; ++i) z[SLIPWMR_TURNING_NX + i] = xc[i];
  if (slipwmr_turning_control(z, p, gains, u, wk)) return 1;
  /* the engine's order of operations (slipwmr.engine.ClosedLoop.kernels) */
  h = dt / substeps;
  h2 = h / 2;
  h6 = h / 6;
  for (s = 0; s < substeps; ++s) {
    if (slipwmr_turning_rhs(z, u, p, gains, k1, wk)) return 1;
    for (i = 0; i < SLIPWMR_TURNING_NZ; ++i) zt[i] = z[i] + h2 * k1[i];
    if (slipwmr_turning_rhs(zt, u, p, gains, k2, wk)) return 1;
    for (i = 0; i < SLIPWMR_TURNING_NZ; ++i) zt[i] = z[i] + h2 * k2[i];
    if (slipwmr_turning_rhs(zt, u, p, gains, k3, wk)) return 1;
    for (i = 0; i < SLIPWMR_TURNING_NZ; ++i) zt[i] = z[i] + h * k3[i];
    if (slipwmr_turning_rhs(zt, u, p, gains, k4, wk)) return 1;
    for (i = 0; i < SLIPWMR_TURNING_NZ; ++i)
      z[i] = z[i] + h6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
  }
  for (i = 0; i < SLIPWMR_TURNING_NX; ++i) x_next[i] = z[i];
  for (i = 0; i < SLIPWMR_TURNING_NXC; ++i) xc_next[i] = z[SLIPWMR_TURNING_NX + i];
  return 0;
}
