"""``tt3000 reproduce``: the study's experiment redone, judged by written rules, with recordings and figures.

Runs IAFC, Slotine-Li and the baselines, each with the gains of the tuning protocol (runner/gains,
tuned on suite members the verdicts are never read from), on ``paper`` and on variants that
separate the causes, IAFC and Slotine-Li also on the suite's payload members, and on ``paper``
the study's IAFC as printed, hand-picked gains and other configurations.  The claims are judged by
tt3000.runner.studies.verdicts under three conditions (:data:`CONDITIONS`): the simulator's exact
structure, Slotine-Li with the textbook rigid-body regressor, and the realistic plant.  ``full``
adds the long runs the steady state is judged on (the pick-and-place cycle repeated) and the
ranking of every controller with gains.  Writes, in DIR: ``report.md``, ``verdicts.json``,
``reproduce.rrd``, ``figures/`` and ``runs/<label>__<scenario>/`` (what ``tt3000 run`` writes).
The conditions, windows, rules and modes: docs/reproduce.md.
"""

from __future__ import annotations

import json
import math
import os
import re
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib.resources import files
from pathlib import Path
from typing import Any

import numpy as np

from tt3000.models import JOINTS
from tt3000.runner.config.errors import InputError
from tt3000.runner.config.files import write_json
from tt3000.runner.config.params import read_params_file
from tt3000.runner.config.registry import resolve
from tt3000.runner.config.scenario import load_scenario
from tt3000.runner.execute.executor import Backend, run_tasks
from tt3000.runner.execute.task import Task
from tt3000.runner.studies import figures
from tt3000.runner.studies import verdicts as V
from tt3000.runner.studies.verdicts import fmt

#: A torque limit a drive of this arm could have (N m, both joints): an assumption (no datasheet of the
#: TT-3000's drives was available).  It exceeds the study's 100 N m disturbance plus the friction along
#: the reference (about 50 N m peak), so the variant measures more than saturation.
TORQUE_LIMIT = 200.0

VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "paper": ("the study's scenario: payload pick and place and the 100 N m disturbance", {}),
    "no-payload": ("no payload change (disturbance kept)", {"payload.schedule": [[0.0, 0.0]]}),
    "no-disturbance": ("no disturbance (payload changes kept)", {"disturbance.amplitude": [0.0, 0.0]}),
    "neither": ("neither payload change nor disturbance", {"payload.schedule": [[0.0, 0.0]], "disturbance.amplitude": [0.0, 0.0]}),
    "off-frequency": ("the disturbance at sqrt(2) Hz instead of the reference's 1 Hz (payload changes kept): no longer in "
                      "phase with the desired velocity, so no friction model can absorb it",
                      {"disturbance.frequency_hz": 2.0**0.5}),
    "torque-limited": (f"the study's scenario with the drives limited to {TORQUE_LIMIT:g} N m per joint (an assumption: "
                       "above the 100 N m disturbance plus the friction, below the start-up peaks)",
                       {"limits.torque": [TORQUE_LIMIT, TORQUE_LIMIT]}),
}
#: The suite's payload members, on which the mass-variation claim is also judged (suite-payload-1kg is in
#: the protocol's training set, so no verdict is read from it).
PAYLOAD_MEMBERS = ("suite-payload-500g", "suite-payload-2kg", "suite-payload-2kg-offset")
#: The realistic plant's suite member (suite 2.0): the third condition's scenario.
REALISTIC = "suite-unmodelled-realistic"
#: The suite group of effects no controller's model has (members suite-unmodelled-*).
UNMODELLED_PREFIX = "suite-unmodelled-"
#: The pick-and-place cycle of paper's schedule (pick at 2 s, place at 4.5 s, every 4 s) and the cycles a
#: long run adds after the scenario's duration (reproduce --full): 10 s + 7 x 4 s = 38 s on paper, the last
#: period at the same phase of the cycle as the 10-s run's.
CYCLE_S = 4.0
LONG_CYCLES = 7
#: Suffix of the long runs' variant (``iafc__paper-long``).
LONG = "-long"


@dataclass(frozen=True)
class Entry:
    """A configuration: run label, controller, parameters, which gains (protocol or hand), where it runs."""

    key: str
    controller: str
    params: dict[str, Any]
    label: str
    gains: str = "protocol"  # "protocol": the tuned gains of runner/gains; "hand": the controller's own defaults
    where: str = "variants"  # "variants": every variant; "paper": paper only
    payload_members: bool = False
    in_recording: bool = True  # its runs in reproduce.rrd (the conditions' extra runs are not: size)


ENTRIES = (
    Entry("iafc", "iafc", {}, "IAFC (protocol gains, linguistic prior)", payload_members=True),
    Entry("slotine_li", "slotine_li", {}, "Slotine-Li (protocol gains, a_hat(0) from the nominal model)",
          payload_members=True),
    Entry("computed_torque", "computed_torque", {}, "computed torque on eq. 4.2 as printed (protocol gains)"),
    Entry("pd", "pd", {}, "joint PD (protocol gains)"),
    Entry("iafc-hand", "iafc", {}, "IAFC, hand-picked gains (gamma = 3e5, chosen on paper)", gains="hand", where="paper"),
    Entry("slotine_li-hand", "slotine_li", {}, "Slotine-Li, hand-picked gains (chosen on paper)", gains="hand",
          where="paper"),
    Entry("iafc-prior-none", "iafc", {"prior": "none"}, "IAFC (protocol gains), zero-knowledge start", where="paper"),
    Entry("iafc-paper-gains", "iafc", {"gains": "paper"}, "IAFC, the study's printed gains, vector supervisor",
          gains="hand", where="paper"),
    Entry("iafc-printed", "iafc", {"gains": "paper", "supervisor": "sign"},
          "IAFC exactly as printed: gamma = alpha = 5, the per-joint sign supervisor of A.3", gains="hand", where="paper"),
    Entry("iafc-printed-unsupervised", "iafc", {"gains": "paper", "supervisor": "off"},
          "IAFC, the printed gains without a supervisor", gains="hand", where="paper"),
    Entry("computed_torque-min_eig", "computed_torque", {"min_eig": 0.03},
          "computed torque (protocol gains), M_hat eigenvalues >= 0.03", where="paper"),
    Entry("slotine_li-rigid", "slotine_li", {"regressor": "rigid"},
          "Slotine-Li (protocol gains), the textbook rigid-body regressor (no friction columns)",
          payload_members=True, in_recording=False),
)
PAIR = ("iafc", "slotine_li")
HAND_PAIR = ("iafc-hand", "slotine_li-hand")
RIGID_PAIR = ("iafc", "slotine_li-rigid")
#: The conditions the claims are read under: key -> (title, the pair compared, what it is).
CONDITIONS: dict[str, tuple[str, tuple[str, str], str]] = {
    "protocol": ("exact structure", PAIR,
                 "the simulator's exact structure: Slotine-Li's 12-column regressor holds the plant's rigid body and "
                 "its asymmetric viscous and Coulomb friction, so the plant has an exact parameter vector; on `paper` "
                 "the disturbance 100 sin(2 pi t) is in that regressor's span too (in phase with the desired velocity)"),
    "rigid": ("textbook regressor", RIGID_PAIR,
              "Slotine-Li with the textbook rigid-body regressor (b1..b4, no friction columns: `regressor = "
              "\"rigid\"`), runs `slotine_li-rigid__*`; IAFC unchanged"),
    "realistic": ("realistic plant", PAIR,
                  f"the realistic plant: suite member `{REALISTIC}` (effects outside every controller's model), "
                  "the claims read from it alone"),
}


@dataclass(frozen=True)
class RunSpec:
    """One run: its id (the directory name ``<label>__<scenario or variant>``), controller, parameters."""

    run_id: str
    controller: str
    params: dict[str, Any]
    scenario: str
    overrides: dict[str, Any]
    label: str = ""
    record: bool = False
    in_recording: bool = True
    keep: bool = True  # the SimResult kept in memory (figures, recording); the long and ranking runs are read from files

    def task(self) -> Task:
        """The executor task of this run (its arrays kept for the figures and the recording)."""
        sc = load_scenario(self.scenario, self.overrides)
        identity = {"label": self.label, "controller": self.controller, "params": self.params, "scenario": sc.data}
        return Task.of(self.run_id, self.controller, self.params, sc, identity=identity, record=self.record,
                       keep_result=self.keep, study={"label": self.label})


# ---------------------------------------------------------------------------------------------
# The protocol's gains


@dataclass
class Gains:
    """The gains a controller's protocol entries use: parameters, the file and its provenance."""

    params: dict[str, Any]
    source: str
    meta: dict[str, Any] = field(default_factory=dict)


def gains_dir() -> Path:
    """runner/gains: the tuned gains of the protocol (package data)."""
    return Path(str(files("tt3000.runner.gains")))


def protocol_gains(params_files: list[str] | None = None) -> dict[str, Gains]:
    """Per controller of the reproduction: the shipped protocol gains, or a --params-file's in their place."""
    import tomllib

    out: dict[str, Gains] = {}
    controllers = sorted({e.controller for e in ENTRIES} | set(ranked_controllers()))
    for c in controllers:
        path = gains_dir() / f"{c}.toml"
        if path.is_file():
            raw = tomllib.loads(path.read_text(encoding="utf-8"))
            meta = dict(raw.get("tune", {}))
            meta["held_out_diverged"] = _held_out_diverged(path.with_suffix(".tune.json"))
            out[c] = Gains(dict(raw.get("params", {})), f"runner/gains/{c}.toml", meta)
    for f in params_files or []:
        ctrl, params = read_params_file(f)
        if ctrl not in controllers:
            raise InputError(f"--params-file {f!r}: controller {ctrl!r} is not one of reproduce's ({', '.join(controllers)})")
        raw_meta: dict[str, Any] = {}
        try:
            import tomllib

            raw_meta = dict(tomllib.loads(Path(f).read_text(encoding="utf-8")).get("tune", {}))
        except (OSError, ValueError):
            pass
        raw_meta["held_out_diverged"] = _held_out_diverged(Path(f).with_suffix(".tune.json"))
        out[ctrl] = Gains(dict(params), str(f), raw_meta)
    return out


def ranked_controllers() -> list[str]:
    """Every registered controller with a gains file in runner/gains (the rankings' entries), by name."""
    out = []
    for path in sorted(gains_dir().glob("*.toml")):
        try:
            resolve(path.stem)
        except InputError:
            continue
        out.append(path.stem)
    return out


def unmodelled_members() -> list[tuple[str, str]]:
    """(name, scenario source) of the suite's unmodelled group (members suite-unmodelled-*)."""
    from tt3000.runner.config.scenario import builtin_names

    return [(n, n) for n in builtin_names() if n.startswith(UNMODELLED_PREFIX)]


def realistic_source() -> str | None:
    """The realistic plant's scenario (its source), or None when this installation has no such member."""
    from tt3000.runner.config.scenario import builtin_names

    return REALISTIC if REALISTIC in builtin_names() else None


def repeat_cycle(schedule: Any, duration: float, long_duration: float) -> list[list[float]]:
    """The payload schedule of a long run: the events of the last cycle before ``duration`` (t in
    [duration - CYCLE_S, duration)) repeated every CYCLE_S s up to ``long_duration``."""
    events = [[float(t), float(m)] for t, m in schedule]
    cycle = [e for e in events if duration - CYCLE_S - 1e-9 <= e[0] < duration - 1e-9 and e[0] > 0.0]
    k = 1
    while cycle and duration + (k - 1) * CYCLE_S < long_duration:
        events += [[t + k * CYCLE_S, m] for t, m in cycle if t + k * CYCLE_S < long_duration]
        k += 1
    return events


def long_overrides(scenario: str, overrides: Mapping[str, Any], cycles: int = LONG_CYCLES) -> dict[str, Any]:
    """Overrides of the long run of a scenario (with its overrides): duration + cycles x CYCLE_S, the cycle repeated."""
    sc = load_scenario(scenario, dict(overrides))
    long_duration = sc.duration + cycles * CYCLE_S
    return {**overrides, "duration": long_duration,
            "payload.schedule": repeat_cycle(sc.payload.schedule, sc.duration, long_duration)}


def _held_out_diverged(report: Path) -> dict[str, list[str]] | None:
    """From tune's report beside a gains file: the held-out scenarios whose runs diverged or failed, with the
    defaults and with the tuned gains (a cost of at least tune's penalty); None without a readable report."""
    from tt3000.runner.studies.tune import PENALTY

    try:
        test = json.loads(report.read_text(encoding="utf-8")).get("test", {})
        return {which: sorted(s for s, c in test.items() if float(c[which]) >= PENALTY) for which in ("default", "tuned")}
    except (OSError, ValueError, TypeError, KeyError, AttributeError):
        return None


def trained_on_verdicts(meta: Mapping[str, Any]) -> list[str]:
    """The scenarios of a gains file's training set that a verdict of the reproduction reads."""
    from tt3000.runner.studies.tune import REPRODUCTION_MEMBERS

    read = {"paper", *PAYLOAD_MEMBERS, *REPRODUCTION_MEMBERS}
    train = meta.get("train", [])
    return sorted(set(train) & read) if isinstance(train, list) else []


def plan(overrides: Mapping[str, Any] | None = None, gains: Mapping[str, Gains] | None = None,
         record: bool = False, full: bool = False, cycles: int = LONG_CYCLES,
         realistic: str | None | bool = True, unmodelled: list[tuple[str, str]] | None = None) -> list[RunSpec]:
    """Every run of the reproduction, in report order.  ``gains``: each controller's protocol gains (default:
    the shipped ones); ``record``: each run also writes its own recording.rrd (reproduce.rrd has every run).
    ``full``: also the long runs (``<label>__<scenario>-long``, ``cycles`` cycles more) and the rankings' runs.
    ``realistic``: the realistic plant's scenario source (True: the suite member if present; None: none).
    ``unmodelled``: the unmodelled group's (name, source) pairs (default: the suite's)."""
    gains = protocol_gains() if gains is None else gains
    overrides = dict(overrides or {})
    if realistic is True:
        realistic = realistic_source()
    specs = []

    def params_of(e: Entry) -> dict[str, Any]:
        base = dict(gains[e.controller].params) if e.gains == "protocol" and e.controller in gains else {}
        return {**base, **e.params}

    for variant, (_desc, var_over) in VARIANTS.items():
        for e in ENTRIES:
            if e.where == "variants" or variant == "paper":
                specs.append(RunSpec(f"{e.key}__{variant}", e.controller, params_of(e), "paper",
                                     {**var_over, **overrides}, f"{e.label} [{variant}]", record, e.in_recording))
    for member in PAYLOAD_MEMBERS:
        for e in ENTRIES:
            if e.payload_members:
                specs.append(RunSpec(f"{e.key}__{member}", e.controller, params_of(e), member, overrides,
                                     f"{e.label} [{member}]", record, in_recording=False))
    pair_entries = [e for e in ENTRIES if e.key in {*PAIR, *RIGID_PAIR}]
    if realistic:
        for e in ENTRIES:
            if e.key in PAIR:
                specs.append(RunSpec(f"{e.key}__{REALISTIC}", e.controller, params_of(e), str(realistic), overrides,
                                     f"{e.label} [{REALISTIC}]", record, in_recording=False))
    if not full:
        return specs
    steady = [(v, "paper", {**o, **overrides}) for v, (_d, o) in VARIANTS.items()]
    steady += [(m, m, overrides) for m in PAYLOAD_MEMBERS]
    for name, source, over in steady:
        for e in pair_entries:
            specs.append(RunSpec(f"{e.key}__{name}{LONG}", e.controller, params_of(e), source,
                                 long_overrides(source, over, cycles), f"{e.label} [{name}, long]", record,
                                 in_recording=False, keep=False))
    if realistic:
        for e in ENTRIES:
            if e.key in PAIR:
                specs.append(RunSpec(f"{e.key}__{REALISTIC}{LONG}", e.controller, params_of(e), str(realistic),
                                     long_overrides(str(realistic), overrides, cycles),
                                     f"{e.label} [{REALISTIC}, long]", record, in_recording=False, keep=False))
    have = {s.run_id for s in specs}
    for ctrl in ranked_controllers():
        params = dict(gains[ctrl].params) if ctrl in gains else {}
        for case, source, over in ranking_cases(overrides, realistic, unmodelled):
            rid = f"{ctrl}__{case}"
            if rid not in have:
                specs.append(RunSpec(rid, ctrl, params, source, over, f"{ctrl} (protocol gains) [{case}]", record,
                                     in_recording=False, keep=False))
                have.add(rid)
    return specs


def ranking_cases(overrides: Mapping[str, Any], realistic: str | None | bool = True,
                  unmodelled: list[tuple[str, str]] | None = None) -> list[tuple[str, str, dict[str, Any]]]:
    """(case, scenario source, overrides) of the rankings: the variants, the payload members, the realistic
    plant and the unmodelled group (the realistic plant is one of them when it is a member)."""
    overrides = dict(overrides)
    if realistic is True:
        realistic = realistic_source()
    out = [(v, "paper", {**o, **overrides}) for v, (_d, o) in VARIANTS.items()]
    out += [(m, m, overrides) for m in PAYLOAD_MEMBERS]
    members = unmodelled_members() if unmodelled is None else unmodelled
    if realistic and REALISTIC not in {n for n, _ in members}:
        out.append((REALISTIC, str(realistic), overrides))
    out += [(n, src, overrides) for n, src in members]
    return out


def case_group(case: str) -> str:
    """The ranking's criterion (suite group) of a case."""
    if case in VARIANTS:
        return "study"
    if case in PAYLOAD_MEMBERS:
        return "payload"
    return "unmodelled"


# ---------------------------------------------------------------------------------------------
# running


def check_inputs(overrides: Mapping[str, Any], params_files: list[str] | None) -> dict[str, Gains]:
    """Validate the overrides on every scenario, the controllers and the params files; the gains to use."""
    for v_over in VARIANTS.values():
        load_scenario("paper", {**v_over[1], **overrides})
    for member in PAYLOAD_MEMBERS:
        load_scenario(member, dict(overrides))
    for _case, source, over in ranking_cases(overrides):
        load_scenario(source, over)
    for e in ENTRIES:
        try:
            resolve(e.controller)
        except InputError as exc:
            raise InputError(f"reproduce needs controller '{e.controller}': {exc}") from None
    return protocol_gains(params_files)


def run(out: Path, overrides: Mapping[str, Any], gains: Mapping[str, Gains], executor: Backend,
        on_result: Any = None, record: bool = False, full: bool = False,
        cycles: int = LONG_CYCLES) -> tuple[list[RunSpec], list[dict[str, Any]], float]:
    """Every run of the reproduction into ``out/runs``; (specs, outcomes in plan order, wall time s).
    A run a wall-clock limit ended is no evidence (rule 4): it is run once more (outcome["rerun"] True)."""
    specs = plan(overrides, gains, record, full=full, cycles=cycles)
    t0 = time.perf_counter()
    tasks = [s.task() for s in specs]
    outcomes = run_tasks(tasks, out / "runs", executor, on_result)
    outcomes = rerun_limit_ended(tasks, outcomes, out / "runs", executor, on_result)
    return specs, outcomes, time.perf_counter() - t0


def rerun_limit_ended(tasks: list[Task], outcomes: list[dict[str, Any]], runs: Path, executor: Backend,
                      on_result: Any = None) -> list[dict[str, Any]]:
    """The outcomes with every run a wall-clock limit ended (verdicts.ended_by_limit) run once more, its
    directory removed first; a rerun outcome carries ``rerun`` True."""
    import shutil

    limited = [i for i, o in enumerate(outcomes) if V.ended_by_limit(o.get("metrics"))]
    if not limited:
        return outcomes
    for i in limited:
        shutil.rmtree(runs / tasks[i].run_id, ignore_errors=True)
    again = run_tasks([tasks[i] for i in limited], runs, executor, on_result)
    outcomes = list(outcomes)
    for i, o in zip(limited, again):
        outcomes[i] = {**o, "rerun": True}
    return outcomes


def discard_unfinished(runs: Path) -> tuple[int, int]:
    """After an interrupted reproduction: remove the run directories that have no metrics.json (runs in
    flight when the workers were killed, half-written); returns (finished runs kept, unfinished removed).
    A reproduction cannot be resumed (its --out must be new), so a half-written run is of no use, and
    a reader that trusted it would read a run that never ended."""
    import shutil

    kept = removed = 0
    if not runs.is_dir():
        return 0, 0
    for d in sorted(runs.iterdir()):
        if not d.is_dir():
            continue
        if (d / "metrics.json").is_file():
            kept += 1
        else:
            shutil.rmtree(d, ignore_errors=True)
            removed += 1
    return kept, removed


def write_products(out: Path, specs: list[RunSpec], outcomes: list[dict[str, Any]], overrides: Mapping[str, Any],
                   elapsed: float, gains: Mapping[str, Gains] | None = None, full: bool = False,
                   cycles: int = LONG_CYCLES) -> str:
    """reproduce.rrd, figures, report.md and verdicts.json from finished runs; returns the console summary."""
    from tt3000.runner.execute.experiment import geometry
    from tt3000.runner.sim.plant import Plant

    gains = protocol_gains() if gains is None else gains
    geo = geometry(Plant(load_scenario("paper", dict(overrides))))
    results = {o["run_id"]: o for o in outcomes}
    write_recording(out / "reproduce.rrd", [s for s in specs if s.in_recording], results, geo)
    # the figures draw the short runs (the long runs and the rankings' are in the report's tables)
    names = figures.write_figures(out / "figures", {s.run_id: results[s.run_id] for s in specs if s.keep},
                                  compared=PAIR, variants=list(VARIANTS))
    figures_note = (f"figures/ (each a 300 dpi PNG and a PDF): {', '.join(names)}" if names else
                    "figures/ not written: matplotlib is missing; install it with `pip install 'tt3000-bench[plots]'`")
    metrics = {rid: r.get("metrics") for rid, r in results.items()}
    judged = judge_all(metrics, full)
    write_json(out / "verdicts.json", {"mode": "full" if full else "default", **verdicts_json(judged)})
    report, readme = build_report(specs, results, overrides, elapsed, figures_note, gains, judged, full, out / "runs",
                                  cycles)
    (out / "report.md").write_text(report, encoding="utf-8")
    (out / "readme_section.md").write_text(readme, encoding="utf-8")
    return verdict_summary(specs, results, judged)


def judge_all(metrics: Mapping[str, Any], full: bool = False) -> dict[str, list[V.Claim]]:
    """The claims judged under each condition (:data:`CONDITIONS`) and, on paper, for the hand-picked pair.
    ``full``: the steady-state criteria read the long runs (``<pair>__<scenario>-long``)."""
    suffix = LONG if full else ""
    return {
        "protocol": V.claims(metrics, variants=list(VARIANTS), payload_members=PAYLOAD_MEMBERS, pair=PAIR,
                             steady_suffix=suffix),
        "rigid": V.claims(metrics, variants=list(VARIANTS), payload_members=PAYLOAD_MEMBERS, pair=RIGID_PAIR,
                          steady_suffix=suffix),
        "realistic": V.claims(metrics, variants=[REALISTIC], payload_members=(), pair=PAIR, main=REALISTIC,
                              steady_suffix=suffix),
        "hand": V.claims(metrics, variants=["paper"], payload_members=(), pair=HAND_PAIR),
    }


def verdicts_json(judged: Mapping[str, list[V.Claim]]) -> dict[str, Any]:
    def crit(c: V.Criterion) -> dict[str, Any]:
        return {"metric": c.metric, "scenario": c.scenario, "significant": c.significant,
                "iafc": c.iafc, "slotine_li": c.slotine_li, "result": c.result}

    return {"margin": V.MARGIN, "tie_band": V.TIE, "energy_ratio": V.ENERGY_RATIO, "rules": list(V.RULES),
            **{k: [{"key": c.key, "claim": c.claim, "verdict": c.verdict, "note": c.note, "universal": c.universal,
                    "counterexamples": c.counterexamples, "ties": c.ties, "duplicates": c.duplicates,
                    "pairs": c.pairs, "energy": c.energy, "criteria": [crit(x) for x in c.criteria]} for c in cl]
               for k, cl in judged.items()}}


# ---------------------------------------------------------------------------------------------
# recording


def write_recording(path: Path, specs: list[RunSpec], results: Mapping[str, dict[str, Any]], geo: Mapping[str, float]) -> None:
    """reproduce.rrd from the runs' data: every run under runs/<run>/, each variant's reference once."""
    import rerun as rr

    from tt3000.runner.results.blueprints import reproduce_blueprint
    from tt3000.runner.results.recording import log_reference, log_run
    from tt3000.runner.sim.reference import reference

    rec = rr.RecordingStream("tt3000", recording_id="tt3000-reproduce")
    tmp = path.with_name(f".{path.name}.tmp")
    rec.save(tmp, default_blueprint=reproduce_blueprint([s.run_id for s in specs], [e.key for e in ENTRIES], list(VARIANTS),
                                                        reach=geo["l1"] + geo["l2"]))
    rec.send_recording_name("tt3000 reproduce")
    referenced: set[str] = set()
    for s in specs:
        res = results[s.run_id].get("result")
        if res is None or res.n_rows == 0:
            continue
        variant = s.run_id.rpartition("__")[2]
        if variant not in referenced:  # the reference of a variant is the same for all its runs
            full = load_scenario(s.scenario, s.overrides)
            t = np.arange(full.n_control) * full.control_dt
            log_reference(rec, t, reference(full, t)[0], f"reference/{variant}")
            referenced.add(variant)
        log_run(rec, res, geo, prefix=f"runs/{s.run_id}", label=s.run_id, compact=True)
    rec.flush()
    rec.disconnect()
    os.replace(tmp, path)




def torque_budget(payload: float = 2.0) -> str:
    """Friction, inertial and payload torques along the paper reference, from the nominal model (RMS, N m)."""
    from tt3000.runner.config.scenario import load_scenario
    from tt3000.runner.sim.plant import nominal_model
    from tt3000.runner.sim.reference import reference

    sc = load_scenario("paper")
    nom = nominal_model()
    heavy = nom.with_payload(payload)
    t = np.arange(0.0, 1.0 / sc.reference.frequency_hz, sc.control_dt)
    q, qd, qdd = reference(sc, t)
    fr = np.array([nom.friction.torque(v) for v in qd])
    inertial = np.array([nom.inverse_dynamics(a, b, c, friction=False) for a, b, c in zip(q, qd, qdd)])
    extra = np.array([heavy.inverse_dynamics(a, b, c, friction=False) for a, b, c in zip(q, qd, qdd)]) - inertial
    def rms(x):
        return (np.sqrt(np.mean(x**2, axis=0)))
    f, i, x = rms(fr), rms(inertial), rms(extra)
    dist = np.abs(np.array(sc.disturbance.amplitude, dtype=float)) / np.sqrt(2.0)
    return (f"- Torque budget along the paper reference (nominal model, RMS over one period, T1 / T2): friction "
            f"{f[0]:.1f} / {f[1]:.1f} N m, inertial and Coriolis {i[0]:.1f} / {i[1]:.1f} N m, the {payload:g} kg payload "
            f"{x[0]:.1f} / {x[1]:.1f} N m, the disturbance {dist[0]:.1f} / {dist[1]:.1f} N m: the payload is the "
            "smallest term, which is why it moves the tracking error least.")





# ---------------------------------------------------------------------------------------------
# report


def _m(results: Mapping[str, dict[str, Any]], run_id: str) -> dict[str, Any] | None:
    return (results.get(run_id) or {}).get("metrics")


def _pair(m: dict[str, Any] | None, key: str, any_status: bool = False) -> str:
    """T1 / T2 of a metric; a run that did not finish shows its status (``any_status``: its values so far)."""
    if not m:
        return "n/a"
    if m.get("status") != "ok" and not any_status:
        return _status(m)
    return " / ".join(fmt((m.get(j) or {}).get(key)) for j in ("t1", "t2"))


def _status(m: dict[str, Any] | None) -> str:
    if not m:
        return "not run"
    if m.get("status") == "diverged":
        return f"diverged at {fmt(m.get('diverged_at'))} s"
    return str(m.get("status"))


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header), *("| " + " | ".join(r) + " |" for r in rows), ""]


def _criteria_text(c: V.Claim) -> str:
    parts = []
    for k in c.criteria:
        nums = "; ".join(f"{j.upper()} IAFC {fmt(a)} vs Slotine-Li {fmt(b)}" for j, a, b in
                         zip(("t1", "t2"), k.iafc, k.slotine_li))
        parts.append(f"{k.text}: {nums} ({k.result})")
    return "<br>".join(parts)


def claims_table(claims: list[V.Claim]) -> list[str]:
    rows = []
    for c in claims:
        if c.universal:
            measured = (f"{len(c.counterexamples)} counterexample(s) in {c.pairs} distinct (scenario, joint) pairs "
                        f"of `rms_error_deg_last_period`: " + ("; ".join(c.counterexamples) or "none"))
            if c.ties:
                measured += f"<br>ties (within {V.TIE:.0%}): " + "; ".join(c.ties)
        else:
            measured = _criteria_text(c)
        if c.energy:
            measured += "<br>beside it, the control energy in the first second (N^2 m^2 s): " + "; ".join(
                f"{j.upper()} IAFC {fmt(e[0])} vs Slotine-Li {fmt(e[1])}" for j, e in zip(("t1", "t2"), c.energy))
        if c.duplicates:
            measured += "<br>counted once (identical metrics): " + "; ".join(c.duplicates)
        rows.append([c.claim, measured, f"**{c.verdict}**" + (f" ({c.note})" if c.note else "")])
    return _table(["claim of the study", "criteria and what was measured (T1, T2)", "verdict"], rows)


def protocol_section(gains: Mapping[str, Gains]) -> list[str]:
    lines = ["## The protocol: gains tuned on equal terms", ""]
    metas = {c: g.meta for c, g in gains.items()}
    any_meta = next((m for m in metas.values() if m), {})
    if any_meta:
        lines += [
            f"Every controller with gains gets the same `tt3000 tune` budget: {any_meta.get('budget')} candidate "
            f"parameter sets, method `{any_meta.get('method')}`, seed {any_meta.get('seed')}, objective "
            f"`{any_meta.get('objective')}` ({any_meta.get('cost')}).",
            f"Training set: {', '.join(f'`{s}`' for s in any_meta.get('train', []))}. None of them is `paper`, "
            "`suite-study` or a suite member that stands for a variant reported here: no verdict is read from a "
            "scenario the gains were tuned on.",
            "Regenerate the gains with `tt3000 tune --controller pd --controller computed_torque --controller "
            f"slotine_li --controller iafc --budget {any_meta.get('budget')} --seed {any_meta.get('seed')} --out "
            "runner/gains` (the training set and the objective are tune's defaults).", ""]
    rows = []
    for c in sorted(gains):
        g = gains[c]
        shown = ", ".join(f"{k} = {_value(v)}" for k, v in sorted(g.params.items())) or "(its defaults)"
        m = g.meta
        cost = f"{fmt(m.get('train_cost_default'))} -> {fmt(m.get('train_cost'))}" if m else "n/a"
        held = f"{fmt(m.get('test_cost_default'))} -> {fmt(m.get('test_cost'))}" if "test_cost" in m else "n/a"
        div = m.get("held_out_diverged")
        diverged = "n/a" if not div else "; ".join(
            f"{which}: {', '.join(f'`{s}`' for s in div[which]) or 'none'}" for which in ("default", "tuned"))
        rows.append([f"`{c}`", f"`{g.source}`", shown, cost, held, diverged])
    lines += _table(["controller", "gains file", "tuned parameters", "training cost, defaults -> tuned",
                     "held-out cost, defaults -> tuned", "held-out runs that diverged"], rows)
    lines += ["The held-out cost is the same objective on every suite member outside the training set; a run that "
              "diverges costs tune's penalty (1e6 and more), so one diverged member dominates the mean.", ""]
    fragile = []
    for c in sorted(gains):
        div = gains[c].meta.get("held_out_diverged") or {}
        new = sorted(set(div.get("tuned", [])) - set(div.get("default", [])))
        if new:
            fragile.append(f"`{c}` ({', '.join(f'`{s}`' for s in new)})")
    if fragile:
        lines += [f"Tuning traded robustness for the training cost: the tuned gains diverge on held-out members the "
                  f"defaults survive for {'; '.join(fragile)}. The verdicts below are read with the tuned gains all "
                  "the same, as the protocol says; the hand-picked gains are a secondary table.", ""]
    terms = {}
    for key in ("budget", "method", "seed", "objective", "train"):
        seen = {c: gains[c].meta.get(key) for c in sorted(gains)}
        if len({repr(v) for v in seen.values()}) > 1:
            terms[key] = seen
    if terms:
        lines += ["**Warning:** the gains files were not tuned on equal terms: "
                  + "; ".join(f"{key} " + ", ".join(f"`{c}` {_value(v) if v is not None else 'unknown'}"
                                                   for c, v in seen.items()) for key, seen in terms.items())
                  + ". The comparison below is not the protocol's.", ""]
    for c in sorted(gains):
        leak = trained_on_verdicts(gains[c].meta)
        if leak:
            lines += [f"**Warning:** the gains of `{c}` ({gains[c].source}) were tuned on "
                      f"{', '.join(f'`{s}`' for s in leak)}, which a verdict below reads: those verdicts are not "
                      "held-out.", ""]
    missing = sorted({e.controller for e in ENTRIES} - set(gains))
    if missing:
        lines += [f"No protocol gains for {', '.join(missing)}: those entries use the controller's own defaults.", ""]
    return lines


def _value(v: Any) -> str:
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return fmt(v) if isinstance(v, float) else str(v)


CLAIM_ORDER = ("transient", "steady-state", "torque", "mass-variation", "theorem-1")
SHORT_CLAIMS = {
    "transient": "IAFC improves the start-up transient",
    "steady-state": "IAFC reduces the steady-state error significantly",
    "torque": "IAFC reduces the control torque significantly (after the transient)",
    "mass-variation": "IAFC outperforms Slotine-Li under mass variation",
    "theorem-1": "Theorem 1: IAFC's steady-state error is always smaller",
}


def mode_text(full: bool, cycles: int, duration: float) -> str:
    if full:
        return (f"Mode: `--full`. The steady-state criteria (last-period and loaded error, Theorem 1) read the long runs "
                f"(`<label>__<scenario>-long`: {duration:g} s + {cycles} x {CYCLE_S:g} s with the pick-and-place cycle "
                "repeated, the last period at the same phase of the cycle as the short run's); the transient, torque and "
                "recovery criteria read the short runs.")
    return (f"Mode: default. Every criterion reads the {duration:g}-s runs, so the steady state is read before the "
            "adaptive controllers have stopped adapting (the long runs of `--full` show by how much it still moves); "
            "`tt3000 reproduce --full` judges "
            f"it after {cycles} more pick-and-place cycles and adds the rankings.")


def conditions_table(judged: Mapping[str, list[V.Claim]], realistic_ran: bool) -> list[str]:
    """The opening table: each claim's verdict under each condition."""
    rows = []
    for key in CLAIM_ORDER:
        row = [SHORT_CLAIMS[key]]
        for cond in CONDITIONS:
            c = next(x for x in judged[cond] if x.key == key)
            if cond == "realistic" and not realistic_ran:
                row.append("not run (no such suite member)")
            else:
                row.append(f"**{c.verdict}**" + (f" ({c.note})" if c.note else ""))
        rows.append(row)
    return _table(["claim of the study", *(CONDITIONS[c][0] for c in CONDITIONS)], rows)


def conditions_text(judged: Mapping[str, list[V.Claim]], realistic_ran: bool) -> list[str]:
    """Under which conditions each claim holds, in words computed from the verdicts."""
    out = []
    for key in CLAIM_ORDER:
        by: dict[str, list[str]] = {}
        for cond in CONDITIONS:
            if cond == "realistic" and not realistic_ran:
                continue
            c = next(x for x in judged[cond] if x.key == key)
            by.setdefault(c.verdict, []).append(CONDITIONS[cond][0])
        held = by.get("holds", [])
        where = (f"holds under {', '.join(held)} only" if held and len(held) < sum(map(len, by.values())) else
                 "holds under every condition measured" if held else "holds under no condition measured")
        rest = "; ".join(f"{v} under {', '.join(cs)}" for v, cs in by.items() if v != "holds")
        out.append(f"- {SHORT_CLAIMS[key]}: {where}" + (f" ({rest})" if rest else "") + ".")
    return out + [""]


def convergence_section(results: Mapping[str, dict[str, Any]], runs_dir: Path, cycles: int) -> list[str]:
    """--full: each long run's steady-state window against the short run's and the cycle before it."""
    from tt3000.runner.results.timeseries import read_timeseries

    rows = []
    for key in dict.fromkeys([*PAIR, *RIGID_PAIR]):
        for sc in [*VARIANTS, *PAYLOAD_MEMBERS, REALISTIC]:
            short, long = _m(results, f"{key}__{sc}"), _m(results, f"{key}__{sc}{LONG}")
            if long is None:
                continue
            prev = ["n/a", "n/a"]
            drift = ["n/a", "n/a"]
            if long.get("status") == "ok":
                try:
                    ts = read_timeseries(runs_dir / f"{key}__{sc}{LONG}")
                    t = ts["t"]
                    end = float(t[-1]) + float(t[1] - t[0])
                    w = (t >= end - 1.0 - CYCLE_S - 1e-9) & (t < end - CYCLE_S - 1e-9)
                    for i, j in enumerate(("t1", "t2")):
                        e = np.degrees(ts[f"qref_{j}"] - ts[f"q_{j}"])[w]
                        before = float(np.sqrt(np.mean(e * e))) if e.size else math.nan
                        now = V.value(long, j, "rms_error_deg_last_period")
                        prev[i] = fmt(before)
                        if now is not None and math.isfinite(before) and now > 0:
                            drift[i] = f"{100.0 * (before - now) / now:+.0f} %"
                except (OSError, KeyError, ValueError, IndexError):
                    pass
            rows.append([f"`{key}`", sc, _pair(short, "rms_error_deg_last_period"), " / ".join(prev),
                         _pair(long, "rms_error_deg_last_period"), " / ".join(drift)])
    return ["## The steady state after convergence", "",
            f"Each long run repeats the pick-and-place cycle ({CYCLE_S:g} s) {cycles} times after the short run's end. "
            "Last-period RMS error (deg, T1 / T2): in the short run, one cycle before the long run's end, and at its end "
            "(what the verdicts read), and how much larger the error was one cycle earlier. A controller still improving "
            "has a positive change; a verdict read at the end can only widen in the favour of the controller that is "
            "still improving if it is already ahead. With the disturbance at sqrt(2) Hz (off-frequency) the last period "
            "meets another phase of the disturbance in every cycle, so its change there is that phase, not adaptation.",
            ""] + _table(
        ["run", "scenario", "short run", "one cycle before the end", "end of the long run", "change over the last cycle"],
        rows)


def ranking_rows(metrics: Mapping[str, Any], controllers: list[str], cases: list[str]) -> list[dict[str, str]]:
    """Leaderboard rows (the index's text cells) of every controller's run on every case; runs a wall-clock
    limit ended are left out (no evidence: they rank as missing)."""
    from tt3000.runner.studies.leaderboard import metric_info

    info = metric_info()
    rows = []

    def text(v: Any) -> str:
        if v is None:
            return ""
        return "inf" if v == "inf" or (isinstance(v, float) and math.isinf(v)) else repr(float(v))

    for c in controllers:
        for case in cases:
            m = metrics.get(f"{c}__{case}")
            if not m or V.ended_by_limit(m):
                continue
            row = {"entry": c, "case": case, "replicate": "0", "status": str(m.get("status")),
                   "group": case_group(case), "suite_version": str(m.get("suite_version") or "")}
            for j in JOINTS:
                jm = m.get(j) or {}
                for k in info:
                    if k == "recovery_time_s_max":
                        rec = jm.get("recovery_time_s") or []
                        v: Any = (math.inf if any(r is None for r in rec) else max(rec)) if rec else None
                    else:
                        v = jm.get(k)
                    row[f"{j}.{k}"] = text(v)
            rows.append(row)
    return rows


def ranking_section(metrics: Mapping[str, Any], title: str, intro: str, cases: list[str]) -> list[str]:
    """A leaderboard (tt3000 leaderboard's rules: mean rank over the cases, robustness shares) of every ranked
    controller over ``cases``."""
    from tt3000.runner.studies import leaderboard as LB

    lines = [f"## {title}", "", intro, ""]
    rows = ranking_rows(metrics, ranked_controllers(), cases)
    if not rows or not cases:
        return lines + ["No runs to rank (no such cases in this installation).", ""]
    board = LB.build(rows, metrics=list(LB.HEADLINE))
    body = "\n".join([LB.summary_markdown(board), "", LB.robustness_markdown(board), "",
                      LB.metric_markdown(board, "rms_error_deg_last_period")])
    body = re.sub(r"^(#+) ", r"#\1 ", body, flags=re.M)  # its sections one level down
    return lines + [body, "",
                    "One run per (controller, case): these scenarios draw no random numbers, so replicates would repeat "
                    "it bit for bit and the leaderboard's confidence interval (Student's t over replicates) is not "
                    "defined; the cells show the value alone. Ranks are averaged over the cases, ties share a rank, a run "
                    "that did not finish ranks last (docs/leaderboard.md).", ""]


def build_report(specs: list[RunSpec], results: Mapping[str, dict[str, Any]], overrides: Mapping[str, Any],
                 elapsed: float, figures_note: str, gains: Mapping[str, Gains],
                 judged: Mapping[str, list[V.Claim]], full: bool = False, runs_dir: Path | None = None,
                 cycles: int = LONG_CYCLES) -> tuple[str, str]:
    """report.md and the README's section "What the reproduction shows" (its opening and findings)."""
    from tt3000.runner.execute.experiment import versions

    sc = load_scenario("paper", dict(overrides))
    realistic_ran = any(s.run_id == f"iafc__{REALISTIC}" for s in specs)
    short = [s for s in specs if not s.run_id.endswith(LONG)]
    opening = [mode_text(full, cycles, sc.duration), "", *conditions_table(judged, realistic_ran),
               "Conditions: " + "; ".join(f"**{t}**: {d}" for t, _p, d in CONDITIONS.values()) + ".", "",
               "Under which conditions each claim holds:", "", *conditions_text(judged, realistic_ran)]
    lines = ["# tt3000 reproduce: the study redone in MuJoCo", "",
             (f"{len(specs)} runs ({len(short)} of {sc.duration:g} s simulated each, {len(specs) - len(short)} long ones "
              f"of {sc.duration + cycles * CYCLE_S:g} s)" if full else f"{len(specs)} runs of {sc.duration:g} s simulated each")
             + f", in {elapsed:.0f} s of wall time. Versions: {json.dumps(versions())}.", ""]
    lines += opening
    if not realistic_ran:
        lines += [f"**The realistic plant was not run:** this installation has no suite member `{REALISTIC}` (it comes "
                  "with suite 2.0); that condition's column is not measured.", ""]
    rerun = [o for o in results.values() if o.get("rerun")]
    limited = [rid for rid, o in results.items() if V.ended_by_limit(o.get("metrics"))]
    if rerun or limited:
        lines += [f"{len(rerun)} run(s) ended by a wall-clock limit were run again"
                  + (f"; still ended by a limit, not measured: {', '.join(f'`{r}`' for r in limited)}" if limited else "")
                  + ".", ""]
    if overrides:
        lines += [f"Scenario overrides for every run: `{json.dumps(dict(overrides))}`.", ""]
    lines += protocol_section(gains)
    lines += ["## The rules of the verdicts", ""] + [f"{i}. {r}" for i, r in enumerate(V.RULES, 1)] + [""]
    lines += ["## Claims of the study against what was measured", "",
              "IAFC and Slotine-Li with the protocol's gains (runs `iafc__*`, `slotine_li__*`); the claims on the "
              "study's scenario are read from `paper`, Theorem 1 from every variant and payload member.", ""]
    lines += claims_table(judged["protocol"])
    lines += ["## The same claims with Slotine-Li's textbook regressor", "",
              "Slotine-Li with the rigid-body regressor only (runs `slotine_li-rigid__*`): friction and the "
              "disturbance are no longer in its model's span.", ""]
    lines += claims_table(judged["rigid"])
    lines += [f"## The same claims on the realistic plant (`{REALISTIC}`)", ""]
    lines += claims_table(judged["realistic"]) if realistic_ran else ["Not run: no such suite member here.", ""]
    if full and runs_dir is not None:
        lines += convergence_section(results, runs_dir, cycles)
    metrics = {rid: r.get("metrics") for rid, r in results.items()}
    if full:
        cases = [c for c, _s, _o in ranking_cases(overrides)]
        unmodelled = [c for c in cases if case_group(c) == "unmodelled"]
        lines += ranking_section(metrics, "Where model-free adaptation pays", (
            f"Every controller with gains in runner/gains (protocol gains) on the `unmodelled` group (members "
            f"`{UNMODELLED_PREFIX}*`: effects that no controller's model holds), ranked by the leaderboard's rules. "
            "Model-free adaptation (IAFC) pays where it places above the structured controllers (computed torque, "
            "Slotine-Li)."), unmodelled)
        lines += ranking_section(metrics, "Ranking of every controller", (
            "Every controller with gains on every case of the reproduction: the study's scenario and its variants "
            "(criterion `study`), the payload members (`payload`) and the unmodelled group (`unmodelled`), with the "
            "leaderboard's rules."), cases)
    else:
        lines += ["## Where model-free adaptation pays; ranking of every controller", "",
                  "Not in this mode: `tt3000 reproduce --full` ranks every controller with gains on the unmodelled group "
                  "and on every case, by the leaderboard's rules.", ""]
    lines += printed_section(results)
    lines += supervisor_section(results, specs)
    lines += startup_section(results)
    lines += torque_limited_section(results)
    lines += findings(results)
    lines += ["## Secondary: the hand-picked gains", "",
              "The controllers' own defaults, chosen by hand on `paper` before the protocol existed (so tuned on the "
              "scenario the verdicts are read from): shown for comparison only; the verdicts above do not use them.", ""]
    rows = [[e, _status(_m(results, f"{e}__paper")), _pair(_m(results, f"{e}__paper"), "rms_error_deg_last_period"),
             _pair(_m(results, f"{e}__paper"), "rms_torque_after_transient"),
             _pair(_m(results, f"{e}__paper"), "max_torque_after_transient")]
            for e in ("iafc-hand", "slotine_li-hand", "iafc", "slotine_li")]
    lines += _table(["run (paper)", "status", "last-period RMS error (deg)", "RMS torque after 1 s (N m)",
                     "peak torque after 1 s (N m)"], rows)
    lines += claims_table([c for c in judged["hand"] if not c.universal and c.key != "mass-variation"])
    lines += ["## Metrics per configuration and scenario", ""]
    scenarios = [(v, d) for v, (d, _o) in VARIANTS.items()] + [(m, f"suite member {m}") for m in PAYLOAD_MEMBERS]
    for s in specs:  # the realistic plant, the unmodelled group, the long runs: in plan order
        variant = s.run_id.partition("__")[2]
        if variant not in {v for v, _d in scenarios}:
            base = variant[:-len(LONG)] if variant.endswith(LONG) else variant
            desc = f"{'paper, ' + base if base in VARIANTS else 'suite member ' + base}" + (
                f", long: {cycles} pick-and-place cycles more" if variant.endswith(LONG) else "")
            scenarios.append((variant, desc))
    for variant, desc in scenarios:
        runs = [s for s in specs if s.run_id.endswith(f"__{variant}")]
        if not runs:
            continue
        lines += [f"### {variant}: {desc}", ""]
        rows = []
        for s in runs:
            m = _m(results, s.run_id)
            rows.append([s.run_id.rpartition("__")[0], _status(m), _pair(m, "rms_error_deg_after_transient"),
                         _pair(m, "rms_error_deg_last_period"), _pair(m, "rms_error_deg_loaded"),
                         _pair(m, "rms_torque", True), _pair(m, "max_torque_startup", True),
                         _pair(m, "max_torque_after_transient")])
        lines += _table(["run", "status", "RMS error after 1 s (deg)", "last-period RMS (deg)", "loaded RMS (deg)",
                         "RMS torque (N m)", "peak torque < 0.2 s", "peak torque after 1 s"], rows)
    lines += ["Every number above is read from `runs/<run>/metrics.json` (T1 / T2); errors e = q_ref - q in "
              "degrees; 'last period' is the RMS over the last period of the reference (the steady state), 'loaded' "
              "the same over the last period of the last long payload segment (paper: 7.5 to 8.5 s, carrying 2 kg).", ""]
    lines += ["## Model errata and assumptions", "",
              "1. Eq. 4.2's inertia matrix is not physical (a2 (a1 - a2) < a3^2; indefinite for |q2| < 25.4 deg). "
              "The plant is the nearest physically consistent fit (models/README.md). The controllers are given eq. 4.2 "
              "as printed as their nominal model (compare computed_torque with computed_torque-min_eig, whose M_hat "
              "eigenvalues are floored at 0.03 kg m^2).",
              "2. The study's mass profile (its Figure 4.2) is missing. Assumed: 2 kg picked at t = 2 s (arm at home), "
              "placed at 4.5 s, picked at 6 s, placed at 8.5 s (runner/scenarios/paper.toml).",
              "3. The study's error dynamics print A with rows [Kp Kv]; a stable A needs [-Kp -Kv] (used here).",
              "4. Theorem 1 does not follow from its lemmas; it is tested above on equal terms, not assumed.",
              "5. The disturbance tau_d = 100 sin(2 pi t) N m is applied to both joints (the study does not say which).",
              "6. No sample rate is given in the study: control runs at 1 kHz with zero-order hold, physics (RK4) at 1 kHz.",
              f"7. The torque-limited variant's {TORQUE_LIMIT:g} N m per joint is an assumption (no datasheet of the "
              "TT-3000's drives was available): above the 100 N m disturbance plus the friction along the reference, so "
              "it measures more than saturation.",
              "", "## Files", "",
              "- `reproduce.rrd`: the runs of the variants (entity tree `runs/<run>/`, each variant's desired positions once "
              "under `reference/<variant>`), with a blueprint like Figures 4.3-4.8: `tt3000 replay reproduce.rrd --web`.",
              f"- {figures_note}",
              "- `verdicts.json`: the verdicts and every number they rest on.",
              "- `runs/<run>/`: config.json, timeseries.parquet, metrics.json of each run.",
              "- `readme_section.md`: the opening of this report and its findings, as README.md's \"What the "
              "reproduction shows\" (`python benchmarks/regenerate_readme.py` puts it there).", ""]
    readme = [*opening, "What separates the causes (from the same report):", "", *finding_bullets(results), ""]
    return "\n".join(lines), "\n".join(readme)


def printed_section(results: Mapping[str, dict[str, Any]]) -> list[str]:
    rows = []
    for key in ("iafc-printed", "iafc-printed-unsupervised", "iafc-paper-gains", "iafc-hand", "iafc"):
        m = _m(results, f"{key}__paper")
        duty = fmt(m.get("supervisor_duty")) if m else "n/a"
        rows.append([f"`{key}`", _status(m), duty, _pair(m, "rms_error_deg_last_period"),
                     _pair(m, "max_torque_startup", any_status=True)])
    return ["## The study's controller as printed", "",
            "`iafc-printed` is IAFC exactly as printed: gamma = alpha = 5 and the per-joint sign supervisor of eq. A.3 "
            "(uncapped); `iafc-printed-unsupervised` the same without a supervisor; `iafc-paper-gains` the printed "
            "gains with this project's vector supervisor. Sampled at 1 kHz, the printed supervisor's bound asks for "
            "1.6e5 N m in the first period and drives the arm out of its range at once; without it the printed gains "
            "learn too slowly to hold the disturbance and the run diverges within a second. These are results, not "
            "faults of the runner.", ""] + _table(
        ["run (paper)", "status", "supervisor duty", "last-period RMS error (deg)", "peak torque < 0.2 s (N m)"], rows)


def supervisor_section(results: Mapping[str, dict[str, Any]], specs: list[RunSpec]) -> list[str]:
    rows = []
    for s in specs:
        if s.controller != "iafc":
            continue
        m = _m(results, s.run_id)
        rows.append([f"`{s.run_id}`", _status(m), fmt(m.get("supervisor_duty")) if m else "n/a"])
    return ["## Supervisor duty of every IAFC run", "",
            "The share of control periods with the supervisory control on (V_e > V_bar).", ""] + _table(
        ["run", "status", "supervisor duty"], rows)


def startup_section(results: Mapping[str, dict[str, Any]]) -> list[str]:
    rows = []
    for key in ("iafc", "slotine_li", "computed_torque", "pd"):
        m = _m(results, f"{key}__paper")
        rows.append([f"`{key}`", _pair(m, "max_torque_startup", True), _pair(m, "max_torque_after_startup", True),
                     _pair(m, "max_torque_after_transient")])
    settle = []
    for key in ("iafc", "slotine_li", "computed_torque", "pd"):
        m = _m(results, f"{key}__paper")
        settle.append([f"`{key}`", _pair(m, "rms_error_deg_transient"), _pair(m, "control_energy_transient"),
                       _pair(m, "startup_settling_time_s"), _pair(m, "switch_settling_time_max_s"),
                       _pair(m, "settling_time_s")])
    lines = ["## Start-up and payload recovery apart", "",
             "The start-up transient is judged on its own: RMS error and control energy (integral of tau^2, N^2 m^2 s) "
             "in the first second, and the time from which the error stays within 1 deg until the first payload "
             "switch ('never': not by then). Each payload switch is judged on its own segment: the worst time after a "
             "switch until the error stays within 1 deg to the next switch. The last column is the old settling time "
             "(last exit from 1 deg over the whole run): with payload switches it measures the recovery from the last "
             "switch, so no verdict reads it.", ""]
    lines += _table(["run (paper)", "RMS error < 1 s (deg)", "control energy < 1 s", "start-up settling (s)",
                     "worst switch settling (s)", "last exit from 1 deg (s)"], settle)
    return lines + ["## Start-up torque", "",
            "The study starts with an error of 0.5 and 1 rad. Peak applied torque in the first 0.2 s, after it, and after "
            "the 1 s transient (T1 / T2, N m); the torque verdict reads the last. IAFC's start-up swing is its laws' own: "
            "integrated in continuous time on the same plant they give the same peaks (`python "
            "benchmarks/iafc_continuous.py`; docs/iafc.md explains the mechanism).", ""] + _table(
        ["run (paper)", "peak < 0.2 s", "peak >= 0.2 s", "peak after 1 s"], rows)


def torque_limited_section(results: Mapping[str, dict[str, Any]]) -> list[str]:
    rows = []
    for key in ("iafc", "slotine_li", "computed_torque", "pd"):
        m, base = _m(results, f"{key}__torque-limited"), _m(results, f"{key}__paper")
        rows.append([f"`{key}`", _status(m), _pair(m, "rms_error_deg_last_period"), _pair(base, "rms_error_deg_last_period"),
                     _pair(m, "max_torque_commanded", True)])
    return [f"## With the drives limited to {TORQUE_LIMIT:g} N m", "",
            "How each controller fares when its commands saturate (the limit is an assumption, see erratum 7).", ""] + _table(
        ["run", "status", "last-period RMS error (deg)", "the same without the limit", "peak command (N m)"], rows)


def findings(results: Mapping[str, dict[str, Any]]) -> list[str]:
    """What separates the causes: the variants side by side, and what the numbers say, computed."""
    main = [e.key for e in ENTRIES if e.where == "variants"]
    lines = ["## What the runs show", "",
             "RMS error after the first second (deg, T1 / T2) in each variant: the payload and the disturbance "
             "switched on and off separately, the disturbance moved off the reference's frequency, the drives limited.", ""]
    lines += _table(["run", *VARIANTS], [[k, *(_pair(_m(results, f"{k}__{v}"), "rms_error_deg_after_transient")
                                              for v in VARIANTS)] for k in main])
    return lines + finding_bullets(results) + [""]


def finding_bullets(results: Mapping[str, dict[str, Any]]) -> list[str]:
    """What the numbers say, computed (report.md's "What the runs show" and the README's section)."""
    def after(key: str, variant: str) -> list[float | None]:
        m = _m(results, f"{key}__{variant}")
        return [V.value(m, j, "rms_error_deg_after_transient") for j in ("t1", "t2")]

    bullets = []
    for key, name in (("slotine_li", "Slotine-Li"), ("iafc", "IAFC")):
        paper = after(key, "paper")
        pay = [None if x is None or y is None else x - y for x, y in zip(paper, after(key, "no-payload"))]
        dist = [None if x is None or y is None else x - y for x, y in zip(paper, after(key, "no-disturbance"))]
        bullets.append(f"- {name}: the payload changes add {fmt(pay[0])} / {fmt(pay[1])} deg of RMS error, the disturbance "
                       f"{fmt(dist[0])} / {fmt(dist[1])} deg (T1 / T2; paper minus the variant without it).")
    ip, nn = _m(results, "iafc__paper"), _m(results, "iafc-prior-none__paper")
    if ip and nn and ip.get("status") == nn.get("status") == "ok":
        a = [V.value(ip, j, "rms_error_deg_last_period") for j in ("t1", "t2")]
        b = [V.value(nn, j, "rms_error_deg_last_period") for j in ("t1", "t2")]
        verdict = "helps" if all(x < y for x, y in zip(a, b)) else ("hurts" if all(x > y for x, y in zip(a, b)) else "is mixed")
        bullets.append(f"- IAFC's linguistic prior (eq. 4.2 at the rule centres) against a zero-knowledge start, steady state "
                       f"on paper: {fmt(a[0])} / {fmt(a[1])} against {fmt(b[0])} / {fmt(b[1])} deg: the prior {verdict} "
                       "(the study says it helps).")
    sl = (results.get("slotine_li__paper") or {}).get("result")
    if sl is not None and sl.n_rows and "a_hat/fv_plus_t1" in sl.telemetry:
        fv = [float(sl.telemetry[f"a_hat/fv_plus_t{j}"][-1]) for j in (1, 2)]
        bullets.append(f"- On the periodic orbit the disturbance 100 sin(2 pi t) is in phase with the desired velocity: it "
                       f"looks like negative viscous friction, and Slotine-Li's viscous estimates absorb it (f_v+ ends at "
                       f"{fv[0]:.1f} and {fv[1]:.1f} N m s/rad for T1 and T2, identified +10.95 and +8.59). A disturbance at "
                       "another frequency cannot be absorbed this way (variant off-frequency).")
    off_i, off_s = after("iafc", "off-frequency"), after("slotine_li", "off-frequency")
    if None not in off_i + off_s:
        who = ("IAFC" if all(a < b for a, b in zip(off_i, off_s)) else
               "Slotine-Li" if all(a > b for a, b in zip(off_i, off_s)) else "neither controller on both joints")
        bullets.append(f"- With the disturbance off the reference's frequency (sqrt(2) Hz): IAFC {fmt(off_i[0])} / "
                       f"{fmt(off_i[1])} deg, Slotine-Li {fmt(off_s[0])} / {fmt(off_s[1])} deg after the transient; {who} "
                       "tracks better there.")
    rig, sl = _m(results, "slotine_li-rigid__paper"), _m(results, "slotine_li__paper")
    if rig and sl and rig.get("status") == sl.get("status") == "ok":
        r = [V.value(rig, j, "rms_error_deg_last_period") for j in JOINTS]
        x = [V.value(sl, j, "rms_error_deg_last_period") for j in JOINTS]
        bullets.append(f"- Slotine-Li's accuracy on `paper` rests on its regressor holding the plant's friction: with the "
                       f"textbook rigid-body regressor its last-period error is {fmt(r[0])} / {fmt(r[1])} deg, against "
                       f"{fmt(x[0])} / {fmt(x[1])} deg with the exact one (`regressor = \"rigid\"`, runs "
                       "`slotine_li-rigid__*`).")
    bullets.append(torque_budget())
    return bullets


def verdict_summary(specs: list[RunSpec], results: Mapping[str, dict[str, Any]], judged: Mapping[str, list[V.Claim]]) -> str:
    lines = ["claim verdicts (IAFC vs Slotine-Li, protocol gains):"]
    for c in judged["protocol"]:
        lines.append(f"  {c.verdict:>14}  {c.claim}" + (f" [{c.note}]" if c.note else ""))
    bad = [f"{s.run_id} ({_status(_m(results, s.run_id))})" for s in specs if (_m(results, s.run_id) or {}).get("status") != "ok"]
    if bad:
        lines.append(f"runs not ok: {', '.join(bad)}")
    return "\n".join(lines)
