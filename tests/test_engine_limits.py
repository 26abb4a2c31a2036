"""Issue 11.4 (engine part): runs that cannot fit are refused before running, with numbers.

Also: rows are streamed chunk by chunk, and a diverged run is not integrated further.
"""

from __future__ import annotations

import re
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import slipwmr.engine as E
import slipwmr.engine.run as R
from slipwmr.engine import ClosedLoop, simulate, simulate_batch
from slipwmr.errors import InvalidParameterError


@pytest.fixture(autouse=True)
def _private_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SLIPWMR_CACHE", str(tmp_path / "cache"))


def decay_loop() -> ClosedLoop:
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    return ClosedLoop(ca.Function("plant", [x, u], [-x + u], ["x", "u"], ["xdot"]),
                      ca.Function("ctrl", [x], [0 * x], ["x"], ["u"]))


def _no_long_numbers(msg: str) -> None:
    assert not re.search(r"\d{12,}", msg), msg  # 1e+300, never 300 digits


def test_absurd_step_counts_are_refused_with_the_numbers() -> None:
    """dt = 1e-9 over 200 s asks for 2e11 samples: refused at once (MAX_STEPS = 1e10)."""
    with pytest.raises(InvalidParameterError) as ei:
        simulate(decay_loop(), [1.0], None, None, 200.0, 1e-9, 1, record_every=1000,
                 backend="vm")
    msg = str(ei.value)
    assert "2e+11" in msg and "RK4 steps" in msg and "1e+10" in msg and "MAX_STEPS" in msg
    _no_long_numbers(msg)
    # substeps count: 1e9 samples x 20 substeps
    with pytest.raises(InvalidParameterError, match="2e\\+10 RK4 steps"):
        simulate(decay_loop(), [1.0], None, None, 1e6, 1e-3, 20, record_every=10**6)
    with pytest.raises(InvalidParameterError, match="1e\\+300") as e2:
        simulate(decay_loop(), [1.0], None, None, 1e300, 1e-3, 1)
    _no_long_numbers(str(e2.value))
    for bad in (float("inf"), float("nan"), -1.0):
        with pytest.raises(InvalidParameterError, match="t_final"):
            simulate(decay_loop(), [1.0], None, None, bad, 1e-3, 1)


def test_memory_is_estimated_against_the_machine_and_the_module_limit(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    loop = decay_loop()
    avail = E.memory_available()
    assert 0 < avail < 2**50
    # 1000 runs x 1e7 rows x 5 columns x 8 bytes = 400 GB: more than this machine has
    with pytest.raises(InvalidParameterError) as ei:
        simulate_batch(loop, np.ones((1000, 1)), None, None, 1e4, 1e-3, 1, backend="vm")
    msg = str(ei.value)
    assert "GiB" in msg and "1e+07 recorded rows" in msg and "1000 runs" in msg
    assert "available" in msg
    _no_long_numbers(msg)
    # the module-level limit: 1 MiB refuses 1e5 rows (4 MB), allows 1e3 rows
    monkeypatch.setattr(E, "MEMORY_LIMIT_BYTES", 2**20)
    assert R.MEMORY_LIMIT_BYTES == 2**20 and E.memory_limit() == 2**20
    with pytest.raises(InvalidParameterError, match="MEMORY_LIMIT_BYTES"):
        simulate(loop, [1.0], None, None, 100.0, 1e-3, 1, backend="vm")
    res = simulate(loop, [1.0], None, None, 1.0, 1e-3, 1, backend="vm")
    assert len(res) == 1001
    assert 0 < res.meta["memory_estimate_bytes"] <= 2**20


def test_rows_stream_by_chunks_and_a_diverged_run_stops_early(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """x' = x^2 from 1 blows up at t = 1 of a 100 s horizon: a few chunk calls, not 10."""
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    loop = ClosedLoop(ca.Function("plant", [x, u], [x * x + u], ["x", "u"], ["xdot"]),
                      ca.Function("ctrl", [x], [0 * x], ["x"], ["u"]))
    calls: list[tuple[int, ...]] = []
    real = R._call

    def counting(f: ca.Function, args: list[np.ndarray], outs: list[np.ndarray]) -> None:
        calls.append(outs[0].shape)
        real(f, args, outs)

    monkeypatch.setattr(R, "_call", counting)
    res = simulate(loop, [1.0], None, None, 100.0, 0.01, 2, backend="vm",
                   on_divergence="truncate")
    assert res.divergence is not None and 0.95 < res.divergence.t < 1.05
    assert len(calls) <= 2, calls  # 10_000 records: 9 x 1024 + ... without the early stop
    assert all(s[1] in E.CHUNK_SIZES for s in calls)
    calls.clear()
    loop = decay_loop()
    ok = simulate(loop, [1.0], None, None, 10.0, 0.01, 1, backend="vm")
    # 1000 records = 3 x 256 + 3 x 64 + 2 x 16 + 2 x 4, then the row at t_final
    assert [s[1] for s in calls[:-1]] == [256] * 3 + [64] * 3 + [16] * 2 + [4] * 2
    assert calls[-1] == (1, loop.nrow) and len(ok) == 1001
    np.testing.assert_allclose(ok.x[:, 0], np.exp(-ok.t), rtol=1e-9)
