"""The Python API behind ``tt3000.run``: one experiment from a notebook or a script."""

from __future__ import annotations

from pathlib import Path
from typing import Any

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
