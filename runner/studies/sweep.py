"""``tt3000 sweep``: controllers x scenarios x seeds x parameter grids, in parallel, resumable.

Builds a sweep from a TOML file and/or flags (:func:`build_spec`), expands it into run tasks
(tt3000.runner.execute.task.Task, the study's labels in ``study``) with derived seeds (:func:`plan`), runs them through the one executor and writes the index
(:func:`run_sweep`).  The file format, how flags combine with it, the seed rule, resume and the
index columns are documented in docs/sweep.md.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tt3000.runner.config.assign import parse_assignments, parse_overrides, parse_params
from tt3000.runner.config.errors import InputError, OutputError, RegistryError, signal_of
from tt3000.runner.config.files import (
    canonical,
    jsonable,
    prepare_out_dir,
    read_toml_table,
    release_out_dir,
    write_json,
)
from tt3000.runner.config.params import (
    check_param_value,
    file_of_spec,
    is_registered_name,
    load_params_file,
    normalise_spec,
    read_params_file,
    same_controller,
)
from tt3000.runner.config.registry import instantiate
from tt3000.runner.config.scenario import SUITE_VERSION, load_scenario
from tt3000.runner.config.suggest import close_matches, hint
from tt3000.runner.config.suite import expand, group_of
from tt3000.runner.execute.executor import BACKENDS, Backend, check_executor, make_executor, run_tasks
from tt3000.runner.execute.progress import Progress
from tt3000.runner.execute.task import Task
from tt3000.runner.sim.limits import Stopped, bounded
from tt3000.runner.studies.index import compact, done_metrics, index_rows, write_index

SEED_RULES = ("derived", "literal")
MANIFEST = "sweep.json"

_TOP_KEYS = ("name", "description", "controllers", "scenarios", "seeds", "master_seed", "seed_rule", "set",
             "set_grid", "record", "csv", "workers", "backend", "address")
_CONTROLLER_KEYS = ("spec", "label", "params", "params_file", "param_grid")
#: Most replicates of one sweep, values in one grid, and runs in all (a sweep is planned in memory).
MAX_REPLICATES = 10_000
MAX_GRID = 10_000
MAX_RUNS = 200_000
#: Most parallel workers one sweep asks for.
MAX_WORKERS = 4096
#: Longest name, description, label and controller spec.
MAX_NAME, MAX_DESCRIPTION, MAX_LABEL, MAX_SPEC = 100, 4000, 100, 1000
#: Largest master seed and replicate label (a scenario seed is at most this).
MAX_SEED = 2**63 - 1


def derive_seed(master_seed: int, scenario_data: dict[str, Any], replicate: int) -> int:
    """The run's scenario seed: SHA-256 of the master seed, the scenario (without its seed) and the replicate."""
    data = {k: v for k, v in scenario_data.items() if k != "seed"}
    text = f"tt3000-seed|{int(master_seed)}|{canonical({'scenario': data, 'replicate': int(replicate)})}"
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:4], "big") & 0x7FFFFFFF


def slug(text: str, width: int = 40) -> str:
    """A file-name-safe version of ``text`` (letters, digits, ``_.-``), at most ``width`` characters."""
    s = re.sub(r"[^A-Za-z0-9_.-]+", "-", text).strip("-.") or "x"
    return s[:width]


# ---------------------------------------------------------------------------------------------
# Sweep specification


@dataclass
class SweepFlags:
    """What the command line adds to (or replaces in) a sweep file; None / empty: not given."""

    controller: list[str] | None = None
    param: list[str] | None = None
    param_grid: list[str] | None = None
    params_file: list[str] | None = None
    scenario: list[str] | None = None
    set: list[str] | None = None
    set_grid: list[str] | None = None
    seeds: str | None = None
    master_seed: int | None = None
    seed_rule: str | None = None
    record: bool = False
    csv: bool = False
    workers: int | None = None
    backend: str | None = None
    address: str | None = None


@dataclass
class SweepEntry:
    """One controller of a sweep: spec, label, fixed parameters and a parameter grid."""

    spec: str
    label: str
    params: dict[str, Any] = field(default_factory=dict)
    param_grid: dict[str, list[Any]] = field(default_factory=dict)
    params_file: str | None = None


@dataclass
class SweepSpec:
    """A resolved sweep (before expansion into runs).

    workers, backend, address: how to run it (checked here, not part of sweep.json: results do
    not depend on them); workers None means the number of cores.
    """

    controllers: list[SweepEntry]
    scenarios: list[str]
    seeds: list[int]
    master_seed: int = 0
    seed_rule: str = "derived"
    set: dict[str, Any] = field(default_factory=dict)
    set_grid: dict[str, list[Any]] = field(default_factory=dict)
    record: bool = False
    name: str = "sweep"
    description: str = ""
    workers: int | None = None
    backend: str = "local"
    address: str | None = None
    csv: bool = False

    def as_dict(self) -> dict[str, Any]:
        return jsonable({
            "name": self.name, "description": self.description,
            "controllers": [vars(c) for c in self.controllers], "scenarios": self.scenarios, "seeds": self.seeds,
            "master_seed": self.master_seed, "seed_rule": self.seed_rule, "set": self.set,
            "set_grid": self.set_grid, "record": self.record, "csv": self.csv,
        })

    def n_runs(self) -> int:
        """The number of runs the sweep plans (before duplicates are dropped), without planning them."""
        per_scenario = len(self.seeds) * math.prod(len(v) for v in self.set_grid.values())
        return sum(math.prod(len(v) for v in e.param_grid.values()) for e in self.controllers) * len(self.scenarios) \
            * per_scenario


def _grid_points(grid: dict[str, list[Any]]) -> list[dict[str, Any]]:
    keys = list(grid)
    return [dict(zip(keys, combo)) for combo in itertools.product(*(grid[k] for k in keys))] if keys else [{}]


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def parse_seeds(value: Any, where: str) -> list[int]:
    """Replicates: a count (3 -> 0, 1, 2) or distinct labels >= 0 (a list, or text "0,5,9"); InputError naming where."""
    expected = (f"expected a count from 1 to {MAX_REPLICATES:,} (e.g. 3) or a list of distinct integers in "
                f"[0, {MAX_SEED}] (e.g. [0, 5, 9])")
    if isinstance(value, str):
        text = value.strip()
        try:
            value = int(text) if text.isdigit() else [int(p) for p in text.split(",") if p.strip()]
        except ValueError:
            raise InputError(f"{where}: {text[:60]!r}; {expected}, or comma-separated (0,5,9)") from None
    if _is_int(value):
        if not 1 <= value <= MAX_REPLICATES:
            raise InputError(f"{where}: {_short(value)} replicates; {expected}")
        return list(range(value))
    if (not isinstance(value, list) or not 0 < len(value) <= MAX_REPLICATES
            or not all(_is_int(v) and 0 <= v <= MAX_SEED for v in value)):
        raise InputError(f"{where}: got {_short(value)}; {expected}")
    if len(set(value)) != len(value):
        raise InputError(f"{where}: replicate labels repeat: {_short(value)}; give each replicate once")
    return list(value)


def _short(v: Any) -> str:
    try:
        text = repr(v)
    except (ValueError, RecursionError):
        return f"a {type(v).__name__} too large to print"
    return text if len(text) <= 60 else text[:57] + "..."


def _text(v: Any, where: str, key: str, longest: int, *, empty: bool = False, lines: bool = False) -> str:
    """A string key: printable (line breaks and tabs where ``lines``), at most ``longest`` characters."""
    if not isinstance(v, str):
        raise InputError(f"{where}: '{key}' must be a string, got {_short(v)}")
    if not empty and not v.strip():
        raise InputError(f"{where}: '{key}' must not be empty")
    if len(v) > longest:
        raise InputError(f"{where}: '{key}' has {len(v):,} characters; at most {longest:,} are allowed")
    bad = next((c for c in v if not (c.isprintable() or (lines and c in "\n\t"))), None)
    if bad is not None:
        raise InputError(f"{where}: '{key}' holds the control character {bad!r}; use printable text")
    return v


def _parse_grid_items(items: list[str] | None, flag: str) -> dict[str, list[Any]]:
    raw = parse_assignments(items, flag, "kp=[500, 1500]")
    return {key: _grid_values(values, f"{flag} {key}") for key, values in raw.items()}


def _grid_values(values: Any, where: str) -> list[Any]:
    if not isinstance(values, list) or not values:
        raise InputError(f"{where}: expected a non-empty list of values, e.g. [500, 1500], got {_short(values)}")
    if len(values) > MAX_GRID:
        raise InputError(f"{where}: {len(values):,} values; a grid holds at most {MAX_GRID:,}")
    return values


def _table(raw: dict[str, Any], key: str, where: str) -> dict[str, Any]:
    v = raw.get(key, {})
    if not isinstance(v, dict):
        raise InputError(f"{where}: '{key}' must be a table, got {_short(v)}")
    return dict(v)


def _params_table(raw: dict[str, Any], key: str, where: str, grid: bool = False) -> dict[str, Any]:
    """'params' or 'param_grid' of a controller entry: parameter names to values (lists of them for a grid)."""
    table = _table(raw, key, where)
    for k, v in table.items():
        if not k.isidentifier():
            raise InputError(f"{where}: {key} key {k[:60]!r} is not a parameter name (letters, digits and '_', "
                             "e.g. kp)")
        for x in (_grid_values(v, f"{where}.{key}.{k}") if grid else [v]):
            check_param_value(f"{where}: {key}.{k}", x)
    return table


def _resolve_path(p: str, base: Path | None) -> str:
    path = Path(p)
    if base is not None and not path.is_absolute():
        return str(base / path)
    return str(path)


def _looks_like_path(s: str) -> bool:
    return s.endswith(".toml") or "/" in s or "\\" in s


class SweepTable(dict):
    """A sweep file's top-level table; ``source`` is the file's path (for messages)."""

    source: str = ""


def spec_from_file(path: str | Path) -> tuple[dict[str, Any], Path]:
    """The raw table of a sweep file and its folder (relative paths in it are relative to it)."""
    p = Path(path)
    table = SweepTable(read_toml_table(p, "sweep file", _TOP_KEYS))
    table.source = str(p)
    return table, p.parent


def _controller_entries(raw: Any, base: Path | None, where: str) -> list[SweepEntry]:
    if not isinstance(raw, list) or not raw:
        raise InputError(f"{where}: 'controllers' must be a non-empty list of specs or tables")
    out = []
    for i, item in enumerate(raw):
        w = f"{where}: controllers[{i}]"
        if isinstance(item, str):
            item = {"spec": item}
        if not isinstance(item, dict):
            raise InputError(f"{w}: expected a spec string or a table with 'spec', got {_short(item)}")
        unknown = sorted(set(item) - set(_CONTROLLER_KEYS))
        if unknown:
            raise InputError(f"{w}: unknown key {', '.join(map(repr, unknown))}"
                             f"{hint(close_matches(unknown[0], _CONTROLLER_KEYS))}; allowed: {', '.join(_CONTROLLER_KEYS)}")
        if "spec" not in item:
            raise InputError(f"{w}: no 'spec'; give the controller NAME, module:Class or path/file.py:Class")
        spec = _text(item["spec"], w, "spec", MAX_SPEC).strip()
        if ".py:" in spec and base is not None and not Path(spec.rpartition(":")[0]).is_absolute():
            spec = f"{_resolve_path(spec.rpartition(':')[0], base)}:{spec.rpartition(':')[2]}"
        label = _text(item["label"], w, "label", MAX_LABEL) if "label" in item else _label_of(item["spec"])
        spec = _spec_of(spec)
        params = _params_table(item, "params", w)
        grid = _params_table(item, "param_grid", w, grid=True)
        pf = item.get("params_file")
        if pf is not None:
            pf = _resolve_path(_text(pf, w, "params_file", 4096), base)
        out.append(SweepEntry(spec, label, params, grid, pf))
    return out


def _spec_of(spec: str) -> str:
    """A controller spec as the sweep runs it: a file-based one with its file's absolute path, so that
    how the path was spelled changes neither the run ids nor where a worker finds it."""
    return normalise_spec(spec) if file_of_spec(spec) is not None else spec.strip()


def _label_of(spec: str) -> str:
    """The default label of a controller entry: the spec, or for a file-based one ``file.py:Class``
    (the same for every spelling of the path)."""
    f = file_of_spec(spec)
    if f is None:
        return spec
    return f"{Path(f).name}:{spec.strip().rpartition(':')[2].strip()}"


def _run_settings(raw: dict[str, Any], a: SweepFlags | None, where: str) -> tuple[int | None, str, str | None]:
    """workers, backend and address from the flags or the file, checked (the flags win)."""
    def pick(key: str) -> tuple[Any, str]:
        flag = getattr(a, key, None) if a is not None else None
        if flag is not None:
            return flag, f"--{key}"
        return raw.get(key), f"{where}: '{key}'"

    workers, w_where = pick("workers")
    if workers is not None and (not _is_int(workers) or not 1 <= workers <= MAX_WORKERS):
        raise InputError(f"{w_where}: {_short(workers)}; expected an integer from 1 to {MAX_WORKERS}")
    backend, b_where = pick("backend")
    backend = "local" if backend is None else backend
    if not isinstance(backend, str) or backend not in BACKENDS:
        raise InputError(f"{b_where}: {_short(backend)}{hint(close_matches(str(backend), BACKENDS))}; expected one of "
                         f"{', '.join(BACKENDS)}")
    address, a_where = pick("address")
    if address is not None:
        address = _text(address, a_where.split(": ")[0] if ": " in a_where else "sweep", "address", 1000)
        if backend != "dask":
            raise InputError(f"{a_where} is for the dask backend only (backend = {backend!r}); drop it, or use "
                             "--backend dask")
    try:
        check_executor(backend, address)  # e.g. dask not installed: bad input, before anything is written
    except InputError as exc:
        raise InputError(str(exc) if b_where.startswith("--") else f"{b_where} = {backend!r}: {exc}") from None
    return workers, backend, address


def build_spec(raw: dict[str, Any] | None = None, base: Path | None = None, flags: SweepFlags | None = None) -> SweepSpec:
    """A SweepSpec from a sweep file's table and/or command-line flags; InputError on bad input.

    Every key of the file is type-checked, and the message names it (and the file).
    """
    source = getattr(raw, "source", "")
    raw = dict(raw or {})
    where = (f"sweep file {source!r}" if source else "sweep file") if raw else "sweep"
    unknown = sorted(set(raw) - set(_TOP_KEYS))
    if unknown:
        raise InputError(f"{where}: unknown key {', '.join(map(repr, unknown))}"
                         f"{hint(close_matches(unknown[0], _TOP_KEYS))}; allowed: {', '.join(_TOP_KEYS)}")
    a = flags
    name = _text(raw.get("name", "sweep"), where, "name", MAX_NAME)
    desc = _text(raw.get("description", ""), where, "description", MAX_DESCRIPTION, empty=True, lines=True)
    # controllers
    if a is not None and a.controller:
        for s in a.controller:
            _text(s, "--controller", "spec", MAX_SPEC)
        entries = [SweepEntry(_spec_of(s), _label_of(s)) for s in a.controller]
    elif "controllers" in raw:
        entries = _controller_entries(raw["controllers"], base, where)
    else:
        entries = []
    if a is not None and (a.param or a.param_grid):
        flag_params = parse_params(a.param)
        flag_grid = _parse_grid_items(a.param_grid, "--param-grid")
        for k, v in flag_params.items():
            check_param_value(f"--param {k}", v)
        for k, vs in flag_grid.items():
            for v in vs:
                check_param_value(f"--param-grid {k}", v)
        for e in entries:
            e.params.update(flag_params)
            e.param_grid.update(flag_grid)
    if a is not None and a.params_file:
        for pf in a.params_file:
            ctrl, _params = read_params_file(pf)
            targets = [e for e in entries if ctrl is None or same_controller(ctrl, e.spec, Path(pf).parent)]
            if not targets and ctrl is not None and not entries:
                if not is_registered_name(ctrl):
                    # A params file is data: it never chooses code to import (a path or module:Class).
                    raise InputError(
                        f"--params-file {pf!r} names controller {ctrl!r}, which is not a registered controller name; "
                        f"a params file never chooses code to run: give --controller {ctrl} yourself to run it, "
                        "or a registered name (tt3000 list)")
                entries.append(SweepEntry(ctrl, ctrl))  # the file names the sweep's only controller
                targets = entries[-1:]
            if not targets:
                what = f"no controller '{ctrl}'; add --controller {ctrl}" if ctrl else "no controllers; add --controller NAME"
                raise InputError(f"--params-file {pf!r}: the sweep has {what}")
            for e in targets:
                e.params_file = pf
    if not entries:
        raise InputError("no controllers: give --controller NAME (repeatable) or 'controllers' in the sweep file")
    labels = [e.label for e in entries]
    dup = sorted({lab for lab in labels if labels.count(lab) > 1})
    if dup:
        raise InputError(f"controller label {', '.join(map(repr, dup))} is used twice; give each entry a distinct 'label'")
    # scenarios
    if a is not None and a.scenario:
        selectors = [_text(s, "--scenario", "scenario", 4096) for s in a.scenario]
    else:
        selectors = raw.get("scenarios", [])
        if not isinstance(selectors, list) or not all(isinstance(s, str) for s in selectors):
            raise InputError(f"{where}: 'scenarios' must be a list of names, paths, 'suite' or 'suite:GROUP', got "
                             f"{_short(selectors)}")
        selectors = [_resolve_path(s, base) if _looks_like_path(s) else s
                     for s in (_text(s, where, "scenarios", 4096) for s in selectors)]
    if not selectors:
        raise InputError("no scenarios: give --scenario NAME|path.toml|suite|suite:GROUP or 'scenarios' in the sweep file")
    scenarios = expand(selectors)
    # seeds and the rest
    if a is not None and a.seeds is not None:
        seeds = parse_seeds(a.seeds, "--seeds")
    else:
        value = raw.get("seeds", 1)
        if isinstance(value, str):  # text is for the command line; a file gives the TOML value itself
            raise InputError(f"{where}: 'seeds' = {_short(value)} is a string; give a count (seeds = 3) or a list of "
                             "labels (seeds = [0, 5, 9])")
        seeds = parse_seeds(value, f"{where}: 'seeds'")
    if a is not None and a.master_seed is not None:
        master, m_where = a.master_seed, "--master-seed"
    else:
        master, m_where = raw.get("master_seed", 0), f"{where}: 'master_seed'"
    if not _is_int(master) or not 0 <= master <= MAX_SEED:
        raise InputError(f"{m_where}: {_short(master)}; expected an integer in [0, {MAX_SEED}]")
    if a is not None and a.seed_rule is not None:
        rule, r_where = a.seed_rule, "--seed-rule"
    else:
        rule, r_where = raw.get("seed_rule", "derived"), f"{where}: 'seed_rule'"
    if not isinstance(rule, str) or rule not in SEED_RULES:
        raise InputError(f"{r_where}: {_short(rule)}; expected one of {', '.join(SEED_RULES)}")
    sets = _table(raw, "set", where)
    set_grid = {k: _grid_values(v, f"{where}: set_grid.{k}") for k, v in _table(raw, "set_grid", where).items()}
    if a is not None:
        sets.update(parse_overrides(a.set))
        set_grid.update(_parse_grid_items(a.set_grid, "--set-grid"))
    record = raw.get("record", False)
    if not isinstance(record, bool):
        raise InputError(f"{where}: 'record' must be true or false, got {_short(record)}")
    if a is not None and a.record:
        record = True
    csv = raw.get("csv", False)
    if not isinstance(csv, bool):
        raise InputError(f"{where}: 'csv' must be true or false, got {_short(csv)}")
    if a is not None and a.csv:
        csv = True
    workers, backend, address = _run_settings(raw, a, where)
    spec = SweepSpec(entries, scenarios, seeds, master, rule, sets, set_grid, record, name, desc,
                     workers, backend, address, csv)
    n = spec.n_runs()
    if n > MAX_RUNS:
        raise InputError(f"the sweep would plan {n:,} runs; at most {MAX_RUNS:,} fit one sweep: split it (fewer "
                         "scenarios, replicates or grid values)")
    return spec


# ---------------------------------------------------------------------------------------------
# Expansion into runs


def plan(spec: SweepSpec) -> list[Task]:
    """Every run of the sweep as a Task, in a fixed order; validates all input first.

    A task's ``study`` holds the sweep's labels of the run: entry, case, label, param_point, set_point,
    overrides, group, replicate, seed (the index's columns).

    Order: controller entries, their parameter grid, scenarios, the scenario grid, replicates.
    """
    return list(iter_plan(spec))


def _dumps(x: Any) -> str:
    """:func:`canonical` of a value that is already plain JSON (no numpy, no non-finite floats)."""
    return json.dumps(x, sort_keys=True, separators=(",", ":"), allow_nan=False)


def _entry_points(spec: SweepSpec) -> Iterator[tuple[SweepEntry, dict[str, Any], dict[str, Any], str]]:
    """(entry, params, grid point, entry name) of every controller point, each constructed once (bad input raises)."""
    for entry in spec.controllers:
        base_params = {**(load_params_file(entry.params_file, entry.spec) if entry.params_file else {}), **entry.params}
        for ppoint in _grid_points(entry.param_grid):
            params = {**base_params, **ppoint}
            try:
                # in this process, before any worker exists: under the load allowance (docs/limits.md)
                bounded(f"controller {entry.spec!r}: its import and constructor", instantiate, entry.spec, params)
            except RegistryError as exc:
                raise InputError(str(exc) if entry.label == entry.spec else f"controller entry {entry.label!r}: {exc}") from None
            except Stopped as exc:
                raise InputError(f"{exc.message}; the sweep did not start") from None
            entry_name = entry.label + (f"[{','.join(f'{k}={compact(v)}' for k, v in ppoint.items())}]" if ppoint else "")
            yield entry, params, ppoint, entry_name


def _case_points(spec: SweepSpec, cache: dict[tuple[str, str], Any]) -> Iterator[tuple[str, dict[str, Any], Any]]:
    """(selector, scenario grid point, (scenario, its data, canonical data without the seed, plain JSON data))
    of every case."""
    for sel in spec.scenarios:
        for spoint in _grid_points(spec.set_grid):
            overrides = {**spec.set, **spoint}
            key = (sel, canonical(overrides))
            if key not in cache:
                scenario = load_scenario(sel, overrides)
                raw = scenario.data
                plain = jsonable(raw)
                cache[key] = (scenario, raw, _dumps({k: v for k, v in plain.items() if k != "seed"}), plain)
            yield sel, spoint, cache[key]


def deterministic_cases(spec: SweepSpec) -> list[str]:
    """The scenarios (with their grid point) of a sweep of more than one replicate whose replicates cannot
    differ: no sensor noise, the only randomness a scenario has (its seed feeds nothing else)."""
    if len(spec.seeds) < 2:
        return []
    out = []
    for _sel, spoint, (scenario, _raw, _canon, plain) in _case_points(spec, {}):
        noise = plain.get("noise", {})
        if not any(float(x) for key in ("q_std", "qd_std") for x in noise.get(key, [])):
            name = scenario.name + (f"[{','.join(f'{k}={compact(v)}' for k, v in spoint.items())}]" if spoint else "")
            out.append(name)
    return list(dict.fromkeys(out))


def count_runs(spec: SweepSpec) -> int:
    """The number of runs :func:`plan` returns (duplicates dropped), validating every controller point
    and scenario as it does, without planning the runs (a dry run of a large sweep)."""
    cache: dict[tuple[str, str], Any] = {}
    cases = {c[2][2] for c in _case_points(spec, cache)}
    points: dict[int, set[str]] = {}
    for entry, params, _point, _name in _entry_points(spec):
        points.setdefault(id(entry), set()).add(_dumps(jsonable(params)))
    return sum(len(v) for v in points.values()) * len(cases) * len(spec.seeds)


def iter_plan(spec: SweepSpec) -> Iterator[Task]:
    """The tasks of :func:`plan`, one at a time."""
    seen: set[str] = set()
    cache: dict[tuple[str, str], Any] = {}
    cases = None
    for entry, params, ppoint, entry_name in _entry_points(spec):
        plain_params = jsonable(params)
        if cases is None:
            cases = list(_case_points(spec, cache))
        for _sel, spoint, (scenario, base, canon_wo_seed, plain) in cases:
            overrides = {**spec.set, **spoint}
            name = scenario.name
            case = name + (f"[{','.join(f'{k}={compact(v)}' for k, v in spoint.items())}]" if spoint else "")
            for rep in spec.seeds:
                data = dict(base)  # shallow: the nested tables are shared and never changed
                if spec.seed_rule == "derived":
                    text = f'tt3000-seed|{int(spec.master_seed)}|{{"replicate":{int(rep)},"scenario":{canon_wo_seed}}}'
                    data["seed"] = int.from_bytes(hashlib.sha256(text.encode()).digest()[:4], "big") & 0x7FFFFFFF
                else:
                    data["seed"] = int(rep)
                identity = {
                    "label": entry.label, "controller": entry.spec, "params": params,
                    "scenario": data, "replicate": rep,
                }
                digest = hashlib.sha256(_dumps({**identity, "params": plain_params,
                                                "scenario": {**plain, "seed": data["seed"]}}).encode()).hexdigest()
                run_id = f"{slug(entry.label, 24)}--{slug(name, 40)}--r{rep}--{digest[:10]}"
                if run_id in seen:
                    continue  # the same run listed twice (e.g. a scenario named twice)
                seen.add(run_id)
                yield Task(
                    run_id, entry.spec, params, data, scenario.source, name, identity=identity,
                    record=spec.record, csv=spec.csv,
                    study={"entry": entry_name, "case": case, "label": entry.label, "param_point": ppoint,
                           "set_point": spoint, "overrides": overrides, "group": group_of(name) or "other",
                           "replicate": rep, "seed": data["seed"]},
                )


@dataclass
class SweepOutcome:
    tasks: list[Task]
    rows: list[dict[str, Any]]
    ran: int
    skipped: int
    interrupted: bool
    elapsed: float
    index: list[Path]
    #: The signal that interrupted the sweep (2 for Ctrl-C, 15 SIGTERM, 1 SIGHUP), 0 if none.
    signum: int = 0

    @property
    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for r in self.rows:
            out[r["status"]] = out.get(r["status"], 0) + 1
        return out


def run_sweep(
    spec: SweepSpec,
    out: str | Path,
    *,
    workers: int = 1,
    backend: str = "local",
    address: str | None = None,
    force: bool = False,
    retry_failed: bool = False,
    progress: bool = True,
    stream: Any = None,
    on_result: Callable[[dict[str, Any]], None] | None = None,
) -> SweepOutcome:
    """Run (or resume) a sweep into ``out``; write the manifest, the run directories and the index."""
    tasks = plan(spec)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise InputError(f"--workers {workers!r}: expected an integer >= 1")
    check_executor(backend, address)  # a bad backend is bad input: nothing written
    be: Backend | None = None
    if backend == "dask":  # a scheduler that cannot be reached, a controller file the workers lack: nothing written
        be = make_executor(backend, workers, address)
        try:
            be.check_files(tasks)  # type: ignore[attr-defined]
        except BaseException:
            be.close()
            raise
    # A new or empty directory, or this sweep's own (it resumes); anything else only with --force.
    # Locked while the sweep writes it; absolute, so that a plug-in changing the working directory
    # does not move it.
    try:
        out = prepare_out_dir(out, fresh=True, force=force,
                              what="files but no sweep.json (it is not a sweep's directory)",
                              reuse=lambda d: _same_sweep(d, tasks, spec)).absolute()
    except BaseException:
        if be is not None:
            be.close()
        raise
    try:
        return _run_locked(spec, tasks, out, workers, backend, address, force, retry_failed, progress, stream,
                           on_result, be)
    finally:
        release_out_dir(out)


def _same_sweep(d: Path, tasks: list[dict[str, Any]], spec: SweepSpec) -> bool:
    """Whether directory ``d`` is this sweep's own (a resume): its sweep.json plans the same runs.
    False when it holds no sweep.json; OutputError when it holds another sweep's."""
    path = d / MANIFEST
    if not path.is_file():
        return False
    try:
        stored = json.loads(path.read_text(encoding="utf-8"))
        runs = stored.get("runs") if isinstance(stored, dict) else None
    except (OSError, ValueError, RecursionError):
        runs = None
    if isinstance(runs, list) and sorted(map(str, runs)) == sorted(t.run_id for t in tasks):
        return True
    meta = stored.get("sweep") if isinstance(runs, list) else None
    other = meta.get("name", "?") if isinstance(meta, dict) else "?"
    raise OutputError(f"--out {str(d)!r} holds another sweep ({other!r}, {len(runs) if isinstance(runs, list) else '?'} "
                      f"runs; this one, {spec.name!r}, plans {len(tasks)} other or more runs); only the same sweep "
                      "resumes there: choose a new directory, or pass --force to replace its index and sweep.json")


def _run_locked(spec: SweepSpec, tasks: list[dict[str, Any]], out: Path, workers: int, backend: str,
                address: str | None, force: bool, retry_failed: bool, progress: bool, stream: Any,
                on_result: Callable[[dict[str, Any]], None] | None, be: Backend | None = None) -> SweepOutcome:
    runs_root = out / "runs"
    runs_root.mkdir(parents=True, exist_ok=True)
    write_json(out / MANIFEST, {"sweep": spec.as_dict(), "suite_version": SUITE_VERSION,
                                "runs": [t.run_id for t in tasks]})
    todo = []
    for t in tasks:
        m = None if force else done_metrics(runs_root, t)
        if m is None or (retry_failed and m.get("status") == "failed"):
            todo.append(t)
    skipped = len(tasks) - len(todo)
    bar = Progress(len(tasks), "sweep", skipped=skipped, stream=stream, enabled=progress)
    t0 = time.perf_counter()
    interrupted = False
    signum = 0
    ran = 0

    def done(res: dict[str, Any]) -> None:
        nonlocal ran
        ran += 1
        bar.update(res)
        if on_result is not None:
            on_result(res)

    try:
        if todo:
            if be is None:
                be = make_executor(backend, min(workers, len(todo)), address)
            run_tasks(todo, runs_root, be, done)
        if be is not None:
            be.close()
    except KeyboardInterrupt as exc:
        interrupted = True
        signum = signal_of(exc)
        if be is not None:
            be.abort()
    except BaseException:  # e.g. the disk is full: no worker outlives the command
        if be is not None:
            be.abort()
        bar.close()
        raise
    bar.close()
    rows = index_rows(tasks, runs_root)
    paths = write_index(rows, out)
    return SweepOutcome(tasks, rows, ran, skipped, interrupted, time.perf_counter() - t0, paths, signum)
