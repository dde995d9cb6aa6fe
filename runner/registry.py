"""Controller discovery: entry points (group ``tt3000.controllers``), ``module:Class``, ``path/file.py:Class``.

Built-in controllers register through the same entry-point group as third-party plug-ins.  Two
entry points with one name are an error naming both; a plug-in that fails to import is listed as
broken with its error and does not break the others.
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import sys
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

GROUP = "tt3000.controllers"
REQUIRED_METHODS = ("configure", "reset", "update", "telemetry")


class RegistryError(ValueError):
    """A controller cannot be found or loaded; the message says which and why."""


@dataclass
class ControllerEntry:
    """One discovered controller: its name, where it comes from, and the class or the import error."""

    name: str
    origin: str
    target: str
    cls: type | None = None
    error: str | None = None

    @property
    def description(self) -> str:
        if self.cls is None:
            return f"BROKEN: {self.error}"
        desc = getattr(self.cls, "description", "") or (inspect.getdoc(self.cls) or "").split("\n")[0]
        return desc or "(no description)"


def _check_class(cls: Any, where: str) -> type:
    if not inspect.isclass(cls):
        raise RegistryError(f"{where} is not a class")
    missing = [m for m in REQUIRED_METHODS if not callable(getattr(cls, m, None))]
    if missing:
        raise RegistryError(f"{where} is not a controller: missing method(s) {', '.join(missing)} (see controllers/base.py)")
    return cls


def discover() -> dict[str, ControllerEntry]:
    """Every controller registered in the entry-point group, loaded (or marked broken)."""
    found: dict[str, list[Any]] = {}
    for ep in entry_points(group=GROUP):
        found.setdefault(ep.name, []).append(ep)
    out: dict[str, ControllerEntry] = {}
    for name, eps in sorted(found.items()):
        origins = [_ep_origin(ep) for ep in eps]
        if len({ep.value for ep in eps}) > 1:
            out[name] = ControllerEntry(
                name, " and ".join(origins), " | ".join(ep.value for ep in eps),
                error=f"two plug-ins register the name '{name}': {' and '.join(f'{o} ({ep.value})' for o, ep in zip(origins, eps))}; uninstall one or rename it",
            )
            continue
        ep = eps[0]
        entry = ControllerEntry(name, origins[0], ep.value)
        try:
            entry.cls = _check_class(ep.load(), f"entry point '{name}' ({ep.value})")
        except Exception as exc:  # noqa: BLE001 - a broken plug-in must not break discovery
            entry.error = f"{type(exc).__name__}: {exc}"
        out[name] = entry
    return out


def _ep_origin(ep: Any) -> str:
    dist = getattr(ep, "dist", None)
    if dist is not None:
        return f"{dist.metadata['Name']} {dist.version}"
    return "unknown distribution"


def _load_file(path: Path, clsname: str) -> type:
    if not path.is_file():
        raise RegistryError(f"controller file {str(path)!r} does not exist")
    modname = f"tt3000_plugin_{abs(hash(str(path.resolve())))}"
    spec = importlib.util.spec_from_file_location(modname, path)
    if spec is None or spec.loader is None:
        raise RegistryError(f"cannot import {str(path)!r} as a Python file")
    module = importlib.util.module_from_spec(spec)
    sys.modules[modname] = module
    try:
        spec.loader.exec_module(module)
    except Exception as exc:  # noqa: BLE001
        sys.modules.pop(modname, None)
        raise RegistryError(f"importing {str(path)!r} failed: {type(exc).__name__}: {exc}") from None
    if not hasattr(module, clsname):
        raise RegistryError(f"{str(path)!r} has no class '{clsname}'")
    return _check_class(getattr(module, clsname), f"{path}:{clsname}")


def resolve(spec: str) -> tuple[type, str]:
    """A controller class from NAME, module:Class or path/file.py:Class; also its origin string."""
    if ":" in spec:
        left, _, clsname = spec.rpartition(":")
        if not clsname.isidentifier():
            raise RegistryError(f"controller {spec!r}: '{clsname}' is not a class name (expected module:Class or file.py:Class)")
        if left.endswith(".py") or "/" in left or "\\" in left:
            path = Path(left)
            return _load_file(path, clsname), str(path)
        try:
            module = importlib.import_module(left)
        except Exception as exc:  # noqa: BLE001
            raise RegistryError(f"controller {spec!r}: importing module '{left}' failed: {type(exc).__name__}: {exc}") from None
        if not hasattr(module, clsname):
            raise RegistryError(f"controller {spec!r}: module '{left}' has no class '{clsname}'")
        return _check_class(getattr(module, clsname), spec), left
    entries = discover()
    if spec not in entries:
        names = ", ".join(sorted(entries)) or "(none installed)"
        raise RegistryError(f"unknown controller '{spec}'; installed: {names}; or give module:Class or path/file.py:Class")
    entry = entries[spec]
    if entry.cls is None:
        raise RegistryError(f"controller '{spec}' ({entry.origin}) is broken: {entry.error}")
    return entry.cls, entry.origin


def instantiate(spec: str, params: dict[str, Any] | None = None) -> tuple[Any, str]:
    """Resolve and construct a controller with keyword parameters; errors name the parameter."""
    cls, origin = resolve(spec)
    try:
        return cls(**(params or {})), origin
    except TypeError as exc:
        raise RegistryError(f"controller {spec!r}: {exc}") from None
    except ValueError as exc:
        raise RegistryError(f"controller {spec!r}: {exc}") from None
