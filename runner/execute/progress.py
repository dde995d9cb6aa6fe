"""The one progress display of reproduce, sweep and tune: runs done of total, status counts, rate, ETA.

Drawn by tqdm on standard error, in place, only when that is a terminal (CI logs stay clean) and
not asked to be quiet; tqdm is imported only then.  :func:`counted` puts it on any executor.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Iterator
from typing import Any, TextIO

from tt3000.runner.execute.executor import Backend
from tt3000.runner.execute.task import Task

#: What the line shows: label, runs done/total, bar, status counts, rate, time so far and left.
BAR_FORMAT = "{desc} {n_fmt}/{total_fmt} |{bar:20}| {counts} | {rate_text} | {elapsed} elapsed, eta {remaining}"


def _is_terminal(stream: Any) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed file
        return False


def _rate_text(rate: float | None) -> str:
    if not rate:
        return "? runs/s"
    return f"{rate:.2f} runs/s" if rate >= 1.0 else f"{1.0 / rate:.1f} s/run"


class Progress:
    """``sweep 12/48 |#####    | ok 10, diverged 1, failed 1 | 2.10 runs/s | 00:05 elapsed, eta 00:17``.

    total: the runs of the whole job; skipped: those already done (a resumed sweep), counted as done
    but not in the rate.  ``update(result)`` counts one finished run by its ``status``.
    """

    def __init__(self, total: int, label: str = "runs", *, skipped: int = 0, stream: TextIO | None = None,
                 enabled: bool = True) -> None:
        self.total, self.skipped, self.label = int(total), int(skipped), label
        self.stream = sys.stderr if stream is None else stream
        self.enabled = bool(enabled) and _is_terminal(self.stream)
        self.counts: dict[str, int] = {}
        self.done = 0
        self.extra = ""
        self.t0 = time.perf_counter()
        self._bar: Any = None
        if self.enabled:
            self._bar = _make_bar(self)

    def counts_text(self) -> str:
        """``ok 10, diverged 1`` (and ``skipped 12`` on a resumed job; ``starting`` before the first)."""
        parts = [f"{k} {v}" for k, v in sorted(self.counts.items())]
        if self.skipped:
            parts.append(f"skipped {self.skipped}")
        text = ", ".join(parts) or "starting"
        return f"{text}; {self.extra}" if self.extra else text

    def line(self) -> str:
        """The status line as it would be drawn now."""
        if self._bar is not None:
            return str(self._bar)
        el = time.perf_counter() - self.t0
        rate = self.done / el if el > 0 else 0.0
        return f"{self.label} {self.skipped + self.done}/{self.total} | {self.counts_text()} | {_rate_text(rate)}"

    def update(self, result: dict[str, Any] | None = None) -> None:
        """Count one finished run (``result["status"]``; None: just redraw)."""
        if result is not None:
            self.done += 1
            st = str(result.get("status", "failed"))
            self.counts[st] = self.counts.get(st, 0) + 1
        if self._bar is not None:
            if result is not None:
                self._bar.update(1)
            else:
                self._bar.refresh()

    def note(self, text: str) -> None:
        """Show ``text`` after the counts (e.g. tune's best cost so far)."""
        self.extra = text
        if self._bar is not None:
            self._bar.refresh()

    def relabel(self, label: str) -> None:
        """Change the label at the start of the line (e.g. to the controller being tuned)."""
        self.label = label
        if self._bar is not None:
            self._bar.set_description_str(label, refresh=True)

    def set_total(self, total: int) -> None:
        """Correct the total (runs that turned out not to be needed, e.g. results reused from a cache)."""
        self.total = int(total)
        if self._bar is not None:
            self._bar.total = self.total
            self._bar.refresh()

    def write(self, text: str, stream: TextIO | None = None) -> None:
        """Print a line (default: on standard output) without tearing the display."""
        out = sys.stdout if stream is None else stream
        if self._bar is not None:
            self._bar.write(text, file=out)
        else:
            print(text, file=out, flush=True)

    def close(self) -> None:
        """Leave the final line on the terminal (if one was drawn)."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def _columns(stream: Any) -> int:
    """The terminal's width; 200 when it reports none (a fresh pseudo-terminal reports 0 x 0)."""
    try:
        cols = os.get_terminal_size(stream.fileno()).columns
    except (AttributeError, ValueError, OSError):
        cols = 0
    return cols if cols > 0 else 200


def _make_bar(p: Progress) -> Any:
    from tqdm.std import tqdm

    class _Bar(tqdm):
        monitor_interval = 0  # no monitor thread: the display redraws as runs finish

        @property
        def format_dict(self) -> dict[str, Any]:
            d = super().format_dict
            d["ncols"] = self.ncols = _columns(self.fp)  # follows a resized terminal
            rate = d.get("rate")
            if rate is None and d.get("elapsed"):
                rate = (d["n"] - d.get("initial", 0)) / d["elapsed"] or None
            return {**d, "counts": p.counts_text(), "rate_text": _rate_text(rate)}

    # ncols and nrows given: tqdm's own probe takes a terminal without a size for one without room
    return _Bar(total=p.total, initial=p.skipped, desc=p.label, file=p.stream, bar_format=BAR_FORMAT,
                mininterval=0.2, smoothing=0.1, ncols=_columns(p.stream), nrows=50, leave=True)


class _Counted(Backend):
    """An executor whose every result also advances a progress display."""

    def __init__(self, inner: Backend, progress: Progress) -> None:
        self.inner, self.progress = inner, progress

    def results(self, tasks: list[Task], out_root: str | None) -> Iterator[dict[str, Any]]:
        for res in self.inner.results(tasks, out_root):
            self.progress.update(res)
            yield res

    def close(self) -> None:
        self.inner.close()

    def abort(self) -> None:
        self.inner.abort()


def counted(executor: Backend, progress: Progress) -> Backend:
    """``executor``, with ``progress.update(result)`` for each result it yields."""
    return _Counted(executor, progress)
