"""tt3000 sweep and tune: determinism across workers, resumption, isolation of failures, Dask, tuned-gains files."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from tt3000.runner.cli.app import main
from tt3000.runner.config.errors import InputError as UsageError
from tt3000.runner.config.params import load_params_file, read_params_file
from tt3000.runner.config.scenario import SUITE_VERSION, load_scenario
from tt3000.runner.execute.experiment import execute, prepare
from tt3000.runner.results.timeseries import read_timeseries
from tt3000.runner.studies.sweep import SweepEntry, SweepFlags, SweepSpec, build_spec, plan, run_sweep, spec_from_file
from tt3000.runner.studies.tune import Dim, search

SHORT = {"duration": 0.4}


def small_spec(**kw) -> SweepSpec:
    """8 runs in the suite: 2 controllers x 2 scenarios x 2 replicates, 0.4 s each."""
    base = dict(controllers=[SweepEntry("pd", "pd"), SweepEntry("computed_torque", "computed_torque")],
                scenarios=["suite-nominal", "suite-noise-high"], seeds=[0, 1], master_seed=7, set=dict(SHORT))
    base.update(kw)
    return SweepSpec(**base)


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, encoding="utf-8", newline="") as f:
        return list(csv.DictReader(f))


def metrics_without_timing(run_dir: Path) -> dict:
    m = json.loads((run_dir / "metrics.json").read_text())
    m.pop("timing")
    return m


@pytest.fixture(scope="module")
def serial_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    outcome = run_sweep(small_spec(), out, workers=1, progress=False)
    return out, outcome


def test_small_sweep_writes_runs_and_index(serial_sweep):
    out, outcome = serial_sweep
    assert len(outcome.tasks) == 8 and outcome.ran == 8 and not outcome.interrupted
    rows = read_csv(out / "index.csv")
    assert len(rows) == 8
    assert {r["status"] for r in rows} == {"ok"}
    assert {r["suite_version"] for r in rows} == {SUITE_VERSION}
    assert not any("timing" in c or "wall" in c for c in rows[0])
    for r in rows:
        d = out / r["run_dir"]
        assert {"run.json", "config.json", "timeseries.parquet", "metrics.json"} <= {p.name for p in d.iterdir()}
        config = json.loads((d / "config.json").read_text())
        assert config["scenario"]["seed"] == int(r["seed"]) and config["scenario"]["duration"] == 0.4
        assert config["controller"]["spec"] == r["controller_spec"]
        # The index holds the run's own metrics (independently: recomputed from its time series).
        ts = read_timeseries(d)
        e = np.degrees(ts["qref_t2"] - ts["q_t2"])
        assert float(r["t2.rms_error_deg"]) == pytest.approx(np.sqrt(np.mean(e**2)), rel=1e-12)
        assert float(r["t1.max_torque"]) == pytest.approx(np.max(np.abs(ts["tau_applied_t1"])), rel=1e-12)


def test_seed_rule(serial_sweep):
    _out, outcome = serial_sweep
    seeds = {(t.study["label"], t.scenario_name, t.study["replicate"]): t.study["seed"] for t in outcome.tasks}
    for scen in ("suite-nominal", "suite-noise-high"):
        for rep in (0, 1):
            # Common random numbers: every controller meets the same noise on a scenario and replicate.
            assert seeds[("pd", scen, rep)] == seeds[("computed_torque", scen, rep)]
        assert seeds[("pd", scen, 0)] != seeds[("pd", scen, 1)]
    assert seeds[("pd", "suite-nominal", 0)] != seeds[("pd", "suite-noise-high", 0)]
    other = plan(small_spec(master_seed=8))
    assert {t.study["seed"] for t in other}.isdisjoint(set(seeds.values()))
    assert [t.study["seed"] for t in plan(small_spec())] == [t.study["seed"] for t in outcome.tasks]  # a pure function
    literal = plan(small_spec(seed_rule="literal"))
    assert sorted({t.study["seed"] for t in literal}) == [0, 1]


def test_two_workers_give_the_identical_index(serial_sweep, tmp_path):
    out1, _ = serial_sweep
    out2 = tmp_path / "parallel"
    outcome = run_sweep(small_spec(), out2, workers=2, progress=False)
    assert outcome.ran == 8
    assert (out2 / "index.csv").read_bytes() == (out1 / "index.csv").read_bytes()
    for t in outcome.tasks:
        d1, d2 = out1 / "runs" / t.run_id, out2 / "runs" / t.run_id
        assert metrics_without_timing(d1) == metrics_without_timing(d2)
        assert (d1 / "timeseries.parquet").read_bytes() == (d2 / "timeseries.parquet").read_bytes()


def test_resume_skips_finished_runs_and_redoes_the_rest(serial_sweep, tmp_path):
    src, first = serial_sweep
    out = tmp_path / "resume"
    import shutil

    shutil.copytree(src, out)
    again = run_sweep(small_spec(), out, workers=1, progress=False)
    assert again.ran == 0 and again.skipped == 8
    runs = out / "runs"
    ids = [t.run_id for t in first.tasks]
    (runs / ids[0] / "metrics.json").unlink()  # an unfinished run
    spec_path = runs / ids[1] / "run.json"  # a directory from a different spec
    stored = json.loads(spec_path.read_text())
    stored["identity"]["params"] = {"kp": 1.0}
    spec_path.write_text(json.dumps(stored))
    again = run_sweep(small_spec(), out, workers=1, progress=False)
    assert again.ran == 2 and again.skipped == 6
    assert (out / "index.csv").read_bytes() == (src / "index.csv").read_bytes()


def test_ctrl_c_keeps_finished_runs_and_resumes(serial_sweep, tmp_path):
    out = tmp_path / "interrupted"
    seen = []

    def hook(res):
        seen.append(res["run_id"])
        if len(seen) == 3:
            raise KeyboardInterrupt

    outcome = run_sweep(small_spec(), out, workers=2, progress=False, on_result=hook)
    assert outcome.interrupted
    done = {r["run_id"] for r in read_csv(out / "index.csv")}
    assert set(seen) <= done and 3 <= len(done) < 8
    rest = run_sweep(small_spec(), out, workers=2, progress=False)
    assert not rest.interrupted and rest.skipped == len(done) and rest.ran == 8 - len(done)
    assert (out / "index.csv").read_bytes() == (serial_sweep[0] / "index.csv").read_bytes()


RAISES = """
import numpy as np

class Raises:
    name = "raises"
    def configure(self, arm):
        pass
    def reset(self, t, state):
        pass
    def update(self, t, dt, state, ref):
        if t > 0.05:
            raise RuntimeError("boom at t > 0.05")
        return np.zeros(2)
    def telemetry(self):
        return {}

class Crashes(Raises):
    def update(self, t, dt, state, ref):
        if t > 0.02:
            import os
            os._exit(3)
        return np.zeros(2)
"""


@pytest.mark.parametrize("workers", [1, 2])
def test_failing_and_diverging_runs_are_isolated(tmp_path, workers):
    """One worker isolates a crash (os._exit in a plug-in) as well as two: the sweep goes on, data kept."""
    plug = tmp_path / "bad.py"
    plug.write_text(RAISES)
    spec = SweepSpec(
        controllers=[SweepEntry("pd", "pd", param_grid={"kd": [20.0, 400.0]}),
                     SweepEntry(f"{plug}:Raises", "raises"), SweepEntry(f"{plug}:Crashes", "crashes")],
        scenarios=["suite-nominal"], seeds=[0], set={"duration": 0.3},
    )
    outcome = run_sweep(spec, tmp_path / "out", workers=workers, progress=False)
    rows = {r["entry"]: r for r in read_csv(tmp_path / "out" / "index.csv")}
    assert rows["pd[kd=20.0]"]["status"] == "ok"
    assert rows["pd[kd=400.0]"]["status"] == "diverged" and 0 < float(rows["pd[kd=400.0]"]["diverged_at"]) < 0.3
    assert rows["raises"]["status"] == "failed" and "boom at t > 0.05" in rows["raises"]["message"]
    crash = rows["crashes"]
    assert crash["status"] == "failed" and "exited with code 3" in crash["message"] and "Crashes" in crash["message"]
    # its rows up to the crash are kept: t = 0 .. 0.02 s (the update at t = 0.021 s exited)
    ts = read_timeseries(tmp_path / "out" / crash["run_dir"])
    np.testing.assert_allclose(ts["t"], np.arange(21) * 0.001, atol=1e-12)
    assert not (tmp_path / "out" / crash["run_dir"] / ".partial").exists()
    assert len(outcome.rows) == 4
    # a failed run is a result: a rerun skips it unless asked
    again = run_sweep(spec, tmp_path / "out", workers=1, progress=False)
    assert again.ran == 0


def test_sweep_file_with_grids_and_flags(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text("""
name = "grid"
scenarios = ["suite-nominal"]
seeds = 1
[set]
duration = 0.2
[set_grid]
"limits.control_delay" = [0, 2]
[[controllers]]
spec = "pd"
param_grid = { kp = [500.0, 1500.0] }
""")
    code = main(["sweep", str(f), "--out", str(tmp_path / "o"), "--workers", "1", "--quiet"])
    assert code == 0
    rows = read_csv(tmp_path / "o" / "index.csv")
    assert len(rows) == 4
    assert sorted((r["param:kp"], r["set:limits.control_delay"]) for r in rows) == [
        ("1500.0", "0"), ("1500.0", "2"), ("500.0", "0"), ("500.0", "2")]
    assert {r["case"] for r in rows} == {"suite-nominal[limits.control_delay=0]", "suite-nominal[limits.control_delay=2]"}
    for r in rows:
        cfg = json.loads((tmp_path / "o" / r["run_dir"] / "config.json").read_text())
        assert cfg["scenario"]["limits"]["control_delay"] == int(r["set:limits.control_delay"])
        assert cfg["controller"]["resolved_params"]["kp"] == float(r["param:kp"])
    if _has_pyarrow():
        import pyarrow.parquet as pq

        table = pq.read_table(tmp_path / "o" / "index.parquet")
        assert table.num_rows == 4 and table.column("t1.rms_error_deg").to_pylist() == [float(r["t1.rms_error_deg"]) for r in rows]
    # flags replace the file's lists
    raw, base = spec_from_file(f)
    flags = SweepFlags(controller=["computed_torque"], scenario=["suite:delay"], seeds="2")
    spec = build_spec(raw, base, flags)
    assert [c.spec for c in spec.controllers] == ["computed_torque"] and spec.scenarios == ["suite-delay-2", "suite-delay-5"]
    assert len(plan(spec)) == 1 * 2 * 2 * 2


def _has_pyarrow() -> bool:
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.mark.parametrize("text, needle", [
    ("scenarios = ['suite-nominal']\ncontrolers = ['pd']\n", "controlers"),
    ("scenarios = ['suite-nominal']\ncontrollers = [{spec = 'pd', parms = {}}]\n", "parms"),
    ("scenarios = ['suite-nominal']\ncontrollers = [{spec = 'pd', params = {kpp = 1.0}}]\n", "kpp"),
    ("scenarios = ['suite:nope']\ncontrollers = ['pd']\n", "nope"),
    ("scenarios = ['suite-nominal']\ncontrollers = ['pd']\n[set]\nduraton = 1.0\n", "duraton"),
    ("scenarios = ['suite-nominal']\ncontrollers = ['pd']\nseeds = 0\n", "seeds"),
    ("scenarios = ['suite-nominal']\ncontrollers = ['pd']\n[set_grid]\nduration = 1.0\n", "set_grid.duration"),
])
def test_bad_sweep_input_exits_2_naming_the_key(tmp_path, capsys, text, needle):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    out = tmp_path / "o"
    assert main(["sweep", str(f), "--out", str(out), "--workers", "1", "--quiet"]) == 2
    assert needle in capsys.readouterr().err
    assert not out.exists()


def test_dask_backend_local_cluster(serial_sweep, tmp_path):
    pytest.importorskip("dask.distributed", reason="dask[distributed] is not installed (extra 'dask'); the Dask backend is not tested")
    out = tmp_path / "dask"
    outcome = run_sweep(small_spec(), out, workers=2, backend="dask", progress=False)
    assert outcome.ran == 8
    assert (out / "index.csv").read_bytes() == (serial_sweep[0] / "index.csv").read_bytes()


def test_dask_backend_missing_is_a_clear_usage_error_and_writes_nothing(tmp_path, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name.split(".")[0] in ("dask", "distributed") else real(name, *a))
    with pytest.raises(UsageError, match=r"tt3000-bench\[dask\]"):
        run_sweep(small_spec(), tmp_path / "o", workers=1, backend="dask", progress=False)
    assert not (tmp_path / "o").exists()


def test_dask_sweep_survives_a_killed_worker_with_nothing_lost(serial_sweep, tmp_path):
    """A Dask worker killed mid-sweep: its tasks are rerun elsewhere; the index equals the local one."""
    distributed = pytest.importorskip("distributed")
    import os
    import signal

    killed = []

    def kill_one_worker(res):
        if killed:
            return
        client = distributed.get_client()
        pids = sorted(client.run(os.getpid).values())
        os.kill(pids[0], signal.SIGKILL)
        killed.append(pids[0])

    out = tmp_path / "dask-killed"
    outcome = run_sweep(small_spec(), out, workers=2, backend="dask", progress=False, on_result=kill_one_worker)
    assert killed and outcome.ran == 8 and outcome.counts == {"ok": 8}
    assert (out / "index.csv").read_bytes() == (serial_sweep[0] / "index.csv").read_bytes()


# ---------------------------------------------------------------------------------------------
# tune


def test_search_spends_exactly_the_budget_and_is_deterministic():
    dims = [Dim("a", None, 1.0, 100.0, True, False), Dim("b", None, -1.0, 1.0, False, False)]

    def evaluate(batch):  # optimum at a = 10, b = 0.25
        out = []
        for p in batch:
            a, b = p.get("a", 50.0), p.get("b", -0.9)
            out.append(((math.log10(a) - 1.0) ** 2 + (b - 0.25) ** 2, {"x": 0.0}))
        return out

    for method in ("es", "random"):
        h1 = search(method, dims, {"a": 50.0, "b": -0.9}, 40, 3, evaluate)
        h2 = search(method, dims, {"a": 50.0, "b": -0.9}, 40, 3, evaluate)
        assert len(h1) == 40 and h1[0].params == {}  # candidate 0: the defaults
        assert [c.params for c in h1] == [c.params for c in h2]
        best = min(h1, key=lambda c: c.cost)
        assert best.cost < h1[0].cost
        assert all(1.0 <= c.params["a"] <= 100.0 and -1.0 <= c.params["b"] <= 1.0 for c in h1[1:])
    es_best = min(search("es", dims, {"a": 50.0, "b": -0.9}, 40, 3, evaluate), key=lambda c: c.cost)
    assert es_best.params["a"] == pytest.approx(10.0, rel=0.3) and es_best.params["b"] == pytest.approx(0.25, abs=0.15)


def test_tune_writes_a_params_file_that_runs_accept(tmp_path):
    args = ["tune", "--controller", "pd", "--train", "suite-nominal", "--test", "suite-noise-low", "--budget", "4",
            "--set", "duration=0.3", "--objective", "rms_error_deg", "--workers", "1", "--quiet"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    path = tmp_path / "a" / "pd.toml"
    ctrl, params = read_params_file(path)
    assert ctrl == "pd" and set(params) <= {"kp", "kd"}
    report = json.loads((tmp_path / "a" / "pd.tune.json").read_text())
    assert len(report["history"]) == 4 and report["meta"]["budget"] == 4
    best = min(report["history"], key=lambda h: h["cost"])
    assert params == best["params"]
    assert report["meta"]["train_cost"] <= report["meta"]["train_cost_default"]
    # A run accepts the file: the same parameters reach the controller and reproduce the tuning cost.
    loaded = load_params_file(path, "pd")
    sc = load_scenario("suite-nominal", {"duration": 0.3})
    from tt3000.runner.studies.sweep import derive_seed

    sc = load_scenario("suite-nominal", {"duration": 0.3, "seed": derive_seed(0, sc.data, 0)})
    prep = prepare("pd", loaded, sc)
    _res, m = execute(prep, tmp_path / "run", record=False)
    cfg = json.loads((tmp_path / "run" / "config.json").read_text())
    for k, v in loaded.items():
        assert cfg["controller"]["resolved_params"][k] == v
    assert np.mean([m["t1"]["rms_error_deg"], m["t2"]["rms_error_deg"]]) == pytest.approx(best["cost"], rel=1e-12)
    # ... and so does a sweep.
    assert main(["sweep", "--params-file", str(path), "--scenario", "suite-nominal", "--set", "duration=0.3",
                 "--out", str(tmp_path / "sw"), "--workers", "1", "--quiet"]) == 0
    row = read_csv(tmp_path / "sw" / "index.csv")[0]
    assert json.loads(row["params"]) == loaded
    # Deterministic whatever the worker count.
    assert main([*args[:-3], "--workers", "2", "--quiet", "--out", str(tmp_path / "b")]) == 0
    assert (tmp_path / "b" / "pd.toml").read_text() == path.read_text()


def test_params_file_errors(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text('controller = "pd"\n[params]\nkp = 100.0\n')
    assert load_params_file(f, "pd") == {"kp": 100.0}
    assert load_params_file(f, "tt3000.controllers.pd:PD") == {"kp": 100.0}  # the same class
    with pytest.raises(UsageError, match="is for controller 'pd', not 'computed_torque'"):
        load_params_file(f, "computed_torque")
    f.write_text("kp = 100.0\n")
    with pytest.raises(UsageError, match="unknown key 'kp'"):
        load_params_file(f)
    f.write_text('controller = "pd"\n')
    with pytest.raises(UsageError, match=r"no \[params\] table"):
        load_params_file(f)
    with pytest.raises(UsageError, match="does not exist"):
        load_params_file(tmp_path / "nope.toml")
    assert load_params_file(None) == {}


@pytest.mark.parametrize("run_json, metrics_json", [
    ("[1, 2]", None), ("{\"identity\": 5}", None), (None, "[]"), (None, "{\"status\": \"bogus\"}"),
    (None, "{\"status\": \"ok\", \"t1\": [1]}"), (None, "\xff\xfe"), (None, "{\"status\": \"ok\"" + "[" * 100000),
])
def test_a_damaged_run_directory_is_redone_not_a_crash(serial_sweep, tmp_path, run_json, metrics_json):
    """Resume reads run.json and metrics.json back: any damage makes the run unfinished (it is redone)."""
    import shutil

    src, first = serial_sweep
    out = tmp_path / "damaged"
    shutil.copytree(src, out)
    d = out / "runs" / first.tasks[0].run_id
    if run_json is not None:
        (d / "run.json").write_text(run_json)
    if metrics_json is not None:
        (d / "metrics.json").write_bytes(metrics_json.encode("utf-8", "surrogateescape") if metrics_json != "\xff\xfe"
                                         else b"\xff\xfe")
    again = run_sweep(small_spec(), out, workers=1, progress=False)
    assert again.ran == 1 and again.skipped == 7
    assert (out / "index.csv").read_bytes() == (src / "index.csv").read_bytes()
