"""``slipwmr animate RUN_DIR``: watch a run from above.

Reads a run folder written by ``slipwmr regulate --out DIR`` or ``slipwmr turn --out
DIR`` (its ``trajectory.csv`` and, for the parameters, its ``metrics.json``) and draws,
frame by frame:

* the top view: the axle centre ``P_o`` and its path, the centre of mass ``P_c`` a
  distance ``d`` ahead, both wheels (wheel 1 is the **right** wheel, at ``-b`` along
  the body ``y`` axis; see ``derive/symbols.py``) drawn ``2 r`` long;
* the velocity of each wheel centre (``v_i`` along the body, ``eta_dot`` across it),
  with its lateral-slip part ``eta_dot`` drawn again on its own, magnified by the
  factor named in the legend when it would be too small to see;
* the traction forces: ``F1``, ``F2`` (along the body, at each wheel) and ``F3``
  (across the body, at ``P_o``: the axle's total lateral force), as arrows and as
  bars against their friction limits ``mu F_z``: ``K1x = mu m g / 2`` per wheel and
  ``K1y = mu m g`` for the axle, the Magic Formula peaks of Eq. 6 as
  :meth:`slipwmr.turning.TyreParams.p_full` builds them. Regulation runs use the
  design model's linear traction (Eq. 8), which has no friction limit: there the
  bars show ``|F|`` in newtons on a log axis (four decades below the run's largest
  force) and say so.

Columns are found by name in the CSV header (``name [unit]``); ``x0, y0, phi,
eta_dot, v1, v2`` are required, ``F1, F2, F3`` (forces), ``sa, sr1, sr2`` are drawn
where present. The geometry ``b, d, r`` (and ``m, g`` for the limits) come from
``metrics.json`` (``setup.robot`` of a regulation run, ``robot`` where a run records
it) or :class:`slipwmr.params.RobotParams`'s defaults; ``mu`` from its ``tyre``.

Note (drawing only): the body-to-world rotation of the wheel positions and velocities
is plotting geometry on the recorded states, not a model equation; every number drawn
is a recorded column or a parameter.

The file is written whole or not at all (a temporary file in the target folder, then
``os.replace``). ``.gif`` uses matplotlib's Pillow writer; ``.mp4`` needs ``ffmpeg``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import re
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from slipwmr.errors import InvalidParameterError, UnsupportedPlatformError
from slipwmr.params import RobotParams, override

__all__ = ["Animation", "RunView", "add_parser", "animate", "load_run", "reproduce", "run"]

_HEADER_RE = re.compile(r"^(?P<name>.*?)\s*\[(?P<unit>[^\]]*)\]$")
#: required columns and the units they may carry (angles: "1" or "rad")
REQUIRED: dict[str, tuple[str, ...]] = {
    "t": ("s",), "x0": ("m",), "y0": ("m",), "phi": ("1", "rad"), "eta_dot": ("m/s",),
    "v1": ("m/s",), "v2": ("m/s",),
}
FORCES: dict[str, tuple[str, ...]] = {"F1": ("N",), "F2": ("N",), "F3": ("N",)}
SLIPS: tuple[str, ...] = ("sa", "sr1", "sr2")
DEFAULT_FRAMES, DEFAULT_FPS, DEFAULT_DPI = 60, 12, 80
#: the animations ``slipwmr reproduce`` writes (:func:`reproduce`; the report cites them)
ANIM_REGULATION, ANIM_TURNING = "anim_regulation.gif", "anim_turning.gif"


@dataclass(frozen=True)
class RunView:
    """What :func:`animate` draws, read from a run folder.

    Attributes:
        run_dir: the folder.
        kind: ``"regulation"``, ``"turning"`` or ``"run"`` (neither recognised).
        label: a one-line title (law or controller, mu).
        cols: recorded columns by name (all rows, finite).
        units: unit of each column.
        robot: the geometry used (``b``, ``d``, ``r``; ``m``, ``g`` for the limits).
        limits: friction limits ``{"F1": K1x, "F2": K1x, "F3": K1y}`` [N], or ``None``
            when the run's traction has no limit (the linear design model).
        dropped_rows: rows left out because a required value was not finite.
    """

    run_dir: Path
    kind: str
    label: str
    cols: dict[str, NDArray[np.float64]]
    units: dict[str, str]
    robot: RobotParams
    limits: dict[str, float] | None
    dropped_rows: int = 0

    @property
    def has_forces(self) -> bool:
        """True when ``F1, F2, F3`` are all recorded."""
        return all(k in self.cols for k in FORCES)

    @property
    def n(self) -> int:
        """Number of rows."""
        return len(self.cols["t"])


@dataclass(frozen=True)
class Animation:
    """What :func:`animate` wrote.

    Attributes:
        path: the file.
        frames: frames drawn.
        seconds: wall time of drawing and writing [s].
        view: the run drawn.
    """

    path: Path
    frames: int
    seconds: float
    view: RunView = field(repr=False)


# --- reading ------------------------------------------------------------------------------


def _read_csv(path: Path) -> tuple[list[str], list[str], NDArray[np.float64]]:
    try:
        with path.open(newline="") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError) as exc:
        raise InvalidParameterError(f"cannot read {path}: {exc}") from exc
    if not rows:
        raise InvalidParameterError(f"{path} is empty (no header row)")
    names, units = [], []
    for cell in rows[0]:
        m = _HEADER_RE.match(cell.strip())
        if m is None:
            raise InvalidParameterError(f"{path}: header cell {cell!r} is not 'name [unit]'")
        names.append(m["name"])
        units.append(m["unit"])
    body = [r for r in rows[1:] if r]
    try:
        data = np.array([[float(v) for v in r] for r in body], dtype=float)
    except ValueError as exc:
        raise InvalidParameterError(f"{path}: a value is not a number ({exc})") from exc
    if any(len(r) != len(names) for r in body):
        raise InvalidParameterError(f"{path}: a row has not {len(names)} values like the header")
    return names, units, data.reshape(len(body), len(names))


def _read_metrics(path: Path) -> dict[str, Any]:
    if not path.exists():
        return {}
    try:
        doc = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InvalidParameterError(f"cannot read {path}: {exc}") from exc
    if not isinstance(doc, dict):
        raise InvalidParameterError(f"{path}: expected a JSON object, got {type(doc).__name__}")
    return doc


def _section(doc: dict[str, Any], *keys: str) -> dict[str, Any] | None:
    for key in keys:
        cur: Any = doc
        for part in key.split("."):
            cur = cur.get(part) if isinstance(cur, dict) else None
        if isinstance(cur, dict):
            return cur
    return None


def load_run(run_dir: str | Path) -> RunView:
    """Read ``trajectory.csv`` and ``metrics.json`` of a run folder.

    Args:
        run_dir: a folder written by ``slipwmr regulate --out`` or ``slipwmr turn --out``.

    Raises:
        InvalidParameterError: the folder or its CSV is missing, a header cell is not
            ``name [unit]``, a required column is missing or has the wrong unit, fewer
            than two rows are finite, or ``metrics.json`` holds invalid parameters.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InvalidParameterError(f"RUN_DIR {run_dir}: not a folder (expected the --out "
                                    f"folder of 'slipwmr regulate' or 'slipwmr turn')")
    csv_path = run_dir / "trajectory.csv"
    if not csv_path.is_file():
        raise InvalidParameterError(f"RUN_DIR {run_dir}: no trajectory.csv in it (expected the "
                                    f"--out folder of 'slipwmr regulate' or 'slipwmr turn')")
    names, units, data = _read_csv(csv_path)
    unit_of = dict(zip(names, units, strict=True))
    missing = [c for c in REQUIRED if c not in unit_of]
    if missing:
        raise InvalidParameterError(f"{csv_path}: missing column(s) {missing}; a run has "
                                    f"{list(REQUIRED)} (found {names})")
    for col, ok in {**REQUIRED, **FORCES}.items():
        if col in unit_of and unit_of[col] not in ok:
            raise InvalidParameterError(f"{csv_path}: column {col!r} has unit "
                                        f"{unit_of[col]!r}, expected {' or '.join(ok)}")
    want = [c for c in [*REQUIRED, *FORCES, *SLIPS] if c in unit_of]
    idx = [names.index(c) for c in want]
    finite = np.all(np.isfinite(data[:, idx]), axis=1) if len(data) else np.zeros(0, bool)
    if int(finite.sum()) < 2:
        raise InvalidParameterError(f"{csv_path}: {int(finite.sum())} row(s) with finite "
                                    f"values; at least 2 are needed to draw a run")
    cols = {c: data[finite, i] for c, i in zip(want, idx, strict=True)}

    metrics = _read_metrics(run_dir / "metrics.json")
    robot = override(RobotParams(), _section(metrics, "robot", "setup.robot"), "robot")
    tyre = _section(metrics, "tyre")
    limits = None
    if tyre is not None:
        from slipwmr.turning import TyreParams

        pf = override(TyreParams(), tyre, "tyre").p_full(robot)
        limits = {"F1": pf["K1x"], "F2": pf["K1x"], "F3": pf["K1y"]}
    if "law" in metrics or _section(metrics, "setup.traction") is not None:
        kind, label = "regulation", f"regulation, law {metrics.get('law', '?')}"
    elif tyre is not None or "controller" in metrics:
        kind = "turning"
        mu = tyre.get("mu") if tyre is not None else metrics.get("mu")
        label = f"turning, {metrics.get('controller', 'esc')}, mu = {mu}"
    else:
        kind, label = "run", run_dir.name
    return RunView(run_dir, kind, label, cols, {c: unit_of[c] for c in want}, robot, limits,
                   int((~finite).sum()))


# --- drawing ------------------------------------------------------------------------------


def _frames(t: NDArray[np.float64], frames: int) -> NDArray[np.int64]:
    """Row indices of ``frames`` instants evenly spaced in time (all rows if fewer)."""
    if len(t) <= frames:
        return np.arange(len(t))
    idx = np.searchsorted(t, np.linspace(t[0], t[-1], frames))
    return np.unique(np.clip(idx, 0, len(t) - 1))


def _magnification(small: float, big: float) -> float:
    """A power of ten that makes ``small`` at least 15 % of ``big`` (1 if it already is)."""
    if small <= 0 or big <= 0 or small >= 0.15 * big:
        return 1.0
    return float(10 ** math.ceil(math.log10(0.15 * big / small)))


def _box(cx: float, cy: float, ex: NDArray[np.float64], ey: NDArray[np.float64],
         x0: float, x1: float, y0: float, y1: float) -> NDArray[np.float64]:
    c = np.array([cx, cy])
    return np.array([c + a * ex + b * ey for a, b in ((x0, y0), (x1, y0), (x1, y1), (x0, y1))])


class _Scene:
    """The figure and the artists moved per frame.

    Three panels: the whole path (overview), a close-up that follows the robot (body,
    wheels, velocity and force arrows with their scale keys) and the force bars.
    """

    def __init__(self, view: RunView, figsize: tuple[float, float], dpi: float,
                 blit: bool) -> None:
        from slipwmr.plotting import pyplot

        plt = pyplot()  # selects Agg before anything else of matplotlib is used
        from matplotlib.patches import Polygon

        self.view, c, rb = view, view.cols, view.robot
        self.fig = plt.figure(figsize=figsize, dpi=dpi)
        self.blit = blit
        forces = view.has_forces
        x, y = c["x0"], c["y0"]
        # overview: the whole path, the path so far and the robot's outline
        self.ov = self.fig.add_axes((0.045, 0.25, 0.27, 0.62))
        pad = rb.b + rb.d + rb.r
        self.ov.set_xlim(float(x.min()) - pad, float(x.max()) + pad)
        self.ov.set_ylim(float(y.min()) - pad, float(y.max()) + pad)
        self.ov.set_aspect("equal", adjustable="box")
        self.ov.plot(x, y, color="0.8", lw=0.8)
        (self.trail,) = self.ov.plot([], [], color="tab:blue", lw=1.2, label="path of P_o")
        self.ov.set_title("path", fontsize=7)
        # close-up: a window of half-width ``half`` centred on P_o
        self.cu = self.fig.add_axes((0.35, 0.25, 0.3, 0.62))
        self.half = 3.2 * rb.b + rb.d + rb.r
        self.cu.set_aspect("equal")
        self.cu.set_xlim(-self.half, self.half)
        self.cu.set_ylim(-self.half, self.half)
        self.cu.set_title("close-up around P_o (moves with the robot)", fontsize=7)
        for ax in (self.ov, self.cu):
            ax.tick_params(labelsize=6)
            ax.set_xlabel(f"x [{view.units['x0']}]", fontsize=6, labelpad=1)
        self.ov.set_ylabel(f"y [{view.units['y0']}]", fontsize=6, labelpad=1)
        self.cu_path = self.cu.plot([], [], color="0.75", lw=0.8)[0]
        self.body = Polygon(np.zeros((4, 2)), closed=True, fc="0.88", ec="k", lw=0.8, zorder=3)
        self.body_ov = Polygon(np.zeros((4, 2)), closed=True, fc="0.6", ec="k", lw=0.5,
                               zorder=3)
        self.ov.add_patch(self.body_ov)
        self.wheels = [Polygon(np.zeros((4, 2)), closed=True, fc=fc, ec="k", lw=0.6, zorder=4)
                       for fc in ("tab:red", "tab:green")]
        for p in (self.body, *self.wheels):
            self.cu.add_patch(p)
        (self.pc,) = self.cu.plot([], [], "ko", ms=3, zorder=5, label="P_c (centre of mass)")
        # arrow scales: the largest wheel speed spans 2 b, the largest force (or the
        # friction limit) spans 2 b; the keys say how long 1 unit is
        vmax = float(np.max(np.hypot(np.maximum(np.abs(c["v1"]), np.abs(c["v2"])),
                                     c["eta_dot"])))
        self.sv = 2 * rb.b / vmax if vmax > 0 else 1.0
        self.mag = _magnification(float(np.max(np.abs(c["eta_dot"]))), vmax)
        kw: dict[str, Any] = dict(angles="xy", scale_units="xy", zorder=6, width=0.012)
        z2, o2 = np.zeros(2), np.full(2, 1e-9)  # non-zero: zero vectors make quiver warn
        self.q_vel = self.cu.quiver(z2, z2, o2, o2, color="tab:blue", scale=1 / self.sv, **kw,
                                    label="wheel velocity (wheel 1 = right, red)")
        lat = "its lateral slip part eta_dot" + (f" (x{self.mag:g})" if self.mag != 1 else "")
        self.q_lat = self.cu.quiver(z2, z2, o2, o2, color="tab:purple",
                                    scale=1 / (self.sv * self.mag), **kw, label=lat)
        vkey = _nice(vmax / 2)
        self._key(-0.93 * self.half, -0.9 * self.half, vkey * self.sv,
                  f"{vkey:g} {view.units['v1']}", "tab:blue")
        self.q_f: Any = None
        self.bars: Any = None
        self.text: Any = None
        if forces:
            fmax = (max(view.limits.values()) if view.limits else
                    float(max(np.max(np.abs(c[k])) for k in FORCES)))
            sf = 2 * rb.b / fmax if fmax > 0 else 1.0
            z3, o3 = np.zeros(3), np.full(3, 1e-9)
            self.q_f = self.cu.quiver(z3, z3, o3, o3, color="tab:orange", scale=1 / sf, **kw,
                                      label="traction F1, F2 (wheels), F3 (axle, at P_o)")
            fkey = _nice(fmax / 2)
            self._key(-0.93 * self.half, 0.88 * self.half, fkey * sf, f"{fkey:g} N",
                      "tab:orange")
            self._bar_panel()
        self.fig.legend(handles=[self.trail, self.pc, self.q_vel, self.q_lat,
                                 *([self.q_f] if self.q_f is not None else [])],
                        loc="lower left", bbox_to_anchor=(0.01, 0.0), ncol=3, fontsize=6,
                        frameon=False)
        self.title = self.fig.suptitle("", fontsize=8, y=0.985)
        self.moving: list[Any] = [self.trail, self.body_ov, self.cu_path, self.body,
                                  *self.wheels, self.pc, self.q_vel, self.q_lat, self.title]
        if self.q_f is not None and self.bars is not None and self.text is not None:
            self.moving += [self.q_f, *self.bars, self.text]
        self._bg: Any = None
        if blit:
            for art in self.moving:
                art.set_animated(True)

    def _key(self, x: float, y: float, length: float, label: str, color: str) -> None:
        """A fixed arrow in the close-up saying how long ``label`` is drawn."""
        self.cu.annotate("", xy=(x + length, y), xytext=(x, y),
                         arrowprops={"arrowstyle": "->", "color": color, "lw": 1.2})
        self.cu.text(x + length + 0.03 * self.half, y, f"= {label}", fontsize=6, va="center")

    def _bar_panel(self) -> None:
        view, c = self.view, self.view.cols
        self.bx = self.fig.add_axes((0.75, 0.5, 0.23, 0.37))
        names = ["F1 right", "F2 left", "F3 axle"]
        if view.limits:
            self.norm = dict(view.limits)
            self.bx.axvline(1.0, color="k", lw=1)
            self.bx.set_xlim(0, 1.15)
            self.bx.set_title("|F| / friction limit mu F_z", fontsize=7)
            self.lo = 0.0
        else:
            # no limit to compare with: |F| in N on a log axis spanning 4 decades
            self.norm = {k: 1.0 for k in FORCES}
            hi = float(max(np.max(np.abs(c[k])) for k in FORCES)) or 1.0
            self.lo = hi * 1e-4
            self.bx.set_xscale("log")
            self.bx.set_xlim(self.lo, 1.5 * hi)
            self.bx.set_title("|F| [N] (linear traction, Eq. 8:\nno friction limit)",
                              fontsize=7)
        self.bars = self.bx.barh(names, [0, 0, 0], left=self.lo,
                                 color=["tab:red", "tab:green", "tab:orange"])
        self.bx.invert_yaxis()
        self.bx.tick_params(labelsize=6)
        self.text = self.fig.text(0.69, 0.05, "", fontsize=6, family="monospace", va="bottom")

    def show(self, i: int) -> None:
        """Make row ``i`` the figure's content (blitting onto the static background)."""
        self.draw(i)
        if not self.blit:
            return
        canvas: Any = self.fig.canvas
        if self._bg is None:
            canvas.draw()
            self._bg = canvas.copy_from_bbox(self.fig.bbox)
        canvas.restore_region(self._bg)
        for art in self.moving:
            (art.axes or self.fig).draw_artist(art)

    def draw(self, i: int) -> None:
        """Move every artist to row ``i``."""
        c, rb = self.view.cols, self.view.robot
        x, y, phi, eta = (float(c[k][i]) for k in ("x0", "y0", "phi", "eta_dot"))
        ex, ey = np.array([math.cos(phi), math.sin(phi)]), np.array([-math.sin(phi), math.cos(phi)])
        self.trail.set_data(c["x0"][: i + 1], c["y0"][: i + 1])
        outline = (-0.6 * rb.b, rb.d + 0.6 * rb.b, -rb.b, rb.b)
        self.body_ov.set_xy(_box(x, y, ex, ey, *outline))
        # the close-up is drawn in coordinates relative to P_o
        self.cu_path.set_data(c["x0"][: i + 1] - x, c["y0"][: i + 1] - y)
        self.body.set_xy(_box(0.0, 0.0, ex, ey, -0.6 * rb.b, rb.d + 0.6 * rb.b, -0.75 * rb.b,
                              0.75 * rb.b))
        # wheel 1 is the right wheel: -b along body y
        centres = np.array([-rb.b * ey, rb.b * ey])
        wt = max(0.25 * rb.r, 0.1 * rb.b)
        for p, w in zip(self.wheels, centres, strict=True):
            p.set_xy(_box(w[0], w[1], ex, ey, -rb.r, rb.r, -wt / 2, wt / 2))
        self.pc.set_data([rb.d * ex[0]], [rb.d * ex[1]])
        vel = np.array([float(c["v1"][i]) * ex + eta * ey, float(c["v2"][i]) * ex + eta * ey])
        self.q_vel.set_offsets(centres)
        self.q_vel.set_UVC(vel[:, 0], vel[:, 1])
        self.q_lat.set_offsets(centres)
        self.q_lat.set_UVC(np.full(2, eta * ey[0]), np.full(2, eta * ey[1]))
        t = float(c["t"][i])
        self.title.set_text(f"{self.view.label}   t = {t:.2f} {self.view.units['t']}")
        if self.q_f is None or self.bars is None or self.text is None:
            return
        f = {k: float(c[k][i]) for k in FORCES}
        self.q_f.set_offsets(np.array([centres[0], centres[1], [0.0, 0.0]]))
        fv = np.array([f["F1"] * ex, f["F2"] * ex, f["F3"] * ey])
        self.q_f.set_UVC(fv[:, 0], fv[:, 1])
        for bar, k in zip(self.bars, FORCES, strict=True):
            bar.set_width(max(min(abs(f[k]) / self.norm[k], 1.15) - self.lo, 0.0)
                          if self.view.limits else max(abs(f[k]), self.lo) - self.lo)
        lines = [f"v1 {c['v1'][i]:+.3f}  v2 {c['v2'][i]:+.3f} m/s", f"eta_dot {eta:+.4f} m/s",
                 "  ".join(f"{k} {f[k]:+.3g}" for k in FORCES) + " N"]
        if all(k in c for k in SLIPS):
            lines.append(f"sa {c['sa'][i]:+.4f}  sr1 {c['sr1'][i]:+.3g}  sr2 {c['sr2'][i]:+.3g}")
        self.text.set_text("\n".join(lines))


def _nice(x: float) -> float:
    """The largest 1, 2 or 5 times a power of ten not above ``x`` (for arrow keys)."""
    if not (x > 0 and math.isfinite(x)):
        return 1.0
    e = 10 ** math.floor(math.log10(x))
    return float(max(k * e for k in (1, 2, 5) if k * e <= x))


def _blit_pillow_writer(fps: int) -> Any:
    """matplotlib's Pillow writer, grabbing the blitted canvas instead of redrawing it.

    Every frame is mapped to one shared 128-colour palette (made from four frames
    spread over the run) instead of an adaptive palette per frame: about 20 ms a
    frame faster, and a smaller file.
    """
    from matplotlib.animation import PillowWriter
    from PIL import Image

    class _BlitPillowWriter(PillowWriter):
        _frames: list[Any]

        def grab_frame(self, **savefig_kwargs: Any) -> None:
            canvas: Any = self.fig.canvas
            rgba = np.asarray(canvas.buffer_rgba())
            self._frames.append(Image.fromarray(np.ascontiguousarray(rgba[..., :3])))

        def finish(self) -> None:
            fr = self._frames
            picks = sorted({0, len(fr) // 3, 2 * len(fr) // 3, len(fr) - 1})
            montage = Image.fromarray(np.vstack([np.asarray(fr[k]) for k in picks]))
            pal = montage.quantize(colors=128, method=Image.Quantize.FASTOCTREE)
            self._frames = [im.quantize(palette=pal, dither=Image.Dither.NONE) for im in fr]
            super().finish()

    return _BlitPillowWriter(fps=fps)


def animate(run_dir: str | Path, out: str | Path | None = None, *, fps: int = DEFAULT_FPS,
            frames: int = DEFAULT_FRAMES, dpi: float = DEFAULT_DPI,
            figsize: tuple[float, float] = (8.4, 3.5)) -> Animation:
    """Draw a run's top view into a GIF (or MP4 where ffmpeg exists).

    Args:
        run_dir: the run folder (``trajectory.csv``, ``metrics.json``).
        out: the file to write, ``.gif`` or ``.mp4`` (default ``RUN_DIR/animation.gif``).
        fps: frames per second of the file.
        frames: how many instants to draw, evenly spaced in time (all rows if fewer).
        dpi: resolution of each frame (with ``figsize`` in inches).
        figsize: figure size in inches.

    Returns:
        The file written, the number of frames and the wall time.

    Raises:
        InvalidParameterError: a bad folder or CSV (see :func:`load_run`), or a bad
            ``fps``, ``frames``, ``dpi`` or file suffix.
        UnsupportedPlatformError: ``.mp4`` asked for and ffmpeg is not on the PATH.
    """
    t0 = time.perf_counter()
    if not (isinstance(dpi, (int, float)) and math.isfinite(dpi) and dpi > 0):
        raise InvalidParameterError(f"dpi = {dpi!r}: must be a finite number > 0")
    for name, val, lo in (("fps", fps, 1), ("frames", frames, 2)):
        if isinstance(val, bool) or not isinstance(val, int) or val < lo:
            raise InvalidParameterError(f"{name} = {val!r}: must be an integer >= {lo}")
    out = Path(out) if out is not None else Path(run_dir) / "animation.gif"
    suffix = out.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise InvalidParameterError(f"--out {out}: the file must end in .gif or .mp4")
    view = load_run(run_dir)

    from matplotlib import animation as mpl_anim

    if suffix == ".mp4":
        if not mpl_anim.writers.is_available("ffmpeg"):
            raise UnsupportedPlatformError(f"--out {out}: writing .mp4 needs ffmpeg on the PATH; "
                                           f"write a .gif instead")
        writer: Any = mpl_anim.FFMpegWriter(fps=fps, extra_args=["-pix_fmt", "yuv420p"])
    else:
        writer = _blit_pillow_writer(fps)
    idx = _frames(view.cols["t"], frames)
    # GIF: static parts drawn once, moving artists blitted per frame; MP4: the stock
    # ffmpeg writer redraws the whole figure per frame
    scene = _Scene(view, figsize, dpi, blit=suffix == ".gif")
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{out.stem}.", suffix=suffix, dir=out.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        with writer.saving(scene.fig, str(tmp), dpi):
            for i in idx:
                scene.show(int(i))
                writer.grab_frame()
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
        import matplotlib.pyplot as plt

        plt.close(scene.fig)
    return Animation(out, len(idx), time.perf_counter() - t0, view)


def reproduce(out: Path, regulation_law: str, note: Callable[[str], None] | None = None
              ) -> list[Path]:
    """``slipwmr reproduce``'s animations: the regulation run and the turn, one GIF each.

    Args:
        out: the reproduce folder (with ``regulation/<law>/`` and ``turning/`` written).
        regulation_law: the regulation law to draw (its folder).
        note: optional ``callable(str)`` for progress lines.

    Returns:
        ``[out/regulation/<law>/ANIM_REGULATION, out/turning/ANIM_TURNING]``.
    """
    paths = []
    for run_dir, name in ((out / "regulation" / regulation_law, ANIM_REGULATION),
                          (out / "turning", ANIM_TURNING)):
        a = animate(run_dir, run_dir / name)
        if note is not None:
            note(f"{a.path.relative_to(out)}: {a.frames} frames in {a.seconds:.1f} s")
        paths.append(a.path)
    return paths


# --- CLI ----------------------------------------------------------------------------------


def add_parser(subparsers: Any) -> None:
    """Register ``slipwmr animate``."""
    p = subparsers.add_parser("animate", help="watch a run: top view of body, wheels, wheel "
                                              "velocities and tyre forces (GIF/MP4)")
    p.add_argument("run_dir", type=Path, metavar="RUN_DIR",
                   help="the --out folder of 'slipwmr regulate' or 'slipwmr turn'")
    p.add_argument("--out", type=Path, default=None,
                   help="file to write, .gif or .mp4 (default RUN_DIR/animation.gif)")
    p.add_argument("--fps", type=int, default=DEFAULT_FPS,
                   help=f"frames per second ({DEFAULT_FPS})")
    p.add_argument("--frames", type=int, default=DEFAULT_FRAMES,
                   help=f"instants drawn, evenly spaced in time ({DEFAULT_FRAMES})")
    p.add_argument("--dpi", type=float, default=DEFAULT_DPI, help=f"resolution ({DEFAULT_DPI})")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """CLI body of ``slipwmr animate``."""
    a = animate(args.run_dir, args.out, fps=args.fps, frames=args.frames, dpi=args.dpi)
    dropped = f"; {a.view.dropped_rows} non-finite row(s) left out" if a.view.dropped_rows else ""
    print(f"animate: {a.view.label}: {a.frames} frames -> {a.path} ({a.seconds:.1f} s{dropped})")
    return 0
