"""Write the parameter file of the C turning loop (``turning_loop PARAMS``) from Python.

The numbers are those :func:`slipwmr.turning.simulate_turn` uses (Sec. 4.1 robot, the
tyre at ``mu``, the gains rule at ``speed``) and the initial state it starts from, so
the C loop and the Python engine run the same closed loop. ``sec42.params`` beside this
file is ``python examples/c/write_params.py > examples/c/sec42.params`` (mu = 0.3,
2 m/s, 10 s at 1 kHz, 10 RK4 sub-steps); the C example needs no Python to run it.

Usage: ``python examples/c/write_params.py [--t-final S] [--mu MU] [--speed V]``
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from slipwmr.generated import describe
from slipwmr.params import RobotParams
from slipwmr.turning import TurningSim, simulate_turn


def _line(key: str, values: Sequence[float]) -> str:
    return f"{key} {len(values)} " + " ".join(repr(float(v)) for v in values)


def params_text(t_final: float = 10.0, mu: float = 0.3, speed: float = 2.0,
                dt: float = 1e-3, substeps: int = 10) -> tuple[str, object]:
    """Return the parameter file's text and the Python run it was taken from.

    The run is :func:`simulate_turn` itself (``record_every = 1``): its first row is the
    initial state, its last row the final state the C loop must reproduce.
    """
    sim = TurningSim(t_final=t_final, dt=dt, substeps=substeps, record_every=1)
    run = simulate_turn(mu=mu, speed=speed, sim=sim)
    res = run.result
    p_full = run.tyre.p_full(RobotParams())
    p = [p_full[lab] for lab in describe("model_full_rhs").input("p").labels]
    gains = run.gains.vector(speed)
    n = round(t_final / dt)
    text = "\n".join([
        f"# slipwmr Sec. 4.2 turning loop: mu = {mu}, speed = {speed} m/s, t_final = {t_final} s",
        "# written by examples/c/write_params.py (do not edit: rerun it)",
        _line("n_samples", [n]), _line("dt", [dt]), _line("substeps", [substeps]),
        _line("x", res.x[0]), _line("xc", res.xc[0]), _line("p", p), _line("gains", gains),
    ]) + "\n"
    return text, res


def main(argv: Sequence[str] | None = None) -> int:
    """Print the parameter file."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-final", type=float, default=10.0)
    ap.add_argument("--mu", type=float, default=0.3)
    ap.add_argument("--speed", type=float, default=2.0)
    args = ap.parse_args(argv)
    text, _ = params_text(args.t_final, args.mu, args.speed)
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
