"""``tt3000 run``: one controller on one scenario; config.json, timeseries, metrics.json, recording.rrd."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from tt3000.runner.cli.common import arg, completes, examples, print_next, raw

EXIT_OK, EXIT_FAILED = 0, 1


def register(sub: Any) -> None:
    r = sub.add_parser(
        "run", help="run one controller on one scenario",
        description="Run one controller on one scenario.\n\n"
                    "Writes, in --out: config.json (everything the run was given), timeseries.parquet (or .csv with --csv), metrics.json "
                    "and\nrecording.rrd (unless --no-record).  Exit 1 when the run diverged or failed.",
        epilog=examples("tt3000 run --controller pd --scenario paper --out runs/pd",
                        "tt3000 run --controller iafc --param prior=none --scenario paper --set duration=5 --out runs/iafc"),
        **raw())
    completes(r.add_argument("--controller", required=True, help="NAME (tt3000 list), module:Class or path/file.py:Class"),
              "controller")
    r.add_argument("--param", action="append", metavar="KEY=VALUE", help="controller parameter (TOML value); repeatable")
    completes(r.add_argument("--params-file", metavar="FILE",
                             help="parameters file written by tt3000 tune; --param overrides it"), "toml")
    completes(r.add_argument("--scenario", required=True, help="built-in NAME (tt3000 list scenarios) or path/to/file.toml"),
              "scenario")
    r.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scenario key (dotted, TOML value); repeatable")
    completes(r.add_argument("--out", required=True, help="output directory (new or empty, unless --force)"), "dir")
    r.add_argument("--force", action="store_true", help="overwrite the results of an earlier run in --out")
    r.add_argument("--no-record", action="store_true", help="do not write recording.rrd")
    r.add_argument("--csv", action="store_true", help="write the time series as timeseries.csv (default: timeseries.parquet)")
    r.set_defaults(func=cmd_run)


def cmd_run(args: argparse.Namespace) -> int:
    from tt3000.runner.config.assign import parse_overrides, parse_params
    from tt3000.runner.config.errors import InputError, RegistryError
    from tt3000.runner.config.files import prepare_out_dir
    from tt3000.runner.config.params import load_params_file
    from tt3000.runner.config.scenario import load_scenario
    from tt3000.runner.execute.pool import Interrupted, check_isolated, run_isolated

    scenario = load_scenario(args.scenario, parse_overrides(args.set))
    params = {**load_params_file(args.params_file, args.controller), **parse_params(args.param)}
    # The plug-in is imported, constructed and configured in a worker process, under the limits
    # (docs/limits.md): bad input exits with 2 before anything is written; a plug-in that hangs,
    # exits or crashes while loading fails the run (exit 1), as it would in the run itself.
    checked = check_isolated(args.controller, params, scenario)
    if checked["status"] == "bad_input":
        raise (RegistryError if checked.get("error") == "RegistryError" else InputError)(checked["message"])
    out = prepare_out_dir(args.out, fresh=True, force=args.force, what="the results of an earlier run")
    if checked["status"] != "ok":
        from tt3000.runner.config.files import write_json
        from tt3000.runner.results.metrics import run_metrics
        from tt3000.runner.sim.result import SimResult

        ended_by = (checked.get("metrics") or {}).get("ended_by", "controller")
        metrics = run_metrics(SimResult.empty("failed", checked["message"], ended_by), scenario, args.controller)
        metrics["timing"] = {}
        write_json(out / "metrics.json", metrics)
        print_summary(metrics, out)
        return EXIT_FAILED
    # The run itself in a worker process: a plug-in that exits, crashes or hangs ends its run, not
    # this command, and the rows up to there are kept.

    try:
        res = run_isolated(args.controller, params, scenario, out, record=not args.no_record, csv=args.csv)
    except Interrupted as exc:
        from tt3000.runner.config.errors import interruption

        m = exc.result.get("metrics") or {}
        print(f"tt3000: interrupted ({interruption(exc)}); the run's first {m.get('rows', 0)} rows kept in {out} "
              "(metrics.json: status failed, ended_by interrupt)", file=sys.stderr)
        return 128 + getattr(exc, "signum", 2)
    metrics = res["metrics"]
    print_summary(metrics, out)
    return EXIT_OK if metrics["status"] == "ok" else EXIT_FAILED


def print_summary(metrics: dict[str, Any], out: Path) -> None:
    status = metrics["status"]
    line = f"{metrics['controller']} on {metrics['scenario']}: {status}"
    if metrics.get("message"):
        line += f" ({metrics['message']})"
    print(line)
    print(f"{'joint':6} {'rms err (deg)':>14} {'max err (deg)':>14} {'last-period rms':>16} {'rms tau (N m)':>14} {'max tau':>9}")
    for j in ("t1", "t2"):
        m = metrics.get(j) or {}  # a run that never started has no per-joint metrics

        def f(v: Any, w: int) -> str:
            return f"{v:{w}.4f}" if isinstance(v, float) else f"{'n/a':>{w}}"

        print(f"{j:6} {f(m.get('rms_error_deg'), 14)} {f(m.get('max_error_deg'), 14)} "
              f"{f(m.get('rms_error_deg_last_period'), 16)} {f(m.get('rms_torque'), 14)} {f(m.get('max_torque'), 9)}")
    files = [p.name for p in sorted(Path(out).iterdir()) if p.is_file() and not p.name.startswith(".")] \
        if Path(out).is_dir() else []
    print(f"outputs in {out}: {', '.join(files)}")
    if "recording.rrd" in files:
        print_next(f"tt3000 replay {arg(Path(out) / 'recording.rrd')}        # watch it (--web: in a browser)")
