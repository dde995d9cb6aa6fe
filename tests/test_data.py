"""Results as data (issue 24): RunResult.to_pandas(), Parquet key-value metadata, a short repr, the
warning for replicates that cannot differ, and the README's `tt3000 list groups`."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

import tt3000
from tt3000.runner.cli.app import main


@pytest.fixture(scope="module")
def a_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("data") / "r"
    return tt3000.run("pd", "paper", overrides={"duration": 0.3, "noise.q_std": 1e-4}, out=out)


def test_to_pandas_is_the_time_series_indexed_by_time(a_run):
    pd = pytest.importorskip("pandas")
    df = a_run.to_pandas()
    assert isinstance(df, pd.DataFrame) and df.index.name == "t" and len(df) == 300
    np.testing.assert_array_equal(df.index.to_numpy(), a_run.timeseries["t"])
    for col in ("q_t1", "tau_t2", "payload_mass"):
        np.testing.assert_array_equal(df[col].to_numpy(), a_run.timeseries[col])
    assert df.attrs["units"]["q_t1"] == "rad" and df.attrs["units"]["tau_applied_t2"] == "N m"
    assert df.attrs["controller"] == "pd" and df.attrs["scenario"] == "paper"
    loaded = tt3000.load_run(a_run.out).to_pandas()
    pd.testing.assert_frame_equal(loaded, df, check_freq=False)


def test_the_parquet_file_carries_units_scenario_controller_and_versions(a_run):
    import pyarrow.parquet as pq

    meta = {k.decode(): json.loads(v) for k, v in pq.read_schema(a_run.out / "timeseries.parquet").metadata.items()
            if k.startswith(b"tt3000.")}
    config = json.loads((a_run.out / "config.json").read_text())
    assert meta["tt3000.units"]["t"] == "s" and meta["tt3000.units"]["qd_t2"] == "rad/s"
    assert meta["tt3000.units"]["qddref_t1"] == "rad/s^2" and meta["tt3000.units"]["payload_mass"] == "kg"
    assert set(meta["tt3000.units"]) == set(a_run.timeseries)
    assert meta["tt3000.scenario"]["name"] == "paper" and meta["tt3000.scenario"]["duration"] == 0.3
    assert meta["tt3000.controller"] == config["controller"]
    assert meta["tt3000.versions"] == config["versions"] and "mujoco" in meta["tt3000.versions"]
    pd = pytest.importorskip("pandas")
    np.testing.assert_array_equal(pd.read_parquet(a_run.out / "timeseries.parquet")["q_t1"], a_run.timeseries["q_t1"])


def test_the_repr_is_one_short_line(a_run):
    text = repr(a_run)
    assert "\n" not in text and len(text) < 300, text
    assert text.startswith("RunResult(status='ok', controller='pd', scenario='paper', rows=300")
    assert f"{a_run.metrics['t1']['rms_error_deg']:.4g}" in text and "rms_torque" not in text


def test_replicates_that_cannot_differ_are_warned_about(tmp_path, capsys):
    out = tmp_path / "s"
    assert main(["sweep", "--controller", "pd", "--scenario", "suite-nominal", "--set", "duration=0.1", "--seeds", "2",
                 "--workers", "1", "-q", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "1 case(s) have no randomness" in err and "suite-nominal" in err and "--seeds 1" in err
    with open(out / "index.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    metric = [k for k in rows[0] if k.startswith("t1.rms_error")][0]
    assert rows[0]["seed"] != rows[1]["seed"] and rows[0][metric] == rows[1][metric]  # as the warning says
    assert main(["sweep", "--controller", "pd", "--scenario", "suite-noise-low", "--seeds", "2", "--dry-run",
                 "--out", str(tmp_path / "n")]) == 0
    assert "no randomness" not in capsys.readouterr().err  # noise: the replicates differ


def test_list_groups_is_list_suite(capsys):
    assert main(["list", "suite"]) == 0
    suite = capsys.readouterr().out
    assert main(["list", "groups"]) == 0
    assert capsys.readouterr().out == suite and "suite:payload" in suite


def test_the_docs_install_lines_name_the_extras_that_exist():
    import tomllib
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    extras = tomllib.loads((root / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    import re

    texts = [(root / "README.md").read_text(), *(p.read_text() for p in (root / "docs").glob("*.md"))]
    named = {m.group(2) for t in texts for m in re.finditer(r"pip install (-e )?'?(?:\.|tt3000-bench)\[(\w+)\]", t)}
    assert named and named <= set(extras), named - set(extras)
    assert not any("pip install 'tt3000-bench[" in t for t in texts)  # not on any index: from a clone
