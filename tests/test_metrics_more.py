"""Metrics (runner/results/metrics.py): what tests/test_metrics.py leaves open, on hand-built runs with the
same conventions (dt = 0.125 s, e = q_ref - q): metrics.json's run-level keys, the window helpers'
boundaries, settling and recovery at the ends of a run.  Written for the mutation run (docs/mutation.md)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from test_metrics import DT, cols, run, scenario  # the hand-built runs of tests/test_metrics.py

from tt3000.runner.results.metrics import (
    compute_metrics,
    last_period_window,
    loaded_window,
    recovery_times,
    run_metrics,
    settling_time,
)
from tt3000.runner.sim.result import SimResult


def test_run_metrics_adds_what_ran_and_the_timing_apart():
    res = dataclasses.replace(run(np.full((8, 2), 0.5)), wall_time=1.5, controller_time=0.25)
    sc = scenario(8)
    m = run_metrics(res, sc, "pd")
    assert m["controller"] == "pd" and m["scenario"] == sc.name and m["suite_version"] == sc.suite_version
    assert m["timing"] == {"wall_time_s": 1.5, "controller_time_s": 0.25}
    plain = compute_metrics(res, sc)
    assert {k: v for k, v in m.items() if k not in ("controller", "scenario", "suite_version", "timing")} == plain


def test_last_period_window_by_kind():
    assert last_period_window(scenario(8, frequency_hz=4.0)) == 0.25
    assert last_period_window(scenario(8, kind="hold", frequency_hz=4.0)) == 1.0


def test_loaded_window_boundaries():
    """Two periods exactly is long enough; a hair less is not; the last qualifying segment wins; the end is
    clipped to the stop time; a payload of 0 kg is not loaded."""
    sc = scenario(40, schedule=[[0.0, 0.0], [1.0, 2.0], [3.0, 0.0]])
    assert loaded_window(sc, 5.0) == (2.0, 3.0)
    sc = scenario(40, schedule=[[0.0, 0.0], [1.0, 2.0], [2.999, 0.0]])
    assert loaded_window(sc, 5.0) is None
    sc = scenario(40, schedule=[[0.0, 1.0], [2.0, 0.0], [2.5, 3.0]])
    assert loaded_window(sc, 5.0) == (4.0, 5.0)  # the segment from 2.5 s runs to the stop
    assert loaded_window(sc, 4.0) == (1.0, 2.0)  # stopped at 4 s the last segment is 1.5 s: the first wins
    assert loaded_window(sc, 1.5) is None  # the first is cut to 1.5 s
    sc = scenario(40, schedule=[[0.0, 2.0]])
    assert loaded_window(sc, 2.0) == (1.0, 2.0)
    assert loaded_window(scenario(40, schedule=[[0.0, 0.0]]), 5.0) is None
    sc = scenario(40, kind="cosine", frequency_hz=0.5, schedule=[[0.0, 2.0]])
    assert loaded_window(sc, 4.0) == (2.0, 4.0) and loaded_window(sc, 3.5) is None


def test_settling_time_helper():
    t = np.arange(6) * DT
    assert settling_time(t, np.array([2.0, 0.5, 0.5, 0.5, 0.5, 0.5])) == DT
    assert settling_time(t, np.array([0.5, 1.0, -1.0, 0.5, 0.5, 0.5])) == 0.0  # |e| = band is inside
    assert settling_time(t, np.array([0.5, -1.5, 0.5, 0.5, 0.5, 0.5])) == 2 * DT  # |e|, not e
    assert settling_time(t, np.full(6, 0.5), band=0.25) is None
    assert settling_time(t, np.array([0.0, 0.0, 0.0, 0.0, 0.0, 2.0])) is None
    assert settling_time(np.zeros(0), np.zeros(0)) is None


def test_recovery_times_helper_by_hand():
    """Direct calls: the pre-switch window is [ts - 1, ts); the level 2 x its RMS (floor 0.1 deg)."""
    t = np.arange(24) * DT
    e = np.zeros(24)
    e[8:16] = 0.5  # [1, 2): RMS 0.5 -> level 1.0 for a switch at 2 s
    e[16:20] = [3.0, 1.1, 0.9, -1.2]  # |e| > 1 on rows 16, 17, 19
    e[20:] = 0.2
    assert recovery_times(t, e, [2.0], 3.0) == [pytest.approx(4 * DT)]  # row 20
    assert recovery_times(t, e, [2.0], 2.5) == [None]  # the segment ends at row 19, still above
    assert recovery_times(t, e, [], 3.0) == []
    e2 = np.zeros(24)
    e2[0] = 10.0  # row 0 is outside [1, 2)
    e2[16] = 0.15
    assert recovery_times(t, e2, [2.0], 3.0) == [pytest.approx(DT)]  # level 0.1: row 16 only is above


def test_ok_run_with_no_rows_has_no_settling_time():
    res = run(np.zeros((0, 2)), status="ok", t_end=0.0)
    m = compute_metrics(res, scenario(0, duration=1.0))
    assert m["t1"]["settling_time_s"] is None and m["rows"] == 0
    assert m["t1"]["rms_error_deg_last_period"] is None and m["t1"]["mean_error_deg_last_period"] is None


def test_switch_times_reported_are_inside_the_run():
    """A switch at 0 is the initial payload (no switch), one at exactly t_stop is after the run."""
    n = 16
    e = np.zeros(n)
    sched = [[0.0, 2.0], [1.0, 0.0], [2.0, 2.0]]
    m = compute_metrics(run(cols(e, e)), scenario(n, schedule=sched))
    assert m["t1"]["recovery_time_s"] == [0.0]


def test_supervisor_duty_of_an_empty_column_and_of_a_never_on_flag():
    e = np.zeros((8, 2))
    assert compute_metrics(run(e, telemetry={"supervisor": np.zeros(8)}), scenario(8))["supervisor_duty"] == 0.0
    assert compute_metrics(run(e, telemetry={"supervisor": np.full(8, 0.5)}), scenario(8))["supervisor_duty"] == 0.0
    assert compute_metrics(run(e, telemetry={"supervisor": np.ones(8)}), scenario(8))["supervisor_duty"] == 1.0


def test_loaded_rows_window_is_half_open():
    """The loaded window [end - w, end): its first row is in, the row at its end is not (a payload that is put
    down at 2.0 s: the window is [1.0, 2.0), rows 8..15; e = 7 deg on row 16 and 3 deg on row 7 stay out)."""
    n = 24
    e = np.full(n, 1.0)
    e[7], e[16] = 3.0, 7.0
    e[8] = 2.0
    sched = [[0.0, 2.0], [2.0, 0.0]]
    m = compute_metrics(run(cols(e, e)), scenario(n, schedule=sched))
    assert m["t1"]["rms_error_deg_loaded"] == pytest.approx(math.sqrt((4.0 + 7.0) / 8.0))


def test_degrees_and_the_sign_of_the_error():
    """e = q_ref - q in degrees: q above its reference by 0.01 rad gives -0.573 deg."""
    n = 8
    z = np.zeros((n, 2))
    q_ref = np.tile([0.5, 1.0], (n, 1))
    q = q_ref + np.array([0.01, -0.02])
    res = SimResult(t=np.arange(n) * DT, q=q, qd=z, qref=q_ref, qdref=z, qddref=z, tau=z, tau_applied=z, tau_d=z,
                    payload_mass=np.zeros(n), telemetry={}, status="ok", message="", t_end=n * DT)
    m = compute_metrics(res, scenario(n))
    assert m["t1"]["mean_error_deg_last_period"] == pytest.approx(-math.degrees(0.01), rel=1e-9)
    assert m["t2"]["mean_error_deg_last_period"] == pytest.approx(math.degrees(0.02), rel=1e-9)
    assert m["t1"]["iae"] == pytest.approx(0.01 * n * DT, rel=1e-9)


def test_recovery_without_rows_before_the_switch_and_empty_segments():
    """No row in [ts - 1, ts): the level is the 0.1 deg floor.  A switch whose segment has no row gives None and
    the next switch is still measured."""
    t = 5.0 + np.arange(8) * DT  # rows from 5 s on; a switch at 3 s has nothing before it
    e = np.array([0.5, 0.05, 0.05, 0.05, 0.05, 0.05, 0.05, 0.05])
    assert recovery_times(t, e, [3.0], 6.0) == [pytest.approx(5.125 - 3.0)]
    t = np.arange(24) * DT
    e = np.zeros(24)
    e[9] = 1.0  # row 9 (1.125 s) is above the floor after the second switch
    assert recovery_times(t, e, [1.01, 1.02], 3.0) == [None, pytest.approx(1.25 - 1.02)]


def test_no_rows_reports_no_switch():
    res = run(np.zeros((0, 2)), status="ok", t_end=0.0)
    m = compute_metrics(res, scenario(0, duration=1.0, schedule=[[0.0, 0.0], [0.5, 2.0]]))
    assert m["t1"]["recovery_time_s"] == [] and m["t2"]["recovery_time_s"] == []


def test_start_up_window_excludes_its_end():
    """dt = 0.1 s: the row at t = 0.2 s exactly is after the start-up (t < 0.2 s)."""
    n = 10
    tau = np.ones(n)
    tau[2] = 5.0
    assert 2 * 0.1 == 0.2  # the row sits on the boundary in floating point
    m = compute_metrics(run(np.zeros((n, 2)), dt=0.1, tau=cols(tau, tau)), scenario(n, dt=0.1, sim_dt=0.01))
    assert m["t1"]["max_torque_startup"] == 1.0 and m["t1"]["max_torque_after_startup"] == 5.0
