"""One experiment end to end: resolve, validate, simulate, write the outputs of a run.

Everything that can be wrong with the input (scenario, controller name, parameters, the
controller's own configure) is checked before the output directory is touched, so bad input
leaves nothing written.  Every command and the Python API run experiments through here.
"""

from __future__ import annotations

import platform
import shutil
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

from tt3000.controllers.base import ConfigError
from tt3000.runner.config.errors import InputError, plugin_exit, safe_str
from tt3000.runner.config.files import jsonable, write_json
from tt3000.runner.config.registry import controller_instance
from tt3000.runner.config.scenario import Scenario
from tt3000.runner.results.metrics import run_metrics
from tt3000.runner.results.timeseries import write_timeseries
from tt3000.runner.sim.loop import simulate
from tt3000.runner.sim.plant import Plant
from tt3000.runner.sim.result import SimResult


def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for dist, key in (("tt3000-bench", "tt3000-bench"), ("mujoco", "mujoco"), ("rerun-sdk", "rerun-sdk"), ("numpy", "numpy")):
        try:
            out[key] = version(dist)
        except PackageNotFoundError:
            out[key] = "unknown"
    return out


@dataclass
class Prepared:
    """A run ready to simulate: scenario, plant, configured controller and its description."""

    scenario: Scenario
    plant: Plant
    controller: Any
    spec: str
    origin: str
    params: dict[str, Any]
    fault: str | None = None

    def config(self) -> dict[str, Any]:
        resolved = getattr(self.controller, "p", None)
        return {
            "scenario": jsonable(self.scenario.data),
            "scenario_source": self.scenario.source,
            "controller": {
                "spec": self.spec,
                "class": f"{type(self.controller).__module__}.{type(self.controller).__qualname__}",
                "origin": self.origin,
                "params": jsonable(self.params),
                "resolved_params": jsonable(resolved) if isinstance(resolved, dict) else None,
            },
            "versions": versions(),
        }


def prepare(controller: Any, params: dict[str, Any] | None, scenario: Scenario) -> Prepared:
    """Resolve and configure the controller on the scenario's plant; InputError on bad input.

    controller: a registered name or spec string (``pd``, ``module:Class``, ``path/file.py:Class``),
    a controller class (constructed with ``params``) or a controller instance (``params`` must be
    empty: it is already constructed).
    """
    params = dict(params or {})
    instance, spec, origin = controller_instance(controller, params)
    plant = Plant(scenario)
    fault = None
    try:
        instance.configure(plant.arm_info())
    except (ConfigError, ValueError) as exc:
        raise InputError(f"controller {spec!r}: {safe_str(exc)}") from None
    except Exception as exc:  # noqa: BLE001 - a faulty plug-in fails its run, it is not bad input
        fault = f"controller {spec!r} raised {type(exc).__name__} in configure: {safe_str(exc)}"
    except (SystemExit, KeyboardInterrupt) as exc:  # the plug-in's exit fails its run (a real Ctrl-C goes on)
        fault = str(plugin_exit(exc, f"controller {spec!r} in configure"))
    return Prepared(scenario, plant, instance, spec, origin, params, fault)


def geometry(plant: Plant) -> dict[str, float]:
    l1, l2 = plant.arm_info().nominal.link_lengths
    return {"l1": l1, "l2": l2, "payload_radius": plant.payload_radius}


def execute(prep: Prepared, out_dir: Path | None, record: bool = True, progress: Any = None,
            log_dir: Path | None = None, csv: bool = False) -> tuple[SimResult, dict[str, Any]]:
    """Simulate a prepared run; write config.json (first), the time series (timeseries.parquet, or .csv
    with ``csv``), recording.rrd (with ``record``) and metrics.json (last).

    ``log_dir``: log the rows into files there while the run goes (tt3000.runner.sim.runlog), so that a
    supervising process can keep them if this one dies; removed once the outputs are written.
    """
    try:
        if out_dir is not None:
            out_dir.mkdir(parents=True, exist_ok=True)
            write_json(out_dir / "config.json", prep.config())
        if prep.fault is not None:
            result = SimResult.empty("failed", prep.fault)
        else:
            result = simulate(prep.scenario, prep.controller, plant=prep.plant, configure=False, progress=progress,
                              name=prep.spec, log_dir=log_dir)
        metrics = run_metrics(result, prep.scenario, prep.spec)
        if out_dir is not None:
            write_outputs(prep, result, metrics, out_dir, record, csv)
    except Exception:  # e.g. a full disk before the run could log a row: no run log is left behind
        if log_dir is not None:
            shutil.rmtree(log_dir, ignore_errors=True)
        raise
    if log_dir is not None:
        shutil.rmtree(log_dir, ignore_errors=True)
    return result, metrics


def write_outputs(prep: Prepared, result: SimResult, metrics: dict[str, Any], out_dir: Path, record: bool,
                  csv: bool = False) -> None:
    """The files of a run into ``out_dir``; metrics.json last (its presence marks a finished run)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    config = prep.config()
    try:
        write_json(out_dir / "config.json", config)
        write_timeseries(out_dir, result, csv, config)
        if record:
            from tt3000.runner.results.recording import write_run_recording  # rerun only when recording

            title = f"{prep.spec} on {prep.scenario.name} "
            write_run_recording(out_dir / "recording.rrd", result, geometry(prep.plant), config, title=title)
        else:  # a recording of an earlier run in this directory would no longer match these outputs
            (out_dir / "recording.rrd").unlink(missing_ok=True)
    except OSError as exc:  # a full disk or a file-size limit: the run failed, its metrics say why
        metrics.update(status="failed", ended_by=metrics.get("ended_by") or "runner",
                       message=f"its files cannot be written: {exc.strerror or exc}"
                               + (f" ({exc.filename})" if exc.filename else ""))
    write_json(out_dir / "metrics.json", metrics)
