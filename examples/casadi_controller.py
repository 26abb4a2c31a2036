"""Bring your own controller, in CasADi: heading and speed of the full slip plant.

A proportional controller (with yaw-rate damping) written as a ``casadi.Function``
drives the robot of Sec. 4.1 on the full slip plant ``model_full_rhs`` (Magic
Formula tyres, wheel torques ``tau1, tau2`` as inputs; ``slipwmr.describe(
"model_full_rhs")`` lists the ports) from 0.5 m/s heading east to 1 m/s and a heading
reference that ramps from 0 to 1 rad over the first second (time is a controller
input), run by :class:`slipwmr.engine.ClosedLoop` and :func:`slipwmr.engine.simulate`
(the whole horizon is one compiled call).

The controller's inputs are matched by name: ``x`` is the plant state, ``t`` the
sample instant, ``p`` the plant's own parameter vector (shared, so the controller
reads the half track ``b`` from it), ``ref`` a new parameter input holding the
reference and the gains.
Wheel 1 is the right wheel: ``tau1 > tau2`` turns the robot left (``phi`` grows).
The parameters are built by name (``named_params``): ``mu = 0.5``, the rest Sec. 4.1,
and the tyre's peak forces ``K1x, K1y`` are derived from ``mu``, ``m`` and ``g``.

Run: ``python examples/casadi_controller.py``; ``SLIPWMR_EXAMPLE_T`` sets the
horizon in seconds (default 6). It prints the final speed and heading.
"""

import os

import casadi as ca

import slipwmr
from slipwmr.engine import ClosedLoop, simulate
from slipwmr.stepper import named_params

T_FINAL = float(os.environ.get("SLIPWMR_EXAMPLE_T", "6"))
P_LABELS = slipwmr.describe("model_full_rhs").input("p").labels  # m, I, I_w, b, d, r, K1x, ...
# v_ref [m/s], phi_ref [rad] reached at t_ramp [s], k_v [N m s/m], k_phi [N m/rad],
# k_w [N m s/rad]
REF = {"v_ref": 1.0, "phi_ref": 1.0, "t_ramp": 1.0, "k_v": 2.0, "k_phi": 1.0, "k_w": 0.5}
X0 = [0.0, 0.0, 0.0, 0.0, 0.5, 0.5, 0.5 / 0.095, 0.5 / 0.095]  # rolling east at 0.5 m/s


def controller() -> ca.Function:
    """``u = [tau1, tau2]``: the common torque from the speed error, the difference from heading."""
    x, t, p, ref = map(ca.SX.sym, ("x", "t", "p", "ref"), (8, 1, len(P_LABELS), len(REF)))
    v_ref, phi_ref, t_ramp, k_v, k_phi, k_w = ca.vertsplit(ref)
    common = k_v * (v_ref - (x[4] + x[5]) / 2)  # speed = mean of the wheel centres' v1, v2
    heading_error = phi_ref * ca.fmin(t / t_ramp, 1) - x[2]
    diff = k_phi * heading_error - k_w * (x[4] - x[5]) / (2 * p[P_LABELS.index("b")])
    return ca.Function("heading_speed", [x, t, p, ref], [ca.vertcat(common + diff, common - diff)],
                       ["x", "t", "p", "ref"], ["u"])


def run(t_final: float = T_FINAL) -> slipwmr.SimResult:
    """The closed loop on the full slip plant, the tyre forces recorded."""
    loop = ClosedLoop.from_generated("model_full_rhs", controller(), signals="model_full_forces")
    params = {"p": named_params(P_LABELS, {"mu": 0.5}), "ref": list(REF.values())}
    return simulate(loop, X0, None, params, t_final, dt_control=1e-3, substeps=4, record_every=10)


if __name__ == "__main__":
    res = run()
    print(f"t={res.t[-1]:.3f} s speed={(res.final('v1') + res.final('v2')) / 2:.6f} m/s "
          f"phi={res.final('phi'):.6f} rad max|F3|={abs(res['F3']).max():.3f} N")
