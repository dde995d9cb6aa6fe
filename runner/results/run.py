"""A finished run as data: status, metrics (metrics.json) and time series, readable without MuJoCo."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tt3000.runner.config.errors import FileFormatError
from tt3000.runner.results.timeseries import read_timeseries


@dataclass(frozen=True)
class RunResult:
    """One run: ``status`` ("ok", "diverged" or "failed"), ``metrics`` (the content of metrics.json),
    ``timeseries`` (column name -> (N,) array, the columns of the run's time series file),
    ``config`` (config.json: scenario, controller, versions) and ``out``, the run directory if any."""

    status: str
    metrics: dict[str, Any]
    timeseries: dict[str, np.ndarray]
    config: dict[str, Any] = field(default_factory=dict)
    out: Path | None = None

    @property
    def message(self) -> str:
        """Why the run ended as it did ("" for a run that finished)."""
        return str(self.metrics.get("message", ""))

    def __repr__(self) -> str:  # the metrics dict has some 60 entries per joint: not for a notebook's echo
        rows = len(next(iter(self.timeseries.values()))) if self.timeseries else 0
        parts = [f"status={self.status!r}", f"controller={self.metrics.get('controller')!r}",
                 f"scenario={self.metrics.get('scenario')!r}", f"rows={rows}"]
        rms = [self.metrics.get(j, {}).get("rms_error_deg") for j in ("t1", "t2")]
        if all(isinstance(v, (int, float)) for v in rms):
            parts.append(f"rms_error_deg=({rms[0]:.4g}, {rms[1]:.4g})")
        if self.message:
            parts.append(f"message={self.message[:80]!r}")
        if self.out is not None:
            parts.append(f"out={str(self.out)!r}")
        return f"RunResult({', '.join(parts)})"

    def to_pandas(self) -> Any:
        """The time series as a pandas DataFrame indexed by ``t`` (s); needs pandas (extra ``data``:
        ``pip install '.[data]'``).  ``df.attrs`` holds the units, scenario and controller."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("RunResult.to_pandas needs pandas: pip install '.[data]' (or pip install pandas)") from None
        from tt3000.runner.results.timeseries import UNITS, unit_of

        df = pd.DataFrame({k: v for k, v in self.timeseries.items()})
        if "t" in df:
            df = df.set_index("t")
        df.attrs.update(units={c: unit_of(c) for c in self.timeseries}, scenario=self.metrics.get("scenario"),
                        controller=self.metrics.get("controller"), status=self.status, unit_names=dict(UNITS))
        return df


def load_run(directory: str | Path) -> RunResult:
    """Read a run directory written by ``tt3000 run`` (or a sweep, or reproduce) back."""
    d = Path(directory)
    if not d.is_dir():
        raise FileFormatError(f"run directory {str(d)!r} does not exist" if not d.exists() else
                              f"{str(d)!r} is a file; give a run directory (with metrics.json)")
    try:
        metrics = json.loads((d / "metrics.json").read_text(encoding="utf-8"))
        config = json.loads((d / "config.json").read_text(encoding="utf-8")) if (d / "config.json").is_file() else {}
    except FileNotFoundError:
        raise FileFormatError(f"{str(d)!r} has no metrics.json: not a finished run directory") from None
    except (OSError, ValueError) as exc:
        raise FileFormatError(f"{str(d)!r}: metrics.json or config.json cannot be read: {exc}") from None
    try:
        series = read_timeseries(d)
    except FileNotFoundError as exc:
        raise FileFormatError(str(exc)) from None
    except Exception as exc:  # noqa: BLE001 - a damaged Parquet or CSV file (pyarrow's ArrowInvalid, ValueError)
        raise FileFormatError(f"{str(d)!r}: its time series cannot be read ({type(exc).__name__}: {exc}); the file "
                              "is damaged: rerun the run") from None
    return RunResult(str(metrics.get("status", "failed")), metrics, series, config, d)
