"""Turn :class:`~derive.spec.FunctionSpec` objects into the files of ``generated/``.

:func:`generate` is the one code path behind both ``make derive`` and
``make check-generated``: it writes into a folder

* ``<name>.casadi`` per function (``casadi.Function.save``; Function name = file stem),
* ``c/slipwmr_generated.c`` and ``.h``: one C bundle of all functions, documented,
* ``c/slipwmr_step.c`` and ``.h``: the closed-loop step API (:mod:`derive.c_step`),
* ``paper_check.json`` and ``PAPER_CHECK.md`` from ``derive.check.run`` (when present),
* ``equations.json``: the equation index (:mod:`derive.equations`),
* ``manifest.json``: tool versions, the hash of the derive sources, and per function
  the hash of its expressions and of its file, its ports, equations, derive function,
  notes and operation counts,
* ``README.md``: how the folder is made and checked.

:func:`compare_dirs` is the freshness comparison: file set, manifest, bytes, and for
``.casadi`` files whose bytes differ an evaluation of both at seeded points that tells
whether the math changed or only the tool.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import inspect
import json
import platform
import re
import tempfile
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import sympy as sp

from derive.spec import FunctionSpec
from derive.to_casadi import heads, translate
from slipwmr.generated import seal

MANIFEST = "manifest.json"
README = "README.md"
C_DIR = "c"
C_BASENAME = "slipwmr_generated"
PAPER_CHECK_FILES = ("paper_check.json", "PAPER_CHECK.md")
FORMAT = 1
# Manifest keys that may differ between two machines without the artifacts differing.
_IGNORED_FOR_FRESHNESS = (("tools", "python"),)
_NAME_RE = re.compile(r"^[a-z][a-z0-9]*_[a-z0-9][a-z0-9_]*$")
DERIVE_DIR = Path(__file__).resolve().parent

_README_TEXT = """\
# generated/ — written by `make derive`, never edited by hand

Every file here is produced by `python -m derive` (`make derive`) from the SymPy
derivations in `derive/`:

- `<group>_<quantity>.casadi`: one serialized `casadi.Function` per emitted quantity
  (Function name = file stem, named inputs and outputs);
- `c/slipwmr_generated.c`, `c/slipwmr_generated.h`: the same functions as one C bundle
  (CasADi code generation; compiles with `gcc -std=c99 -Wall -Wextra -Werror`), the
  header documenting every function's equations and entries (unit, meaning);
- `c/slipwmr_step.c`, `c/slipwmr_step.h`: the closed-loop step API of the Sec. 4.2
  turning loop (fixed memory; `examples/c/` runs it with no Python);
- `paper_check.json`, `PAPER_CHECK.md`: the paper check (`derive.check`);
- `equations.json`: the equation index behind `slipwmr describe --eq N` (`derive.equations`);
- `manifest.json`: tool versions, the sha256 of the derive sources, and per function
  the sha256 of its SymPy expressions and of its file, its inputs and outputs (names,
  shapes, labels, units), the paper equations, the derive function and the first line
  of its docstring, notes and operation counts.

Freshness is checked by `make check-generated` (`python -m derive --check`), which
regenerates into a temporary folder with the same code path and compares file set,
manifest and bytes; CI runs it. The runtime (`slipwmr.load`) refuses a file whose
sha256 or casadi version disagrees with `manifest.json`. If either complains, run
`make derive` and commit the result.
"""


class EmitError(ValueError):
    """A FunctionSpec cannot be emitted (bad name, non-symbol input, clash, ...)."""


def sha256_bytes(data: bytes) -> str:
    """Return the hex sha256 of ``data``."""
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: Path) -> str:
    """Return the hex sha256 of the file at ``path``."""
    return sha256_bytes(path.read_bytes())


def derive_sources() -> dict[str, str]:
    """Return ``{relative path: sha256}`` of every ``*.py`` file under ``derive/``."""
    out = {}
    for p in sorted(DERIVE_DIR.rglob("*.py")):
        if "__pycache__" in p.parts:
            continue
        out[p.relative_to(DERIVE_DIR).as_posix()] = sha256_file(p)
    return out


def _tree_hash(expr: sp.Basic, cache: dict[sp.Basic, str]) -> str:
    """Merkle hash of ``expr``: atoms by ``srepr``, other nodes by head and child hashes.

    Equivalent to hashing ``srepr(expr)`` (same tree, same result) but linear in the
    number of *distinct* sub-trees, where ``srepr`` repeats shared sub-trees.
    """
    stack: list[tuple[sp.Basic, bool]] = [(expr, False)]
    while stack:
        node, ready = stack.pop()
        if node in cache:
            continue
        if not node.args:
            cache[node] = sha256_bytes(sp.srepr(node).encode())
        elif ready:
            kids = ",".join(cache[a] for a in node.args)
            cache[node] = sha256_bytes(f"{type(node).__name__}({kids})".encode())
        else:
            stack.append((node, True))
            stack.extend((a, False) for a in node.args if a not in cache)
    return cache[expr]


def expression_hash(spec: FunctionSpec) -> str:
    """Return the sha256 of the spec's input symbols and output expressions.

    Symbols are hashed by ``srepr`` (name and assumptions), expressions by a Merkle
    hash over their tree (atoms by ``srepr``); argument order is SymPy's canonical
    sort order, not a hash order, so the hash is stable across processes and seeds.
    """
    cache: dict[sp.Basic, str] = {}
    doc = {
        "name": spec.name,
        "inputs": [[p.name, [sp.srepr(s) for s in p.entries]] for p in spec.inputs],
        "outputs": [[p.name, [_tree_hash(sp.sympify(e), cache) for e in p.entries]]
                    for p in spec.outputs],
    }
    return sha256_bytes(json.dumps(doc, sort_keys=True).encode())


def validate(spec: FunctionSpec) -> None:
    """Check a spec's name and ports; raise :class:`EmitError` naming the problem."""
    if not _NAME_RE.match(spec.name):
        raise EmitError(f"function name {spec.name!r} is not of the form <group>_<quantity>")
    names = [p.name for p in spec.inputs] + [p.name for p in spec.outputs]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise EmitError(f"{spec.name}: port names used twice (inputs and outputs must all "
                        f"differ): {dup}")
    seen: dict[sp.Symbol, str] = {}
    for p in spec.inputs:
        for s in p.entries:
            if not isinstance(s, sp.Symbol):
                raise EmitError(f"{spec.name}: input {p.name} entry {s} is not a Symbol")
            if s in seen:
                raise EmitError(f"{spec.name}: symbol {s} is in inputs {seen[s]} and {p.name}")
            seen[s] = p.name
    free = set().union(*[sp.sympify(e).free_symbols for p in spec.outputs for e in p.entries])
    missing = sorted(str(s) for s in free - set(seen))
    if missing:
        raise EmitError(f"{spec.name}: outputs use symbols that are no input: {missing}")


def build_function(spec: FunctionSpec, cse: bool = True) -> ca.Function:
    """Build the named ``casadi.Function`` of ``spec``.

    Each input port becomes one column vector of ``SX.sym`` named after its symbols;
    all outputs are translated together (one CSE over the whole function).

    Args:
        spec: the function to build.
        cse: passed to :func:`derive.to_casadi.translate`.
    """
    validate(spec)
    symbol_map: dict[sp.Symbol, ca.SX] = {}
    ins = []
    for p in spec.inputs:
        col = []
        for s in p.entries:
            sx = ca.SX.sym(s.name)
            symbol_map[s] = sx  # type: ignore[index]
            col.append(sx)
        ins.append(ca.vertcat(*col) if col else ca.SX(0, 1))
    flat = [e for p in spec.outputs for e in p.entries]
    scalars = translate(flat, symbol_map, cse=cse)
    outs, k = [], 0
    for p in spec.outputs:
        n = len(p.entries)
        outs.append(ca.vertcat(*scalars[k:k + n]) if n else ca.SX(0, 1))
        k += n
    return ca.Function(spec.name, ins, outs, [p.name for p in spec.inputs],
                       [p.name for p in spec.outputs])


def _docline(fn: object) -> str:
    doc = inspect.getdoc(fn) or ""
    return doc.strip().splitlines()[0] if doc.strip() else ""


def _qualname(fn: object) -> str:
    mod = getattr(fn, "__module__", "?")
    return f"{mod}.{getattr(fn, '__qualname__', repr(fn))}"


def _port_entry(p: Any, is_input: bool) -> dict[str, Any]:
    d: dict[str, Any] = {"name": p.name, "shape": [len(p.entries), 1],
                         "labels": list(p.labels), "units": list(p.units),
                         "docs": list(p.docs) if p.docs else [""] * len(p.entries)}
    if is_input:
        d["symbols"] = [s.name for s in p.entries]
        d["positive"] = [bool(s.is_positive) for s in p.entries]
    return d


def _patch_c_source(text: str) -> str:
    """Mark CasADi's fixed-ABI work arguments as used so ``-Wextra -Werror`` passes.

    CasADi's entry points all take ``(arg, res, iw, w, mem)``; scalar SX functions
    use only some. We add ``(void)`` casts (no behaviour change) rather than silence
    the warning. Raises if the expected signatures are absent (casadi changed).
    """
    sig = (r"(static int casadi_f\d+\(const casadi_real\*\* arg, casadi_real\*\* res, "
           r"casadi_int\* iw, casadi_real\* w, int mem\) \{\n)")
    text, n_body = re.subn(sig, r"\1  (void)arg; (void)res; (void)iw; (void)w; (void)mem;\n",
                           text)
    text, n_rel = re.subn(r"(CASADI_SYMBOL_EXPORT void \w+_release\(int mem\) \{\n)",
                          r"\1  (void)mem;\n", text)
    if n_body == 0 or n_body != n_rel:
        raise EmitError(f"C bundle: expected one body and one release per function, found "
                        f"{n_body} and {n_rel}; casadi's code generator changed")
    note = ("/* slipwmr: written by `make derive` (derive/emit.py); (void) casts mark\n"
            " * CasADi's unused work arguments. Never edit by hand. */\n")
    return note + text


def _c_comment_lines(text: str) -> str:
    return text.replace("*/", "* /")


def function_comment(name: str, entry: dict[str, Any]) -> str:
    """Return the C comment documenting function ``name`` from its manifest entry.

    SymForce-style: the derive function's docline, the paper equations, and every
    input/output entry with its index, label, unit and meaning.
    """
    lines = [f"/* {name}: {entry.get('docline', '')}",
             f" *   paper equations: {', '.join(entry.get('equations', [])) or '-'}",
             f" *   derived by {entry.get('derive_fn', '?')} (derive/); "
             f"Do NOT modify by hand: run `make derive`."]
    if entry.get("notes"):
        lines.append(f" *   notes: {entry['notes']}")
    for kind, key in (("input", "inputs"), ("output", "outputs")):
        for k, p in enumerate(entry.get(key, [])):
            n = p["shape"][0]
            lines.append(f" *   {kind} {k} '{p['name']}' ({n} entries; "
                         f"{'arg' if key == 'inputs' else 'res'}[{k}]):")
            docs = p.get("docs") or [""] * n
            for i, (lab, unit, doc) in enumerate(zip(p["labels"], p["units"], docs,
                                                     strict=True)):
                lines.append(f" *     [{i}] {lab} [{unit}]: {doc}")
    return _c_comment_lines("\n".join(lines)) + "\n */\n"


def _patch_c_header(text: str, entries: dict[str, dict[str, Any]]) -> str:
    """Put each function's documentation comment before its declarations."""
    for name, entry in entries.items():
        decl = f"int {name}(const casadi_real** arg,"
        if text.count(decl) != 1:
            raise EmitError(f"C header: expected one declaration of {name}, found "
                            f"{text.count(decl)}; casadi's code generator changed")
        text = text.replace(decl, function_comment(name, entry) + decl)
    note = ("/* slipwmr_generated.h: written by `make derive` (derive/emit.py) from the SymPy\n"
            " * derivations in derive/. Do NOT modify by hand. Each function is documented\n"
            " * below: its paper equations and every input/output entry with unit and\n"
            " * meaning (Wheel 1 is the right wheel). The closed-loop step API built on\n"
            " * these functions is in slipwmr_step.h. */\n")
    return note + text


def write_c_bundle(functions: Sequence[ca.Function], out_dir: Path,
                   entries: dict[str, dict[str, Any]] | None = None) -> None:
    """Write ``c/slipwmr_generated.c`` and ``.h`` with every function in ``functions``.

    Args:
        functions: the CasADi functions.
        out_dir: the generated/ folder being written.
        entries: manifest entries by name; when given, the header documents each function.
    """
    cdir = out_dir / C_DIR
    cdir.mkdir(parents=True, exist_ok=True)
    gen = ca.CodeGenerator(f"{C_BASENAME}.c", {"with_header": True})
    for f in functions:
        gen.add(f)
    gen.generate(str(cdir) + "/")
    src = cdir / f"{C_BASENAME}.c"
    src.write_text(_patch_c_source(src.read_text()))
    if entries is not None:
        hdr = cdir / f"{C_BASENAME}.h"
        hdr.write_text(_patch_c_header(hdr.read_text(), entries))


def run_paper_check(out_dir: Path) -> bool:
    """Run ``derive.check.run(out_dir)`` if that module and function exist.

    Returns:
        Whether the paper check ran.
    """
    if importlib.util.find_spec("derive.check") is None:
        return False
    mod = importlib.import_module("derive.check")
    run = getattr(mod, "run", None)
    if run is None:
        return False
    run(out_dir)
    return True


def tool_versions() -> dict[str, str]:
    """Return the versions recorded in the manifest."""
    casadi_version = str(ca.__version__)  # type: ignore[attr-defined]
    return {"casadi": casadi_version, "sympy": sp.__version__,
            "python": platform.python_version()}


def emit(specs: Sequence[FunctionSpec], out_dir: Path, *, paper_check: bool = True,
         missing_modules: Sequence[str] = (),
         timings: dict[str, float] | None = None,
         composed: Sequence[Any] = ()) -> dict[str, Any]:
    """Write every artifact of ``specs`` into ``out_dir`` (which should be empty).

    Args:
        specs: the functions to emit (names must be unique).
        out_dir: target folder; created if needed.
        paper_check: also run ``derive.check.run(out_dir)`` when it exists.
        missing_modules: registry modules that were skipped (recorded in the manifest).
        timings: if given, filled with seconds per phase (``casadi``, ``c_bundle``,
            ``paper_check``); timings never go into the manifest.

    Returns:
        The manifest (also written to ``out_dir/manifest.json``).
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    names = [s.name for s in specs]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise EmitError(f"function names emitted twice: {dup}")
    clock = {"t": time.perf_counter()}

    def lap(phase: str) -> None:
        now = time.perf_counter()
        if timings is not None:
            timings[phase] = now - clock["t"]
        clock["t"] = now

    funcs: dict[str, Any] = {}
    built = []
    for spec in sorted(specs, key=lambda s: s.name):
        f = build_function(spec)
        path = out_dir / f"{spec.name}.casadi"
        f.save(str(path))
        built.append(f)
        entry: dict[str, Any] = {
            "file": path.name,
            "sha256": sha256_file(path),
            "expr_sha256": expression_hash(spec),
            "inputs": [_port_entry(p, True) for p in spec.inputs],
            "outputs": [_port_entry(p, False) for p in spec.outputs],
            "equations": list(spec.equations),
            "derive_fn": _qualname(spec.derive_fn),
            "docline": _docline(spec.derive_fn),
            "notes": spec.notes,
            "tags": list(spec.tags),
            "heads": sorted(heads([e for p in spec.outputs for e in p.entries])),
            "n_instructions": int(f.n_instructions()),
            "n_nodes": int(f.n_nodes()),
        }
        domain = getattr(spec, "domain", ())
        if domain:
            entry["domain"] = {k: [float(lo), float(hi)] for k, lo, hi in domain}
        funcs[spec.name] = entry
    _emit_composed(composed, built, funcs, out_dir)
    lap("casadi")
    c_files: dict[str, str] = {}
    if built:
        write_c_bundle(built, out_dir, funcs)
        for ext in ("c", "h"):
            rel = f"{C_DIR}/{C_BASENAME}.{ext}"
            c_files[rel] = sha256_file(out_dir / rel)
        from derive import c_step

        for rel in c_step.write(out_dir, funcs):
            c_files[rel] = sha256_file(out_dir / rel)
    lap("c_bundle")
    ran = run_paper_check(out_dir) if paper_check else False
    lap("paper_check")
    pc_files = {n: sha256_file(out_dir / n) for n in PAPER_CHECK_FILES
                if ran and (out_dir / n).exists()}
    from derive import equations

    pc_path = out_dir / PAPER_CHECK_FILES[0]
    index = equations.build(specs, funcs, json.loads(pc_path.read_text())
                            if ran and pc_path.exists() else None)
    (out_dir / equations.FILE).write_text(json.dumps(index, indent=2, sort_keys=True) + "\n")
    lap("equation_index")
    (out_dir / README).write_text(_README_TEXT)
    manifest: dict[str, Any] = {
        "format": FORMAT,
        "generator": "python -m derive (make derive)",
        "tools": tool_versions(),
        "derive_sources_sha256": sha256_bytes(
            json.dumps(derive_sources(), sort_keys=True).encode()),
        "derive_sources": derive_sources(),
        "functions": funcs,
        "c_bundle": c_files,
        "paper_check": pc_files if ran else None,
        "equations_index": {equations.FILE: sha256_file(out_dir / equations.FILE)},
        "missing_registry_modules": list(missing_modules),
    }
    seal(manifest)
    (out_dir / MANIFEST).write_text(json.dumps(manifest, sort_keys=True, indent=2) + "\n")
    return manifest


#: what each port of a composed (EKF) function holds, prefixed to its entries' meanings
_COMPOSED_ROLES: dict[str, str] = {
    "x": "estimate", "x_pred": "predicted estimate", "x_upd": "updated estimate",
    "P": "covariance entry", "P_pred": "predicted covariance entry",
    "P_upd": "updated covariance entry", "q": "process noise variance of",
    "r": "measurement noise variance of", "y": "measurement", "innov": "innovation",
    "nis": "normalised innovation squared (chi-square with dim(y) degrees of freedom)",
    "tau": "applied motor torque", "p": "plant parameter", "dt": "estimator period [s]"}


def _emit_composed(composed: Sequence[Any], built: list[Any], funcs: dict[str, Any],
                   out_dir: Path) -> None:
    """Build each :class:`derive.spec.ComposedSpec` from the built functions (hook, H)."""
    by_name = {f.name(): f for f in built}
    for cs in sorted(composed, key=lambda c: c.name):
        if not _NAME_RE.match(cs.name) or cs.name in funcs:
            raise EmitError(f"composed function name {cs.name!r} malformed or emitted twice")
        f = cs.build(dict(by_name))
        known: dict[str, str] = {}  # meanings of the labels of the functions it is built from
        for u in cs.uses:
            for port_ in (*funcs[u]["inputs"], *funcs[u]["outputs"]):
                for lab, doc in zip(port_["labels"], port_.get("docs", []), strict=False):
                    known.setdefault(lab, doc)

        def docs(port_name: str, labels: Sequence[str], cs: Any = cs,
                 known: dict[str, str] = known) -> list[str]:
            role = _COMPOSED_ROLES.get(port_name, f"{port_name} of {cs.name}")
            out = []
            for lab in labels:  # q_<state>, r_<measurement>: the variance of that entry
                key = lab if lab in known else lab.split("_", 1)[-1]
                out.append(f"{role}: {known[key]}" if key in known else f"{role}: {lab}")
            return out

        path = out_dir / f"{cs.name}.casadi"
        f.save(str(path))
        built.append(f)
        funcs[cs.name] = {
            "file": path.name, "sha256": sha256_file(path),
            "expr_sha256": sha256_bytes(json.dumps(
                [cs.name, [funcs[u]["expr_sha256"] for u in cs.uses]]).encode()),
            "inputs": [{"name": n, "shape": [len(lab), 1], "labels": list(lab),
                        "units": list(un), "docs": docs(n, lab), "symbols": list(lab),
                        "positive": [False] * len(lab)}
                       for n, lab, un in cs.inputs],
            "outputs": [{"name": n, "shape": [len(lab), 1], "labels": list(lab),
                         "units": list(un), "docs": docs(n, lab)} for n, lab, un in cs.outputs],
            "equations": list(cs.equations), "derive_fn": _qualname(cs.derive_fn),
            "docline": _docline(cs.derive_fn), "notes": cs.notes, "tags": list(cs.tags),
            "heads": [], "composed_from": list(cs.uses),
            "n_instructions": int(f.n_instructions()), "n_nodes": int(f.n_nodes()),
        }


# --- freshness comparison -----------------------------------------------------------


@dataclass(frozen=True)
class Finding:
    """One difference between a committed and a freshly generated folder.

    Attributes:
        path: file path relative to the folder.
        kind: ``"missing"`` (fresh has it, committed does not), ``"stale"`` (committed
            has it, fresh does not), ``"manifest"``, ``"edited"`` (a committed file
            disagrees with its own manifest), ``"math changed"``, ``"tool only"``
            (bytes differ, values agree), ``"bytes"``.
        detail: human-readable explanation.
    """

    path: str
    kind: str
    detail: str

    def __str__(self) -> str:
        return f"{self.path}: {self.kind}: {self.detail}"


def _files(root: Path) -> set[str]:
    return {p.relative_to(root).as_posix() for p in root.rglob("*")
            if p.is_file() and "__pycache__" not in p.parts}


def _strip_ignored(m: dict[str, Any]) -> dict[str, Any]:
    m = json.loads(json.dumps(m))
    for path in _IGNORED_FOR_FRESHNESS:
        d = m
        for k in path[:-1]:
            d = d.get(k, {})
        d.pop(path[-1], None)
    return m


def _dict_diff(a: Any, b: Any, prefix: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            key = f"{prefix}.{k}" if prefix else str(k)
            if k not in a:
                out.append(f"{key} only in fresh")
            elif k not in b:
                out.append(f"{key} only in committed")
            else:
                out.extend(_dict_diff(a[k], b[k], key))
        return out
    return [] if a == b else [f"{prefix}: {a!r} -> {b!r}"]


def sample_points(f: ca.Function, n: int, seed: int,
                  domain: dict[str, list[float]] | None = None,
                  positive: dict[str, list[bool]] | None = None,
                  symbols: dict[str, list[str]] | None = None) -> list[list[np.ndarray]]:
    """Draw ``n`` seeded input tuples for ``f``.

    Entries are uniform in [-1, 1], in [0.1, 2] for positive symbols, or in the
    spec's declared ``domain`` box (by symbol name) when given.
    """
    rng = np.random.default_rng(seed)
    domain = domain or {}
    positive = positive or {}
    symbols = symbols or {}
    pts = []
    for _ in range(n):
        args = []
        for i in range(f.n_in()):
            name = f.name_in(i)
            size = f.size1_in(i)
            lo = np.full(size, -1.0)
            hi = np.full(size, 1.0)
            for j, is_pos in enumerate(positive.get(name, [])):
                if is_pos:
                    lo[j], hi[j] = 0.1, 2.0
            for j, sym in enumerate(symbols.get(name, [])):
                if sym in domain:
                    lo[j], hi[j] = domain[sym]
            args.append(rng.uniform(lo, hi))
        pts.append(args)
    return pts


def _io_signature(f: ca.Function) -> tuple[Any, ...]:
    return (tuple((f.name_in(i), f.size_in(i)) for i in range(f.n_in())),
            tuple((f.name_out(i), f.size_out(i)) for i in range(f.n_out())))


def compare_functions(a: ca.Function, b: ca.Function, entry: dict[str, Any] | None = None,
                      n: int = 25, seed: int = 20261213) -> str | None:
    """Evaluate two Functions at seeded points; return a difference or ``None``.

    Args:
        a: committed function.
        b: fresh function.
        entry: manifest entry of the fresh function (for positive symbols and domain).
        n: number of points.
        seed: RNG seed.
    """
    if _io_signature(a) != _io_signature(b):
        return f"interface changed: {_io_signature(a)} -> {_io_signature(b)}"
    entry = entry or {}
    positive = {p["name"]: p.get("positive", []) for p in entry.get("inputs", [])}
    symbols = {p["name"]: p.get("symbols", []) for p in entry.get("inputs", [])}
    for args in sample_points(b, n, seed, entry.get("domain"), positive, symbols):
        ra = [np.asarray(x.full()).ravel() for x in _as_list(a.call(args))]
        rb = [np.asarray(x.full()).ravel() for x in _as_list(b.call(args))]
        for i, (x, y) in enumerate(zip(ra, rb, strict=True)):
            if not np.allclose(x, y, rtol=1e-12, atol=1e-12, equal_nan=True):
                return (f"output {b.name_out(i)} differs at input "
                        f"{[list(map(float, v)) for v in args]}: {x.tolist()} vs {y.tolist()}")
    return None


def _as_list(res: Any) -> list[Any]:
    return list(res) if isinstance(res, (list, tuple)) else [res]


def compare_dirs(committed: Path, fresh: Path) -> list[Finding]:
    """Compare a committed ``generated/`` with a fresh one; return the differences.

    Differing ``.casadi`` bytes are classified by evaluating both Functions at
    seeded points: ``"math changed"`` if any output differs (or the interface
    does), else ``"tool only"``.
    """
    findings: list[Finding] = []
    a_files, b_files = _files(committed), _files(fresh)
    for rel in sorted(b_files - a_files):
        findings.append(Finding(rel, "missing", "generated now but not in the committed folder"))
    for rel in sorted(a_files - b_files):
        findings.append(Finding(rel, "stale", "committed but no longer generated"))
    fresh_manifest: dict[str, Any] = {}
    if MANIFEST in a_files and MANIFEST in b_files:
        try:
            ma = json.loads((committed / MANIFEST).read_text())
        except json.JSONDecodeError as exc:
            ma = {}
            findings.append(Finding(MANIFEST, "manifest", f"committed manifest unreadable: {exc}"))
        fresh_manifest = json.loads((fresh / MANIFEST).read_text())
        diffs = _dict_diff(_strip_ignored(ma), _strip_ignored(fresh_manifest))
        if diffs:
            shown = "; ".join(diffs[:12]) + (f"; ... ({len(diffs)} in all)"
                                              if len(diffs) > 12 else "")
            findings.append(Finding(MANIFEST, "manifest", shown))
        recorded = {**{e.get("file", ""): e.get("sha256") for e in
                       ma.get("functions", {}).values() if isinstance(e, dict)},
                    **(ma.get("c_bundle") or {}), **(ma.get("paper_check") or {}),
                    **(ma.get("equations_index") or {})}
        for rel, sha in sorted(recorded.items()):
            if rel in a_files and sha != sha256_file(committed / rel):
                findings.append(Finding(rel, "edited", "sha256 differs from the committed "
                                        "manifest's (edited by hand or half-regenerated)"))
    entries = fresh_manifest.get("functions", {})
    for rel in sorted(a_files & b_files):
        if rel == MANIFEST:
            continue
        pa, pb = committed / rel, fresh / rel
        if pa.read_bytes() == pb.read_bytes():
            continue
        if rel.endswith(".casadi"):
            try:
                fa, fb = ca.Function.load(str(pa)), ca.Function.load(str(pb))
            except RuntimeError as exc:
                findings.append(Finding(rel, "math changed", f"cannot load: {exc}"))
                continue
            diff = compare_functions(fa, fb, entries.get(Path(rel).stem))
            if diff:
                findings.append(Finding(rel, "math changed", diff))
            else:
                findings.append(Finding(rel, "tool only", "bytes differ but values agree at "
                                        "seeded points (serializer/tool change)"))
        elif rel.endswith(".json"):
            try:
                same = json.loads(pa.read_text()) == json.loads(pb.read_text())
            except json.JSONDecodeError:
                same = False
            findings.append(Finding(rel, "bytes", "JSON content differs" if not same
                                    else "JSON formatting differs"))
        else:
            findings.append(Finding(rel, "bytes", "content differs"))
    return findings


def generate(out_dir: Path, specs: Sequence[FunctionSpec] | None = None,
             missing_modules: Iterable[str] | None = None) -> dict[str, Any]:
    """Generate the whole ``generated/`` content into ``out_dir`` (the make-derive path).

    Args:
        out_dir: target folder.
        specs: the specs to emit; default: :func:`derive.registry.all_specs`.
        missing_modules: registry modules that were skipped (default: asked from the
            registry when ``specs`` is ``None``).
    """
    if specs is None:
        from derive import registry

        specs, missing = registry.collect()
        missing_modules = missing
        return emit(list(specs), out_dir, missing_modules=list(missing_modules or ()),
                    composed=registry.all_composed())
    return emit(list(specs), out_dir, missing_modules=list(missing_modules or ()))


def fresh_tempdir() -> tempfile.TemporaryDirectory[str]:
    """Return a temporary folder for a fresh generation."""
    return tempfile.TemporaryDirectory(prefix="slipwmr-generated-")
