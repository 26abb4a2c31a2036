"""The equation index: for each paper equation, where it is derived, checked and emitted.

``make derive`` writes ``generated/equations.json`` (hashed in the manifest) so that an
installed slipwmr can answer ``slipwmr describe --eq 47`` without derive/:

* ``derived_in``: the derive functions whose docstring cites the equation (its first
  line, ``"Eqs. 46, 47: ..."``, or its body, ``"... (Eq. 47)"``) or whose emitted spec
  lists it, with ``derive/<file>.py:<line>``;
* ``paper_check``: the paper-check items covering it (label, quantity, verdict);
* ``artifacts``: the emitted functions whose manifest entry lists it.

Where the runtime uses those artifacts and which tests cite the equation are found at
query time by :mod:`slipwmr.equations` (they change with every edit of slipwmr/ or
tests/, which must not make generated/ stale). One label style everywhere: single
equation numbers, ranges expanded (:func:`derive.paper.expand_eq`).
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from derive import registry
from derive.paper import expand_eq
from derive.spec import FunctionSpec

FILE = "equations.json"
FORMAT = 1
REPO = Path(__file__).resolve().parent.parent
_ITEM = r"(?:\d+[a-z]?(?:\s*[-\u2013]\s*\d+)?)"
#: ``Eq. 9``, ``Eqs. 1b, 2, 6``, ``Eqs. 46-47``, ``Eqs. 68-70, 73`` and ``Eqs. 46 and 47``
CITATION = re.compile(rf"\bEqs?\.\s*({_ITEM}(?:\s*(?:,|and)\s*{_ITEM})*)")


def cited(text: str) -> list[str]:
    """Return the single equation labels cited in ``text`` (in order, no repeats)."""
    out: list[str] = []
    for m in CITATION.finditer(text):
        for tok in re.split(r"\s*(?:,|and)\s*", m.group(1)):
            tok = re.sub(r"\s*[-\u2013]\s*", "-", tok.strip())
            for lab in expand_eq(tok) if tok else ():
                if lab not in out:
                    out.append(lab)
    return out


def _site(fn: Any) -> tuple[str, int]:
    path = Path(inspect.getsourcefile(fn) or "")
    try:
        rel = path.resolve().relative_to(REPO).as_posix()
    except ValueError:
        rel = path.name
    lines, start = inspect.getsourcelines(fn)
    skip = next((i for i, t in enumerate(lines) if t.lstrip().startswith("def ")), 0)
    return rel, start + skip  # the def line, not a decorator's


def _qualname(fn: Any) -> str:
    return f"{fn.__module__}.{fn.__qualname__}"


def derive_functions(modules: Sequence[str]) -> list[Any]:
    """Every function defined (not imported) in ``modules``."""
    out = []
    for mod_name in modules:
        mod = importlib.import_module(mod_name)
        for obj in vars(mod).values():
            fn = getattr(obj, "__wrapped__", obj)
            if inspect.isfunction(fn) and fn.__module__ == mod_name:
                out.append(fn)
    return out


def build(specs: Sequence[FunctionSpec], functions: dict[str, dict[str, Any]],
          paper_items: Sequence[dict[str, Any]] | None) -> dict[str, Any]:
    """Return the index (the content of ``equations.json``).

    Args:
        specs: the emitted specs.
        functions: the manifest's ``functions`` table.
        paper_items: the paper check's items (``None`` when it did not run).
    """
    modules = [m for m in registry.MODULES if importlib.util.find_spec(m) is not None]
    emitted_by: dict[str, list[str]] = {}
    for spec in specs:
        emitted_by.setdefault(_qualname(spec.derive_fn), []).append(spec.name)
    eqs: dict[str, dict[str, Any]] = {}

    def slot(label: str) -> dict[str, Any]:
        return eqs.setdefault(label, {"derived_in": [], "paper_check": [], "artifacts": []})

    seen: set[tuple[str, str]] = set()
    fns = {_qualname(f): f for f in derive_functions(modules)}
    for spec in specs:
        fns.setdefault(_qualname(spec.derive_fn), spec.derive_fn)
    for qual, fn in sorted(fns.items()):
        if fn.__name__ == "emit_specs":
            continue  # registry glue, not a derivation
        doc = inspect.getdoc(fn) or ""
        first = doc.splitlines()[0] if doc else ""
        how = {lab: "docline" for lab in cited(first)}
        for lab in cited(doc):
            how.setdefault(lab, "docstring")
        for spec in specs:
            if spec.derive_fn is fn or _qualname(spec.derive_fn) == qual:
                for lab in spec.equations:
                    how.setdefault(lab, "spec")
        if not how:
            continue
        file, line = _site(fn)
        for lab, kind in how.items():
            if (lab, qual) in seen:
                continue
            seen.add((lab, qual))
            slot(lab)["derived_in"].append({
                "function": qual, "file": file, "line": line, "cites": kind,
                "docline": first, "emitted_as": sorted(emitted_by.get(qual, []))})
    rank = {"spec": 0, "docline": 1, "docstring": 2}
    for e in eqs.values():
        e["derived_in"].sort(key=lambda d: (not d["emitted_as"], rank[d["cites"]], d["file"],
                                            d["line"]))
    for item in paper_items or ():
        for lab in item.get("equations") or expand_eq(item["eq"]):
            slot(lab)["paper_check"].append({k: item.get(k, "") for k in (
                "eq", "quantity", "section", "verdict", "expected", "consequence")})
    for name, e in sorted(functions.items()):
        for lab in e["equations"]:
            slot(lab)["artifacts"].append(name)
    return {"format": FORMAT, "generator": "python -m derive (derive/equations.py)",
            "equations": dict(sorted(eqs.items(), key=lambda kv: _sort_key(kv[0])))}


def _sort_key(label: str) -> tuple[int, int, str]:
    m = re.match(r"^(\d+)(.*)$", label)
    return (0, int(m.group(1)), m.group(2)) if m else (1, 0, label)
