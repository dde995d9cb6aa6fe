"""The limits on a plug-in's calls (docs/limits.md): CPU time per call, the load allowance, the hang limit,
and the processes a run started, ended with it.  Each case is a regression test of a fault found by
trying the project as a hostile user would (issues 22 and 24).

Nothing here asserts on wall-clock time: a plug-in that sleeps stands for a machine too loaded to give
it a core (it uses no CPU either), and the tests that need the hang limit set it low through
$TT3000_LIMITS; every wait has a timeout far above the need.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from procs import processes_with

from tt3000.runner.config.errors import InputError
from tt3000.runner.config.scenario import load_scenario
from tt3000.runner.results.timeseries import read_timeseries
from tt3000.runner.sim.limits import ENV, Limits, Stopped, Watchdog, bounded
from tt3000.runner.sim.loop import simulate

HOSTILE = textwrap.dedent("""
    import os, subprocess, sys, time
    import numpy as np
    from tt3000.controllers.base import ControllerBase

    MARKER = os.environ.get("TT3000_TEST_MARKER", "tt3000-test-marker")

    def burn(seconds):
        c0 = time.thread_time()
        while time.thread_time() - c0 < seconds:
            pass

    def sleeper(n):
        # writes a file to say it started, then sleeps far longer than a test waits for it to end
        code = "import sys, time; open(sys.argv[2], 'w').close(); time.sleep(301)"
        return [sys.executable, "-c", code, MARKER, os.path.join(os.environ["TT3000_TEST_DIR"], f"started-{n}")]

    def quiet():
        # a child that keeps the command's output pipes would hold a caller that reads them to the end
        fd = os.open(os.devnull, os.O_RDWR)
        for k in (0, 1, 2):
            os.dup2(fd, k)

    class Base(ControllerBase):
        def update(self, t, dt, state, ref):
            return 100.0 * (ref.q_m - state.q) + 5.0 * (ref.qd_m - state.qd)

    class SleepyUpdates(Base):
        name = "sleepy_updates"
        def update(self, t, dt, state, ref):
            if abs(t - 0.02) < 1e-9:
                time.sleep(1.5)  # far over the old 1 s wall-clock limit, but no CPU: a loaded machine
            return super().update(t, dt, state, ref)

    class HeavyFirstUpdate(Base):
        name = "heavy_first_update"
        def update(self, t, dt, state, ref):
            if t == 0.0:
                burn(1.5)  # loading a model in the first update: over the update limit, within the allowance
            return super().update(t, dt, state, ref)

    class BusyForever(Base):
        name = "busy_forever"
        def update(self, t, dt, state, ref):
            if t >= 0.05:
                while True:
                    try:
                        burn(10.0)
                    except BaseException:  # swallows the watchdog's stop too
                        pass
            return super().update(t, dt, state, ref)

    class SleepsForever(Base):
        name = "sleeps_forever"
        def update(self, t, dt, state, ref):
            if t >= 0.05:
                time.sleep(3600)
            return super().update(t, dt, state, ref)

    class HangingArray:
        def __init__(self, sleep):
            self.sleep = sleep
        def __array__(self, dtype=None, copy=None):
            if self.sleep:
                time.sleep(3600)
            while True:
                pass

    class ArrayHangs(Base):
        name = "array_hangs"
        def update(self, t, dt, state, ref):
            if t >= 0.05:
                return HangingArray(sleep=False)
            return super().update(t, dt, state, ref)

    class TelemetryArrayHangsLater(Base):
        name = "telemetry_array_hangs_later"
        def update(self, t, dt, state, ref):
            self.t = t
            return super().update(t, dt, state, ref)
        def telemetry(self):
            return {"x": HangingArray(sleep=True) if self.t >= 0.05 else np.zeros(2)}

    class ManyKeys(Base):
        name = "many_keys"
        def telemetry(self):
            return {f"k{i}": 0.0 for i in range(20000)}

    class ConstructorSleeps(Base):
        name = "constructor_sleeps"
        def __init__(self, **kw):
            super().__init__(**kw)
            time.sleep(3600)

    class ConstructorExits(Base):
        name = "constructor_exits"
        def __init__(self, **kw):
            super().__init__(**kw)
            os._exit(3)

    class ConfigureLoops(Base):
        name = "configure_loops"
        def configure(self, arm):
            super().configure(arm)
            while True:
                pass

    class ResetSleeps(Base):
        name = "reset_sleeps"
        def reset(self, t, state):
            time.sleep(3600)

    class Spawns(Base):
        '''Starts a child with Popen, forks one, and double-forks a daemon in its first update.'''
        name = "spawns"
        def update(self, t, dt, state, ref):
            if t == 0.0:
                subprocess.Popen(sleeper(0), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL)
                if os.fork() == 0:  # a forked child that sleeps
                    quiet()
                    os.execv(sys.executable, sleeper(1))
                if os.fork() == 0:  # a daemon: new session, forks again, the middle one exits
                    quiet()
                    os.setsid()
                    if os.fork() == 0:
                        os.execv(sys.executable, sleeper(2))
                    os._exit(0)
            return super().update(t, dt, state, ref)

    class SpawnsThenHangs(Spawns):
        name = "spawns_then_hangs"
        def update(self, t, dt, state, ref):
            out = super().update(t, dt, state, ref)
            if t >= 0.05:
                while True:
                    try:
                        time.sleep(3600)
                    except BaseException:
                        pass
            return out
""")

IMPORT_SLEEPS = "import time\ntime.sleep(3600)\nfrom tt3000.controllers.base import ControllerBase\nclass C(ControllerBase):\n    pass\n"

RUN = ["--scenario", "paper", "--set", "duration=0.2", "--no-record"]


@pytest.fixture
def plugin(tmp_path):
    path = tmp_path / "hostile.py"
    path.write_text(HOSTILE)
    return path


def tt3000(*args, cwd, limits="", marker="", timeout=600):
    env = {**os.environ, "RERUN_ANALYTICS": "0", ENV: limits, "TT3000_TEST_MARKER": marker or "tt3000-none",
           "TT3000_TEST_DIR": str(cwd)}
    return subprocess.run([sys.executable, "-m", "tt3000", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=timeout, env=env)


def run_failed(plugin, tmp_path, cls, limits="", marker="", name="failed"):
    """`tt3000 run` of a hostile class: exit 1, a failed run naming it; (metrics, out)."""
    out = tmp_path / name
    r = tt3000("run", "--controller", f"{plugin}:{cls}", *RUN, "--out", str(out), cwd=tmp_path, limits=limits,
               marker=marker)
    assert r.returncode == 1, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stdout + r.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "failed" and cls in metrics["message"], metrics["message"]
    assert metrics["message"] in r.stdout
    return metrics, out


def rows_up_to(out: Path, t_last: float) -> None:
    ts = read_timeseries(out)
    np.testing.assert_allclose(ts["t"], np.arange(int(round(t_last / 0.001)) + 1) * 0.001, atol=1e-12)
    assert not (out / ".partial").exists()


# -- the rules, in this process ------------------------------------------------------------------------


def test_limits_read_from_the_environment_and_bad_values_name_the_key():
    assert Limits.from_env({}) == Limits()
    lim = Limits.from_env({ENV: "hang_s=30, load_cpu_s=5"})
    assert lim.hang_s == 30.0 and lim.load_cpu_s == 5.0 and lim.update_cpu(0.001) == 1.0
    assert lim.update_cpu(0.01) == 10.0  # 1000 control periods when that is more than 1 s
    for bad, fragment in (("hang=3", "hang_s"), ("hang_s=-1", "positive"), ("hang_s=abc", "positive"),
                          ("hang_s", "KEY=SECONDS")):
        with pytest.raises(InputError, match=fragment):
            Limits.from_env({ENV: bad})


def test_the_watchdog_counts_cpu_time_not_waiting():
    """A call that waits (sleeps, as it would for a core on a loaded machine) uses no CPU and is not stopped;
    one that computes is stopped once it used its limit, counted on the thread's own CPU clock."""
    dog = Watchdog(Limits(hang_s=60.0), lambda call, kind, used: f"{kind} {used:.2f}")
    with dog:
        dog.start(0.2)
        assert dog.active
        dog.call[:] = [time.perf_counter(), 0.0, 0.2, "update"]
        time.sleep(0.6)  # three times the CPU limit of wall-clock time
        dog.call[0] = 0.0
        c0 = time.thread_time()
        dog.call[:] = [time.perf_counter(), 0.0, 0.2, "update"]
        with pytest.raises(Stopped, match="^cpu "):
            while time.thread_time() - c0 < 60:
                pass
        used = time.thread_time() - c0
        dog.call[0] = 0.0
    assert 0.2 < used < 0.2 + 0.3  # the limit, plus at most one tick of CPU before the baseline
    assert dog.tripped.startswith("cpu ")


@pytest.mark.slow  # runs tt3000 commands
def test_an_update_that_waits_longer_than_the_old_wall_clock_limit_still_runs(plugin, tmp_path):
    """Under load an update can take seconds of wall-clock time; the run must not fail for it."""
    out = tmp_path / "run"
    r = tt3000("run", "--controller", f"{plugin}:SleepyUpdates", *RUN, "--out", str(out), cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "ok" and metrics["ended_by"] is None


@pytest.mark.slow  # runs tt3000 commands
def test_the_first_update_gets_the_load_allowance(plugin, tmp_path):
    out = tmp_path / "run"
    r = tt3000("run", "--controller", f"{plugin}:HeavyFirstUpdate", *RUN, "--out", str(out), cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    # with an allowance smaller than what it needs, the first update is stopped, and says so
    metrics, out = run_failed(plugin, tmp_path, "HeavyFirstUpdate", limits="load_cpu_s=0.5")
    assert metrics["ended_by"] == "limit" and metrics["rows"] == 0
    assert "CPU time in one first update at t = 0.0000 s" in metrics["message"]


def test_a_controller_failure_is_not_a_limit(constant_torque):
    class Raises(constant_torque):
        def update(self, t, dt, state, ref):
            raise RuntimeError("no")

    res = simulate(load_scenario("paper", {"duration": 0.05}), Raises([0.0, 0.0]))
    assert res.status == "failed" and res.ended_by == "controller"
    res = simulate(load_scenario("paper", {"duration": 0.05}), constant_torque([0.0, 0.0]))
    assert res.status == "ok" and res.ended_by is None


def test_bounded_stops_a_sleeping_or_looping_call_in_this_process():
    with pytest.raises(Stopped, match="the hang limit"):
        bounded("a sleeper", time.sleep, 3600, limits=Limits(hang_s=0.5))

    def loop():
        while True:
            pass

    with pytest.raises(Stopped, match="CPU time"):
        bounded("a loop", loop, limits=Limits(load_cpu_s=0.3))
    assert bounded("a quick one", sum, [1, 2]) == 3


# -- hostile plug-ins through the command line ---------------------------------------------------------


@pytest.mark.slow  # runs tt3000 commands
def test_an_update_that_computes_forever_and_swallows_the_stop_is_ended_by_its_cpu_time(plugin, tmp_path):
    metrics, out = run_failed(plugin, tmp_path, "BusyForever")
    assert metrics["ended_by"] == "limit" and "CPU time" in metrics["message"]
    assert "ignored the watchdog" in metrics["message"]
    rows_up_to(out, 0.049)


@pytest.mark.slow  # runs tt3000 commands
def test_an_update_that_sleeps_forever_meets_the_hang_limit(plugin, tmp_path):
    metrics, out = run_failed(plugin, tmp_path, "SleepsForever", limits="hang_s=2")
    assert metrics["ended_by"] == "limit" and "the hang limit of 2 s" in metrics["message"]
    rows_up_to(out, 0.049)


@pytest.mark.slow  # runs tt3000 commands
def test_an_update_whose_array_conversion_hangs_is_stopped(plugin, tmp_path):
    metrics, out = run_failed(plugin, tmp_path, "ArrayHangs")
    assert metrics["ended_by"] == "limit" and "CPU time in one update at t = 0.0500 s" in metrics["message"]
    rows_up_to(out, 0.049)


@pytest.mark.slow  # runs tt3000 commands
def test_telemetry_whose_array_conversion_hangs_later_is_stopped(plugin, tmp_path):
    metrics, out = run_failed(plugin, tmp_path, "TelemetryArrayHangsLater", limits="hang_s=2")
    assert metrics["ended_by"] == "limit" and "t = 0.0500 s" in metrics["message"]
    rows_up_to(out, 0.049)


@pytest.mark.slow  # runs tt3000 commands
def test_twenty_thousand_telemetry_keys_fail_at_once_naming_the_limit(plugin, tmp_path):
    metrics, _ = run_failed(plugin, tmp_path, "ManyKeys")
    assert metrics["ended_by"] == "controller" and "20000 keys, at most 1000" in metrics["message"]


@pytest.mark.slow  # runs tt3000 commands
@pytest.mark.parametrize("cls, limits, fragment", [
    ("ConstructorSleeps", "hang_s=2", "its import, constructor and configure did not return within 2 s"),
    ("ConfigureLoops", "load_cpu_s=1", "its import, constructor and configure used over 1 s of CPU time"),
    ("ResetSleeps", "hang_s=2", "did not return from one reset within"),
])
def test_a_constructor_configure_or_reset_that_never_returns_fails_the_run(plugin, tmp_path, cls, limits, fragment):
    """They used to run in the command's own process, unbounded (the command hung)."""
    metrics, out = run_failed(plugin, tmp_path, cls, limits=limits)
    assert metrics["ended_by"] == "limit" and fragment in metrics["message"], metrics["message"]
    assert metrics["rows"] == 0 and not (out / ".partial").exists()


@pytest.mark.slow  # runs tt3000 commands
def test_a_constructor_that_exits_fails_the_run_not_the_command(plugin, tmp_path):
    """It used to run in the command's own process: os._exit there ended `tt3000 run` itself, writing nothing."""
    metrics, out = run_failed(plugin, tmp_path, "ConstructorExits")
    assert metrics["ended_by"] == "controller" and "exited with code 3" in metrics["message"]


@pytest.mark.slow  # runs tt3000 commands
def test_a_module_that_sleeps_at_import_fails_the_run(tmp_path):
    path = tmp_path / "sleepy_import.py"
    path.write_text(IMPORT_SLEEPS)
    out = tmp_path / "run"
    r = tt3000("run", "--controller", f"{path}:C", *RUN, "--out", str(out), cwd=tmp_path, limits="hang_s=2")
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["ended_by"] == "limit" and "did not return within 2 s" in metrics["message"]
    # a sweep checks the controller in its own process before any worker exists: bounded too, exit 2
    r = tt3000("sweep", "--controller", f"{path}:C", "--scenario", "suite-nominal", "--set", "duration=0.1",
               "--quiet", "--out", str(tmp_path / "sweep"), cwd=tmp_path, limits="hang_s=2")
    assert r.returncode == 2 and "did not return within 2 s" in r.stderr and "Traceback" not in r.stderr, r.stderr
    # and so does tune, which reads the controller's tunable parameters in its own process
    r = tt3000("tune", "--controller", f"{path}:C", "--budget", "2", "--out", str(tmp_path / "tune"), cwd=tmp_path,
               limits="hang_s=2")
    assert r.returncode == 2 and "did not return within 2 s" in r.stderr and "Traceback" not in r.stderr, r.stderr


# -- every process a run started ends with it ------------------------------------------------------------


def _left_running(marker: str, timeout: float = 60.0) -> list[tuple[int, str]]:
    """The processes holding ``marker`` still running (not zombies) once they had ``timeout`` s to go."""
    deadline = time.monotonic() + timeout
    while True:
        alive = [p for p in processes_with(marker) if p[1] not in "ZX"]
        if not alive or time.monotonic() > deadline:
            return alive
        time.sleep(0.2)


@pytest.mark.slow  # runs tt3000 commands
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="process checks read /proc (Linux)")
@pytest.mark.parametrize("cls, limits, status", [("Spawns", "", 0), ("SpawnsThenHangs", "hang_s=2", 1)])
def test_children_forked_popened_and_daemonised_end_with_the_run(plugin, tmp_path, cls, limits, status):
    marker = f"tt3000-limits-{os.getpid()}-{cls}-{time.monotonic_ns()}"
    out = tmp_path / "run"
    try:
        r = tt3000("run", "--controller", f"{plugin}:{cls}", *RUN, "--out", str(out), cwd=tmp_path, limits=limits,
                   marker=marker)
        assert r.returncode == status, r.stdout + r.stderr
        assert json.loads((out / "metrics.json").read_text())["ended_by"] == (None if status == 0 else "limit")
        assert sorted(p.name for p in tmp_path.glob("started-*")) == ["started-0", "started-1", "started-2"]
        assert not _left_running(marker), processes_with(marker)
    finally:
        for pid, _ in processes_with(marker):
            try:
                os.kill(pid, 9)
            except ProcessLookupError:
                pass


@pytest.mark.slow  # runs tt3000 commands
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="process checks read /proc (Linux)")
def test_a_sweep_leaves_no_process_of_its_runs_behind(plugin, tmp_path):
    marker = f"tt3000-limits-sweep-{os.getpid()}-{time.monotonic_ns()}"
    try:
        r = tt3000("sweep", "--controller", f"{plugin}:Spawns", "--controller", f"{plugin}:SpawnsThenHangs",
                   "--scenario", "suite-nominal", "--set", "duration=0.1", "--workers", "2", "--quiet",
                   "--out", str(tmp_path / "sweep"), cwd=tmp_path, limits="hang_s=2", marker=marker)
        assert r.returncode == 0, r.stdout + r.stderr
        assert len(list(tmp_path.glob("started-*"))) == 3  # each run starts 0, 1, 2 (the second overwrites)
        assert not _left_running(marker), processes_with(marker)
    finally:
        for pid, _ in processes_with(marker):
            try:
                os.kill(pid, 9)
            except ProcessLookupError:
                pass


def test_ended_by_in_metrics_follows_the_status_unless_a_limit_ended_the_run():
    from dataclasses import replace

    from tt3000.runner.results.metrics import compute_metrics
    from tt3000.runner.sim.result import SimResult

    sc = load_scenario("paper", {"duration": 0.05})
    ok = simulate(sc, __import__("tt3000.controllers.pd", fromlist=["PD"]).PD())
    assert compute_metrics(ok, sc)["ended_by"] is None
    assert compute_metrics(replace(ok, status="diverged", ended_by=None), sc)["ended_by"] == "divergence"
    assert compute_metrics(replace(ok, status="failed", ended_by=None), sc)["ended_by"] == "controller"
    assert compute_metrics(replace(ok, status="failed", ended_by="limit"), sc)["ended_by"] == "limit"
    assert compute_metrics(SimResult.empty("failed", "x", "limit"), sc)["ended_by"] == "limit"


@pytest.mark.slow  # runs tt3000 commands
def test_a_malformed_limits_variable_is_bad_input(tmp_path):
    r = tt3000("run", "--controller", "pd", *RUN, "--out", str(tmp_path / "r"), cwd=tmp_path, limits="hang_s=soon")
    assert r.returncode == 2 and "$TT3000_LIMITS: hang_s = 'soon' must be a positive number" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "r").exists()


@pytest.mark.slow  # runs tt3000 commands
def test_list_shows_a_plugin_whose_module_sleeps_at_import_as_broken(tmp_path):
    """`tt3000 list` imports every registered plug-in in its own process: bounded, the rest still listed."""
    (tmp_path / "sleepy_plugin.py").write_text(IMPORT_SLEEPS)
    d = tmp_path / "sleepy_plugin-0.1.dist-info"
    d.mkdir()
    (d / "METADATA").write_text("Metadata-Version: 2.1\nName: sleepy-plugin\nVersion: 0.1\n")
    (d / "entry_points.txt").write_text("[tt3000.controllers]\nsleepy = sleepy_plugin:C\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), *filter(None, [os.environ.get("PYTHONPATH")])]),
           ENV: "hang_s=2", "RERUN_ANALYTICS": "0"}
    r = subprocess.run([sys.executable, "-m", "tt3000", "list", "controllers"], capture_output=True, text=True,
                       cwd=tmp_path, env=env, timeout=600)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    lines = {ln.split()[0]: ln for ln in r.stdout.splitlines()[1:] if ln.strip()}
    assert "pd" in lines and "sleepy" in lines, r.stdout
    assert "BROKEN: controller 'sleepy' (sleepy_plugin:C): its import did not return within 2 s" in lines["sleepy"]
