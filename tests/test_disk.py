"""Disk and file-system faults (issue 24): a full disk, a file-size limit, a read-only file system and a
directory in a file's place end a command with exit 1 or 2 and one line, finished runs kept, nothing
half-written.  Small disks are a tmpfs mounted by the test (root only) or ``ulimit -f`` in the child,
never the machine's disk."""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
from pathlib import Path

import pytest

from tt3000.runner.cli.app import main

pytestmark = pytest.mark.slow  # every test here runs real commands


def cli(*args: str, fsize: int | None = None, cwd: Path | None = None) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": "disable", "RERUN_ANALYTICS": "0"}

    def limit() -> None:
        if fsize is not None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (fsize, fsize))

    return subprocess.run([sys.executable, "-m", "tt3000", *args], capture_output=True, text=True, timeout=300,
                          env=env, cwd=cwd, preexec_fn=limit)


def no_temporaries(path: Path) -> None:
    left = [p for p in path.rglob("*") if p.name.endswith(".tmp") or p.name == ".partial"]
    assert not left, left


@pytest.fixture
def tmpfs(tmp_path):
    """A mounted tmpfs of 1 MiB (skipped where the test may not mount)."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mnt)], capture_output=True)
    if r.returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def test_a_file_size_limit_during_run_fails_it_with_its_metrics(tmp_path):
    out = tmp_path / "o"
    r = cli("run", "--controller", "pd", "--scenario", "paper", "--set", "duration=2", "--out", str(out),
            fsize=300_000)  # the recording (about 400 kB) does not fit
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr + r.stdout
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "failed" and "cannot be written: File too large" in m["message"], m
    assert m["rows"] == 2000  # the run's own metrics, not an empty record
    assert not (out / "recording.rrd").exists()
    no_temporaries(out)


def test_a_file_size_limit_on_the_run_log_is_a_failed_run_not_a_crash(tmp_path):
    out = tmp_path / "o"
    r = cli("run", "--controller", "pd", "--scenario", "paper", "--out", str(out), fsize=100_000)
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr + r.stdout and "File too large" in r.stdout
    assert json.loads((out / "metrics.json").read_text())["status"] == "failed"
    no_temporaries(out)


def test_a_full_disk_during_a_sweep_keeps_the_finished_runs(tmpfs):
    out = tmpfs / "s"
    r = cli("sweep", "--controller", "pd", "--scenario", "suite-nominal", "--set", "duration=1", "--seeds", "12",
            "--record", "--workers", "1", "-q", "--out", str(out))
    assert r.returncode == 1, (r.stdout, r.stderr)
    err = r.stderr.strip().splitlines()
    assert "Traceback" not in r.stderr and err[-1].startswith("tt3000: error: "), r.stderr
    done = [d for d in (out / "runs").iterdir() if (d / "metrics.json").is_file()]
    finished = [d for d in done if json.loads((d / "metrics.json").read_text())["status"] == "ok"]
    assert finished, "no run fitted"
    for d in finished:  # every finished run is whole
        assert {"config.json", "run.json", "timeseries.parquet", "recording.rrd"} <= {p.name for p in d.iterdir()}
    no_temporaries(out)


def test_a_full_disk_during_leaderboard_is_one_line(tmp_path, tmpfs):
    s = tmp_path / "s"
    assert main(["sweep", "--controller", "pd", "--scenario", "suite-nominal", "--set", "duration=0.05", "--workers",
                 "1", "-q", "--out", str(s)]) == 0
    (tmpfs / "filler").write_bytes(b"\0" * (1024 * 1024 - 8192))  # leaves a little room
    r = cli("leaderboard", str(s), "--out", str(tmpfs / "board"))
    assert r.returncode == 1, r.stderr
    assert r.stderr.startswith("tt3000: error: cannot write ") and "No space left on device" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    no_temporaries(tmpfs)


def test_a_read_only_file_system_is_refused_before_any_work(tmp_path):
    mnt = tmp_path / "ro"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m,ro", "tmpfs", str(mnt)], capture_output=True)
    if r.returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        r = cli("run", "--controller", "pd", "--scenario", "paper", "--out", str(mnt / "o"))
        assert r.returncode == 2 and "is not writable" in r.stderr and "Traceback" not in r.stderr, r.stderr
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def test_a_directory_in_an_output_files_place(tmp_path, capsys):
    s = tmp_path / "s"
    assert main(["sweep", "--controller", "pd", "--scenario", "suite-nominal", "--set", "duration=0.05", "--workers",
                 "1", "-q", "--out", str(s)]) == 0
    board = tmp_path / "b"
    (board / "leaderboard.md").mkdir(parents=True)
    capsys.readouterr()
    assert main(["leaderboard", str(s), "--out", str(board)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("tt3000: error: cannot write ") and "leaderboard.md" in err and "Is a directory" in err, err
    run = tmp_path / "r"
    (run / "metrics.json").mkdir(parents=True)
    assert main(["run", "--controller", "pd", "--scenario", "paper", "--set", "duration=0.05", "--no-record",
                 "--force", "--out", str(run)]) == 1
    cap = capsys.readouterr()
    assert "Traceback" not in cap.err and "metrics.json" in cap.err + cap.out, cap
    no_temporaries(tmp_path)
