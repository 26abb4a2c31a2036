"""Issue 12, item 6: ``slipwmr animate RUN_DIR`` draws a run's top view into a GIF."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from slipwmr import animate as A
from slipwmr import cli
from slipwmr.errors import InvalidParameterError, UnsupportedPlatformError
from slipwmr.params import RobotParams
from slipwmr.turning import TyreParams


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A short turning run and a short regulation run, written by the CLI."""
    base = tmp_path_factory.mktemp("runs")
    turn, reg = base / "turn", base / "reg"
    assert cli.main(["turn", "--out", str(turn), "--t-final", "2", "--no-references",
                     "--no-plots"]) == 0
    assert cli.main(["regulate", "--out", str(reg), "--t-final", "10", "--no-baseline",
                     "--no-plots"]) == 0
    return {"turning": turn, "regulation": reg}


def _frames(path: Path) -> list[np.ndarray]:
    with Image.open(path) as im:
        out = []
        for k in range(im.n_frames):
            im.seek(k)
            out.append(np.asarray(im.convert("RGB"), dtype=float))
    return out


@pytest.mark.parametrize("kind", ["turning", "regulation"])
def test_gif_has_the_frames_and_they_move(runs: dict[str, Path], kind: str,
                                          tmp_path: Path) -> None:
    out = tmp_path / f"{kind}.gif"
    anim = A.animate(runs[kind], out, frames=50, fps=10)
    assert anim.path == out and out.is_file()
    assert anim.view.kind == kind
    frames = _frames(out)
    assert len(frames) == anim.frames == 50
    first, last = frames[0], frames[-1]
    assert first.shape[0] > 200 and first.shape[1] > 500
    assert first.std() > 10, "the first frame is blank"
    # the robot moved: the first and last frames differ in many pixels
    assert np.mean(np.any(first != last, axis=2)) > 0.002
    with Image.open(out) as im:
        assert im.info["duration"] == 100
    # no temporary file left beside it
    assert [p.name for p in tmp_path.iterdir()] == [out.name]


def test_turning_view_reads_geometry_and_friction_limits(runs: dict[str, Path]) -> None:
    v = A.load_run(runs["turning"])
    metrics = json.loads((runs["turning"] / "metrics.json").read_text())
    assert v.robot == RobotParams()  # a turning run records no [robot]: the defaults
    assert v.has_forces
    mu = metrics["tyre"]["mu"]
    w = v.robot.m * v.robot.g
    # friction limits: mu F_z per wheel (half the weight) and for the axle (the weight),
    # the Magic Formula peaks K1x, K1y as TyreParams.p_full builds them
    assert v.limits == pytest.approx({"F1": mu * w / 2, "F2": mu * w / 2, "F3": mu * w},
                                     rel=1e-12)
    pf = TyreParams(mu=mu).p_full(v.robot)
    assert v.limits["F3"] == pf["K1y"] and v.limits["F1"] == pf["K1x"]
    # the recorded forces stay within them (the tyre model cannot exceed its peak)
    for k, lim in v.limits.items():
        assert np.max(np.abs(v.cols[k])) <= lim * (1 + 1e-9)
    assert v.n == len(v.cols["t"]) > 100 and v.dropped_rows == 0


def test_regulation_view_takes_the_setup_robot(runs: dict[str, Path], tmp_path: Path) -> None:
    v = A.load_run(runs["regulation"])
    assert v.kind == "regulation" and v.limits is None and v.has_forces  # linear traction
    assert v.robot == RobotParams()
    # a run with another robot in its setup is drawn with that geometry
    other = tmp_path / "other"
    shutil.copytree(runs["regulation"], other)
    doc = json.loads((other / "metrics.json").read_text())
    doc["setup"]["robot"]["b"] = 0.3
    (other / "metrics.json").write_text(json.dumps(doc))
    assert A.load_run(other).robot.b == 0.3


def test_cli_writes_default_file_and_mp4_needs_ffmpeg(runs: dict[str, Path], tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    run_dir = tmp_path / "t"
    shutil.copytree(runs["turning"], run_dir)
    assert cli.main(["animate", str(run_dir), "--frames", "5"]) == 0
    assert len(_frames(run_dir / "animation.gif")) == 5
    assert "5 frames" in capsys.readouterr().out
    from matplotlib import animation

    if animation.writers.is_available("ffmpeg"):
        mp4 = A.animate(run_dir, tmp_path / "a.mp4", frames=5)
        assert mp4.path.stat().st_size > 1000
    else:
        with pytest.raises(UnsupportedPlatformError, match="ffmpeg"):
            A.animate(run_dir, tmp_path / "a.mp4", frames=5)
        assert not (tmp_path / "a.mp4").exists()


def _bad_dir(tmp_path: Path, runs: dict[str, Path], how: str) -> Path:
    d = tmp_path / how
    if how == "missing":
        return d
    shutil.copytree(runs["turning"], d)
    csv = d / "trajectory.csv"
    lines = csv.read_text().splitlines()
    if how == "no_csv":
        csv.unlink()
    elif how == "bad_header":
        csv.write_text("\n".join([lines[0].replace("x0 [m]", "x0"), *lines[1:]]))
    elif how == "missing_column":
        cells = lines[0].split(",")
        i = cells.index("eta_dot [m/s]")
        csv.write_text("\n".join(",".join(c for j, c in enumerate(r.split(",")) if j != i)
                                 for r in lines))
    elif how == "wrong_unit":
        csv.write_text("\n".join([lines[0].replace("v1 [m/s]", "v1 [N]"), *lines[1:]]))
    elif how == "not_a_number":
        csv.write_text("\n".join([lines[0], lines[1].replace(",", ",abc,", 1), *lines[2:]]))
    elif how == "one_row":
        csv.write_text("\n".join(lines[:2]))
    elif how == "bad_metrics":
        (d / "metrics.json").write_text("{not json")
    elif how == "bad_mu":
        doc = json.loads((d / "metrics.json").read_text())
        doc["tyre"]["mu"] = -1.0
        (d / "metrics.json").write_text(json.dumps(doc))
    return d


@pytest.mark.parametrize("how, match", [
    ("missing", "not a folder"), ("no_csv", "no trajectory.csv"),
    ("bad_header", "not 'name \\[unit\\]'"), ("missing_column", "missing column.*eta_dot"),
    ("wrong_unit", "'v1' has unit 'N'"), ("not_a_number", "not a number"),
    ("one_row", "at least 2"), ("bad_metrics", "cannot read"), ("bad_mu", "tyre.mu"),
])
def test_bad_run_dir_is_a_typed_error_and_exit_2(runs: dict[str, Path], tmp_path: Path,
                                                 how: str, match: str,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    d = _bad_dir(tmp_path, runs, how)
    out = tmp_path / "keep.gif"
    out.write_bytes(b"an earlier file")
    with pytest.raises(InvalidParameterError, match=match):
        A.animate(d, out)
    assert cli.main(["animate", str(d), "--out", str(out)]) == 2
    assert "invalid input" in capsys.readouterr().err
    assert out.read_bytes() == b"an earlier file"  # whole or not at all
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []


@pytest.mark.parametrize("kw, match", [
    ({"fps": 0}, "fps"), ({"fps": float("nan")}, "fps"), ({"fps": 2.5}, "fps"),
    ({"frames": 1}, "frames"), ({"dpi": float("inf")}, "dpi"),
    ({"frames": 2.5}, "frames"), ({"dpi": -1}, "dpi"), ({"out": "x.png"}, ".gif or .mp4"),
])
def test_bad_options(runs: dict[str, Path], tmp_path: Path, kw: dict[str, object],
                     match: str) -> None:
    kw = dict(kw)
    out = Path(tmp_path / str(kw.pop("out", "a.gif")))
    with pytest.raises(InvalidParameterError, match=match):
        A.animate(runs["turning"], out, **kw)  # type: ignore[arg-type]
    assert not out.exists()


def test_frames_are_evenly_spaced_in_time() -> None:
    t = np.linspace(0.0, 10.0, 1001)
    idx = A._frames(t, 50)
    assert len(idx) == 50 and idx[0] == 0 and idx[-1] == 1000
    assert np.allclose(np.diff(t[idx]), 10.0 / 49, atol=0.011)
    assert list(A._frames(t[:7], 50)) == list(range(7))
    # the lateral-slip magnification: a power of ten making it >= 15 % of the speed
    assert A._magnification(0.0027, 0.37) == 100.0
    assert A._magnification(0.4, 2.4) == 1.0 and A._magnification(0.3, 2.4) == 10.0
    assert A._nice(0.37 / 2) == 0.1 and A._nice(25.0) == 20.0
