"""tt3000 leaderboard: every number recomputed independently from the runs' time series files."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from tt3000.runner.cli.app import main
from tt3000.runner.config.scenario import SUITE_VERSION
from tt3000.runner.results.timeseries import read_timeseries
from tt3000.runner.studies.leaderboard import Cell, rank_cells, statistics
from tt3000.runner.studies.sweep import SweepEntry, SweepSpec, run_sweep

TRANSIENT = 1.0
# Student's t quantile for 2 degrees of freedom in closed form: t = (2p - 1) / sqrt(2 p (1 - p)).
T975_DF2 = 0.95 / math.sqrt(2 * 0.975 * 0.025)


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, encoding="utf-8", newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def board(tmp_path_factory):
    """pd at two gains on a noisy, a noise-free and a diverging case, 3 replicates each, 1.3 s runs."""
    out = tmp_path_factory.mktemp("lb")
    spec = SweepSpec(
        controllers=[SweepEntry("pd", "pd", param_grid={"kp": [800.0, 1500.0]})],
        scenarios=["suite-noise-high", "suite-nominal", "suite-delay-5"], seeds=[0, 1, 2], set={"duration": 1.3},
    )
    run_sweep(spec, out, workers=1, progress=False)
    assert main(["leaderboard", str(out), "--tol", "rms_error_deg_after_transient=3.5"]) == 0
    return out


def rms_after_transient(run_dir: Path, joint: str) -> float:
    ts = read_timeseries(run_dir)
    e = np.degrees(ts[f"qref_{joint}"] - ts[f"q_{joint}"])
    return float(np.sqrt(np.mean(e[ts["t"] >= TRANSIENT] ** 2)))


def independent(board: Path) -> dict[tuple[str, str, str], list[float | None]]:
    """(entry, case, joint) -> per replicate the RMS error after the transient, None if not finished."""
    out: dict[tuple[str, str, str], list[float | None]] = {}
    for r in read_csv(board / "index.csv"):
        for j in ("t1", "t2"):
            v = rms_after_transient(board / r["run_dir"], j) if r["status"] == "ok" else None
            out.setdefault((r["entry"], r["case"], j), []).append(v)
    return out


def test_means_and_confidence_intervals_from_the_time_series(board):
    ref = independent(board)
    rows = [r for r in read_csv(board / "leaderboard.csv") if r["metric"] == "rms_error_deg_after_transient"]
    assert len(rows) == len(ref) == 2 * 3 * 2
    checked = 0
    for r in rows:
        vals = ref[(r["entry"], r["case"], r["joint"])]
        assert int(r["n"]) == 3
        if any(v is None for v in vals):
            assert int(r["n_ok"]) == 0 and r["mean"] == ""  # suite-delay-5 diverges
            continue
        a = np.array(vals)
        mean, sd = a.mean(), a.std(ddof=1)
        assert float(r["mean"]) == pytest.approx(mean, rel=1e-9, abs=1e-12)
        hw = T975_DF2 * sd / math.sqrt(3)
        assert float(r["ci_halfwidth"]) == pytest.approx(hw, rel=1e-9, abs=1e-12)
        assert float(r["ci_low"]) == pytest.approx(mean - hw, rel=1e-9)
        assert float(r["ci_high"]) == pytest.approx(mean + hw, rel=1e-9)
        if r["case"] == "suite-noise-high":
            assert sd > 0  # replicates differ where there is noise
            checked += 1
        else:
            assert float(r["ci_halfwidth"]) == 0.0  # identical replicates
    assert checked == 4


def test_ranking_from_the_time_series(board):
    ref = independent(board)
    rows = [r for r in read_csv(board / "leaderboard.csv") if r["metric"] == "rms_error_deg_after_transient"]
    entries = ["pd[kp=800.0]", "pd[kp=1500.0]"]
    ranks: dict[tuple[str, str], list[float]] = {}
    for case in ("suite-noise-high", "suite-nominal", "suite-delay-5"):
        for j in ("t1", "t2"):
            means = {e: (np.mean(ref[(e, case, j)]) if None not in ref[(e, case, j)] else math.inf) for e in entries}
            order = sorted(entries, key=lambda e: means[e])
            expected = {e: 1.5 if math.isinf(means[e]) else float(order.index(e) + 1) for e in entries}
            for r in rows:
                if r["case"] == case and r["joint"] == j:
                    assert float(r["rank"]) == expected[r["entry"]], (case, j, r["entry"])
            for e in entries:
                ranks.setdefault((e, j), []).append(expected[e])
    ranking = [r for r in read_csv(board / "ranking.csv") if r["metric"] == "rms_error_deg_after_transient"]
    for r in ranking:
        assert float(r["mean_rank"]) == pytest.approx(np.mean(ranks[(r["entry"], r["joint"])]))
    for j in ("t1", "t2"):
        mine = {r["entry"]: int(r["place"]) for r in ranking if r["joint"] == j}
        best = min(entries, key=lambda e: np.mean(ranks[(e, j)]))
        assert mine[best] == 1


def test_robustness_shares_from_the_time_series(board):
    ref = independent(board)
    tol = 3.5
    rob = {(r["entry"], r["criterion"]): r for r in read_csv(board / "robustness.csv")}
    for e in ("pd[kp=800.0]", "pd[kp=1500.0]"):
        per_group = {}
        for case, group in (("suite-noise-high", "noise"), ("suite-nominal", "nominal"), ("suite-delay-5", "delay")):
            t1, t2 = ref[(e, case, "t1")], ref[(e, case, "t2")]
            passed = sum(1 for a, b in zip(t1, t2) if a is not None and b is not None and a <= tol and b <= tol)
            per_group[group] = passed / 3
            r = rob[(e, group)]
            assert (int(r["n_pass"]), int(r["n_runs"])) == (passed, 3)
            assert float(r["share"]) == pytest.approx(passed / 3)
        assert float(rob[(e, "score")]["share"]) == pytest.approx(np.mean(list(per_group.values())))
        assert float(rob[(e, "all")]["share"]) == pytest.approx(sum(per_group.values()) / 3)
    # the tolerance separates the two gains somewhere (the check is not vacuous)
    shares = {e: float(rob[(e, "all")]["share"]) for e in ("pd[kp=800.0]", "pd[kp=1500.0]")}
    assert 0 < max(shares.values()) and min(shares.values()) < 2 / 3


def test_markdown_has_every_metric_table(board):
    md = (board / "leaderboard.md").read_text(encoding="utf-8")
    for key in ("## Summary", "## Robustness", "## `rms_error_deg_after_transient` (deg; lower is better)",
                "## `torque_rate_rms`", "## `mean_error_deg_last_period` (deg; closer to 0 is better)",
                "diverged 3 of 3", f"Suite version {SUITE_VERSION}", "95 % confidence"):
        assert key in md, key


def test_statistics_and_ranks_against_textbook_values():
    c = statistics([1.0, 2.0, 3.0], 3, 3, 0.95)
    assert (c.mean, c.std) == (2.0, 1.0)
    assert c.half_width == pytest.approx(T975_DF2 / math.sqrt(3), rel=1e-12)
    one = statistics([4.0], 1, 1, 0.95)
    assert one.mean == 4.0 and math.isnan(one.half_width)
    cells = [Cell(2, 2, [1, 1], 1.0, 0, 0), Cell(2, 2, [3, 3], 3.0, 0, 0), Cell(2, 2, [1, 1], 1.0, 0, 0),
             Cell(2, 1, [0.5], 0.5, math.nan, math.nan)]
    rank_cells(cells, "lower")
    assert [c.rank for c in cells] == [1.5, 3.0, 1.5, 4.0]  # ties share, an unfinished replicate ranks last
    signed = [Cell(1, 1, [-0.1], -0.1, 0, 0), Cell(1, 1, [0.05], 0.05, 0, 0)]
    rank_cells(signed, "zero")
    assert [c.rank for c in signed] == [2.0, 1.0]


def test_bad_leaderboard_input_exits_2(board, tmp_path, capsys):
    assert main(["leaderboard", str(tmp_path)]) == 2
    assert "no sweep index" in capsys.readouterr().err
    assert main(["leaderboard", str(board), "--metric", "rms_eror"]) == 2
    assert "rms_eror" in capsys.readouterr().err
    assert main(["leaderboard", str(board), "--tol", "max_torque"]) == 2
    assert "METRIC=VALUE" in capsys.readouterr().err


def test_zero_width_intervals_are_explained(board):
    """suite-nominal has no randomness: its replicates repeat bit for bit, and the board says so."""
    md = (board / "leaderboard.md").read_text(encoding="utf-8")
    assert "identical results on 1 case(s) (suite-nominal)" in md and "zero wide" in md


def test_statistics_of_extreme_values_without_overflow():
    """Found by tests/test_properties.py: values near the float range overflowed (numpy warnings, inf
    std), and +inf with -inf among the replicates gave a NaN warning."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        big = statistics([2.68e154, 0.0], 2, 2, 0.95)
        assert big.mean == pytest.approx(1.34e154) and big.std == pytest.approx(2.68e154 / math.sqrt(2))
        assert big.half_width == pytest.approx(math.tan(0.475 * math.pi) * big.std / math.sqrt(2), rel=1e-9)  # t, 1 dof
        huge = statistics([1e300, 1.1e300], 2, 2, 0.95)
        assert huge.mean == pytest.approx(1.05e300) and huge.std == pytest.approx(0.1e300 / math.sqrt(2))
        both = statistics([math.inf, -math.inf], 2, 2, 0.95)
        assert math.isnan(both.mean) and math.isnan(both.half_width)
        never = statistics([math.inf, 1.0], 2, 2, 0.95)
        assert never.mean == math.inf and math.isnan(never.half_width)
