"""One task run end to end in whatever process executes it, and the interface every executor has.

A :class:`Task` names its run and carries everything a worker needs to build it.  Every study and
command builds its runs as Tasks; workers receive them pickled (a local worker's pipe, Dask).
"""

from __future__ import annotations

import os
import shutil
import tempfile
import threading
import traceback
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tt3000.runner.config.errors import InputError, safe_str
from tt3000.runner.config.files import jsonable, write_json

RUN_SPEC = "run.json"

_RUN_LOCK = threading.Lock()


@dataclass(frozen=True)
class Task:
    """One run to execute.

    run_id: the run's name, also its directory name (no path separator).  controller: a registered name or
    spec (``pd``, ``module:Class``, ``path/file.py:Class``); params: its parameters.  scenario: the
    resolved scenario data (``Scenario.data``), scenario_source and scenario_name: where it came from.
    identity: a study's run only: what identifies it (written to run.json; a rerun starts clean).
    record: write recording.rrd.  csv: the time series as CSV instead of Parquet.  keep_result: return
    the SimResult too.  check_only: construct and configure the controller, write
    nothing (the check ``tt3000 run`` makes before it touches --out).  study: the study's own labels of the run (a sweep's entry, case, group, ...), not
    read by the executor.  Checked when built: a field of the wrong type or an unusable run_id raises
    ValueError naming the field.
    """

    run_id: str
    controller: str
    params: dict[str, Any]
    scenario: dict[str, Any]
    scenario_source: str
    scenario_name: str
    identity: dict[str, Any] | None = None
    record: bool = False
    csv: bool = False
    keep_result: bool = False
    check_only: bool = False
    study: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        rid = self.run_id
        if not isinstance(rid, str) or not rid or rid in (".", "..") or any(c in rid for c in "/\\\0"):
            raise ValueError(f"Task.run_id: expected a non-empty directory name, got {rid!r}")
        for name in ("controller", "scenario_source", "scenario_name"):
            if not isinstance(getattr(self, name), str):
                raise ValueError(f"Task.{name}: expected a string, got {type(getattr(self, name)).__name__}")
        if not self.controller:
            raise ValueError("Task.controller: expected a controller name or spec, got ''")
        for name in ("params", "scenario", "study"):
            if not isinstance(getattr(self, name), dict):
                raise ValueError(f"Task.{name}: expected a dict, got {type(getattr(self, name)).__name__}")
        if self.identity is not None and not isinstance(self.identity, dict):
            raise ValueError(f"Task.identity: expected a dict or None, got {type(self.identity).__name__}")
        for name in ("record", "csv", "keep_result", "check_only"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"Task.{name}: expected true or false, got {getattr(self, name)!r}")

    @classmethod
    def of(cls, run_id: str, controller: str, params: dict[str, Any], scenario: Any, **options: Any) -> Task:
        """The task of a run of this controller on a :class:`~tt3000.runner.config.scenario.Scenario`
        (its data, source and name); ``options`` are the other fields."""
        return cls(run_id, controller, params, scenario.data, scenario.source, scenario.name, **options)


def failed_metrics(task: Task, message: str, ended_by: str = "controller") -> dict[str, Any]:
    """metrics.json of a run that could not run to a result; ``ended_by`` as in compute_metrics."""
    return {
        "status": "failed", "message": message, "ended_by": ended_by, "t_end": 0.0, "diverged_at": None, "rows": 0,
        "controller": task.controller, "scenario": task.scenario_name,
        "suite_version": task.scenario.get("suite_version"), "timing": {},
    }


def write_run_spec(out_dir: Path, task: Task) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json(out_dir / RUN_SPEC, jsonable({"run_id": task.run_id, "identity": task.identity}))


def execute_task(task: Task, out_root: str | None, return_files: bool = False,
                 log_dir: str | None = None) -> dict[str, Any]:
    """Run one task; never raises for a failing run (KeyboardInterrupt excepted).

    Writes ``out_root/<run_id>/`` (run.json first, metrics.json last).  With ``return_files`` the
    run is written to a temporary folder and its files are returned as bytes (for remote workers).
    The result: run_id, status, message, metrics, files, and the SimResult as ``result`` if the task
    asks for it (``keep_result``).
    """
    from tt3000.runner.config.scenario import from_dict
    from tt3000.runner.execute.experiment import execute, prepare
    from tt3000.runner.sim.limits import ENDED_BY_LIMIT, Stopped, bounded

    with _RUN_LOCK:  # MuJoCo callbacks are process-global: one run at a time per process
        tmp = tempfile.mkdtemp(prefix="tt3000-run-") if return_files else None
        try:
            root = tmp if return_files else out_root
            out_dir = Path(root) / task.run_id if root else None
            if out_dir is not None and task.identity is not None:  # a run of a study: a rerun starts clean
                try:
                    if out_dir.exists():
                        shutil.rmtree(out_dir)
                    write_run_spec(out_dir, task)
                except OSError as exc:  # a full disk: the run cannot even start (it stays unfinished)
                    message = f"its files cannot be written: {exc.strerror or exc}"
                    return {"run_id": task.run_id, "status": "failed", "message": message,
                            "metrics": failed_metrics(task, message, "runner"), "files": None, "result": None}
            metrics: dict[str, Any]
            result = None
            try:
                scenario = from_dict(task.scenario, task.scenario_source)
                # The plug-in's import, constructor and configure, under the load allowance (docs/limits.md).
                prep = bounded(f"controller '{task.controller}': its import, constructor and configure", prepare,
                               task.controller, task.params, scenario)
            except Stopped as exc:
                metrics = failed_metrics(task, exc.message, ENDED_BY_LIMIT)
            except InputError as exc:
                if task.check_only:
                    return {"run_id": task.run_id, "status": "bad_input", "message": safe_str(exc),
                            "error": type(exc).__name__, "metrics": None, "files": None, "result": None}
                metrics = failed_metrics(task, f"bad input: {safe_str(exc)}", "input")
            except Exception as exc:  # noqa: BLE001 - a broken plug-in fails its run only
                metrics = failed_metrics(task, f"preparing the run raised {type(exc).__name__}: {safe_str(exc)}")
            else:
                if task.check_only:
                    # a configure that raised is the run's own failure: the run records it (config.json too)
                    return {"run_id": task.run_id, "status": "ok", "message": prep.fault or "", "metrics": None,
                            "files": None, "result": None}
                try:
                    result, metrics = execute(prep, out_dir, record=task.record,
                                              log_dir=Path(log_dir) if log_dir else None, csv=task.csv)
                except KeyboardInterrupt:
                    raise
                except Exception as exc:  # noqa: BLE001
                    tb = traceback.format_exception_only(type(exc), exc)[-1].strip()
                    metrics = failed_metrics(task, f"the run raised {tb}", "runner")
            files = None
            try:
                if out_dir is not None and not (out_dir / "metrics.json").exists():
                    write_json(out_dir / "metrics.json", metrics)
                if return_files and out_dir is not None:
                    files = {p.name: p.read_bytes() for p in sorted(out_dir.iterdir()) if p.is_file()}
            except OSError as exc:  # a full disk, a file-size limit, a directory in a file's place
                metrics = {**metrics, "status": "failed", "ended_by": metrics.get("ended_by") or "runner",
                           "message": f"its files cannot be written: {exc.strerror or exc}"
                                      + (f" ({exc.filename})" if exc.filename else "")}
                files = None
            return {"run_id": task.run_id, "status": metrics["status"], "message": metrics.get("message", ""),
                    "metrics": metrics, "files": files, "result": result if task.keep_result else None}
        finally:
            if tmp is not None:
                shutil.rmtree(tmp, ignore_errors=True)


def write_files(out_root: Path, run_id: str, files: dict[str, bytes]) -> None:
    """A remote worker's run files into ``out_root/<run_id>/`` (metrics.json last)."""
    _write_files(out_root, run_id, files)


def _write_files(out_root: Path, run_id: str, files: dict[str, bytes]) -> None:
    d = out_root / run_id
    if d.exists():
        shutil.rmtree(d)
    d.mkdir(parents=True)
    order = sorted(files, key=lambda n: (n == "metrics.json", n))  # metrics.json last
    for name in order:
        tmp = d / f".{name}.tmp"
        tmp.write_bytes(files[name])
        os.replace(tmp, d / name)


class Backend:
    """Runs tasks: ``results`` yields one result per task in completion order (it may be called
    several times); ``close`` releases the workers; ``abort`` stops at once, abandoning runs in flight.

    A result is ``execute_task``'s dict: run_id, status, message, metrics (and files for remote
    workers), or ``crashed = True`` when the run could not be executed at all.
    """

    def results(self, tasks: list[Task], out_root: str | None) -> Iterator[dict[str, Any]]:
        raise NotImplementedError

    def close(self) -> None:
        pass

    def abort(self) -> None:
        self.close()
