"""One executor for every study: tasks (tt3000.runner.execute.task) in isolated local worker
processes (tt3000.runner.execute.pool), on Dask, or in this process.

MuJoCo's callbacks are process-global, so parallel runs are processes.  ``results`` yields one
result per task, in completion order; :func:`run_tasks` collects them in task order.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from tt3000.runner.config.errors import InputError, safe_str
from tt3000.runner.config.files import write_json
from tt3000.runner.execute.pool import WorkerPool
from tt3000.runner.execute.task import Backend, Task, execute_task, failed_metrics, write_files, write_run_spec

BACKENDS = ("local", "dask")
#: Seconds to wait for a dask scheduler at --address.
DASK_CONNECT_TIMEOUT_S = 10


class SerialBackend(Backend):
    """Every run in this process, one after the other (no isolation: a plug-in's os._exit ends it all)."""

    def results(self, tasks: list[Task], out_root: str | None) -> Iterator[dict[str, Any]]:
        for t in tasks:
            yield execute_task(t, out_root)


class DaskBackend(Backend):
    """Dask distributed: a scheduler ``address`` or a local cluster of ``workers`` processes."""

    def __init__(self, workers: int, address: str | None) -> None:
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise InputError(
                "--backend dask needs dask.distributed, which is not installed; "
                "install the extra: pip install 'tt3000-bench[dask]' (or use --backend local)"
            ) from None
        self._cluster = None
        self.client = None
        if address:
            try:
                self.client = Client(address, timeout=f"{DASK_CONNECT_TIMEOUT_S}s")
            except (OSError, TimeoutError, ValueError) as exc:
                raise InputError(f"--address {address!r}: cannot reach a dask scheduler there ({type(exc).__name__}: "
                                 f"{safe_str(exc)[:200]}); start one (dask scheduler) and give its tcp://HOST:PORT, "
                                 "or drop --address for a local dask cluster") from None
        else:
            import dask

            with dask.config.set({"distributed.worker.daemon": False}):  # so a worker may start a supervised child
                self._cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                             dashboard_address=None)
            self.client = Client(self._cluster)
        self._futures: list[Any] = []

    def check_files(self, tasks: list[Task]) -> None:
        """InputError unless every file-based controller of ``tasks`` is at the same path on every worker
        (a local cluster shares this machine's files; remote workers may not)."""
        from tt3000.runner.config.params import file_of_spec

        files = sorted({f for f in (file_of_spec(t.controller) for t in tasks) if f is not None})
        if not files or self.client is None:
            return

        def missing(paths: list[str]) -> list[str]:
            return [p for p in paths if not os.path.isfile(p)]

        try:
            per_worker = self.client.run(missing, files)
        except Exception as exc:  # noqa: BLE001 - the workers cannot be asked: refuse rather than fail every run
            raise InputError(f"the dask workers cannot be asked whether they hold {files[0]!r}: {safe_str(exc)}") from None
        absent = sorted({p for ps in per_worker.values() for p in ps})
        if absent:
            raise InputError(f"controller file {absent[0]!r} is not on the dask workers ({len(per_worker)} asked); copy "
                             "it to the same path on every worker machine, install it as a package with a "
                             "tt3000.controllers entry point, or use --backend local")

    def results(self, tasks: list[Task], out_root: str | None) -> Iterator[dict[str, Any]]:
        from dask.distributed import as_completed

        nonce = f"{os.getpid()}-{time.time_ns()}"
        files = out_root is not None  # the run's files come back to this process, which writes them
        futs = [self.client.submit(supervised_task, t, files, key=f"tt3000-{t.run_id}-{nonce}", pure=False)
                for t in tasks]
        self._futures = futs
        by_key = {f.key: t for f, t in zip(futs, tasks)}
        try:
            for fut in as_completed(futs):
                t = by_key[fut.key]
                try:
                    res = fut.result()
                except Exception as exc:  # noqa: BLE001 - a lost worker or a serialisation error
                    res = {"run_id": t.run_id, "status": "failed", "crashed": True,
                           "message": f"dask could not run it: {type(exc).__name__}: {safe_str(exc)}"}
                yield res
        except BaseException:
            self.abort()
            raise

    def abort(self) -> None:
        if self.client is None:
            return
        try:
            self.client.cancel(self._futures)
        except Exception:  # noqa: BLE001
            pass
        self.close()

    def close(self) -> None:
        client, self.client = self.client, None
        try:
            if client is not None:
                client.close()
        finally:
            if self._cluster is not None:
                self._cluster.close()
                self._cluster = None


def supervised_task(task: Task, return_files: bool) -> dict[str, Any]:
    """A task on a dask worker: in a supervised child process (tt3000.runner.execute.pool), as a local
    sweep runs it, so a plug-in that swallows the watchdog's stop (which works in a main thread only;
    dask runs tasks in threads), hangs, exits or crashes ends its own run only.  A worker that may
    not start children (a daemonic dask worker) runs the task in its own thread."""
    import multiprocessing as mp
    import shutil
    import tempfile

    from tt3000.runner.execute.pool import WorkerPool

    if mp.current_process().daemon:
        return execute_task(task, None, return_files)
    tmp = tempfile.mkdtemp(prefix="tt3000-dask-")
    pool = WorkerPool(1)
    try:
        res = next(iter(pool.results([task], tmp)))
        d = Path(tmp) / task.run_id
        if return_files and d.is_dir():
            res["files"] = {p.name: p.read_bytes() for p in sorted(d.iterdir()) if p.is_file()}
        return res
    finally:
        pool.close()
        shutil.rmtree(tmp, ignore_errors=True)


def check_executor(backend: str, address: str | None = None) -> None:
    """InputError unless ``backend`` and ``address`` can make an executor here (nothing is started)."""
    if backend not in BACKENDS:
        raise InputError(f"--backend {backend!r}: expected one of {', '.join(BACKENDS)}")
    if backend == "local" and address:
        raise InputError("--address is for --backend dask only")
    if backend == "dask":
        import importlib.util

        if importlib.util.find_spec("dask") is None or importlib.util.find_spec("distributed") is None:
            raise InputError("--backend dask needs dask.distributed, which is not installed; install the extra: "
                             "pip install 'tt3000-bench[dask]' (or use --backend local)")


def make_executor(backend: str, workers: int, address: str | None = None) -> Backend:
    """The executor for ``--backend`` and ``--workers``; InputError on a bad choice.

    ``local``: isolated worker processes (tt3000.runner.execute.pool), also for one worker, so a
    plug-in that crashes, exits or hangs ends its own run only.  ``inline``: this process, one run
    after the other (no isolation; for the Python API and tests).
    """
    if backend == "inline":
        return SerialBackend()
    check_executor(backend, address)
    if backend == "dask":
        return DaskBackend(workers, address)
    return WorkerPool(workers)


def run_tasks(tasks: list[Task], out_root: str | Path | None, executor: Backend,
              on_result: Any = None) -> list[dict[str, Any]]:
    """Every task through ``executor``; results in task order.  A crashed run is recorded as failed
    (its metrics.json written) like any other.  ``on_result(result)`` is called as each finishes."""
    root = Path(out_root) if out_root is not None else None
    by_id = {t.run_id: t for t in tasks}
    done: dict[str, dict[str, Any]] = {}
    for res in executor.results(tasks, str(root) if root is not None else None):
        task = by_id[res["run_id"]]
        if root is not None and res.get("files"):
            write_files(root, res["run_id"], res["files"])
        elif res.get("crashed"):
            res["metrics"] = failed_metrics(task, res["message"])
            if root is not None:
                d = root / res["run_id"]
                write_run_spec(d, task)
                write_json(d / "metrics.json", res["metrics"])
        done[res["run_id"]] = res
        if on_result is not None:
            on_result(res)
    return [done[t.run_id] for t in tasks]
