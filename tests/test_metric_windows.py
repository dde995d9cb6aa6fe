"""The start-up transient apart from payload recovery, and the transient's control energy, by hand.

Same conventions as tests/test_metrics.py: hand-built runs at DT = 0.125 s (8 rows a second), every
window edge exact in binary, arrays chosen so that a window one row off or a wrong boundary changes
a number.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_metrics import DT, cols, run, scenario

from tt3000.runner.results.metrics import compute_metrics, settling_within, worst_switch_settling


def test_start_up_settling_ends_at_the_first_switch_and_each_switch_settles_in_its_own_segment():
    """40 rows (5 s), switches at 2 s (row 16) and 3.5 s (row 28).

    t1: 3 deg on rows 0..5, 0.5 from row 6 (t = 0.75): start-up settled at 0.75 s, although the
    switch at 2 s kicks it out again (2 deg on rows 16..18, back at row 19: 0.375 s after 2 s) and the
    switch at 3.5 s too (2 deg on rows 28..29: 0.25 s).  The last exit from the band is row 29, so
    today's settling_time_s says 3.75 s: the recovery from the last switch, not the start-up.  The
    worst switch: 0.375 s.
    t2: 3 deg until row 15 (never settled before the first switch: null), then within the band except
    the last row (2 deg): the second switch never settles (inf), settling_time_s null.
    """
    n = 40
    e1 = np.where(np.arange(n) < 6, 3.0, 0.5)
    e1[16:19] = 2.0
    e1[28:30] = 2.0
    e2 = np.where(np.arange(n) < 16, 3.0, 0.2)
    e2[-1] = 2.0
    m = compute_metrics(run(cols(e1, e2)), scenario(n, schedule=[[0, 0], [2.0, 2.0], [3.5, 0.0]]))
    assert m["t1"]["startup_settling_time_s"] == 0.75
    assert m["t1"]["switch_settling_time_max_s"] == 0.375
    assert m["t1"]["settling_time_s"] == 3.75
    assert m["t2"]["startup_settling_time_s"] is None
    assert m["t2"]["switch_settling_time_max_s"] == "inf"  # JSON: inf as text, read back by float()
    assert m["t2"]["settling_time_s"] is None
    # unfinished runs have neither
    d = compute_metrics(run(cols(e1, e2), status="diverged"), scenario(n, schedule=[[0, 0], [2.0, 2.0]]))
    assert d["t1"]["startup_settling_time_s"] is None and d["t1"]["switch_settling_time_max_s"] is None


def test_settling_within_a_segment_by_hand():
    t = np.arange(16) * DT  # 0 .. 1.875 s
    e = np.array([5, 5, 0, 0, 0, 2, 0, 0, 0, 0, 0, 0, 1.0, 1.0, 0, 3.0])
    assert settling_within(t, e, 0.0, 2.0) is None  # outside on the last row
    assert settling_within(t, e, 0.0, 1.875) == 0.75  # rows 0..14: last exit row 5, back at row 6 (0.75 s)
    assert settling_within(t, e, 0.25, 0.625) == 0.0  # rows 2..4 all within
    assert settling_within(t, e, 0.5, 1.0) == 0.25  # rows 4..7: row 5 outside, row 6 is 0.25 s after 0.5
    assert settling_within(t, e, 1.5, 1.875) == 0.0  # 1.0 deg is within the band (<=)
    assert settling_within(t, e, 3.0, 4.0) is None  # no rows
    assert worst_switch_settling(t, e, [], 2.0) is None
    assert worst_switch_settling(t, e, [0.5, 1.0], 1.875) == 0.25
    assert worst_switch_settling(t, e, [0.5, 1.0], 2.0) == math.inf


def test_control_energy_of_the_transient_window():
    """tau = k N m on row k (t1) and 2 N m (t2); 16 rows (2 s): rows 0..7 are t < 1 s, so
    E = dt sum_{k<8} k^2 = 0.125 * 140 = 17.5 and 0.125 * 8 * 4 = 4.0; the whole run's control_energy
    is 0.125 * sum_{k<16} k^2 = 155 apart."""
    n = 16
    tau = cols(np.arange(n), np.full(n, 2.0))
    m = compute_metrics(run(cols(np.zeros(n), np.zeros(n)), tau=tau), scenario(n))
    assert m["t1"]["control_energy_transient"] == pytest.approx(17.5, rel=1e-12)
    assert m["t2"]["control_energy_transient"] == pytest.approx(4.0, rel=1e-12)
    assert m["t1"]["control_energy"] == pytest.approx(155.0, rel=1e-12)
