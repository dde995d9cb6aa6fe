"""``tt3000 tune``: equal-budget gain tuning on training scenarios, evaluated on held-out ones.

Searches the parameters a controller declares (``Param.tune``) with the same budget for every
controller (:func:`search`: an evolution strategy or a Latin hypercube), scores candidates through
the one executor (:class:`Evaluator`) and writes the tuned-gains file and a report
(:func:`tune_one`).  The protocol, the budget, the cost, the methods and the file formats are
documented in docs/tune.md.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tt3000.runner.config.errors import InputError, OutputError
from tt3000.runner.config.files import atomic_write_text, canonical, check_out_dir, jsonable
from tt3000.runner.config.params import write_params_file
from tt3000.runner.config.registry import resolve
from tt3000.runner.config.scenario import SUITE_VERSION
from tt3000.runner.config.suite import expand, names
from tt3000.runner.execute.executor import Backend
from tt3000.runner.execute.task import Task
from tt3000.runner.results.metrics import JOINT_METRICS
from tt3000.runner.sim.limits import Stopped, bounded
from tt3000.runner.studies.sweep import SweepEntry, SweepSpec, plan, slug

METHODS = ("es", "random")
#: The priced objective: what a user pays for, per joint, in units of (metric / price), summed.
PRICES = {"rms_error_deg_after_transient": 0.1, "rms_torque": 100.0, "max_torque_after_transient": 500.0}
PRICED = "priced"
DEFAULT_OBJECTIVE = PRICED
#: The tuning protocol's training set (docs/tune.md): a member of each group that stresses the model
#: (payload, disturbance, friction, inertia mismatch, noise, delay, rate), the hardest one where a
#: controller can lose stability (both inertia directions that matter, the high noise, the 5-period
#: delay, 250 Hz control): a diverged run costs the penalty, so the tuned gains hold those members.
#: None of them is `paper`, `suite-study` or a member that stands for a variant of `tt3000 reproduce`
#: or that a verdict reads (REPRODUCTION_MEMBERS).
DEFAULT_TRAIN = ("suite-payload-1kg", "suite-disturbance-150pct", "suite-friction-plus25",
                 "suite-mismatch-link2-mass-plus30", "suite-mismatch-armature-plus30", "suite-noise-high",
                 "suite-delay-5", "suite-rate-250hz")
#: Members that stand for the reproduction's variants or that its verdicts read: never trained on
#: (tt3000 reproduce's report warns when a gains file was tuned on one).
REPRODUCTION_MEMBERS = ("paper", "suite-study", "suite-nominal", "suite-payload-500g", "suite-payload-2kg",
                        "suite-payload-2kg-offset", "suite-disturbance-100pct", "suite-disturbance-incommensurate",
                        "suite-saturation-60nm", "suite-saturation-50nm")
PENALTY = 1e6


# ---------------------------------------------------------------------------------------------
# Search space


@dataclass(frozen=True)
class Dim:
    """One searched coordinate: parameter name, joint index (None: the whole parameter), range."""

    name: str
    joint: int | None
    low: float
    high: float
    log: bool
    integer: bool

    @property
    def label(self) -> str:
        return self.name if self.joint is None else f"{self.name}[{self.joint}]"

    def value(self, u: float) -> float:
        u = min(max(float(u), 0.0), 1.0)
        x = self.low * (self.high / self.low) ** u if self.log else self.low + u * (self.high - self.low)
        return float(round(x)) if self.integer else float(x)

    def unit(self, x: float) -> float:
        x = float(x)
        if self.log:
            return (math.log(max(x, 1e-300)) - math.log(self.low)) / (math.log(self.high) - math.log(self.low))
        return (x - self.low) / (self.high - self.low)


def search_space(controller: str, only: list[str] | None = None, per_joint: bool = False, n_joints: int = 2) -> tuple[list[Dim], dict[str, Any]]:
    """The dimensions a controller declares for tuning, and its declared defaults."""
    try:  # the plug-in's module is imported in this process: under the load allowance (docs/limits.md)
        cls, _origin = bounded(f"controller {controller!r}: its import", resolve, controller)
    except Stopped as exc:
        raise InputError(f"{exc.message}; nothing was tuned") from None
    declared = cls.declared_params() if hasattr(cls, "declared_params") else dict(getattr(cls, "params", {}) or {})
    tunable = {k: p for k, p in declared.items() if getattr(p, "tune", None) is not None}
    if not tunable:
        raise InputError(f"controller '{controller}' declares no tunable parameters (Param(..., tune=(low, high)))")
    if only:
        bad = [k for k in only if k not in tunable]
        if bad:
            raise InputError(f"--tune-params: '{bad[0]}' is not a tunable parameter of '{controller}'; "
                             f"tunable: {', '.join(sorted(tunable))}")
        tunable = {k: tunable[k] for k in only}
    dims = []
    for k, p in tunable.items():
        if p.kind not in ("float", "int", "vector"):
            raise InputError(f"controller '{controller}': parameter '{k}' of kind {p.kind!r} cannot be tuned")
        lo, hi = (float(v) for v in p.tune)
        if p.low is not None:
            lo = max(lo, float(p.low))
        if p.high is not None:
            hi = min(hi, float(p.high))
        if not (math.isfinite(lo) and math.isfinite(hi) and hi > lo):
            raise InputError(f"controller '{controller}': parameter '{k}' has an empty tune range {p.tune!r}")
        log = lo > 0
        joints: list[int | None] = list(range(n_joints)) if (per_joint and p.kind == "vector") else [None]
        dims += [Dim(k, j, lo, hi, log, p.kind == "int") for j in joints]
    defaults = {k: p.default for k, p in declared.items()}
    return dims, defaults


def params_of(dims: list[Dim], u: np.ndarray) -> dict[str, Any]:
    """Controller parameters of a point u in [0, 1]^d."""
    out: dict[str, Any] = {}
    for d, ui in zip(dims, u):
        v = d.value(ui)
        if d.joint is None:
            out[d.name] = int(v) if d.integer else v
        else:
            out.setdefault(d.name, [0.0] * (max(x.joint for x in dims if x.name == d.name) + 1))
            out[d.name][d.joint] = v
    return out


def unit_of(dims: list[Dim], defaults: dict[str, Any]) -> np.ndarray:
    """The defaults as a point of [0, 1]^d (clipped)."""
    u = []
    for d in dims:
        v = defaults.get(d.name)
        if isinstance(v, (list, tuple)):
            v = v[d.joint or 0] if len(v) > (d.joint or 0) else v[0]
        u.append(d.unit(float(v)) if isinstance(v, (int, float)) and not isinstance(v, bool) else 0.5)
    return np.clip(np.array(u, dtype=float), 0.0, 1.0)


def _mirror(u: np.ndarray) -> np.ndarray:
    u = np.mod(u, 2.0)
    return np.where(u > 1.0, 2.0 - u, u)


def latin_hypercube(n: int, d: int, rng: np.random.Generator) -> np.ndarray:
    """n points in [0, 1]^d, one in each of n strata per coordinate."""
    out = np.empty((n, d))
    for j in range(d):
        out[:, j] = (rng.permutation(n) + rng.random(n)) / n
    return out


# ---------------------------------------------------------------------------------------------
# Evaluation


def run_cost(metrics: dict[str, Any] | None, objective: str, duration: float) -> float:
    """Cost of one run (docs/tune.md, "The objective and the cost")."""
    if not metrics or metrics.get("status") != "ok":
        t_end = float((metrics or {}).get("t_end") or 0.0)
        return PENALTY * (2.0 - min(t_end / duration, 1.0)) if duration > 0 else 2.0 * PENALTY
    keys = PRICES if objective == PRICED else {objective: 1.0}
    total = []
    for j in ("t1", "t2"):
        jm = metrics.get(j) or {}
        vals = [jm.get(k) for k in keys]
        if any(not isinstance(v, (int, float)) or not math.isfinite(v) for v in vals):
            return 2.0 * PENALTY
        total.append(sum(v / price for v, price in zip(vals, keys.values())))
    return float(np.mean(total))


class Evaluator:
    """Evaluates parameter sets of one controller on a scenario list through a sweep backend (memoised)."""

    def __init__(self, controller: str, fixed: dict[str, Any], overrides: dict[str, Any], seeds: list[int],
                 master_seed: int, objective: str, backend: Any) -> None:
        self.controller, self.fixed, self.overrides = controller, dict(fixed), dict(overrides)
        self.seeds, self.master_seed, self.objective, self.backend = seeds, master_seed, objective, backend
        self.cache: dict[str, dict[str, Any]] = {}
        self.runs = 0

    def tasks(self, params: dict[str, Any], scenarios: list[str]) -> list[Task]:
        spec = SweepSpec([SweepEntry(self.controller, self.controller, {**self.fixed, **params})], scenarios,
                         self.seeds, self.master_seed, "derived", self.overrides)
        return plan(spec)

    def costs(self, candidates: list[dict[str, Any]], scenarios: list[str]) -> list[tuple[float, dict[str, float]]]:
        """Per candidate: (mean cost, cost per scenario averaged over replicates)."""
        per = [self.tasks(c, scenarios) for c in candidates]
        todo: dict[str, Task] = {}
        for ts in per:
            for t in ts:
                if t.run_id not in self.cache:
                    todo[t.run_id] = t
        if todo:
            for res in self.backend.results(list(todo.values()), None):
                self.cache[res["run_id"]] = res.get("metrics") or {"status": "failed", "message": res.get("message")}
            self.runs += len(todo)
        out = []
        for ts in per:
            by_scen: dict[str, list[float]] = {}
            for t in ts:
                c = run_cost(self.cache[t.run_id], self.objective, float(t.scenario["duration"]))
                by_scen.setdefault(t.study["case"], []).append(c)
            scen = {k: float(np.mean(v)) for k, v in by_scen.items()}
            out.append((float(np.mean([c for v in by_scen.values() for c in v])), scen))
        return out


# ---------------------------------------------------------------------------------------------
# Search


@dataclass
class Candidate:
    index: int
    params: dict[str, Any]
    cost: float
    per_scenario: dict[str, float]
    generation: int


def search(method: str, dims: list[Dim], defaults: dict[str, Any], budget: int, seed: int,
           evaluate: Callable[[list[dict[str, Any]]], list[tuple[float, dict[str, float]]]],
           report: Callable[[list[Candidate]], None] | None = None) -> list[Candidate]:
    """Evaluate exactly ``budget`` candidates (the first is the defaults, params {}); return them all."""
    rng = np.random.default_rng(seed)
    d = len(dims)
    history: list[Candidate] = []

    def run(batch: list[dict[str, Any]], gen: int) -> None:
        for p, (c, per) in zip(batch, evaluate(batch)):
            history.append(Candidate(len(history), p, c, per, gen))
        if report is not None:
            report(history)

    u0 = unit_of(dims, defaults)
    if method == "random":
        batch: list[dict[str, Any]] = [{}]
        if budget > 1:
            batch += [params_of(dims, u) for u in latin_hypercube(budget - 1, d, rng)]
        run(batch, 0)
        return history
    if method != "es":
        raise InputError(f"--method {method!r}: expected one of {', '.join(METHODS)}")
    lam = 4 + int(math.floor(3.0 * math.log(max(d, 1))))
    mu = max(1, lam // 2)
    weights = np.log(mu + 0.5) - np.log(np.arange(1, mu + 1))
    mean = np.clip(u0, 0.02, 0.98)
    sigma = np.full(d, 0.3)
    gen = 0
    while len(history) < budget:
        n = min(lam, budget - len(history))
        z = rng.standard_normal((n, d))
        U = _mirror(mean + sigma * z)
        batch = [params_of(dims, u) for u in U]
        if gen == 0:
            batch[0] = {}  # the controller's own defaults
            U[0] = u0
        start = len(history)
        run(batch, gen)
        costs = np.array([h.cost for h in history[start:]])
        order = np.argsort(costs, kind="stable")[: min(mu, n)]
        w = weights[: order.size] / weights[: order.size].sum()
        sel = U[order]
        var = w @ np.square(sel - mean)
        mean = w @ sel
        sigma = np.clip(np.sqrt(0.5 * sigma**2 + 0.5 * var), 0.01, 0.5)
        gen += 1
    return history


# ---------------------------------------------------------------------------------------------
# A tuning job


@dataclass
class TuneJob:
    """Everything ``tt3000 tune`` is asked to do; :func:`prepare_job` checks it before anything runs."""

    controllers: list[str]
    out: Path
    train: list[str] | None = None
    test: list[str] | None = None
    budget: int = 48
    method: str = "es"
    seed: int = 0
    seeds: list[int] | None = None
    objective: str = DEFAULT_OBJECTIVE
    tune_params: list[str] | None = None
    per_joint: bool = False
    fixed: dict[str, Any] | None = None
    overrides: dict[str, Any] | None = None
    force: bool = False  # overwrite the tuned-gains files of an earlier tuning in ``out``


#: Most candidates per controller.
MAX_BUDGET = 100_000
#: Largest search seed (it is also the runs' master seed).
MAX_SEED = 2**63 - 1


@dataclass
class Prepared:
    """A checked job: the scenarios, replicates and each controller's search space."""

    job: TuneJob
    single: bool
    train: list[str]
    test: list[str]
    seeds: list[int]
    fixed: dict[str, Any]
    overrides: dict[str, Any]
    spaces: dict[str, tuple[list[Dim], dict[str, Any]]]


def prepare_job(job: TuneJob) -> Prepared:
    """Check a job; InputError naming the first problem (before anything runs or is written)."""
    out = Path(job.out)
    single = out.suffix == ".toml"
    if single and len(job.controllers) > 1:
        raise InputError(f"--out {str(out)!r} is one file; with several --controller give a directory")
    if single and out.is_dir():
        raise OutputError(f"--out {str(out)!r} is a directory; give a new FILE.toml, or the directory without .toml")
    check_out_dir(out.parent if single else out, "--out")
    if isinstance(job.budget, bool) or not isinstance(job.budget, int) or not 1 <= job.budget <= MAX_BUDGET:
        raise InputError(f"--budget {job.budget!r}: expected an integer from 1 to {MAX_BUDGET:,}")
    if job.method not in METHODS:
        raise InputError(f"--method {job.method!r}: expected one of {', '.join(METHODS)}")
    if isinstance(job.seed, bool) or not isinstance(job.seed, int) or not 0 <= job.seed <= MAX_SEED:
        raise InputError(f"--seed {job.seed!r}: expected an integer from 0 to {MAX_SEED}")
    if job.objective != PRICED and (job.objective not in JOINT_METRICS or job.objective == "recovery_time_s"):
        raise InputError(f"--objective {job.objective!r}: expected '{PRICED}' or a per-joint scalar metric: "
                         f"{', '.join(k for k in JOINT_METRICS if k != 'recovery_time_s')}")
    if job.objective != PRICED and JOINT_METRICS[job.objective].better != "lower":
        raise InputError(f"--objective {job.objective!r} is signed; choose a metric where lower is better")
    train = expand(job.train or list(DEFAULT_TRAIN))
    test = expand(job.test) if job.test else [n for n in names() if n not in train]
    both = sorted(set(train) & set(test))
    if both:
        raise InputError(f"--test: {', '.join(both)} also in --train; held-out scenarios must not be trained on")
    if job.objective == PRICED or job.objective.endswith("_after_transient"):  # no value: worse than diverging
        from tt3000.runner.config.scenario import load_scenario
        from tt3000.runner.results.metrics import TRANSIENT_S

        for name in train:
            d = load_scenario(name, dict(job.overrides or {})).duration
            if d <= TRANSIENT_S:
                raise InputError(f"--objective {job.objective}: {name!r} lasts {d:g} s, not longer than the "
                                 f"{TRANSIENT_S:g} s transient window; --set duration=... or another --objective")
    fixed = dict(job.fixed or {})
    spaces = {c: search_space(c, job.tune_params, job.per_joint) for c in job.controllers}
    for c in job.controllers:
        clash = sorted(set(fixed) & {d.name for d in spaces[c][0]})
        if clash:
            raise InputError(f"--param {clash[0]} is also tuned; drop it from --param or from --tune-params")
    prep = Prepared(job, single, train, test, list(job.seeds or [0]), fixed, dict(job.overrides or {}), spaces)
    for c in job.controllers:  # scenarios and fixed parameters (InputError)
        ev = Evaluator(c, fixed, prep.overrides, prep.seeds, job.seed, job.objective, None)
        ev.tasks({}, train)
        ev.tasks({}, test)
    # Nothing a user has is overwritten without being asked: an earlier tuning's files stay.
    earlier = [p for c in job.controllers for p in out_paths(out, c, single) if p.exists()]
    if not single and (out / "tune.md").exists():
        earlier.append(out / "tune.md")
    if earlier and not job.force:
        raise OutputError(f"--out {str(out)!r}: {', '.join(repr(str(p)) for p in earlier)} from an earlier tuning "
                          "would be overwritten; choose a new --out, or remove them first")
    return prep


def out_paths(out: Path, controller: str, single: bool) -> tuple[Path, Path]:
    """The tuned-gains file and the report of one controller."""
    if single:
        return out, out.with_suffix(".tune.json")
    stem = slug(controller.replace(":", "-").replace("/", "-"), 60)
    return out / f"{stem}.toml", out / f"{stem}.tune.json"


@dataclass
class TuneSummary:
    controller: str
    path: Path
    train_default: float
    train_tuned: float
    test_default: float
    test_tuned: float
    params: dict[str, Any]


def tune_one(prep: Prepared, controller: str, executor: Backend,
             report: Callable[[list[Candidate]], None] | None = None) -> TuneSummary:
    """Tune one controller of a prepared job; write its tuned-gains file and report."""
    job = prep.job
    dims, defaults = prep.spaces[controller]
    ev = Evaluator(controller, prep.fixed, prep.overrides, prep.seeds, job.seed, job.objective, executor)
    t0 = time.perf_counter()
    hist = search(job.method, dims, defaults, job.budget, job.seed, lambda batch: ev.costs(batch, prep.train), report)
    best = min(hist, key=lambda x: (x.cost, x.index))
    default = hist[0]
    (tc_def, ts_def), (tc_best, ts_best) = ev.costs([{}, best.params], prep.test)
    tuned = {**prep.fixed, **best.params}
    toml_path, json_path = out_paths(Path(job.out), controller, prep.single)
    meta = {
        "method": job.method, "budget": job.budget, "seed": job.seed, "objective": job.objective,
        "cost": ("sum over " + ", ".join(f"{k} / {v:g}" for k, v in PRICES.items()) if job.objective == PRICED
                 else job.objective) + "; mean over joints, training scenarios and replicates; diverged/failed runs "
                "cost 1e6 (2 - t_end/duration)",
        "tuned": [d.label for d in dims], "train": prep.train, "test": prep.test, "overrides": canonical(prep.overrides),
        "replicates": prep.seeds, "suite_version": SUITE_VERSION, "best_candidate": best.index,
        "train_cost": best.cost, "train_cost_default": default.cost,
        "test_cost": tc_best, "test_cost_default": tc_def,
    }
    write_params_file(toml_path, controller, tuned, meta)
    report_obj = {
        "controller": controller, "meta": meta,
        "dims": [{"name": d.name, "joint": d.joint, "low": d.low, "high": d.high, "log": d.log} for d in dims],
        "history": [{"index": h.index, "generation": h.generation, "params": h.params, "cost": h.cost,
                     "per_scenario": h.per_scenario} for h in hist],
        "test": {s: {"default": ts_def[s], "tuned": ts_best[s]} for s in ts_def},
        "runs": ev.runs, "elapsed_s": time.perf_counter() - t0,
    }
    atomic_write_text(json_path, json.dumps(jsonable(report_obj), indent=2) + "\n")
    return TuneSummary(controller, toml_path, default.cost, best.cost, tc_def, tc_best, best.params)


def summary_markdown(prep: Prepared, summary: list[TuneSummary]) -> str:
    """tune.md: the job and a table of costs before and after, per controller."""
    job = prep.job
    lines = [f"# Tuning on equal terms ({job.method}, budget {job.budget}, seed {job.seed}, objective "
             f"`{job.objective}`, suite {SUITE_VERSION})", "",
             f"Training: {', '.join(prep.train)}.  Held-out: {len(prep.test)} scenarios.  "
             f"Overrides: `{canonical(prep.overrides)}`.", "",
             "| controller | train (defaults) | train (tuned) | held-out (defaults) | held-out (tuned) | tuned parameters |",
             "|---|---|---|---|---|---|"]
    for s in summary:
        shown = ", ".join(f"{k} = {fmt_value(v)}" for k, v in s.params.items()) or "(defaults)"
        lines.append(f"| `{s.controller}` | {s.train_default:.4g} | {s.train_tuned:.4g} | {s.test_default:.4g} | "
                     f"{s.test_tuned:.4g} | {shown} |")
    return "\n".join(lines) + "\n"


def fmt_value(v: Any) -> str:
    """A parameter value, short (4 significant digits)."""
    if isinstance(v, list):
        return "[" + ", ".join(fmt_value(x) for x in v) + "]"
    return f"{v:.4g}" if isinstance(v, float) else str(v)
