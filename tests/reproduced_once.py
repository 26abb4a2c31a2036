"""One ``slipwmr reproduce`` per test session, shared by the report tests.

``tests/test_report.py`` and ``tests/test_browser_report.py`` both read the same
reproduce folder; it is written once into the session's base temporary folder
(about 20 s on 2 cores) and reused.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from slipwmr import cli


def reproduced(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The folder of a ``slipwmr reproduce --out`` run (written on the first call)."""
    base = tmp_path_factory.getbasetemp() / "reproduced-once"
    out, done = base / "out", base / "done"
    if not done.exists():
        base.mkdir(parents=True, exist_ok=True)
        assert cli.main(["reproduce", "--out", str(out)]) == 0
        done.write_text("ok\n")
    return out
