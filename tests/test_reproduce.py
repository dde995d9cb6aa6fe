"""tt3000 reproduce (short durations) and replay: recording, report and figures against the runs' own files."""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from tt3000.runner.cli.app import main
from tt3000.runner.execute.task import Task
from tt3000.runner.results.timeseries import read_timeseries
from tt3000.runner.studies import reproduce as R
from tt3000.runner.studies.reproduce import ENTRIES, PAYLOAD_MEMBERS, REALISTIC, VARIANTS, plan

DURATION = 1.0
SCENARIOS = Path(R.__file__).resolve().parents[1] / "scenarios"


def write_standin(folder: Path, name: str) -> Path:
    """A stand-in for a suite-2.0 member this branch does not have: a suite-1.0 mismatch member renamed."""
    text = (SCENARIOS / "suite-mismatch-armature-plus30.toml").read_text()
    text = re.sub(r'^name = ".*"$', f'name = "{name}"', text, count=1, flags=re.M)
    path = folder / f"{name}.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def standin(tmp_path_factory):
    """The realistic plant and the unmodelled group as local stand-in files (until suite 2.0 is merged)."""
    folder = tmp_path_factory.mktemp("standin")
    realistic = write_standin(folder, REALISTIC)
    other = write_standin(folder, "suite-unmodelled-standin")
    mp = pytest.MonkeyPatch()
    mp.setattr(R, "realistic_source", lambda: str(realistic))
    mp.setattr(R, "unmodelled_members", lambda: [(REALISTIC, str(realistic)), ("suite-unmodelled-standin", str(other))])
    yield folder
    mp.undo()


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory, standin):
    out = tmp_path_factory.mktemp("repro") / "out"
    code = main(["reproduce", "--out", str(out), "--set", f"duration={DURATION}", "--workers", "2", "--no-progress"])
    assert code == 0
    return out


@pytest.fixture(scope="module")
def reproduced_full(tmp_path_factory, standin):
    out = tmp_path_factory.mktemp("repro-full") / "out"
    code = main(["reproduce", "--out", str(out), "--set", "duration=0.5", "--full", "--long-cycles", "1",
                 "--workers", "2", "--no-progress"])
    assert code == 0
    return out


def rrd_columns(path: Path) -> tuple[dict[str, np.ndarray], int]:
    """Every scalar entity of the recording as (time, value) arrays, read back with rerun's RrdReader."""
    from rerun.chunk import RrdReader

    reader = RrdReader(str(path))
    series: dict[str, list] = {}
    for chunk in reader.stream().to_chunks():
        batch = chunk.to_record_batch()
        names = batch.schema.names
        if "Scalars:scalars" not in names or "sim_time" not in names:
            continue
        t = batch.column("sim_time").cast("int64").to_numpy(zero_copy_only=False) * 1e-9
        rows = batch.column("Scalars:scalars").to_pylist()
        width = max((len(v) for v in rows if v), default=1)
        vals = np.array([v if v is not None and len(v) == width else [np.nan] * width for v in rows], dtype=float)
        series.setdefault(str(chunk.entity_path), []).append((t, vals))
    out = {}
    for k, parts in series.items():
        t = np.concatenate([p[0] for p in parts])
        v = np.concatenate([p[1] for p in parts]).reshape(t.size, -1)
        order = np.argsort(t, kind="stable")
        out[k] = np.column_stack([t[order], v[order]])  # time, then one column per instance
    return out, len(reader.blueprints())


def at_rows(series: np.ndarray, t: np.ndarray) -> np.ndarray:
    """A stored series (time, values...) at every row time t: the samples kept, and inside the runs of equal
    values that the recording thins out, the value of the run (the sample before, held).  Samples after the
    last row (a shared reference beside a run that diverged) are not compared."""
    series = series[series[:, 0] <= t[-1] + 1e-9]
    assert np.all(np.isin(series[:, 0].round(9), t.round(9))), "a sample at a time that is no row"
    idx = np.searchsorted(series[:, 0], t + 1e-9, side="right") - 1
    assert idx.min() == 0
    # every gap between kept samples is a run of equal values: both ends equal
    gaps = np.flatnonzero(np.diff(np.searchsorted(t + 1e-9, series[:, 0])) > 1)
    np.testing.assert_array_equal(series[gaps, 1:], series[gaps + 1, 1:])
    return np.column_stack([t, series[idx, 1:]])


def test_every_run_has_its_outputs(reproduced):
    for spec in plan():
        d = reproduced / "runs" / spec.run_id
        assert {p.name for p in d.iterdir()} == {"run.json", "config.json", "timeseries.parquet", "metrics.json"}, d  # no second recording
        assert json.loads((d / "config.json").read_text())["scenario"]["duration"] == DURATION
    main = [e for e in ENTRIES if e.where == "variants"]
    payload = [e for e in ENTRIES if e.payload_members]
    assert len(plan()) == len(main) * len(VARIANTS) + (len(ENTRIES) - len(main)) + len(payload) * len(PAYLOAD_MEMBERS) + 2
    # the conditions add labels and variants, they rename nothing
    ids = {s.run_id for s in plan()}
    assert {"iafc__paper", "slotine_li__paper", "slotine_li-rigid__paper", f"iafc__{REALISTIC}",
            f"slotine_li__{REALISTIC}", "slotine_li-rigid__suite-payload-2kg"} <= ids
    rigid = json.loads((reproduced / "runs" / "slotine_li-rigid__paper" / "config.json").read_text())
    assert rigid["controller"]["params"]["regressor"] == "rigid"
    realistic = json.loads((reproduced / "runs" / f"iafc__{REALISTIC}" / "metrics.json").read_text())
    assert realistic["scenario"] == REALISTIC


def test_recording_holds_every_run_with_the_csv_values_and_a_blueprint(reproduced):
    cols, n_blueprints = rrd_columns(reproduced / "reproduce.rrd")
    assert n_blueprints == 1
    for spec in (s for s in plan() if s.in_recording):
        ts = read_timeseries(reproduced / "runs" / spec.run_id)
        base = f"/runs/{spec.run_id}"
        variant = spec.run_id.rpartition("__")[2]
        for i, j in enumerate(("t1", "t2")):
            actual = at_rows(cols[f"{base}/position"], ts["t"])
            np.testing.assert_allclose(actual[:, 1 + i], np.degrees(ts[f"q_{j}"]), rtol=1e-12, atol=1e-12)
            # the desired positions: once per variant, shared by its runs
            ref = at_rows(cols[f"/reference/{variant}"], ts["t"])
            np.testing.assert_allclose(ref[:, 1 + i], np.degrees(ts[f"qref_{j}"]), atol=1e-12)
            err = at_rows(cols[f"{base}/error"], ts["t"])
            np.testing.assert_allclose(err[:, 1 + i], np.degrees(ts[f"qref_{j}"] - ts[f"q_{j}"]), atol=1e-12)
            np.testing.assert_allclose(at_rows(cols[f"{base}/torque"], ts["t"])[:, 1 + i], ts[f"tau_{j}"], atol=1e-12)
        mass = cols[f"{base}/payload/mass"]
        assert len(mass) < max(len(ts["t"]) / 10, 2)  # piecewise constant: the runs of equal values are thinned out
        np.testing.assert_allclose(at_rows(mass, ts["t"])[:, 1], ts["payload_mass"], atol=0)
    # the adaptive controllers' telemetry panels exist
    assert any(k.startswith("/runs/iafc__paper/telemetry/V_e") for k in cols)
    assert any(k.startswith("/runs/slotine_li__paper/telemetry/") for k in cols)


def test_rerun_verifies_the_recording(reproduced):
    from tt3000.runner.results.viewer import find_rerun

    exe = find_rerun()  # this environment's rerun first: one on PATH may be another version
    r = subprocess.run([exe, "rrd", "verify", str(reproduced / "reproduce.rrd")], capture_output=True, text=True,
                       timeout=120, env={**os.environ, "RERUN_ANALYTICS": "0"})
    assert r.returncode == 0, r.stderr


@pytest.mark.parametrize("which", ["reproduced", "reproduced_full"])
def test_report_numbers_are_the_runs_metrics(which, request):
    """Every cell of the metrics tables is the run's metrics.json, at the precision printed."""
    reproduced = request.getfixturevalue(which)
    specs = plan() if which == "reproduced" else plan({"duration": 0.5}, full=True, cycles=1)
    report = (reproduced / "report.md").read_text()
    keys = ["rms_error_deg_after_transient", "rms_error_deg_last_period", "rms_error_deg_loaded", "rms_torque",
            "max_torque_startup", "max_torque_after_transient"]
    checked = 0
    for scenario in dict.fromkeys(s.run_id.partition("__")[2] for s in specs):
        section = report.split(f"### {scenario}:")[1].split("###")[0].split("## ")[0]
        for line in section.splitlines():
            cells = [c.strip() for c in line.strip("|").split("|")]
            if not line.startswith("| ") or cells[0] in ("run",) or set(cells[0]) <= {"-"}:
                continue
            m = json.loads((reproduced / "runs" / f"{cells[0]}__{scenario}" / "metrics.json").read_text())
            assert cells[1].startswith(m["status"])
            for cell, key in zip(cells[2:], keys):
                if m["status"] != "ok" and key not in ("rms_torque", "max_torque_startup"):
                    assert cell.startswith(m["status"]), (cells[0], key)
                    continue
                for got, j in zip(cell.split(" / "), ("t1", "t2")):
                    want = m[j][key]
                    assert (got == "n/a") if want is None else float(got) == pytest.approx(want, rel=6e-3, abs=6e-4), \
                        (cells[0], scenario, key)
            checked += 1
    assert checked == len(specs)
    for claim in ("transient", "steady-state", "control torque", "mass variation", "Theorem 1", "as printed",
                  "Figure 4.2", "erratum", "The rules of the verdicts", "The protocol"):
        assert claim in report


def recompute_verdicts(runs_dir: Path, pair=("iafc", "slotine_li"), main="paper", variants=tuple(VARIANTS),
                       members=PAYLOAD_MEMBERS, steady="") -> dict[str, str]:
    """The claims' verdicts from the runs' metrics.json, by the rules report.md states (written here anew):
    a 5 % tie band, a 20 % margin for "significantly", duplicate (scenario, joint) pairs once, runs ended by
    a wall-clock limit never evidence."""
    def load(run):
        path = runs_dir / run / "metrics.json"
        return json.loads(path.read_text()) if path.is_file() else None

    def limited(m):
        by = m.get("ended_by")
        return (by is not None and by not in ("", "end", "duration", "completed", "finished", "diverged", "divergence")) \
            or (m["status"] == "failed" and re.search(r"time limit|wall.?clock|watchdog|timed out|timeout",
                                                      m.get("message") or "", re.I) is not None)

    def metric(run: str, joint: str, key: str):
        m = load(run)
        if not m or m["status"] != "ok" or limited(m):
            return None
        v = m[joint][key]
        if v is None:
            return math.inf if key in ("settling_time_s", "startup_settling_time_s") else None
        return float(v)

    def outcome(a, b, significant):
        if significant:
            return "win" if a <= 0.8 * b else "no"
        if a == b or (math.isfinite(max(a, b)) and abs(a - b) <= 0.05 * max(a, b)):
            return "tie"
        return "win" if a < b else "loss"

    def criterion(key, scenario=main, significant=False):
        if key in ("rms_error_deg_last_period", "rms_error_deg_loaded"):
            scenario += steady  # --full: the steady state from the long runs
        vals = [(metric(f"{pair[0]}__{scenario}", j, key), metric(f"{pair[1]}__{scenario}", j, key)) for j in ("t1", "t2")]
        if any(a is None or b is None for a, b in vals):
            return "not measured"
        got = [outcome(a, b, significant) for a, b in vals]
        if got == ["win", "win"]:
            return "holds"
        return "does not hold" if significant or "loss" in got else "tie"

    def claim(results):
        if "not measured" in results:
            return "not measured"
        for r in ("holds", "does not hold", "tie"):
            if results.count(r) == len(results):
                return r
        return "mixed"

    def evidence(scenario, joint):
        return [(load(f"{p}__{scenario}") or {}).get("status") for p in pair], \
            [sorted(((load(f"{p}__{scenario}") or {}).get(joint) or {}).items()) for p in pair]

    def distinct(scenarios, joint):
        seen, keep = [], []
        for sc in scenarios:
            ev = evidence(sc, joint)
            if ev not in seen or ev[0] == [None, None]:
                seen.append(ev)
                keep.append(sc)
        return keep

    loaded = [sc for sc in (main, *members)
              if all(sc + steady in distinct([x + steady for x in (main, *members)], j) for j in ("t1", "t2"))]
    out = {
        "transient": claim([criterion("rms_error_deg_transient"), criterion("startup_settling_time_s")]),
        "steady-state": claim([criterion("rms_error_deg_last_period", significant=True)]),
        "torque": claim([criterion("rms_torque_after_transient", significant=True),
                         criterion("max_torque_after_transient", significant=True)]),
        "mass-variation": claim([criterion("rms_error_deg_loaded", s) for s in loaded]
                                + [criterion("switch_settling_time_max_s", s) for s in loaded]),
    }
    counter, ties, unmeasured = 0, 0, 0
    for j in ("t1", "t2"):
        for s in distinct([x + steady for x in (*variants, *members)], j):
            a = metric(f"{pair[0]}__{s}", j, "rms_error_deg_last_period")
            b = metric(f"{pair[1]}__{s}", j, "rms_error_deg_last_period")
            a_run = load(f"{pair[0]}__{s}")
            if a is not None and b is not None:
                r = outcome(a, b, False)
                counter += r == "loss"
                ties += r == "tie"
            elif a is None and b is not None and a_run and not limited(a_run):
                counter += 1
            else:
                unmeasured += 1
    out["theorem-1"] = ("does not hold" if counter else "not measured" if unmeasured else "tie" if ties else "holds")
    return out


CONDITIONS = {"protocol": {}, "rigid": {"pair": ("iafc", "slotine_li-rigid")},
              "realistic": {"main": REALISTIC, "variants": (REALISTIC,), "members": ()}}


@pytest.mark.parametrize("which", ["reproduced", "reproduced_full"])
def test_every_verdict_under_every_condition_follows_from_the_metrics(which, request):
    out = request.getfixturevalue(which)
    stored = json.loads((out / "verdicts.json").read_text())
    steady = "-long" if which == "reproduced_full" else ""
    assert stored["mode"] == ("full" if steady else "default")
    report = (out / "report.md").read_text()
    head = report.split("## The protocol")[0]
    table = [ln for ln in head.splitlines() if ln.startswith("| ") and "**" in ln]
    assert len(table) == 5
    for i, (cond, kw) in enumerate(CONDITIONS.items()):
        want = recompute_verdicts(out / "runs", steady=steady, **kw)
        assert {c["key"]: c["verdict"] for c in stored[cond]} == want, cond
        # the opening table, claim by condition
        cells = [re.search(r"\*\*([^*]+)\*\*", ln.strip("|").split("|")[1 + i]).group(1) for ln in table]
        assert cells == [want[k] for k in ("transient", "steady-state", "torque", "mass-variation", "theorem-1")], cond
    if steady:
        c = next(x for x in stored["protocol"] if x["key"] == "steady-state")
        assert c["criteria"][0]["scenario"] == "paper-long"
    readme = (out / "readme_section.md").read_text()
    assert "\n".join(table) in readme and "What separates the causes" in readme


def test_every_verdict_follows_from_the_metrics_by_the_stated_rules(reproduced):
    want = recompute_verdicts(reproduced / "runs")
    stored = json.loads((reproduced / "verdicts.json").read_text())
    assert {c["key"]: c["verdict"] for c in stored["protocol"]} == want
    table = (reproduced / "report.md").read_text().split("## Claims of the study")[1].split("\n## ")[0]
    verdicts = [re.search(r"\*\*([^*]+)\*\*", line.rsplit("|", 2)[1]).group(1)
                for line in table.splitlines() if line.startswith("| ") and "**" in line]  # the header has none
    assert verdicts == [want[k] for k in ("transient", "steady-state", "torque", "mass-variation", "theorem-1")]


def test_figures_written(reproduced):
    names = {p.name for p in (reproduced / "figures").iterdir()}
    for fig in ("4_3", "4_4", "4_5", "4_6", "4_7", "4_8"):
        assert any(n.startswith(f"fig{fig}_") and n.endswith(".png") for n in names), fig


def test_replay_headless_summarises(reproduced, capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["replay", str(reproduced / "reproduce.rrd")]) == 0
    out = capsys.readouterr().out
    assert "no display" in out and "--web" in out
    run_lines = [ln for ln in out.splitlines() if ln.startswith("  runs/")]
    assert sorted(ln.split(":")[0].strip() for ln in run_lines) == sorted(f"runs/{s.run_id}" for s in plan() if s.in_recording)
    assert "/runs/iafc__paper/position " not in out  # one line per run, not every entity
    assert main(["replay", str(reproduced / "reproduce.rrd"), "--summary", "--entities"]) == 0
    assert "/runs/iafc__paper/position " in capsys.readouterr().out
    m = re.search(r"sim_time ([0-9.]+) \.\. ([0-9.]+) s", out)
    assert m and float(m.group(1)) == 0.0 and float(m.group(2)) == pytest.approx(DURATION - 0.001, abs=1e-6)


def test_replay_bad_file_exit_2(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "missing.rrd")]) == 2
    bad = tmp_path / "bad.rrd"
    bad.write_bytes(b"not a recording")
    assert main(["replay", str(bad)]) == 2
    assert "not a readable rerun recording" in capsys.readouterr().err


def test_reproduce_refuses_a_non_empty_out_dir(tmp_path, capsys):
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "f").write_text("keep me")
    assert main(["reproduce", "--out", str(tmp_path / "x"), "--set", "duration=0.1"]) == 2
    assert (tmp_path / "x" / "f").read_text() == "keep me"
    assert main(["reproduce", "--out", str(tmp_path / "y"), "--set", "durationn=0.1"]) == 2
    assert not (tmp_path / "y").exists()
    assert main(["reproduce", "--out", str(tmp_path / "z"), "--long-cycles", "3"]) == 2  # no long runs without --full
    assert main(["reproduce", "--out", str(tmp_path / "z"), "--full", "--long-cycles", "0"]) == 2
    err = capsys.readouterr().err
    assert "--long-cycles: only with --full" in err and "--long-cycles 0: expected an integer >= 1" in err
    assert not (tmp_path / "z").exists()


def test_report_tables_are_well_formed(reproduced):
    """Every Markdown table row has as many cells as its header (no stray '|' inside a cell)."""
    tables = 0
    for block in (reproduced / "report.md").read_text().split("\n\n"):
        lines = [line for line in block.splitlines() if line.startswith("|")]
        if lines:
            tables += 1
            assert len({line.count("|") for line in lines}) == 1, lines[0]
    assert tables >= 6


def test_torque_budget_matches_an_independent_computation():
    """The report's torque budget against eq. 4.2 written out here."""
    import math

    from tt3000.runner.studies.reproduce import torque_budget

    text = torque_budget()
    t = np.arange(0.0, 1.0, 0.001)
    w = 2 * math.pi
    amp = np.radians([30.0, 45.0])
    qd = amp[None, :] * w * np.sin(w * t)[:, None]
    fr = np.where(qd > 0, np.array([10.9504, 8.5941]) * qd + np.array([8.1348, 4.2454]), 0.0) + np.where(
        qd < 0, np.array([11.49036, 7.9495]) * qd + np.array([-7.2718, -4.2873]), 0.0)
    rms = np.sqrt(np.mean(fr**2, axis=0))
    assert f"friction {rms[0]:.1f} / {rms[1]:.1f} N m" in text


def test_recording_animates_the_arm_and_holds_the_telemetry(reproduced):
    """The 3D arm's link rotations are the logged joint angles; telemetry series equal the CSV's."""
    from rerun.chunk import RrdReader

    run = "iafc__paper"
    ts = read_timeseries(reproduced / "runs" / run)
    quats: dict[str, np.ndarray] = {}
    for chunk in RrdReader(str(reproduced / "reproduce.rrd")).stream().to_chunks():
        path = str(chunk.entity_path)
        b = chunk.to_record_batch()
        if path in (f"/runs/{run}/arm/link1", f"/runs/{run}/arm/link1/link2") and "Transform3D:quaternion" in b.schema.names:
            q = np.array([v[0] for v in b.column("Transform3D:quaternion").to_pylist()], dtype=float)
            t = b.column("sim_time").cast("int64").to_numpy(zero_copy_only=False) * 1e-9
            quats[path] = q[np.argsort(t, kind="stable")]
    from tt3000.runner.results.recording import pose_rows

    rows = pose_rows(ts["t"])  # the pose at 100 Hz, every 10th control period, and the last
    assert rows[1] == 10 and rows[-1] == ts["t"].size - 1
    for path, joint in ((f"/runs/{run}/arm/link1", "q_t1"), (f"/runs/{run}/arm/link1/link2", "q_t2")):
        q = quats[path]
        angle = 2.0 * np.arctan2(q[:, 2], q[:, 3])  # rotation about z
        np.testing.assert_allclose(np.angle(np.exp(1j * (angle - ts[joint][rows]))), 0.0, atol=1e-6)  # float32 storage
        np.testing.assert_allclose(q[:, :2], 0.0, atol=0)
    cols, _ = rrd_columns(reproduced / "reproduce.rrd")
    for name in ("V_e", "supervisor", "cond_G_hat"):
        np.testing.assert_allclose(at_rows(cols[f"/runs/{run}/telemetry/{name}"], ts["t"])[:, 1], ts[f"tel:{name}"],
                                   rtol=1e-12)
    # Slotine-Li's twelve estimates: one entity, its members as instances
    a_hat = at_rows(cols["/runs/slotine_li__paper/telemetry/a_hat"], ts["t"])
    sl = read_timeseries(reproduced / "runs" / "slotine_li__paper")
    names = [k for k in sl if k.startswith("tel:a_hat/")]
    assert len(names) == 12
    np.testing.assert_allclose(a_hat[:, 1:], np.column_stack([sl[k] for k in names]), rtol=1e-12)


def test_the_shipped_protocol_gains_were_never_tuned_on_a_scenario_a_verdict_reads():
    from tt3000.runner.studies.reproduce import protocol_gains, trained_on_verdicts
    from tt3000.runner.studies.tune import DEFAULT_TRAIN, REPRODUCTION_MEMBERS

    gains = protocol_gains()
    from tt3000.runner.studies.reproduce import ranked_controllers

    # every controller of the reproduction has a file, and every file of a registered controller is read (rankings)
    assert set(gains) == {e.controller for e in ENTRIES} | set(ranked_controllers())
    read = {"paper", *PAYLOAD_MEMBERS, *REPRODUCTION_MEMBERS}
    assert not read & set(DEFAULT_TRAIN)
    for c, g in gains.items():
        assert g.meta["train"] == list(DEFAULT_TRAIN) and g.meta["budget"] == gains["iafc"].meta["budget"], c
        assert trained_on_verdicts(g.meta) == [] and g.meta["held_out_diverged"] is not None, c
    # the check itself fires: a gains file tuned on paper would be named in the report
    assert trained_on_verdicts({"train": ["suite-noise-low", "paper", "suite-payload-2kg"]}) == ["paper",
                                                                                                 "suite-payload-2kg"]


def test_held_out_divergences_are_read_from_tunes_report(tmp_path):
    from tt3000.runner.studies.reproduce import _held_out_diverged

    report = tmp_path / "x.tune.json"
    report.write_text(json.dumps({"test": {"a": {"default": 3.0, "tuned": 1.5e6}, "b": {"default": 2e6, "tuned": 1.0}}}))
    assert _held_out_diverged(report) == {"default": ["b"], "tuned": ["a"]}
    report.write_text("{not json")
    assert _held_out_diverged(report) is None and _held_out_diverged(tmp_path / "missing.json") is None


def test_the_report_says_when_gains_were_not_tuned_on_equal_terms():
    from tt3000.runner.studies.reproduce import Gains, protocol_gains, protocol_section

    shipped = protocol_gains()
    assert not [ln for ln in protocol_section(shipped) if "Warning" in ln]
    other = dict(shipped)
    other["iafc"] = Gains({"gamma": 2e5}, "mine.toml", {**shipped["iafc"].meta, "budget": 4, "train": ["paper"]})
    warnings = [ln for ln in protocol_section(other) if "Warning" in ln]
    assert len(warnings) == 2
    assert "not tuned on equal terms: budget" in warnings[0] and "`iafc` 4" in warnings[0]
    assert "train" in warnings[0] and "were tuned on `paper`" in warnings[1]


def test_ctrl_c_keeps_the_finished_runs_and_removes_the_half_written_ones(tmp_path):
    """SIGINT in the middle of a reproduction: exit 130, no report, and every run directory left behind
    is a finished run (metrics.json); the runs the killed workers were writing are removed."""
    import signal
    import sys
    import time

    from procs import with_default_sigint

    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "tt3000", "reproduce", "--out", str(out), "--set", "duration=2", "--workers", "1", "-q"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=with_default_sigint)
    deadline = time.monotonic() + 120
    # wait for one finished run and one in flight (a run directory without metrics.json yet)
    while time.monotonic() < deadline and proc.poll() is None:
        dirs = [d for d in (out / "runs").glob("*") if d.is_dir()] if (out / "runs").is_dir() else []
        if any((d / "metrics.json").is_file() for d in dirs) and any(not (d / "metrics.json").is_file() for d in dirs):
            break
        time.sleep(0.02)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err
    left = [d for d in (out / "runs").iterdir() if d.is_dir()]
    assert left and all((d / "metrics.json").is_file() for d in left), [d.name for d in left]
    assert f"{len(left)} finished run(s) kept" in err
    assert not (out / "report.md").exists() and not (out / "verdicts.json").exists()


def test_long_runs_repeat_the_pick_and_place_cycle(reproduced_full):
    """A long run is the short one with its last 4-s cycle (pick at 6 s, place at 8.5 s on paper) repeated:
    written out by hand for paper's schedule, and read back from a long run's config."""
    from tt3000.runner.studies.reproduce import repeat_cycle

    sched = [[0.0, 0.0], [2.0, 2.0], [4.5, 0.0], [6.0, 2.0], [8.5, 0.0]]
    assert repeat_cycle(sched, 10.0, 18.0) == [*sched, [10.0, 2.0], [12.5, 0.0], [14.0, 2.0], [16.5, 0.0]]
    assert repeat_cycle(sched, 10.0, 15.0) == [*sched, [10.0, 2.0], [12.5, 0.0], [14.0, 2.0]]
    assert repeat_cycle([[0.0, 0.0]], 10.0, 38.0) == [[0.0, 0.0]]
    cfg = json.loads((reproduced_full / "runs" / "iafc__paper-long" / "config.json").read_text())["scenario"]
    assert cfg["duration"] == 4.5  # 0.5 s + one cycle of 4 s
    short = json.loads((reproduced_full / "runs" / "iafc__paper" / "config.json").read_text())["scenario"]
    assert {k: v for k, v in cfg.items() if k not in ("duration", "payload")} == \
        {k: v for k, v in short.items() if k not in ("duration", "payload")}
    # the first 0.5 s of the long run are the short run, bit for bit (same scenario up to its end)
    a, b = read_timeseries(reproduced_full / "runs" / "iafc__paper-long"), read_timeseries(reproduced_full / "runs" / "iafc__paper")
    n = b["t"].size
    for k in ("q_t1", "q_t2", "tau_t1", "tau_t2"):
        np.testing.assert_array_equal(a[k][:n], b[k])


def test_the_rankings_hold_every_controller_with_gains_on_their_cases(reproduced_full):
    from tt3000.runner.studies.reproduce import ranked_controllers

    report = (reproduced_full / "report.md").read_text()
    pays = report.split("## Where model-free adaptation pays")[1].split("\n## ")[0]
    every = report.split("## Ranking of every controller")[1].split("\n## ")[0]
    ranked = ranked_controllers()
    assert set(ranked) >= {"iafc", "slotine_li", "computed_torque", "pd"}
    for c in ranked:
        assert f"| `{c}` |" in pays and f"| `{c}` |" in every, c
        for case in (REALISTIC, "suite-unmodelled-standin", "paper", "suite-payload-2kg"):
            assert (reproduced_full / "runs" / f"{c}__{case}" / "metrics.json").is_file(), (c, case)
    # the leaderboard's mean rank of the last-period error, recomputed by hand on the unmodelled cases
    cases = (REALISTIC, "suite-unmodelled-standin")
    vals = {c: [json.loads((reproduced_full / "runs" / f"{c}__{case}" / "metrics.json").read_text())
                for case in cases] for c in ranked}
    for j in ("t1", "t2"):
        ranks = {c: 0.0 for c in ranked}
        for k in range(len(cases)):
            col = {c: (vals[c][k][j]["rms_error_deg_last_period"] if vals[c][k]["status"] == "ok" else math.inf)
                   for c in ranked}
            for c in ranked:
                ranks[c] += (1 + sum(col[o] < col[c] for o in ranked) + (sum(col[o] == col[c] for o in ranked) - 1) / 2) / len(cases)
        table = pays.split(f"### {j}")[1]
        row = next(ln for ln in table.splitlines() if ln.startswith("| mean rank"))
        got = [float(x) for x in row.strip("|").split("|")[1:]]
        header = next(ln for ln in table.splitlines() if ln.startswith("| case"))
        order = [h.strip().strip("`") for h in header.strip("|").split("|")[1:]]
        assert got == pytest.approx([ranks[c] for c in order], abs=6e-3), j


def test_a_run_ended_by_a_wall_clock_limit_is_run_again(tmp_path):
    """rerun_limit_ended: only the limited runs go to the executor again, their directories removed first."""
    from tt3000.runner.studies.reproduce import rerun_limit_ended

    class Backend:
        def __init__(self):
            self.seen = []

        def results(self, tasks, root):
            for t in tasks:
                self.seen.append(t.run_id)
                assert not (tmp_path / t.run_id).exists()
                yield {"run_id": t.run_id, "status": "ok", "metrics": {"status": "ok"}, "files": None}

    tasks = [Task(r, "pd", {}, {}, "paper", "paper") for r in ("a", "b", "c")]
    outcomes = [{"run_id": "a", "metrics": {"status": "failed", "message": "update raised", "ended_by": "controller"}},
                {"run_id": "b", "metrics": {"status": "failed", "message": "wall-clock limit of 60 s reached"}},
                {"run_id": "c", "metrics": {"status": "failed", "ended_by": "limit"}}]
    for r in ("b", "c"):
        (tmp_path / r).mkdir()
        (tmp_path / r / "metrics.json").write_text("{}")
    backend = Backend()
    got = rerun_limit_ended(tasks, outcomes, tmp_path, backend)
    assert backend.seen == ["b", "c"]
    assert [o.get("rerun", False) for o in got] == [False, True, True] and got[0] is outcomes[0]
