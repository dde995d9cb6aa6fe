"""Every process a run started ends with the run: its worker's descendants, found without cgroups.

A worker process (tt3000.runner.execute.pool) starts a session of its own (``setsid``), marks its
environment with a token that every program it starts inherits, and on Linux becomes a child
subreaper (``PR_SET_CHILD_SUBREAPER``): a plug-in's orphaned grandchild, a double-forked daemon
included, is re-parented to the worker instead of init, so it stays the worker's descendant.  The
processes of a run are then, read from /proc: the worker's descendants, the members of its session,
and every process whose environment holds its token (which finds a daemon even after the worker
itself died).  :func:`end_run_processes` stops them all (SIGSTOP, so that none forks while they are
collected), then kills them (SIGKILL).  Without /proc (not Linux) only the session is killed.
"""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

#: The environment variable that marks the processes of a worker (its value: the worker's token).
TOKEN_ENV = "TT3000_WORKER_TOKEN"
_PROC = Path("/proc")


def become_subreaper() -> bool:
    """Make this process the reaper of its orphaned descendants (Linux); whether it worked."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes

        return ctypes.CDLL(None, use_errno=True).prctl(36, 1, 0, 0, 0) == 0  # PR_SET_CHILD_SUBREAPER
    except (OSError, AttributeError):
        return False


def _table() -> dict[int, tuple[int, int, str]]:
    """pid -> (parent pid, session id, state letter) of every process, from /proc."""
    out = {}
    try:
        entries = list(_PROC.iterdir())
    except OSError:
        return out
    for entry in entries:
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rfind(")") + 2:].split()
        out[int(entry.name)] = (int(fields[1]), int(fields[3]), fields[0])
    return out


def _has_token(pid: int, token: str) -> bool:
    try:
        env = (_PROC / str(pid) / "environ").read_bytes()
    except OSError:
        return False
    return f"{TOKEN_ENV}={token}".encode() in env.split(b"\0")


def _descendants_fast(root: int) -> set[int] | None:
    """``root``'s descendants from /proc/PID/task/TID/children (no scan of every process); None where
    the kernel does not provide those files."""
    found: set[int] = set()
    todo = [root]
    while todo:
        pid = todo.pop()
        try:
            tasks = list((_PROC / str(pid) / "task").iterdir())
        except OSError:
            continue
        for task in tasks:
            try:
                text = (task / "children").read_text()
            except FileNotFoundError:
                if pid == root:
                    return None
                continue
            except OSError:
                continue
            for c in map(int, text.split()):
                if c not in found:
                    found.add(c)
                    todo.append(c)
    return found


def run_processes(root: int, token: str | None, session: int | None = None) -> set[int]:
    """The live processes of the run of worker ``root`` (``root`` itself not included): its descendants,
    the members of ``session`` and the processes whose environment holds ``token``.

    For a live subreaper's own session (``root`` == ``session``, no token: the worker after a run) every
    member is a descendant, so the children files suffice, with no scan of every process."""
    if token is None and session == root == os.getpid():
        fast = _descendants_fast(root)
        if fast is not None:
            return fast - {root}
    table = _table()
    children: dict[int, list[int]] = {}
    for pid, (ppid, _sid, _st) in table.items():
        children.setdefault(ppid, []).append(pid)
    found: set[int] = set()
    todo = [root]
    while todo:
        for c in children.get(todo.pop(), []):
            if c not in found:
                found.add(c)
                todo.append(c)
    for pid, (_ppid, sid, _st) in table.items():
        if session is not None and sid == session:
            found.add(pid)
        elif token and pid not in found and _has_token(pid, token):
            found.add(pid)
    found.discard(root)
    found.discard(os.getpid())
    return {p for p in found if table.get(p, (0, 0, "Z"))[2] not in "ZX"}


def end_run_processes(root: int, token: str | None, session: int | None = None) -> list[int]:
    """Stop, then kill every process of the run of worker ``root`` (not ``root`` itself); the pids killed."""
    if not _PROC.is_dir():
        if session is not None and session != os.getpgrp():
            try:
                os.killpg(session, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        return []
    stopped: set[int] = set()
    for _ in range(50):  # until a scan finds nothing new (a stopped process cannot fork)
        new = run_processes(root, token, session) - stopped
        if not new:
            break
        for pid in new:
            try:
                os.kill(pid, signal.SIGSTOP)
            except (ProcessLookupError, PermissionError):
                pass
        stopped |= new
    for pid in stopped:
        try:
            os.kill(pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
    return sorted(stopped)


def reap_children() -> None:
    """Collect the exit status of every child of this process that has ended (no zombies left behind)."""
    while True:
        try:
            pid, _ = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            return
