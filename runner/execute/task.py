"""One task run end to end in whatever process executes it, and the interface every executor has.

A task is a plain dict naming its run and carrying everything a worker needs to build it: ``run_id``
(also its directory name), ``controller``, ``params``, ``scenario`` (resolved data),
``scenario_source``, ``scenario_name``, and optionally ``identity`` (a study's run: written to
run.json, and a rerun starts clean), ``record`` (write recording.rrd), ``csv`` (the time series as
CSV instead of Parquet) and ``keep_result`` (return the SimResult too).
"""

from __future__ import annotations

import os
import shutil
import tempfile
import threading
import traceback
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from tt3000.runner.config.errors import InputError, safe_str
from tt3000.runner.config.files import jsonable, write_json

RUN_SPEC = "run.json"

_RUN_LOCK = threading.Lock()


def failed_metrics(task: dict[str, Any], message: str) -> dict[str, Any]:
    """metrics.json of a run that could not run to a result."""
    return {
        "status": "failed", "message": message, "t_end": 0.0, "diverged_at": None, "rows": 0,
        "controller": task["controller"], "scenario": task["scenario_name"],
        "suite_version": task["scenario"].get("suite_version"), "timing": {},
    }


def write_run_spec(out_dir: Path, task: dict[str, Any]) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json(out_dir / RUN_SPEC, jsonable({"run_id": task["run_id"], "identity": task["identity"]}))


def execute_task(task: dict[str, Any], out_root: str | None, return_files: bool = False,
                 log_dir: str | None = None) -> dict[str, Any]:
    """Run one task; never raises for a failing run (KeyboardInterrupt excepted).

    Writes ``out_root/<run_id>/`` (run.json first, metrics.json last).  With ``return_files`` the
    run is written to a temporary folder and its files are returned as bytes (for remote workers).
    The result: run_id, status, message, metrics, files, and the SimResult as ``result`` if the task
    asks for it (``keep_result``).
    """
    from tt3000.runner.config.scenario import from_dict
    from tt3000.runner.execute.experiment import execute, prepare

    with _RUN_LOCK:  # MuJoCo callbacks are process-global: one run at a time per process
        tmp = tempfile.mkdtemp(prefix="tt3000-run-") if return_files else None
        try:
            root = tmp if return_files else out_root
            out_dir = Path(root) / task["run_id"] if root else None
            if out_dir is not None and "identity" in task:  # a run of a study: a rerun starts clean
                try:
                    if out_dir.exists():
                        shutil.rmtree(out_dir)
                    write_run_spec(out_dir, task)
                except OSError as exc:  # a full disk: the run cannot even start (it stays unfinished)
                    message = f"its files cannot be written: {exc.strerror or exc}"
                    return {"run_id": task["run_id"], "status": "failed", "message": message,
                            "metrics": failed_metrics(task, message), "files": None, "result": None}
            metrics: dict[str, Any]
            result = None
            try:
                scenario = from_dict(task["scenario"], task["scenario_source"])
                prep = prepare(task["controller"], task["params"], scenario)
            except InputError as exc:
                metrics = failed_metrics(task, f"bad input: {safe_str(exc)}")
            except Exception as exc:  # noqa: BLE001 - a broken plug-in fails its run only
                metrics = failed_metrics(task, f"preparing the run raised {type(exc).__name__}: {safe_str(exc)}")
            else:
                try:
                    result, metrics = execute(prep, out_dir, record=bool(task.get("record")),
                                              log_dir=Path(log_dir) if log_dir else None, csv=bool(task.get("csv")))
                except KeyboardInterrupt:
                    raise
                except Exception as exc:  # noqa: BLE001
                    tb = traceback.format_exception_only(type(exc), exc)[-1].strip()
                    metrics = failed_metrics(task, f"the run raised {tb}")
            files = None
            try:
                if out_dir is not None and not (out_dir / "metrics.json").exists():
                    write_json(out_dir / "metrics.json", metrics)
                if return_files and out_dir is not None:
                    files = {p.name: p.read_bytes() for p in sorted(out_dir.iterdir()) if p.is_file()}
            except OSError as exc:  # a full disk, a file-size limit, a directory in a file's place
                metrics = {**metrics, "status": "failed",
                           "message": f"its files cannot be written: {exc.strerror or exc}"
                                      + (f" ({exc.filename})" if exc.filename else "")}
                files = None
            return {"run_id": task["run_id"], "status": metrics["status"], "message": metrics.get("message", ""),
                    "metrics": metrics, "files": files, "result": result if task.get("keep_result") else None}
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

    def results(self, tasks: list[dict[str, Any]], out_root: str | None) -> Iterator[dict[str, Any]]:
        raise NotImplementedError

    def close(self) -> None:
        pass

    def abort(self) -> None:
        self.close()
