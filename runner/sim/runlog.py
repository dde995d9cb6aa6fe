"""The rows a run logs, in memory or in files that outlive the process that writes them.

A run executed for a command logs into memory-mapped ``.npy`` files in a folder of its own: when the
process dies mid-run (a plug-in calls ``os._exit``, crashes in native code, or hangs and is killed),
the rows written so far are still in the files, and the supervising process reads them back
(:meth:`RunLog.open`) to report the run as failed with its data kept.  ``state`` holds the number of
committed rows and a heartbeat: when the running plug-in call started (time.monotonic(), 0 when none
runs), its simulated time, and its CPU-time limit (tt3000.runner.sim.limits).
"""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

import numpy as np

#: Logged arrays: name -> number of columns (None: one value per row).
FIELDS = {"q": 2, "qd": 2, "tau": 2, "tau_applied": 2, "tau_d": 2, "payload_mass": None}
#: state[ROWS]: rows committed; state[UPDATE_STARTED]: monotonic s at the start of the running plug-in
#: call (0: none runs); state[UPDATE_T]: its simulated time; state[CALL_CPU_LIMIT]: its CPU-time limit, s.
ROWS, UPDATE_STARTED, UPDATE_T, CALL_CPU_LIMIT = 0, 1, 2, 3
_TEL_INDEX = "telemetry.json"


def _file_name(name: str) -> str:
    return "tel-" + re.sub(r"[^A-Za-z0-9_.-]", "_", name)[:60]


def _reserve(path: Path) -> None:
    """Allocate the whole file now: a full disk is an OSError here, not a SIGBUS when a row is written
    into a page the file system cannot back."""
    import errno
    import os

    with open(path, "r+b") as f:
        try:
            os.posix_fallocate(f.fileno(), 0, os.fstat(f.fileno()).st_size)
        except OSError as exc:
            if exc.errno not in (errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL):
                raise
        except AttributeError:  # no posix_fallocate on this platform
            pass


class RunLog:
    """Arrays (n_ctrl, ...) of one run, and its state; in memory (``folder`` None) or in files."""

    def __init__(self, n_ctrl: int, folder: Path | None = None) -> None:
        self.n_ctrl = n_ctrl
        self.folder = Path(folder) if folder is not None else None
        if self.folder is not None:
            self.folder.mkdir(parents=True, exist_ok=True)
        self.arrays = {name: self._new(name, (n_ctrl, k) if k else (n_ctrl,)) for name, k in FIELDS.items()}
        self.state = self._new("state", (4,))
        self.telemetry: dict[str, np.ndarray] = {}

    def _new(self, name: str, shape: tuple[int, ...]) -> np.ndarray:
        if self.folder is None:
            return np.zeros(shape)
        # Made under a temporary name and renamed into place: a supervising process reading the log
        # (pool.py, RunLog.open) sees the file whole or not at all, never empty or without its data.
        path = self.folder / f"{name}.npy"
        tmp = self.folder / f".{name}.npy.tmp"
        arr = np.lib.format.open_memmap(tmp, mode="w+", dtype=np.float64, shape=shape)
        _reserve(tmp)
        os.replace(tmp, path)  # the map stays on the same file
        return arr

    def add_telemetry(self, name: str, shape: tuple[int, ...]) -> np.ndarray:
        """A new telemetry array (n_ctrl, *shape); in files, the index of names is rewritten atomically."""
        return self.add_telemetry_all({name: shape})[name]

    def add_telemetry_all(self, shapes: dict[str, tuple[int, ...]]) -> dict[str, np.ndarray]:
        """New telemetry arrays, one per name; in files, the index of names is rewritten once, atomically."""
        for name, shape in shapes.items():
            self.telemetry[name] = self._new(_file_name(name) + f"-{len(self.telemetry)}", (self.n_ctrl, *shape))
        if self.folder is not None:
            index = {k: f"{_file_name(k)}-{i}.npy" for i, k in enumerate(self.telemetry)}
            tmp = self.folder / f".{_TEL_INDEX}.tmp"
            tmp.write_text(json.dumps(index), encoding="utf-8")
            tmp.replace(self.folder / _TEL_INDEX)
        return self.telemetry

    @property
    def rows(self) -> int:
        return int(self.state[ROWS])

    def remove(self) -> None:
        """Delete the files (after the run's outputs are written)."""
        if self.folder is not None:
            shutil.rmtree(self.folder, ignore_errors=True)

    @classmethod
    def open(cls, folder: Path) -> RunLog | None:
        """The log a (dead) process left in ``folder``, read-only; None if there is none."""
        folder = Path(folder)
        try:
            obj = cls.__new__(cls)
            obj.folder = folder
            obj.state = np.load(folder / "state.npy", mmap_mode="r")
            obj.arrays = {name: np.load(folder / f"{name}.npy", mmap_mode="r") for name in FIELDS}
            obj.n_ctrl = int(obj.arrays["q"].shape[0])
            obj.telemetry = {}
            index = folder / _TEL_INDEX
            if index.is_file():
                for name, file in json.loads(index.read_text(encoding="utf-8")).items():
                    obj.telemetry[name] = np.load(folder / file, mmap_mode="r")
            return obj
        except (OSError, ValueError, EOFError):  # EOFError: a file being created (empty yet)
            return None
