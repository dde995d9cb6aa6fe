"""Time series of a run as files, one row per control period: ``timeseries.parquet`` (zstd, the default)
or ``timeseries.csv`` (full-precision text, on request).  Both hold the same float64 values.

Columns: ``t``; per joint (``_t1``, ``_t2``) ``q``, ``qd`` (true state), ``qref``, ``qdref``,
``qddref``, ``tau`` (commanded), ``tau_applied`` (after delay and saturation), ``tau_d``
(disturbance); ``payload_mass``; ``tel:<name>`` (controller telemetry, ``tel:<name>/<i>`` for arrays).
"""

from __future__ import annotations

import csv
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from tt3000.models import JOINTS
from tt3000.runner.config.files import atomic_write_bytes, atomic_write_text
from tt3000.runner.sim.result import SimResult

#: The unit of each column, by its name without the joint suffix (telemetry: the controller's own).
UNITS = {"t": "s", "q": "rad", "qd": "rad/s", "qref": "rad", "qdref": "rad/s", "qddref": "rad/s^2", "tau": "N m",
         "tau_applied": "N m", "tau_d": "N m", "payload_mass": "kg"}


def unit_of(column: str) -> str:
    """The unit of a time-series column ("" for telemetry, whose unit the controller documents)."""
    if column.startswith("tel:"):
        return ""
    base = column[:-3] if column.endswith(("_t1", "_t2")) else column
    return UNITS.get(base, "")


def parquet_metadata(header: list[str], config: Mapping | None) -> dict[bytes, bytes]:
    """Key-value metadata of timeseries.parquet: units per column, and (from the run's config.json) the
    scenario, the controller and the versions; JSON text under ``tt3000.*`` keys."""
    import json

    meta = {"tt3000.units": {h: unit_of(h) for h in header}}
    if config:
        sc = config.get("scenario") or {}
        meta["tt3000.scenario"] = {"name": sc.get("name"), "source": config.get("scenario_source"),
                                   "seed": sc.get("seed"), "duration": sc.get("duration")}
        meta["tt3000.controller"] = config.get("controller")
        meta["tt3000.versions"] = config.get("versions")
    return {k.encode(): json.dumps(v, sort_keys=True, default=str).encode() for k, v in meta.items()}


def timeseries_columns(result: SimResult) -> tuple[list[str], np.ndarray]:
    """Header and (N, k) table of the run's time series, as written to timeseries.csv."""
    cols: list[tuple[str, np.ndarray]] = [("t", result.t)]
    per_joint = (("q", result.q), ("qd", result.qd), ("qref", result.qref), ("qdref", result.qdref),
                 ("qddref", result.qddref), ("tau", result.tau), ("tau_applied", result.tau_applied),
                 ("tau_d", result.tau_d))
    for prefix, arr in per_joint:
        cols += [(f"{prefix}_{j}", arr[:, i]) for i, j in enumerate(JOINTS)]
    cols.append(("payload_mass", result.payload_mass))
    for name, arr in telemetry_scalars(result.telemetry).items():
        cols.append((f"tel:{name}", arr))
    header = [c[0] for c in cols]
    table = np.column_stack([c[1] for c in cols]) if result.n_rows else np.zeros((0, len(cols)))
    return header, table


def timeseries_dict(result: SimResult) -> dict[str, np.ndarray]:
    """The run's time series as column name -> (N,) array (the columns of the time series file)."""
    header, table = timeseries_columns(result)
    return {h: np.ascontiguousarray(table[:, i]) for i, h in enumerate(header)}


def write_timeseries(directory: Path, result: SimResult, csv: bool = False, config: Mapping | None = None) -> Path:
    """The run's time series into ``directory``: timeseries.parquet (zstd), or timeseries.csv with ``csv``.

    The other format's file, if an earlier run left one, is removed: a directory never holds two
    time series that disagree.
    """
    d = Path(directory)
    pq_path, csv_path = d / "timeseries.parquet", d / "timeseries.csv"
    if csv:
        write_timeseries_csv(csv_path, result)
        pq_path.unlink(missing_ok=True)
        return csv_path
    write_timeseries_parquet(pq_path, result, config)
    csv_path.unlink(missing_ok=True)
    return pq_path


def write_timeseries_parquet(path: Path, result: SimResult, config: Mapping | None = None) -> None:
    """timeseries.parquet: float64 columns, byte-stream split and zstd (about 40 % smaller than zstd alone
    on these smooth signals), with :func:`parquet_metadata`; written atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    header, table = timeseries_columns(result)
    tab = pa.table({h: pa.array(np.ascontiguousarray(table[:, i]), type=pa.float64()) for i, h in enumerate(header)})
    tab = tab.replace_schema_metadata(parquet_metadata(header, config))
    sink = pa.BufferOutputStream()
    pq.write_table(tab, sink, compression="zstd", compression_level=9, use_dictionary=False,
                   use_byte_stream_split=True)
    atomic_write_bytes(path, sink.getvalue().to_pybytes())


def write_timeseries_csv(path: Path, result: SimResult) -> None:
    """timeseries.csv: header row, one row per control period, values with full precision (repr)."""
    header, table = timeseries_columns(result)
    lines = [",".join(header)]
    lines += [",".join(map(repr, row)) for row in table.tolist()]
    lines.append("")
    atomic_write_text(path, "\n".join(lines))


def read_timeseries_csv(path: Path) -> dict[str, np.ndarray]:
    """timeseries.csv back as column name -> (N,) array."""
    with open(path, encoding="utf-8") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    data = np.array(body, dtype=float) if body else np.zeros((0, len(header)))
    return {h: data[:, i] for i, h in enumerate(header)}


def read_timeseries(directory: Path) -> dict[str, np.ndarray]:
    """A run directory's time series (timeseries.parquet or timeseries.csv), column name -> (N,) array."""
    d = Path(directory)
    pq_path, csv_path = d / "timeseries.parquet", d / "timeseries.csv"
    if pq_path.is_file():
        import pyarrow.parquet as pq

        table = pq.read_table(pq_path)
        return {name: table.column(name).to_numpy().astype(float, copy=False) for name in table.column_names}
    if csv_path.is_file():
        return read_timeseries_csv(csv_path)
    raise FileNotFoundError(f"{str(d)!r} has no timeseries.parquet or timeseries.csv")


def telemetry_scalars(telemetry: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Telemetry flattened to scalar series: an (N, k) array becomes name/0 .. name/k-1."""
    out: dict[str, np.ndarray] = {}
    for name, arr in telemetry.items():
        a = np.asarray(arr, dtype=float)
        if a.ndim == 1:
            out[name] = a
        else:
            flat = a.reshape(a.shape[0], -1)
            for i in range(flat.shape[1]):
                out[f"{name}/{i}"] = flat[:, i]
    return out
