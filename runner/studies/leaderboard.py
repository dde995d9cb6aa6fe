"""``tt3000 leaderboard``: tables, confidence intervals, ranking and robustness from a sweep's index.

:func:`build` turns the rows of a sweep's ``index.csv`` into a :class:`Board` (statistics per
entry and case, ranks, robustness shares); :func:`write` writes leaderboard.md and the CSV files.
The statistics, ranking and robustness rules and the output columns are documented in
docs/leaderboard.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tt3000.models import JOINTS
from tt3000.runner.config.errors import InputError
from tt3000.runner.config.files import atomic_write_text, csv_text, prepare_out_dir
from tt3000.runner.studies.index import check_rows

DEFAULT_TOLERANCES = {"rms_error_deg_after_transient": 1.0}
HEADLINE = ("rms_error_deg_after_transient", "max_error_deg_after_transient", "rms_error_deg_last_period",
            "rms_torque", "torque_rate_rms")


def metric_info() -> dict[str, Any]:
    """Metric -> MetricInfo for every per-joint column of the index (recovery as its worst switch)."""
    from tt3000.runner.results.metrics import JOINT_METRICS, MetricInfo

    out = {k: v for k, v in JOINT_METRICS.items() if k != "recovery_time_s"}
    out["recovery_time_s_max"] = MetricInfo("s", "nonneg", "lower", "worst recovery time over the payload switches (inf: never)")
    return out


def _num(text: str | None) -> float:
    if text is None or text == "":
        return math.nan
    try:
        return float(text)
    except ValueError:
        return math.nan


@dataclass
class Cell:
    """Statistics of one entry on one case for one metric and joint."""

    n: int
    n_ok: int
    values: list[float]
    mean: float
    std: float
    half_width: float
    rank: float = math.nan
    not_ok: str = ""  # e.g. "diverged 2, failed 1" for the replicates that did not finish

    @property
    def complete(self) -> bool:
        return self.n > 0 and self.n_ok == self.n and len(self.values) == self.n

    @property
    def ci(self) -> tuple[float, float]:
        return self.mean - self.half_width, self.mean + self.half_width


def statistics(values: list[float], n: int, n_ok: int, confidence: float) -> Cell:
    """Mean, sample std and the t confidence half-width of the finite values."""
    from scipy.stats import t as student_t

    vals = [v for v in values if not math.isnan(v)]
    k = len(vals)
    if k == 0:
        return Cell(n, n_ok, vals, math.nan, math.nan, math.nan)
    a = np.array(vals, dtype=float)
    if not np.all(np.isfinite(a)):
        # An infinite value (e.g. "never recovered"): the mean is that infinity; both signs: undefined.
        signs = {math.copysign(1.0, v) for v in a if math.isinf(v)}
        return Cell(n, n_ok, vals, math.inf * signs.pop() if len(signs) == 1 else math.nan, math.nan, math.nan)
    if k < 2:
        return Cell(n, n_ok, vals, float(a[0]), math.nan, math.nan)
    if np.all(a == a[0]):  # identical replicates (no randomness): exactly the value, width 0
        return Cell(n, n_ok, vals, float(a[0]), 0.0, 0.0)
    # Scaled by the largest magnitude, so that values near the float range neither overflow nor
    # lose the result (the statistics of a / s are those of a, divided by s).
    scale = float(np.max(np.abs(a)))
    u = a / scale
    mean = float(np.mean(u)) * scale
    with np.errstate(over="ignore"):
        std = float(np.float64(np.std(u, ddof=1)) * scale)
        hw = float(np.float64(student_t.ppf(0.5 + confidence / 2.0, k - 1) * np.std(u, ddof=1) / math.sqrt(k)) * scale)
    return Cell(n, n_ok, vals, mean, std, hw)


def _average_ranks(keys: list[float]) -> list[float]:
    order = sorted(range(len(keys)), key=lambda i: keys[i])
    ranks = [0.0] * len(keys)
    i = 0
    while i < len(order):
        j = i
        while j + 1 < len(order) and keys[order[j + 1]] == keys[order[i]]:
            j += 1
        for k in range(i, j + 1):
            ranks[order[k]] = (i + j) / 2.0 + 1.0
        i = j + 1
    return ranks


def rank_cells(cells: list[Cell], better: str) -> None:
    """Set each cell's rank among the entries of one case (docs/leaderboard.md, "Ranking")."""
    complete = [i for i, c in enumerate(cells) if c.complete and not math.isnan(c.mean)]
    keys = [abs(cells[i].mean) if better == "zero" else cells[i].mean for i in complete]
    for i, r in zip(complete, _average_ranks(keys)):
        cells[i].rank = r
    rest = [i for i in range(len(cells)) if i not in complete]
    if rest:
        shared = (len(complete) + 1 + len(cells)) / 2.0
        for i in rest:
            cells[i].rank = shared


@dataclass
class Board:
    entries: list[str]
    cases: list[str]
    case_group: dict[str, str]
    cells: dict[tuple[str, str, str, str], Cell]  # (metric, joint, case, entry)
    mean_rank: dict[tuple[str, str, str], float]  # (metric, joint, entry)
    place: dict[tuple[str, str, str], int]
    robustness: dict[str, dict[str, tuple[int, int]]]  # entry -> criterion -> (n_pass, n_runs)
    metrics: list[str]
    tolerances: dict[str, float]
    suite_versions: list[str]
    confidence: float

    def share(self, entry: str, criterion: str) -> float:
        p, n = self.robustness[entry].get(criterion, (0, 0))
        return p / n if n else math.nan

    def criteria(self) -> list[str]:
        seen: list[str] = []
        for c in self.cases:
            g = self.case_group[c]
            if g not in seen:
                seen.append(g)
        return seen

    def score(self, entry: str) -> float:
        shares = [self.share(entry, g) for g in self.criteria()]
        shares = [s for s in shares if not math.isnan(s)]
        return float(np.mean(shares)) if shares else math.nan


def passes(row: dict[str, str], tolerances: dict[str, float]) -> bool:
    """A run passes: finished, and every tolerance holds on both joints."""
    if row.get("status") != "ok":
        return False
    for metric, tol in tolerances.items():
        for j in JOINTS:
            v = _num(row.get(f"{j}.{metric}"))
            if not math.isfinite(v) or v > tol:
                return False
    return True


def build(rows: list[dict[str, str]], metrics: list[str] | None = None, tolerances: dict[str, float] | None = None,
          confidence: float = 0.95) -> Board:
    """The leaderboard of an index's rows."""
    info = metric_info()
    metrics = list(metrics or info)
    bad = [m for m in metrics if m not in info]
    if bad:
        raise InputError(f"--metric {bad[0]!r}: not a per-joint metric of the index; choose from {', '.join(info)}")
    tolerances = dict(DEFAULT_TOLERANCES if tolerances is None else tolerances)
    for m in tolerances:
        if m not in info:
            raise InputError(f"--tol {m!r}: not a per-joint metric; choose from {', '.join(info)}")
    if not 0.0 < confidence < 1.0:
        raise InputError(f"--confidence {confidence}: expected a level in (0, 1), e.g. 0.95")
    check_rows(rows, f"sweep index {getattr(rows, 'source', '') or '(rows)'!r}", getattr(rows, "lines", None))
    entries: list[str] = []
    cases: list[str] = []
    case_group: dict[str, str] = {}
    groups: dict[tuple[str, str], list[dict[str, str]]] = {}
    for r in rows:
        e, c = r["entry"], r["case"]
        if e not in entries:
            entries.append(e)
        if c not in cases:
            cases.append(c)
            case_group[c] = r.get("group") or "other"
        groups.setdefault((e, c), []).append(r)
    cells: dict[tuple[str, str, str, str], Cell] = {}
    for m in metrics:
        for j in JOINTS:
            for c in cases:
                row_cells = []
                for e in entries:
                    rs = groups.get((e, c), [])
                    ok = [r for r in rs if r.get("status") == "ok"]
                    cell = statistics([_num(r.get(f"{j}.{m}")) for r in ok], len(rs), len(ok), confidence)
                    bad: dict[str, int] = {}
                    for r in rs:
                        if r.get("status") != "ok":
                            bad[r.get("status") or "failed"] = bad.get(r.get("status") or "failed", 0) + 1
                    cell.not_ok = ", ".join(f"{k} {v}" for k, v in sorted(bad.items()))
                    cells[(m, j, c, e)] = cell
                    row_cells.append(cell)
                if info[m].better != "none":
                    rank_cells(row_cells, info[m].better)
    mean_rank: dict[tuple[str, str, str], float] = {}
    place: dict[tuple[str, str, str], int] = {}
    for m in metrics:
        for j in JOINTS:
            mr = {e: float(np.mean([cells[(m, j, c, e)].rank for c in cases])) for e in entries}
            for e in entries:
                mean_rank[(m, j, e)] = mr[e]
                place[(m, j, e)] = 1 + sum(1 for o in entries if mr[o] < mr[e])
    robustness: dict[str, dict[str, tuple[int, int]]] = {}
    for e in entries:
        acc: dict[str, list[int]] = {}
        for c in cases:
            g = case_group[c]
            for r in groups.get((e, c), []):
                ok = passes(r, tolerances)
                for key in (g, "all"):
                    a = acc.setdefault(key, [0, 0])
                    a[0] += int(ok)
                    a[1] += 1
        robustness[e] = {k: (v[0], v[1]) for k, v in acc.items()}
    versions = sorted({r.get("suite_version") or "" for r in rows})
    return Board(entries, cases, case_group, cells, mean_rank, place, robustness, metrics, tolerances, versions, confidence)


# ---------------------------------------------------------------------------------------------
# Output


def _g(v: float, digits: int = 4) -> str:
    if math.isnan(v):
        return "n/a"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return f"{v:.{digits}g}"


def cell_text(c: Cell) -> str:
    if c.n == 0:
        return ""
    if c.n_ok == 0:
        return f"{c.not_ok} of {c.n}"
    if not c.values:
        return f"n/a ({c.n_ok}/{c.n} ok)"
    text = _g(c.mean) if math.isnan(c.half_width) else f"{_g(c.mean)} ± {_g(c.half_width, 2)}"
    if c.n_ok < c.n:
        text += f" ({c.not_ok} of {c.n})"
    return text


def _md_table(header: list[str], rows: list[list[str]]) -> list[str]:
    esc = [["".join(c if c.isprintable() else " " for c in x).replace("|", "\\|") for x in r] for r in [header, *rows]]
    out = ["| " + " | ".join(esc[0]) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(r) + " |" for r in esc[1:]]
    return out


def summary_markdown(b: Board) -> str:
    info = metric_info()
    head = [m for m in HEADLINE if m in b.metrics]
    header = ["entry", *[f"{m} {j}" for m in head for j in JOINTS], "robustness score"]
    order = sorted(b.entries, key=lambda e: (np.mean([b.mean_rank[(m, j, e)] for m in head for j in JOINTS]) if head else 0, e))
    rows = []
    for e in order:
        cells = [f"{b.place[(m, j, e)]} ({_g(b.mean_rank[(m, j, e)], 3)})" for m in head for j in JOINTS]
        rows.append([f"`{e}`", *cells, _g(b.score(e), 3)])
    lines = ["## Summary", "",
             "Place (mean rank over the cases) per headline metric and joint; lower is better.  Robustness score: "
             "mean over the criteria of the share of runs within the tolerances.", ""]
    lines += _md_table(header, rows)
    lines += ["", "Units: " + ", ".join(f"`{m}` {info[m].unit}" for m in head) + "."]
    return "\n".join(lines)


def robustness_markdown(b: Board) -> str:
    tol = ", ".join(f"`{m}` <= {v:g} {metric_info()[m].unit}" for m, v in b.tolerances.items()) or "none"
    crit = b.criteria()
    header = ["entry", *crit, "all", "score"]
    rows = []
    for e in sorted(b.entries, key=lambda e: (-(b.score(e) if not math.isnan(b.score(e)) else -1), e)):
        row = [f"`{e}`"]
        for g in [*crit, "all"]:
            p, n = b.robustness[e].get(g, (0, 0))
            row.append(f"{_g(p / n, 3)} ({p}/{n})" if n else "")
        row.append(_g(b.score(e), 3))
        rows.append(row)
    lines = ["## Robustness", "", f"A run passes when it finished and, on both joints, {tol}.  Share of passing runs "
             "per criterion (suite group), over all runs, and the score (mean of the criteria).", ""]
    return "\n".join(lines + _md_table(header, rows))


def metric_markdown(b: Board, m: str) -> str:
    info = metric_info()[m]
    direction = {"lower": "lower is better", "zero": "closer to 0 is better", "none": "not ranked"}[info.better]
    lines = [f"## `{m}` ({info.unit}; {direction})", "", info.doc + ".", ""]
    for j in JOINTS:
        lines += [f"### {j}", ""]
        rows = [[f"`{c}`", *[cell_text(b.cells[(m, j, c, e)]) for e in b.entries]] for c in b.cases]
        if info.better != "none":
            rows.append(["mean rank", *[_g(b.mean_rank[(m, j, e)], 3) for e in b.entries]])
            rows.append(["place", *[str(b.place[(m, j, e)]) for e in b.entries]])
        lines += _md_table(["case", *[f"`{e}`" for e in b.entries]], rows)
        lines.append("")
    return "\n".join(lines)


def markdown(b: Board, source: str) -> str:
    conf = f"{b.confidence * 100:g} %"
    warn = ""
    if len(b.suite_versions) > 1:
        warn = (f"\n**Warning:** the index mixes suite versions {', '.join(b.suite_versions)}; results of different "
                "versions are not comparable.\n")
    spread: dict[str, bool] = {}
    for (_m, _j, c, _e), cell in b.cells.items():
        if cell.n_ok > 1 and not math.isnan(cell.std):
            spread[c] = spread.get(c, False) or cell.std > 0.0
    zero = sorted(c for c, varies in spread.items() if not varies)
    if zero:
        warn += (f"\nReplicates gave identical results on {len(zero)} case(s) ({', '.join(zero[:6])}"
                 f"{', ...' if len(zero) > 6 else ''}): these scenarios have no randomness (no sensor noise), so "
                 "their replicates repeat the same run bit for bit and the interval is zero wide; it says nothing "
                 "about other noise realisations.\n")
    parts = [
        f"# Leaderboard ({source})", "",
        f"Suite version {', '.join(b.suite_versions)}.  {len(b.entries)} entries, {len(b.cases)} cases.  Cells: mean ± "
        f"half-width of the {conf} confidence interval (Student's t) across replicates; `(diverged k of n)` when "
        "some replicates diverged or failed (such cells rank last).", warn,
        summary_markdown(b), "", robustness_markdown(b), "",
    ]
    parts += [metric_markdown(b, m) for m in b.metrics]
    return "\n".join(parts)


def _csv_text(header: list[str], rows: list[list[Any]]) -> str:
    """A CSV table: NaN as an empty cell, user text (entries, cases) neutralised for spreadsheets (csv_cell)."""
    return csv_text(header, [[None if (isinstance(v, float) and math.isnan(v)) else v for v in r] for r in rows])


def write(b: Board, out: Path, source: str) -> list[Path]:
    """leaderboard.md, leaderboard.csv, ranking.csv, robustness.csv in ``out`` (created and proven
    writable first: OutputError, nothing written, when it cannot be)."""
    info = metric_info()
    out = prepare_out_dir(out, "--out")
    rows = []
    for m in b.metrics:
        for j in JOINTS:
            for c in b.cases:
                for e in b.entries:
                    cell = b.cells[(m, j, c, e)]
                    lo, hi = cell.ci
                    rows.append([m, info[m].unit, info[m].better, j, c, b.case_group[c], e, cell.n, cell.n_ok,
                                 len(cell.values), cell.mean, cell.std, cell.half_width, lo, hi, cell.rank])
    files = {
        "leaderboard.csv": _csv_text(["metric", "unit", "better", "joint", "case", "group", "entry", "n", "n_ok",
                                      "n_valid", "mean", "std", "ci_halfwidth", "ci_low", "ci_high", "rank"], rows),
        "ranking.csv": _csv_text(["metric", "joint", "entry", "mean_rank", "place", "n_cases"],
                                 [[m, j, e, b.mean_rank[(m, j, e)], b.place[(m, j, e)], len(b.cases)]
                                  for m in b.metrics if info[m].better != "none" for j in JOINTS for e in b.entries]),
        "robustness.csv": _csv_text(["entry", "criterion", "n_pass", "n_runs", "share"],
                                    [[e, g, *b.robustness[e].get(g, (0, 0)), b.share(e, g)]
                                     for e in b.entries for g in [*b.criteria(), "all"]]
                                    + [[e, "score", "", "", b.score(e)] for e in b.entries]),
        "leaderboard.md": markdown(b, source),
    }
    paths = []
    for name, text in files.items():
        atomic_write_text(out / name, text)
        paths.append(out / name)
    return paths


# ---------------------------------------------------------------------------------------------
# Command


def parse_tolerances(items: list[str] | None) -> dict[str, float] | None:
    """``--tol METRIC=VALUE`` items as {metric: value}; None when there are none."""
    if not items:
        return None
    out = {}
    for it in items:
        k, sep, v = it.partition("=")
        k = k.strip().rstrip("<").strip()
        try:
            val = float(v)
        except ValueError:
            val = math.nan
        if not sep or not k or math.isnan(val):
            raise InputError(f"--tol {it!r}: expected METRIC=VALUE, e.g. --tol rms_error_deg_after_transient=1.0")
        out[k] = val
    return out
