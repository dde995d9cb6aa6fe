"""Output directories are never reached twice: resolved before they are checked, locked while a command
writes them, and every signal that ends a command (INT, TERM, HUP) leaves what Ctrl-C promises."""

from __future__ import annotations

import fcntl
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tt3000.runner.cli.app import main

pytestmark = pytest.mark.slow  # every test here runs real commands

RUN = ["run", "--controller", "pd", "--scenario", "paper", "--set", "duration=0.05", "--no-record"]
SWEEP = ["sweep", "--controller", "pd", "--scenario", "suite-nominal", "--set", "duration=0.05", "--workers", "1", "-q"]


def default_signals() -> None:
    """preexec_fn: INT, TERM and HUP with their default disposition whatever the test process inherited
    (a background CI job ignores SIGINT, nohup ignores SIGHUP)."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_DFL)


def popen(*args: str, cwd: Path | None = None) -> subprocess.Popen:
    env = {**os.environ, "MUJOCO_GL": "disable", "RERUN_ANALYTICS": "0"}
    return subprocess.Popen([sys.executable, "-m", "tt3000", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=cwd, env=env, preexec_fn=default_signals)


def snapshot(path: Path) -> dict[str, bytes]:
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


@pytest.fixture
def earlier_run(tmp_path):
    """A directory holding the results of an earlier run."""
    d = tmp_path / "earlier"
    assert main([*RUN, "--out", str(d)]) == 0
    return d


# ---------------------------------------------------------------------------------------------
# Earlier results are never overwritten without --force, whatever the spelling of --out


@pytest.mark.parametrize("spelling", ["newdir/..", "./newdir/../", "link"])
def test_run_refuses_a_spelling_of_a_directory_with_results(earlier_run, capsys, spelling):
    if spelling == "link":
        (earlier_run / "link").symlink_to(earlier_run)
    before = snapshot(earlier_run)
    code = main([*RUN, "--out", str(earlier_run / spelling)])
    err = capsys.readouterr().err
    assert code == 2 and "holds the results of an earlier run" in err and "--force" in err, err
    assert snapshot(earlier_run) == before
    assert not (earlier_run / "newdir").exists()


def test_sweep_and_reproduce_refuse_a_spelling_of_a_directory_with_results(earlier_run, capsys, monkeypatch):
    before = snapshot(earlier_run)
    assert main([*SWEEP, "--out", str(earlier_run / "new" / "..")]) == 2
    assert "no sweep.json" in capsys.readouterr().err
    from tt3000.runner.studies import reproduce

    monkeypatch.setattr(reproduce, "run", lambda *a, **k: pytest.fail("reproduce ran"))
    assert main(["reproduce", "--out", str(earlier_run / "x" / ".."), "-q"]) == 2
    assert "holds files" in capsys.readouterr().err
    assert snapshot(earlier_run) == before


def test_a_different_sweep_is_refused_in_a_sweeps_directory(tmp_path, capsys):
    out = tmp_path / "s"
    assert main([*SWEEP, "--out", str(out)]) == 0
    before = snapshot(out)
    code = main([*SWEEP, "--seeds", "2", "--out", str(out / "runs" / "..")])
    err = capsys.readouterr().err
    assert code == 2 and "holds another sweep" in err and "--force" in err, err
    assert snapshot(out) == before  # index.csv, sweep.json untouched
    assert main([*SWEEP, "--out", str(out)]) == 0  # the same sweep resumes
    assert "skipped 1 finished" in capsys.readouterr().out
    assert main([*SWEEP, "--seeds", "2", "--force", "--out", str(out)]) == 0  # asked for
    assert len(json.loads((out / "sweep.json").read_text())["runs"]) == 2


def test_a_plugin_changing_the_working_directory_does_not_move_the_sweep(tmp_path, monkeypatch, capsys):
    plugin = tmp_path / "wander.py"
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    plugin.write_text(
        "import os\nfrom tt3000.controllers.pd import PD\n\n"
        "class Wander(PD):\n"
        "    def configure(self, arm):\n"
        f"        os.chdir({str(elsewhere)!r})\n"
        "        return super().configure(arm)\n")
    monkeypatch.chdir(tmp_path)
    code = main(["sweep", "--controller", "wander.py:Wander", "--scenario", "suite-nominal", "--set", "duration=0.05",
                 "--seeds", "2", "--workers", "1", "-q", "--out", "rel"])
    assert code == 0, capsys.readouterr().err
    assert len(list((tmp_path / "rel" / "runs").glob("*/metrics.json"))) == 2
    assert list(elsewhere.iterdir()) == []


# ---------------------------------------------------------------------------------------------
# One command at a time per directory: a lock


def test_a_locked_directory_is_refused(tmp_path, capsys):
    out = tmp_path / "busy"
    out.mkdir()
    fd = os.open(out / ".tt3000.lock", os.O_RDWR | os.O_CREAT)  # another command's lock
    os.write(fd, b"4242\n")
    fcntl.flock(fd, fcntl.LOCK_EX)
    try:
        for argv in ([*RUN, "--out", str(out)], [*SWEEP, "--out", str(out)]):
            code = main(argv)
            err = capsys.readouterr().err
            assert code == 2 and "another tt3000 command (pid 4242) is writing into it" in err, err
            assert sorted(p.name for p in out.iterdir()) == [".tt3000.lock"]
    finally:
        os.close(fd)
    assert main([*RUN, "--out", str(out)]) == 0  # released: the next command takes it
    assert not (out / ".tt3000.lock").exists()  # and a finished command removes its lock file


def test_two_runs_into_one_directory_at_once_one_is_refused(tmp_path):
    out = tmp_path / "both"
    args = ["run", "--controller", "pd", "--scenario", "paper", "--set", "duration=3", "--no-record", "--out", str(out)]
    procs = [popen(*args) for _ in range(2)]
    results = [(p.wait(timeout=300), p.communicate()[1]) for p in procs]
    codes = sorted(c for c, _ in results)
    assert codes == [0, 2], results
    loser = next(e for c, e in results if c == 2)
    assert "another tt3000 command" in loser or "holds the results of an earlier run" in loser, loser
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "ok" and m["rows"] == 3000
    assert not (out / ".partial").exists()


def test_two_sweeps_into_one_directory_at_once_one_is_refused(tmp_path):
    out = tmp_path / "s"
    a = popen("sweep", "--controller", "pd", "--scenario", "suite-nominal", "--set", "duration=60", "--workers", "1",
              "-q", "--out", str(out))
    _wait_for_rows(next_run_log(out, a), 10, a)  # a is running
    b = popen("sweep", "--controller", "pd", "--scenario", "suite-nominal", "--set", "duration=2", "--seeds", "2",
              "--workers", "1", "-q", "--out", str(out))
    assert b.wait(timeout=300) == 2
    assert "another tt3000 command" in b.communicate()[1]
    assert a.poll() is None
    a.send_signal(signal.SIGTERM)
    assert a.wait(timeout=300) == 143
    assert len(json.loads((out / "sweep.json").read_text())["runs"]) == 1


def next_run_log(out: Path, proc: subprocess.Popen) -> Path:
    """The .partial folder of the first run of a sweep in ``out``, once it exists."""
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        logs = list(out.glob("runs/*/.partial"))
        if logs:
            return logs[0]
        time.sleep(0.02)
    pytest.fail(f"no run started: {proc.communicate()}")


# ---------------------------------------------------------------------------------------------
# Ctrl-C, SIGTERM and SIGHUP


def _wait_for_rows(log_dir: Path, at_least: int, proc: subprocess.Popen) -> None:
    from tt3000.runner.sim.runlog import RunLog

    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        log = RunLog.open(log_dir) if log_dir.is_dir() else None
        if log is not None and log.rows >= at_least:
            return
        time.sleep(0.05)
    pytest.fail(f"the run logged no {at_least} rows: {proc.poll()} {proc.communicate() if proc.poll() else ''}")


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143), (signal.SIGHUP, 129)],
                         ids=["ctrl-c", "sigterm", "sighup"])
def test_a_signal_during_run_keeps_its_rows_and_marks_it_interrupted(tmp_path, sig, code):
    out = tmp_path / "long"
    proc = popen("run", "--controller", "pd", "--scenario", "paper", "--set", "duration=30", "--out", str(out))
    _wait_for_rows(out / ".partial", 500, proc)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err
    assert "Traceback" not in err and "interrupted" in err, err
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "failed" and m["ended_by"] == "interrupt" and "interrupted" in m["message"]
    assert 500 <= m["rows"] < 30000
    from tt3000 import load_run

    r = load_run(out)
    assert len(r.timeseries["t"]) == m["rows"]
    assert r.timeseries["t"][-1] == pytest.approx(m["rows"] * 1e-3, abs=2e-3)
    assert sorted(p.name for p in out.iterdir()) == ["config.json", "metrics.json", "timeseries.parquet"]


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGHUP, 129)], ids=["sigterm", "sighup"])
def test_a_signal_during_a_sweep_keeps_finished_runs_and_resumes(tmp_path, sig, code):
    out = tmp_path / "s"
    args = ["sweep", "--controller", "pd", "--scenario", "suite-nominal", "--set", "duration=1", "--seeds", "4",
            "--workers", "1", "-q", "--out", str(out)]
    proc = popen(*args)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None and not list(out.glob("runs/*/metrics.json")):
        time.sleep(0.02)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err
    assert "rerun the same command to resume" in err and "Traceback" not in err
    for d in (out / "runs").iterdir():  # every run left is finished, or has no metrics.json (redone on resume)
        assert not (d / ".partial").exists() or not (d / "metrics.json").exists()
    resumed = popen(*args)
    assert resumed.wait(timeout=300) == 0, resumed.communicate()
    assert len(list(out.glob("runs/*/metrics.json"))) == 4


def test_sigterm_during_reproduce_removes_the_runs_in_flight(tmp_path):
    out = tmp_path / "out"
    proc = popen("reproduce", "--out", str(out), "--set", "duration=2", "--workers", "1", "-q")
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        dirs = [d for d in (out / "runs").glob("*") if d.is_dir()] if (out / "runs").is_dir() else []
        if any((d / "metrics.json").is_file() for d in dirs) and any(not (d / "metrics.json").is_file() for d in dirs):
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert "interrupted (SIGTERM)" in err and "Traceback" not in err
    left = [d for d in (out / "runs").iterdir() if d.is_dir()]
    assert left and all((d / "metrics.json").is_file() and not (d / ".partial").exists() for d in left)
    assert not (out / "report.md").exists()


def test_nohup_keeps_sighup_ignored(tmp_path):
    """A command started with SIGHUP ignored (nohup) keeps it ignored: closing the terminal does not end it."""
    out = tmp_path / "o"
    env = {**os.environ, "MUJOCO_GL": "disable"}
    proc = subprocess.Popen([sys.executable, "-m", "tt3000", "run", "--controller", "pd", "--scenario", "paper",
                             "--set", "duration=3", "--no-record", "--out", str(out)], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            preexec_fn=lambda: signal.signal(signal.SIGHUP, signal.SIG_IGN))
    _wait_for_rows(out / ".partial", 100, proc)
    proc.send_signal(signal.SIGHUP)
    assert proc.wait(timeout=300) == 0, proc.communicate()
    assert json.loads((out / "metrics.json").read_text())["rows"] == 3000
