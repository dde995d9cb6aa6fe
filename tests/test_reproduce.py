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
from tt3000.runner.results.timeseries import read_timeseries
from tt3000.runner.studies.reproduce import ENTRIES, PAYLOAD_MEMBERS, VARIANTS, plan

DURATION = 1.0


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    out = tmp_path_factory.mktemp("repro") / "out"
    code = main(["reproduce", "--out", str(out), "--set", f"duration={DURATION}", "--workers", "2", "--no-progress"])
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
    assert len(plan()) == len(main) * len(VARIANTS) + (len(ENTRIES) - len(main)) + 2 * len(PAYLOAD_MEMBERS)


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


def test_report_numbers_are_the_runs_metrics(reproduced):
    """Every cell of the metrics tables is the run's metrics.json, at the precision printed."""
    report = (reproduced / "report.md").read_text()
    keys = ["rms_error_deg_after_transient", "rms_error_deg_last_period", "rms_error_deg_loaded", "rms_torque",
            "max_torque_startup", "max_torque_after_transient"]
    checked = 0
    for scenario in [*VARIANTS, *PAYLOAD_MEMBERS]:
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
    assert checked == len(plan())
    for claim in ("transient", "steady-state", "control torque", "mass variation", "Theorem 1", "as printed",
                  "Figure 4.2", "erratum", "The rules of the verdicts", "The protocol"):
        assert claim in report


def recompute_verdicts(runs_dir: Path) -> dict[str, str]:
    """The claims' verdicts from the runs' metrics.json, by the rules report.md states (written here anew)."""
    def metric(run: str, joint: str, key: str):
        path = runs_dir / run / "metrics.json"
        m = json.loads(path.read_text()) if path.is_file() else None
        if not m or m["status"] != "ok":
            return None
        v = m[joint][key]
        return math.inf if v is None and key == "settling_time_s" else v

    def criterion(key, scenario="paper", significant=False):
        vals = [(metric(f"iafc__{scenario}", j, key), metric(f"slotine_li__{scenario}", j, key)) for j in ("t1", "t2")]
        if any(a is None or b is None for a, b in vals):
            return "not measured"
        good = [a <= 0.8 * b if significant else a < b for a, b in vals]
        return "holds" if all(good) else "does not hold"

    def claim(results):
        if "not measured" in results:
            return "not measured"
        held = results.count("holds")
        return "holds" if held == len(results) else ("does not hold" if held == 0 else "mixed")

    out = {
        "transient": claim([criterion("rms_error_deg_transient"), criterion("settling_time_s")]),
        "steady-state": claim([criterion("rms_error_deg_last_period", significant=True)]),
        "torque": claim([criterion("rms_torque_after_transient", significant=True),
                         criterion("max_torque_after_transient", significant=True)]),
        "mass-variation": claim([criterion("rms_error_deg_loaded", s) for s in ("paper", *PAYLOAD_MEMBERS)]),
    }
    counter, unmeasured = 0, 0
    for s in [*VARIANTS, *PAYLOAD_MEMBERS]:
        for j in ("t1", "t2"):
            a, b = metric(f"iafc__{s}", j, "rms_error_deg_last_period"), metric(f"slotine_li__{s}", j, "rms_error_deg_last_period")
            if a is not None and b is not None:
                counter += a >= b
            elif a is None and b is not None:
                counter += 1
            elif a is None:
                unmeasured += 1
    out["theorem-1"] = "does not hold" if counter else ("not measured" if unmeasured else "holds")
    return out


def test_every_verdict_follows_from_the_metrics_by_the_stated_rules(reproduced):
    want = recompute_verdicts(reproduced / "runs")
    stored = json.loads((reproduced / "verdicts.json").read_text())
    assert {c["key"]: c["verdict"] for c in stored["protocol"]} == want
    table = (reproduced / "report.md").read_text().split("## Claims of the study")[1].split("\n## ")[0]
    verdicts = [line.rsplit("|", 2)[1].strip().strip("*") for line in table.splitlines() if line.startswith("| ")][1:]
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
    assert set(gains) == {e.controller for e in ENTRIES}  # every controller of the reproduction has a file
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
