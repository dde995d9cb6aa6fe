"""``tt3000 sweep``: controllers x scenarios x seeds x grids, in parallel, resumable (docs/sweep.md)."""

from __future__ import annotations

import argparse
import dataclasses
import os
import signal
import sys
from typing import Any

from tt3000.runner.cli.common import arg, completes, print_next, raw

#: The choices of --seed-rule and --backend (the library's SEED_RULES and BACKENDS; tests/test_cli_ux.py
#: checks they agree), here so that building the parser imports no library module.
SEED_RULES = ("derived", "literal")
BACKENDS = ("local", "dask")

FILE_FORMAT = """\
sweep file (TOML; every key optional; paths in it are relative to the file):
  name = "payload-and-delay"         # default "sweep"; description = "..." too
  scenarios = ["suite-nominal", "suite:payload"]   # NAME, path.toml, "suite", "suite:GROUP"
  seeds = 3                          # replicates 0, 1, 2, or labels [0, 5, 9]; default 1
  master_seed = 0                    # integer >= 0; every run's seed derives from it
  seed_rule = "derived"              # or "literal": the scenario seed is the replicate label
  record = false                     # recording.rrd in each run directory
  csv = false                        # time series as timeseries.csv (default timeseries.parquet)
  workers = 2                        # default: the cores; backend = "local" or "dask", address = "tcp://..."
  [set]                              # scenario keys for every run
  duration = 10.0
  [set_grid]                         # scenario-key grid (cartesian product with everything else)
  "limits.control_delay" = [0, 2]
  [[controllers]]                    # one table per entry; or controllers = ["pd", "iafc"]
  spec = "pd"                        # NAME, module:Class or path/file.py:Class
  label = "pd-stiff"                 # the leaderboard's name for it (default: spec)
  params = { friction_ff = true }    # fixed parameters
  param_grid = { kp = [500.0, 1500.0] }
  params_file = "tuned/pd.toml"      # from tt3000 tune; params and param_grid override it

flags and the file: --controller, --scenario, --seeds, --master-seed, --seed-rule, --workers, --backend
and --address replace the file's value; --param, --param-grid, --set and --set-grid add keys (a flag
wins on the same key); --params-file goes to the entry of the controller it names; --record turns
recording on.

outputs in --out: runs/<label>--<scenario>--r<replicate>--<hash>/ per run (run.json, then what tt3000 run
writes), index.csv (and index.parquet with pyarrow: one row per run, its spec and metrics), sweep.json.
A rerun into the same --out skips the finished runs (resume; --force reruns all, --retry-failed the
failed ones).  Each run's seed: SHA-256 of master seed, scenario and replicate (every controller meets
the same noise).  Full reference: docs/sweep.md.

examples:
  tt3000 sweep --controller pd --controller slotine_li --scenario suite:payload --seeds 3 --out runs/payload
  tt3000 sweep payload-and-delay.toml --out runs/grid --param-grid 'kp=[500, 1500]' --dry-run"""


def register(sub: Any) -> None:
    p = sub.add_parser(
        "sweep", help="run controllers x scenarios x seeds x grids in parallel; resumable; index.csv",
        description="Run controllers x scenarios x replicates, with parameter and scenario grids.\n\n"
                    "From a TOML file and/or flags, in parallel and resumable; tt3000 leaderboard DIR then compares "
                    "the\nentries.",
        epilog=FILE_FORMAT, **raw())
    completes(p.add_argument("file", nargs="?", help="sweep file (TOML; format below)"), "toml")
    completes(p.add_argument("--out", required=True, help="output directory (a rerun into it resumes)"), "dir")
    completes(p.add_argument("--controller", action="append", metavar="SPEC",
                             help="controller NAME, module:Class or file.py:Class; repeatable"), "controller")
    p.add_argument("--param", action="append", metavar="KEY=VALUE", help="controller parameter for every controller of the sweep; repeatable")
    p.add_argument("--param-grid", action="append", metavar="KEY=[V1,V2]", help="controller-parameter grid; repeatable (product)")
    completes(p.add_argument("--params-file", action="append", metavar="FILE",
                             help="parameters file (from tt3000 tune) for the controller it names; repeatable"), "toml")
    completes(p.add_argument("--scenario", action="append", metavar="NAME",
                             help="scenario NAME, path.toml, 'suite' or 'suite:GROUP'; repeatable"), "selector")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="scenario key for every run; repeatable")
    p.add_argument("--set-grid", action="append", metavar="KEY=[V1,V2]", help="scenario-key grid; repeatable (product)")
    p.add_argument("--seeds", help="replicates: a count (3) or labels (0,5,9); default 1")
    p.add_argument("--master-seed", type=int, help="master seed every run's seed derives from (default 0)")
    p.add_argument("--seed-rule", choices=SEED_RULES, help="derived (default) or literal (seed = replicate label)")
    p.add_argument("--workers", type=int, help=f"parallel processes (default: cores, here {os.cpu_count()})")
    p.add_argument("--backend", choices=BACKENDS, help="local process pool (default) or dask")
    p.add_argument("--address", help="dask scheduler address (tcp://host:8786); without it a local dask cluster")
    p.add_argument("--record", action="store_true", help="write recording.rrd in each run directory")
    p.add_argument("--csv", action="store_true", help="time series as timeseries.csv (default timeseries.parquet)")
    p.add_argument("--force", action="store_true", help="rerun finished runs too")
    p.add_argument("--retry-failed", action="store_true", help="rerun runs recorded as failed")
    p.add_argument("--dry-run", action="store_true", help="print the number of runs and the first few, run nothing")
    p.add_argument("--strict", action="store_true", help="exit 1 if any run failed (diverged runs are results)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress display (it is drawn only on a terminal anyway)")
    p.set_defaults(func=cmd_sweep)


def flags_of(args: argparse.Namespace) -> Any:
    """The sweep flags of parsed arguments (a SweepFlags)."""
    from tt3000.runner.studies.sweep import SweepFlags

    return SweepFlags(**{f.name: getattr(args, f.name) for f in dataclasses.fields(SweepFlags)})


def cmd_sweep(args: argparse.Namespace) -> int:
    from tt3000.runner.config.errors import InputError
    from tt3000.runner.config.files import check_out_dir
    from tt3000.runner.studies.sweep import (
        build_spec,
        count_runs,
        deterministic_cases,
        iter_plan,
        run_sweep,
        spec_from_file,
    )

    raw_spec, base = spec_from_file(args.file) if args.file else ({}, None)
    spec = build_spec(raw_spec, base, flags_of(args))
    workers = args.workers if args.workers is not None else raw_spec.get("workers", os.cpu_count() or 1)
    backend = args.backend or raw_spec.get("backend", "local")
    address = args.address or raw_spec.get("address")
    from tt3000.runner.studies.sweep import MAX_WORKERS

    if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= MAX_WORKERS:
        raise InputError(f"--workers {workers!r}: expected an integer from 1 to {MAX_WORKERS}")
    same = deterministic_cases(spec)
    if same:
        print(f"tt3000: warning: {len(same)} case(s) have no randomness (noise.q_std and noise.qd_std are 0), so their "
              f"{len(spec.seeds)} replicates give identical results and the intervals are +- 0: "
              f"{', '.join(same[:4])}{' ...' if len(same) > 4 else ''}; give them noise (--set noise.q_std=...) "
              "or run one replicate (--seeds 1)", file=sys.stderr)
    if args.dry_run:  # every input checked as the sweep would, the runs counted, only the first ten planned
        import itertools

        n = count_runs(spec)
        tasks = list(itertools.islice(iter_plan(spec), 10))
        print(f"{n} runs ({len(spec.controllers)} controllers, {len(spec.scenarios)} scenarios, "
              f"{len(spec.seeds)} replicates, grids included)")
        for t in tasks:
            print(f"  {t.study['entry']} on {t.study['case']}, replicate {t.study['replicate']}: seed {t.study['seed']}, "
                  f"{t.run_id}")
        if n > len(tasks):
            print(f"  ... and {n - len(tasks)} more")
        print_next("the same command without --dry-run")
        return 0
    out = check_out_dir(args.out)
    outcome = run_sweep(spec, out, workers=workers, backend=backend, address=address, force=args.force,
                        retry_failed=args.retry_failed, progress=not args.quiet)
    counts = ", ".join(f"{k} {v}" for k, v in sorted(outcome.counts.items())) or "none"
    name = "" if spec.name == "sweep" else f" {spec.name}"
    print(f"sweep{name}: {len(outcome.rows)}/{len(outcome.tasks)} runs done ({counts}); ran {outcome.ran}, "
          f"skipped {outcome.skipped} finished; {outcome.elapsed:.1f} s")
    print(f"outputs in {out}: {', '.join(p.name for p in outcome.index)}, sweep.json, runs/")
    if outcome.interrupted:
        how = "" if outcome.signum in (0, 2) else f" ({signal.Signals(outcome.signum).name})"
        print(f"tt3000: interrupted{how}; {len(outcome.tasks) - len(outcome.rows)} runs not done; "
              "rerun the same command to resume", file=sys.stderr)
        return 128 + (outcome.signum or 2)
    steps = [f"tt3000 leaderboard {arg(out)}        # statistics, ranking and robustness"]
    if outcome.counts.get("failed"):
        steps.append("the same command with --retry-failed    # after fixing what made them fail (see index.csv, "
                     "column message)")
    print_next(*steps)
    unrecorded = len(outcome.tasks) - len(outcome.rows)
    unwritten = sum("cannot be written" in str(r.get("message", "")) for r in outcome.rows)
    if unrecorded or unwritten:  # the disk is full (or a file is in the way): not a result, a fault
        print(f"tt3000: error: {unrecorded + unwritten} run(s) could not be written (see index.csv, column message); "
              "free space and rerun the same command to redo them", file=sys.stderr)
        return 1
    if args.strict and outcome.counts.get("failed"):
        return 1
    if outcome.rows and outcome.counts.get("failed") == len(outcome.rows):  # nothing came of it: not "ok"
        print(f"tt3000: every run failed ({len(outcome.rows)}); see index.csv, column message", file=sys.stderr)
        return 1
    return 0
