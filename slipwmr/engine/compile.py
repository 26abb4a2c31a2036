"""Compiling CasADi Functions to C, and the on-disk cache of the built libraries.

A library is keyed by the SHA-256 of its generated C, the compiler, the flags and
the CasADi version (``<name>_<key>``). Its file name also records the SHA-256 of the
library's own bytes, ``<name>_<key>-<sha256>.so``, and every load re-hashes the file
first: a truncated, corrupt or half-written library is deleted and rebuilt, never
handed to ``dlopen`` (which would crash the process with a Bus error). Builds happen
in a private temporary directory and are moved into place with ``os.replace`` under
an exclusive ``fcntl.flock`` on ``<name>_<key>.lock``, so concurrent processes
building the same configuration compile it once and leave exactly one library.

Where the cache cannot be written (read-only, ``$SLIPWMR_CACHE`` naming a file, no
space), the engine falls back to a temporary cache for the process and says so
once; where even that fails, or there is no C compiler, to CasADi's VM (same
results, slower), said once.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import subprocess
import tempfile
import time
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from slipwmr.errors import SlipwmrError

try:  # POSIX; elsewhere builds are not serialised (the atomic rename still holds)
    import fcntl
except ImportError:  # pragma: no cover
    fcntl = None  # type: ignore[assignment]

DEFAULT_CFLAGS: tuple[str, ...] = ("-O2", "-fno-semantic-interposition", "-fPIC", "-shared")
"""Compiler flags for the horizon library.

Measured by ``python -m slipwmr.bench`` (compile sweep, full slip plant, gcc 12, AMD
EPYC, turning loop): -O0 compiles in 0.2 s but runs 2x slower; -O1 compiles in 0.4 s,
-O2 in 0.75 s and runs 5 % faster, -O3 takes 1.2 s for 1 % more. -O2 keeps the compiled
engine clear of its 1.3x-the-C-floor bar; a compile is paid once per configuration
(cached). ``-fno-semantic-interposition`` lets the compiler inline CasADi's helpers
(``casadi_sq``, ``casadi_sign``: global symbols, so in ``-fPIC`` code every call
otherwise goes through the PLT): 3-9 % faster, the same results. No -ffast-math: it
would break the non-finite checks that detect divergence."""

OPTIONAL_CFLAGS: frozenset[str] = frozenset({"-fno-semantic-interposition"})
"""Flags dropped (and the build retried) when the compiler rejects them."""

_warned_vm = False
_warned_tmp = False
_tmp_cache: Path | None = None


@dataclass(frozen=True)
class BuildInfo:
    """How a horizon Function was obtained.

    Attributes:
        backend: ``"compiled"`` or ``"vm"``.
        library: path of the shared library, if compiled.
        cache_hit: the library was loaded from the cache (no compiler run).
        seconds: wall time of code generation + compile (or load).
    """

    backend: str
    library: Path | None
    cache_hit: bool
    seconds: float


class _CacheUnusable(OSError):
    """The cache directory cannot be created or written."""


def _configured_dir() -> Path:
    env = os.environ.get("SLIPWMR_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "slipwmr"


def _temporary_cache(reason: str) -> Path:
    """The process's temporary cache (created on first use; said once)."""
    global _tmp_cache, _warned_tmp
    if _tmp_cache is None or not _tmp_cache.is_dir():
        _tmp_cache = Path(tempfile.mkdtemp(prefix="slipwmr-cache-"))
    if not _warned_tmp:
        warnings.warn(f"slipwmr: the compile cache {_configured_dir()} is unusable ({reason}); "
                      f"using the temporary cache {_tmp_cache} for this process",
                      RuntimeWarning, stacklevel=5)
        _warned_tmp = True
    return _tmp_cache


def cache_dir() -> Path:
    """The compiled-library cache: ``$SLIPWMR_CACHE`` or ``~/.cache/slipwmr``.

    Falls back to a temporary directory (with a one-time warning) when the
    configured one cannot be created (e.g. ``$SLIPWMR_CACHE`` names a file).

    Raises:
        OSError: not even a temporary directory can be created.
    """
    d = _configured_dir()
    try:
        d.mkdir(parents=True, exist_ok=True)
        if not d.is_dir():
            raise NotADirectoryError(str(d))
    except OSError as e:
        return _temporary_cache(f"{type(e).__name__}: {e}")
    return d


def find_compiler() -> str | None:
    """The C compiler: ``$CC`` if set, else ``cc`` or ``gcc`` on ``PATH``."""
    cands = [os.environ["CC"]] if os.environ.get("CC") else ["cc", "gcc", "clang"]
    for c in cands:
        path = shutil.which(c)
        if path:
            return path
    return None


def _fallback(reason: str, fs: Sequence[ca.Function], require: bool, t0: float
              ) -> tuple[list[ca.Function], BuildInfo]:
    global _warned_vm
    if require:
        raise SlipwmrError(f"cannot compile {fs[0].name()!r}: {reason}")
    if not _warned_vm:
        warnings.warn(
            f"slipwmr: {reason}; running the CasADi VM instead (slower, same results)",
            RuntimeWarning,
            stacklevel=5,
        )
        _warned_vm = True
    return list(fs), BuildInfo("vm", None, False, time.perf_counter() - t0)


def sha256_file(path: Path) -> str:
    """SHA-256 of a file's bytes (hex)."""
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _valid_library(d: Path, stem: str) -> Path | None:
    """The cached library of ``stem`` whose bytes match the hash in its name.

    Libraries that fail the check (truncated, corrupt, renamed) are deleted
    (best effort: a read-only cache keeps them, they are just never loaded).
    """
    for lib in sorted(d.glob(f"{stem}-*.so")):
        want = lib.name[len(stem) + 1 : -3]
        try:
            ok = len(want) == 64 and sha256_file(lib) == want
        except OSError:
            ok = False
        if ok:
            return lib
        with contextlib.suppress(OSError):
            lib.unlink()
    return None


@contextlib.contextmanager
def _locked(d: Path, stem: str) -> Iterator[None]:
    """Hold an exclusive lock on ``<stem>.lock`` in ``d``.

    Raises:
        _CacheUnusable: the lock file cannot be created (read-only cache).
    """
    try:
        fh = (d / f"{stem}.lock").open("a")
    except OSError as e:
        raise _CacheUnusable(f"{type(e).__name__}: {e}") from e
    try:
        if fcntl is not None:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        yield
    finally:
        fh.close()  # closing releases the lock


def _compile(cc: str, cflags: Sequence[str], code: str, d: Path, stem: str
             ) -> tuple[Path | None, str]:
    """Compile ``code`` into ``d/<stem>-<sha256>.so`` atomically; ``(path, error)``.

    Raises:
        _CacheUnusable: ``d`` cannot be written.
    """
    try:
        tmpd = tempfile.mkdtemp(prefix=f".{stem}.", dir=d)
    except OSError as e:
        raise _CacheUnusable(f"{type(e).__name__}: {e}") from e
    try:
        src = Path(tmpd) / f"{stem}.c"
        out = Path(tmpd) / f"{stem}.so"
        try:
            src.write_text(code)
        except OSError as e:
            raise _CacheUnusable(f"{type(e).__name__}: {e}") from e
        # relative names: the library's bytes do not depend on the temporary path
        proc = subprocess.run([cc, *cflags, src.name, "-o", out.name, "-lm"], cwd=tmpd,
                              capture_output=True, text=True)
        if proc.returncode != 0:
            return None, proc.stderr.strip()[:500]
        final = d / f"{stem}-{sha256_file(out)}.so"
        try:
            os.replace(out, final)
        except OSError as e:
            raise _CacheUnusable(f"{type(e).__name__}: {e}") from e
        return final, ""
    finally:
        shutil.rmtree(tmpd, ignore_errors=True)


def _load(fs: Sequence[ca.Function], lib: Path) -> list[ca.Function]:
    return [ca.external(f.name(), str(lib)) for f in fs]


def compile_functions(
    fs: Sequence[ca.Function],
    *,
    cflags: Sequence[str] = DEFAULT_CFLAGS,
    require: bool = False,
    directory: Path | None = None,
    name: str | None = None,
) -> tuple[list[ca.Function], BuildInfo]:
    """Compile CasADi Functions into one C library and load them, with a disk cache.

    See the module docstring for the cache protocol (hash-checked loads, atomic
    writes under a lock, fallbacks).

    Args:
        fs: the Functions (distinct names).
        cflags: compiler flags (must produce a shared library).
        require: raise instead of falling back to the VM.
        directory: cache directory; default :func:`cache_dir`.
        name: the library's name stem; default the first Function's name.

    Returns:
        The loaded Functions (``casadi.external``), or ``fs`` themselves on
        fallback, and a :class:`BuildInfo`.

    Raises:
        SlipwmrError: ``require`` and no compiler, the compilation failed or no
            cache directory could be written.
    """
    t0 = time.perf_counter()
    cc = find_compiler()
    if cc is None:
        return _fallback("no C compiler found (set $CC)", fs, require, t0)
    lib_name = name or fs[0].name()
    cg = ca.CodeGenerator(f"{lib_name}.c", {"with_header": False})
    for f in fs:
        cg.add(f)
    code = cg.dump()
    key = hashlib.sha256(
        "\0".join([code, cc, *cflags, ca.CasadiMeta.version()]).encode()
    ).hexdigest()[:24]
    stem = f"{lib_name}_{key}"
    dirs: list[Path | None] = [directory] if directory is not None else [None]
    reason = ""
    for attempt in range(2):
        try:
            d = dirs[attempt] or cache_dir()
        except OSError as e:
            return _fallback(f"no writable cache directory ({e})", fs, require, t0)
        hit = _valid_library(d, stem) if d.is_dir() else None
        if hit is not None:
            return _load(fs, hit), BuildInfo("compiled", hit, True, time.perf_counter() - t0)
        try:
            with _locked(d, stem):
                hit = _valid_library(d, stem)  # built by another process meanwhile?
                if hit is not None:
                    return _load(fs, hit), BuildInfo("compiled", hit, True,
                                                     time.perf_counter() - t0)
                lib, err = _compile(cc, cflags, code, d, stem)
        except _CacheUnusable as e:
            reason = str(e)
            if attempt == 0:
                try:
                    dirs.append(_temporary_cache(reason))
                except OSError as e2:
                    return _fallback(f"the compile cache is unusable ({reason}) and no "
                                     f"temporary cache can be created ({e2})", fs, require, t0)
                continue
            return _fallback(f"no writable cache directory ({reason})", fs, require, t0)
        if lib is None and OPTIONAL_CFLAGS.intersection(cflags):
            plain = tuple(c for c in cflags if c not in OPTIONAL_CFLAGS)
            return compile_functions(fs, cflags=plain, require=require, directory=directory,
                                     name=name)
        if lib is None:
            return _fallback(f"C compilation failed ({cc}): {err}", fs, require, t0)
        return _load(fs, lib), BuildInfo("compiled", lib, False, time.perf_counter() - t0)
    return _fallback(f"no writable cache directory ({reason})", fs, require, t0)


def compile_function(
    f: ca.Function,
    *,
    cflags: Sequence[str] = DEFAULT_CFLAGS,
    require: bool = False,
    directory: Path | None = None,
) -> tuple[ca.Function, BuildInfo]:
    """Compile one CasADi Function to C and load it (see :func:`compile_functions`).

    Returns:
        The loaded Function (``casadi.external``) or ``f`` itself on fallback, and
        a :class:`BuildInfo`.

    Raises:
        SlipwmrError: ``require`` and no compiler or the compilation failed.
    """
    got, info = compile_functions([f], cflags=cflags, require=require, directory=directory)
    return got[0], info
