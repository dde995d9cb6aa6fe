"""A sweep's index: one row per finished run (its identity and metrics), as index.csv and index.parquet.

The index holds every metric but wall-clock timing, in plan order, so it is byte-identical for
any number of workers or backend.  ``tt3000 leaderboard`` reads it back with :func:`read_index`,
which checks every row (cell count, integers, numbers, status) and names the line and column of
the first bad cell.

Cells of index.csv that hold text starting with ``= + - @``, a tab or a carriage return (a label, a
scenario name, a controller's message) are written with a leading apostrophe, as is text that
starts with an apostrophe (:func:`tt3000.runner.config.files.csv_cell`), so a spreadsheet shows
them as text and never evaluates them; numbers such as ``-1.5`` are written as they are.
:func:`read_index` removes the apostrophe again: the values read are the values written.
index.parquet holds the text unchanged.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
from pathlib import Path
from typing import Any

from tt3000.models import JOINTS
from tt3000.runner.config.errors import FileFormatError
from tt3000.runner.config.files import NUMBER_TEXT, atomic_write_text, canonical, csv_cell, csv_value, jsonable
from tt3000.runner.execute.task import RUN_SPEC, Task
from tt3000.runner.results.metrics import JOINT_METRICS

INDEX_CSV = "index.csv"
INDEX_PARQUET = "index.parquet"
#: The run statuses an index row may have.
STATUSES = ("ok", "diverged", "failed")
#: Columns every index row has (what ``tt3000 leaderboard`` needs).
REQUIRED_COLUMNS = ("entry", "case", "replicate", "status")
#: Columns holding names (entries, cases, controllers, scenarios, groups): printable text only.
NAME_COLUMNS = ("run_id", "entry", "case", "controller", "scenario", "group")
#: Columns holding an integer >= 0.
INT_COLUMNS = ("replicate", "seed")
#: Columns holding a number or nothing, besides the per-joint metrics ``t1.*``, ``t2.*``.
NUMBER_COLUMNS = ("t_end", "diverged_at", "supervisor_duty")
#: Per-joint columns that hold JSON text rather than a number.
TEXT_METRICS = ("recovery_time_s",)
#: Longest message kept in an index row (the run's metrics.json has all of it).
MAX_MESSAGE = 2000
#: Largest cell read back (csv's own default limit is 131,072 characters).
MAX_CELL = 1_000_000


def compact(v: Any) -> str:
    """A grid value as short text (JSON for numbers and lists, the string itself for strings)."""
    return json.dumps(jsonable(v), separators=(",", ":")) if not isinstance(v, str) else v


def done_metrics(out_root: Path, task: Task) -> dict[str, Any] | None:
    """The run's metrics if it finished and its run.json matches the task's identity; else None."""
    d = out_root / task.run_id
    mpath, spath = d / "metrics.json", d / RUN_SPEC
    if not (mpath.is_file() and spath.is_file()):
        return None
    try:
        stored = json.loads(spath.read_text(encoding="utf-8"))
        metrics = json.loads(mpath.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError):  # damaged or not UTF-8: the run is redone
        return None
    if not isinstance(stored, dict) or not isinstance(metrics, dict):
        return None
    if metrics.get("status") not in STATUSES or any(not isinstance(metrics.get(j, {}), dict) for j in JOINTS):
        return None
    try:
        if canonical(stored.get("identity")) != canonical(task.identity):
            return None
    except (TypeError, ValueError):
        return None
    return metrics


def _metric_columns(rows_metrics: list[dict[str, Any]]) -> list[str]:
    known = [k for k in JOINT_METRICS if k != "recovery_time_s"]
    extra: set[str] = set()
    for m in rows_metrics:
        for j in JOINTS:
            for k, v in (m.get(j) or {}).items():
                if k not in JOINT_METRICS and (v is None or isinstance(v, (int, float))):
                    extra.add(k)
    cols = []
    for j in JOINTS:
        cols += [f"{j}.{k}" for k in [*known, *sorted(extra)]]
        cols += [f"{j}.recovery_time_s", f"{j}.recovery_time_s_max"]
    return cols


def index_rows(tasks: list[Task], out_root: Path) -> list[dict[str, Any]]:
    """One row per finished run (plan order): its spec and its metrics, timing excluded."""
    found = [(t, done_metrics(out_root, t)) for t in tasks]
    found = [(t, m) for t, m in found if m is not None]
    pkeys = sorted({k for t, _ in found for k in t.study["param_point"]})
    skeys = sorted({k for t, _ in found for k in t.study["set_point"]})
    mcols = _metric_columns([m for _, m in found])
    rows = []
    for t, m in found:
        st = t.study
        row: dict[str, Any] = {
            "run_id": t.run_id, "entry": st["entry"], "case": st["case"], "controller": st["label"],
            "controller_spec": t.controller, "params": canonical(t.params), "scenario": t.scenario_name,
            "scenario_source": t.scenario_source, "group": st["group"],
            "suite_version": m.get("suite_version", t.scenario.get("suite_version")),
            "overrides": canonical(st["overrides"]), "replicate": st["replicate"], "seed": st["seed"],
        }
        for k in pkeys:
            row[f"param:{k}"] = compact(st["param_point"][k]) if k in st["param_point"] else None
        for k in skeys:
            row[f"set:{k}"] = compact(st["set_point"][k]) if k in st["set_point"] else None
        message = str(m.get("message") or "")
        if len(message) > MAX_MESSAGE:
            message = message[:MAX_MESSAGE] + f" ... ({len(message) - MAX_MESSAGE} more characters in metrics.json)"
        row.update({"status": m.get("status"), "message": message, "t_end": m.get("t_end"),
                    "diverged_at": m.get("diverged_at"), "supervisor_duty": m.get("supervisor_duty")})
        for col in mcols:
            j, _, k = col.partition(".")
            jm = m.get(j) or {}
            if k == "recovery_time_s":
                row[col] = canonical(jm.get(k)) if jm.get(k) is not None else None
            elif k == "recovery_time_s_max":
                rec = jm.get("recovery_time_s")
                row[col] = (math.inf if any(r is None for r in rec) else max(rec)) if rec else None
            else:
                row[col] = jm.get(k)
        row["run_dir"] = f"runs/{t.run_id}"
        rows.append(row)
    return rows


def write_index(rows: list[dict[str, Any]], out: Path) -> list[Path]:
    """index.csv (always) and index.parquet (when pyarrow is importable); returns the paths written."""
    cols: list[str] = []
    for r in rows:
        for k in r:
            if k not in cols:
                cols.append(k)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([csv_cell(c) for c in cols])
    for r in rows:
        w.writerow([csv_cell(r.get(c)) for c in cols])
    atomic_write_text(out / INDEX_CSV, buf.getvalue())
    written = [out / INDEX_CSV]
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        (out / INDEX_PARQUET).unlink(missing_ok=True)
        return written
    arrays = {}
    for c in cols:
        vals = [r.get(c) for r in rows]
        if c in ("replicate", "seed"):
            arrays[c] = pa.array(vals, type=pa.int64())
        elif all(v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)) for v in vals):
            arrays[c] = pa.array([None if v is None else float(v) for v in vals], type=pa.float64())
        else:
            arrays[c] = pa.array([None if v is None else _text(v) for v in vals], type=pa.string())
    tmp = out / f".{INDEX_PARQUET}.tmp"
    pq.write_table(pa.table(arrays), tmp)
    os.replace(tmp, out / INDEX_PARQUET)
    written.append(out / INDEX_PARQUET)
    return written


def _text(v: Any) -> str:
    """A value as plain text (index.parquet): as :func:`csv_cell`, without the spreadsheet escape."""
    return csv_value(csv_cell(v)) if isinstance(v, str) else csv_cell(v)


_INT = re.compile(r"\d+")


def _is_number_column(col: str) -> bool:
    if col in NUMBER_COLUMNS:
        return True
    joint, dot, metric = col.partition(".")
    return bool(dot) and joint in JOINTS and metric not in TEXT_METRICS


def check_rows(rows: list[dict[str, Any]], where: str, lines: list[int] | None = None) -> None:
    """FileFormatError naming the line (or row) and column of the first cell that is not what the
    index holds: every required column, replicate and seed integers >= 0, a known status, numbers
    (or nothing) in the metric columns."""
    if not rows:
        raise FileFormatError(f"{where}: the sweep index has no runs; run tt3000 sweep --out DIR first")
    missing = [k for k in REQUIRED_COLUMNS if k not in rows[0]]
    if missing:
        raise FileFormatError(f"{where}: not a sweep index (tt3000 sweep's index.csv): no column "
                              f"{', '.join(map(repr, missing))}")
    for i, row in enumerate(rows):
        at = f"line {lines[i]}" if lines is not None else f"row {i + 1}"
        for col, v in row.items():
            if not isinstance(col, str):
                raise FileFormatError(f"{where}, {at}: column name {col!r} is not text")
            if v is None:
                v = ""
            if not isinstance(v, str):
                raise FileFormatError(f"{where}, {at}, column {col!r}: {v!r} is not text")
            bad = _cell_error(where, at, col, v)

            if col in NAME_COLUMNS and any(not c.isprintable() for c in v):
                raise bad("printable text (it holds a control character: a NUL, a line break or a tab)")
            if col in REQUIRED_COLUMNS and v == "":
                raise FileFormatError(f"{where}, {at}, column {col!r}: empty; every row needs it (correct the cell or "
                                      "remove the row; tt3000 sweep rewrites the index)")
            if col in INT_COLUMNS and not _INT.fullmatch(v):
                raise bad("an integer >= 0")
            if col == "status" and v not in STATUSES:
                raise bad(f"a run status ({', '.join(STATUSES)})")
            if v and _is_number_column(col) and not NUMBER_TEXT.fullmatch(v):
                raise bad("a number (or empty)")


def _cell_error(where: str, at: str, col: str, v: str) -> Any:
    def bad(expected: str) -> FileFormatError:
        shown = v if len(v) <= 40 else v[:37] + "..."
        return FileFormatError(f"{where}, {at}, column {col!r}: {shown!r} is not {expected}; correct the cell or "
                               "remove the row (tt3000 sweep rewrites the index)")

    return bad


class IndexRows(list):
    """Rows of an index (dicts of strings) that remember the file and the line of each row."""

    source: str = ""
    lines: list[int]


def read_index(path: str | Path) -> IndexRows:
    """index.csv rows as dicts of strings (a sweep directory or the CSV path), checked (:func:`check_rows`).

    Cell text is as written (the spreadsheet escape of :func:`csv_cell` removed).  FileFormatError
    (exit 2) naming the file, line and column for anything else: not UTF-8, a row with more or
    fewer cells than the header, a cell over :data:`MAX_CELL` characters, a bad value.
    """
    p = Path(path)
    if p.is_dir():
        p = p / INDEX_CSV
    if not p.is_file():
        raise FileFormatError(f"no sweep index at {str(p)!r}; run tt3000 sweep --out DIR first")
    where = f"sweep index {str(p)!r}"
    rows = IndexRows()
    rows.source, rows.lines = str(p), []
    old_limit = csv.field_size_limit()
    csv.field_size_limit(MAX_CELL)
    reader = None
    try:
        with open(p, encoding="utf-8-sig", newline="") as f:
            reader = csv.reader(f, strict=True)
            header = [csv_value(h) for h in next(reader, [])]
            if len(set(header)) != len(header):
                dup = sorted({h for h in header if header.count(h) > 1})
                raise FileFormatError(f"{where}, line 1: column {', '.join(map(repr, dup))} appears twice; "
                                      "not a sweep index (tt3000 sweep's index.csv)")
            for cells in reader:
                if not cells:
                    continue
                if len(cells) != len(header):
                    raise FileFormatError(
                        f"{where}, line {reader.line_num}: {len(cells)} cells, the header has {len(header)}; the row "
                        "is cut or damaged: remove it, or rerun tt3000 sweep to rewrite the index")
                rows.append({h: csv_value(c) for h, c in zip(header, cells)})
                rows.lines.append(reader.line_num)
    except UnicodeDecodeError as exc:
        raise FileFormatError(f"{where}: not a UTF-8 text file ({exc.reason} at byte {exc.start}); give the index.csv "
                              "that tt3000 sweep wrote") from None
    except csv.Error as exc:
        line = reader.line_num if reader is not None else 1
        text = str(exc)
        if "field larger" in text:
            text = f"a cell is longer than {MAX_CELL:,} characters"
        raise FileFormatError(f"{where}, line {line}: not a readable CSV row ({text}); remove the row, or rerun "
                              "tt3000 sweep to rewrite the index") from None
    except OSError as exc:
        raise FileFormatError(f"{where}: cannot be read: {exc.strerror or exc}") from None
    finally:
        csv.field_size_limit(old_limit)
    check_rows(rows, where, rows.lines)
    return rows
