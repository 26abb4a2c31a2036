"""Typed errors of slipwmr, all in one place.

Library code raises these; only the CLI prints them. Every error derives from
:class:`SlipwmrError`, so ``except slipwmr.SlipwmrError`` catches them all.
"""

from __future__ import annotations

from typing import Any


class SlipwmrError(Exception):
    """Base class of every error slipwmr raises on purpose."""


class StaleGeneratedError(SlipwmrError):
    """An artifact in ``generated/`` does not match its manifest or the installed tools.

    The message names the file, the cause (hash mismatch, missing file, casadi
    version, missing manifest) and the fix (run ``make derive``).

    Attributes:
        path: the offending file (or folder when the manifest is missing).
        cause: short machine-readable cause: ``"hash mismatch"``, ``"missing file"``,
            ``"casadi version"``, ``"manifest missing"``, ``"unknown function"``,
            ``"manifest invalid"``.
    """

    def __init__(self, message: str, *, path: str = "", cause: str = "") -> None:
        super().__init__(message)
        self.path = path
        self.cause = cause


class InvalidParameterError(SlipwmrError, ValueError):
    """A parameter value is outside its physical or documented range."""


class SingularStateError(SlipwmrError, ArithmeticError):
    """A state lies on a singular set of a law (e.g. zero wheel speed, ``z3 = 0``)."""


class DivergenceError(SlipwmrError, RuntimeError):
    """A simulation left the finite range or the integrator failed.

    Attributes:
        t: time at which the divergence was detected.
        state: the state at ``t`` (as given by the caller, usually a numpy array).
        partial: the result up to ``t`` when the caller can provide one, else ``None``.
    """

    def __init__(self, message: str, *, t: float, state: Any, partial: Any = None) -> None:
        super().__init__(message)
        self.t = t
        self.state = state
        self.partial = partial


class UnsupportedPlatformError(SlipwmrError, RuntimeError):
    """A feature needs something this platform lacks (e.g. a C compiler for the C bundle)."""


class UnknownFunctionError(InvalidParameterError):
    """A function or equation name that ``generated/`` does not know (the CLI: exit 2).

    Attributes:
        name: the name asked for.
        known: the names that exist.
    """

    def __init__(self, message: str, *, name: str = "", known: tuple[str, ...] = ()) -> None:
        super().__init__(message)
        self.name = name
        self.known = known


class OptimalControlError(SlipwmrError, RuntimeError):
    """An optimal-control or NMPC solve failed or the problem is infeasible.

    Attributes:
        status: the solver's return status (e.g. ``"Infeasible_Problem_Detected"``).
        stats: the solver statistics that were available (iterations, time).
    """

    def __init__(self, message: str, *, status: str = "", stats: Any = None) -> None:
        super().__init__(message)
        self.status = status
        self.stats = stats if stats is not None else {}
