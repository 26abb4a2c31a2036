"""Simulation results: named, unit-carrying columns over time.

A :class:`SimResult` holds the recorded rows of one closed-loop run: time, plant
states ``x``, controller states ``xc``, held inputs ``u`` and derived signals
``sig``. Every column has a unique name and a unit. Results never contain
non-finite rows: the engine truncates a diverged run before building one.

Row ``k`` is the sample instant ``t_k``: ``x`` and ``xc`` are the states at
``t_k``, ``u`` the input computed from them and held on ``[t_k, t_k + dt)``,
``sig`` the signals evaluated at ``(x, xc, u)``.
"""

from __future__ import annotations

import csv
import json
import re
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from slipwmr.errors import InvalidParameterError

GROUPS: tuple[str, ...] = ("x", "xc", "xd", "u", "sig")
"""Column groups in record order (``xd``: discrete controller state, often empty)."""

_HEADER_RE = re.compile(r"^(?P<name>.*?)\s*\[(?P<unit>[^\]]*)\]$")


@dataclass(frozen=True)
class Divergence:
    """Where a run left the finite range or its bounds.

    Attributes:
        t: time of the first offending recorded row.
        state: integrated state ``[x; xc]`` in that row (may be non-finite).
        reason: ``"non-finite"`` or ``"bound <column>"``.
    """

    t: float
    state: NDArray[np.float64]
    reason: str


@dataclass(frozen=True)
class SimResult:
    """Recorded rows of one run.

    Attributes:
        t: times, shape ``(n,)`` [s].
        x: plant states, shape ``(n, nx)``.
        xc: controller states, shape ``(n, nxc)``.
        u: held inputs, shape ``(n, nu)``.
        sig: derived signals, shape ``(n, nsig)``.
        names: column names per group (keys ``x``, ``xc``, ``u``, ``sig``).
        units: column units per group, same keys.
        meta: run description: ``loop``, ``dt_control``, ``substeps``,
            ``record_every``, ``samples``, ``steps`` (RK4 steps), ``backend``,
            ``build_s``, ``wall_time_s`` (evaluation of the call, all its runs),
            ``runs_in_call`` and ``params`` (``{input: {label: value}}``).
        divergence: set when the run was truncated at a divergence, else ``None``.
        xd: discrete controller states, shape ``(n, nxd)`` (default none: ``(n, 0)``;
            ``names``/``units`` may then omit the ``xd`` key).
    """

    t: NDArray[np.float64]
    x: NDArray[np.float64]
    xc: NDArray[np.float64]
    u: NDArray[np.float64]
    sig: NDArray[np.float64]
    names: Mapping[str, tuple[str, ...]]
    units: Mapping[str, tuple[str, ...]]
    meta: Mapping[str, Any] = field(default_factory=dict)
    divergence: Divergence | None = None
    xd: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        n = self.t.shape[0]
        for attr in ("names", "units"):  # results of loops without a discrete state
            if "xd" not in getattr(self, attr):
                object.__setattr__(self, attr, {**getattr(self, attr), "xd": ()})
        if self.xd is None:
            object.__setattr__(self, "xd", np.zeros((n, 0)))
        seen: set[str] = {"t"}
        for g in GROUPS:
            arr = getattr(self, g)
            if arr.ndim != 2 or arr.shape[0] != n or arr.shape[1] != len(self.names[g]):
                raise InvalidParameterError(
                    f"result group {g!r}: shape {arr.shape}, expected ({n}, {len(self.names[g])})"
                )
            if len(self.units[g]) != len(self.names[g]):
                raise InvalidParameterError(f"result group {g!r}: names and units differ in length")
            for name in self.names[g]:
                if name in seen:
                    raise InvalidParameterError(f"duplicate column name {name!r}")
                seen.add(name)

    # ---- columns -----------------------------------------------------------------

    @property
    def columns(self) -> tuple[str, ...]:
        """All column names: ``t`` then x, xc, u, sig."""
        return ("t",) + tuple(n for g in GROUPS for n in self.names[g])

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def _locate(self, name: str) -> tuple[str, int]:
        for g in GROUPS:
            if name in self.names[g]:
                return g, self.names[g].index(name)
        raise KeyError(f"no column {name!r}; columns are {', '.join(self.columns)}")

    def column(self, name: str) -> NDArray[np.float64]:
        """Return one column by name (``"t"``, a state, input or signal label)."""
        if name == "t":
            return self.t
        g, i = self._locate(name)
        arr: NDArray[np.float64] = getattr(self, g)[:, i]
        return arr

    def __getitem__(self, name: str) -> NDArray[np.float64]:
        return self.column(name)

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and name in self.columns

    def unit(self, name: str) -> str:
        """Return the unit of a column."""
        if name == "t":
            return "s"
        g, i = self._locate(name)
        return self.units[g][i]

    def as_dict(self) -> dict[str, NDArray[np.float64]]:
        """Return ``{column name: array}`` for every column (metrics, pandas)."""
        return {c: self.column(c) for c in self.columns}

    def items(self) -> Iterator[tuple[str, NDArray[np.float64]]]:
        """Iterate over ``(name, column)`` pairs."""
        for c in self.columns:
            yield c, self.column(c)

    def final(self, name: str) -> float:
        """Return the last recorded value of a column."""
        return float(self.column(name)[-1])

    def final_state(self) -> NDArray[np.float64]:
        """Return the last recorded integrated state ``[x; xc]``."""
        return np.concatenate([self.x[-1], self.xc[-1]])

    def between(self, t0: float, t1: float) -> SimResult:
        """Return the rows with ``t0 <= t <= t1``."""
        mask = (self.t >= t0) & (self.t <= t1)
        return self._rows(mask)

    def head(self, n: int) -> SimResult:
        """Return the first ``n`` rows."""
        return self._rows(slice(0, n))

    def _rows(self, index: Any) -> SimResult:
        return SimResult(
            t=self.t[index], x=self.x[index], xc=self.xc[index], u=self.u[index],
            sig=self.sig[index], names=self.names, units=self.units, meta=self.meta,
            divergence=self.divergence, xd=self.xd[index],
        )

    # ---- files -------------------------------------------------------------------

    def table(self) -> NDArray[np.float64]:
        """Return all columns as one ``(n, ncol)`` array in :attr:`columns` order."""
        return np.column_stack([self.t, *(getattr(self, g) for g in GROUPS)])

    def to_csv(self, path: str | Path) -> Path:
        """Write a CSV file whose header row is ``name [unit]`` per column.

        Args:
            path: destination file.

        Returns:
            The path written.
        """
        p = Path(path)
        header = [f"{c} [{self.unit(c)}]" for c in self.columns]
        with p.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(header)
            for row in self.table():
                w.writerow([repr(float(v)) for v in row])
        return p

    def to_npz(self, path: str | Path) -> Path:
        """Write a compressed ``.npz`` with the arrays, names and units.

        Args:
            path: destination file (numpy appends ``.npz`` if missing).

        Returns:
            The path written.
        """
        p = Path(path)
        arrays: dict[str, Any] = {"t": self.t}
        for g in GROUPS:
            arrays[g] = getattr(self, g)
            arrays[f"names_{g}"] = np.array(self.names[g], dtype=str)
            arrays[f"units_{g}"] = np.array(self.units[g], dtype=str)
        arrays["meta_json"] = np.array(json.dumps(dict(self.meta), default=str))
        np.savez_compressed(p, **arrays)
        return p if p.suffix == ".npz" else p.with_name(p.name + ".npz")

    @classmethod
    def from_npz(cls, path: str | Path) -> SimResult:
        """Read a file written by :meth:`to_npz`."""
        with np.load(Path(path)) as d:
            meta = json.loads(str(d["meta_json"])) if "meta_json" in d else {}
            arr = {g: np.asarray(d[g], dtype=float) for g in GROUPS}
            return cls(
                t=np.asarray(d["t"], dtype=float),
                x=arr["x"], xc=arr["xc"], u=arr["u"], sig=arr["sig"],
                names={g: tuple(str(s) for s in d[f"names_{g}"]) for g in GROUPS},
                units={g: tuple(str(s) for s in d[f"units_{g}"]) for g in GROUPS},
                meta=meta,
            )

    @staticmethod
    def read_csv(path: str | Path) -> tuple[list[str], list[str], NDArray[np.float64]]:
        """Read a file written by :meth:`to_csv`.

        Returns:
            ``(names, units, data)`` with ``data`` of shape ``(n, ncol)``.
        """
        with Path(path).open(newline="") as fh:
            rows = list(csv.reader(fh))
        names: list[str] = []
        units: list[str] = []
        for h in rows[0]:
            m = _HEADER_RE.match(h)
            if m is None:
                raise InvalidParameterError(f"CSV header cell {h!r} is not 'name [unit]'")
            names.append(m["name"])
            units.append(m["unit"])
        data = np.array([[float(v) for v in r] for r in rows[1:]], dtype=float)
        return names, units, data.reshape(len(rows) - 1, len(names))
