"""Loader of the committed CasADi artifacts in ``generated/``.

The folder is found in this order:

1. the environment variable ``SLIPWMR_GENERATED`` (a folder holding ``manifest.json``);
2. ``slipwmr/_generated`` inside an installed package (``pip install .`` ships
   ``generated/`` there as package data);
3. the repository's ``generated/`` next to the package (editable installs, checkouts).

Every file is checked against ``manifest.json`` before use: its sha256, and the
installed casadi version against the recorded one. The manifest's own metadata (ports,
labels, units, docs, order, equations, ...) is sealed by ``make derive`` with per-field
hashes (``meta_sha256``) and one hash of the whole manifest (``manifest_sha256``), checked
when the manifest is read. ``paper_check.json`` is read only through :func:`paper_check`,
which checks its recorded sha256. Any mismatch raises
:class:`~slipwmr.errors.StaleGeneratedError` naming the file, the cause and the fix.

From a checkout (``derive/`` beside the package) the first manifest read of the
checkout's ``generated/`` also compares ``derive/*.py`` with the manifest's
``derive_sources`` hashes and warns once per process (:class:`StaleDeriveWarning`) when
they differ; an installed wheel has no ``derive/`` and says nothing.
This module imports casadi only when a function is loaded, and never imports sympy.
"""

from __future__ import annotations

import hashlib
import json
import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from slipwmr.errors import StaleGeneratedError, UnknownFunctionError

if TYPE_CHECKING:
    import casadi

ENV_VAR = "SLIPWMR_GENERATED"
MANIFEST = "manifest.json"
FORMAT = 1
_REQUIRED_KEYS = ("file", "sha256", "inputs", "outputs", "equations", "docline", "derive_fn")
FIX = "run `make derive` (python -m derive) to regenerate generated/"
PAPER_CHECK = "paper_check.json"
#: per-entry port keys sealed by ``meta_sha256`` (besides the port order)
_PORT_KEYS = ("shape", "labels", "units", "docs", "symbols", "positive")

_PKG_DIR = Path(__file__).resolve().parent
#: a checkout's derive/ and generated/ (absent in an installed wheel)
_DERIVE_DIR = _PKG_DIR.parent / "derive"
_CHECKOUT_GENERATED = _PKG_DIR.parent / "generated"
_derive_checked: list[bool] = []
_manifests: dict[Path, tuple[tuple[int, int], dict[str, Any]]] = {}
_loaded: dict[tuple[Path, str], casadi.Function] = {}


@dataclass(frozen=True)
class PortInfo:
    """An input or output of an emitted function.

    Attributes:
        name: port name (``"x"``, ``"p"``, ``"xdot"``).
        shape: ``(rows, cols)``; always a column vector.
        labels: one name per entry.
        units: one unit per entry (angles in ``rad``).
        docs: one meaning per entry (from ``derive/symbols.py``), parallel to ``labels``.
    """

    name: str
    shape: tuple[int, int]
    labels: tuple[str, ...]
    units: tuple[str, ...]
    docs: tuple[str, ...] = ()


@dataclass(frozen=True)
class FunctionInfo:
    """What the manifest says about one emitted function.

    Attributes:
        name: function name (= file stem).
        inputs: input ports in call order.
        outputs: output ports in result order.
        equations: paper equation labels it implements.
        docline: first line of the derive function's docstring.
        derive_fn: qualified name of the derive function.
        notes: free text (e.g. the regularisation used).
        n_instructions: CasADi instruction count.
        file: path of the ``.casadi`` file.
    """

    name: str
    inputs: tuple[PortInfo, ...]
    outputs: tuple[PortInfo, ...]
    equations: tuple[str, ...]
    docline: str
    derive_fn: str
    notes: str
    n_instructions: int
    file: Path

    def input(self, name: str) -> PortInfo:
        """Return the input port called ``name``."""
        return _port(self.inputs, name, self.name)

    def output(self, name: str) -> PortInfo:
        """Return the output port called ``name``."""
        return _port(self.outputs, name, self.name)


def _port(ports: tuple[PortInfo, ...], name: str, fn: str) -> PortInfo:
    for p in ports:
        if p.name == name:
            return p
    raise KeyError(f"{fn} has no port {name!r}; ports: {[p.name for p in ports]}")


class StaleDeriveWarning(UserWarning):
    """``derive/`` of this checkout no longer matches the manifest's ``derive_sources``."""


def digest(obj: Any) -> str:
    """Return the sha256 of ``obj`` as canonical JSON (sorted keys, no spaces).

    The one hash of manifest metadata; ``derive/emit.py`` seals with it.
    """
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(text.encode()).hexdigest()


def metadata_hashes(entry: dict[str, Any]) -> dict[str, str]:
    """Return ``{field: digest}`` of one manifest function entry (its ``meta_sha256``).

    Fields: ``inputs.order`` / ``outputs.order`` (port names in call order), every port
    key as ``inputs.<port>.<key>`` (shape, labels, units, docs, symbols, positive), and
    every other entry key (file, sha256, equations, docline, derive_fn, notes, ...).
    """
    out: dict[str, str] = {}
    for kind in ("inputs", "outputs"):
        ports = entry.get(kind) or []
        out[f"{kind}.order"] = digest([p.get("name") for p in ports])
        for p in ports:
            for k in sorted(set(p) - {"name"}):
                out[f"{kind}.{p.get('name')}.{k}"] = digest(p[k])
    for k in sorted(set(entry) - {"inputs", "outputs", "meta_sha256"}):
        out[k] = digest(entry[k])
    return out


def seal(data: dict[str, Any]) -> dict[str, Any]:
    """Write ``meta_sha256`` into every function entry and ``manifest_sha256`` (in place).

    Returns:
        ``data``, sealed.
    """
    for e in data["functions"].values():
        e["meta_sha256"] = metadata_hashes(e)
    data.pop("manifest_sha256", None)
    data["manifest_sha256"] = digest(data)
    return data


def _check_seal(data: dict[str, Any], path: Path) -> None:
    problems = []
    for name, e in sorted(data["functions"].items()):
        rec = e.get("meta_sha256")
        if not isinstance(rec, dict):
            problems.append(f"{name} (no meta_sha256)")
            continue
        now = metadata_hashes(e)
        bad = sorted(k for k in set(now) | set(rec) if now.get(k) != rec.get(k))
        if bad:
            problems.append(f"{name} ({', '.join(bad)})")
    if not problems:
        rest = {k: v for k, v in data.items() if k != "manifest_sha256"}
        if data.get("manifest_sha256") != digest(rest):
            problems.append("the manifest as a whole (manifest_sha256: top-level fields or "
                            "the meta_sha256 records)")
    if problems:
        shown = "; ".join(problems[:6]) + (f"; ... ({len(problems)} entries in all)"
                                           if len(problems) > 6 else "")
        raise StaleGeneratedError(
            f"{path}: manifest metadata edited: {shown} differ from the hashes `make derive` "
            f"recorded; {FIX}", path=str(path), cause="manifest edited")


def _py_sources(root: Path) -> dict[str, str]:
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*.py")) if "__pycache__" not in p.parts}


def stale_derive_sources(data: dict[str, Any], derive_dir: Path) -> list[str]:
    """Return the ``derive/`` files that differ from the manifest's ``derive_sources``.

    Each item is ``"<path> (edited|added|removed)"``; empty when all match.
    """
    rec = data.get("derive_sources") or {}
    now = _py_sources(derive_dir)
    out = [f"{k} (edited)" for k in sorted(set(now) & set(rec)) if now[k] != rec[k]]
    out += [f"{k} (added)" for k in sorted(set(now) - set(rec))]
    out += [f"{k} (removed)" for k in sorted(set(rec) - set(now))]
    return out


def _warn_if_derive_stale(d: Path, data: dict[str, Any]) -> None:
    """Once per process, from a checkout only: warn when derive/ disagrees with the manifest."""
    if _derive_checked or d != _CHECKOUT_GENERATED.resolve():
        return
    _derive_checked.append(True)
    if not (_DERIVE_DIR / "__init__.py").is_file():
        return  # an installed wheel: no derive/ to compare
    stale = stale_derive_sources(data, _DERIVE_DIR)
    if stale:
        shown = ", ".join(stale[:5]) + (f", ... ({len(stale)} in all)" if len(stale) > 5
                                        else "")
        warnings.warn(f"{_DERIVE_DIR} no longer matches {d / MANIFEST} ({shown}): generated/ "
                      f"may be stale; {FIX}", StaleDeriveWarning, stacklevel=3)


def generated_dir() -> Path:
    """Return the folder holding ``manifest.json`` (see the module docstring for the order).

    Raises:
        StaleGeneratedError: no candidate folder holds a manifest.
    """
    env = os.environ.get(ENV_VAR)
    if env:
        d = Path(env).expanduser().resolve()
        if not (d / MANIFEST).is_file():
            raise StaleGeneratedError(f"{d / MANIFEST}: manifest missing ({ENV_VAR} points "
                                      f"there); {FIX}", path=str(d / MANIFEST),
                                      cause="manifest missing")
        return d
    for d in (_PKG_DIR / "_generated", _PKG_DIR.parent / "generated"):
        if (d / MANIFEST).is_file():
            return d
    where = _PKG_DIR.parent / "generated" / MANIFEST
    raise StaleGeneratedError(f"{where}: manifest missing; {FIX}", path=str(where),
                              cause="manifest missing")


def _resolve(directory: str | os.PathLike[str] | None) -> Path:
    return Path(directory).resolve() if directory is not None else generated_dir()


def manifest(directory: str | os.PathLike[str] | None = None) -> dict[str, Any]:
    """Return the parsed manifest of ``directory`` (default :func:`generated_dir`).

    Raises:
        StaleGeneratedError: the manifest is missing or not valid JSON.
    """
    d = _resolve(directory)
    path = d / MANIFEST
    try:
        st = path.stat()
    except FileNotFoundError as exc:
        raise StaleGeneratedError(f"{path}: manifest missing; {FIX}", path=str(path),
                                  cause="manifest missing") from exc
    key = (st.st_mtime_ns, st.st_size)
    hit = _manifests.get(d)
    if hit is not None and hit[0] == key:
        return hit[1]
    try:
        data = json.loads(path.read_text())
        if not isinstance(data, dict) or not isinstance(data.get("functions"), dict):
            raise ValueError("no 'functions' table")
        if data.get("format") != FORMAT:
            raise ValueError(f"format {data.get('format')!r}, this slipwmr reads {FORMAT}")
        for name, e in data["functions"].items():
            missing = [k for k in _REQUIRED_KEYS if k not in e]
            if missing:
                raise ValueError(f"entry {name!r} lacks {missing}")
    except (ValueError, UnicodeDecodeError) as exc:
        raise StaleGeneratedError(f"{path}: manifest invalid ({exc}); {FIX}", path=str(path),
                                  cause="manifest invalid") from exc
    _check_seal(data, path)
    _warn_if_derive_stale(d, data)
    _manifests[d] = (key, data)
    return data


def functions(directory: str | os.PathLike[str] | None = None) -> list[str]:
    """Return the sorted names of every emitted function."""
    return sorted(manifest(directory)["functions"])


def _entry(name: str, directory: str | os.PathLike[str] | None) -> tuple[Path, dict[str, Any]]:
    d = _resolve(directory)
    funcs = manifest(d)["functions"]
    if name not in funcs:
        raise UnknownFunctionError(
            f"unknown function {name!r} (known: {', '.join(sorted(funcs))}); if it was just "
            f"added to derive/, {FIX}", name=name, known=tuple(sorted(funcs)))
    return d, funcs[name]


def check_casadi_version(directory: str | os.PathLike[str] | None = None) -> None:
    """Raise :class:`StaleGeneratedError` if the installed casadi differs from the recorded one."""
    import casadi

    d = _resolve(directory)
    recorded = manifest(d).get("tools", {}).get("casadi")
    installed = str(casadi.__version__)  # type: ignore[attr-defined]
    if recorded != installed:
        raise StaleGeneratedError(
            f"{d / MANIFEST}: casadi version {installed} installed vs {recorded} "
            f"recorded in the manifest; install casadi=={recorded} or {FIX}",
            path=str(d / MANIFEST), cause="casadi version")


def read_verified(path: Path, sha256: str, what: str = "the file") -> bytes:
    """The bytes of a file of ``generated/``, checked against the manifest's ``sha256``.

    Args:
        path: the file.
        sha256: the hash the manifest records for it.
        what: what an edit means, for the message (``"the verdicts"``, ...).

    Raises:
        StaleGeneratedError: the file is missing (cause ``"missing file"``) or its bytes
            differ from the recorded hash (cause ``"hash mismatch"``).
    """
    try:
        data = path.read_bytes()
    except FileNotFoundError as exc:
        raise StaleGeneratedError(f"{path}: missing file listed in the manifest; {FIX}",
                                  path=str(path), cause="missing file") from exc
    got = hashlib.sha256(data).hexdigest()
    if got != sha256:
        raise StaleGeneratedError(
            f"{path}: hash mismatch (sha256 {got[:12]}… vs {sha256[:12]}… in the manifest: "
            f"{what} was edited or is from another derivation); {FIX}", path=str(path),
            cause="hash mismatch")
    return data


def _verified_path(name: str, directory: str | os.PathLike[str] | None) -> Path:
    d, entry = _entry(name, directory)
    path = d / entry["file"]
    read_verified(path, entry["sha256"])
    return path


def load(name: str, directory: str | os.PathLike[str] | None = None) -> casadi.Function:
    """Return the verified ``casadi.Function`` called ``name`` (cached after the first load).

    Args:
        name: a name from :func:`functions`.
        directory: folder to load from (default :func:`generated_dir`).

    Raises:
        StaleGeneratedError: the file is missing or differs from the manifest, the
            manifest is missing, or the installed casadi differs from the recorded one.
    """
    d = _resolve(directory)
    hit = _loaded.get((d, name))
    if hit is not None:
        return hit
    import casadi

    check_casadi_version(d)
    path = _verified_path(name, d)
    f = casadi.Function.load(str(path))
    if f.name() != name:
        raise StaleGeneratedError(f"{path}: holds Function {f.name()!r}, expected {name!r}; "
                                  f"{FIX}", path=str(path), cause="hash mismatch")
    _loaded[(d, name)] = f
    return f


def describe(name: str, directory: str | os.PathLike[str] | None = None) -> FunctionInfo:
    """Return the manifest's description of ``name``: ports, units, equations, docline."""
    d, e = _entry(name, directory)

    def ports(items: list[dict[str, Any]]) -> tuple[PortInfo, ...]:
        return tuple(PortInfo(p["name"], (int(p["shape"][0]), int(p["shape"][1])),
                              tuple(p["labels"]), tuple(p["units"]),
                              tuple(p.get("docs") or ("",) * len(p["labels"])))
                     for p in items)

    return FunctionInfo(name=name, inputs=ports(e["inputs"]), outputs=ports(e["outputs"]),
                        equations=tuple(e["equations"]), docline=e["docline"],
                        derive_fn=e["derive_fn"], notes=e.get("notes", ""),
                        n_instructions=int(e.get("n_instructions", 0)), file=d / e["file"])


def paper_check(directory: str | os.PathLike[str] | None = None) -> list[dict[str, Any]]:
    """Return the verified items of ``paper_check.json`` (the paper check's verdicts).

    The file's sha256 must equal the one the manifest records (``paper_check``).

    Raises:
        StaleGeneratedError: the manifest records no paper check, or the file is
            missing, edited or not a list of verdict items.
    """
    d = _resolve(directory)
    path = d / PAPER_CHECK
    rec = (manifest(d).get("paper_check") or {}).get(PAPER_CHECK)
    if rec is None:
        raise StaleGeneratedError(f"{d / MANIFEST}: records no {PAPER_CHECK} (the paper check "
                                  f"did not run); {FIX}", path=str(d / MANIFEST),
                                  cause="missing file")
    items = json.loads(read_verified(path, rec, "the verdicts"))
    if not isinstance(items, list) or not all(isinstance(i, dict) and "verdict" in i
                                              for i in items):
        raise StaleGeneratedError(f"{path}: not a list of verdict items; {FIX}",
                                  path=str(path), cause="manifest invalid")
    return items


def verify(directory: str | os.PathLike[str] | None = None) -> None:
    """Check the casadi version and every file's hash; raise on the first problem."""
    d = _resolve(directory)
    check_casadi_version(d)
    for name in functions(d):
        _verified_path(name, d)
    if manifest(d).get("paper_check"):
        paper_check(d)


def clear_cache() -> None:
    """Forget loaded functions and parsed manifests (tests use it after editing files)."""
    _manifests.clear()
    _loaded.clear()
