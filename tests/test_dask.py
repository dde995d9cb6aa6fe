"""Dask sweeps (issue 24): an unreachable scheduler and a controller file the workers lack are refused
before anything is written; run ids do not depend on how a controller's path is spelled; a sweep in
which every run failed exits 1."""

from __future__ import annotations

import json
import socket
from types import SimpleNamespace

import pytest

from tt3000.runner.cli.app import main
from tt3000.runner.config.errors import InputError

pytestmark = pytest.mark.slow  # every test here runs real commands

PD_FILE = "from tt3000.controllers.pd import PD as C\n"
FAILING = ("from tt3000.controllers.pd import PD\n\n\nclass C(PD):\n"
           "    def update(self, t, dt, state, ref):\n        raise RuntimeError('always')\n")


def test_run_ids_do_not_depend_on_the_spelling_of_a_controller_path(tmp_path, monkeypatch):
    from tt3000.runner.studies.sweep import SweepFlags, build_spec, plan

    (tmp_path / "ctl").mkdir()
    (tmp_path / "ctl" / "mine.py").write_text(PD_FILE)
    monkeypatch.chdir(tmp_path)
    ids = []
    for spelling in ("ctl/mine.py:C", "./ctl/../ctl/mine.py:C", f"{tmp_path}/ctl/mine.py:C"):
        tasks = plan(build_spec({}, None, SweepFlags(controller=[spelling], scenario=["paper"], seeds="2")))
        ids.append([t.run_id for t in tasks])
        assert all(t.controller == f"{tmp_path}/ctl/mine.py:C" and t.study["label"] == "mine.py:C" for t in tasks)
    assert ids[0] == ids[1] == ids[2]


def test_a_sweep_in_which_every_run_failed_exits_1(tmp_path, capsys):
    (tmp_path / "bad.py").write_text(FAILING)
    code = main(["sweep", "--controller", f"{tmp_path / 'bad.py'}:C", "--scenario", "suite-nominal", "--set",
                 "duration=0.05", "--seeds", "2", "--workers", "1", "-q", "--out", str(tmp_path / "s")])
    assert code == 1
    assert "every run failed (2)" in capsys.readouterr().err


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_an_unreachable_scheduler_is_refused_before_anything_is_written(tmp_path, capsys):
    pytest.importorskip("dask.distributed")
    out = tmp_path / "s"
    code = main(["sweep", "--controller", "pd", "--scenario", "suite-nominal", "--backend", "dask", "--address",
                 f"tcp://127.0.0.1:{_closed_port()}", "-q", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and "cannot reach a dask scheduler there" in err and "Traceback" not in err, err
    assert not out.exists()


class _Client:
    """A dask client whose workers lack the given files."""

    def __init__(self, lacking):
        self.lacking = lacking

    def run(self, fn, paths):
        return {"tcp://w1": [p for p in paths if p in self.lacking], "tcp://w2": []}


def test_a_controller_file_the_workers_lack_is_refused_with_the_fix(tmp_path):
    from tt3000.runner.execute.executor import DaskBackend

    pytest.importorskip("dask.distributed")
    be = DaskBackend.__new__(DaskBackend)
    path = str(tmp_path / "mine.py")
    be.client = _Client({path})
    with pytest.raises(InputError, match="is not on the dask workers .*copy it to the same path.*--backend local"):
        be.check_files([SimpleNamespace(controller=f"{path}:C"), SimpleNamespace(controller="pd")])
    be.client = _Client(set())
    be.check_files([SimpleNamespace(controller=f"{path}:C")])  # every worker has it


def test_a_file_controller_runs_on_a_local_dask_cluster_and_all_failed_exits_1(tmp_path, monkeypatch, capsys):
    pytest.importorskip("dask.distributed")
    (tmp_path / "mine.py").write_text(PD_FILE)
    (tmp_path / "bad.py").write_text(FAILING)
    monkeypatch.chdir(tmp_path)
    common = ["--scenario", "suite-nominal", "--set", "duration=0.05", "--backend", "dask", "--workers", "1", "-q"]
    assert main(["sweep", "--controller", "mine.py:C", *common, "--out", "ok"]) == 0
    rows = json.loads((tmp_path / "ok" / "sweep.json").read_text())["runs"]
    assert len(rows) == 1 and "ok" in (tmp_path / "ok" / "index.csv").read_text()
    capsys.readouterr()
    assert main(["sweep", "--controller", "bad.py:C", *common, "--out", "bad"]) == 1
    assert "every run failed" in capsys.readouterr().err


def test_a_plugin_that_swallows_the_watchdog_on_dask_is_ended(tmp_path, monkeypatch, capsys):
    """Dask runs tasks in threads, where the in-process watchdog cannot stop an update: each task runs
    in a supervised child process, which is ended past the update limit (its run failed, rows kept)."""
    pytest.importorskip("dask.distributed")
    (tmp_path / "stuck.py").write_text(
        "import time\nfrom tt3000.controllers.pd import PD\n\n\nclass C(PD):\n"
        "    def update(self, t, dt, state, ref):\n"
        "        if t >= 0.02:\n"
        "            while True:\n"
        "                try:\n                    time.sleep(0.1)\n"
        "                except BaseException:\n                    pass\n"
        "        return super().update(t, dt, state, ref)\n")
    monkeypatch.chdir(tmp_path)
    # The call sleeps (no CPU): the hang limit ends it (docs/limits.md); short here, inherited by dask's
    # workers and their supervised children.
    monkeypatch.setenv("TT3000_LIMITS", "hang_s=2")
    code = main(["sweep", "--controller", "stuck.py:C", "--scenario", "suite-nominal", "--set", "duration=0.2",
                 "--set", "control_dt=0.001", "--backend", "dask", "--workers", "1", "-q", "--out", "s"])
    assert code == 1  # its only run failed
    m = json.loads(next((tmp_path / "s" / "runs").glob("*/metrics.json")).read_text())
    assert m["status"] == "failed" and "did not return from one call" in m["message"], m["message"]
    assert m["rows"] == 20
