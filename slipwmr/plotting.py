"""How slipwmr gets ``matplotlib.pyplot``: the non-interactive Agg backend, imported lazily.

Every figure slipwmr draws is written to a file (no screen on a robot's computer or in
CI), and ``import slipwmr`` must not import matplotlib: each plotting function calls
:func:`pyplot` when it draws.
"""

from __future__ import annotations

from typing import Any


def pyplot() -> Any:
    """``matplotlib.pyplot`` with the Agg backend selected."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
