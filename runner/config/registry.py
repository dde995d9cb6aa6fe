"""Controller discovery: entry points (group ``tt3000.controllers``), ``module:Class``, ``path/file.py:Class``.

Built-in controllers register through the same entry-point group as third-party plug-ins.  Two
distributions registering one name are an error naming both (for that name only); a plug-in that
fails to import is listed as broken with its error and does not break the others.  Resolving one
name imports only that plug-in, so a broken or slow neighbour cannot affect a run.

Nothing here imports mujoco: the contract kit (:mod:`tt3000.runner.testing`) and ``tt3000 list`` use it.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import inspect
import sys
from dataclasses import dataclass
from importlib.metadata import EntryPoint, distributions
from pathlib import Path
from typing import Any

from tt3000.runner.config.errors import RegistryError, plugin_exit, safe_str

GROUP = "tt3000.controllers"
REQUIRED_METHODS = ("configure", "reset", "update", "telemetry")
#: Prefix of the module names given to controllers loaded from ``path/file.py:Class``.
FILE_MODULE_PREFIX = "tt3000_file_"


@dataclass
class ControllerEntry:
    """One discovered controller: its name, where it comes from, and the class or the error.

    origin: "distribution version" of the package that registers it (both, for a name conflict).
    target: the entry point's ``module:Class`` (all of them, for a name conflict).
    cls: the loaded class, or None when the entry is broken; error then says why.
    status: "ok", "broken" (import or check failed) or "conflict" (two packages, one name).
    """

    name: str
    origin: str
    target: str
    cls: type | None = None
    error: str | None = None
    status: str = "ok"

    @property
    def description(self) -> str:
        """One line: the class's ``description`` (or its docstring's first line), or the error."""
        if self.cls is None:
            label = "CONFLICT" if self.status == "conflict" else "BROKEN"
            return f"{label}: {self.error}"
        return describe(self.cls)


def describe(cls: type) -> str:
    """A controller class's one-line description: ``description``, else its docstring's first line."""
    desc = getattr(cls, "description", "")
    if not isinstance(desc, str) or not desc.strip():
        desc = inspect.getdoc(cls) or ""
    lines = [ln.strip() for ln in desc.strip().splitlines()]
    return lines[0] if lines and lines[0] else "(no description)"


def _check_class(cls: Any, where: str) -> type:
    if not inspect.isclass(cls):
        raise RegistryError(f"{where} is {type(cls).__name__} {cls!r}, not a class")
    missing = [m for m in REQUIRED_METHODS if not callable(getattr(cls, m, None))]
    if missing:
        raise RegistryError(
            f"{where} is not a controller: missing method(s) {', '.join(missing)} (see controllers/base.py)"
        )
    return cls


def _ep_dist_name(ep: EntryPoint) -> str:
    try:
        name = ep.dist.metadata["Name"]  # type: ignore[union-attr]
    except Exception:  # noqa: BLE001 - a malformed distribution must not break discovery
        name = None
    return str(name) if name else "unknown distribution"


def _ep_origin(ep: EntryPoint) -> str:
    """"distribution version" of the package that declares the entry point."""
    name = _ep_dist_name(ep)
    try:
        ver = ep.dist.version  # type: ignore[union-attr]
    except Exception:  # noqa: BLE001
        ver = None
    return f"{name} {ver}" if ver else name


def _norm(name: str) -> str:
    return name.lower().replace("-", "_").replace(".", "_")


def _scan() -> tuple[dict[str, list[EntryPoint]], dict[str, str]]:
    """Entry points of the group by name, and the distributions whose entry_points.txt cannot be read.

    Like importlib.metadata.entry_points(): a distribution found twice on the path counts once (the
    first).  Unlike it, one malformed distribution does not hide the others.
    """
    found: dict[str, list[EntryPoint]] = {}
    unreadable: dict[str, str] = {}
    seen: set[str] = set()
    for dist in distributions():
        try:
            key = _norm(str(getattr(dist, "_normalized_name", None) or dist.metadata["Name"] or ""))
        except Exception:  # noqa: BLE001
            key = ""
        if key and key in seen:
            continue
        seen.add(key)
        try:
            eps = list(dist.entry_points.select(group=GROUP))
        except Exception as exc:  # noqa: BLE001 - a malformed distribution must not break discovery
            try:
                text = dist.read_text("entry_points.txt") or ""
            except Exception:  # noqa: BLE001
                text = ""
            if f"[{GROUP}]" in text:
                try:
                    name = str(dist.metadata["Name"] or key or "unknown distribution")
                except Exception:  # noqa: BLE001
                    name = key or "unknown distribution"
                unreadable[f"<{name}>"] = f"its entry_points.txt cannot be read: {type(exc).__name__}: {safe_str(exc)}"
            continue
        for ep in eps:
            found.setdefault(ep.name, []).append(ep)
    return found, unreadable


def _grouped() -> dict[str, list[EntryPoint]]:
    return _scan()[0]


def entry_point_target(name: str) -> str | None:
    """The ``module:Class`` a registered name points to, read from metadata (nothing imported);
    None for a name that is not registered or is registered twice."""
    eps = _grouped().get(name, [])
    return eps[0].value.replace(" ", "") if len(eps) == 1 else None


#: Module names of tt3000-bench before 0.2 (plug-in API 1.x), when its folders were top-level packages.
_OLD_TOP_LEVEL = {"controllers": "tt3000.controllers", "runner": "tt3000.runner", "models": "tt3000.models"}


def import_failure(what: str, exc: BaseException) -> str:
    """The message for a plug-in that failed to import; names the fix for plug-ins of API 1.x."""
    missing = getattr(exc, "name", None) if isinstance(exc, ModuleNotFoundError) else None
    top = (missing or "").split(".")[0]
    if top in _OLD_TOP_LEVEL:
        return (f"importing {what} failed: it imports '{missing}', the module name of tt3000-bench before 0.2 "
                f"(plug-in API 1.x); tt3000-bench is now one package: change 'from {top}.' to "
                f"'from {_OLD_TOP_LEVEL[top]}.' in its imports (e.g. from tt3000.controllers.base import "
                "ControllerBase; from tt3000.runner.testing import check_controller), see docs/plugins.md")
    return f"importing {what} failed: {type(exc).__name__}: {safe_str(exc)}"


def names() -> list[str]:
    """The registered controller names, without importing any plug-in."""
    return sorted(_grouped())


def origins(name: str) -> list[str]:
    """"distribution version" of every package registering name (none, one, or a conflict), importing nothing."""
    return [_ep_origin(ep) for ep in _grouped().get(name, [])]


def _entry(name: str, eps: list[EntryPoint], load: Any = None) -> ControllerEntry:
    where = [_ep_origin(ep) for ep in eps]
    if len(eps) > 1:
        both = " and ".join(f"{o} ({ep.value})" for o, ep in zip(where, eps))
        return ControllerEntry(
            name,
            " and ".join(where),
            " | ".join(ep.value for ep in eps),
            error=f"{len(eps)} plug-ins register the name '{name}': {both}; uninstall one or rename its entry point",
            status="conflict",
        )
    ep = eps[0]
    entry = ControllerEntry(name, where[0], ep.value)
    try:
        cls = load(f"controller '{name}' ({ep.value}): its import", ep.load) if load is not None else ep.load()
        entry.cls = _check_class(cls, f"entry point '{name}' ({ep.value})")
    except RegistryError as exc:
        entry.error, entry.status = str(exc), "broken"
    except (Exception, SystemExit) as exc:  # noqa: BLE001 - a broken plug-in must not break discovery
        entry.error = import_failure(ep.value, exc)
        entry.status = "broken"
    return entry


def discover(load: Any = None) -> dict[str, ControllerEntry]:
    """Every controller registered in the entry-point group, loaded (or marked broken / conflicting), by name.

    A distribution whose entry_points.txt cannot be parsed is listed as a broken entry named
    ``<distribution>``.  ``load(what, fn)``: calls ``fn`` (an entry point's import) for the caller, e.g.
    under a time limit; a RegistryError it raises marks that entry broken.
    """
    grouped, unreadable = _scan()
    out = {name: _entry(name, eps, load) for name, eps in sorted(grouped.items())}
    for pseudo, error in sorted(unreadable.items()):
        out[pseudo] = ControllerEntry(pseudo, pseudo[1:-1], "", error=error, status="broken")
    return out


def registered_names(cls: type) -> list[str]:
    """The entry-point names that load exactly this class (imports only plug-ins of the class's own package)."""
    target = f"{cls.__module__}:{cls.__qualname__}"
    top = cls.__module__.split(".")[0]
    out = []
    for name, eps in sorted(_grouped().items()):
        for ep in eps:
            if ep.value.replace(" ", "") == target:
                out.append(name)
                break
            if ep.value.split(":")[0].split(".")[0] != top:
                continue
            try:
                if ep.load() is cls:
                    out.append(name)
                    break
            except (Exception, SystemExit):  # noqa: BLE001 - broken neighbours are not this class
                continue
    return out


def _file_module_name(path: Path) -> str:
    stem = "".join(c if c.isalnum() else "_" for c in path.stem)
    digest = hashlib.sha1(str(path.resolve()).encode()).hexdigest()[:8]
    return f"{FILE_MODULE_PREFIX}{stem}_{digest}"


def _load_file(path: Path, clsname: str) -> type:
    if not path.is_file():
        raise RegistryError(f"controller file {str(path)!r} does not exist")
    modname = _file_module_name(path)
    spec = importlib.util.spec_from_file_location(modname, path)
    if spec is None or spec.loader is None:
        raise RegistryError(f"cannot import {str(path)!r} as a Python file")
    module = importlib.util.module_from_spec(spec)
    sys.modules[modname] = module
    try:
        spec.loader.exec_module(module)
    except (Exception, SystemExit) as exc:  # noqa: BLE001
        sys.modules.pop(modname, None)
        raise RegistryError(import_failure(repr(str(path)), exc)) from None
    if not hasattr(module, clsname):
        raise RegistryError(f"{str(path)!r} has no class '{clsname}'")
    return _check_class(getattr(module, clsname), f"{path}:{clsname}")


def _module_origin(module: Any, modname: str) -> str:
    """"module (distribution version)" when an installed distribution provides it, else "module (path)"."""
    try:
        from importlib.metadata import packages_distributions, version

        dists = packages_distributions().get(modname.split(".")[0], [])
        if dists:
            return f"{modname} ({dists[0]} {version(dists[0])})"
    except Exception:  # noqa: BLE001 - the origin is informative only
        pass
    where = getattr(module, "__file__", None)
    return f"{modname} ({where})" if where else modname


def resolve(spec: str) -> tuple[type, str]:
    """A controller class from NAME, module:Class or path/file.py:Class; also its origin string.

    The origin is "distribution version" for a registered name, the file's absolute path for
    path/file.py:Class, and "module (distribution version or file)" for module:Class.
    """
    if not isinstance(spec, str) or not spec.strip():
        raise RegistryError(f"controller {spec!r}: expected NAME, module:Class or path/file.py:Class")
    if ":" in spec:
        left, _, clsname = spec.rpartition(":")
        if not clsname.isidentifier():
            raise RegistryError(
                f"controller {spec!r}: '{clsname}' is not a class name (expected module:Class or file.py:Class)"
            )
        if left.endswith(".py") or "/" in left or "\\" in left:
            path = Path(left)
            return _load_file(path, clsname), str(path.resolve())
        try:
            module = importlib.import_module(left)
        except (Exception, SystemExit) as exc:  # noqa: BLE001
            raise RegistryError(f"controller {spec!r}: {import_failure(f'module {left!r}', exc)}") from None
        if not hasattr(module, clsname):
            raise RegistryError(f"controller {spec!r}: module '{left}' has no class '{clsname}'")
        return _check_class(getattr(module, clsname), spec), _module_origin(module, left)
    grouped = _grouped()
    if spec not in grouped:
        from tt3000.runner.config.suggest import close_matches, hint

        known = sorted(grouped)
        shown = ", ".join(known[:20]) + (f" and {len(known) - 20} more (tt3000 list)" if len(known) > 20 else "")
        raise RegistryError(
            f"unknown controller '{spec[:100]}'{hint(close_matches(spec, known))}; installed: {shown or '(none)'}; "
            "or give module:Class or path/file.py:Class"
        )
    entry = _entry(spec, grouped[spec])
    if entry.cls is None:
        what = "is ambiguous" if entry.status == "conflict" else "is broken"
        raise RegistryError(f"controller '{spec}' ({entry.origin}) {what}: {entry.error}")
    return entry.cls, entry.origin


def instantiate(spec: str, params: dict[str, Any] | None = None) -> tuple[Any, str]:
    """Resolve and construct a controller with keyword parameters; errors name the parameter.

    Any exception of the constructor becomes a RegistryError naming the controller and its origin
    (a ConfigError's message, which names the key, is kept as it is).
    """
    cls, origin = resolve(spec)
    try:
        return cls(**(params or {})), origin
    except (TypeError, ValueError) as exc:
        raise RegistryError(f"controller {spec!r}: {safe_str(exc)}") from None
    except Exception as exc:  # noqa: BLE001 - a plug-in's constructor bug must not escape as a traceback
        raise RegistryError(
            f"controller {spec!r} ({origin}): its constructor raised {type(exc).__name__}: {safe_str(exc)}"
        ) from None
    except (SystemExit, KeyboardInterrupt) as exc:  # the plug-in's exit is its run's failure, not the command's
        raise plugin_exit(exc, f"controller {spec!r} ({origin}): its constructor") from None


def controller_instance(controller: Any, params: dict[str, Any] | None = None) -> tuple[Any, str, str]:
    """A constructed controller from what a caller gives: (instance, spec, origin); RegistryError otherwise.

    controller: a registered name or spec string (``pd``, ``module:Class``, ``path/file.py:Class``),
    a controller class (constructed with ``params``) or a controller instance (``params`` must be
    empty: it is already constructed).  spec is the string, or the class's ``name`` (its qualified name
    when it has none); origin says where the class came from.  The run (execute/) and the Gymnasium policy
    (envs/) resolve controllers here.
    """
    params = dict(params or {})
    if isinstance(controller, str):
        instance, origin = instantiate(controller, params)
        return instance, controller, origin
    cls = controller if isinstance(controller, type) else type(controller)
    missing = [m for m in REQUIRED_METHODS if not callable(getattr(cls, m, None))]
    if missing:
        raise RegistryError(f"controller {cls.__qualname__}: missing method(s) {', '.join(missing)} "
                            "(see tt3000.controllers.base)")
    spec = getattr(cls, "name", "") or cls.__qualname__
    origin = f"{cls.__module__}.{cls.__qualname__}"
    if not isinstance(controller, type):
        if params:
            raise RegistryError(f"controller {spec!r} is an instance: give its parameters to its constructor, "
                                "not params=")
        return controller, spec, origin
    try:
        return controller(**params), spec, origin
    except (TypeError, ValueError) as exc:  # ConfigError is a ValueError
        raise RegistryError(f"controller {spec!r}: {safe_str(exc)}") from None
    except (SystemExit, KeyboardInterrupt) as exc:  # the plug-in's exit is its run's failure, not the command's
        raise plugin_exit(exc, f"controller {spec!r} ({origin}): its constructor") from None
