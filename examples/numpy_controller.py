"""Bring your own controller, in numpy: the same loop through the step API.

The heading/speed controller of ``casadi_controller.py`` is written here as a plain
Python function ``u = controller(t, x)`` on numpy arrays and closed around the full
slip plant with :class:`slipwmr.stepper.Stepper` (one compiled sample step, like
acados' sim solver: ``x_next = stepper.step(x, u)``) and
:func:`slipwmr.stepper.run_python_loop`, sample by sample. Anything Python can
compute (a lookup table, a learned policy, a ROS message) can sit in ``controller``.

It is slower than the CasADi version, where the engine runs the whole horizon in
one compiled call: the script times both loops' evaluation (the best of three runs
each, compilation excluded), prints the ratio, and the whole calls beside it. The
two trajectories are the same closed loop with the same RK4 arithmetic, so they
agree to rounding; the script prints their largest difference and, with
``OUT_DIR``, writes both as CSV.

Run: ``python examples/numpy_controller.py [OUT_DIR]``; ``SLIPWMR_EXAMPLE_T`` sets the
horizon in seconds (default 6).
"""

import os
import sys
import time

import numpy as np
from casadi_controller import REF, T_FINAL, X0, run  # the CasADi version, same folder

from slipwmr.stepper import Stepper, run_python_loop

stepper = Stepper("model_full_rhs", dt=1e-3, substeps=4, params={"mu": 0.5})
B = stepper.params()["p"]["b"]  # half track [m], by name


def controller(t: float, x: np.ndarray) -> np.ndarray:
    """``[tau1, tau2]`` from the speed and heading errors (wheel 1 is the right wheel).

    The heading reference ramps to ``phi_ref`` over ``t_ramp``, as in the CasADi version.
    """
    common = REF["k_v"] * (REF["v_ref"] - (x[4] + x[5]) / 2)
    heading_error = REF["phi_ref"] * min(t / REF["t_ramp"], 1.0) - x[2]
    diff = REF["k_phi"] * heading_error - REF["k_w"] * (x[4] - x[5]) / (2 * B)
    return np.array([common + diff, common - diff])


def timed(f) -> tuple[float, float, object]:  # noqa: ANN001
    """Best of three: (wall time of the whole call, of the loop's evaluation, result)."""
    best = (np.inf, np.inf, None)
    for _ in range(3):
        t0 = time.perf_counter()
        out = f()
        best = min(best, (time.perf_counter() - t0, out.meta["wall_time_s"], out),
                   key=lambda b: b[1])
    return best


if __name__ == "__main__":
    run(T_FINAL)  # compile (or load from the cache) before timing
    call_ca, eval_ca, res_ca = timed(lambda: run(T_FINAL))
    call_np, eval_np, res_np = timed(lambda: run_python_loop(
        stepper, controller, X0, T_FINAL, record_every=10, signals="model_full_forces"))
    diff = float(np.abs(res_np.table() - res_ca.table()).max())
    print(f"t={res_np.t[-1]:.3f} s speed={(res_np.final('v1') + res_np.final('v2')) / 2:.6f} m/s "
          f"phi={res_np.final('phi'):.6f} rad")
    n = res_np.meta["samples"]
    print(f"loop evaluation over {n} samples: casadi engine {eval_ca * 1e3:.2f} ms, numpy + "
          f"Stepper {eval_np * 1e3:.2f} ms ({eval_np / n * 1e6:.1f} us per sample): "
          f"slowdown={eval_np / eval_ca:.1f}x")
    print(f"whole calls (loop set-up and cached-library load included): casadi "
          f"{call_ca * 1e3:.2f} ms, numpy {call_np * 1e3:.2f} ms: ratio {call_np / call_ca:.1f}x")
    print(f"max_abs_difference={diff:.3e}")
    if len(sys.argv) > 1:
        res_ca.to_csv(os.path.join(sys.argv[1], "casadi.csv"))
        res_np.to_csv(os.path.join(sys.argv[1], "numpy.csv"))
