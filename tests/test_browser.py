"""The web replay in a real browser: a one-run recording served by viewer.serve_web, loaded in headless
Chromium through Playwright.

What the page shows is checked against facts read from the run's own files, not from the viewer code:
the recording id and entity paths from the .rrd (rerun's RrdReader), the last sample time from
timeseries.csv.  The viewer is a canvas app with no DOM text, so the test reads the viewer's own state
(the Viewer Control API's GetStateResponse, which the bundled page exposes as ``window._handle``):
the active recording, the loaded time range and the views with their entity origins; and it counts
the pixels of the joints' series colours in a screenshot to see that the plots were drawn.  The
screenshot is saved in pytest's tmp dir and in $TT3000_SCREENSHOT_DIR when set.  Skipped where
/usr/bin/chromium or playwright is missing, failed instead when TT3000_REQUIRE_BROWSER=1 (.ci/run
installs both and sets it).
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from procs import free_port, processes_with

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--use-gl=angle",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--ignore-gpu-blocklist",
    "--disable-background-networking",
    "--disable-extensions",
    "--disable-dev-shm-usage",
    "--no-first-run",
]
# The series colours of runner/recording.py (JOINT_COLORS), as a person sees them in the plots.
T1_BLUE, T2_RED = (31, 119, 180), (214, 39, 40)
# Each phase (viewer started, recording loaded, plots drawn and settled) waits for its condition up to
# this long: far above the need (seconds on an idle machine) so that a loaded machine, where the page
# renders in software at a few frames a second, only takes longer; a failure says what was seen.
PHASE_TIMEOUT_S = 600.0
# The picture has settled when two screenshots half a second apart differ in at most this fraction of
# their pixels (the plots fitting their axes change far more; a blinking cursor far less).
SETTLED_FRACTION = 0.001

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def _unavailable(reason: str) -> None:
    """Skip, or fail where the browser is required (.ci/run sets TT3000_REQUIRE_BROWSER=1)."""
    if os.environ.get("TT3000_REQUIRE_BROWSER") == "1":
        pytest.fail(f"TT3000_REQUIRE_BROWSER=1 but {reason}")
    pytest.skip(reason)


def _playwright():
    if not Path(CHROMIUM).is_file():
        _unavailable(f"{CHROMIUM} is missing (Debian: apt-get install -y chromium)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _unavailable("playwright is not installed (pip install playwright; the browser is Debian's chromium)")
    return sync_playwright


_free_port = free_port
_processes_with = processes_with


# -- the viewer state: protobuf wire format, decoded without the schema ------------------------------


def _varint(b: bytes, i: int) -> tuple[int, int]:
    x = shift = 0
    while True:
        c = b[i]
        i += 1
        x |= (c & 0x7F) << shift
        shift += 7
        if c < 0x80:
            return x, i


def _fields(b: bytes) -> list[tuple[int, object]]:
    """A protobuf message as (field number, int or bytes) pairs; ValueError if ``b`` is not one."""
    i, out = 0, []
    while i < len(b):
        key, i = _varint(b, i)
        number, wire = key >> 3, key & 7
        if number == 0:
            raise ValueError("field number 0")
        if wire == 0:
            value, i = _varint(b, i)
        elif wire == 1:
            value, i = b[i:i + 8], i + 8
        elif wire == 5:
            value, i = b[i:i + 4], i + 4
        elif wire == 2:
            n, i = _varint(b, i)
            value, i = b[i:i + n], i + n
        else:
            raise ValueError(f"wire type {wire}")
        if i > len(b):
            raise ValueError("truncated")
        out.append((number, value))
    return out


def _messages(b: bytes) -> list[list[object]]:
    """Every (nested) message of ``b`` as the flat list of its strings and ints, itself included."""
    values: list[object] = []
    found: list[list[object]] = [values]
    for _, v in _fields(b):
        if isinstance(v, int):
            values.append(v)
            continue
        printable = all(32 <= c < 127 for c in v)
        try:
            sub = None if printable or not v else _messages(v)
        except (ValueError, IndexError):
            sub = None
        if sub is None:
            values.append(v.decode("utf-8", "replace"))
        else:
            found += sub
            values += sub[0]
    return found


# -- fixtures ---------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def one_run(tmp_path_factory) -> Path:
    """`tt3000 run --controller pd --scenario paper --set duration=1.0`: its output folder."""
    out = tmp_path_factory.mktemp("browser") / "run"
    env = dict(os.environ, HOME=str(out.parent), RERUN_ANALYTICS="0", MUJOCO_GL="disable")
    r = subprocess.run([sys.executable, "-m", "tt3000", "run", "--controller", "pd", "--scenario", "paper",
                        "--set", "duration=1.0", "--out", str(out)], capture_output=True, text=True, env=env, timeout=600,
                       cwd=out.parent)
    assert r.returncode == 0, r.stderr
    return out


def _serve(path: Path, port: int, grpc_port: int, home: Path) -> tuple[subprocess.Popen, str]:
    """serve_web in a child Python (as `tt3000 replay --web` runs it); its process and the URL it printed."""
    code = ("import sys; from tt3000.runner.results.viewer import serve_web; "
            "sys.exit(serve_web(sys.argv[1], port=int(sys.argv[2]), grpc_port=int(sys.argv[3]), "
            "ready=lambda url: print('READY', url, flush=True)))")
    env = dict(os.environ, HOME=str(home), RERUN_ANALYTICS="0")
    proc = subprocess.Popen([sys.executable, "-c", code, str(path), str(port), str(grpc_port)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.monotonic() + PHASE_TIMEOUT_S
    for line in proc.stdout:
        if line.startswith("READY "):
            return proc, line.split(" ", 1)[1].strip()
        if time.monotonic() > deadline:
            break
    proc.kill()
    raise AssertionError(f"serve_web did not get ready: {proc.stderr.read()}")


# -- the test ---------------------------------------------------------------------------------------


@pytest.fixture
def playwright_api():
    return _playwright()


def test_recording_replays_in_a_real_browser(playwright_api, one_run, tmp_path):
    sync_playwright = playwright_api
    from PIL import Image
    from rerun.chunk import RrdReader

    from tt3000.runner.results.timeseries import read_timeseries

    rrd = one_run / "recording.rrd"
    # Independent facts, from the run's files.
    reader = RrdReader(str(rrd))
    recording_ids = {str(r.recording_id) for r in reader.recordings()}
    entities = {str(c.entity_path) for c in reader.stream().to_chunks()}
    t_last_ns = int(round(read_timeseries(one_run)["t"][-1] * 1e9))
    assert len(recording_ids) == 1 and {"/arm/link1", "/position/t1", "/error/t1", "/torque"} <= entities

    port, grpc_port = _free_port(), _free_port()
    marker = f"--web-viewer-port {port} "
    started = time.monotonic()
    server, url = _serve(rrd, port, grpc_port, tmp_path)
    try:
        assert f"127.0.0.1:{port}" in url and f"127.0.0.1%3A{grpc_port}" in url
        serving = _processes_with(marker)
        assert len(serving) >= 1, f"expected the native rerun binary, found {serving}"

        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
            try:
                page = browser.new_page(viewport={"width": 1600, "height": 1000})
                page.goto(url)
                page.wait_for_function("() => window._handle !== undefined", timeout=PHASE_TIMEOUT_S * 1000)
                phases = {"viewer started": time.monotonic() - started}
                # Wait until the viewer has loaded the whole recording (its time range ends at the
                # last sample) and laid out the recording's blueprint.
                deadline = time.monotonic() + PHASE_TIMEOUT_S
                while True:
                    state = bytes(page.evaluate("() => Array.from(window._handle.viewer_state())"))
                    msgs = _messages(state)
                    views = {(m[1], m[3]) for m in msgs if len(m) >= 4 and isinstance(m[3], str) and m[3].startswith("/")}
                    loaded = any("sim_time" in m and t_last_ns in m for m in msgs)
                    if loaded and len(views) >= 7:
                        phases["recording loaded"] = time.monotonic() - started
                        break
                    assert time.monotonic() < deadline, (f"the viewer did not load the recording within "
                                                         f"{PHASE_TIMEOUT_S:g} s (loaded: {loaded}, views: {sorted(views)}); "
                                                         f"its state: {msgs[0]}")
                    time.sleep(0.5)
                # Then until the plots are drawn (both joints' series colours on screen) and the picture
                # has settled (the plots fit their axes over a few frames): two equal screenshots in a row.
                shot = tmp_path / "replay.png"
                previous, changed, shots = None, None, 0
                deadline = time.monotonic() + PHASE_TIMEOUT_S
                while True:
                    page.screenshot(path=str(shot))
                    shots += 1
                    px = np.asarray(Image.open(shot).convert("RGB")).astype(int)
                    counts = {c: int((np.abs(px - np.array(c)).max(axis=2) <= 12).sum()) for c in (T1_BLUE, T2_RED)}
                    drawn = min(counts.values()) > 300
                    if drawn:
                        phases.setdefault("plots drawn", time.monotonic() - started)
                    if previous is not None:
                        changed = float(np.any(px != previous, axis=2).mean())
                    if drawn and changed is not None and changed <= SETTLED_FRACTION:
                        break
                    previous = px
                    assert time.monotonic() < deadline, (
                        f"the plots were not drawn and settled within {PHASE_TIMEOUT_S:g} s: colour pixels {counts} "
                        f"(drawn: {drawn}), {changed} of the pixels changed between the last two of {shots} "
                        f"screenshots (settled: <= {SETTLED_FRACTION}); phases {phases}; see {shot}")
                    time.sleep(0.5)
                phases["picture settled"] = time.monotonic() - started
            finally:
                browser.close()

        if os.environ.get("TT3000_SCREENSHOT_DIR"):
            folder = Path(os.environ["TT3000_SCREENSHOT_DIR"])
            folder.mkdir(parents=True, exist_ok=True)
            shutil.copy(shot, folder / "replay.png")

        # The page shows this recording: its id, and the views of the arm and the plots with their entities.
        strings = {v for m in msgs for v in m if isinstance(v, str)}
        assert any(rid in s for rid in recording_ids for s in strings), (recording_ids, sorted(strings)[:20])
        assert ("3D", "/arm") in views, views
        for origin in ("/position/t1", "/position/t2", "/error", "/torque"):
            assert ("TimeSeries", origin) in views, (origin, views)
        for origin in ("/arm", "/position/t1", "/position/t2", "/error", "/torque"):  # entities of the file
            assert any(e == origin or e.startswith(origin + "/") for e in entities), (origin, entities)
        # Not a blank page: a drawn viewer has thousands of colours (plots, 3D shading, text).
        assert len(np.unique(px.reshape(-1, 3), axis=0)) > 500
        print("browser replay, s after serve_web started: " + ", ".join(f"{k} {v:.1f}" for k, v in phases.items())
              + f"; screenshot {shot}")
    finally:
        server.send_signal(signal.SIGTERM)
        rc = server.wait(timeout=120)
    assert rc == 143, server.stderr.read()  # ended by SIGTERM
    # Nothing left behind: neither the wrapper nor the native binary (zombies are already dead).
    deadline = time.monotonic() + 60
    while [p for p in _processes_with(marker) if p[1] not in "ZX"]:
        assert time.monotonic() < deadline, _processes_with(marker)
        time.sleep(0.1)
    with socket.socket() as s:  # and nothing listens on the viewer's port any more
        assert s.connect_ex(("127.0.0.1", port)) != 0
