"""The study's claims and the written rules that judge them, from the runs' metrics.json alone.

Each claim is judged on one or more stated criteria; a criterion compares a metric of IAFC with
the same metric of Slotine-Li, on both joints.  The rules (:data:`RULES`, quoted in report.md):

* a criterion *holds* when IAFC is better on both joints by more than the tie band
  (:data:`TIE`); "significantly" means better by at least :data:`MARGIN`; a difference within the
  tie band is neither a win nor a loss (*tie*);
* a claim *holds* when every criterion holds, *does not hold* when none does, is a *tie* when
  every criterion is one, and is *mixed* otherwise;
* a universal claim ("always", Theorem 1) does not hold as soon as one counterexample exists; the
  counterexamples are listed; (scenario, joint) pairs whose metrics are identical to an earlier
  pair's count once;
* a criterion whose runs did not finish is *not measured*, and so is a claim with such a criterion;
  a run ended by a wall-clock limit is never evidence (:func:`ended_by_limit`);
* a claim of better tracking bought with more than :data:`ENERGY_RATIO` times Slotine-Li's
  control energy says so beside its verdict.

Pure functions of metric dicts (run id -> the content of its metrics.json): tests recompute them.
What each verdict rests on (windows, conditions, rules): docs/reproduce.md.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from tt3000.models import JOINTS

#: "Significantly": at least this relative margin, on both joints.
MARGIN = 0.2
#: The tie band: values whose difference is at most this share of the larger are neither a win nor a loss.
TIE = 0.05
#: Better tracking at more than this many times the other's control energy is said so in the verdict.
ENERGY_RATIO = 2.0
IAFC, SLOTINE_LI = "iafc", "slotine_li"
#: Metrics whose null in a finished run means "never" (infinitely slow), not "unmeasured".
NEVER_IS_INF = ("settling_time_s", "startup_settling_time_s")

RULES = (
    f"A criterion compares one metric of IAFC and Slotine-Li on both joints. Two values whose difference is at most "
    f"{TIE:.0%} of the larger are a tie (the tie band): neither a win nor a loss. A criterion holds when IAFC's is "
    f"smaller on both joints by more than the tie band, and for a claim of a *significant* reduction when IAFC's is "
    f"at most {1 - MARGIN:.0%} of Slotine-Li's on both (a margin of {MARGIN:.0%}); it is a tie when no joint is a "
    "loss and one is a tie; else it does not hold.",
    "A claim holds when all its criteria hold, does not hold when none holds, is a tie when all are ties, and is "
    "mixed otherwise.",
    "A universal claim (Theorem 1: always smaller) does not hold as soon as one (scenario, joint) pair is a "
    "counterexample (a loss beyond the tie band); every counterexample is listed, and so are the ties. A pair whose "
    "runs have the same metrics as an earlier pair's (every per-joint metric of both controllers equal) is the same "
    "evidence and counts once; the duplicates are listed.",
    "A criterion with a run that did not finish is not measured (for a universal claim: that pair is not "
    "counted, unless IAFC alone diverged or failed, which is a counterexample). A run ended by a wall-clock limit "
    "of the runner (not by the controller) is never evidence: reproduce reruns it once, and if the limit ends it "
    "again it is not measured.",
    f"A claim of better tracking whose runs spent more than {ENERGY_RATIO:g} times Slotine-Li's control energy "
    "(integral of tau^2) in the window judged says so beside its verdict.",
    "Every number is read from the runs' metrics.json; errors in degrees, torques in N m, times in s.",
)

#: Messages of failed runs that a limit ended, in metrics.json files written before ``ended_by`` existed.
_LIMIT_MESSAGE = re.compile(r"time limit|wall[- ]?clock|watchdog|timed out|timeout", re.IGNORECASE)


def ended_by_limit(metrics: Mapping[str, Any] | None) -> bool:
    """Whether a run was ended by a limit of the runner (docs/limits.md: ``ended_by`` is "limit"), not by
    its own end, a divergence or its controller's failure.  A metrics.json without ``ended_by`` (written
    before the field existed) counts as limit-ended when it failed with a message about a time limit."""
    if not metrics:
        return False
    if "ended_by" in metrics:
        return metrics.get("ended_by") == "limit"
    return metrics.get("status") == "failed" and bool(_LIMIT_MESSAGE.search(str(metrics.get("message") or "")))


@dataclass
class Criterion:
    """One stated comparison: metric, scenario, whether significance is required, and what was measured."""

    metric: str
    scenario: str
    significant: bool
    iafc: list[float | None]
    slotine_li: list[float | None]
    result: str = ""

    @property
    def text(self) -> str:
        how = f"at most {1 - MARGIN:.0%} of Slotine-Li's" if self.significant else "smaller than Slotine-Li's"
        return f"`{self.metric}` on {self.scenario}: IAFC's {how}, both joints"


@dataclass
class Claim:
    key: str
    claim: str
    criteria: list[Criterion]
    universal: bool = False
    counterexamples: list[str] = field(default_factory=list)
    ties: list[str] = field(default_factory=list)
    duplicates: list[str] = field(default_factory=list)
    pairs: int = 0  # universal claims: the distinct (scenario, joint) pairs judged
    verdict: str = ""
    note: str = ""  # e.g. the control energy the better tracking cost
    energy: list[list[float | None]] = field(default_factory=list)  # transient: [IAFC, Slotine-Li] per joint

    @property
    def verdict_line(self) -> str:
        return f"{self.verdict} ({self.note})" if self.note else self.verdict


def value(metrics: Mapping[str, Any] | None, joint: str, key: str) -> float | None:
    """A metric of a finished run; a settling time of a finished run that never settled is inf; else None.
    A run a wall-clock limit ended gives None (never evidence)."""
    if not metrics or metrics.get("status") != "ok" or ended_by_limit(metrics):
        return None
    v = (metrics.get(joint) or {}).get(key)
    if v is None:
        return math.inf if key in NEVER_IS_INF else None
    return float(v)


def tie(a: float, b: float) -> bool:
    """Within the tie band (equal infinities too)."""
    if a == b:
        return True
    big = max(abs(a), abs(b))
    return math.isfinite(big) and abs(a - b) <= TIE * big


def outcome(a: float, b: float, significant: bool = False) -> str:
    """IAFC's value a against Slotine-Li's b on one joint: 'win', 'tie' or 'loss' (lower is better)."""
    if significant:
        return "win" if a <= (1.0 - MARGIN) * b else ("tie" if tie(a, b) else "loss")
    if tie(a, b):
        return "tie"
    return "win" if a < b else "loss"


def judge(c: Criterion) -> str:
    pairs = list(zip(c.iafc, c.slotine_li))
    if any(a is None or b is None for a, b in pairs):
        return "not measured"
    results = [outcome(a, b, c.significant) for a, b in pairs]  # type: ignore[arg-type]
    if all(r == "win" for r in results):
        return "holds"
    if "loss" in results or c.significant:
        return "does not hold"
    return "tie"


def combine(results: Sequence[str]) -> str:
    if any(r == "not measured" for r in results):
        return "not measured"
    for r in ("holds", "does not hold", "tie"):
        if all(x == r for x in results):
            return r
    return "mixed"


def criterion(runs: Mapping[str, Any], metric: str, scenario: str, significant: bool = False,
              pair: tuple[str, str] = (IAFC, SLOTINE_LI), suffix: str = "") -> Criterion:
    """``suffix``: read the runs ``<pair>__<scenario><suffix>`` (the long runs of the steady state)."""
    a, b = runs.get(f"{pair[0]}__{scenario}{suffix}"), runs.get(f"{pair[1]}__{scenario}{suffix}")
    c = Criterion(metric, scenario + suffix, significant, [value(a, j, metric) for j in JOINTS],
                  [value(b, j, metric) for j in JOINTS])
    c.result = judge(c)
    return c


def _evidence(runs: Mapping[str, Any], run_id: str, joint: str) -> Any:
    """What a (run, joint) pair rests on: status and the joint's metrics (for the duplicate rule)."""
    m = runs.get(run_id) or {}
    return (m.get("status"), repr(sorted((m.get(joint) or {}).items())))


def distinct_scenarios(runs: Mapping[str, Any], scenarios: Sequence[str], pair: tuple[str, str], joint: str,
                       suffix: str = "") -> tuple[list[str], list[str]]:
    """The scenarios whose (scenario, joint) pair is new evidence, and 'b = a' for each duplicate of an earlier."""
    seen: dict[Any, str] = {}
    keep, dups = [], []
    for sc in scenarios:
        ev = tuple(_evidence(runs, f"{p}__{sc}{suffix}", joint) for p in pair)
        if all(e[0] is None for e in ev):  # no runs: nothing to compare, not a duplicate
            keep.append(sc)
            continue
        if ev in seen:
            dups.append(f"{sc}{suffix} {joint.upper()} = {seen[ev]}{suffix} {joint.upper()}")
        else:
            seen[ev] = sc
            keep.append(sc)
    return keep, dups


def theorem_1(runs: Mapping[str, Any], scenarios: Sequence[str], pair: tuple[str, str] = (IAFC, SLOTINE_LI),
              suffix: str = "") -> Claim:
    """IAFC's steady-state error always smaller: counterexamples over every distinct scenario and joint."""
    metric = "rms_error_deg_last_period"
    claim = Claim("theorem-1", "Theorem 1: IAFC's steady-state tracking errors are always smaller than Slotine-Li's "
                  "(erratum 4: the proof does not follow from its lemmas)", [], universal=True)
    unmeasured = 0
    for sc in scenarios:
        claim.criteria.append(criterion(runs, metric, sc, pair=pair, suffix=suffix))
    for j_index, j in enumerate(JOINTS):
        keep, dups = distinct_scenarios(runs, scenarios, pair, j, suffix)
        claim.duplicates += dups
        for sc in keep:
            c = next(k for k in claim.criteria if k.scenario == sc + suffix)
            a, b = c.iafc[j_index], c.slotine_li[j_index]
            a_run = runs.get(f"{pair[0]}__{sc}{suffix}") or {}
            where = f"{sc}{suffix} {j.upper()}"
            claim.pairs += 1
            if a is not None and b is not None:
                r = outcome(a, b)
                if r == "loss":
                    claim.counterexamples.append(f"{where}: IAFC {fmt(a)} > Slotine-Li {fmt(b)} deg")
                elif r == "tie":
                    claim.ties.append(f"{where}: IAFC {fmt(a)}, Slotine-Li {fmt(b)} deg")
            elif a is None and b is not None and a_run and not ended_by_limit(a_run):
                claim.counterexamples.append(f"{where}: IAFC's run {a_run.get('status', 'missing')}, "
                                             f"Slotine-Li {fmt(b)} deg")
            else:
                unmeasured += 1
    if claim.counterexamples:
        claim.verdict = "does not hold"
    elif unmeasured:
        claim.verdict = "not measured"
    else:
        claim.verdict = "tie" if claim.ties else "holds"
    return claim


def energy_note(runs: Mapping[str, Any], scenario: str, pair: tuple[str, str], metric: str, squared: bool,
                window: str) -> str:
    """'at 11x (T1) and 3.6x (T2) Slotine-Li's control energy ...' when IAFC's exceeds ENERGY_RATIO times; else ''."""
    a, b = runs.get(f"{pair[0]}__{scenario}"), runs.get(f"{pair[1]}__{scenario}")
    parts = []
    for j in JOINTS:
        x, y = value(a, j, metric), value(b, j, metric)
        if x is None or y is None or y <= 0.0:
            continue
        ratio = (x / y) ** 2 if squared else x / y
        if ratio > ENERGY_RATIO:
            parts.append(f"{fmt(ratio)}x ({j.upper()})")
    if not parts:
        return ""
    return f"at {' and '.join(parts)} Slotine-Li's control energy {window}"


def claims(runs: Mapping[str, Any], *, variants: Sequence[str], payload_members: Sequence[str],
           pair: tuple[str, str] = (IAFC, SLOTINE_LI), main: str = "paper", steady_suffix: str = "") -> list[Claim]:
    """Every claim of the study, judged by the rules, for the configurations ``pair`` (IAFC, Slotine-Li).

    ``steady_suffix``: the steady-state criteria read the runs ``<pair>__<scenario><steady_suffix>``
    (reproduce --full: the long runs with the pick-and-place cycle repeated)."""
    def crit(metric: str, scenario: str = main, significant: bool = False, suffix: str = "") -> Criterion:
        return criterion(runs, metric, scenario, significant, pair, suffix)

    loaded_scenarios = [main, *payload_members]
    keep = [sc for sc in loaded_scenarios
            if all(sc in distinct_scenarios(runs, loaded_scenarios, pair, j, steady_suffix)[0] for j in JOINTS)]
    out = [
        Claim("transient", "The transient response improved with IAFC (Figs. 4.3 vs 4.6): the start-up, apart from "
              "the payload switches", [crit("rms_error_deg_transient"), crit("startup_settling_time_s")]),
        Claim("steady-state", "The steady-state errors are significantly reduced with IAFC",
              [crit("rms_error_deg_last_period", significant=True, suffix=steady_suffix)]),
        Claim("torque", "The magnitude of the control torque is significantly reduced with IAFC (judged after the "
              "transient: the start-up peak is reported apart)",
              [crit("rms_torque_after_transient", significant=True), crit("max_torque_after_transient", significant=True)]),
        Claim("mass-variation", "IAFC outperforms Slotine-Li under mass variation (steady state while carrying the "
              "payload, and the recovery after every switch, on the study's scenario and the suite's payload members)",
              [crit("rms_error_deg_loaded", sc, suffix=steady_suffix) for sc in keep]
              + [crit("switch_settling_time_max_s", sc) for sc in keep]),
    ]
    for c in out:
        c.verdict = combine([k.result for k in c.criteria])
    out[3].duplicates = [f"{sc}{steady_suffix}" for sc in loaded_scenarios if sc not in keep]
    tracking = {"transient": ("control_energy_transient", False, "in the first second", ""),
                "steady-state": ("rms_torque_after_transient", True, "after the transient", steady_suffix)}
    a, b = runs.get(f"{pair[0]}__{main}"), runs.get(f"{pair[1]}__{main}")
    out[0].energy = [[value(a, j, "control_energy_transient"), value(b, j, "control_energy_transient")] for j in JOINTS]
    for c in out:
        if c.key in tracking and any(k.result == "holds" for k in c.criteria):
            metric, squared, window, suffix = tracking[c.key]
            c.note = energy_note(runs, main + suffix, pair, metric, squared, window)
    out.append(theorem_1(runs, [*variants, *payload_members], pair, steady_suffix))
    return out


def fmt(v: Any) -> str:
    """A number to the precision it deserves: 3 significant digits, whole numbers from 100 up."""
    if v is None:
        return "n/a"
    v = float(v)
    if math.isinf(v):
        return "never"
    if not math.isfinite(v):
        return "n/a"
    a = abs(v)
    if a >= 100:
        return f"{v:.0f}"
    if a >= 10:
        return f"{v:.1f}"
    if a >= 1:
        return f"{v:.2f}"
    if a == 0:
        return "0"
    return f"{v:.3g}"
