"""slipwmr: CasADi runtime for 'Control of a Mobile Robot Subject to Wheel Slip'.

The runtime imports casadi and numpy (casadi only when a function is loaded) and
never sympy. ``functions()`` lists the emitted functions, ``load(name)`` returns a
verified ``casadi.Function`` and ``describe(name)`` its ports, units, meanings and
equations; ``find_equation("47")`` traces one paper equation through derive/, the
paper check, the artifacts, the runtime and the tests.
"""

from slipwmr.errors import (
    DivergenceError,
    InvalidParameterError,
    SingularStateError,
    SlipwmrError,
    StaleGeneratedError,
    UnsupportedPlatformError,
)
from slipwmr.generated import describe, functions, load

__version__ = "0.1.0"

__all__ = [
    "DivergenceError",
    "InvalidParameterError",
    "SingularStateError",
    "SlipwmrError",
    "StaleGeneratedError",
    "UnsupportedPlatformError",
    "__version__",
    "describe",
    "functions",
    "load",
]

#: engine names, re-exported lazily: the engine imports casadi; `import slipwmr` stays fast
_LAZY = {"ClosedLoop": "slipwmr.engine", "simulate": "slipwmr.engine",
         "simulate_batch": "slipwmr.engine", "simulate_reference": "slipwmr.engine",
         "SimResult": "slipwmr.results"}
_LAZY["find_equation"] = "slipwmr.equations"  # slipwmr.find_equation("47")
__all__ += sorted(_LAZY)


def __getattr__(name: str) -> object:
    """Import engine names on first use (PEP 562)."""
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'slipwmr' has no attribute {name!r}")
