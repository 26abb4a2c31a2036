"""Reference mode: the same loop integrated by CVODES, sample by sample."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from slipwmr.engine.kernels import Kernels
from slipwmr.engine.loop import ClosedLoop, _part
from slipwmr.engine.run import (
    _bounds_index,
    _grid,
    _initial,
    _raise_divergence,
    _times,
    _to_result,
    check_limits,
)
from slipwmr.errors import DivergenceError, SlipwmrError
from slipwmr.results import SimResult


class NonSmoothError(SlipwmrError, ValueError):
    """A variable-step integrator was asked to integrate a switching right-hand side."""


def simulate_reference(
    loop: ClosedLoop,
    x0: ArrayLike,
    xc0: ArrayLike | None,
    p: Mapping[str, Any] | ArrayLike | None,
    t_final: float,
    dt_control: float,
    record_every: int = 1,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    *,
    rtol: float = 1e-11,
    atol: float = 1e-13,
    xd0: ArrayLike | None = None,
    w: ArrayLike | None = None,
) -> SimResult:
    """Validate the engine: the same loop integrated by CVODES, sample by sample.

    The controller is evaluated at each sample instant exactly as in
    :func:`simulate`; CVODES (variable-order BDF with Newton iterations) then
    integrates ``[x; xc]`` over the sample interval with the input held, and is
    restarted at the next sample instant, so it never integrates across the
    input discontinuity. The whole run is still one CasADi call (a mapaccum of
    the integrator), evaluated in the VM. Continuous kinks (``fabs``, ``fmin``,
    ``fmax``) are accepted: CVODES's error control resolves them by step-size
    reduction; only jump discontinuities are refused.

    Args:
        loop, x0, xc0, p, t_final, dt_control, record_every, bounds, xd0: as for
            :func:`simulate`.
        rtol: CVODES relative tolerance.
        atol: CVODES absolute tolerance.
        w: per-sample exogenous input ``(n_samples[+1], nw)`` (see :func:`simulate`).

    Returns:
        The recorded rows, on the same time grid as :func:`simulate`.

    Raises:
        NonSmoothError: the plant or controller dynamics contain discontinuous
            operations (``sign``, ``if_else``, comparisons, ...), which a
            variable-step solver must not integrate blindly. Emit a variant
            smoothed with a named width and validate that one.
        DivergenceError: as for :func:`simulate`.
        InvalidParameterError: as for :func:`simulate`.
    """
    from slipwmr.engine.batch import _exogenous

    bad = loop.discontinuities()
    if bad:
        raise NonSmoothError(
            f"the integrated right-hand side of {loop.name!r} contains discontinuous "
            f"operations ({', '.join(bad)}); the reference integrator refuses raw "
            "switching: emit a variant smoothed with a named width, or validate on a "
            "smooth plant"
        )
    n_samples, n_rec = _grid(t_final, dt_control, record_every)
    check_limits(loop, 1, n_samples, 1, n_rec)
    bidx = _bounds_index(loop, bounds)
    W = _exogenous(loop, w, 1, n_samples, True)
    rhs, ctrl, row = loop.canonical()
    nz, nxd, nw, nu, npar = loop.nz, loop.nxd, loop.nw, loop.nu, loop.np
    z = ca.SX.sym("z", nz)
    tau = ca.SX.sym("tau")
    # integrator parameters: [u; P; xd; w; t_k]
    up = ca.SX.sym("up", nu + npar + nxd + nw + 1)
    o = np.cumsum([0, nu, npar, nxd, nw, 1])
    ode = rhs(z, *(_part(up, int(o[i]), int(o[i + 1])) for i in range(4)),
              up[int(o[4])] + tau)
    I = ca.integrator(
        "ref", "cvodes", {"x": z, "p": up, "t": tau, "ode": ode}, 0.0, float(dt_control),
        {"abstol": atol, "reltol": rtol, "max_num_steps": 1_000_000},
    )
    ns = loop.ns
    Sm = ca.MX.sym("z", ns)
    pm = ca.MX.sym("Pd", npar + 1)
    wm = [ca.MX.sym("w", nw)] if nw else []
    zm = Sm if ns == nz else Sm[:nz]
    xdm = _part(Sm, nz, nz + nxd)
    Pm, dtm = _part(pm, 0, npar), pm[npar]
    tkm = Sm[nz + nxd] * dtm if loop.uses_t else ca.MX(0)
    wv = wm[0] if nw else ca.MX(0, 1)
    um, xdn = ctrl(zm, Pm, xdm, wv, tkm)
    zn = I(x0=zm, p=ca.vertcat(um, Pm, xdm, wv, tkm))["xf"]
    tail = [xdn] + ([Sm[nz + nxd] + 1] if loop.uses_t else [])
    Sn = zn if ns == nz else ca.vertcat(zn, *tail)
    Ss = ca.SX.sym("z", ns)
    ps = ca.SX.sym("Pd", npar + 1)
    ws = [ca.SX.sym("w", nw)] if nw else []
    tks = Ss[nz + nxd] * ps[npar] if loop.uses_t else ca.SX(0)
    row_e = row(Ss if ns == nz else Ss[:nz], _part(ps, 0, npar), _part(Ss, nz, nz + nxd),
                ws[0] if nw else ca.SX(0, 1), tks)
    kern = Kernels(
        q=ca.Function("q", [ps], [ps]),
        sample=ca.Function("sample_ref", [Sm, pm, *wm], [Sn, pm]),
        row=ca.Function("row", [Ss, ps, *ws], [row_e]),
        block=1,
    )
    H = loop.horizon_function(kern, n_rec, record_every, name="slipwmr_reference")
    Z0 = _initial(loop, x0, xc0, xd0)
    Pd = np.concatenate([loop.pack_params(p), [float(dt_control)]])
    args: list[Any] = [Z0, Pd]
    if W is not None:
        idx = np.minimum(np.arange(n_samples + 1), W.shape[1] - 1)
        args.append(W[0, idx].T)
    try:
        rows = np.asarray(H(*args).full())
    except RuntimeError as e:  # CVODES failure (step too small, too many steps)
        raise DivergenceError(f"reference integrator failed: {e}", t=float("nan"),
                              state=Z0[:nz], partial=None) from e
    t = _times(n_rec, record_every, dt_control)
    meta = {"loop": loop.name, "dt_control": dt_control, "record_every": record_every,
            "backend": "reference-cvodes", "rtol": rtol, "atol": atol,
            "params": loop.unpack_params(Pd[:npar])}
    res = _to_result(loop, rows, t, bidx, meta)
    if res.divergence is not None:
        _raise_divergence(res)
    return res
