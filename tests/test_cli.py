"""Issue 11.5, 11.7, 11.12a: exit codes, one-line messages, atomic output folders."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from slipwmr import cli
from slipwmr.outputs import MARKER, atomic_output_dir

FAST = {"regulate": ["--t-final", "1", "--no-plots", "--no-baseline"],
        "turn": ["--t-final", "0.2", "--no-plots", "--no-references"]}


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("slipwmr: "), err
    return lines[0]


def _toml(tmp_path: Path, data: str | bytes) -> str:
    f = tmp_path / "p.toml"
    f.write_bytes(data if isinstance(data, bytes) else data.encode())
    return str(f)


@pytest.mark.parametrize("cmd, argv, word", [
    ("regulate", ["--x0", "1000"], "x0"),
    ("regulate", ["--x0", "1e400"], "x0"),
    ("regulate", ["--t-final", "nan"], "t_final"),
    ("turn", ["--speed", "1e300"], "1e+300"),
    ("turn", ["--speed", "inf"], "speed"),
    ("turn", ["--mu", "nan"], "mu"),
    ("turn", ["--t-final", "1e-9"], "t_final"),
])
def test_bad_option_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str], cmd: str,
                            argv: list[str], word: str) -> None:
    out = tmp_path / "o"
    assert cli.main([cmd, *FAST[cmd], *argv, "--out", str(out)]) == 2
    assert word in _one_line_error(capsys)
    assert not out.exists()


@pytest.mark.parametrize("cmd", ["regulate", "turn"])
@pytest.mark.parametrize("data, word", [
    ("[robot]\nm = 1e308\n", "robot.m"),
    (b"[robot]\nm = 1\xff\n", "UTF-8"),
    ("[sim]\nt_final = \"long\"\n", "sim.t_final"),
    ("[tyre]\nmu = -0.5\n", "tyre.mu"),
    ("[traction]\nbeta = 5\n", "traction.beta"),
    ("[robot]\nm = 1" + "0" * 300 + "\n", "1e+300"),
])
def test_bad_file_exits_2_for_every_command(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                            cmd: str, data: str | bytes, word: str) -> None:
    out = tmp_path / "o"
    assert cli.main([cmd, *FAST[cmd], "--params", _toml(tmp_path, data), "--out", str(out)]) == 2
    line = _one_line_error(capsys)
    assert word in line and "0" * 20 not in line
    assert not out.exists()


@pytest.mark.parametrize("cmd", ["regulate", "turn", "reproduce"])
def test_out_that_cannot_be_used_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                         cmd: str) -> None:
    afile = tmp_path / "afile"
    afile.write_text("mine\n")
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("do not delete\n")
    for out in (afile, afile / "sub", mine):
        assert cli.main([cmd, *FAST.get(cmd, []), "--out", str(out)]) == 2
        assert "--out" in _one_line_error(capsys)
    assert afile.read_text() == "mine\n" and (mine / "thesis.tex").is_file()


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
@pytest.mark.parametrize("cmd", ["regulate", "turn", "reproduce"])
def test_read_only_out_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                               cmd: str) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        assert cli.main([cmd, *FAST.get(cmd, []), "--out", str(ro / "o")]) == 2
        assert "not writable" in _one_line_error(capsys)
    finally:
        ro.chmod(0o755)


def test_describe_unknown_function_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["describe", "bogus"]) == 2
    assert "unknown function 'bogus'" in _one_line_error(capsys)


def test_help_lists_exit_codes(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    text = capsys.readouterr().out
    for code in ("0", "2", "3", "4", "1", "130"):
        assert f"\n  {int(code):3d}  " in text, code
    assert "diverged" in text and "stale" in text


# --- atomic outputs -----------------------------------------------------------------


def test_rerun_without_plots_leaves_no_stale_figures(tmp_path: Path) -> None:
    out = tmp_path / "reg"
    assert cli.main(["regulate", "--t-final", "1", "--no-baseline", "--out", str(out)]) == 0
    assert list(out.glob("fig*.png"))
    (out / "note.txt").write_text("stale\n")
    assert cli.main(["regulate", *FAST["regulate"], "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted([MARKER, "metrics.json",
                                                           "trajectory.csv",
                                                           "trajectory.meta.json"])
    assert [p.name for p in tmp_path.iterdir()] == ["reg"]  # no temporary folder left


def test_failure_leaves_previous_result(tmp_path: Path,
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "turn"
    assert cli.main(["turn", *FAST["turn"], "--out", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    from slipwmr import turning

    def boom(*a: object, **k: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(turning, "bars", boom)  # after trajectory.csv is written
    assert cli.main(["turn", *FAST["turn"], "--out", str(out)]) == 130
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert [p.name for p in tmp_path.iterdir()] == ["turn"]


def test_atomic_output_dir_swaps_whole(tmp_path: Path) -> None:
    target = tmp_path / "t"
    with atomic_output_dir(target) as tmp:
        (tmp / "a").write_text("1")
        assert not target.exists()
    with pytest.raises(RuntimeError), atomic_output_dir(target) as tmp:
        (tmp / "b").write_text("2")
        raise RuntimeError
    assert sorted(p.name for p in target.iterdir()) == [MARKER, "a"]
    with atomic_output_dir(target) as tmp:
        (tmp / "b").write_text("2")
    assert sorted(p.name for p in target.iterdir()) == [MARKER, "b"]


def test_disk_full_is_not_bad_input(tmp_path: Path) -> None:
    """An OSError of the machine (ENOSPC) while writing: exit 1's SlipwmrError, not exit 2's
    InvalidParameterError; a folder that refuses the result (EACCES): exit 2. Both leave the
    previous result as it was."""
    import errno

    from slipwmr.errors import InvalidParameterError, SlipwmrError

    target = tmp_path / "t"
    with atomic_output_dir(target) as tmp:
        (tmp / "a").write_text("1")
    for code, exc_type in ((errno.ENOSPC, SlipwmrError), (errno.EACCES, InvalidParameterError)):
        with pytest.raises(SlipwmrError) as info, atomic_output_dir(target) as tmp:
            (tmp / "b").write_text("2")
            raise OSError(code, os.strerror(code))
        assert type(info.value) is exc_type, (code, info.value)
        assert os.strerror(code) in str(info.value)
        assert sorted(p.name for p in target.iterdir()) == [MARKER, "a"]
    assert [p.name for p in tmp_path.iterdir()] == ["t"]


def default_sigint() -> None:
    """``preexec_fn``: the child gets SIGINT's default disposition. A test run started in
    the background (``make test &``) has SIGINT ignored, the child inherits that, Python
    then installs no KeyboardInterrupt handler and Ctrl-C does nothing (measured: exit 0
    instead of 130 in a backgrounded CI rehearsal)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _spawn(argv: list[str]) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "slipwmr.cli", *argv], text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            preexec_fn=default_sigint)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupt_leaves_previous_result_intact(tmp_path: Path, sig: signal.Signals) -> None:
    """Ctrl-C or SIGTERM in the middle of a run: exit 130, one line, the previous result
    byte for byte, no partial folder."""
    out = tmp_path / "turn"
    argv = ["turn", "--t-final", "0.2", "--no-references", "--out", str(out)]
    assert cli.main(argv) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    # long enough to be still running at the signal
    proc = _spawn(["turn", "--t-final", "200", "--out", str(out)])
    deadline = time.monotonic() + 60
    while not any(p.name.startswith(".turn.tmp-") for p in tmp_path.iterdir()):
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.02)
    time.sleep(0.3)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert [p.name for p in tmp_path.iterdir()] == ["turn"]
    json.loads((out / "metrics.json").read_text())


@pytest.mark.parametrize("cmd", ["regulate", "turn", "reproduce"])
def test_unwritable_out_exits_2_even_as_root(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                             monkeypatch: pytest.MonkeyPatch, cmd: str) -> None:
    """The read-only case where root ignores permissions: a folder that access() calls
    unwritable, and a PermissionError while creating the temporary folder."""
    import slipwmr.outputs as O

    monkeypatch.setattr(O.os, "access", lambda *a, **k: False)
    assert cli.main([cmd, *FAST.get(cmd, []), "--out", str(tmp_path / "o")]) == 2
    assert "not writable" in _one_line_error(capsys)
    monkeypatch.undo()

    def denied(*a: object, **k: object) -> str:
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(O.tempfile, "mkdtemp", denied)
    assert cli.main([cmd, *FAST.get(cmd, []), "--out", str(tmp_path / "o")]) == 2
    assert "Permission denied" in _one_line_error(capsys)
    assert not (tmp_path / "o").exists()


def test_turn_too_short_to_fit_a_radius_exits_0_and_says_n_a(tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]
                                                              ) -> None:
    """A 0.1 s turn has no steady phase: its radius is undefined, written as null, shown
    as n/a (it used to crash the figure code with a None format)."""
    out = tmp_path / "t"
    assert cli.main(["turn", "--t-final", "0.1", "--out", str(out)]) == 0
    assert "radius n/a" in capsys.readouterr().out
    m = json.loads((out / "metrics.json").read_text())
    assert m["steady_radius_m"] is None and (out / "fig12_references.png").is_file()
