"""``tt3000 tune``: equal-budget gain tuning on training scenarios, evaluated on held-out ones (docs/tune.md)."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

from tt3000.runner.cli.common import arg, completes, print_next, raw

#: The library's METHODS, DEFAULT_OBJECTIVE, DEFAULT_TRAIN and the executor's BACKENDS (tests/test_cli_ux.py
#: checks they agree), here so that building the parser imports no library module.
METHODS = ("es", "random")
DEFAULT_OBJECTIVE = "priced"
DEFAULT_TRAIN = ("suite-payload-1kg", "suite-disturbance-150pct", "suite-friction-plus25",
                 "suite-mismatch-link2-mass-plus30", "suite-mismatch-armature-plus30", "suite-noise-high",
                 "suite-delay-5", "suite-rate-250hz")
BACKENDS = ("local", "dask")
#: Controllers whose tuned gains tt3000 reproduce accepts (its entries).
REPRODUCED = ("iafc", "slotine_li", "computed_torque", "pd")

PROTOCOL = """\
protocol (equal terms): every controller gets the same budget of candidate parameter sets, each run on
every --train scenario and replicate; candidate 0 is the controller's defaults.  The search space is
what the controller declares (Param(..., tune=(low, high)); log scale when low > 0).  A run costs the
--objective averaged over both joints: by default 'priced', what a user pays for, per joint
rms_error_deg_after_transient / 0.1 deg + rms_torque / 100 N m + max_torque_after_transient / 500 N m
(or one per-joint metric); a run that diverged or failed costs 1e6 (2 - t_end / duration), more than
any finished run.  A candidate costs the mean over its runs; the best one is
then also run on the held-out --test scenarios, beside the defaults.  Methods: es (a separable
evolution strategy, first generation around the defaults) or random (a Latin hypercube); the same
--seed gives the same result for any --workers.  Runs: budget x train scenarios x replicates, plus
2 x test scenarios x replicates for the held-out check.

outputs in --out DIR (or, for one controller, --out FILE.toml and the report beside it):
  <controller>.toml       the tuned gains: sweep, run and reproduce read it with --params-file
      controller = "pd"
      [params]
      kd = 14.2
      kp = 912.0
      [tune]              # provenance: method, budget, seed, objective, scenarios, costs
  <controller>.tune.json  every candidate and its cost per scenario, the held-out evaluation
  tune.md                 the costs before and after, per controller
Full reference: docs/tune.md.

examples:
  tt3000 tune --controller pd --controller slotine_li --budget 32 --out tuned
  tt3000 tune --controller iafc --tune-params gamma,alpha --train suite:payload --budget 16 --out tuned/iafc.toml"""


def register(sub: Any) -> None:
    p = sub.add_parser(
        "tune", help="equal-budget gain tuning on training scenarios, evaluated on held-out scenarios",
        description="Tune controllers' gains on equal terms.\n\n"
                    "The parameters each controller declares, with the same budget, training scenarios and seed for "
                    "every\ncontroller; the held-out scenarios are then run with the defaults and with the tuned gains.",
        epilog=PROTOCOL, **raw())
    completes(p.add_argument("--controller", action="append", required=True, metavar="SPEC",
                             help="controller to tune; repeatable (same terms for each)"), "controller")
    completes(p.add_argument("--out", required=True, help="output directory (or FILE.toml for one controller)"), "dir")
    completes(p.add_argument("--train", action="append", metavar="SCENARIO",
                             help="training scenario(s): name, path, suite, suite:GROUP; repeatable "
                                  f"(default: {', '.join(DEFAULT_TRAIN)})"), "selector")
    completes(p.add_argument("--test", action="append", metavar="SCENARIO",
                             help="held-out scenario(s); repeatable (default: the suite members not in --train)"),
              "selector")
    p.add_argument("--budget", type=int, default=48, help="candidate parameter sets evaluated per controller (default 48)")
    p.add_argument("--method", choices=METHODS, default="es", help="es (default) or random")
    p.add_argument("--seed", type=int, default=0, help="seed of the search and master seed of the runs (default 0)")
    p.add_argument("--seeds", default="1", help="replicates per scenario (count or labels, default 1)")
    p.add_argument("--objective", default=DEFAULT_OBJECTIVE,
                   help="'priced' (default: tracking after the transient, RMS torque, peak torque after the transient) "
                        "or one per-joint metric to minimise")
    p.add_argument("--tune-params", help="comma-separated subset of the declared tunable parameters")
    p.add_argument("--per-joint", action="store_true", help="tune vector gains per joint (doubles their dimensions)")
    p.add_argument("--param", action="append", metavar="KEY=VALUE", help="fixed controller parameter; repeatable")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="scenario key for every run (e.g. duration=3); repeatable")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="parallel processes (default: cores)")
    p.add_argument("--backend", choices=BACKENDS, default="local", help="local process pool (default) or dask")
    p.add_argument("--address", help="dask scheduler address (tcp://host:8786)")
    p.add_argument("--force", action="store_true", help="overwrite the tuned-gains files of an earlier tuning in --out")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress display (it is drawn only on a terminal anyway)")
    p.set_defaults(func=cmd_tune)


def cmd_tune(args: argparse.Namespace) -> int:
    from tt3000.runner.config.assign import parse_overrides, parse_params
    from tt3000.runner.config.errors import InputError
    from tt3000.runner.config.files import atomic_write_text, check_out_dir
    from tt3000.runner.execute.executor import make_executor
    from tt3000.runner.execute.progress import Progress, counted
    from tt3000.runner.studies.sweep import parse_seeds
    from tt3000.runner.studies.tune import Candidate, TuneJob, prepare_job, summary_markdown, tune_one

    out = Path(args.out)
    check_out_dir(out.parent if out.suffix == ".toml" else args.out)  # the text: Path("") is "."; "" is refused
    from tt3000.runner.studies.sweep import MAX_WORKERS

    if not 1 <= args.workers <= MAX_WORKERS:
        raise InputError(f"--workers {args.workers}: expected an integer from 1 to {MAX_WORKERS} (as for sweep)")
    only = [s.strip() for s in args.tune_params.split(",") if s.strip()] if args.tune_params else None
    job = TuneJob(controllers=list(args.controller), out=out, train=args.train, test=args.test, budget=args.budget,
                  method=args.method, seed=args.seed, seeds=parse_seeds(args.seeds, "--seeds"), objective=args.objective,
                  tune_params=only, per_joint=args.per_joint, fixed=parse_params(args.param),
                  overrides=parse_overrides(args.set), force=args.force)
    prep = prepare_job(job)
    # Runs per controller: every candidate on every training run, then the defaults and the best on the
    # held-out runs (fewer when a run is reused: the best is the defaults, or a candidate repeats).
    per = job.budget * len(prep.train) * len(prep.seeds) + 2 * len(prep.test) * len(prep.seeds)
    n = len(job.controllers)
    bar = Progress(per * n, "tune", enabled=not args.quiet)
    executor = counted(make_executor(args.backend, args.workers, args.address), bar)
    summary = []
    try:
        for i, c in enumerate(job.controllers):
            bar.relabel(f"tune {c}" + (f" ({i + 1}/{n})" if n > 1 else ""))
            before = bar.done

            def report(h: list[Candidate]) -> None:
                best = min(h, key=lambda x: x.cost)
                bar.note(f"{len(h)}/{job.budget} candidates, best cost {best.cost:.4g}")

            s = tune_one(prep, c, executor, report)
            bar.set_total(bar.total - (per - (bar.done - before)))  # runs that were reused
            bar.note("")
            summary.append(s)
            bar.write(f"{c}: train cost {s.train_default:.6g} (defaults) -> {s.train_tuned:.6g} (tuned); held-out "
                      f"{s.test_default:.6g} -> {s.test_tuned:.6g}; wrote {s.path}")
        executor.close()
    except KeyboardInterrupt as exc:
        from tt3000.runner.config.errors import signal_of

        executor.abort()
        bar.close()
        print("tt3000: interrupted; no tuned-gains file written for the controller in progress", file=sys.stderr)
        return 128 + signal_of(exc)
    bar.close()
    if not prep.single:
        atomic_write_text(out / "tune.md", summary_markdown(prep, summary))
    files = [s.path for s in summary]
    where = out if not prep.single else out.parent
    print(f"outputs in {where}: " + ", ".join([*(p.name for p in files), *(p.with_suffix('.tune.json').name for p in files),
                                               *([] if prep.single else ["tune.md"])]))
    pfiles = " ".join(f"--params-file {arg(p)}" for p in files)
    ctrls = " ".join(f"--controller {arg(s.controller)}" for s in summary)
    steps = [f"tt3000 sweep {ctrls} {pfiles} --scenario suite --seeds 3 --out runs/tuned"]
    ours = [s for s in summary if s.controller in REPRODUCED]
    if ours:
        steps.append("tt3000 reproduce " + " ".join(f"--params-file {arg(s.path)}" for s in ours))
    print_next(*steps)
    return 0
