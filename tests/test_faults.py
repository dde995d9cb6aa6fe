"""Hostile plug-ins: each fault ends its run as failed, in bounded time, naming the controller, data kept.

Each test is a regression test of a fault found by trying the project as a hostile user would.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from tt3000.runner.results.timeseries import read_timeseries

FAULTS = textwrap.dedent("""
    import os, time
    import numpy as np
    from tt3000.controllers.base import ControllerBase

    class Base(ControllerBase):
        def update(self, t, dt, state, ref):
            return 100.0 * (ref.q_m - state.q) + 5.0 * (ref.qd_m - state.qd)

    class Swallows(Base):
        name = "swallows"
        def update(self, t, dt, state, ref):
            if t >= 0.05:
                while True:  # a retry loop that eats every exception, the watchdog's too
                    try:
                        time.sleep(0.01)
                    except BaseException:
                        pass
            return super().update(t, dt, state, ref)

    class StringTelemetry(Base):
        name = "string_telemetry"
        def telemetry(self):
            return "all good"

    class ShapeTelemetry(Base):
        name = "shape_telemetry"
        def update(self, t, dt, state, ref):
            self.t = t
            return super().update(t, dt, state, ref)
        def telemetry(self):
            return {"x": np.zeros(2) if self.t < 0.05 else np.zeros(3)}

    class ComplexTelemetry(ShapeTelemetry):
        name = "complex_telemetry"
        def telemetry(self):
            return {"x": np.zeros(2) if self.t < 0.05 else np.zeros(2) + 1j}

    class Interrupts(Base):
        name = "interrupts"
        def update(self, t, dt, state, ref):
            if t >= 0.05:
                raise KeyboardInterrupt
            return super().update(t, dt, state, ref)

    class Complex(Base):
        name = "complex"
        def update(self, t, dt, state, ref):
            return super().update(t, dt, state, ref) + 1j

    class Exits(Base):
        name = "exits"
        def update(self, t, dt, state, ref):
            if t >= 0.05:
                os._exit(7)
            return super().update(t, dt, state, ref)
""")


@pytest.fixture
def plugin(tmp_path):
    path = tmp_path / "faults.py"
    path.write_text(FAULTS)
    return path


#: Swallows sleeps (it uses no CPU), so only the hang limit ends it: a short one here (docs/limits.md).
HANG = {"TT3000_LIMITS": "hang_s=2"}


def tt3000(*args, cwd, timeout=600, env=None):
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "tt3000", *args], capture_output=True, text=True, cwd=cwd,
                       timeout=timeout, env={**os.environ, "RERUN_ANALYTICS": "0", **(env or {})})
    return r, time.monotonic() - t0


RUN = ["--scenario", "paper", "--set", "duration=0.2", "--no-record"]


def _rows_up_to(out: Path, t_last: float) -> None:
    ts = read_timeseries(out)
    np.testing.assert_allclose(ts["t"], np.arange(int(round(t_last / 0.001)) + 1) * 0.001, atol=1e-12)
    assert not (out / ".partial").exists()


@pytest.mark.parametrize("cls, fragment, t_last", [
    ("StringTelemetry", "telemetry() returned str", None),
    ("ShapeTelemetry", "telemetry 'x' changed from shape (2,)", 0.049),
    ("ComplexTelemetry", "telemetry 'x' changed from shape (2,) (real numbers) to ndarray of complex128", 0.049),
    ("Interrupts", "raised KeyboardInterrupt (not a Ctrl-C", 0.049),
    ("Complex", "returned ndarray of complex128", None),
    ("Exits", "exited with code 7", 0.049),
])
def test_run_ends_failed_naming_the_controller_with_its_data(plugin, tmp_path, cls, fragment, t_last):
    out = tmp_path / "run"
    r, _ = tt3000("run", "--controller", f"{plugin}:{cls}", *RUN, "--out", str(out), cwd=tmp_path)
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stdout + r.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "failed" and fragment in metrics["message"] and cls in metrics["message"]
    assert metrics["ended_by"] == "controller"  # its own failure, not a limit of the runner
    assert fragment in r.stdout
    if t_last is not None:
        _rows_up_to(out, t_last)
    assert (out / "config.json").is_file()


def test_an_update_that_swallows_the_watchdog_is_ended_in_bounded_time(plugin, tmp_path):
    """Ended (the command returns: the subprocess timeout bounds it) after the hang limit plus the grace."""
    out = tmp_path / "run"
    r, _ = tt3000("run", "--controller", f"{plugin}:Swallows", *RUN, "--out", str(out), cwd=tmp_path, env=HANG)
    assert r.returncode == 1 and "Traceback" not in r.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "failed" and "Swallows" in metrics["message"] and metrics["ended_by"] == "limit"
    assert "did not return" in metrics["message"] and "ignored the watchdog" in metrics["message"]
    _rows_up_to(out, 0.049)


def test_a_sweep_goes_on_past_every_fault_and_resumes_cleanly(plugin, tmp_path):
    out = tmp_path / "sweep"
    args = ["sweep", "--controller", "pd", *(f"--controller={plugin}:{c}" for c in
            ("Swallows", "StringTelemetry", "ShapeTelemetry", "Interrupts", "Complex", "Exits")),
            "--scenario", "suite-nominal", "--set", "duration=0.2", "--workers", "2", "--quiet", "--out", str(out)]
    r, _ = tt3000(*args, cwd=tmp_path, env=HANG)
    assert r.returncode == 0, r.stderr  # failed runs are results; Ctrl-C raised by a plug-in is not the user's
    import csv

    with open(out / "index.csv", encoding="utf-8") as f:
        rows = {row["controller"].rpartition(":")[2]: row for row in csv.DictReader(f)}
    assert rows["pd"]["status"] == "ok"
    for cls in ("Swallows", "StringTelemetry", "ShapeTelemetry", "Interrupts", "Complex", "Exits"):
        assert rows[cls]["status"] == "failed" and cls in rows[cls]["message"], cls
    again, _ = tt3000(*args, cwd=tmp_path, env=HANG)
    assert again.returncode == 0 and "ran 0" in again.stdout


def _children(pid: int) -> set[int]:
    out = set()
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.add(int(d.name))
    return out


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc to find the worker processes")
def test_workers_end_when_the_sweep_is_killed(plugin, tmp_path):
    """kill -9 of a sweep leaves no worker behind (they used to live on for a minute and more)."""
    out = tmp_path / "sweep"
    p = subprocess.Popen([sys.executable, "-m", "tt3000", "sweep", "--controller", f"{plugin}:Swallows",
                          "--scenario", "suite-nominal", "--seeds", "2",
                          "--set", "duration=0.2", "--workers", "2", "--quiet", "--out", str(out)], cwd=tmp_path,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    workers: set[int] = set()
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(workers) < 2:
        workers = _children(p.pid)
        time.sleep(0.1)
    assert len(workers) >= 2, "the sweep did not start its workers"
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    deadline = time.monotonic() + 5
    alive = workers
    while time.monotonic() < deadline and alive:
        alive = {w for w in alive if Path(f"/proc/{w}").exists() and "Z" not in
                 (Path(f"/proc/{w}/stat").read_text().rsplit(")", 1)[1].split()[0:1] or ["Z"])}
        time.sleep(0.1)
    assert not alive, f"workers {sorted(alive)} outlived their killed parent"


def test_workers_are_forked_only_from_a_process_without_threads_that_could_hold_a_lock():
    """The pool forks its workers (they start at once, with every module inherited) only where that is
    safe: no Python thread but the main one, and rerun (native threads without fork handlers) not
    loaded; otherwise it spawns them.  numpy's BLAS pool (a native thread with fork handlers) does not
    prevent forking on Python 3.11."""
    code = textwrap.dedent("""
        import sys, threading
        import numpy
        from tt3000.runner.execute import pool
        plain = pool._context().get_start_method()
        stop = threading.Event()
        t = threading.Thread(target=stop.wait); t.start()
        threaded = pool._context().get_start_method()
        stop.set(); t.join()
        after = pool._context().get_start_method()
        import rerun
        print(plain, threaded, after, pool._context().get_start_method())
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    plain, threaded, after, with_rerun = r.stdout.split()
    if sys.platform.startswith("linux") and sys.version_info < (3, 12):
        assert plain == after == "fork"
    assert threaded == "spawn" and with_rerun == "spawn"
