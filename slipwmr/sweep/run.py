"""Sweep execution: chunks through the engine's batch, locally or as Dask tasks, into Zarr.

Chunks are rectangular blocks of the run grid (the last axes whole, one leading axis
split) of about ``spec.chunk_runs`` runs; within a chunk the runs are grouped by
compiled configuration (law, substeps, dt, record_every, horizon) and each group goes
through :func:`slipwmr.engine.simulate_batch` (CasADi thread map). The chunking depends
on the spec only, and every run is computed independently of the others in its chunk,
so a spec gives the same numbers locally and on Dask.

Storage (``DIR/sweep.zarr``): created whole first (coordinates, variables filled with
NaN / -1, the spec and provenance in the attributes; written into a temporary folder and
renamed), then each chunk is written into its region (its own Zarr chunks; zarr's local
store writes every file atomically) and *after* that ``chunk_done[c] = 1``. A chunk whose
marker is missing is recomputed by ``resume=True``, so a crash at any moment leaves at
most an unmarked region that is overwritten.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from slipwmr.errors import InvalidParameterError
from slipwmr.sweep import scenarios as S
from slipwmr.sweep.spec import SweepSpec, load_spec

STORE = "sweep.zarr"
SUMMARY = "summary.json"


# --- chunking -----------------------------------------------------------------------------


def block_shape(shape: Sequence[int], target: int) -> tuple[int, ...]:
    """Chunk block: trailing axes whole while the block stays <= ``target`` runs."""
    block = [1] * len(shape)
    prod = 1
    for ax in reversed(range(len(shape))):
        if prod * shape[ax] <= target:
            block[ax] = shape[ax]
            prod *= shape[ax]
        else:
            block[ax] = max(1, target // prod)
            break
    return tuple(block)


@dataclass(frozen=True)
class Chunk:
    """One chunk: its id, its region (slices per dim) and its runs (flat, C order)."""

    id: int
    region: tuple[slice, ...]
    runs: NDArray[np.int64]

    @property
    def shape(self) -> tuple[int, ...]:
        """Shape of the region."""
        return tuple(s.stop - s.start for s in self.region)


def chunks(shape: Sequence[int], block: Sequence[int]) -> list[Chunk]:
    """All chunks of a run array of ``shape`` in blocks of ``block`` (C order)."""
    counts = [math.ceil(n / b) for n, b in zip(shape, block, strict=True)]
    out = []
    for cid, idx in enumerate(np.ndindex(*counts)):
        region = tuple(slice(i * b, min((i + 1) * b, n))
                       for i, b, n in zip(idx, block, shape, strict=True))
        grids = np.meshgrid(*[np.arange(s.start, s.stop) for s in region], indexing="ij")
        runs = np.ravel_multi_index(tuple(g.ravel() for g in grids), tuple(shape))
        out.append(Chunk(cid, region, np.asarray(runs, np.int64)))
    return out


# --- provenance ---------------------------------------------------------------------------


def provenance() -> dict[str, str]:
    """slipwmr version, git commit (where known), manifest hash of generated/, casadi."""
    import casadi as ca

    import slipwmr
    from slipwmr.generated import generated_dir

    root = Path(slipwmr.__file__).resolve().parent.parent
    commit = "unknown"
    with contextlib.suppress(OSError, subprocess.SubprocessError):
        r = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                           text=True, timeout=10, check=False)
        if r.returncode == 0:
            commit = r.stdout.strip()
    man = generated_dir() / "manifest.json"
    mhash = hashlib.sha256(man.read_bytes()).hexdigest() if man.is_file() else "missing"
    return {"slipwmr_version": slipwmr.__version__, "git_commit": commit,
            "generated_manifest_sha256": mhash, "casadi_version": ca.__version__}


# --- storage ------------------------------------------------------------------------------


def _variables(spec: SweepSpec) -> tuple[tuple[tuple[str, str, str], ...], tuple[str, ...]]:
    if spec.scenario == "regulate":
        return S.REG_VARS, S.REG_OUTCOMES
    return S.TURN_VARS, S.TURN_OUTCOMES


def _init_store(path: Path, spec: SweepSpec, block: tuple[int, ...], n_chunks: int) -> None:
    """Create the whole (empty) Dataset at ``path`` atomically."""
    import xarray as xr

    variables, outcomes = _variables(spec)
    shape, dims = spec.shape, spec.dims
    coords: dict[str, Any] = {}
    if spec.design == "grid":
        for a in spec.axes:
            coords[a.dim] = (a.dim, a.values, {"long_name": a.name, "mismatch": int(a.mismatch)})
    else:
        coords["run"] = ("run", np.arange(spec.n_runs))
        for a in spec.axes:
            coords[a.name] = ("run", a.values, {"long_name": a.name,
                                                "mismatch": int(a.mismatch)})
    data: dict[str, Any] = {}
    for name, unit, desc in variables:
        data[name] = (dims, np.full(shape, np.nan), {"units": unit, "description": desc})
    data["outcome"] = (dims, np.full(shape, S.NOT_RUN, np.int8), {
        "units": "1", "flag_values": list(range(len(outcomes))),
        "flag_meanings": " ".join(outcomes), "description": "-1: not computed yet"})
    if spec.scenario == "regulate":
        data["inside_paper_condition"] = (dims, np.full(shape, -1, np.int8), {
            "units": "1", "description": "y10 w10 >= 0 (1), < 0 (0), undefined (-1)"})
    data["chunk_done"] = (("chunk",), np.zeros(n_chunks, np.int8), {
        "units": "1", "description": "1 once the chunk's region is written (written after it)"})
    attrs = {"sweep_spec": spec.to_json(), "scenario": spec.scenario, "law": spec.law,
             "design": spec.design, "chunk_block": list(block), **provenance()}
    ds = xr.Dataset(data, coords=coords, attrs=attrs)
    enc = {k: {"chunks": block} for k in data if k != "chunk_done"}
    enc["chunk_done"] = {"chunks": (1,)}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    try:
        ds.to_zarr(tmp / "store", mode="w", encoding=enc, zarr_format=3, consolidated=False)
        os.replace(tmp / "store", path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _write_chunk(group: Any, chunk: Chunk, data: dict[str, NDArray[Any]]) -> None:
    """Write a chunk's variables into its region, then its completion marker."""
    for name, arr in data.items():
        group[name][chunk.region] = np.asarray(arr).reshape(chunk.shape)
    group["chunk_done"][chunk.id : chunk.id + 1] = np.array([1], np.int8)


def open_sweep(out: str | Path) -> Any:
    """The sweep's Dataset (``outcome`` as codes; see its ``flag_meanings``)."""
    import xarray as xr

    return xr.open_zarr(Path(out) / STORE, consolidated=False)


def outcome_names(ds: Any) -> list[str]:
    """Outcome names by code from the Dataset's attributes."""
    return str(ds["outcome"].attrs["flag_meanings"]).split()


# --- execution ----------------------------------------------------------------------------


def _dask_client(address: str) -> tuple[Any, Any]:
    """``local[:N]`` -> a LocalCluster (N processes, 1 thread each); else a scheduler address."""
    from distributed import Client, LocalCluster

    if address == "local" or address.startswith("local:"):
        n = os.cpu_count() or 1
        if address.startswith("local:"):
            tail = address.split(":", 1)[1]
            if not tail.isdigit() or int(tail) < 1:
                raise InvalidParameterError(f"--dask {address!r}: use local, local:N (N >= 1) "
                                            "or tcp://HOST:PORT")
            n = int(tail)
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=None)
        return Client(cluster), cluster
    if not address.startswith("tcp://"):
        raise InvalidParameterError(f"--dask {address!r}: use local, local:N or tcp://HOST:PORT")
    return Client(address), None


def _workers(client: Any) -> int:
    return len(client.scheduler_info().get("workers", {})) or 1


class _Bar:
    """tqdm on a terminal, plain log lines (about every 10 %) otherwise."""

    def __init__(self, total: int, note: Callable[[str], None]) -> None:
        self.total, self.note, self.done, self.last = total, note, 0, -1
        self.bar = None
        if sys.stderr.isatty() and total:
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="chunk", desc="sweep")

    def step(self) -> None:
        self.done += 1
        if self.bar is not None:
            self.bar.update(1)
            return
        dec = int(10 * self.done / max(self.total, 1))
        if dec != self.last:
            self.last = dec
            self.note(f"sweep: {self.done}/{self.total} chunks")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _atomic_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _iter_local(payloads: Sequence[dict[str, Any]], threads: int) -> Iterator[dict[str, Any]]:
    for pl in payloads:
        yield S.compute_chunk(pl, threads)


def _iter_dask(client: Any, payloads: Sequence[dict[str, Any]]) -> Iterator[dict[str, Any]]:
    from distributed import as_completed

    futs = [client.submit(S.compute_chunk, pl, 1, pure=False, key=f"sweep-chunk-{pl['chunk']}-"
                          f"{os.getpid()}-{time.time_ns()}") for pl in payloads]
    for fut in as_completed(futs):
        yield fut.result()
        fut.release()


def run(spec: SweepSpec | str | Path, out: str | Path, client: Any = None, resume: bool = False,
        *, dask: str | None = None, threads: int | None = None, figures: bool = True,
        note: Callable[[str], None] | None = None,
        _after_chunk: Callable[[int], None] | None = None) -> dict[str, Any]:
    """Run a sweep into ``out`` (``sweep.zarr``, ``summary.json``, ``figures/``).

    Args:
        spec: a :class:`SweepSpec` or the path of a spec TOML.
        out: output folder.
        client: a ``distributed.Client``: chunks become Dask tasks.
        resume: continue an existing ``out/sweep.zarr`` of the same spec (only the chunks
            without a completion marker are computed).
        dask: ``"local[:N]"`` or ``"tcp://HOST:PORT"``: make the client here (and close it).
        threads: local engine threads (default: all cores).
        figures: write ``out/figures/``.
        note: progress lines (default: stderr).
        _after_chunk: test hook, called with the number of chunks written so far.

    Returns:
        The summary (also written to ``out/summary.json``).

    Raises:
        InvalidParameterError: a bad spec (nothing written), an existing store without
            ``resume``, or a store of a different spec.
    """
    say = note or (lambda msg: print(msg, file=sys.stderr, flush=True))
    if not isinstance(spec, SweepSpec):
        spec = load_spec(spec)
    out = Path(out)
    store = out / STORE
    t0 = time.perf_counter()
    runs = S.plan(spec)  # validates every run before anything is written
    block = block_shape(spec.shape, spec.chunk_runs)
    chs = chunks(spec.shape, block)
    if store.exists():
        if not resume:
            raise InvalidParameterError(f"{store} exists: pass --resume to continue it, or "
                                        "choose another --out")
        import zarr

        group = zarr.open_group(str(store), mode="r+")
        if group.attrs.get("sweep_spec") != spec.to_json():
            raise InvalidParameterError(f"{store} holds a different spec; cannot resume it "
                                        "with this one (choose another --out)")
    else:
        _init_store(store, spec, block, len(chs))
        import zarr

        group = zarr.open_group(str(store), mode="r+")
    done = np.asarray(group["chunk_done"][:])
    todo = [c for c in chs if not done[c.id]]
    payloads = [S.payload(spec, [runs[i] for i in c.runs], c.id) for c in todo]
    own_client = None
    cluster = None
    if client is None and dask is not None:
        client, cluster = _dask_client(dask)
        own_client = client
    try:
        if client is not None:
            workers = _workers(client)
            it = _iter_dask(client, payloads)
        else:
            workers = 0
            it = _iter_local(payloads, threads or os.cpu_count() or 1)
        say(f"sweep: {spec.n_runs} runs in {len(chs)} chunks of <= {int(np.prod(block))}; "
            f"{len(todo)} to compute" + (f" on {workers} Dask workers" if client else ""))
        bar = _Bar(len(todo), say)
        by_id = {c.id: c for c in chs}
        n_written = 0
        t_run = time.perf_counter()
        try:
            for res in it:
                _write_chunk(group, by_id[res["chunk"]], res["data"])
                n_written += 1
                bar.step()
                if _after_chunk is not None:
                    _after_chunk(n_written)
        finally:
            bar.close()
        wall_run = time.perf_counter() - t_run
    finally:
        if own_client is not None:
            own_client.close()
        if cluster is not None:
            cluster.close()
    runs_computed = int(sum(len(c.runs) for c in todo))
    summary = _summary(out, spec, len(chs), len(todo), runs_computed, wall_run,
                       time.perf_counter() - t0, workers if client is not None else None,
                       threads or os.cpu_count() or 1)
    if figures:
        from slipwmr.sweep import figures as F

        F.write_figures(out, spec)
    say(f"sweep: {summary['runs']} runs, {summary['counts']}; {summary['chunks_computed']} "
        f"chunks computed in {summary['wall_time_s']:.2f} s -> {out}")
    return summary


def _summary(out: Path, spec: SweepSpec, n_chunks: int, computed: int, runs_computed: int,
             wall_run: float, wall_total: float, workers: int | None, cores: int
             ) -> dict[str, Any]:
    ds = open_sweep(out)
    names = outcome_names(ds)
    codes = np.asarray(ds["outcome"].values).ravel()
    counts = {n: int(np.sum(codes == i)) for i, n in enumerate(names)}
    counts["not_computed"] = int(np.sum(codes == S.NOT_RUN))
    early = None
    if "stopped_at_s" in ds:
        st = np.asarray(ds["stopped_at_s"].values).ravel()
        early = int(np.sum(st < spec.t_final - 1e-9))
    summary: dict[str, Any] = {
        "scenario": spec.scenario, "law": spec.law, "design": spec.design,
        "dims": {d: int(n) for d, n in zip(spec.dims, spec.shape, strict=True)},
        "runs": spec.n_runs, "counts": counts, "chunks": n_chunks,
        "chunks_computed": computed, "runs_computed": runs_computed,
        "wall_time_s": wall_total, "compute_wall_time_s": wall_run,
        "runs_per_s": runs_computed / wall_run if runs_computed and wall_run > 0 else 0.0,
        "stopped_early_or_diverged": early,
    }
    if workers is not None:
        summary["workers"] = workers
    else:
        summary["cores"] = cores
    ds.close()
    _atomic_text(out / SUMMARY, json.dumps(summary, indent=2, sort_keys=True) + "\n")
    return summary
