"""runner/viewer.py without a browser: finding rerun, the display check, and serve_web's start and clean
shutdown (Ctrl-C, SIGTERM, a port in use, a server that dies at start).

"Nothing left behind" is checked from outside, in /proc: no live process whose command line names the
test's port (the rerun wrapper and its native binary both carry it), the server's process group empty
(os.killpg(pgid, 0) raises ProcessLookupError once its zombies are reaped), and the ports free again.
Nothing here opens the desktop viewer.
"""

from __future__ import annotations

import importlib.metadata
import os
import signal
import socket
import subprocess
import sys
import sysconfig
import textwrap
import time
import urllib.request
from pathlib import Path

import pytest
from procs import free_port, kill_marked, processes_with, with_default_sigint

from tt3000.runner.results import viewer

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="process checks read /proc (Linux)")


_free_port = free_port


def _live(marker: str) -> list[int]:
    """Pids of live (not zombie) processes whose command line contains ``marker``."""
    return [pid for pid, state in processes_with(marker) if state not in "ZX"]


def _pgid(pid: int) -> int:
    stat = Path(f"/proc/{pid}/stat").read_text()
    return int(stat[stat.rfind(")") + 2:].split()[2])


def _assert_gone(marker: str, pgids: set[int], ports: tuple[int, ...], timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while _live(marker):
        assert time.monotonic() < deadline, f"left behind: {_live(marker)}"
        time.sleep(0.1)
    for pgid in pgids:
        while True:  # the group disappears once its last zombie is reaped
            try:
                os.killpg(pgid, 0)
            except ProcessLookupError:
                break
            assert time.monotonic() < deadline, f"process group {pgid} still exists"
            time.sleep(0.1)
    for port in ports:  # nothing listens there any more (a closed connection may linger in TIME_WAIT)
        while _listening(port):
            assert time.monotonic() < deadline, f"port {port} still has a listener: {_holders(port)}"
            time.sleep(0.1)


def _listen_inodes(port: int) -> set[str]:
    """Socket inodes listening on TCP ``port`` (any address), from /proc/net/tcp and tcp6."""
    inodes = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            cols = line.split()
            if cols[3] == "0A" and int(cols[1].rsplit(":", 1)[1], 16) == port:
                inodes.add(cols[9])
    return inodes


def _listening(port: int) -> bool:
    return bool(_listen_inodes(port))


def _holders(port: int) -> list[str]:
    """Who holds the listening socket (pid, state, command line), to say what was left behind."""
    wanted = {f"socket:[{i}]" for i in _listen_inodes(port)}
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            if any(os.readlink(fd) in wanted for fd in (entry / "fd").iterdir()):
                stat = (entry / "stat").read_text()
                cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode("utf-8", "replace")
                found.append(f"{entry.name} {stat[stat.rfind(')') + 2]} {cmd[:160]}")
        except OSError:
            continue
    return found


@pytest.fixture(scope="module")
def rrd(tmp_path_factory) -> Path:
    """A small recording written with the rerun SDK (a few scalars), enough for the server to load."""
    import numpy as np
    import rerun as rr

    path = tmp_path_factory.mktemp("viewer") / "small.rrd"
    rec = rr.RecordingStream("tt3000-test", recording_id="viewer-test")
    rec.save(path)
    t = np.arange(100) * 0.01
    rec.send_columns("error/t1", indexes=[rr.TimeColumn("sim_time", duration=t)], columns=rr.Scalars.columns(scalars=np.sin(t)))
    rec.flush()
    rec.disconnect()
    return path


def _serve_in_child(path: Path, port: int, grpc_port: int, home: Path) -> subprocess.Popen:
    code = ("import sys; from tt3000.runner.results.viewer import serve_web; "
            "sys.exit(serve_web(sys.argv[1], port=int(sys.argv[2]), grpc_port=int(sys.argv[3]), "
            "ready=lambda url: print('READY', url, flush=True)))")
    env = dict(os.environ, HOME=str(home), RERUN_ANALYTICS="0")
    return subprocess.Popen([sys.executable, "-c", code, str(path), str(port), str(grpc_port)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            preexec_fn=with_default_sigint)


def _wait_ready(proc: subprocess.Popen) -> str:
    first = proc.stdout.readline()
    assert first.startswith("serving "), (first, proc.stderr.read() if proc.poll() is not None else "")
    ready = proc.stdout.readline()
    assert ready.startswith("READY "), (ready, proc.stderr.read() if proc.poll() is not None else "")
    return ready.split(" ", 1)[1].strip()


# -- find_rerun, has_display -----------------------------------------------------------------------


def test_find_rerun_uses_this_environments_rerun_without_path(tmp_path):
    # Run as `tt3000` would be from a venv that is not activated: PATH holds no rerun at all.
    env = dict(os.environ, PATH=str(tmp_path), HOME=str(tmp_path), RERUN_ANALYTICS="0")
    r = subprocess.run([sys.executable, "-c", "from tt3000.runner.results.viewer import find_rerun; print(find_rerun())"],
                       capture_output=True, text=True, env=env, timeout=60)
    assert r.returncode == 0, r.stderr
    exe = Path(r.stdout.strip())
    assert exe.parent in {Path(sys.executable).parent, Path(sysconfig.get_path("scripts"))}
    # It is the rerun of this environment's rerun-sdk: same version.
    v = subprocess.run([str(exe), "--version"], capture_output=True, text=True, env=env, timeout=60)
    assert importlib.metadata.version("rerun-sdk") in v.stdout + v.stderr


def test_find_rerun_falls_back_to_path_then_says_how_to_install(tmp_path, monkeypatch):
    empty = tmp_path / "venv" / "bin"
    empty.mkdir(parents=True)
    monkeypatch.setattr(sys, "executable", str(empty / "python"))
    monkeypatch.setattr(sysconfig, "get_path", lambda name, *a, **k: str(empty))
    on_path = tmp_path / "elsewhere"
    on_path.mkdir()
    fake = on_path / "rerun"
    fake.write_text("#!/bin/sh\nexit 0\n")
    fake.chmod(0o755)
    monkeypatch.setenv("PATH", str(on_path))
    assert viewer.find_rerun() == str(fake)
    monkeypatch.setenv("PATH", str(tmp_path / "nothing"))
    with pytest.raises(viewer.ViewerError, match=r"pip install rerun-sdk") as info:
        viewer.find_rerun()
    assert isinstance(info.value, ValueError)


@pytest.mark.parametrize(("platform", "env", "expected"), [
    ("linux", {}, False),
    ("linux", {"DISPLAY": ":0"}, True),
    ("linux", {"WAYLAND_DISPLAY": "wayland-0"}, True),
    ("darwin", {}, True),
    ("win32", {}, True),
])
def test_has_display(monkeypatch, platform, env, expected):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    monkeypatch.setattr(sys, "platform", platform)
    assert viewer.has_display() is expected


def test_open_native_without_a_display_is_a_clear_error(rrd, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    with pytest.raises(viewer.ViewerError, match="no display"):
        viewer.open_native(rrd)


# -- serve_web ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_serve_web_serves_then_stops_its_whole_process_group(rrd, tmp_path, sig):
    port, grpc_port = _free_port(), _free_port()
    marker = f"--web-viewer-port {port} "
    proc = _serve_in_child(rrd, port, grpc_port, tmp_path)
    pgids: set[int] = set()
    try:
        url = _wait_ready(proc)
        assert url.startswith(f"http://127.0.0.1:{port}/") and f"127.0.0.1%3A{grpc_port}" in url
        with urllib.request.build_opener(urllib.request.ProxyHandler({})).open(url.split("?")[0], timeout=10) as r:
            assert r.status == 200 and b"Rerun" in r.read()
        serving = _live(marker)
        assert len(serving) == 1, f"expected the native rerun binary alone (not its Python wrapper): {serving}"
        pgids = {_pgid(p) for p in serving}
        assert len(pgids) == 1 and pgids != {_pgid(proc.pid)}, "the server runs in a process group of its own"
        assert next(iter(pgids)) in serving, "the wrapper leads its group"
        proc.send_signal(sig)
        assert proc.wait(timeout=30) == 128 + sig, proc.stderr.read()  # 130 for Ctrl-C, 143 for SIGTERM
    finally:
        if proc.poll() is None:
            proc.kill()
            kill_marked(marker)  # the test failed: its server group must not outlive it
    _assert_gone(marker, pgids, (port, grpc_port))


def test_serve_web_port_in_use_is_an_error_naming_the_port(rrd):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        # an error naming the port (a server that hung would end in the start timeout's error instead)
        with pytest.raises(viewer.ViewerError, match=rf"port {port} \(web viewer\).*in use"):
            viewer.serve_web(rrd, port=port)
        with pytest.raises(viewer.ViewerError, match=rf"port {port} \(gRPC\).*in use"):
            viewer.serve_web(rrd, port=_free_port(), grpc_port=port)
    assert not _live(f"--web-viewer-port {port} ") and not _live(f"--port {port}")


def test_serve_web_reports_a_server_that_dies_at_start_and_leaves_nothing(rrd, tmp_path, monkeypatch):
    # A stand-in for rerun that starts a helper in its group (as the wrapper starts the binary), then fails.
    marker = f"tt3000-test-helper-{os.getpid()}"
    fake = tmp_path / "rerun"
    fake.write_text(textwrap.dedent(f"""\
        #!{sys.executable}
        import subprocess, sys
        subprocess.Popen([sys.executable, "-c", "import time; time.sleep(300)", "{marker}"])
        sys.stderr.write("error: cannot open the recording (simulated)\\n")
        sys.exit(3)
        """))
    fake.chmod(0o755)
    monkeypatch.setattr(viewer, "find_rerun", lambda: str(fake))
    with pytest.raises(viewer.ViewerError, match=r"exit code 3.*cannot open the recording \(simulated\)"):
        viewer.serve_web(rrd, port=_free_port(), timeout=30)
    _assert_gone(marker, set(), ())


def test_serve_web_stops_the_server_when_ready_raises(rrd):
    port = _free_port()
    marker = f"--web-viewer-port {port} "
    seen = []

    def ready(url):
        seen.append(_live(marker))
        raise RuntimeError("the caller gave up")

    with pytest.raises(RuntimeError, match="gave up"):
        viewer.serve_web(rrd, port=port, ready=ready)
    assert len(seen[0]) == 1  # the native binary, started directly
    _assert_gone(marker, set(), (port,))
    for pid in seen[0]:  # the server: gone, or a zombie
        stat = Path(f"/proc/{pid}/stat")
        assert not stat.exists() or stat.read_text().rsplit(")", 1)[1].split()[0] in ("Z", "X"), pid


def test_serve_web_missing_file(tmp_path):
    with pytest.raises(viewer.ViewerError, match="does not exist"):
        viewer.serve_web(tmp_path / "missing.rrd")


# -- tt3000 replay --web -------------------------------------------------------------------------------


def test_replay_web_serves_until_ctrl_c(rrd, tmp_path):
    port = _free_port()
    marker = f"--web-viewer-port {port} "
    env = dict(os.environ, HOME=str(tmp_path), RERUN_ANALYTICS="0", PATH=str(tmp_path))  # no rerun on PATH
    proc = subprocess.Popen([sys.executable, "-m", "tt3000", "replay", "--web", "--port", str(port), str(rrd)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            preexec_fn=with_default_sigint)
    try:
        line = proc.stdout.readline()
        assert line.startswith("serving ") and f"http://127.0.0.1:{port}/" in line, (line, proc.stderr.read())
        deadline = time.monotonic() + 60
        while len(_live(marker)) < 1 or not _listening(port):
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
            time.sleep(0.1)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 130, proc.stderr.read()  # interrupted, as every command
    finally:
        if proc.poll() is None:
            proc.kill()
            kill_marked(marker)  # the test failed: its server group must not outlive it
    _assert_gone(marker, set(), (port,))


def test_replay_web_port_in_use_exits_2_naming_the_port(rrd, tmp_path):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        r = subprocess.run([sys.executable, "-m", "tt3000", "replay", "--web", "--port", str(port), str(rrd)],
                           capture_output=True, text=True, timeout=60,
                           env=dict(os.environ, HOME=str(tmp_path), RERUN_ANALYTICS="0"))
    assert r.returncode == 2 and f"port {port}" in r.stderr and "in use" in r.stderr, r.stderr


def test_the_server_dies_with_tt3000_even_after_sigkill(rrd, tmp_path):
    port = _free_port()
    marker = f"--web-viewer-port {port} "
    env = dict(os.environ, HOME=str(tmp_path), RERUN_ANALYTICS="0")
    proc = subprocess.Popen([sys.executable, "-m", "tt3000", "replay", "--web", "--port", str(port), str(rrd)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        assert proc.stdout.readline().startswith("serving ")
        deadline = time.monotonic() + 60
        while not _live(marker) or not _listening(port):
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
            time.sleep(0.1)
        proc.kill()  # SIGKILL: no handler of tt3000 runs
        proc.wait(timeout=30)
        _assert_gone(marker, set(), (port,))  # the parent-death signal ended the server
    except BaseException:
        proc.kill()
        kill_marked(marker)  # the test failed: its server must not outlive it
        raise
