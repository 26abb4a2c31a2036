/* The Sec. 4.2 turning loop in C, with no Python.
 *
 * Full slip plant (model_full_rhs), the paper's corrected turning controller
 * (turning_controller) and its dynamics (ESC integral, observer, filter:
 * turning_controller_dynamics), sampled at 1/dt (1 kHz), the input held over
 * `substeps` RK4 steps: the loop slipwmr.turning.simulate_turn() runs, through the
 * step API of generated/c/slipwmr_step.h. Fixed memory: one static work struct.
 *
 * Usage: turning_loop PARAMS [REPEATS]
 *   PARAMS: a parameter file written by examples/c/write_params.py (sec42.params is
 *   the paper's Sec. 4.2 run: mu = 0.3, 2 m/s, 10 s); REPEATS (default 1) re-runs
 *   the whole loop for timing and reports the best time per control step.
 * Output: the final t, x, xc and u (%.17g) and the time per control step.
 */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "slipwmr_step.h"

#define NX SLIPWMR_TURNING_NX
#define NXC SLIPWMR_TURNING_NXC
#define NU SLIPWMR_TURNING_NU
#define NP SLIPWMR_TURNING_NP
#define NG SLIPWMR_TURNING_NGAINS

static slipwmr_turning_work work; /* all the memory a step uses */

static void skip_comments(FILE *f) {
  int c;
  while ((c = fgetc(f)) != EOF) {
    if (c == '#') {
      while ((c = fgetc(f)) != EOF && c != '\n') {
      }
    } else if (c != ' ' && c != '\n' && c != '\t' && c != '\r') {
      ungetc(c, f);
      return;
    }
  }
}

/* Read "key n v_1 ... v_n"; 0 on success. */
static int read_vec(FILE *f, const char *key, double *v, int n) {
  char k[64];
  int m, i;
  skip_comments(f);
  if (fscanf(f, "%63s %d", k, &m) != 2 || strcmp(k, key) != 0 || m != n) {
    fprintf(stderr, "turning_loop: expected '%s %d ...'\n", key, n);
    return 1;
  }
  for (i = 0; i < n; ++i) {
    if (fscanf(f, "%lf", &v[i]) != 1) {
      fprintf(stderr, "turning_loop: '%s' needs %d numbers\n", key, n);
      return 1;
    }
  }
  return 0;
}

static double now_s(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static void print_vec(const char *key, const double *v, int n) {
  int i;
  printf("%s", key);
  for (i = 0; i < n; ++i) printf(" %.17g", v[i]);
  printf("\n");
}

int main(int argc, char **argv) {
  double n_samples_d, dt, substeps_d, x0[NX], xc0[NXC], p[NP], gains[NG];
  double x[NX], xc[NXC], u[NU], best = -1.0;
  long k, n_samples;
  int i, rep, repeats = argc > 2 ? atoi(argv[2]) : 1;
  FILE *f;
  if (argc < 2 || repeats < 1) {
    fprintf(stderr, "usage: %s PARAMS [REPEATS]\n", argv[0]);
    return 2;
  }
  if (slipwmr_turning_work_check() != 0) {
    fprintf(stderr, "turning_loop: static work arrays smaller than CasADi's *_work sizes\n");
    return 1;
  }
  f = fopen(argv[1], "r");
  if (f == NULL) {
    fprintf(stderr, "turning_loop: cannot open %s\n", argv[1]);
    return 2;
  }
  if (read_vec(f, "n_samples", &n_samples_d, 1) || read_vec(f, "dt", &dt, 1) ||
      read_vec(f, "substeps", &substeps_d, 1) || read_vec(f, "x", x0, NX) ||
      read_vec(f, "xc", xc0, NXC) || read_vec(f, "p", p, NP) || read_vec(f, "gains", gains, NG)) {
    fclose(f);
    return 2;
  }
  fclose(f);
  n_samples = (long)n_samples_d;
  for (rep = 0; rep < repeats; ++rep) {
    double t0;
    for (i = 0; i < NX; ++i) x[i] = x0[i];
    for (i = 0; i < NXC; ++i) xc[i] = xc0[i];
    t0 = now_s();
    for (k = 0; k < n_samples; ++k) {
      int rc = slipwmr_turning_step(x, xc, p, gains, dt, (int)substeps_d, x, xc, u, &work);
      if (rc != 0) {
        fprintf(stderr, "turning_loop: step %ld failed (%d)\n", k, rc);
        return 3;
      }
    }
    t0 = now_s() - t0;
    if (best < 0 || t0 < best) best = t0;
  }
  printf("t %.17g\n", (double)n_samples * dt);
  print_vec("x", x, NX);
  print_vec("xc", xc, NXC);
  print_vec("u", u, NU);
  printf("ns_per_control_step %.1f\n", 1e9 * best / (double)n_samples);
  printf("samples %ld\nsubsteps %d\nrepeats %d\n", n_samples, (int)substeps_d, repeats);
  return 0;
}
