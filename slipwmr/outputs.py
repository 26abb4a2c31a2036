"""Output folders that appear whole or not at all (issue 11, item 7).

Every command writes into a fresh temporary folder beside its target
(``.<name>.tmp-XXXX``) and, when everything is written, swaps it into place: the old
target (if any) is renamed aside, the new one renamed in, the old one removed. The
whole folder is replaced, so no stale file of an earlier run survives. If the body
raises (a bad value, a crash, ``KeyboardInterrupt`` from Ctrl-C or SIGTERM), the
temporary folder is removed and the previous result is left as it was. The two
renames run with SIGINT/SIGTERM blocked, so an interrupt cannot fall between them.

A target that exists must be a folder slipwmr wrote (it holds :data:`MARKER`, or a
``metrics.json``/``report.md`` of an earlier version) or be empty: slipwmr never
replaces a folder of someone else's files.
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import shutil
import signal
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from slipwmr.errors import InvalidParameterError, SlipwmrError

#: the file that marks a folder as a slipwmr output (safe to replace as a whole)
MARKER = ".slipwmr-output"
#: errors that say the --out folder named cannot take a result (exit 2); others (ENOSPC, EIO,
#: ...) are the machine's (exit 1)
_WHERE_ERRNOS = frozenset({errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOTDIR, errno.EISDIR,
                           errno.EEXIST, errno.ENAMETOOLONG, errno.EXDEV})
_LEGACY = ("metrics.json", "report.md")


def check_output_target(target: str | os.PathLike[str]) -> Path:
    """Refuse an output target that cannot be written or must not be replaced.

    Checked before any run, so a refusal costs nothing and creates nothing.

    Raises:
        InvalidParameterError: ``target`` is a file, an existing folder that slipwmr did
            not write, or lies below a file or in a folder that is not writable.
    """
    path = Path(target)
    if path.exists() or path.is_symlink():
        if not path.is_dir():
            raise InvalidParameterError(f"--out {path}: is a file, not a folder; name a "
                                        "folder (it is created or replaced as a whole)")
        try:
            entries = {p.name for p in path.iterdir()}
        except OSError as exc:
            raise InvalidParameterError(f"--out {path}: cannot be read ({exc.strerror})"
                                        ) from exc
        if entries and MARKER not in entries and not entries & set(_LEGACY):
            raise InvalidParameterError(
                f"--out {path}: an existing folder slipwmr did not write (no {MARKER}); it "
                "would be replaced as a whole, so name a new or empty folder")
    parent = path.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise InvalidParameterError(f"--out {path}: {parent} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InvalidParameterError(f"--out {path}: the folder {parent} is not writable")
    return path


@contextlib.contextmanager
def _signals_blocked() -> Iterator[None]:
    sigs = {signal.SIGINT, signal.SIGTERM}
    try:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, sigs)
    except (AttributeError, OSError, ValueError):  # no pthread_sigmask (Windows)
        yield
        return
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


@contextlib.contextmanager
def atomic_output_dir(target: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary folder beside ``target``; on success it replaces ``target``.

    Args:
        target: the output folder (created, or replaced as a whole).

    Yields:
        The temporary folder to write everything into.

    Raises:
        InvalidParameterError: see :func:`check_output_target`, or the folder cannot be
            created (e.g. permission denied).
    """
    path = check_output_target(target)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.tmp-", dir=path.parent))
    except OSError as exc:
        raise InvalidParameterError(f"--out {path}: cannot create it ({exc.strerror})"
                                    ) from exc
    old: Path | None = None
    try:
        (tmp / MARKER).write_text("written by slipwmr; replaced as a whole by the next run\n")
        yield tmp
        os.chmod(tmp, 0o777 & ~_umask())
        with _signals_blocked():
            if path.is_dir():
                old = Path(tempfile.mkdtemp(prefix=f".{path.name}.old-", dir=path.parent))
                os.replace(path, old / path.name)
            try:
                os.replace(tmp, path)
            except OSError:
                if old is not None:  # put the previous result back
                    os.replace(old / path.name, path)
                raise
    except OSError as exc:
        what = f"--out {path}: cannot write it ({exc.strerror or exc})"
        if exc.errno in _WHERE_ERRNOS:  # the folder asked for: the user's input (exit 2)
            raise InvalidParameterError(what) from exc
        # the machine's fault (disk full, I/O error): not bad input (exit 1)
        raise SlipwmrError(f"{what}; the previous result is left as it was") from exc
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def finite(obj: Any) -> Any:
    """``obj`` with every non-finite float replaced by ``None`` (JSON has no NaN)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite(v) for v in obj]
    return obj


def dumps_json(doc: Any) -> str:
    """``doc`` as indented JSON with sorted keys, non-finite floats written as ``null``."""
    return json.dumps(finite(doc), indent=2, sort_keys=True, allow_nan=False, default=str) + "\n"
