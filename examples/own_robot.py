"""Bring your own robot and tyre: mass, wheel radius and friction changed from Python.

Parameters are given by name, as a dict (``{"m": 25.0, "mu": 0.8}``) or as the
parameter dataclasses (``RobotParams(m=25.0)``, ``TyreParams(mu=0.8)``), and
:func:`slipwmr.stepper.named_params` packs them in the order the emitted function
wants (its manifest labels). Derived entries are computed for you: the Magic
Formula's peak forces ``K1x = mu m g / 2`` (per wheel) and ``K1y = mu m g`` (axle)
follow the mass and the friction coefficient, so changing ``m`` alone changes the
friction too (a hand-packed vector would keep the old ``K1x, K1y``).

Four robots run the heading/speed controller of ``casadi_controller.py`` in one
batch (:func:`slipwmr.engine.simulate_batch`, one parameter dict per run): the
Sec. 4.1 robot on mu = 0.5, a heavier one (25 kg), the heavier one on grippier
ground (mu = 0.8) and one with larger wheels (r = 0.12 m; its wheels spin slower at
the same speed). The script prints each robot's friction entries and how much of
its lateral friction the turn used (max |F3| / K1y).

Run: ``python examples/own_robot.py``; ``SLIPWMR_EXAMPLE_T`` sets the horizon in
seconds (default 6).
"""

import json

import numpy as np
from casadi_controller import P_LABELS, REF, T_FINAL, controller

from slipwmr.engine import ClosedLoop, simulate_batch
from slipwmr.params import RobotParams
from slipwmr.stepper import TyreParams, named_params

ROBOTS = {  # name -> parameters by name (everything else: Sec. 4.1)
    "sec4.1": {"mu": 0.5},
    "heavy": {"m": 25.0, "mu": 0.5},
    "heavy_grippy": {"m": 25.0, "mu": 0.8},
    "big_wheels": {"r": 0.12, "mu": 0.5},
}

if __name__ == "__main__":
    # the dataclass way gives the same vector as the dict way
    same = np.array_equal(named_params(P_LABELS, RobotParams(m=25.0), TyreParams(mu=0.8)),
                          named_params(P_LABELS, ROBOTS["heavy_grippy"]))
    print(f"dataclasses == dict: {same}")
    ps = {k: dict(zip(P_LABELS, named_params(P_LABELS, v), strict=True))
          for k, v in ROBOTS.items()}
    # start rolling east at 0.5 m/s: each robot's wheels spin at v / r
    x0 = np.array([[0, 0, 0, 0, 0.5, 0.5, 0.5 / p["r"], 0.5 / p["r"]] for p in ps.values()])
    loop = ClosedLoop.from_generated("model_full_rhs", controller(), signals="model_full_forces",
                                     labels={"ref": list(REF)}, name="heading_speed")
    params = [{"p": list(p.values()), "ref": list(REF.values())} for p in ps.values()]
    runs = simulate_batch(loop, x0, None, params, T_FINAL, 1e-3, 4, 10, progress=False)
    for (name, p), res in zip(ps.items(), runs, strict=True):
        row = {"robot": name, "m": p["m"], "r": p["r"], "mu": ROBOTS[name]["mu"],
               "K1x": p["K1x"], "K1y": p["K1y"],
               "speed": (res.final("v1") + res.final("v2")) / 2, "phi": res.final("phi"),
               "F3_use": float(np.abs(res["F3"]).max() / p["K1y"]),
               "diverged": res.divergence is not None}
        print(f"{name:13s} m={row['m']:5.1f} kg r={row['r']:.3f} m mu={row['mu']:.1f}: "
              f"K1x={row['K1x']:7.3f} N K1y={row['K1y']:7.3f} N; after {res.t[-1]:.1f} s "
              f"speed {row['speed']:.4f} m/s, heading {row['phi']:.4f} rad, "
              f"max|F3|/K1y {row['F3_use']:.3f}")
        print("robot:", json.dumps(row))
