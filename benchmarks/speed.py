"""A benchmark of the benchmark: what one run costs, measured in one run of this script.

    python benchmarks/speed.py [--repeats 7] [--json benchmarks/speed.json]

Medians over repeats, the cases interleaved (so a slow moment of a busy machine spreads over all of
them).  Absolute seconds depend on the machine; the ratios printed at the end hold across machines
and are checked against the project's targets:

* the loop with a zero-torque controller costs at most 2x raw stepping of the same simulated time
  (raw stepping: ``mj_step(m, d, nstep=N)`` of the model with its friction, i.e. the plant's passive
  callback installed);
* an IAFC run of ``paper`` costs at most 3x the PD run; Slotine-Li at most 2x;
* writing the recording adds at most 10 % to a run (a run: simulation and its outputs
  config.json, timeseries.parquet, metrics.json);
* 2 workers finish a sweep of 8 runs (``tt3000 sweep``, 8 replicates of pd on paper) at least 1.7x
  faster than 1 (in a process of its own that, like the command, has not imported rerun).

It also reports whole processes as a user starts them (no target): ``python -c "import mujoco"``,
``tt3000 --help``, ``tt3000 list`` and ``tt3000 run --no-record`` of pd on paper; and the cost of one
``update`` of each controller against PD's (no target; ``--updates-only`` measures just that): the
update called alone, 2000 times along the study's references, with the ArmInfo the runner gives.

Exit code 0 when every target is met, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "disable")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from tt3000.runner.config.registry import discover, instantiate  # noqa: E402
from tt3000.runner.config.scenario import load_scenario  # noqa: E402
from tt3000.runner.execute.experiment import execute, geometry, prepare, versions  # noqa: E402
from tt3000.runner.sim.loop import simulate  # noqa: E402
from tt3000.runner.sim.plant import Plant  # noqa: E402


class ZeroTorque:
    """Returns zero torque; the loop's own cost."""

    name = "zero"

    def configure(self, arm: Any) -> None:
        self._tau = np.zeros(arm.n)

    def reset(self, t: float, state: Any) -> None:
        pass

    def update(self, t: float, dt: float, state: Any, ref: Any) -> np.ndarray:
        return self._tau

    def telemetry(self) -> dict[str, float]:
        return {}


def time_raw(scenario: Any) -> float:
    plant = Plant(scenario)
    plant.reset()
    n = scenario.n_control * scenario.steps_per_control
    mujoco.set_mjcb_passive(plant.passive)
    try:
        t0 = time.perf_counter()
        mujoco.mj_step(plant.model, plant.data, nstep=n)
        return time.perf_counter() - t0
    finally:
        mujoco.set_mjcb_passive(None)


def time_run(scenario: Any, make: Any) -> float:
    """Seconds for one whole run (plant, configure, simulate) of the scenario."""
    controller = make()
    t0 = time.perf_counter()
    res = simulate(scenario, controller)
    elapsed = time.perf_counter() - t0
    if res.status != "ok":
        raise SystemExit(f"benchmark run failed: {res.status} {res.message}")
    return elapsed


def time_outputs(scenario: Any, tmp: Path) -> tuple[float, float]:
    """(run with its outputs but no recording, writing the recording alone)."""
    prep = prepare("pd", {}, scenario)
    t0 = time.perf_counter()
    result, _ = execute(prep, tmp / "run", record=False)
    run = time.perf_counter() - t0
    from tt3000.runner.results.recording import write_run_recording  # imports rerun (see time_sweeps)

    t0 = time.perf_counter()
    write_run_recording(tmp / "run" / "recording.rrd", result, geometry(prep.plant), prep.config())
    return run, time.perf_counter() - t0


#: Controllers whose per-update cost is reported against PD's.
UPDATE_CONTROLLERS = ("pd", "computed_torque", "slotine_li", "iafc", "sliding_mode", "nn_adaptive", "ladrc", "repetitive")
UPDATE_STEPS = 2000


def time_updates(spec: str, params: dict[str, Any] | None = None) -> float:
    """Seconds per ``update`` (mean of UPDATE_STEPS calls) along the paper's cosine references at 1 kHz,
    the state 0.01 rad behind the reference; the controller configured with the runner's ArmInfo."""
    from tt3000.controllers.base import JointState, Reference
    from tt3000.runner.testing import nominal_arm_info

    dt = 0.001
    ctrl = instantiate(spec, params or {})[0]
    ctrl.configure(nominal_arm_info(dt))
    amp, w = np.radians([30.0, 45.0]), 2.0 * np.pi
    steps = []
    for k in range(UPDATE_STEPS):
        t = k * dt
        ref = Reference(amp * (1 - np.cos(w * t)), amp * w * np.sin(w * t), amp * w * w * np.cos(w * t))
        steps.append((t, JointState(ref.q_m - 0.01, ref.qd_m), ref))
    ctrl.reset(0.0, steps[0][1])
    t0 = time.perf_counter()
    for t, state, ref in steps:
        ctrl.update(t, dt, state, ref)
        ctrl.telemetry()
    return (time.perf_counter() - t0) / UPDATE_STEPS


def update_costs(repeats: int, params: dict[str, dict[str, Any]]) -> dict[str, float]:
    """Median seconds per update of each installed UPDATE_CONTROLLERS entry, the controllers interleaved."""
    available = discover()
    names = [c for c in UPDATE_CONTROLLERS if c in available and available[c].cls is not None]
    times: dict[str, list[float]] = {c: [] for c in names}
    for c in names:  # warm-up
        time_updates(c, params.get(c))
    for _ in range(repeats):
        for c in names:
            times[c].append(time_updates(c, params.get(c)))
    return {c: statistics.median(v) for c, v in times.items()}


def print_update_costs(cost: dict[str, float]) -> dict[str, dict[str, float]]:
    """Print per-update cost and its ratio to PD's; return them for the JSON."""
    print(f"{'one update (+ telemetry)':28} {'median (us)':>11} {'/ PD':>7}")
    out = {}
    for c, v in cost.items():
        ratio = v / cost["pd"]
        out[c] = {"update_s": v, "ratio_to_pd": ratio}
        print(f"{c:28} {v * 1e6:11.1f} {ratio:6.2f}x")
    return out


def time_sweep(workers: int, tmp: Path, k: int) -> float:
    """Seconds for a sweep of 8 pd runs of paper (8 replicates, ``tt3000 sweep``'s run_sweep) into a fresh
    directory."""
    from tt3000.runner.studies.sweep import build_spec, run_sweep

    spec = build_spec({"controllers": ["pd"], "scenarios": ["paper"], "seeds": 8})
    t0 = time.perf_counter()
    outcome = run_sweep(spec, tmp / f"sweep-{workers}-{k}", workers=workers, progress=False)
    elapsed = time.perf_counter() - t0
    if outcome.counts != {"ok": 8}:
        raise SystemExit(f"benchmark sweep did not finish 8 runs ok: {outcome.counts}")
    return elapsed


def time_sweeps(repeats: int) -> dict[str, list[float]]:
    """The sweep cases, measured in a process of their own that has not imported rerun, as ``tt3000 sweep``
    has not: a process that has imported rerun (this one, for the recording case) spawns its workers
    instead of forking them (tt3000.runner.execute.pool).  After a warm-up sweep, 1 and 2 workers
    alternate ``repeats`` times."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--sweeps", str(repeats)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
    if proc.returncode != 0:
        raise SystemExit(f"benchmark sweeps failed: {proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _sweeps_main(repeats: int) -> int:
    out: dict[str, list[float]] = {"sweep of 8 pd runs, 1 worker": [], "sweep of 8 pd runs, 2 workers": []}
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        time_sweep(2, tmp, -1)  # warm-up: imports and caches of this process
        for k in range(repeats):
            out["sweep of 8 pd runs, 1 worker"].append(time_sweep(1, tmp, k))
            out["sweep of 8 pd runs, 2 workers"].append(time_sweep(2, tmp, k))
    print(json.dumps(out))
    return 0


def time_process(args: list[str], cwd: Path) -> float:
    """Wall seconds of one whole Python process (interpreter start, imports, work, exit)."""
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, *args], cwd=cwd, capture_output=True, text=True, timeout=600)
    elapsed = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"benchmark process {args} failed: {r.stderr[-500:]}")
    return elapsed


PROCESSES = {
    'process: python -c "import mujoco"': ["-c", "import mujoco"],
    "process: tt3000 --help": ["-m", "tt3000", "--help"],
    "process: tt3000 list": ["-m", "tt3000", "list"],
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--json", default="benchmarks/speed.json", help="where to write the results")
    ap.add_argument("--sweeps", type=int, metavar="N", help=argparse.SUPPRESS)  # the child of time_sweeps
    ap.add_argument("--updates-only", action="store_true",
                    help="measure and print only the per-update cost of each controller against PD (no JSON)")
    args = ap.parse_args(argv)
    if args.sweeps is not None:
        return _sweeps_main(args.sweeps)
    if args.updates_only:
        print_update_costs(update_costs(args.repeats, {}))
        return 0

    scenario = load_scenario("paper")
    available = discover()
    controllers = {"pd": "pd", "computed_torque": "computed_torque", "slotine_li": "slotine_li", "iafc": "iafc"}
    # computed torque on eq. 4.2 as printed diverges on paper; its eigenvalue-floored variant runs the whole 10 s
    params = {"computed_torque": {"min_eig": 0.03}}
    missing = [c for c in controllers if c not in available or available[c].cls is None]
    if missing:
        raise SystemExit(f"controllers not installed: {', '.join(missing)}")

    times: dict[str, list[float]] = {}

    def add(key: str, value: float) -> None:
        times.setdefault(key, []).append(value)

    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        # warm-up: imports, caches
        time_run(scenario, ZeroTorque)
        for k in range(args.repeats):
            add("raw mj_step (model with its friction)", time_raw(scenario))
            add("run, zero-torque controller", time_run(scenario, ZeroTorque))
            for key, spec in controllers.items():
                add(f"run, {key}", time_run(scenario, lambda spec=spec: instantiate(spec, params.get(spec))[0]))
            run, rec = time_outputs(scenario, tmp)
            add("run with outputs, pd (no recording)", run)
            add("writing recording.rrd, pd", rec)
            for key, cmd in PROCESSES.items():
                add(key, time_process(cmd, tmp))
            add("process: tt3000 run --no-record, pd on paper",
                time_process(["-m", "tt3000", "run", "--controller", "pd", "--scenario", "paper", "--out",
                              str(tmp / f"proc-{k}"), "--no-record"], tmp))
    times.update(time_sweeps(max(3, args.repeats // 2)))
    per_update = update_costs(args.repeats, {})

    med = {k: statistics.median(v) for k, v in times.items()}
    ratios = [
        ("zero-torque loop / raw stepping", med["run, zero-torque controller"] / med["raw mj_step (model with its friction)"], "<=", 2.0),
        ("IAFC run / PD run", med["run, iafc"] / med["run, pd"], "<=", 3.0),
        ("Slotine-Li run / PD run", med["run, slotine_li"] / med["run, pd"], "<=", 2.0),
        ("recording added to a run", med["writing recording.rrd, pd"] / med["run with outputs, pd (no recording)"], "<=", 0.10),
        ("sweep speed-up, 2 workers vs 1", med["sweep of 8 pd runs, 1 worker"] / med["sweep of 8 pd runs, 2 workers"], ">=", 1.7),
    ]
    print(f"paper scenario: {scenario.duration:g} s simulated, sim_dt {scenario.sim_dt:g} s, control_dt {scenario.control_dt:g} s; "
          f"median of {args.repeats} repeats")
    print(f"{'case':46} {'median (s)':>11} {'min (s)':>9}")
    for k, v in times.items():
        print(f"{k:46} {statistics.median(v):11.4f} {min(v):9.4f}")
    print()
    print(f"{'ratio':36} {'measured':>9} {'target':>9}")
    ok = True
    for name, value, op, target in ratios:
        passed = value <= target if op == "<=" else value >= target
        ok &= passed
        shown = f"{value * 100:.1f} %" if "recording" in name else f"{value:.2f}x"
        tshown = f"{op} {target * 100:.0f} %" if "recording" in name else f"{op} {target:g}x"
        print(f"{name:36} {shown:>9} {tshown:>9}  {'ok' if passed else 'MISSED'}")
    print()
    update_table = print_update_costs(per_update)
    out = {
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "python": sys.version.split()[0]},
        "versions": versions(),
        "repeats": args.repeats,
        "median_s": med,
        "all_s": times,
        "ratios": {name: {"value": value, "target": f"{op} {target}", "ok": (value <= target if op == "<=" else value >= target)}
                   for name, value, op, target in ratios},
        "update_cost": update_table,
    }
    path = Path(args.json)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(f"\nwritten {path}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
