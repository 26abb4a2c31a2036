"""``slipwmr regulate --world robot`` and ``slipwmr turn --world robot``.

The parsers live in :mod:`slipwmr.regulation` and :mod:`slipwmr.turning`; their ``run``
dispatches here when ``args.world == "robot"``. Outputs (``trajectory.csv``,
``metrics.json``) are written into a temporary sibling folder and moved in at the end, so
the folder is whole or untouched.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

from slipwmr.errors import DivergenceError, InvalidParameterError
from slipwmr.params import RegulationGains, RobotParams, fmt_num, load_toml, override
from slipwmr.world.params import WORLD_SECTIONS, world_from_dict
from slipwmr.world.run import RobotRegulation, RobotTurning, simulate_regulation, simulate_turn

REGULATION_SECTIONS = ("robot", "tyre", "regulation", "sim", "estimator", *WORLD_SECTIONS)
TURNING_SECTIONS = ("robot", "tyre", "turning", "sim", "estimator", *WORLD_SECTIONS)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """``--estimator`` and ``--mc`` of ``regulate`` / ``turn`` (robot world only)."""
    p.add_argument("--estimator", choices=("ekf", "truth"), default=None,
                   help="robot world: what the law reads: ekf (default; the EKF on encoders, "
                        "gyro, pose; TOML [estimator]) or truth (the sensors passed through "
                        "and the true slip velocities with noise)")
    p.add_argument("--mc", type=int, default=0, metavar="N",
                   help="robot world, --estimator ekf: a Monte Carlo of N seeded runs (this "
                        "run and N-1 more, seeds seed+1 .. seed+N-1); their NEES/NIS "
                        "consistency and RMS errors go into metrics.json")


def check_ideal(args: argparse.Namespace) -> None:
    """``--estimator`` / ``--mc`` given with ``--world ideal``: refused (exit 2)."""
    mc: Any = getattr(args, "mc", 0)
    if getattr(args, "estimator", None) is not None or mc:
        raise InvalidParameterError("--estimator and --mc apply to --world robot only (the "
                                    "ideal world reads the true state)")


def _estimator_args(args: argparse.Namespace, data: dict[str, Any]) -> tuple[str, Any, int]:
    from slipwmr.estimation import tuning_from_dict

    est = getattr(args, "estimator", None) or "ekf"
    mc = getattr(args, "mc", 0) or 0
    if isinstance(mc, bool) or not isinstance(mc, int) or mc < 0 or mc == 1:
        raise InvalidParameterError(f"--mc {mc!r}: 0 (none) or a number of runs >= 2")
    if mc and est != "ekf":
        raise InvalidParameterError("--mc measures the EKF's consistency: it needs "
                                    "--estimator ekf")
    return est, tuning_from_dict(data.get("estimator")), mc


def _sections(path: Path | None, known: tuple[str, ...]) -> dict[str, dict[str, Any]]:
    from slipwmr.params import config_from_dict

    data = load_toml(path) if path is not None else {}
    config_from_dict(data, path)  # every section obeys its rules, whichever command reads it
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise InvalidParameterError(f"{path}: unknown section(s) {unknown} for the robot "
                                    f"world; known: {sorted(known)}")
    return data


def regulation_from_toml(path: Path | None) -> RobotRegulation:
    """``[robot] [tyre] [regulation] [sim] [control] [actuators] [sensors]
    [controller_model]`` -> :class:`RobotRegulation` (``[sim]``: ``t_final``,
    ``record_every``).

    Raises:
        InvalidParameterError: unknown section or key, or a value breaking a rule.
    """
    data = _sections(path, REGULATION_SECTIONS)
    return _regulation_cfg(data)


def _regulation_cfg(data: dict[str, Any]) -> RobotRegulation:
    from slipwmr.turning import TyreParams
    from slipwmr.world.run import ROBOT_EPS_V

    sim = dict(data.get("sim", {}))
    bad = sorted(set(sim) - {"t_final", "record_every"})
    if bad:
        raise InvalidParameterError(f"[sim] has unknown key(s) {bad} in the robot world; "
                                    "known: ['record_every', 't_final']")
    cfg = RobotRegulation(robot=override(RobotParams(), data.get("robot"), "robot"),
                          tyre=override(TyreParams(eps_v=ROBOT_EPS_V), data.get("tyre"), "tyre"),
                          gains=override(RegulationGains(), data.get("regulation"), "regulation"),
                          world=world_from_dict(data))
    if "t_final" in sim:
        t = sim["t_final"]
        if not isinstance(t, (int, float)) or isinstance(t, bool) or not (
                math.isfinite(t) and t > 0):
            raise InvalidParameterError(f"sim.t_final = {t!r}: must be > 0")
        cfg = replace(cfg, t_final=float(t))
    if "record_every" in sim:
        r = sim["record_every"]
        if not isinstance(r, int) or isinstance(r, bool) or r < 1:
            raise InvalidParameterError(f"sim.record_every = {r!r}: must be an integer >= 1")
        cfg = replace(cfg, record_every=r)
    return cfg


def _mc_line(m: dict[str, Any]) -> str:
    mc = (m.get("estimator") or {}).get("monte_carlo")
    if not mc:
        return ""
    c = mc["consistency"]
    lo, hi = c["nees_band_time_avg"]
    return (f", NEES {c['nees_time_avg']:.3f} over {c['runs']} runs (95 % band "
            f"[{lo:.3f}, {hi:.3f}]: {'inside' if c['nees_inside_band'] else 'OUTSIDE'})")


def _write(out_dir: Path, res: Any, metrics: dict[str, Any]) -> None:
    """The run folder, whole or not at all (:func:`slipwmr.outputs.atomic_output_dir`)."""
    from slipwmr.outputs import atomic_output_dir, dumps_json

    with atomic_output_dir(out_dir) as tmp:
        res.to_csv(tmp / "trajectory.csv")
        (tmp / "metrics.json").write_text(dumps_json(metrics))  # NaN -> null


def regulate(args: argparse.Namespace) -> int:
    """``slipwmr regulate --world robot``: one run with its error estimate; 3 if diverged.

    ``--estimator ekf`` (default) closes the loop on the EKF; ``--mc N`` adds the
    Monte Carlo consistency of N more seeds to ``metrics.json["estimator"]``.
    """
    from slipwmr import estimation as E
    from slipwmr.regulation import Start

    data = _sections(getattr(args, "params", None), REGULATION_SECTIONS)
    cfg = _regulation_cfg(data)
    est, tuning, mc = _estimator_args(args, data)
    if getattr(args, "t_final", None) is not None:
        cfg = replace(cfg, t_final=float(args.t_final))
    if args.law == "baseline":
        raise InvalidParameterError("--law baseline runs in the ideal world only")
    start = Start(args.x0, args.y0, args.phi0)
    t0 = time.perf_counter()
    if est == "truth":
        run_ = simulate_regulation(args.law, start, world="robot", robot_cfg=cfg,
                                   error_estimate=True)
        run_.metrics["estimator"] = {"kind": "truth"}
    else:
        run_, tr = E.simulate_regulation(args.law, start, tuning=tuning, robot_cfg=cfg,
                                         error_estimate=True)
        if mc:
            s0 = int(cfg.world.sensors.seed)
            trs = [tr] + [E.simulate_regulation(args.law, start, tuning=tuning, robot_cfg=cfg,
                                                seed=s0 + i)[1] for i in range(1, mc)]
            run_.metrics["estimator"]["monte_carlo"] = E.monte_carlo_metrics(trs)
    m = run_.metrics
    m["setup"] = {"robot": asdict(cfg.robot), "tyre": asdict(cfg.resolved().tyre),
                  "regulation": asdict(cfg.resolved().gains)}
    _write(args.out, run_.result, m)
    print(f"regulate --world robot --law {args.law} --estimator {est}: final position error "
          f"{m['final_position_error_m']:.4g} m, heading error "
          f"{m['final_heading_error_rad']:.4g} rad{_mc_line(m)}, "
          f"{time.perf_counter() - t0:.1f} s -> {args.out}")
    if m["diverged"]:
        raise DivergenceError(f"law {args.law!r} diverged at t = {m['diverged_at_s']:.4g} s "
                              f"({m['divergence_reason']}) in the robot world",
                              t=float(m["diverged_at_s"]), state=run_.result.divergence.state,
                              partial=run_.result)
    return 0


def turn(args: argparse.Namespace) -> int:
    """``slipwmr turn --world robot``: one run with its error estimate."""
    data = _sections(getattr(args, "params", None), TURNING_SECTIONS)
    from slipwmr import estimation as E
    from slipwmr.turning import TurningSim

    est, tuning, mc = _estimator_args(args, data)
    sim = TurningSim(t_final=float(getattr(args, "t_final", None) or 10.0))
    cfg = RobotTurning(robot=override(RobotParams(), data.get("robot"), "robot"),
                       world=world_from_dict(data), sim=sim)
    mu = args.mu if getattr(args, "mu", None) is not None else 0.3
    speed = args.speed if getattr(args, "speed", None) is not None else 2.0
    controller = getattr(args, "controller", "esc")
    t0 = time.perf_counter()
    if est == "truth":
        run_ = simulate_turn(mu, speed, world="robot", controller=controller, robot_cfg=cfg,
                             error_estimate=True)
        run_.metrics["estimator"] = {"kind": "truth"}
    else:
        run_, tr = E.simulate_turn(mu, speed, tuning=tuning, robot_cfg=cfg,
                                   controller=controller, error_estimate=True)
        if mc:
            s0 = int(cfg.world.sensors.seed)
            trs = [tr] + [E.simulate_turn(mu, speed, tuning=tuning, robot_cfg=cfg,
                                          controller=controller, seed=s0 + i)[1]
                          for i in range(1, mc)]
            run_.metrics["estimator"]["monte_carlo"] = E.monte_carlo_metrics(trs)
    m = run_.metrics
    _write(args.out, run_.result, m)
    print(f"turn --world robot --estimator {est}: mu {mu}, v {speed}: radius "
          f"{fmt_num(m['steady_radius_m'])} m "
          f"({fmt_num(m['radius_over_limit'], '.4f')} x limit), |F3| "
          f"{fmt_num(m['f3_steady_over_peak'], '.4f')} x peak{_mc_line(m)}, "
          f"{time.perf_counter() - t0:.1f} s -> {args.out}")
    return 0
