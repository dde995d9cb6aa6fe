"""Local worker processes that isolate every run from every other and from the command itself.

Each worker runs one task at a time and logs its rows into files (tt3000.runner.sim.runlog) that
outlive it.  The supervising process watches each worker:

* a worker that dies mid-run (``os._exit`` in a plug-in, a crash in native code, a kill) ends that
  run only: its rows are read back from the files and the run is recorded as failed, naming the
  controller and the exit code;
* a run whose plug-in call does not return (it swallows the in-process watchdog's exception, or
  hangs in C code) is ended when the worker's main thread has used the call's CPU-time limit and as
  much again (at least GRACE_S more), or the call is older than the hang limit plus GRACE_S
  (tt3000.runner.sim.limits, docs/limits.md): the worker is killed and the run recorded the same
  way; the construction and ``configure`` of the controller (before its run log exists) count as one
  call with the load allowance;
* every process a run started ends with it (tt3000.runner.execute.reaper): each worker is a session
  of its own and a child subreaper, and after each task (or when it is killed) its descendants, its
  session and the processes carrying its token are killed;
* workers end with their parent: a worker of a parent that is killed (even with SIGKILL) exits
  within half a second (Linux's parent-death signal, and a poll of the parent's pid elsewhere).

No multiprocessing queues or semaphores are used (so no resource-tracker process either): one pipe
per worker.  Workers are forked where that is safe (a single-threaded parent on Linux: a worker
starts in milliseconds with everything imported), spawned otherwise.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
from collections import deque
from collections.abc import Iterator
from multiprocessing.connection import wait
from pathlib import Path
from typing import Any

import numpy as np

from tt3000.runner.config.files import write_json
from tt3000.runner.config.process import die_with_parent
from tt3000.runner.execute import reaper
from tt3000.runner.execute.task import RUN_SPEC, Backend, Task, execute_task, failed_metrics, write_run_spec
from tt3000.runner.sim.limits import ENDED_BY_LIMIT, Limits

#: Extra seconds (CPU for the CPU limits, wall clock for the hang limit) beyond a limit that the
#: in-process watchdog applies before the supervisor kills the worker.
GRACE_S = 5.0
LOG_DIR = ".partial"
_CLK_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def update_limit(task: Task, limits: Limits | None = None) -> float:
    """The CPU-time limit of one update in this task, as the in-process watchdog applies it."""
    dt = float(task.scenario.get("control_dt", 0.001))
    return (limits or Limits.from_env()).update_cpu(dt)


def main_thread_cpu(pid: int) -> float | None:
    """CPU seconds (user + system) the main thread of process ``pid`` has used; None where unknown."""
    try:
        stat = Path(f"/proc/{pid}/task/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat[stat.rfind(")") + 2:].split()
    return (int(fields[11]) + int(fields[12])) / _CLK_TCK


def _os_threads() -> int:
    try:
        return len(os.listdir("/proc/self/task"))
    except OSError:
        return 0


def _fork_is_safe() -> bool:
    """Whether workers may be forked: no Python thread but the main one (a thread of ours, of dask or of
    rerun could hold a lock a forked child then waits on forever).  Native thread pools that register
    fork handlers do not count: OpenBLAS's (numpy starts one thread per extra core at import, so every
    process of this project has one) and jemalloc's background thread (pyarrow).  Python 3.12 and later
    warn on any fork of a process with more than one OS thread, so there only a process with one forks.
    rerun's native threads (a recording written in this process) register no such handlers: a process
    that has imported rerun spawns its workers."""
    if threading.active_count() != 1 or "rerun_bindings" in sys.modules:
        return False
    return sys.version_info < (3, 12) or _os_threads() == 1


def _preload() -> None:
    """Import in the parent what every run imports, so that forked workers inherit it: paid once, not
    once per worker (half a second each: the simulation's modules and pyarrow's Parquet writer)."""
    import tt3000.runner.execute.experiment  # noqa: F401
    import tt3000.runner.results.timeseries  # noqa: F401

    try:
        import pyarrow.parquet  # noqa: F401
    except ImportError:  # CSV time series still work
        pass


def _context() -> Any:
    if sys.platform.startswith("linux") and "fork" in mp.get_all_start_methods() and _fork_is_safe():
        return mp.get_context("fork")
    return mp.get_context("spawn")


def _die_with_parent(parent: int) -> None:
    """End this process when ``parent`` ends (even by SIGKILL)."""
    die_with_parent(parent)

    def watch() -> None:
        while True:
            time.sleep(0.5)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="tt3000-parent-watch", daemon=True).start()


def _worker_main(conn: Any, parent: int, token: str) -> None:
    _die_with_parent(parent)
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):  # the parent decides what they do
        signal.signal(sig, signal.SIG_IGN)
    # A session of its own, a subreaper, a token in the environment: the run's processes can be found.
    try:
        os.setsid()
    except OSError:
        pass
    reaper.become_subreaper()
    os.environ[reaper.TOKEN_ENV] = token
    os.environ.setdefault("MUJOCO_GL", "disable")
    me = os.getpid()
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        task, out_root, log_dir = msg
        res = execute_task(task, out_root, log_dir=log_dir)
        # Whatever the plug-in started ends with its run (a child, a daemon; docs/limits.md).
        reaper.end_run_processes(me, None, me)  # a subreaper: every descendant is in its tree
        reaper.reap_children()
        try:
            conn.send(res)
        except (BrokenPipeError, OSError):
            return


class _Worker:
    def __init__(self, ctx: Any) -> None:
        self.conn, child = ctx.Pipe()
        self.token = f"{os.getpid()}-{time.monotonic_ns()}-{id(self)}"
        self.process = ctx.Process(target=_worker_main, args=(child, os.getpid(), self.token), name="tt3000-worker",
                                   daemon=True)
        self.process.start()
        child.close()
        self.task: Task | None = None
        self.log_dir: Path | None = None
        self.out_root: str | None = None
        self.since = 0.0
        self._state: Any = None
        self.seen: Any = None  # the plug-in call the supervisor last looked at, and the worker's CPU then
        self.cpu0 = 0.0

    def send(self, task: Task, out_root: str | None, log_dir: Path) -> None:
        self.task, self.out_root, self.log_dir = task, out_root, log_dir
        self.since = time.monotonic()
        self._state = None
        self.seen = None
        self.conn.send((task, out_root, str(log_dir)))

    def call(self) -> tuple[float, float]:
        """The plug-in call running now: (monotonic() at its start, its CPU-time limit in s), from the run
        log's state; (0, 0) between calls; (-1, 0) before the log exists (constructing, configuring)."""
        if self._state is None:
            try:
                self._state = np.load(self.log_dir / "state.npy", mmap_mode="r")  # type: ignore[operator]
            except (OSError, ValueError, EOFError):  # EOFError: the file exists, empty yet
                return -1.0, 0.0  # no log yet: the worker is still constructing the run
        return float(self._state[1]), float(self._state[3])

    def heartbeat(self) -> float:
        """monotonic() at the start of the plug-in call running now (0: none, -1: no run log yet)."""
        return self.call()[0]

    def kill(self) -> None:
        """Kill the worker and every process its run started."""
        pid = self.process.pid
        if self.process.is_alive() and pid is not None:
            try:
                os.kill(pid, signal.SIGSTOP)  # frozen, it starts nothing more while its processes are collected
            except (ProcessLookupError, PermissionError):
                pass
        if pid is not None:
            reaper.end_run_processes(pid, self.token, pid)
        if self.process.is_alive():
            self.process.kill()
        self.process.join(timeout=10)
        self.conn.close()


_ENDING = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def _wait_unless_ours(objects: list[Any], timeout: float, busy: list[_Worker]) -> list[Any]:
    """``wait(objects, timeout)``, with INT, TERM and HUP held meanwhile and then looked at: one that a
    worker sent (a plug-in signalling its parent) is ignored with a warning; any other is delivered
    as usual (Ctrl-C).  Off the main thread, or without sigtimedwait, a plain wait."""
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "sigtimedwait"):
        return wait(objects, timeout=timeout)
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, _ENDING)
    real: list[int] = []
    try:
        ready = wait(objects, timeout=timeout)
        while True:
            info = signal.sigtimedwait(_ENDING, 0)
            if info is None:
                break
            sender = next((w for w in busy if w.process.pid == info.si_pid), None)
            if sender is not None and sender.task is not None:
                print(f"tt3000: warning: controller {sender.task.controller!r} (worker pid {info.si_pid}) sent "
                      f"{signal.Signals(info.si_signo).name} to tt3000; ignored", file=sys.stderr)
            else:
                real.append(info.si_signo)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)
    for signo in dict.fromkeys(real):
        signal.raise_signal(signo)  # as if it had arrived now
    return ready


class WorkerPool(Backend):
    """``workers`` isolated local processes; see the module docstring."""

    def __init__(self, workers: int, grace: float = GRACE_S, limits: Limits | None = None) -> None:
        self.n = max(1, int(workers))
        self.grace = grace
        self.limits = limits or Limits.from_env()
        self._ctx = _context()
        if self._ctx.get_start_method() == "fork":
            _preload()
        self._workers: list[_Worker] = []
        self._tmp: str | None = None
        #: Ctrl-C (or SIGTERM, SIGHUP) ends the runs in flight as failed with their rows so far (in
        #: :attr:`salvaged`) instead of abandoning them (``tt3000 run``).
        self.salvage_interrupted = False
        self.salvaged: list[dict[str, Any]] = []

    def _log_dir(self, task: Task, out_root: str | None) -> Path:
        if out_root is not None:
            return Path(out_root) / task.run_id / LOG_DIR
        if self._tmp is None:
            self._tmp = tempfile.mkdtemp(prefix="tt3000-logs-")
        return Path(self._tmp) / task.run_id

    def _stuck(self, w: _Worker) -> str | None:
        """Why worker w must be ended now, or None: its plug-in call is past a limit and the in-process
        watchdog did not end it (the call swallowed the watchdog's exception, or is stuck in C code)."""
        now = time.monotonic()
        hb, cpu_limit = w.call()
        if hb == 0:
            return None  # no plug-in call runs
        if hb < 0:  # importing, constructing, configuring: the load allowance
            key, started, cpu_limit, what = ("setup", w.since), w.since, self.limits.load_cpu_s, "construction or configure"
        else:
            key, started, what = hb, hb, "one call"
        cpu = main_thread_cpu(w.process.pid) if w.process.pid is not None else None
        if key != w.seen:
            w.seen, w.cpu0 = key, cpu or 0.0
        used = (cpu - w.cpu0) if cpu is not None else 0.0
        if used > cpu_limit + max(self.grace, cpu_limit):
            return (f"used {used:.0f} s of CPU time in {what}, past its limit of {cpu_limit:g} s (it ignored the "
                    "watchdog's stop); its process was ended")
        if now - started > self.limits.hang_s + self.grace:
            return (f"did not return from {what} for {now - started:.0f} s, past the hang limit of "
                    f"{self.limits.hang_s:g} s (it ignored the watchdog's stop); its process was ended")
        return None

    def results(self, tasks: list[Task], out_root: str | None) -> Iterator[dict[str, Any]]:
        todo = deque(tasks)
        while len(self._workers) < min(self.n, max(len(tasks), 1)):
            self._workers.append(_Worker(self._ctx))
        try:
            while todo or any(w.task is not None for w in self._workers):
                for i, w in enumerate(self._workers):
                    if w.task is None and todo:
                        t = todo.popleft()
                        try:
                            w.send(t, out_root, self._log_dir(t, out_root))
                        except (BrokenPipeError, OSError):  # it died while idle: a fresh one takes the task
                            w.kill()
                            self._workers[i] = w = _Worker(self._ctx)
                            w.send(t, out_root, self._log_dir(t, out_root))
                busy = [w for w in self._workers if w.task is not None]
                ready = _wait_unless_ours([w.conn for w in busy] + [w.process.sentinel for w in busy], 0.25, busy)
                for i, w in enumerate(list(self._workers)):
                    if w.task is None:
                        continue
                    res = None
                    if w.conn in ready:
                        try:
                            res = w.conn.recv()
                        except (EOFError, OSError):
                            res = None
                    if res is not None:
                        w.task = None
                        yield res
                        continue
                    why, ended_by = None, "controller"
                    if not w.process.is_alive() or w.process.sentinel in ready:
                        w.process.join(timeout=5)
                        code = w.process.exitcode
                        how = f"was killed by signal {-code}" if code is not None and code < 0 else f"exited with code {code}"
                        why = (f"the worker process {how} during the run (os._exit or sys.exit in the controller, or "
                               "a crash in native code)")
                    else:
                        why, ended_by = self._stuck(w), ENDED_BY_LIMIT
                    if why is None:
                        continue
                    task = w.task
                    w.kill()
                    self._workers[i] = _Worker(self._ctx)
                    yield salvage(task, w.out_root, w.log_dir, why, ended_by)  # type: ignore[arg-type]
        except KeyboardInterrupt as exc:
            if self.salvage_interrupted:
                from tt3000.runner.config.errors import interruption

                self.salvaged = self.interrupt(f"interrupted ({interruption(exc)})")
            else:
                self.abort()
            raise
        except BaseException:
            self.abort()
            raise

    def interrupt(self, message: str = "interrupted (Ctrl-C)") -> list[dict[str, Any]]:
        """End every run in flight now and record it as failed with its rows so far, its metrics.json
        marked ``"ended_by": "interrupt"`` (``tt3000 run``'s Ctrl-C)."""
        out = []
        for w in self._workers:
            if w.task is not None:
                task, root, log = w.task, w.out_root, w.log_dir
                w.kill()
                w.task = None
                out.append(salvage(task, root, log, message, "interrupt"))  # type: ignore[arg-type]
        self.abort()
        return out

    def close(self) -> None:
        for w in self._workers:
            try:
                w.conn.send(None)
            except (BrokenPipeError, OSError):
                pass
        for w in self._workers:
            w.process.join(timeout=10)
            if w.process.is_alive():
                w.kill()
            else:
                w.conn.close()
        self._workers = []
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None

    def abort(self) -> None:
        """Kill every worker now; runs in flight are abandoned (they have no metrics.json)."""
        for w in self._workers:
            w.kill()
            if w.log_dir is not None:
                shutil.rmtree(w.log_dir, ignore_errors=True)
        self._workers = []
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None


def salvage(task: Task, out_root: str | None, log_dir: Path, why: str,
            ended_by: str = "controller") -> dict[str, Any]:
    """The result of a run whose worker died or was ended: failed, naming the controller, its rows kept.

    ``ended_by`` (metrics.json): "controller" (the worker died), "limit" (a limit), "interrupt"."""
    from tt3000.runner.config.scenario import from_dict
    from tt3000.runner.results.metrics import run_metrics
    from tt3000.runner.results.timeseries import write_timeseries
    from tt3000.runner.sim.loop import result_of
    from tt3000.runner.sim.result import SimResult
    from tt3000.runner.sim.runlog import RunLog

    message = f"controller '{task.controller}': {why}"
    log = RunLog.open(log_dir)
    try:
        scenario = from_dict(task.scenario, task.scenario_source)
    except Exception:  # noqa: BLE001 - the task was valid when planned; be safe
        scenario = None
    if log is None or scenario is None or log.rows == 0:
        result = SimResult.empty("failed", message, ended_by)
    else:
        t_end = log.rows * float(scenario.control_dt)
        result = result_of(log, scenario, "failed", message, t_end=t_end if math.isfinite(t_end) else None,
                           ended_by=ended_by)
    metrics = (run_metrics(result, scenario, task.controller) if scenario is not None
               else failed_metrics(task, message, ended_by))
    metrics["timing"] = {}
    if out_root is not None:
        d = Path(out_root) / task.run_id
        try:
            if task.identity is not None and not (d / RUN_SPEC).is_file():
                write_run_spec(d, task)
            if result.n_rows:
                try:
                    config = json.loads((d / "config.json").read_text(encoding="utf-8"))
                except (OSError, ValueError):
                    config = None
                write_timeseries(d, result, task.csv, config)
            write_json(d / "metrics.json", metrics)
        except OSError as exc:  # a full disk: the run stays unfinished (no metrics.json), the command goes on
            message += f"; its files cannot be written: {exc.strerror or exc}"
            metrics["message"] = message
    shutil.rmtree(log_dir, ignore_errors=True)
    return {"run_id": task.run_id, "status": "failed", "message": message, "metrics": metrics, "files": None,
            "result": result if task.keep_result else None}


class Interrupted(Exception):
    """Ctrl-C during :func:`run_isolated`; ``result`` is the run's result with its rows so far."""

    def __init__(self, result: dict[str, Any]) -> None:
        super().__init__(result.get("message", "interrupted"))
        self.result = result


def check_isolated(controller: str, params: dict[str, Any], scenario: Any) -> dict[str, Any]:
    """Import, construct and configure the controller in a worker process of its own, under the load
    allowance and the hang limit (docs/limits.md); nothing is written.  The result's status: "ok" (the
    run may start), "bad_input" (``message``, and ``error``: the InputError's class name) or "failed"
    (the plug-in hung, exited or crashed while loading: ``message`` and ``metrics`` say so)."""
    task = Task.of("check", controller, params, scenario, check_only=True)
    pool = WorkerPool(1)
    try:
        return next(iter(pool.results([task], None)))
    except KeyboardInterrupt:
        pool.interrupt()
        raise
    finally:
        pool.close()


def run_isolated(controller: str, params: dict[str, Any], scenario: Any, out_dir: Path, record: bool,
                 csv: bool = False) -> dict[str, Any]:
    """One run (as ``tt3000 run``) in a worker process of its own, into ``out_dir``; its result dict.

    Whatever the plug-in does (raise, exit, crash, hang), this returns with the run failed and its
    rows kept.  Ctrl-C raises Interrupted, the run having been recorded as failed ("interrupted").
    """
    out_dir = Path(out_dir).resolve()
    task = Task.of(out_dir.name, controller, params, scenario, record=record, csv=csv)
    pool = WorkerPool(1)
    pool.salvage_interrupted = True
    try:
        return next(iter(pool.results([task], str(out_dir.parent))))
    except KeyboardInterrupt as exc:
        done = pool.salvaged
        err = Interrupted(done[0] if done else {"message": "interrupted"})
        err.signum = getattr(exc, "signum", signal.SIGINT)
        raise err from None
    finally:
        pool.close()
