"""The list of every emitted function.

Each module in :data:`MODULES` exposes ``emit_specs() -> list[FunctionSpec]``;
:func:`all_specs` collects them in this order and checks that names are unique and
of the form ``<group>_<quantity>``. Nothing here emits anything; see
:mod:`derive.emit`.
"""

from __future__ import annotations

import functools
import importlib
import importlib.util
import re
import warnings

from derive.spec import FunctionSpec

MODULES: tuple[str, ...] = (
    "derive.model",
    "derive.z_coordinates",
    "derive.regulation",
    "derive.turning",
    "derive.observer",
    "derive.robot",
)
_NAME_RE = re.compile(r"^[a-z][a-z0-9]*_[a-z0-9][a-z0-9_]*$")


class RegistryError(ValueError):
    """The registry is inconsistent (duplicate or malformed names, missing emit_specs)."""


class MissingModuleWarning(UserWarning):
    """A registry module does not exist yet; its functions are NOT emitted."""


def missing_modules() -> list[str]:
    """Return the registry modules that cannot be found."""
    return [m for m in MODULES if importlib.util.find_spec(m) is None]


@functools.lru_cache(maxsize=None)
def _module_specs(mod_name: str) -> tuple[FunctionSpec, ...]:
    """Return ``mod_name.emit_specs()`` (cached: derivations are deterministic and slow)."""
    mod = importlib.import_module(mod_name)
    emit_specs = getattr(mod, "emit_specs", None)
    if emit_specs is None:
        raise RegistryError(f"{mod_name} has no emit_specs()")
    return tuple(emit_specs())


def collect() -> tuple[list[FunctionSpec], list[str]]:
    """Collect every module's specs; return them and the list of missing modules.

    A module that does not exist is skipped with a loud :class:`MissingModuleWarning`
    (this only happens while the package is being written; a test asserts all
    modules exist). A module that exists but fails to import raises.

    Raises:
        RegistryError: a module lacks ``emit_specs``, or names clash or are malformed.
    """
    specs: list[FunctionSpec] = []
    missing: list[str] = []
    owner: dict[str, str] = {}
    for mod_name in MODULES:
        if importlib.util.find_spec(mod_name) is None:
            missing.append(mod_name)
            warnings.warn(f"registry module {mod_name} does not exist: its functions are NOT "
                          f"emitted (allowed only while developing)", MissingModuleWarning,
                          stacklevel=2)
            continue
        for spec in _module_specs(mod_name):
            if not isinstance(spec, FunctionSpec):
                raise RegistryError(f"{mod_name}.emit_specs() returned {type(spec).__name__}, "
                                    f"not FunctionSpec")
            if not _NAME_RE.match(spec.name):
                raise RegistryError(f"{mod_name}: name {spec.name!r} is not <group>_<quantity> "
                                    f"(lower case, digits, underscores)")
            if spec.name in owner:
                raise RegistryError(f"{spec.name!r} emitted by both {owner[spec.name]} and "
                                    f"{mod_name}")
            owner[spec.name] = mod_name
            specs.append(spec)
    return specs, missing


def all_specs() -> list[FunctionSpec]:
    """Return every registered :class:`FunctionSpec` (see :func:`collect`)."""
    return collect()[0]


def by_module() -> dict[str, list[str]]:
    """Return ``{module: [function names]}`` for the modules that exist."""
    out: dict[str, list[str]] = {}
    for mod_name in MODULES:
        if importlib.util.find_spec(mod_name) is None:
            continue
        out[mod_name] = [s.name for s in _module_specs(mod_name)]
    return out
