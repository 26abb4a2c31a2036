"""Simulation results: named, unit-carrying columns over time.

A :class:`SimResult` holds the recorded rows of one closed-loop run: time, plant
states ``x``, controller states ``xc``, held inputs ``u`` and derived signals
``sig``. Every column has a unique name and a unit. Results never contain
non-finite rows: the engine truncates a diverged run before building one.

Row ``k`` is the sample instant ``t_k``: ``x`` and ``xc`` are the states at
``t_k``, ``u`` the input computed from them and held on ``[t_k, t_k + dt)``,
``sig`` the signals evaluated at ``(x, xc, u)``.

A :class:`BatchResult` stacks many runs into arrays ``(runs, samples, columns)``
with a validity mask for runs that ended early (diverged or stopped), and is
still a ``Sequence[SimResult]``. Both export to xarray (:meth:`SimResult.to_xarray`,
:meth:`BatchResult.to_xarray`: dims ``time`` / ``run``, ``units`` and meanings as
attributes) and pandas (``to_dataframe()``; pandas is the optional ``tables``
extra). Column meanings are read from ``meta["docs"]`` (``{column: text}``) when
the loop put them there.
"""

from __future__ import annotations

import csv
import json
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, overload

import numpy as np
from numpy.typing import NDArray

from slipwmr.errors import InvalidParameterError

if TYPE_CHECKING:
    import pandas
    import xarray

GROUPS: tuple[str, ...] = ("x", "xc", "xd", "u", "sig")
"""Column groups in record order (``xd``: discrete controller state, often empty)."""

TABLES_HINT = "pip install slipwmr[tables]"
"""How to get the optional table dependencies (pandas)."""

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
            divergence=self.divergence, xd=None if self.xd is None else self.xd[index],
        )

    # ---- files -------------------------------------------------------------------

    def table(self) -> NDArray[np.float64]:
        """Return all columns as one ``(n, ncol)`` array in :attr:`columns` order."""
        return np.column_stack([self.t, *(getattr(self, g) for g in GROUPS)])

    def to_csv(self, path: str | Path) -> Path:
        """Write a CSV file whose header row is ``name [unit]`` per column.

        A sidecar ``<stem>.meta.json`` (:func:`sidecar_path`) records the column
        groups, the run metadata and the divergence, so :meth:`read_csv` returns
        the whole result; the CSV itself stays a plain table.

        Args:
            path: destination file.

        Returns:
            The path written (the CSV).
        """
        p = Path(path)
        header = [f"{c} [{self.unit(c)}]" for c in self.columns]
        with p.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(header)
            for row in self.table():
                w.writerow([repr(float(v)) for v in row])
        side = {"format": "slipwmr-result-1", "groups": {g: list(self.names[g]) for g in GROUPS},
                "meta": _jsonable(self.meta), "divergence": _div_to_json(self.divergence)}
        sidecar_path(p).write_text(json.dumps(side, indent=1, default=str) + "\n")
        return p

    def to_npz(self, path: str | Path) -> Path:
        """Write a compressed ``.npz`` with the arrays, names, units, meta, divergence.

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
        if self.divergence is not None:
            arrays["divergence_t"] = np.array(self.divergence.t)
            arrays["divergence_state"] = np.asarray(self.divergence.state, dtype=float)
            arrays["divergence_reason"] = np.array(self.divergence.reason)
        np.savez_compressed(p, **arrays)
        return p if p.suffix == ".npz" else p.with_name(p.name + ".npz")

    @classmethod
    def from_npz(cls, path: str | Path) -> SimResult:
        """Read a file written by :meth:`to_npz` (arrays, names, units, meta, divergence)."""
        with np.load(Path(path)) as d:
            meta = json.loads(str(d["meta_json"])) if "meta_json" in d else {}
            div = None
            if "divergence_t" in d:
                div = Divergence(float(d["divergence_t"]),
                                 np.asarray(d["divergence_state"], dtype=float),
                                 str(d["divergence_reason"]))
            present = [g for g in GROUPS if g in d]
            return cls(
                t=np.asarray(d["t"], dtype=float),
                **{g: np.asarray(d[g], dtype=float) for g in present},
                names={g: tuple(str(s) for s in d[f"names_{g}"]) for g in present},
                units={g: tuple(str(s) for s in d[f"units_{g}"]) for g in present},
                meta=meta,
                divergence=div,
            )

    @staticmethod
    def read_csv_table(path: str | Path) -> tuple[list[str], list[str], NDArray[np.float64]]:
        """Read the raw table of a file written by :meth:`to_csv` (no sidecar needed).

        Returns:
            ``(names, units, data)`` with ``data`` of shape ``(n, ncol)``.

        Raises:
            InvalidParameterError: a header cell is not ``name [unit]`` or a value
                is not a number.
        """
        with Path(path).open(newline="") as fh:
            rows = list(csv.reader(fh))
        if not rows:
            raise InvalidParameterError(f"{path}: empty CSV (no header row)")
        names: list[str] = []
        units: list[str] = []
        for h in rows[0]:
            m = _HEADER_RE.match(h)
            if m is None:
                raise InvalidParameterError(f"CSV header cell {h!r} is not 'name [unit]'")
            names.append(m["name"])
            units.append(m["unit"])
        try:
            data = np.array([[float(v) for v in r] for r in rows[1:]], dtype=float)
        except ValueError as exc:
            raise InvalidParameterError(f"{path}: not a numeric table: {exc}") from exc
        return names, units, data.reshape(len(rows) - 1, len(names))

    @classmethod
    def read_csv(cls, path: str | Path,
                 groups: Mapping[str, Sequence[str]] | None = None) -> SimResult:
        """Read a file written by :meth:`to_csv` back into a full result.

        The column groups, metadata and divergence come from the sidecar
        ``<stem>.meta.json`` written beside the CSV; ``groups`` (``{group: column
        names}``, e.g. a loop's ``labels``) replaces a missing sidecar. Use
        :meth:`read_csv_table` for the raw ``(names, units, data)``.

        Raises:
            InvalidParameterError: no sidecar and no ``groups``, or the header does
                not match the groups.
        """
        p = Path(path)
        names, units, data = cls.read_csv_table(p)
        side_p = sidecar_path(p)
        meta: dict[str, Any] = {}
        div = None
        if groups is None:
            if not side_p.exists():
                raise InvalidParameterError(
                    f"{p}: no sidecar {side_p.name} saying which column is a state, input or "
                    "signal; pass groups={'x': [...], 'u': [...], ...} (e.g. loop.labels) or "
                    "use SimResult.read_csv_table for the raw table")
            try:
                side = json.loads(side_p.read_text())
                groups = {g: tuple(v) for g, v in side["groups"].items()}
                meta = dict(side.get("meta") or {})
                div = _div_from_json(side.get("divergence"))
            except (ValueError, KeyError, TypeError) as exc:
                raise InvalidParameterError(f"{side_p}: unreadable sidecar: {exc}") from exc
        expected = ["t"] + [c for g in GROUPS for c in groups.get(g, ())]
        if names != expected:
            raise InvalidParameterError(
                f"{p}: header columns {names} differ from the groups' columns {expected}")
        kw: dict[str, Any] = {}
        k = 1
        for g in GROUPS:
            w = len(groups.get(g, ()))
            kw[g] = data[:, k : k + w]
            k += w
        return cls(
            t=data[:, 0].copy(), **kw,
            names={g: tuple(groups.get(g, ())) for g in GROUPS},
            units={g: tuple(units[1 + sum(len(groups.get(h, ())) for h in GROUPS[:i]) + j]
                            for j in range(len(groups.get(g, ()))))
                   for i, g in enumerate(GROUPS)},
            meta=meta, divergence=div,
        )

    # ---- tables ------------------------------------------------------------------

    def docs(self) -> dict[str, str]:
        """``{column: meaning}`` from ``meta["docs"]`` (empty when the loop gave none)."""
        return _docs(self.meta)

    def to_xarray(self) -> xarray.Dataset:
        """The run as an ``xarray.Dataset``: dim ``time``, one variable per column.

        Each variable carries ``units``, ``long_name`` (its label), ``group`` and,
        where known, ``description`` (its meaning); the dataset's attributes hold
        the run metadata (scalars; nested entries as JSON) and the divergence.
        """
        xr = _import("xarray")
        docs = self.docs()
        data_vars = {c: (("time",), self.column(c), _var_attrs(c, g, self.unit(c), docs))
                     for g in GROUPS for c in self.names[g]}
        ds = xr.Dataset(data_vars, coords={"time": ("time", self.t, {
            "units": "s", "long_name": "t", "description": "sample instant"})})
        ds.attrs.update(_flat_attrs(self.meta))
        ds.attrs.update(_div_attrs(self.divergence))
        return ds

    def to_dataframe(self) -> pandas.DataFrame:
        """The run as a ``pandas.DataFrame`` indexed by ``t``; units in ``df.attrs``.

        Raises:
            ImportError: pandas is missing (``pip install slipwmr[tables]``).
        """
        pd = _import("pandas")
        df = pd.DataFrame({c: self.column(c) for c in self.columns[1:]},
                          index=pd.Index(self.t, name="t"))
        df.attrs["units"] = {c: self.unit(c) for c in self.columns}
        df.attrs["docs"] = self.docs()
        df.attrs["divergence"] = _div_to_json(self.divergence)
        return df


def sidecar_path(csv_path: str | Path) -> Path:
    """The metadata file :meth:`SimResult.to_csv` writes beside ``csv_path``."""
    p = Path(csv_path)
    return p.with_name(p.stem + ".meta.json")


def _import(name: str) -> Any:
    import importlib

    try:
        return importlib.import_module(name)
    except ImportError as exc:
        raise ImportError(
            f"{name} is needed for this table export but is not installed: "
            f"{TABLES_HINT} (or pip install {name})") from exc


def _docs(meta: Mapping[str, Any]) -> dict[str, str]:
    d = meta.get("docs") or meta.get("column_docs") or {}
    return {str(k): str(v) for k, v in d.items()} if isinstance(d, Mapping) else {}


def _var_attrs(col: str, group: str, unit: str, docs: Mapping[str, str]) -> dict[str, str]:
    a = {"units": unit, "long_name": col, "group": group}
    if col in docs:
        a["description"] = docs[col]
    return a


def _jsonable(meta: Mapping[str, Any]) -> dict[str, Any]:
    return json.loads(json.dumps(dict(meta), default=str))


def _flat_attrs(meta: Mapping[str, Any]) -> dict[str, Any]:
    """Scalar metadata as attributes; nested entries (params, docs) as JSON strings."""
    out: dict[str, Any] = {}
    for k, v in meta.items():
        if k == "docs":
            continue
        if isinstance(v, (bool, np.bool_)):
            out[k] = int(v)
        elif isinstance(v, (int, float, str, np.integer, np.floating)):
            out[k] = v
        elif v is None:
            out[k] = "none"
        else:
            out[f"{k}_json"] = json.dumps(v, default=str)
    return out


def _div_to_json(d: Divergence | None) -> dict[str, Any] | None:
    if d is None:
        return None
    return {"t": d.t, "reason": d.reason,
            "state": [float(v) if np.isfinite(v) else str(float(v)) for v in d.state]}


def _div_from_json(d: Mapping[str, Any] | None) -> Divergence | None:
    if not d:
        return None
    return Divergence(float(d["t"]), np.array([float(v) for v in d["state"]]), str(d["reason"]))


def _div_attrs(d: Divergence | None) -> dict[str, Any]:
    if d is None:
        return {"diverged": 0}
    return {"diverged": 1, "divergence_t": d.t, "divergence_reason": d.reason}


# ---------------------------------------------------------------------------------------
# Batches
# ---------------------------------------------------------------------------------------


class BatchResult(Sequence[SimResult]):
    """Many runs of one loop stacked into arrays, still a ``Sequence[SimResult]``.

    Runs that ended early (diverged, or stopped by a ``stop`` callback) are NaN
    padded to the common time grid and masked: ``valid[j, k]`` says whether run
    ``j`` has a row at ``t[k]``. ``batch[j]``, iteration and ``len`` give the
    per-run :class:`SimResult` objects unchanged.

    Args:
        results: the runs, all with the same columns and sample times (a run
            that ended early is a prefix of the grid).

    Attributes:
        t: the common sample times ``(samples,)`` [s] (the longest run's grid, or
            the full horizon recorded in ``meta`` when every run ended early).
        valid: ``(runs, samples)`` mask of recorded rows.
        lengths: rows per run ``(runs,)``.
        names, units: column names and units per group (as in :class:`SimResult`).

    Raises:
        InvalidParameterError: no runs, different columns or different time grids.
    """

    def __init__(self, results: Sequence[SimResult]) -> None:
        runs = list(results)
        if not runs:
            raise InvalidParameterError("a batch needs at least one run")
        first = runs[0]
        for j, r in enumerate(runs):
            if r.columns != first.columns or dict(r.units) != dict(first.units):
                raise InvalidParameterError(
                    f"run {j} has columns {r.columns}, run 0 has {first.columns}: a batch "
                    "stacks runs of one loop")
        self._runs = runs
        self.names: Mapping[str, tuple[str, ...]] = first.names
        self.units: Mapping[str, tuple[str, ...]] = first.units
        self.lengths = np.array([len(r) for r in runs], dtype=int)
        self.t = self._grid()
        n = self.t.shape[0]
        for j, r in enumerate(runs):
            if not np.allclose(r.t, self.t[: len(r)], rtol=0.0, atol=1e-9 * max(1.0, n)):
                raise InvalidParameterError(
                    f"run {j} is sampled at other times than run 0: a batch shares one grid")
        self.valid = np.arange(n)[None, :] < self.lengths[:, None]
        self._stacked: dict[str, NDArray[np.float64]] | None = None

    @property
    def _groups(self) -> dict[str, NDArray[np.float64]]:
        """The padded group arrays, stacked on first use (a batch used as a list pays none)."""
        if self._stacked is None:
            n = self.samples
            self._stacked = {}
            for g in GROUPS:
                arr = np.full((len(self._runs), n, len(self.names[g])), np.nan)
                for j, r in enumerate(self._runs):
                    arr[j, : len(r)] = getattr(r, g)
                self._stacked[g] = arr
        return self._stacked

    def _grid(self) -> NDArray[np.float64]:
        longest = max(self._runs, key=len)
        m = longest.meta
        try:
            n_rec = int(m["samples"]) // int(m["record_every"])
            full = np.arange(n_rec + 1, dtype=float) * float(m["record_every"] * m["dt_control"])
        except (KeyError, TypeError, ValueError, ZeroDivisionError):
            return longest.t.copy()
        if full.shape[0] >= len(longest) and np.allclose(
                full[: len(longest)], longest.t, rtol=0.0, atol=1e-9 * max(1.0, full.size)):
            return full
        return longest.t.copy()

    # ---- sequence of runs ---------------------------------------------------------

    @overload
    def __getitem__(self, index: int) -> SimResult: ...

    @overload
    def __getitem__(self, index: slice) -> Sequence[SimResult]: ...

    def __getitem__(self, index: int | slice) -> SimResult | Sequence[SimResult]:
        if isinstance(index, slice):
            return BatchResult(self._runs[index])
        return self._runs[index]

    def __len__(self) -> int:
        return len(self._runs)

    def __iter__(self) -> Iterator[SimResult]:
        return iter(self._runs)

    # ---- stacked arrays -----------------------------------------------------------

    @property
    def runs(self) -> int:
        """Number of runs."""
        return len(self._runs)

    @property
    def samples(self) -> int:
        """Number of sample times of the common grid."""
        return int(self.t.shape[0])

    @property
    def columns(self) -> tuple[str, ...]:
        """All column names: ``t`` then the groups in :data:`GROUPS` order (as in SimResult)."""
        return self._runs[0].columns

    @property
    def x(self) -> NDArray[np.float64]:
        """Plant states ``(runs, samples, nx)``, NaN where not :attr:`valid`."""
        return self._groups["x"]

    @property
    def xc(self) -> NDArray[np.float64]:
        """Controller states ``(runs, samples, nxc)``."""
        return self._groups["xc"]

    @property
    def xd(self) -> NDArray[np.float64]:
        """Discrete controller states ``(runs, samples, nxd)``."""
        return self._groups["xd"]

    @property
    def u(self) -> NDArray[np.float64]:
        """Held inputs ``(runs, samples, nu)``."""
        return self._groups["u"]

    @property
    def sig(self) -> NDArray[np.float64]:
        """Signals ``(runs, samples, nsig)``."""
        return self._groups["sig"]

    def group(self, name: str) -> NDArray[np.float64]:
        """One column group ``(runs, samples, n)`` by name (``"x"``, ``"u"``, ...)."""
        return self._groups[name]

    @property
    def values(self) -> NDArray[np.float64]:
        """All columns but ``t``: ``(runs, samples, columns)`` in ``columns[1:]`` order."""
        return np.concatenate([self._groups[g] for g in GROUPS], axis=2)

    def column(self, name: str) -> NDArray[np.float64]:
        """One column ``(runs, samples)`` (``"t"``: the grid, NaN where not valid)."""
        if name == "t":
            return np.where(self.valid, self.t[None, :], np.nan)
        for g in GROUPS:
            if name in self.names[g]:
                return self._groups[g][:, :, self.names[g].index(name)]
        raise KeyError(f"no column {name!r}; columns are {', '.join(self.columns)}")

    def unit(self, name: str) -> str:
        """The unit of a column."""
        return self._runs[0].unit(name)

    def final(self, name: str) -> NDArray[np.float64]:
        """The last recorded value of a column in each run ``(runs,)``."""
        col = self.column(name)
        return col[np.arange(self.runs), np.maximum(self.lengths - 1, 0)] * np.where(
            self.lengths > 0, 1.0, np.nan)

    # ---- run metadata -------------------------------------------------------------

    @property
    def diverged(self) -> NDArray[np.bool_]:
        """Runs truncated at a divergence ``(runs,)``."""
        return np.array([r.divergence is not None for r in self._runs])

    @property
    def divergence_t(self) -> NDArray[np.float64]:
        """Time of each run's divergence [s], NaN where it did not diverge."""
        return np.array([np.nan if r.divergence is None else r.divergence.t
                         for r in self._runs])

    @property
    def stopped_at(self) -> NDArray[np.float64]:
        """``meta["stopped_early_at_s"]`` of each run [s], NaN where it ran to the end."""
        at = [r.meta.get("stopped_early_at_s") for r in self._runs]
        return np.array([np.nan if a is None else float(a) for a in at])

    @property
    def complete(self) -> NDArray[np.bool_]:
        """Runs with a row at every sample time of the grid ``(runs,)``."""
        return self.lengths == self.samples

    def params(self) -> dict[str, NDArray[np.float64]]:
        """Each run's parameter entries from ``meta["params"]``: ``{"p.m": (runs,), ...}``."""
        keys: list[str] = []
        for r in self._runs:
            for inp, ent in (r.meta.get("params") or {}).items():
                keys += [f"{inp}.{lb}" for lb in ent if f"{inp}.{lb}" not in keys]
        out = {}
        for k in keys:
            inp, lb = k.split(".", 1)
            out[k] = np.array([float((r.meta.get("params") or {}).get(inp, {}).get(lb, np.nan))
                               for r in self._runs])
        return out

    def docs(self) -> dict[str, str]:
        """``{column: meaning}`` from run 0's ``meta["docs"]``."""
        return _docs(self._runs[0].meta)

    # ---- tables -------------------------------------------------------------------

    def to_xarray(self) -> xarray.Dataset:
        """The batch as an ``xarray.Dataset`` with dims ``run`` and ``time``.

        Every column is a ``(run, time)`` variable (NaN where not valid) with
        ``units``, ``long_name``, ``group`` and, where known, ``description``;
        ``valid`` is the mask; ``length``, ``diverged``, ``divergence_t``,
        ``stopped_early_at_s``, the initial state (``<x>_0``) and every parameter
        entry (``param.<input>.<label>``) are per-run variables. Shared scalar
        metadata of run 0 is in the dataset's attributes.
        """
        xr = _import("xarray")
        docs = self.docs()
        dv: dict[str, Any] = {}
        for g in GROUPS:
            for i, c in enumerate(self.names[g]):
                dv[c] = (("run", "time"), self._groups[g][:, :, i],
                         _var_attrs(c, g, self.unit(c), docs))
        dv["valid"] = (("run", "time"), self.valid, {"long_name": "valid",
                       "description": "the run has a row at this time"})
        dv["length"] = (("run",), self.lengths, {"units": "1",
                        "description": "recorded rows of the run"})
        dv["diverged"] = (("run",), self.diverged, {"description": "truncated at a divergence"})
        dv["divergence_t"] = (("run",), self.divergence_t, {
            "units": "s", "description": "time of the divergence (NaN: none)"})
        dv["stopped_early_at_s"] = (("run",), self.stopped_at, {
            "units": "s", "description": "time a stop rule ended the run (NaN: ran to the end)"})
        for i, c in enumerate(self.names["x"]):
            dv[f"{c}_0"] = (("run",), self._groups["x"][:, 0, i], {
                "units": self.unit(c), "long_name": f"{c}_0", "description": f"initial {c}"})
        for k, v in self.params().items():
            dv[f"param.{k}"] = (("run",), v, {"long_name": k, "description": f"parameter {k}"})
        ds = xr.Dataset(dv, coords={
            "run": ("run", np.arange(self.runs)),
            "time": ("time", self.t, {"units": "s", "long_name": "t",
                                      "description": "sample instant"})})
        shared = {k: v for k, v in self._runs[0].meta.items()
                  if k not in ("params", "docs", "stopped_early_at_s")}
        ds.attrs.update(_flat_attrs(shared))
        return ds

    def to_dataframe(self, summary: bool = False) -> pandas.DataFrame:
        """The batch as a ``pandas.DataFrame``.

        Args:
            summary: ``False``: one row per recorded sample (index ``(run, t)``,
                masked rows left out); ``True``: one row per run with its initial
                state, final values, length, divergence and parameters.

        Units are in ``df.attrs["units"]``.

        Raises:
            ImportError: pandas is missing (``pip install slipwmr[tables]``).
        """
        pd = _import("pandas")
        units = {c: self.unit(c) for c in self.columns}
        if summary:
            data: dict[str, Any] = {"length": self.lengths, "diverged": self.diverged,
                                    "divergence_t": self.divergence_t,
                                    "stopped_early_at_s": self.stopped_at}
            units.update({"length": "1", "diverged": "", "divergence_t": "s",
                          "stopped_early_at_s": "s", "t_end": "s"})
            for c in self.names["x"]:
                data[f"{c}_0"] = self._groups["x"][:, 0, self.names["x"].index(c)]
                units[f"{c}_0"] = self.unit(c)
            data["t_end"] = self.final("t")
            for c in self.columns[1:]:
                data[f"{c}_final"] = self.final(c)
                units[f"{c}_final"] = self.unit(c)
            data.update({f"param.{k}": v for k, v in self.params().items()})
            df = pd.DataFrame(data, index=pd.Index(np.arange(self.runs), name="run"))
        else:
            run_i, k_i = np.nonzero(self.valid)
            idx = pd.MultiIndex.from_arrays([run_i, self.t[k_i]], names=["run", "t"])
            vals = self.values[run_i, k_i]
            df = pd.DataFrame(vals, index=idx, columns=list(self.columns[1:]))
        df.attrs["units"] = units
        df.attrs["docs"] = self.docs()
        return df
