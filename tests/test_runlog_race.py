"""A run log read while it is being created: the supervisor sees it whole or not at all.

The supervisor (runner/execute/pool.py) polls a worker's ``.partial/state.npy`` while the worker may
be creating it; a reader that opened it between its creation and its header (an empty file) once
raised EOFError in the supervisor under load.
"""

from __future__ import annotations

import threading
from types import SimpleNamespace

import numpy as np
import pytest

from tt3000.runner.execute.pool import _Worker
from tt3000.runner.sim.runlog import RunLog


def _partial_files(tmp_path):
    """state.npy as a reader can find it mid-creation without the atomic rename: empty, half a
    header, a whole header without the data."""
    whole = tmp_path / "whole.npy"
    np.lib.format.open_memmap(whole, mode="w+", dtype=np.float64, shape=(4,)).flush()
    raw = whole.read_bytes()
    header_len = len(raw) - 4 * 8
    return {"empty": b"", "half header": raw[: header_len // 2], "header only": raw[:header_len]}


@pytest.mark.parametrize("which", ["empty", "half header", "header only", "missing"])
def test_supervisor_reads_a_partial_state_file_as_no_log_yet(tmp_path, which):
    log_dir = tmp_path / "log"
    log_dir.mkdir()
    if which != "missing":
        (log_dir / "state.npy").write_bytes(_partial_files(tmp_path)[which])
    w = SimpleNamespace(_state=None, log_dir=log_dir)
    assert _Worker.call(w) == (-1.0, 0.0)  # constructing: not a crash of the supervisor
    assert w._state is None  # read again at the next poll
    assert RunLog.open(log_dir) is None  # salvage of a worker that died there: no rows, no exception


def test_a_whole_state_file_is_read_after_a_partial_one(tmp_path):
    log_dir = tmp_path / "log"
    (log_dir).mkdir()
    (log_dir / "state.npy").write_bytes(b"")
    w = SimpleNamespace(_state=None, log_dir=log_dir)
    assert _Worker.call(w) == (-1.0, 0.0)
    log = RunLog(10, log_dir)  # the worker finishes creating its log
    log.state[1], log.state[3] = 123.5, 2.0
    assert _Worker.call(w) == (123.5, 2.0)
    assert sorted(p.name for p in log_dir.iterdir() if p.name.startswith(".")) == []  # no temporary left


def test_state_file_is_never_seen_partly_written(tmp_path):
    """A reader polling while logs are created over and over finds state.npy absent or whole."""
    stop = threading.Event()
    seen: list[str] = []
    bad: list[BaseException] = []
    folder = tmp_path / "log"

    def reader() -> None:
        while not stop.is_set():
            try:
                a = np.load(folder / "state.npy", mmap_mode="r")
            except FileNotFoundError:
                seen.append("absent")
                continue
            except BaseException as exc:  # noqa: BLE001 - EOFError / ValueError: a partial file was visible
                bad.append(exc)
                continue
            seen.append("whole" if a.shape == (4,) else f"shape {a.shape}")

    t = threading.Thread(target=reader)
    t.start()
    try:
        for _ in range(200):
            RunLog(50, folder).remove()
    finally:
        stop.set()
        t.join(timeout=60)
    assert not bad, bad[:3]
    assert set(seen) <= {"absent", "whole"}
