"""Tuned-gains files (``tt3000 tune`` writes them; ``run``, ``sweep`` and ``reproduce`` read them).

A params file is data, never code: its ``controller`` field is compared, as a normalised string,
with the controller the command was given, and nothing is ever imported because a file says so
(a sweep without ``--controller`` adopts a file's controller only when it is a registered name)::

    controller = "slotine_li"        # optional: the controller the gains are for
    [params]                         # keyword parameters of the controller
    Lambda = 20.0
    [tune]                           # provenance (ignored when reading)
    method = "es"
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from tt3000.runner.config.errors import FileFormatError
from tt3000.runner.config.files import atomic_write_text, read_toml_table

FILE_KEYS = ("controller", "params", "tune")


#: Longest ``controller`` string a params file may hold.
MAX_SPEC = 1000


def file_of_spec(spec: str) -> str | None:
    """The file of a ``path/file.py:Class`` spec, as written; None for a name or ``module:Class``."""
    left, sep, _cls = spec.strip().rpartition(":")
    if sep and (left.endswith(".py") or "/" in left or "\\" in left):
        return left
    return None


def normalise_spec(spec: str, base: Path | None = None) -> str:
    """A controller spec as a comparable string, importing nothing.

    ``path/file.py:Class`` becomes the resolved absolute path (relative to ``base``, default the
    working directory) and the class; a registered name becomes its entry point's ``module:Class``
    (read from the package metadata); ``module:Class`` stays as it is.  A path that cannot be
    resolved (a NUL character, a loop of links) stays as written.
    """
    s = spec.strip()
    if ":" in s:
        left, _, cls = s.rpartition(":")
        if left.endswith(".py") or "/" in left or "\\" in left:
            p = Path(left)
            if not p.is_absolute() and base is not None:
                p = base / p
            try:
                return f"{p.resolve()}:{cls.strip()}"
            except (OSError, ValueError, RuntimeError):
                return f"{p}:{cls.strip()}"
        return f"{left.strip()}:{cls.strip()}"
    from tt3000.runner.config.registry import entry_point_target

    return entry_point_target(s) or s


def same_controller(a: str, b: str, base_a: Path | None = None) -> bool:
    """Whether two specs name the same controller, judged on the normalised strings alone."""
    if a.strip() == b.strip():
        return True
    candidates = {normalise_spec(a)}
    if base_a is not None:
        candidates.add(normalise_spec(a, base_a))
    return normalise_spec(b) in candidates


def is_registered_name(spec: str) -> bool:
    """Whether spec is a controller name of the entry-point group (read from metadata; nothing imported)."""
    from tt3000.runner.config.registry import names

    return ":" not in spec and spec.strip() in names()


def check_param_value(where: str, v: Any) -> None:
    """A controller parameter's value is a TOML scalar or a list of them (never a table, a date or
    a nested list); FileFormatError starting with ``where`` (which names the key) otherwise."""
    texts = [x for x in (v if isinstance(v, list) else [v]) if isinstance(x, str)]
    bad = next((c for t in texts for c in t if not c.isprintable()), None)
    if bad is not None:  # values land in entry names, tables and CSV cells
        raise FileFormatError(f"{where} holds the control character {bad!r}; a text value is printable text")
    if isinstance(v, (bool, int, float, str)):
        return
    if isinstance(v, list) and all(isinstance(x, (bool, int, float, str)) for x in v):
        return
    what = "a table" if isinstance(v, dict) else ("a nested list" if isinstance(v, list) else type(v).__name__)
    raise FileFormatError(f"{where} is {what}; a parameter value is a number, true/false, a string or a list of "
                          "numbers (e.g. kp = [500.0, 300.0])")


def read_params_file(path: str | Path) -> tuple[str | None, dict[str, Any]]:
    """(the controller the file names, or None; its ``[params]`` table); FileFormatError naming the key.

    Every key is type-checked: ``controller`` a non-empty string, ``[params]`` a table of parameter
    names (identifiers) to TOML scalars or lists, ``[tune]`` (provenance, not read) a table.
    """
    p = Path(path)
    raw = read_toml_table(p, "params file", FILE_KEYS,
                          "expected 'controller' (optional), a [params] table and (ignored) [tune]")
    params = raw.get("params")
    if not isinstance(params, dict):
        raise FileFormatError(f"params file {str(p)!r}: no [params] table (e.g. [params] kp = 500.0)")
    for key, v in params.items():
        if not key.isidentifier():
            raise FileFormatError(f"params file {str(p)!r}: params key {key[:60]!r} is not a parameter name (letters, "
                                  "digits and '_', e.g. kp); tt3000 list and the controller's docs name its parameters")
        check_param_value(f"params file {str(p)!r}: params.{key}", v)
    if "tune" in raw and not isinstance(raw["tune"], dict):
        raise FileFormatError(f"params file {str(p)!r}: 'tune' must be a table [tune] (provenance), got "
                              f"{type(raw['tune']).__name__}")
    ctrl = raw.get("controller")
    if ctrl is not None:
        if not isinstance(ctrl, str) or not ctrl.strip():
            raise FileFormatError(f"params file {str(p)!r}: 'controller' must be a non-empty string, e.g. "
                                  f"controller = \"pd\"; got {str(ctrl)[:60]!r}")
        if len(ctrl) > MAX_SPEC or any(not c.isprintable() for c in ctrl):
            raise FileFormatError(f"params file {str(p)!r}: 'controller' must be a controller NAME, module:Class or "
                                  f"path/file.py:Class of at most {MAX_SPEC} printable characters; got {ctrl[:60]!r}")
    return ctrl, dict(params)


def load_params_file(path: str | Path | None, controller: str | None = None) -> dict[str, Any]:
    """The ``[params]`` of a tuned-gains file ({} for None).

    With ``controller`` given, a file that names another controller is an error (FileFormatError,
    exit 2).  ``pd`` and ``tt3000.controllers.pd:PD`` are the same controller, and so are a relative
    and an absolute path to one file; the comparison imports nothing.
    """
    if path is None:
        return {}
    ctrl, params = read_params_file(path)
    if controller is not None and ctrl is not None and not same_controller(ctrl, controller, Path(path).parent):
        raise FileFormatError(f"params file {str(path)!r} is for controller '{ctrl}', not '{controller}'; "
                              f"give --controller {ctrl} or another params file")
    return params


def toml_value(v: Any) -> str:
    """A Python value as TOML text (numbers, booleans, strings, lists of them)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return repr(f) if math.isfinite(f) else ("nan" if math.isnan(f) else ("inf" if f > 0 else "-inf"))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} to TOML")


def write_params_file(path: Path, controller: str, params: dict[str, Any], meta: dict[str, Any]) -> None:
    """A tuned-gains file: ``controller``, ``[params]`` (what runs read) and ``[tune]`` (provenance)."""
    lines = ["# Tuned gains, written by tt3000 tune.",
             f"# Use: tt3000 sweep --controller {controller} --params-file {path.name} ...",
             f"controller = {toml_value(controller)}", "", "[params]"]
    lines += [f"{k} = {toml_value(v)}" for k, v in sorted(params.items())]
    lines += ["", "[tune]"]
    lines += [f"{k} = {toml_value(v)}" for k, v in meta.items()]
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, "\n".join(lines) + "\n")
