"""The Python API behind ``tt3000.run``: one experiment from a notebook or a script."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from tt3000.runner.config.errors import InputError
from tt3000.runner.config.files import prepare_out_dir, release_out_dir
from tt3000.runner.config.scenario import Scenario, load_scenario
from tt3000.runner.execute.experiment import execute, prepare
from tt3000.runner.results.run import RunResult
from tt3000.runner.results.timeseries import timeseries_dict


def run(controller: Any, scenario: str | Path | Scenario = "paper", *, params: dict[str, Any] | None = None,
        overrides: dict[str, Any] | None = None, out: str | Path | None = None, record: bool = False,
        force: bool = False, csv: bool = False) -> RunResult:
    """Run one controller on one scenario, as ``tt3000 run`` does, in this process.

    controller: a registered name or spec (``"pd"``, ``"module:Class"``, ``"path/file.py:Class"``),
    a controller class (constructed with ``params``) or an instance.  scenario: a built-in name, a
    TOML path or a Scenario; ``overrides``: dotted keys as ``--set`` takes them
    (``{"duration": 2.0, "payload.schedule": [[0, 0], [1, 2.0]]}``).  ``out``: also write the run's
    files there (a new or empty directory unless ``force``), with ``recording.rrd`` if ``record``, the
    time series as timeseries.parquet (or timeseries.csv with ``csv``).

    Returns a RunResult: ``status``, ``metrics`` (the content of metrics.json) and ``timeseries``
    (the columns of the time series file as numpy arrays).  Bad input raises
    tt3000.runner.config.errors.InputError with a message naming the field.
    """
    _check_types(controller, scenario, params, overrides, out)
    if isinstance(scenario, Scenario):
        sc = scenario.with_overrides(overrides) if overrides else scenario
    else:
        sc = load_scenario(scenario, dict(overrides or {}))
    prep = prepare(controller, params, sc)
    out_dir = prepare_out_dir(out, "out", fresh=True, force=force, what="the results of an earlier run") \
        if out is not None else None
    try:
        result, metrics = execute(prep, out_dir.absolute() if out_dir is not None else None,
                                  record=record and out_dir is not None, csv=csv)
    finally:
        if out_dir is not None:
            release_out_dir(out_dir)
    return RunResult(metrics["status"], metrics, timeseries_dict(result), prep.config(), out_dir)


def _check_types(controller: Any, scenario: Any, params: Any, overrides: Any, out: Any) -> None:
    """InputError naming the argument for a value of the wrong type (not a TypeError from deep inside)."""
    if not isinstance(controller, (str, type)) and not callable(getattr(controller, "update", None)):
        raise InputError(f"controller: expected a name or spec string, a controller class or instance, got "
                         f"{type(controller).__name__}")
    if not isinstance(scenario, (str, Path, Scenario)):
        raise InputError(f"scenario: expected a built-in name, a path to a .toml file or a Scenario, got "
                         f"{type(scenario).__name__} (e.g. tt3000.run('pd', 'paper'))")
    for name, v, example in (("params", params, "params={'kp': 500.0}"),
                             ("overrides", overrides, "overrides={'duration': 2.0}")):
        if v is not None and (not isinstance(v, Mapping) or not all(isinstance(k, str) for k in v)):
            raise InputError(f"{name}: expected a dict of names to values, got {type(v).__name__} ({example})")
    if out is not None and not isinstance(out, (str, Path)):
        raise InputError(f"out: expected a directory path, got {type(out).__name__}")
