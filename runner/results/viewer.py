"""Open a rerun recording: the desktop viewer where there is a display, or the web viewer in a browser.

Self-contained on purpose (the standard library and the ``rerun`` executable that rerun-sdk installs;
no other runner module), so any command can use it.  ``serve_web`` runs ``rerun FILE --serve-web`` in a
process group of its own and stops that whole group on every way out: the ``rerun`` of a virtual
environment is a Python wrapper around a native binary, and stopping only the wrapper would leave the
binary serving.
"""

from __future__ import annotations

import errno
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import sysconfig
import tempfile
import time
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tt3000.runner.config.errors import InputError
from tt3000.runner.config.process import die_with_parent

INSTALL_HINT = "install rerun-sdk into this Python environment: python -m pip install rerun-sdk"
#: How long serve_web waits for the page to answer before it gives up.
START_TIMEOUT_S = 60.0
#: How long the server gets to exit after SIGTERM before its group is killed.
STOP_TIMEOUT_S = 5.0


#: Asks the local server directly, whatever http_proxy says.
_DIRECT = urllib.request.build_opener(urllib.request.ProxyHandler({}))


class ViewerError(InputError):
    """The viewer cannot be started: rerun is missing, a port is taken, the server failed."""


class _Stop(Exception):
    """SIGTERM or SIGHUP arrived while serving."""


def find_rerun() -> str:
    """Path of the ``rerun`` executable of this Python environment, else the one on PATH.

    The environment's own scripts folder comes first (a venv's bin/ or Scripts/, which holds
    ``sys.executable``), so ``tt3000 replay`` works without activating the venv and never picks up
    another environment's (possibly incompatible) rerun.  Raises ViewerError if there is none.
    """
    names = ("rerun.exe", "rerun") if os.name == "nt" else ("rerun",)
    folders = [Path(sys.executable).parent, Path(sysconfig.get_path("scripts"))]
    for folder in folders:
        for name in names:
            exe = folder / name
            if exe.is_file() and os.access(exe, os.X_OK):
                return str(exe)
    found = shutil.which("rerun")
    if found:
        return found
    raise ViewerError(f"the rerun viewer (command 'rerun', from rerun-sdk) is not installed next to "
                      f"{sys.executable} nor on PATH; {INSTALL_HINT}")


def has_display() -> bool:
    """True where a desktop window can open (X11 or Wayland, or macOS and Windows)."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def open_native(path: str | os.PathLike[str]) -> int:
    """Open ``path`` in the desktop viewer and wait until it is closed; its exit code."""
    path = _recording(path)
    if not has_display():
        raise ViewerError("no display here (DISPLAY and WAYLAND_DISPLAY are unset), so the desktop viewer "
                          f"cannot open; serve it to a browser instead: tt3000 replay --web {path}")
    return subprocess.call([find_rerun(), str(path)])


def web_url(host: str, port: int, grpc_port: int) -> str:
    """The address of the served viewer, with the recording's gRPC proxy as its ``url`` parameter."""
    h = _client_host(host)
    proxy = f"rerun+http://{h}:{grpc_port}/proxy"
    return f"http://{h}:{port}/?url={urllib.parse.quote(proxy, safe='')}"


def serve_web(
    path: str | os.PathLike[str],
    port: int = 9090,
    grpc_port: int | None = None,
    host: str = "127.0.0.1",
    ready: Callable[[str], None] | None = None,
    *,
    timeout: float = START_TIMEOUT_S,
) -> int:
    """Serve ``path`` in rerun's web viewer at http://host:port until Ctrl-C or SIGTERM; 0 when stopped so.

    Runs ``rerun FILE --serve-web --bind HOST --web-viewer-port PORT --port GRPC_PORT`` (the viewer
    page on ``port``, the recording's gRPC proxy on ``grpc_port``, a free port when None; port 0 picks
    a free one too).  Prints the URL, waits until the page answers over HTTP, calls ``ready(url)``,
    then blocks.  On Ctrl-C, SIGTERM, SIGHUP, an exception in ``ready``, or the server's own exit, the
    server's whole process group is stopped before this returns.  ViewerError: a port is in use, or
    the server did not answer within ``timeout`` s, or it exited by itself, before or after it was
    ready (the message holds its stderr).
    """
    path = _recording(path)
    exe = find_rerun()
    port = _free_port(host) if port == 0 else int(port)
    grpc_port = _free_port(host) if not grpc_port else int(grpc_port)
    if port == grpc_port:
        raise ViewerError(f"the web viewer port and the gRPC port are both {port}; give two different ports")
    for p, what in ((port, "web viewer"), (grpc_port, "gRPC")):
        _check_port_free(host, p, what)

    url = web_url(host, port, grpc_port)
    exe = _native(exe)
    cmd = [exe, str(path), "--serve-web", "--bind", host, "--web-viewer-port", str(port), "--port", str(grpc_port)]
    err = tempfile.TemporaryFile()
    group: dict[str, object] = {}
    if os.name == "nt":
        group["creationflags"] = subprocess.CREATE_NEW_PROCESS_GROUP  # type: ignore[attr-defined]
    else:  # its own session and process group (Ctrl-C does not reach it), ended with this process
        group["preexec_fn"] = _die_with(os.getpid())
    previous = _install_stop_handlers()
    proc: subprocess.Popen[bytes] | None = None
    try:
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err, **group)  # type: ignore[call-overload]
        print(f"serving {path} at {url}  (Ctrl-C to stop)", flush=True)
        _wait_until_answering(proc, url, timeout, err, port, grpc_port)
        if ready is not None:
            ready(url)
        while True:
            try:
                rc = proc.wait(timeout=0.5)
            except subprocess.TimeoutExpired:
                continue
            raise ViewerError(f"the rerun web viewer stopped by itself (exit code {rc}): {_tail(err)}")
    except KeyboardInterrupt:
        return 130  # as every command ends on Ctrl-C (README's exit codes)
    except _Stop as stop:
        return 128 + int(stop.args[0]) if stop.args else 143
    finally:
        _quiet_handlers(previous)  # a second Ctrl-C or SIGTERM must not cut the clean-up short
        try:
            if proc is not None:
                _stop_group(proc)
        finally:
            _restore_handlers(previous)
            err.close()


# -------------------------------------------------------------------------------------------------
# helpers


def _recording(path: str | os.PathLike[str]) -> Path:
    p = Path(path)
    if not p.is_file():
        raise ViewerError(f"recording {str(p)!r} does not exist")
    return p


def _client_host(host: str) -> str:
    """Where a browser on this machine reaches a server bound to ``host``."""
    if host in ("", "0.0.0.0"):
        return "127.0.0.1"
    if host == "::":
        return "[::1]"
    return f"[{host}]" if ":" in host else host


def _family(host: str) -> socket.AddressFamily:
    return socket.AF_INET6 if ":" in host else socket.AF_INET


def _free_port(host: str) -> int:
    with socket.socket(_family(host), socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def _check_port_free(host: str, port: int, what: str) -> None:
    """ViewerError naming the port if something listens on it (a bind test, as the server does it)."""
    if not 0 < port < 65536:
        raise ViewerError(f"the {what} port must be 1..65535, got {port}")
    with socket.socket(_family(host), socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server binds: TIME_WAIT is no conflict
        try:
            s.bind((host, port))
        except OSError as exc:
            if exc.errno in (errno.EADDRINUSE, getattr(errno, "WSAEADDRINUSE", -1)):
                raise ViewerError(f"port {port} ({what}) on {host} is already in use; stop what is serving "
                                  "there or choose another port") from None
            raise ViewerError(f"cannot use port {port} ({what}) on {host}: {exc.strerror or exc}") from None


def _wait_until_answering(proc: subprocess.Popen[bytes], url: str, timeout: float, err: object,
                          port: int, grpc_port: int) -> None:
    page = url.split("?", 1)[0]
    deadline = time.monotonic() + timeout
    while True:
        rc = proc.poll()
        if rc is not None:
            text = _tail(err)
            if "in use" in text.lower():
                raise ViewerError(f"the rerun web viewer could not listen on port {port} or {grpc_port} "
                                  f"(in use): {text}")
            raise ViewerError(f"the rerun web viewer exited at start (exit code {rc}): {text or 'no output'}")
        try:
            with _DIRECT.open(page, timeout=2.0) as r:
                if r.status == 200:
                    return
        except (urllib.error.URLError, ConnectionError, TimeoutError, OSError):
            pass
        if time.monotonic() > deadline:
            raise ViewerError(f"the rerun web viewer did not answer at {page} within {timeout:g} s: "
                              f"{_tail(err) or 'no output'}")
        time.sleep(0.1)


def _tail(err: object, limit: int = 4000) -> str:
    """The server's stderr so far (its last ``limit`` characters), without terminal colour codes."""

    f = err  # a binary temporary file
    try:
        f.flush()  # type: ignore[attr-defined]
        f.seek(0)  # type: ignore[attr-defined]
        text = f.read().decode("utf-8", "replace")  # type: ignore[attr-defined]
    except (OSError, ValueError):
        return ""
    text = re.sub(r"\x1b\[[0-9;]*m", "", text).strip()
    return text[-limit:]


def _group_alive(pgid: int) -> bool:
    """True while a process of group ``pgid`` runs (zombies, already dead, do not count)."""
    proc = Path("/proc")
    if proc.is_dir():
        for entry in proc.iterdir():
            if not entry.name.isdigit():
                continue
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            fields = stat[stat.rfind(")") + 2:].split()  # after "pid (comm) ": state ppid pgrp ...
            if len(fields) > 2 and int(fields[2]) == pgid and fields[0] not in ("Z", "X"):
                return True
        return False
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _stop_group(proc: subprocess.Popen[bytes]) -> None:
    """Stop the server's whole process group: SIGTERM, then SIGKILL after STOP_TIMEOUT_S."""
    if os.name == "nt":
        subprocess.run(["taskkill", "/F", "/T", "/PID", str(proc.pid)], capture_output=True, check=False)
        proc.wait()
        return
    pgid = proc.pid  # start_new_session: the child leads its own group
    for sig, grace in ((signal.SIGTERM, STOP_TIMEOUT_S), (signal.SIGKILL, STOP_TIMEOUT_S)):
        try:
            os.killpg(pgid, sig)
        except ProcessLookupError:
            pass
        deadline = time.monotonic() + grace
        while time.monotonic() < deadline:
            if proc.poll() is not None and not _group_alive(pgid):
                return
            time.sleep(0.05)
    proc.wait()


def _native(wrapper: str) -> str:
    """The native viewer binary behind rerun-sdk's Python ``rerun`` script, when it is this environment's
    (one process, which the parent-death signal can reach: the script's own child would outlive it);
    else the script."""
    import importlib.util

    if Path(wrapper).parent not in (Path(sys.executable).parent, Path(sysconfig.get_path("scripts"))):
        return wrapper
    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin:
        exe = Path(spec.origin).parent / ("rerun.exe" if os.name == "nt" else "rerun")
        if exe.is_file() and os.access(exe, os.X_OK):
            return str(exe)
    return wrapper


def _die_with(parent: int) -> Any:
    """preexec_fn of the server: it gets SIGKILL when this process ends, even by SIGKILL (Linux's
    PR_SET_PDEATHSIG); in a session of its own (Ctrl-C in the terminal does not reach it)."""

    def setup() -> None:
        os.setsid()
        die_with_parent(parent)

    return setup


def _install_stop_handlers() -> dict[int, object]:
    """SIGTERM and SIGHUP end serving like Ctrl-C does (main thread only; elsewhere nothing changes)."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        return {}

    def handler(signum: int, frame: object) -> None:
        raise _Stop(signum)

    previous: dict[int, object] = {signal.SIGINT: signal.getsignal(signal.SIGINT)}
    for name in ("SIGTERM", "SIGHUP"):
        sig = getattr(signal, name, None)
        if sig is not None:
            previous[sig] = signal.signal(sig, handler)
    return previous


def _quiet_handlers(previous: dict[int, object]) -> None:
    for sig in previous:
        signal.signal(sig, signal.SIG_IGN)


def _restore_handlers(previous: dict[int, object]) -> None:
    for sig, h in previous.items():
        signal.signal(sig, h if h is not None else signal.SIG_DFL)  # type: ignore[arg-type]
