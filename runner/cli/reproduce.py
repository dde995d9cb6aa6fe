"""``tt3000 reproduce``: the study's experiment redone, with recordings, figures and a verdict."""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

from tt3000.runner.cli.common import arg, completes, examples, print_next, raw


def register(sub: Any) -> None:
    p = sub.add_parser(
        "reproduce", help="redo the study's experiment: runs, reproduce.rrd, figures, report.md",
        description="Redo the study's experiment.\n\n"
                    "IAFC, Slotine-Li, computed torque and PD with the protocol's gains (runner/gains: tuned on equal\n"
                    "terms, never on a scenario a verdict reads) on the study's scenario, four variants that separate\n"
                    "the causes and one with the drives limited; IAFC and Slotine-Li also on the suite's payload\n"
                    "members; the study's IAFC as printed and the hand-picked gains apart.  Writes, in --out:\n"
                    "report.md (every claim of the study with a verdict by written rules), verdicts.json,\n"
                    "reproduce.rrd (every run in one recording), figures/ (PNG and PDF) and runs/.  The claims are\n"
                    "read under three conditions: the simulator's exact structure, Slotine-Li with the textbook\n"
                    "rigid-body regressor, and the realistic plant (suite member suite-unmodelled-realistic).\n"
                    "--full adds long runs (the pick-and-place cycle repeated) for the steady state, and ranks every\n"
                    "controller with gains.  Exit 1 when a run failed (a diverging run is a result).",
        epilog=examples("tt3000 reproduce --full --out runs/full       # the README's verdicts (default --out: runs/reproduce-<timestamp>)",
                        "tt3000 reproduce --params-file tuned/iafc.toml --params-file tuned/slotine_li.toml --out runs/tuned"),
        **raw())
    completes(p.add_argument("--out", help="output directory (default runs/reproduce-<timestamp>)"), "dir")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 2, help="parallel processes (default: cores)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scenario key in every run")
    completes(p.add_argument("--params-file", action="append", metavar="FILE",
                             help="tuned-gains file from tt3000 tune for one of the controllers, in place of its protocol gains (runner/gains); repeatable"), "toml")
    p.add_argument("-q", "--quiet", "--no-progress", dest="quiet", action="store_true",
                   help="no progress display (it is drawn only on a terminal anyway); --no-progress is the old name")
    p.add_argument("--full", action="store_true",
                   help="also the long runs the steady state is judged on and the rankings of every controller "
                        "(several times the default's time and size)")
    p.add_argument("--long-cycles", type=int, default=None, metavar="N",
                   help="with --full: pick-and-place cycles (4 s each) a long run adds after the scenario's end (default 7)")
    p.add_argument("--per-run-recordings", action="store_true",
                   help="also write each run's own recording.rrd (reproduce.rrd holds every run anyway)")
    p.set_defaults(func=cmd_reproduce)


def cmd_reproduce(args: argparse.Namespace) -> int:
    from tt3000.runner.config.assign import parse_overrides
    from tt3000.runner.config.errors import InputError
    from tt3000.runner.config.files import prepare_out_dir
    from tt3000.runner.execute.executor import make_executor
    from tt3000.runner.execute.progress import Progress
    from tt3000.runner.studies import reproduce

    overrides = parse_overrides(args.set)
    gains = reproduce.check_inputs(overrides, args.params_file)
    from tt3000.runner.studies.sweep import MAX_WORKERS

    if not 1 <= args.workers <= MAX_WORKERS:
        raise InputError(f"--workers {args.workers}: expected an integer from 1 to {MAX_WORKERS} (as for sweep)")
    if args.long_cycles is not None and not args.full:
        raise InputError("--long-cycles: only with --full (the default mode has no long runs)")
    cycles = reproduce.LONG_CYCLES if args.long_cycles is None else args.long_cycles
    if cycles < 1:
        raise InputError(f"--long-cycles {cycles}: expected an integer >= 1")
    out = prepare_out_dir(args.out if args.out is not None else Path("runs") / f"reproduce-{time.strftime('%Y%m%d-%H%M%S')}",
                          fresh=True, what="files")
    if reproduce.realistic_source() is None:
        print(f"tt3000: warning: no suite member '{reproduce.REALISTIC}' here (it comes with suite 2.0): the realistic "
              "plant's condition is not measured", file=sys.stderr)
    executor = make_executor("local", args.workers)
    bar = Progress(len(reproduce.plan(overrides, gains, full=args.full, cycles=cycles)), "reproduce",
                   enabled=not args.quiet)
    try:
        specs, outcomes, elapsed = reproduce.run(out, overrides, gains, executor, bar.update,
                                                  record=args.per_run_recordings, full=args.full, cycles=cycles)
    except KeyboardInterrupt as exc:
        from tt3000.runner.config.errors import interruption, signal_of

        executor.abort()
        bar.close()
        kept, removed = reproduce.discard_unfinished(out / "runs")
        how = interruption(exc)
        print(f"tt3000: interrupted{'' if how == 'Ctrl-C' else f' ({how})'}; {kept} finished run(s) kept in {out / 'runs'}"
              + (f", {removed} unfinished removed" if removed else "")
              + "; no report was written (rerun reproduce with a new --out)", file=sys.stderr)
        return 128 + signal_of(exc)
    executor.close()
    bar.close()
    summary = reproduce.write_products(out, specs, outcomes, overrides, elapsed, gains, args.full, cycles)
    print(summary)
    print(f"outputs in {out}: report.md, verdicts.json, reproduce.rrd, figures/, runs/")
    print_next(f"tt3000 replay {arg(out / 'reproduce.rrd')} --web    # every run in a browser (no --web: the desktop viewer)",
               f"read {arg(out / 'report.md')}    # each claim of the study with its verdict")
    # A diverging run is a result (the report shows it); a failed one (a controller that raised or bad
    # input) means the reproduction is incomplete.
    failed = [o["run_id"] for o in outcomes if o["status"] == "failed"]
    if failed:
        print(f"tt3000: {len(failed)} run(s) failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0
