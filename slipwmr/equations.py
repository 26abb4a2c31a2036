"""Trace one paper equation: ``slipwmr.find_equation("47")`` / ``slipwmr describe --eq 47``.

The answer joins two sources:

* ``generated/equations.json`` (written by ``make derive``, sha256 in the manifest,
  verified here): where the equation is derived (``derive/<file>.py:<line>``), its
  paper-check items and verdicts, and the emitted functions (artifacts) containing it;
* a scan, at query time, of the runtime package (``slipwmr/``, present in a checkout and
  in an installed wheel) for the places that name those artifacts (string constants, and
  uses of module-level tables of names such as ``CONTROLLERS[controller]``), and, from a checkout,
  of ``tests/`` for the tests named after the equation (``test_eq47_...``) or citing it
  in their docstring. Runtime and tests change with every edit; recording their line
  numbers in generated/ would make it stale for no change of the math.

A name assembled at run time (an f-string such as ``f"regulation_control_{law}"``) is
reported as a *hidden* use, so the index never pretends to be complete when it is not.
Equation labels are single numbers (``"46"``, ``"47"``), the style of the manifest and of
the paper check. This module never imports sympy or casadi.
"""

from __future__ import annotations

import ast
import fnmatch
import json
import os
import re
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

from slipwmr import generated as gen
from slipwmr.errors import StaleGeneratedError, UnknownFunctionError

FILE = "equations.json"
_PKG_DIR = Path(__file__).resolve().parent
_TESTS_DIR = _PKG_DIR.parent / "tests"
_LABEL_RE = re.compile(r"^(?:eqs?\.?\s*)?\(?\s*([0-9A-Za-z.]+?)\s*\)?$", re.IGNORECASE)
_CITE_RE = re.compile(r"\bEqs?\.\s*((?:\d+[a-z]?(?:\s*[-\u2013]\s*\d+)?)"
                      r"(?:\s*(?:,|and)\s*\d+[a-z]?(?:\s*[-\u2013]\s*\d+)?)*)")


@dataclass(frozen=True)
class Site:
    """A place in the source.

    Attributes:
        file: path relative to the repository (``slipwmr/turning.py``).
        line: 1-based line number.
        name: the function (or test) there; ``""`` at module level.
        note: what is there (e.g. ``"derivation (docline)"``, ``"hidden: f-string"``).
    """

    file: str
    line: int
    name: str
    note: str = ""

    def __str__(self) -> str:
        where = f"{self.file}:{self.line}"
        return f"{where} {self.name}" + (f" ({self.note})" if self.note else "")


@dataclass(frozen=True)
class EquationInfo:
    """Everything slipwmr knows about one paper equation.

    Attributes:
        label: the single equation label (``"47"``).
        derived_in: derive functions citing it (file:line; from ``equations.json``).
        paper_check: the paper-check items covering it (``eq``, ``quantity``, ``verdict``...).
        artifacts: the emitted functions containing it.
        runtime_uses: places in ``slipwmr/`` naming one of those artifacts.
        tests: tests named after the equation or citing it (a checkout only).
        tests_available: whether ``tests/`` was there to scan.
    """

    label: str
    derived_in: tuple[Site, ...]
    paper_check: tuple[dict[str, Any], ...]
    artifacts: tuple[str, ...]
    runtime_uses: tuple[Site, ...]
    tests: tuple[Site, ...]
    tests_available: bool

    def __str__(self) -> str:
        return format_equation(self)


def index(directory: str | os.PathLike[str] | None = None) -> dict[str, Any]:
    """Return the verified ``equations.json`` of ``directory`` (default: generated/).

    Raises:
        StaleGeneratedError: the manifest records no index, or the file is missing or
            differs from its recorded sha256.
    """
    d = Path(directory).resolve() if directory is not None else gen.generated_dir()
    rec = (gen.manifest(d).get("equations_index") or {}).get(FILE)
    path = d / FILE
    if rec is None:
        raise StaleGeneratedError(f"{d / gen.MANIFEST}: records no {FILE}; {gen.FIX}",
                                  path=str(d / gen.MANIFEST), cause="missing file")
    out: dict[str, Any] = json.loads(gen.read_verified(path, rec, "the equation index"))
    return out


def equation_labels(directory: str | os.PathLike[str] | None = None) -> list[str]:
    """Return every equation label the index knows."""
    return list(index(directory)["equations"])


def normalize(label: str) -> str:
    """``"Eq. 47"``, ``"(47)"``, ``"eq47"`` -> ``"47"``; ranges are refused (ask one number)."""
    m = _LABEL_RE.match(str(label).strip())
    if m is None:
        raise UnknownFunctionError(f"not an equation label: {label!r} (ask one number, "
                                   f"e.g. 47)", name=str(label))
    return m.group(1)


def _rel(path: Path) -> str:
    try:
        return path.resolve().relative_to(_PKG_DIR.parent).as_posix()
    except ValueError:
        return path.as_posix()


def _enclosing(tree: ast.AST) -> dict[int, str]:
    """Map each line to the innermost function/class defined around it."""
    spans: list[tuple[int, int, str]] = []

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                name = f"{prefix}{child.name}"
                spans.append((child.lineno, child.end_lineno or child.lineno, name))
                visit(child, name + ".")
            else:
                visit(child, prefix)

    visit(tree, "")
    out: dict[int, str] = {}
    for lo, hi, name in sorted(spans, key=lambda s: s[1] - s[0], reverse=True):
        for k in range(lo, hi + 1):
            out[k] = name
    return out


@cache
def _runtime_names() -> tuple[tuple[str, int, str, str, str], ...]:
    """Names in ``slipwmr/``: (file, line, fn, kind, s).

    Kinds: ``s`` a string constant; ``f`` an f-string pattern (``regulation_control_*``);
    ``v`` a use of a module-level table of names (``CONTROLLERS[controller]``), ``s`` being
    ``"<table>:<name>,<name>..."``.
    """
    out = []
    for path in sorted(_PKG_DIR.rglob("*.py")):
        if "__pycache__" in path.parts or "_generated" in path.parts:
            continue
        try:
            tree = ast.parse(path.read_text(encoding="utf-8"))
        except (SyntaxError, UnicodeDecodeError):
            continue
        where = _enclosing(tree)
        tables: dict[str, list[str]] = {}  # module-level tables of names, e.g. CONTROLLERS
        for stmt in tree.body:
            targets = (stmt.targets if isinstance(stmt, ast.Assign) else [stmt.target]
                       if isinstance(stmt, ast.AnnAssign) and stmt.value is not None else [])
            strings = [c.value for c in ast.walk(stmt) if isinstance(c, ast.Constant)
                       and isinstance(c.value, str) and re.fullmatch(r"[a-z0-9_]+", c.value)]
            for t in targets:
                if isinstance(t, ast.Name) and strings:
                    tables[t.id] = strings
        for node in ast.walk(tree):
            if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Load) and \
                    node.id in tables:
                out.append((_rel(path), node.lineno, where.get(node.lineno, ""), "v",
                            node.id + ":" + ",".join(tables[node.id])))
        inside_fstring = {id(v) for n in ast.walk(tree) if isinstance(n, ast.JoinedStr)
                          for v in n.values}
        # a subscript's key (``runs[f"regulation_{world}"]``) names a table entry, not an
        # emitted function
        keys = {id(n.slice) for n in ast.walk(tree) if isinstance(n, ast.Subscript)}
        for node in ast.walk(tree):
            if isinstance(node, ast.JoinedStr) and id(node) in keys:
                continue
            if isinstance(node, ast.JoinedStr):
                pat = "".join(v.value if isinstance(v, ast.Constant) and isinstance(v.value, str)
                              else "*" for v in node.values)
                if re.fullmatch(r"[a-z][a-z0-9]*_[a-z0-9_]*\*[a-z0-9_*]*", pat):
                    out.append((_rel(path), node.lineno, where.get(node.lineno, ""), "f", pat))
            elif (isinstance(node, ast.Constant) and isinstance(node.value, str)
                  and id(node) not in inside_fstring and re.fullmatch(r"[a-z0-9_]+", node.value)):
                out.append((_rel(path), node.lineno, where.get(node.lineno, ""), "s",
                            node.value))
    return tuple(out)


def runtime_uses(artifacts: tuple[str, ...]) -> tuple[Site, ...]:
    """Places in ``slipwmr/`` that name one of ``artifacts`` (and hidden f-string uses)."""
    wanted = set(artifacts)
    sites = []
    for file, line, fn, kind, s in _runtime_names():
        if kind == "s" and s in wanted:
            sites.append(Site(file, line, fn, f"names {s}"))
        elif kind == "v":
            table, _, names = s.partition(":")
            hit = sorted(wanted & set(names.split(",")))
            if hit:
                sites.append(Site(file, line, fn, f"via {table}: {', '.join(hit)}"))
        elif kind == "f":
            hit = sorted(a for a in wanted if fnmatch.fnmatchcase(a, s))
            if hit:
                sites.append(Site(file, line, fn, f"hidden: f-string {s!r} builds "
                                                  f"{', '.join(hit)} at run time"))
    return tuple(sorted(set(sites), key=lambda x: (x.file, x.line, x.note)))


@cache
def _tests() -> tuple[tuple[str, int, str, tuple[str, ...], tuple[str, ...]], ...]:
    """Test functions citing equations: (file, line, name, named after, cited in docstring)."""
    out = []
    for path in sorted(_TESTS_DIR.glob("test_*.py")):
        try:
            tree = ast.parse(path.read_text(encoding="utf-8"))
        except (SyntaxError, UnicodeDecodeError):
            continue
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and \
                    node.name.startswith("test_"):
                named = named_labels(node.name)
                cites: list[str] = []
                doc = ast.get_docstring(node) or ""
                for cm in _CITE_RE.finditer(doc):
                    for tok in re.split(r"\s*(?:,|and)\s*", cm.group(1)):
                        cites += _expand(tok.strip())
                if named or cites:
                    out.append((_rel(path), node.lineno, node.name, tuple(named),
                                tuple(dict.fromkeys(cites))))
    return tuple(out)


def named_labels(test_name: str) -> list[str]:
    """Equations a test is named after: ``test_eq46_47_law`` -> ``["46", "47"]``."""
    out: list[str] = []
    collecting = False
    for tok in test_name.split("_"):
        m = re.fullmatch(r"eqs?(\d+[a-z]?)", tok)
        if m:
            out.append(m.group(1))
            collecting = True
        elif collecting and re.fullmatch(r"\d+[a-z]?", tok):
            out.append(tok)
        else:
            collecting = False
    return list(dict.fromkeys(out))


def _expand(tok: str) -> list[str]:
    m = re.fullmatch(r"(\d+)\s*[-\u2013]\s*(\d+)", tok)
    if m and int(m.group(2)) > int(m.group(1)):
        return [str(k) for k in range(int(m.group(1)), int(m.group(2)) + 1)]
    return [tok] if tok else []


def find_equation(label: str, directory: str | os.PathLike[str] | None = None) -> EquationInfo:
    """Return where paper equation ``label`` is derived, checked, emitted, used and tested.

    Args:
        label: one equation label: ``"47"``, ``"Eq. 47"``, ``"1b"``, ``"App.Minv"``.
        directory: the generated/ folder (default: :func:`slipwmr.generated.generated_dir`).

    Raises:
        UnknownFunctionError: no such equation in the index (the CLI: exit 2).
        StaleGeneratedError: ``equations.json`` is missing or edited (exit 4).
    """
    lab = normalize(label)
    eqs = index(directory)["equations"]
    if lab not in eqs:
        raise UnknownFunctionError(
            f"unknown equation {label!r}: the index knows {', '.join(eqs)}", name=lab,
            known=tuple(eqs))
    e = eqs[lab]
    derived = tuple(Site(d["file"], int(d["line"]), d["function"],
                         f"{d['cites']}" + (f"; emitted as {', '.join(d['emitted_as'])}"
                                            if d["emitted_as"] else ""))
                    for d in e["derived_in"])
    artifacts = tuple(e["artifacts"])
    have_tests = _TESTS_DIR.is_dir()
    tests = tuple(Site(f, ln, name, "named after it" if lab in named else "cites it")
                  for f, ln, name, named, cites in _tests()
                  if lab in named or lab in cites) if have_tests else ()
    return EquationInfo(lab, derived, tuple(e["paper_check"]), artifacts,
                        runtime_uses(artifacts), tests, have_tests)


def format_equation(info: EquationInfo) -> str:
    """The text of ``slipwmr describe --eq N``."""
    lines = [f"Eq. {info.label}"]
    lines.append(f"  derived in ({len(info.derived_in)}):")
    lines += [f"    {s}" for s in info.derived_in] or ["    (no derive function cites it)"]
    lines.append(f"  paper check ({len(info.paper_check)}):")
    lines += [f"    Eq. {p['eq']}: {p['quantity']}: {p['verdict']}"
              + (f" (expected {p['expected']})" if p.get("expected") not in ("", p["verdict"])
                 else "") for p in info.paper_check] or ["    (no paper-check item)"]
    lines.append(f"  artifacts ({len(info.artifacts)}): "
                 + (", ".join(info.artifacts) or "(none: not emitted)"))
    lines.append(f"  runtime uses ({len(info.runtime_uses)}):")
    lines += [f"    {s}" for s in info.runtime_uses] or ["    (none in slipwmr/)"]
    if info.tests_available:
        lines.append(f"  tests ({len(info.tests)}):")
        lines += [f"    {s}" for s in info.tests] or ["    (no test named after or citing it)"]
    else:
        lines.append("  tests: tests/ not present (an installed package); run from a checkout")
    return "\n".join(lines)
