"""The reproduction report: each claim of the paper beside what was measured.

Verdicts are *computed* from the metrics files and ``generated/paper_check.json``;
nothing here types a verdict by hand. A claim's verdict is

* ``holds``: the paper's own equations, as printed, give what it says;
* ``holds only after correction``: the claim is true of the derivation's corrected
  law (or our smallest change to it) but not of the printed one;
* ``fails``: no law we ran achieves it.

The report is organised for a reader: a verdict summary first, then one part per
topic (:data:`PARTS`), each claim with its own figures beside it (a caption saying
what to look at and the paper's figure number, from :data:`CAPTIONS`), the figures
of a part that no claim cites after its claims, and an index of figures at the end.

Adding a section (a new scenario, the robot world, sweeps): write a builder that
returns :class:`Claim` rows with ``part="<key>"`` and ``figures=("<dir>/<file>",
...)`` (paths relative to the report folder), give each new figure file name a
:data:`CAPTIONS` entry (``tests/test_report.py`` fails on a figure without one), add
a :class:`Part` to :data:`PARTS` if the key is new (``"robot world"`` and
``"sweeps"`` are reserved), and append the rows in ``slipwmr/reproduce.py``.

The claim builders are :func:`paper_check_claim`, :func:`regulation_claims` and
:func:`turning_claims`; :func:`write` renders ``report.md`` and a self-contained
``report.html`` (figures and animations embedded as base64).
"""

from __future__ import annotations

import base64
import html
import json
import os
import re
import tempfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from slipwmr.animate import ANIM_REGULATION, ANIM_TURNING

Metrics = Mapping[str, Any]

#: the files :func:`figure_files` collects
FIGURE_SUFFIXES = (".png", ".gif")


@dataclass(frozen=True)
class Claim:
    """One claim of the report.

    Attributes:
        claim: what the paper says.
        section: where it says it.
        result: what we measured, in words and numbers.
        verdict: ``holds`` | ``holds only after correction`` | ``fails``.
        evidence: metric names, figure files and paper-check entries behind it.
        part: the part of the report it belongs to (a :data:`PARTS` key).
        figures: figure files drawn beside it, relative to the report folder.
    """

    claim: str
    section: str
    result: str
    verdict: str
    evidence: str
    part: str = "other"
    figures: tuple[str, ...] = ()


@dataclass(frozen=True)
class Part:
    """A part of the report: a topic with its claims and figures.

    Attributes:
        key: what :attr:`Claim.part` says; also the first folder of its figures
            (``regulation/...``), which places uncited figures.
        title: the heading.
        intro: one or two sentences saying what was run.
    """

    key: str
    title: str
    intro: str


PARTS: list[Part] = [
    Part("paper check", "The algebra: the paper's equations re-derived",
         "Each typeset equation is compared with the SymPy derivation in derive/ "
         "(generated/paper_check.json). The errata are listed with their consequences."),
    Part("regulation", "Regulation to a point (Sec. 3.1, 4.1)",
         "The σ-process law on the Sec. 3.1 design plant from the Sec. 4.1 start "
         "[-2, -1, π/2], with the law as printed (paper), as derived, as corrected (ours), "
         "and a pure-rolling baseline (ours)."),
    Part("turning", "Turning at the friction limit (Sec. 3.2, 4.2)",
         "The extremum-seeking turning law with the sliding-mode speed law and the "
         "lateral-force observer on the full plant (Magic Formula tyres), μ = 0.3, 2 m/s."),
    # reserved: the robot's world (issue 13) and sweeps at scale (issue 14) plug in here
    Part("robot world", "The robot in a world (ours)",
         "Closed loops of the robot in an environment beyond the paper's scenarios."),
    Part("sweeps", "Sweeps at scale (ours)",
         "Many runs over parameter grids, stored and summarised."),
    Part("comparison", "Is slip-aware control worth it? (ours, issue 16)",
         "Each contender tuned on training tasks by one procedure, then run on disjoint test "
         "tasks in the ideal and the robot world, against the optimal-control bound "
         "(comparison/comparison.json); the verdicts are computed by the stated rule."),
    Part("other", "Other results", "Claims and figures that belong to no part above."),
]


@dataclass(frozen=True)
class FigureInfo:
    """The caption of a kind of figure (by file stem).

    Attributes:
        title: what it shows.
        look_at: what to look at, in one sentence.
        paper_fig: the paper's figure number (``"Fig. 3"``), or ``None`` if it is ours.
    """

    title: str
    look_at: str
    paper_fig: str | None = None


CAPTIONS: dict[str, FigureInfo] = {
    "compare": FigureInfo(
        "The tuned comparison on the test tasks, per world and regime: (a) success rate, "
        "(b) median settle time over the optimal-control time, (c) the map of where each "
        "slip-aware law beats the slip-ignorant baseline by the verdict rule",
        "the green cells of (c): the regimes where accounting for slip pays"),
    "compare_turning": FigureInfo(
        "The tuned turning comparison on the test tasks, per world and regime: (a) success "
        "rate (speed held, a steady circle), (b) median steady radius over the steady-turn "
        "optimum of the full plant, (c) where each slip-aware turning law beats the "
        "pure-rolling reference by the verdict rule",
        "(b): how far each law turns from the tightest circle the ground allows"),
    "fig02_traction": FigureInfo(
        "Tyre traction of the Magic Formula (Eq. 6) at μ = 0.7 and 0.3: (a) lateral force "
        "F3 against slip angle, (b) longitudinal force against slip ratio, peaks marked",
        "the peak the turning law has to find, and how it scales with μ", "Fig. 2"),
    "fig03_trajectory": FigureInfo(
        "Path of the axle centre P_o from the start (dot) towards the goal (star); the "
        "baseline dashed",
        "where each path ends: on the star, beside it, or cut off where the law diverged",
        "Fig. 3"),
    "fig04_configuration": FigureInfo(
        "The configuration x0, y0, φ against time",
        "φ falling to 0 without turning back (monotone) and x0, y0 settling at 0", "Fig. 4"),
    "fig05_lateral_slip": FigureInfo(
        "Lateral slip speed η̇ against time",
        "how fast the robot slides sideways and whether it dies out", "Fig. 5"),
    "fig06_longitudinal_slip": FigureInfo(
        "Longitudinal slip speeds r θ̇_i − v_i of wheel 1 (right) and wheel 2 (left)",
        "which wheel slips more while the robot turns (the paper: the left one, turning "
        "right)", "Fig. 6"),
    "fig07_wheel_speeds": FigureInfo(
        "The wheel-speed inputs θ̇1, θ̇2 against time",
        "whether they stay bounded and go to zero at the goal", "Fig. 7"),
    "fig07b_baseline_comparison": FigureInfo(
        "Distance of P_o from the goal and |φ| on a log scale for every law and the "
        "pure-rolling baseline; dotted: the 1 cm / 0.01 rad settle band",
        "a straight line in the |φ| panel is exponential decay (its slope is the rate, "
        "k1 by Eq. 32); a curve that levels off above the band never reaches the goal"),
    "fig08_phases": FigureInfo(
        "The phased corrected law (ours) on two runs: distance |P_o| and |φ| on a log scale, "
        "shaded by phase (pre-manoeuvre, σ-process, park); dotted: the 1 cm / 0.01 rad band",
        "the top row staying flat after 'park' to 2,000 s (a parked robot stays parked) and "
        "the bottom row turning in place first from φ0 = 1e-3, then following the σ-process"),
    "fig08_trajectory": FigureInfo(
        "Path of the centre of mass during the turn, with the dashed circle of the "
        "tightest radius the tyres allow, m v²/F3_peak",
        "the radius of the circle the path settles on against the dashed circle's radius "
        "(the dashed circle starts where the robot starts; the path's circle is shifted by "
        "the spiral-in)", "Fig. 8"),
    "fig09_lateral_slip": FigureInfo(
        "Lateral slip speed and slip angle; dashed: the slip angle of the F3 peak, grey "
        "band: |F3| ≥ 97 % of the peak",
        "whether the slip angle settles inside the grey band", "Fig. 9"),
    "fig10_lateral_force": FigureInfo(
        "Actual lateral force F3, the observer's estimate (filter output, Eq. 73) and the "
        "tyre's peak (dotted)",
        "the actual force reaching the dotted peak and staying there, and the dashed "
        "estimate lying on the actual force", "Fig. 10"),
    "fig11_wheel_torques": FigureInfo(
        "Wheel torques τ1 (right), τ2 (left), held per control sample",
        "the switching of the sliding-mode speed law and its size", "Fig. 11"),
    "fig12_references": FigureInfo(
        "The ESC law against two references: a slip-angle regulator told the optimal slip "
        "angle, and a pure-rolling command asking for 0.8 x the limit radius",
        "whether the ESC path and force match the regulator that knows the optimum, and "
        "how far pure rolling slides wide"),
    "region_of_attraction": FigureInfo(
        "Region of attraction of a regulation law (slipwmr sweep): outcome and settle time "
        "of every start of the x0-y0 grid, one panel per heading; hatched: outside the "
        "paper's condition y10 w10 >= 0",
        "which starts reach the goal (and how fast) inside and outside the paper's condition"),
    "turning_map": FigureInfo(
        "Turning over grounds and speeds (slipwmr sweep): steady radius / tyre limit and "
        "|F3| / peak on the mu x v grid",
        "where the radius leaves 1 and |F3| drops below the peak"),
    **{f"vs_{axis}": FigureInfo(
        f"Sweep outcome against {axis.replace('_', '.', 1).replace('mismatch.', 'plant error in ')}"
        ": success rate and the key metric", "how the success rate changes along the axis")
       for axis in ("start_x0", "start_y0", "start_phi0", "turning_speed", "tyre_mu",
                    "mismatch_robot_m", "mismatch_robot_I", "mismatch_traction_alpha",
                    "mismatch_traction_beta")},
    "fig_world_comparison": FigureInfo(
        "The ideal and the robot world side by side (ours): (a) |P_o| and (b) |phi| of the "
        "corrected regulation law from the Sec. 4.1 start; (c) |F3| / peak and (d) the "
        "radius v/|phi'| over the tyre limit of the turning ESC at mu 0.3, 2 m/s; dotted: "
        "the bars",
        "where the robot's curves leave the ideal ones (the terminal phase in (a), (b); the "
        "sampled, noisy radius in (d)) and that both still end inside the bars"),
    "anim_regulation": FigureInfo(
        "Animation (slipwmr animate) of the Sec. 4.1 run with the corrected law: top view "
        "and a close-up that follows the robot, wheel velocities with the lateral slip "
        "part (magnified as the legend says), traction forces of the linear design model "
        "(Eq. 8, no friction limit: the bars show |F| on a log axis)",
        "the robot backing and turning onto the goal while the sideways slip stays small"),
    "anim_turning": FigureInfo(
        "Animation (slipwmr animate) of the Sec. 4.2 turn (ESC, μ = 0.3, 2 m/s): top view "
        "and a close-up, wheel velocities with their lateral slip, tyre forces against "
        "their friction limits μ F_z (bars; the line is the limit)",
        "the F3 bar reaching the limit line and staying there while the robot circles"),
}


def caption(rel: str) -> FigureInfo:
    """The caption of a figure file (``rel`` relative to the report folder).

    A file stem without a :data:`CAPTIONS` entry gets a caption that says so.
    """
    stem = Path(rel).stem
    return CAPTIONS.get(stem, FigureInfo(stem, "(no caption: add one to "
                                               "slipwmr.report.CAPTIONS)"))


HOLDS, CORRECTED, FAILS = "holds", "holds only after correction", "fails"


def _verdict(paper_ok: bool, corrected_ok: bool) -> str:
    if paper_ok:
        return HOLDS
    return CORRECTED if corrected_ok else FAILS


def _fmt(x: Any, unit: str = "", digits: int = 3) -> str:
    if x is None:
        return "n/a"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, (int, float)):
        return f"{x:.{digits}g}{(' ' + unit) if unit else ''}"
    return str(x)


# --- claims -------------------------------------------------------------------------------


def paper_check_claim(items: list[dict[str, Any]]) -> list[Claim]:
    """Claims about the algebra: one row per section group of the paper check."""
    rows = []
    for section, label in (("2", "Sec. 2 model (Eqs. 1-11)"), ("Appendix", "Appendix M, M^-1"),
                           ("3.1", "Sec. 3.1 regulation algebra (Eqs. 11-51)"),
                           ("3.2", "Sec. 3.2 turning algebra (Eqs. 52-73)")):
        sel = [i for i in items if i["section"] == section
               or i["section"].startswith(section + ".")]
        if not sel:
            continue
        wrong = [i for i in sel if i["verdict"] != "holds"]
        eqs = ", ".join(sorted({i["eq"] for i in wrong})) or "none"
        rows.append(Claim(
            claim=f"{label}: the typeset equations are correct",
            section=section,
            result=f"{len(sel) - len(wrong)} of {len(sel)} items hold; differ/inconsistent: {eqs}",
            verdict=HOLDS if not wrong else CORRECTED,
            evidence="generated/paper_check.json, generated/PAPER_CHECK.md",
            part="paper check"))
    return rows


def regulation_claims(by_law: Mapping[str, Metrics], default_law: str,
                      grid: Metrics | None = None) -> list[Claim]:
    """Sec. 3.1 / 4.1 claims from the regulation metrics of each law.

    Figures are cited where ``reproduce`` writes them: ``regulation/<law>/fig*.png``,
    ``regulation/fig07b_baseline_comparison.png`` and the default law's animation.

    Args:
        by_law: ``metrics.json`` content per law name (must include ``"paper"``).
        default_law: the law that is ours / the corrected one.
        grid: the summary of the grid of starts with the default law, if run.
    """
    def reaches(m: Metrics) -> bool:
        return (not m.get("diverged", True) and m.get("final_position_error_m") is not None
                and m["final_position_error_m"] <= 0.01
                and m.get("final_heading_error_rad", 1.0) <= 0.01)

    def figs(name: str, laws: Sequence[str]) -> tuple[str, ...]:
        return tuple(f"regulation/{law}/{name}" for law in laws if law in by_law)

    paper_m = by_law.get("paper", {})
    others = {k: v for k, v in by_law.items() if k != "paper"}
    best = by_law.get(default_law, {})
    sigma_laws = [k for k in ("paper", "derived", default_law) if k != "baseline"]
    sigma_laws = list(dict.fromkeys(sigma_laws))
    pair = list(dict.fromkeys(["paper", default_law]))
    comparison = "regulation/fig07b_baseline_comparison.png"
    anim = f"regulation/{default_law}/{ANIM_REGULATION}"
    rows = []

    def describe(name: str, m: Metrics) -> str:
        if m.get("diverged"):
            return f"{name}: diverged at t = {_fmt(m.get('diverged_at_s'), 's')}"
        return (f"{name}: final position error {_fmt(m.get('final_position_error_m'), 'm')}, "
                f"heading error {_fmt(m.get('final_heading_error_rad'), 'rad')}")

    rows.append(Claim(
        claim="The σ-process law drives the robot from [-2, -1, π/2] at rest to the origin",
        section="3.1, 4.1 (Figs. 3-4)",
        result="; ".join(describe(k, v) for k, v in by_law.items()),
        verdict=_verdict(reaches(paper_m), any(reaches(v) for v in others.values())),
        evidence="regulation/<law>/metrics.json: final_position_error_m, "
                 "final_heading_error_rad; fig03_trajectory.png, fig04_configuration.png",
        part="regulation",
        figures=(*figs("fig03_trajectory.png", sigma_laws), comparison, anim)))
    rows.append(Claim(
        claim="φ decreases monotonically",
        section="4.1 (Fig. 4)",
        result="; ".join(f"{k}: {_fmt(v.get('phi_monotone'))}" for k, v in by_law.items()),
        verdict=_verdict(bool(paper_m.get("phi_monotone")) and reaches(paper_m),
                         bool(best.get("phi_monotone")) and reaches(best)),
        evidence="metrics.json: phi_monotone; fig04_configuration.png",
        part="regulation", figures=figs("fig04_configuration.png", pair)))
    rows.append(Claim(
        claim="The wheel-speed inputs are bounded and converge to zero",
        section="4.1 (Fig. 7)",
        result="; ".join(f"{k}: max |θ̇| {_fmt(v.get('max_wheel_speed_rad_s'), 'rad/s')}"
                         for k, v in by_law.items()),
        verdict=_verdict(reaches(paper_m), reaches(best)),
        evidence="metrics.json: max_wheel_speed_rad_s; fig07_wheel_speeds.png",
        part="regulation", figures=figs("fig07_wheel_speeds.png", pair)))
    if "phi_decay_rate_1_s" in best:
        rows.append(Claim(
            claim="φ converges exponentially at rate k1 (Eq. 32)",
            section="3.1 (Eq. 32)",
            result=f"{default_law}: measured rate {_fmt(best['phi_decay_rate_1_s'], '1/s')} "
                   f"vs k1 = {_fmt(best.get('k1'), '1/s')}",
            verdict=_verdict(False, abs(best["phi_decay_rate_1_s"] - best.get("k1", 0))
                             <= 0.05 * best.get("k1", 1)) if not reaches(paper_m) else HOLDS,
            evidence="metrics.json: phi_decay_rate_1_s",
            part="regulation", figures=(comparison,)))
    if grid is not None:
        rows.append(Claim(
            claim="(ours) The corrected law reaches the goal from every start of a 4 m x 4 m "
                  "grid with all headings",
            section="beyond the paper",
            result=f"{grid['reached']} of {grid['starts']} starts reach the goal (worst "
                   f"{_fmt(grid['max_final_position_error_m'], 'm')}, "
                   f"{grid['outside_paper_condition']} of them outside y10 w10 >= 0)",
            verdict=HOLDS if grid["reached"] == grid["starts"] else FAILS,
            evidence="regulation/grid.json", part="regulation"))
    return rows


def phase_claims(long_run: Metrics | None, small_heading: Metrics | None) -> list[Claim]:
    """Claims of the phased corrected law (ours): parked for ever, small headings.

    Args:
        long_run: summary of the Sec. 4.1 start over 2,000 s (``regulation.reproduce``).
        small_heading: summary of the start (1, 1, 1e-3).
    """
    def ok(m: Metrics) -> bool:
        return (not m.get("diverged", True) and m.get("final_position_error_m") is not None
                and m["final_position_error_m"] <= 0.01
                and m.get("final_heading_error_rad", 1.0) <= 0.01)

    fig = ("regulation/fig08_phases.png",)
    rows = []
    if long_run is not None:
        rows.append(Claim(
            claim="(ours) A parked robot stays parked: Sec. 4.1 start, 2,000 s",
            section="beyond the paper (σ-process divides by z3 = φ → 0)",
            result=f"final |P_o| {_fmt(long_run.get('final_position_error_m'), 'm')}, |φ| "
                   f"{_fmt(long_run.get('final_heading_error_rad'), 'rad')}, parked at "
                   f"{_fmt(long_run.get('parked_at_s'), 's')}",
            verdict=HOLDS if ok(long_run) else FAILS,
            evidence="regulation.phase_runs(); regulation_control_phased", part="regulation",
            figures=fig))
    if small_heading is not None:
        rows.append(Claim(
            claim="(ours) Small headings: a pre-manoeuvre, then the σ-process",
            section="beyond the paper (the σ-process cannot start at z3 ≈ 0)",
            result=f"turned in place for {_fmt(small_heading.get('sigma_started_at_s'), 's')}, "
                   f"settled at {_fmt(small_heading.get('settle_time_s'), 's')}, final |P_o| "
                   f"{_fmt(small_heading.get('final_position_error_m'), 'm')}",
            verdict=HOLDS if ok(small_heading) and small_heading.get("premanoeuvre")
            else FAILS,
            evidence="regulation.phase_runs(); regulation_phase_criteria", part="regulation",
            figures=fig))
    return rows


def sweep_claims(res: Metrics) -> list[Claim]:
    """Claims of ``reproduce --full``'s sweeps (``slipwmr.sweep.reproduce_full``; ours).

    Args:
        res: the summary :func:`slipwmr.sweep.reproduce.reproduce_full` returns (also in
            ``sweeps/summary.json``).
    """
    rows = []
    roa = res.get("roa", {})
    if roa:
        parts = []
        for law, r in roa.items():
            c = r["counts"]
            parts.append(f"{law}: {c.get('reached', 0)} of {r['runs']} reach the goal, "
                         f"{r['reached_inside_condition']} of {r['inside_paper_condition']} "
                         "inside y10 w10 >= 0")
        cor = roa.get("corrected")
        ok = cor is not None and cor["reached_inside_condition"] == cor["inside_paper_condition"]
        rows.append(Claim(
            claim="(ours) The corrected law reaches the goal from every start inside the "
                  "paper's condition y10 w10 >= 0 (pose grid on +-3 m, all headings)",
            section="3.1 (condition after Eq. 51), beyond the paper",
            result="; ".join(parts), verdict=HOLDS if ok else FAILS,
            evidence="sweeps/roa_<law>/sweep.zarr, sweeps/summary.json", part="sweeps",
            figures=tuple(f"sweeps/roa_{law}/figures/region_of_attraction.png"
                          for law in roa)))
    t = res.get("turning")
    if t:
        held = t["counts"].get("held", 0)
        rows.append(Claim(
            claim="(ours) The ESC turn holds |F3| at the peak and the radius at the limit on "
                  "every ground and speed of mu in [0.2, 1.0] x v in [0.5, 4] m/s",
            section="3.2, 4.2, beyond the paper",
            result=f"{held} of {t['runs']} runs meet every bar of Sec. 4.2; radius / limit "
                   f"{_fmt(t['radius_over_limit_range'][0])} ... "
                   f"{_fmt(t['radius_over_limit_range'][1])}; missed at "
                   + (", ".join(f"(mu {_fmt(m['tyre.mu'])}, v {_fmt(m['turning.speed'])})"
                                for m in t.get("missed_bars_at", [])[:8]) or "none"),
            verdict=HOLDS if held == t["runs"] else FAILS,
            evidence="sweeps/turning_map/sweep.zarr", part="sweeps",
            figures=("sweeps/turning_map/figures/turning_map.png",)))
    mis = res.get("mismatch", {})
    if mis:
        worst = min(m["success_rate"] for m in mis.values())
        rows.append(Claim(
            claim="(ours) The corrected law still parks when the plant's mass, inertia and "
                  "traction coefficients are off by up to +-40 % from the controller's",
            section="beyond the paper",
            result="; ".join(f"{k}: {100 * m['success_rate']:.0f} % reach the goal"
                             for k, m in mis.items()),
            verdict=HOLDS if worst == 1.0 else FAILS,
            evidence="sweeps/mismatch_<parameter>/sweep.zarr", part="sweeps",
            figures=tuple(f"sweeps/mismatch_{k}/figures/vs_mismatch_{k}.png"
                          for k in mis if k != "joint")))
    return rows


def turning_claims(main: Metrics, grid: list[Metrics] | None,
                   speed_law_paper: Metrics | None) -> list[Claim]:
    """Sec. 3.2 / 4.2 claims from the turning metrics (figures in ``turning/``).

    Args:
        main: metrics of the Sec. 4.2 scenario with slipwmr's law.
        grid: metrics over the μ × v grid, if run.
        speed_law_paper: metrics of a run with the printed speed law (Eq. 66), if run.
    """
    rows = []
    ratio = main.get("f3_steady_over_peak")
    rad, lim = main.get("steady_radius_m"), main.get("radius_limit_m")
    rad_ok = bool(rad is not None and lim and abs(rad - lim) <= 0.03 * lim)
    f3_ok = bool(ratio is not None and ratio >= 0.97)
    printed_ok = bool(
        speed_law_paper is not None and not speed_law_paper.get("diverged", True)
        and speed_law_paper.get("speed_rms_error_m_s", 1e9) < 0.01 * main.get("speed_m_s", 1))
    rows.append(Claim(
        claim="The ESC law turns at (almost) constant curvature with the lateral traction at its "
              "maximum",
        section="3.2, 4.2 (Figs. 8, 10)",
        result=f"|F3| / peak = {_fmt(ratio)}, radius {_fmt(rad, 'm')} vs tyre limit "
               f"{_fmt(lim, 'm')}",
        verdict=_verdict(f3_ok and rad_ok and printed_ok, f3_ok and rad_ok),
        evidence="turning/metrics.json: f3_steady_over_peak, steady_radius_m, radius_limit_m; "
                 "fig08_trajectory.png, fig10_lateral_force.png",
        part="turning",
        figures=tuple(f"turning/{f}" for f in (
            "fig08_trajectory.png", "fig10_lateral_force.png", "fig09_lateral_slip.png",
            "fig02_traction.png", "fig12_references.png", ANIM_TURNING))))
    obs = main.get("observer_rms_error_N")
    peak = main.get("f3_peak_N")
    obs_ok = obs is not None and peak and obs < 0.02 * peak
    rows.append(Claim(
        claim="The lateral-traction observer tracks the actual force",
        section="3.2.3, 4.2 (Fig. 10)",
        result=f"observer RMS error {_fmt(obs, 'N')} "
               f"({_fmt(100 * obs / peak if obs and peak else None)} % of peak)",
        verdict=HOLDS if obs_ok else FAILS,
        evidence="turning/metrics.json: observer_rms_error_N; fig10_lateral_force.png",
        part="turning", figures=("turning/fig10_lateral_force.png",)))
    if speed_law_paper is not None:
        rows.append(Claim(
            claim="The sliding-mode speed law (Eq. 66) holds the forward speed",
            section="3.2.2",
            result=("printed law: " + ("diverged" if speed_law_paper.get("diverged") else
                    f"speed RMS error {_fmt(speed_law_paper.get('speed_rms_error_m_s'), 'm/s')}")
                    + f"; corrected: {_fmt(main.get('speed_rms_error_m_s'), 'm/s')}"),
            verdict=_verdict(printed_ok, main.get("speed_rms_error_m_s", 1e9)
                             < 0.01 * main.get("speed_m_s", 1)),
            evidence="turning/speed_law_paper/metrics.json; paper_check.json Eq. 66",
            part="turning", figures=("turning/fig11_wheel_torques.png",)))
    if grid:
        ok = [g for g in grid if g.get("meets_bars")]
        rows.append(Claim(
            claim="(ours) The same design turns at the friction limit on other grounds and speeds",
            section="beyond the paper",
            result=f"{len(ok)} of {len(grid)} (μ, v) cases meet the bars",
            verdict=HOLDS if len(ok) == len(grid) else FAILS,
            evidence="turning/grid.json", part="turning"))
    return rows


def _rw_worlds(side: Metrics, scenario: str) -> str:
    keys = (("final_position_error_m", "m", "position"), ("final_heading_error_rad", "rad",
            "heading")) if scenario == "regulation" else (
        ("radius_over_limit", "", "radius / limit"), ("f3_steady_over_peak", "", "|F3| / peak"))
    return "; ".join(
        f"{world}: " + ", ".join(f"{label} {_fmt(side[world].get(k), unit)}"
                                 for k, unit, label in keys)
        + ("" if side[world].get("meets_bar") else " (misses the bar)")
        for world in ("ideal", "robot") if world in side)


def robot_world_claims(doc: Metrics) -> list[Claim]:
    """Robot-world claims (ours) from ``robot_world/summary.json``.

    Args:
        doc: :func:`slipwmr.world.report.load_summary` of the report folder (what
            :func:`slipwmr.world.report.robot_world_section` wrote).
    """
    side, limits = doc["side_by_side"], doc.get("limits", {})
    fig = (doc["figure"],) if doc.get("figure") else ()
    ev = "robot_world/summary.json, robot_world/{regulation,turning}_{ideal,robot}.json"
    rows = [
        Claim(claim="(ours) The default regulation law (corrected) reaches the goal in the "
                    "robot world (100 Hz, one-sample delay, drive limits, encoders, IMU, motion "
                    "capture, full Magic Formula plant): <= 2 cm and <= 0.02 rad from the Sec. 4.1 "
                    "start",
              section="4.1, beyond the paper (issue 13)",
              result=_rw_worlds(side["regulation"], "regulation"),
              verdict=HOLDS if side["regulation"]["robot"]["meets_bar"] else FAILS,
              evidence=ev, part="robot world", figures=fig),
        Claim(claim="(ours) The turning ESC holds the friction limit in the robot world (1 kHz, "
                    "one-sample delay, torque limits, sensors): radius <= 1.05 x the tyre limit "
                    "and |F3| >= 0.95 x peak at mu 0.3, 2 m/s",
              section="4.2, beyond the paper (issue 13)",
              result=_rw_worlds(side["turning"], "turning"),
              verdict=HOLDS if side["turning"]["robot"]["meets_bar"] else FAILS,
              evidence=ev + "; panels (c), (d) of the figure of the claim above",
              part="robot world")]
    for scenario, default_hz, law in (("regulation", 100.0, "regulation law"),
                                      ("turning", 1000.0, "turning ESC")):
        lim = limits.get(scenario) or {}
        rate, noise = lim.get("rate"), lim.get("noise")
        ok = bool(rate and noise and rate["limit"] < default_hz and noise["limit"] > 1.0)
        rows.append(Claim(
            claim=f"(ours) The {law} has margin in the robot world: it still meets its bar at a "
                  f"slower control rate than the default {default_hz:g} Hz and at more than the "
                  "default sensor noise",
            section="beyond the paper (issue 13, bisection)",
            result=_rw_limit_text(rate, noise),
            verdict=HOLDS if ok else FAILS,
            evidence="robot_world/limits.json (every trial, the bars, the method)",
            part="robot world"))
    return rows


def _rw_limit_text(rate: Metrics | None, noise: Metrics | None) -> str:
    if not rate or not noise:
        return "not searched: the law misses its bar at the robot world's defaults"

    def one(r: Metrics, unit: str) -> str:
        if not r["bracketed"]:
            return f"still meets it at {_fmt(r['limit'])}{unit} (the end of the range)"
        return f"{_fmt(r['limit'])}{unit} (fails at {_fmt(r['bracket'][1])}{unit})"

    return (f"slowest rate {one(rate, ' Hz')}; largest noise scale {one(noise, ' x')}")


def robot_world_table(doc: Metrics) -> list[str]:
    """Markdown lines: the robot world's limits table (for :func:`write`'s ``extra_md``)."""
    lines = ["### Robot world: limits of each law (bisection, robot_world/limits.json)", "",
             "| law | slowest control rate [Hz] | fails at [Hz] | largest noise scale | "
             "fails at |", "|---|---|---|---|---|"]
    for scenario, law in (("regulation", "regulation, corrected"), ("turning", "turning, ESC")):
        lim = doc.get("limits", {}).get(scenario) or {}
        rate, noise = lim.get("rate"), lim.get("noise")
        if not rate or not noise:
            lines.append(f"| {law} | n/a | n/a | n/a | n/a |")
            continue
        lines.append(f"| {law} | {_fmt(rate['limit'])} | {_fmt(rate['bracket'][1])} | "
                     f"{_fmt(noise['limit'])} | {_fmt(noise['bracket'][1])} |")
    return lines


def comparison_claims(doc: Metrics) -> list[Claim]:
    """Issue-16 claims from ``comparison/comparison.json`` (:func:`slipwmr.compare.compare`).

    One claim per world, regime and slip-aware law: ``holds`` iff the recorded verdict of
    the rule is "worth it" (the rule's numbers are in the result), and one per world that
    the optimal-control time is below every controller's settle time.
    """
    from slipwmr.compare import BASELINE, verdict_rows

    fig = ("comparison/compare.png",)
    rows: list[Claim] = []
    for i, r in enumerate(verdict_rows(doc)):
        sr, ms = r["success_rate"], r["median_settle_s"]
        rows.append(Claim(
            claim=f"(ours) Slip-aware control ({r['law']}) is worth it in the {r['world']} "
                  f"world, regime {r['regime']}: success rate >= the slip-ignorant "
                  "baseline's and median settle time <= 0.9 x the baseline's",
            section="beyond the paper (issue 16)",
            result=f"success {sr[r['law']]:.0%} vs {sr[BASELINE]:.0%}; median settle "
                   f"{_fmt(ms[r['law']], 's')} vs {_fmt(ms[BASELINE], 's')} "
                   f"({doc.get('mode', '?')} comparison)",
            verdict=HOLDS if r["worth_it"] else FAILS,
            evidence="comparison/comparison.json (tasks, split, gains, per-task metrics)",
            part="comparison", figures=fig if i == 0 else ()))
    for world, wd in doc["worlds"].items():
        solved = [o for o in wd["optimal"] if o.get("t_opt_s") is not None]
        bad = wd["lower_bound_violations"]
        rows.append(Claim(
            claim=f"(ours) The minimum-time parking optimum is a lower bound on every "
                  f"contender's settle time in the {world} world",
            section="beyond the paper (issue 16)",
            result=f"bound solved for {len(solved)} of {len(wd['optimal'])} test tasks; "
                   f"{len(bad)} settle time(s) below it",
            verdict=HOLDS if solved and not bad else FAILS,
            evidence="comparison/comparison.json (optimal, lower_bound_violations)",
            part="comparison"))
    turning = doc.get("turning") or {}
    tfig: tuple[str, ...] = ("comparison/compare_turning.png",)  # on the first claim only
    for world, wd in (turning.get("worlds") or {}).items():
        for reg, v in wd["verdicts"].items():
            for law, lv in v["by_law"].items():
                sr, rr = lv["success_rate"], lv["median_radius_over_optimal"]
                rows.append(Claim(
                    claim=f"(ours) Slip-aware turning ({law}) is worth it in the {world} "
                          f"world, regime {reg}: success rate >= the pure-rolling "
                          "reference's and median radius / optimum <= 0.9 x its",
                    section="beyond the paper (issue 16)",
                    result=f"success {sr[law]:.0%} vs {sr['pure_rolling']:.0%}; median "
                           f"radius / optimum {_fmt(rr[law], '')} vs "
                           f"{_fmt(rr['pure_rolling'], '')}",
                    verdict=HOLDS if lv["slip_aware_worth_it"] else FAILS,
                    evidence="comparison/comparison.json (turning)", part="comparison",
                    figures=tfig))
                tfig = ()
        solved = [o for o in wd["optimal"] if o.get("radius_opt_m") is not None]
        bad = wd["lower_bound_violations"]
        rows.append(Claim(
            claim=f"(ours) The steady-turn optimum is a lower bound on every turning "
                  f"contender's radius at the held speed in the {world} world",
            section="beyond the paper (issue 16)",
            result=f"optimum solved for {len(solved)} of {len(wd['optimal'])} test tasks; "
                   f"{len(bad)} radius(es) inside it",
            verdict=HOLDS if solved and not bad else FAILS,
            evidence="comparison/comparison.json (turning.optimal)", part="comparison"))
    return rows


def comparison_table(doc: Metrics) -> list[str]:
    """Markdown lines: the section "Is slip-aware control worth it?" (for ``extra_md``)."""
    from slipwmr.compare import report_section

    return report_section(doc)[0].splitlines()


# --- layout -------------------------------------------------------------------------------


@dataclass
class _Fig:
    """A figure placed in the report: its number, file and where it is shown."""

    number: int
    rel: str
    exists: bool
    shown_with: list[str] = field(default_factory=list)

    @property
    def anchor(self) -> str:
        return f"figure-{self.number}"


@dataclass
class _Layout:
    """Parts in order, claim numbers, figure numbers: one plan for both renderings."""

    parts: list[tuple[Part, list[tuple[str, Claim]], list[_Fig]]]
    figs: dict[str, _Fig]

    @staticmethod
    def plan(out_dir: Path, rows: Sequence[Claim], figures: Sequence[Path],
             parts: Sequence[Part]) -> _Layout:
        known = {p.key: p for p in parts}
        order = [p.key for p in parts]
        for c in rows:  # a part nobody declared: after the declared ones, before "other"
            if c.part not in known:
                known[c.part] = Part(c.part, c.part, "")
                order.insert(order.index("other") if "other" in order else len(order), c.part)
        files = [f.relative_to(out_dir).as_posix() for f in figures]
        cited = {rel for c in rows for rel in c.figures}
        content = []
        for key in order:
            claims = [c for c in rows if c.part == key]
            # figures no claim cites, placed by their first folder (the part's key)
            uncited = [rel for rel in files if rel not in cited and _part_of(rel, known) == key]
            if claims or uncited:
                content.append((known[key], claims, list(dict.fromkeys(uncited))))
        figs: dict[str, _Fig] = {}

        def place(rel: str, where: str) -> _Fig:
            if rel not in figs:
                figs[rel] = _Fig(len(figs) + 1, rel, (out_dir / rel).is_file())
            if where not in figs[rel].shown_with:
                figs[rel].shown_with.append(where)
            return figs[rel]

        plan = []
        for i, (part, claims, uncited) in enumerate(content, 1):
            numbered = []
            for j, c in enumerate(claims, 1):
                numbered.append((f"{i}.{j}", c))
                for rel in c.figures:
                    place(rel, f"{i}.{j}")
            plan.append((part, numbered, [place(rel, "") for rel in uncited]))
        return _Layout(plan, figs)


def _part_of(rel: str, parts: Mapping[str, Part]) -> str:
    first = rel.split("/", 1)[0] if "/" in rel else ""
    return first if first in parts else "other"


def _cell(text: str) -> str:
    """Text for a Markdown table cell (``|`` escaped)."""
    return text.replace("|", "\\|")


def _short(title: str) -> str:
    """A figure title up to its first colon or semicolon (for the index)."""
    return re.split(r"[:;]", title, maxsplit=1)[0]


def _slug(verdict: str) -> str:
    return "v-" + re.sub(r"[^a-z]+", "-", verdict.lower()).strip("-")


def _caption_text(f: _Fig) -> tuple[str, str, str]:
    """``(label, title, look-at)`` of a placed figure."""
    info = caption(f.rel)
    where = f"the paper's {info.paper_fig}" if info.paper_fig else "ours, not in the paper"
    run = f.rel.rsplit("/", 1)[0] if "/" in f.rel else "."
    return f"Figure {f.number}", f"{info.title} ({where}; run: {run}).", info.look_at


# --- rendering ----------------------------------------------------------------------------


def _markdown(layout: _Layout, rows: Sequence[Claim], errata: list[dict[str, Any]],
              extra: list[str]) -> str:
    cid = {id(c): n for _, claims, _ in layout.parts for n, c in claims}
    md = ["# slipwmr: does the paper hold up?", "",
          "Every verdict below is computed from the metrics files and the paper check "
          "(`slipwmr/report.py`); none is typed by hand. Each claim is shown with its "
          "figures; the index of figures is at the end.", "",
          "## Verdicts at a glance", "", "| # | claim | section | verdict |",
          "| --- | --- | --- | --- |"]
    for c in rows:
        n = cid[id(c)]
        md.append(f"| [{n}](#claim-{n}) | {_cell(c.claim)} | {_cell(c.section)} | "
                  f"**{c.verdict}** |")

    def fig_md(f: _Fig, first: bool) -> list[str]:
        label, title, look = _caption_text(f)
        if not f.exists:
            return [f"*{label} ({f.rel}) was not written by this run.*", ""]
        anchor = [f'<a id="{f.anchor}"></a>'] if first else []
        return [*anchor, f"![{label}: {Path(f.rel).stem}]({f.rel})", "",
                f"*{label}. {title} Look at: {look}.*", ""]

    shown: set[str] = set()
    for i, (part, claims, uncited) in enumerate(layout.parts, 1):
        md += ["", f"## {i}. {part.title}", ""]
        if part.intro:
            md += [part.intro, ""]
        for n, c in claims:
            md += [f'<a id="claim-{n}"></a>', "", f"### {n} {c.claim}", "",
                   f"- **verdict: {c.verdict}**", f"- paper: {c.section}",
                   f"- our result: {c.result}", f"- evidence: {c.evidence}", ""]
            for rel in c.figures:
                md += fig_md(layout.figs[rel], rel not in shown)
                shown.add(rel)
        if uncited:
            md += ["### Further figures of this part", ""]
            for f in uncited:
                md += fig_md(f, True)
                shown.add(f.rel)
        if part.key == "paper check" and errata:
            md += ["### Errata found by the paper check", ""]
            md += [f"- **Eq. {e['eq']}** ({e['quantity']}, {e['verdict']}): {e['consequence']}"
                   for e in errata]
    if extra:
        md += ["", *extra]
    md += ["", "## Index of figures", "", "| figure | paper | shown with | file |",
           "| --- | --- | --- | --- |"]
    for f in layout.figs.values():
        info = caption(f.rel)
        where = ", ".join(f"claim {w}" for w in f.shown_with if w) or "further figures"
        md.append(f"| [Figure {f.number}](#{f.anchor}) {_cell(_short(info.title))} | "
                  f"{info.paper_fig or 'ours'} | {where} | `{f.rel}` |")
    return "\n".join(md) + "\n"


_CSS = """body{font-family:sans-serif;max-width:1150px;margin:auto;padding:0 1em;color:#222}
td,th{border:1px solid #ccc;padding:4px;vertical-align:top}table{border-collapse:collapse}
.claim{border-left:6px solid #999;padding:.2em 1em;margin:1.2em 0;background:#fafafa}
.claim.v-holds{border-color:#2a2}.claim.v-holds-only-after-correction{border-color:#d90}
.claim.v-fails{border-color:#c22}.badge{padding:2px 6px;border-radius:4px;font-weight:bold}
.badge.v-holds{background:#dfd}.badge.v-holds-only-after-correction{background:#ffe3a8}
.badge.v-fails{background:#fdd}.figs{display:flex;flex-wrap:wrap;gap:12px}
figure{margin:0;flex:1 1 46%;max-width:48%;background:#fff;border:1px solid #ddd;padding:6px}
figure.wide{flex-basis:100%;max-width:100%}img{max-width:100%;display:block;margin:auto}
figcaption{font-size:.85em;color:#333}.muted{color:#777;font-size:.85em}
dl{display:grid;grid-template-columns:8em 1fr;margin:.3em 0}dt{font-weight:bold}dd{margin:0}"""


def _html(layout: _Layout, rows: Sequence[Claim], errata: list[dict[str, Any]],
          out_dir: Path) -> str:
    e = html.escape
    cid = {id(c): n for _, claims, _ in layout.parts for n, c in claims}
    data: dict[str, str] = {}

    def src(rel: str) -> str:
        if rel not in data:
            mime = "image/gif" if rel.lower().endswith(".gif") else "image/png"
            data[rel] = (f"data:{mime};base64,"
                         f"{base64.b64encode((out_dir / rel).read_bytes()).decode()}")
        return data[rel]

    def fig_html(f: _Fig, first: bool) -> str:
        label, title, look = _caption_text(f)
        if not f.exists:
            return f"<p class='muted'>{e(label)} ({e(f.rel)}) was not written by this run.</p>"
        wide = " class='wide'" if f.rel.lower().endswith(".gif") else ""
        anchor = f" id='{f.anchor}'" if first else ""
        return (f"<figure{anchor}{wide}><img alt='{e(label)}: {e(Path(f.rel).stem)}' "
                f"src='{src(f.rel)}'><figcaption><b>{e(label)}.</b> {e(title)} "
                f"<b>Look at:</b> {e(look)}.</figcaption></figure>")

    summary = "".join(
        f"<tr><td><a href='#claim-{cid[id(c)]}'>{cid[id(c)]}</a></td><td>{e(c.claim)}</td>"
        f"<td>{e(c.section)}</td><td><span class='badge {_slug(c.verdict)}'>{e(c.verdict)}"
        f"</span></td></tr>" for c in rows)
    body = [f"<h1>slipwmr: does the paper hold up?</h1><p>Every verdict is computed from "
            f"the metrics files and the paper check (slipwmr/report.py); none is typed by "
            f"hand. Each claim is shown with its figures; the <a href='#index'>index of "
            f"figures</a> is at the end.</p><h2>Verdicts at a glance</h2><table><tr><th>#</th>"
            f"<th>claim</th><th>section</th><th>verdict</th></tr>{summary}</table>"]
    shown: set[str] = set()
    for i, (part, claims, uncited) in enumerate(layout.parts, 1):
        body.append(f"<h2>{i}. {e(part.title)}</h2>")
        if part.intro:
            body.append(f"<p>{e(part.intro)}</p>")
        for n, c in claims:
            figs = []
            for rel in c.figures:
                figs.append(fig_html(layout.figs[rel], rel not in shown))
                shown.add(rel)
            body.append(
                f"<section class='claim {_slug(c.verdict)}' id='claim-{n}'><h3>{n} "
                f"{e(c.claim)}</h3><dl><dt>verdict</dt><dd><span class='badge "
                f"{_slug(c.verdict)}'>{e(c.verdict)}</span></dd><dt>paper</dt>"
                f"<dd>{e(c.section)}</dd><dt>our result</dt><dd>{e(c.result)}</dd>"
                f"<dt>evidence</dt><dd>{e(c.evidence)}</dd></dl>"
                f"<div class='figs'>{''.join(figs)}</div></section>")
        if uncited:
            body.append("<h3>Further figures of this part</h3><div class='figs'>"
                        + "".join(fig_html(f, True) for f in uncited) + "</div>")
            shown.update(f.rel for f in uncited)
        if part.key == "paper check" and errata:
            body.append("<h3>Errata found by the paper check</h3><ul>" + "".join(
                f"<li><b>Eq. {e(x['eq'])}</b> ({e(x['quantity'])}, {e(x['verdict'])}): "
                f"{e(x['consequence'])}</li>" for x in errata) + "</ul>")
    index = "".join(
        f"<tr><td><a href='#{f.anchor}'>Figure {f.number}</a></td>"
        f"<td>{e(_short(caption(f.rel).title))}</td>"
        f"<td>{e(caption(f.rel).paper_fig or 'ours')}</td><td>"
        + (", ".join(f"<a href='#claim-{w}'>claim {w}</a>" for w in f.shown_with if w)
           or "further figures") + f"</td><td><code>{e(f.rel)}</code></td></tr>"
        for f in layout.figs.values())
    body.append(f"<h2 id='index'>Index of figures</h2><table><tr><th>figure</th><th>shows</th>"
                f"<th>paper</th><th>shown with</th><th>file</th></tr>{index}</table>")
    return (f"<!doctype html><html lang='en'><head><meta charset='utf-8'><title>slipwmr report"
            f"</title><style>{_CSS}</style></head><body>{''.join(body)}</body></html>\n")


def _write_atomic(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    finally:
        Path(tmp).unlink(missing_ok=True)


def write(out_dir: Path, rows: list[Claim], figures: list[Path], errata: list[dict[str, Any]],
          extra_md: Callable[[], list[str]] | None = None,
          parts: Sequence[Part] | None = None) -> tuple[Path, Path]:
    """Write ``report.md`` and a self-contained ``report.html`` into ``out_dir``.

    Args:
        out_dir: the report folder; figure paths are taken relative to it.
        rows: the claims, in the order of the verdict summary.
        figures: every figure file of the run (PNG, GIF); those no claim cites are shown
            under "Further figures" of the part named by their first folder.
        errata: the paper-check items that do not hold (shown in the paper-check part).
        extra_md: more Markdown lines, placed before the index of figures.
        parts: the parts in order (default :data:`PARTS`).

    Returns:
        The two paths. Each file is written whole (temporary file, then ``os.replace``).
    """
    out_dir = Path(out_dir)
    layout = _Layout.plan(out_dir, rows, figures, PARTS if parts is None else parts)
    md_path, html_path = out_dir / "report.md", out_dir / "report.html"
    _write_atomic(md_path, _markdown(layout, rows, errata,
                                     extra_md() if extra_md is not None else []))
    _write_atomic(html_path, _html(layout, rows, errata, out_dir))
    return md_path, html_path


def figure_files(out_dir: Path) -> list[Path]:
    """Every figure and animation (``*.png``, ``*.gif``) under ``out_dir``, sorted."""
    return sorted(p for p in Path(out_dir).rglob("*")
                  if p.suffix.lower() in FIGURE_SUFFIXES and p.is_file()
                  and not p.name.startswith("."))


def load_json(path: Path) -> Any:
    """Read a JSON file (metrics, paper check)."""
    return json.loads(Path(path).read_text())
