"""compute_metrics against hand computations on small hand-built runs (no simulation).

Each test builds a SimResult row by row, t_k = k dt as the loop logs it, with an error
e = q_ref - q and torques chosen so that every metric has a closed form, written out in the test.
The control period is DT = 0.125 s unless a test says otherwise: a power of two, so every t_k, every
window edge (1 s, t_stop - 1/f) and every recovery time is exact in binary, and a boundary row is in
or out of a window by the definition alone, never by rounding.  The arrays are designed so that the
plausible slips (a window one row off, > for >=, RMS for mean, the command for the applied torque,
a missing dt) each change a number.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from tt3000.runner.config.scenario import load_scenario
from tt3000.runner.results.metrics import (
    compute_metrics,
    last_period_window,
    loaded_window,
    recovery_times,
    run_metrics,
    settling_time,
)
from tt3000.runner.sim.result import SimResult

DT = 0.125  # s, control period of the hand-built runs (8 rows per second)
QREF = (0.5, 1.0)  # rad, the reference the error is measured from (nonzero: e needs q_ref, not just q)

#: Every per-joint key compute_metrics reports; a new metric fails test_constant_error_and_torque
#: until it has a hand-computed expectation there.
JOINT_KEYS = {
    "rms_error_deg", "max_error_deg", "rms_error_deg_last_period", "rms_error_deg_after_transient",
    "max_error_deg_after_transient", "ise", "iae", "itae", "rms_torque", "max_torque", "control_energy",
    "torque_total_variation", "torque_rate_rms", "rms_torque_commanded", "max_torque_commanded",
    "recovery_time_s", "mean_error_deg_last_period", "rms_error_deg_transient", "settling_time_s",
    "rms_error_deg_loaded", "rms_torque_after_transient", "max_torque_after_transient", "max_torque_startup",
    "max_torque_after_startup", "startup_settling_time_s", "switch_settling_time_max_s", "control_energy_transient",
}
RUN_KEYS = {"status", "message", "ended_by", "t_end", "diverged_at", "rows", "supervisor_duty", "t1", "t2"}


def scenario(rows, *, dt=DT, sim_dt=DT / 16, kind="cosine", frequency_hz=1.0, schedule=((0.0, 0.0),), duration=None):
    """The paper scenario with what the metrics read set explicitly (control_dt, reference, payload)."""
    return load_scenario("paper", {
        "control_dt": dt,
        "sim_dt": sim_dt,
        "duration": duration if duration is not None else max(rows, 1) * dt,
        "reference.kind": kind,
        "reference.frequency_hz": frequency_hz,
        "payload.schedule": [list(p) for p in schedule],
    })


def cols(a, b):
    """Two per-joint columns (N,) -> (N, 2)."""
    return np.column_stack([np.asarray(a, float), np.asarray(b, float)]).reshape(-1, 2)


def run(e_deg, *, dt=DT, tau=None, tau_cmd=None, status="ok", message="", t_end=None, telemetry=None, qref=QREF):
    """A SimResult whose error q_ref - q is ``e_deg`` (N, 2) deg; tau (applied) and tau_cmd (N, 2) N m."""
    e = np.radians(np.asarray(e_deg, float).reshape(-1, 2))
    n = e.shape[0]
    z = np.zeros((n, 2))
    q_ref = z + np.asarray(qref, float)
    tau = z.copy() if tau is None else np.asarray(tau, float).reshape(n, 2)
    tau_cmd = tau.copy() if tau_cmd is None else np.asarray(tau_cmd, float).reshape(n, 2)
    return SimResult(
        t=np.arange(n) * dt, q=q_ref - e, qd=z.copy(), qref=q_ref, qdref=z.copy(), qddref=z.copy(),
        tau=tau_cmd, tau_applied=tau, tau_d=z.copy(), payload_mass=np.zeros(n),
        telemetry={k: np.asarray(v, float) for k, v in (telemetry or {}).items()},
        status=status, message=message, t_end=n * dt if t_end is None else t_end,
    )


def approx(x):
    return pytest.approx(x, rel=1e-9, abs=1e-12)


def check(joint, expected):
    """Each key of ``expected`` in the joint's metrics: None exactly, lists exactly, numbers to 1e-9."""
    for key, want in expected.items():
        got = joint[key]
        if want is None or isinstance(want, list):
            assert got == want, f"{key}: {got!r} != {want!r}"
        else:
            assert got == approx(want), f"{key}: {got!r} != {want!r}"


# ----------------------------------------------------------------------------------------------
# Error and torque metrics: closed forms


def test_constant_error_and_torque_every_key():
    """e constant (0.5 deg on t1, -2 deg on t2), tau constant (3, -4 N m applied of 5, -6 commanded).

    N = 24 rows, dt = 0.125 s (3 s).  For a constant c: every RMS and max is |c|, the signed mean is c;
    ISE = N dt c^2 and IAE = N dt |c| (c in rad); ITAE = dt sum t_k |c| = dt^2 |c| N (N - 1) / 2 =
    0.015625 * 276 |c|.  Constant tau: RMS = max = |tau|, energy = N dt tau^2, no variation and no
    rate.  No payload switch, so no recovery times.  Every key is checked, for both joints.
    """
    n = 24
    c = (0.5, -2.0)
    applied, command = (3.0, -4.0), (5.0, -6.0)
    m = compute_metrics(run(np.tile(c, (n, 1)), tau=np.tile(applied, (n, 1)), tau_cmd=np.tile(command, (n, 1))),
                        scenario(n))
    assert set(m) == RUN_KEYS
    assert m["status"] == "ok" and m["message"] == "" and m["t_end"] == 3.0 and m["rows"] == 24
    assert m["diverged_at"] is None and m["supervisor_duty"] is None and m["ended_by"] is None
    for j, name in enumerate(("t1", "t2")):
        assert set(m[name]) == JOINT_KEYS
        cr = math.radians(abs(c[j]))
        check(m[name], {
            "rms_error_deg": abs(c[j]), "max_error_deg": abs(c[j]),
            "rms_error_deg_last_period": abs(c[j]), "mean_error_deg_last_period": c[j],
            "rms_error_deg_after_transient": abs(c[j]), "max_error_deg_after_transient": abs(c[j]),
            "ise": 3.0 * cr**2, "iae": 3.0 * cr, "itae": 0.015625 * 276 * cr,
            "rms_torque": abs(applied[j]), "max_torque": abs(applied[j]), "control_energy": 3.0 * applied[j] ** 2,
            "torque_total_variation": 0.0, "torque_rate_rms": 0.0,
            "rms_torque_commanded": abs(command[j]), "max_torque_commanded": abs(command[j]),
            "recovery_time_s": [],
            "rms_error_deg_transient": abs(c[j]), "rms_error_deg_loaded": None,
            # 0.5 deg is within the 1 deg band from the start; 2 deg never settles
            "settling_time_s": 0.0 if abs(c[j]) <= 1.0 else None,
            "startup_settling_time_s": 0.0 if abs(c[j]) <= 1.0 else None, "switch_settling_time_max_s": None,
            "control_energy_transient": 1.0 * applied[j] ** 2,  # the 8 rows of t < 1 s, dt = 0.125
            "rms_torque_after_transient": abs(applied[j]), "max_torque_after_transient": abs(applied[j]),
            "max_torque_startup": abs(applied[j]), "max_torque_after_startup": abs(applied[j]),
        })


def test_ramp_error():
    """e = r t with r = 2 deg/s on t1 and -2 deg/s on t2, N = 24 rows (t_k = k dt, k = 0..23).

    Sums of k and k^2 over 0..23: 276 and 23 * 24 * 47 / 6 = 4324; over 8..23 (t >= 1 s): 4324 - 140
    = 4184; over 16..23 (the last 1 s): 4324 - 1240 = 3084, sum k = 156.  With a = r dt (deg per row):
    RMS = a sqrt(4324/24), max = 23 a, after-transient RMS = a sqrt(4184/16), last-period RMS =
    a sqrt(3084/8) and mean = a 156/8 (signed); ISE = r^2 dt^3 4324, IAE = r dt^2 276,
    ITAE = dt sum t_k r t_k = r dt^3 4324 (r in rad/s).
    """
    n, r = 24, 2.0
    k = np.arange(n)
    m = compute_metrics(run(cols(r * k * DT, -r * k * DT)), scenario(n))
    a, rr = r * DT, math.radians(r)
    for name, sign in (("t1", 1.0), ("t2", -1.0)):
        check(m[name], {
            "rms_error_deg": a * math.sqrt(4324 / 24), "max_error_deg": 23 * a,
            "rms_error_deg_after_transient": a * math.sqrt(4184 / 16), "max_error_deg_after_transient": 23 * a,
            "rms_error_deg_last_period": a * math.sqrt(3084 / 8), "mean_error_deg_last_period": sign * a * 156 / 8,
            "ise": rr**2 * DT**3 * 4324, "iae": rr * DT**2 * 276, "itae": rr * DT**3 * 4324,
        })


def test_sine_error():
    """e = A sin(2 pi t), 8 samples a period, 3 periods (A = 1.5 deg on t1, 0.25 deg on t2).

    The mean of sin^2 over whole periods of M >= 3 equally spaced samples is exactly 1/2, so every
    RMS (whole run, t >= 1 s, last period) is A / sqrt(2), and ISE = N dt A^2 / 2 = 1.5 A^2 (rad).
    The samples sin(k pi / 4) include +-1 (max = A) and sum to 0 over the last period (mean 0);
    sum |sin| over one period is 2 + 2 sqrt(2), so IAE = 3 (2 + 2 sqrt 2) A dt.
    """
    n = 24
    s = np.sin(2 * np.pi * np.arange(n) * DT)
    amp = (1.5, 0.25)
    m = compute_metrics(run(cols(amp[0] * s, amp[1] * s)), scenario(n))
    for name, a in zip(("t1", "t2"), amp):
        ar = math.radians(a)
        check(m[name], {
            "rms_error_deg": a / math.sqrt(2), "max_error_deg": a,
            "rms_error_deg_after_transient": a / math.sqrt(2), "max_error_deg_after_transient": a,
            "rms_error_deg_last_period": a / math.sqrt(2), "mean_error_deg_last_period": 0.0,
            "ise": 1.5 * ar**2, "iae": 3 * (2 + 2 * math.sqrt(2)) * ar * DT,
        })


@pytest.mark.parametrize("kind, frequency_hz, w", [
    ("cosine", 1.0, 8),   # 1 s = 8 rows
    ("cosine", 2.0, 4),   # 0.5 s
    ("cosine", 0.5, 16),  # 2 s
    ("hold", 4.0, 8),     # a hold ignores frequency_hz: 1 s, not 0.25 s
])
def test_last_period_window_is_one_reference_period_with_its_first_row(kind, frequency_hz, w):
    """The steady-state window is the last w rows, t >= t_stop - window with t_stop = N dt.

    e (t1) = 7 deg before the window, 5 deg on the row just before it, 3 deg on its first row
    (t = t_stop - window exactly: inside), 1 deg on the other w - 1 rows.  So RMS = sqrt((9 + w - 1)/w)
    and mean = (3 + w - 1)/w; one row more (5 deg) or less (no 3 deg) changes both.  t2 = -t1: the
    mean keeps the sign of e, the RMS does not.
    """
    n = 24
    e = np.full(n, 7.0)
    e[n - w - 1], e[n - w], e[n - w + 1:] = 5.0, 3.0, 1.0
    m = compute_metrics(run(cols(e, -e)), scenario(n, kind=kind, frequency_hz=frequency_hz))
    rms, mean = math.sqrt((9 + w - 1) / w), (3 + w - 1) / w
    check(m["t1"], {"rms_error_deg_last_period": rms, "mean_error_deg_last_period": mean})
    check(m["t2"], {"rms_error_deg_last_period": rms, "mean_error_deg_last_period": -mean})


@pytest.mark.parametrize("dt, sim_dt, n", [(0.1, 0.01, 30), (0.001, 0.001, 3000)])
def test_last_period_window_has_one_period_of_rows_at_decimal_control_periods(dt, sim_dt, n):
    """At dt = 0.1 s and 0.001 s (not exact in binary) the last 1 s is still exactly 1 / dt rows.

    t_k = k dt as the loop logs it; at dt = 0.1, t_20 = 2.0 but t_stop - 1 = 2.0000000000000004, so
    the window's first row is in only through a rounding tolerance.  e = 1 deg on the window's first
    row (index n - 1/dt), 10 deg on the row before it, 0 elsewhere: RMS = sqrt(dt) deg, mean = dt deg.
    """
    w = round(1.0 / dt)
    e = np.zeros(n)
    e[n - w], e[n - w - 1] = 1.0, 10.0
    m = compute_metrics(run(cols(e, e), dt=dt), scenario(n, dt=dt, sim_dt=sim_dt))
    check(m["t1"], {"rms_error_deg_last_period": math.sqrt(1.0 / w), "mean_error_deg_last_period": 1.0 / w})


@pytest.mark.parametrize("transient_s", [None, 2.0])
def test_transient_window_starts_at_its_boundary_row(transient_s):
    """After-transient metrics use the rows with t >= T (default T = 1 s), the row at t = T included.

    e = 10 deg for t < T, 2 deg at t = T, 1 deg after.  With K = N - T/dt rows from T on:
    RMS = sqrt((4 + K - 1)/K), max = 2 (10 if a row before T leaked in, 1 if the T row dropped out).
    """
    n = 24
    big_t = 1.0 if transient_s is None else transient_s
    k0 = int(big_t / DT)
    e = np.full(n, 1.0)
    e[:k0], e[k0] = 10.0, 2.0
    sc, res = scenario(n), run(cols(e, 0.5 * e))
    m = compute_metrics(res, sc) if transient_s is None else compute_metrics(res, sc, transient_s=transient_s)
    big_k = n - k0
    for name, f in (("t1", 1.0), ("t2", 0.5)):
        check(m[name], {
            "rms_error_deg_after_transient": f * math.sqrt((4 + big_k - 1) / big_k),
            "max_error_deg_after_transient": 2.0 * f,
            "max_error_deg": 10.0 * f,
        })


def test_torque_metrics_use_the_applied_torque_and_report_the_command_apart():
    """Applied torque differs from the command as saturation (t1) and delay (t2) make it differ.

    t1: command u = [0, 4, -8, 2, 6, -2, 0, 4], applied = u clipped to +-3 = [0, 3, -3, 2, 3, -2, 0, 3]:
    sum tau^2 = 44 -> RMS sqrt(44/8), energy 44 dt; max 3; |differences| 3, 6, 5, 1, 5, 2, 3 -> total
    variation 25, rate RMS sqrt(109/7)/dt; command: sum u^2 = 140 -> RMS sqrt(140/8), max |-8| = 8.
    t2: command -1, ..., -8, applied = the command 2 rows late = [0, 0, -1, ..., -6]: sum = 91, max 6,
    variation 6, six unit steps in seven differences -> rate sqrt(6/7)/dt; command sum u^2 = 204, max 8.
    """
    u1 = np.array([0, 4, -8, 2, 6, -2, 0, 4.0])
    a1 = np.array([0, 3, -3, 2, 3, -2, 0, 3.0])
    u2 = -np.arange(1, 9.0)
    a2 = np.array([0, 0, -1, -2, -3, -4, -5, -6.0])
    m = compute_metrics(run(np.zeros((8, 2)), tau=cols(a1, a2), tau_cmd=cols(u1, u2)), scenario(8))
    check(m["t1"], {
        "rms_torque": math.sqrt(44 / 8), "max_torque": 3.0, "control_energy": 44 * DT,
        "torque_total_variation": 25.0, "torque_rate_rms": math.sqrt(109 / 7) / DT,
        "rms_torque_commanded": math.sqrt(140 / 8), "max_torque_commanded": 8.0,
    })
    check(m["t2"], {
        "rms_torque": math.sqrt(91 / 8), "max_torque": 6.0, "control_energy": 91 * DT,
        "torque_total_variation": 6.0, "torque_rate_rms": math.sqrt(6 / 7) / DT,
        "rms_torque_commanded": math.sqrt(204 / 8), "max_torque_commanded": 8.0,
    })


def test_square_wave_torque_chattering():
    """tau = A (-1)^k, A = 2 N m, N = 24 (t1; t2 stays 0): the worst chattering at this sample rate.

    Every difference is +-2A: total variation 2A (N - 1) = 92 N m, rate RMS 2A/dt = 32 N m/s;
    RMS = max = A, energy N dt A^2 = 12.  t2: all zero.
    """
    n, a = 24, 2.0
    sq = a * (-1.0) ** np.arange(n)
    m = compute_metrics(run(np.zeros((n, 2)), tau=cols(sq, np.zeros(n))), scenario(n))
    check(m["t1"], {"torque_total_variation": 92.0, "torque_rate_rms": 32.0, "rms_torque": 2.0, "max_torque": 2.0,
                    "control_energy": 12.0})
    check(m["t2"], {"torque_total_variation": 0.0, "torque_rate_rms": 0.0, "rms_torque": 0.0, "control_energy": 0.0})


def test_torque_step_rate_rms_is_a_mean_over_the_differences():
    """One step of S = 5 N m at row 10 of 24: a single nonzero difference among N - 1 = 23.

    Total variation S; rate RMS = (S/dt) / sqrt(23) (a mean over 24 would give / sqrt(24));
    RMS = S sqrt(14/24), energy 14 dt S^2 = 43.75.
    """
    n, s = 24, 5.0
    step = np.where(np.arange(n) >= 10, s, 0.0)
    m = compute_metrics(run(np.zeros((n, 2)), tau=cols(step, -step)), scenario(n))
    for name in ("t1", "t2"):
        check(m[name], {"torque_total_variation": s, "torque_rate_rms": s / DT / math.sqrt(23),
                        "rms_torque": s * math.sqrt(14 / 24), "max_torque": s, "control_energy": 43.75})


# ----------------------------------------------------------------------------------------------
# Recovery time after a payload switch


def test_recovery_time_ends_on_the_first_row_after_the_last_excursion():
    """Switch at 3 s (row 24 of 40): recovery = t of the first row after the last |e| > level, minus 3.

    t1: 6 deg for t < 2 s (outside the 1 s pre-switch window [2, 3)), then 1 deg on rows 16 and 17
    (t = 2.0, the window's first row, and 2.125) and 0 on rows 18..23: RMS 0.5 -> level 1.0 deg.
    After the switch: 3.0, 0.2, 1.5, 0.9, then 0.3: the last row above 1.0 is row 26 (1.5;
    re-crossing after 0.2), so recovery = t_27 - 3 = 0.375 s.  The slips give other answers: the last
    excursion's own row 0.25; the first row back below 0.125; level 1x RMS or 2x mean |e| (0.5) 0.5;
    2x max (2.0) 0.125; without row 16 (level 0.76) 0.5; a 0.5 s window (level 0.1) None; the switch
    row in the window (level 2.2) 0.125; every row before 3 s (level 9.8) 0.0.
    t2: 0.03 deg throughout, below the 0.1 deg floor: 0.0 (never above).
    """
    n = 40
    e = np.full(n, 6.0)
    e[16:24] = [1, 1, 0, 0, 0, 0, 0, 0]
    e[24:28] = [3.0, 0.2, 1.5, 0.9]
    e[28:] = 0.3
    m = compute_metrics(run(cols(e, np.full(n, 0.03))), scenario(n, schedule=[[0, 0], [3.0, 2.0]]))
    assert m["t1"]["recovery_time_s"] == [0.375]
    assert m["t2"]["recovery_time_s"] == [0.0]


def test_recovery_times_of_several_switches_each_within_its_own_segment():
    """Switches at 2, 3 and 4 s (rows 16, 24, 32 of 40); each segment ends at the next switch.

    t1: 0 for t < 1, 0.2 deg on [1, 2) -> level 0.4.  Segment [2, 3): 2.0, six rows of 0.1, then 0.8
    on its last row: still above when the next switch comes -> None (row 24, 0.3 deg, belongs to the
    next segment; counted here it would give 1.0).  Pre-switch window [2, 3): sum e^2 = 4 + 0.06 + 0.64
    -> level 2 sqrt(4.7/8) = 1.53.  Segment [3, 4): 0.3, 2.5, then 0.3 -> t_26 - 3 = 0.25.  Pre-window
    [3, 4): level 2 sqrt(6.88/8) = 1.85; segment [4, 5): 0.3 throughout -> 0.0.  t2: all 0 -> 0.0 each.
    """
    n = 40
    e = np.zeros(n)
    e[8:16] = 0.2
    e[16:24] = [2.0, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.8]
    e[24:32] = [0.3, 2.5, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3]
    e[32:] = 0.3
    sc = scenario(n, schedule=[[0, 0], [2.0, 2.0], [3.0, 0.0], [4.0, 2.0]])
    m = compute_metrics(run(cols(e, np.zeros(n))), sc)
    assert m["t1"]["recovery_time_s"] == [None, 0.25, 0.0]
    assert m["t2"]["recovery_time_s"] == [0.0, 0.0, 0.0]


def test_recovery_level_has_a_floor_of_a_tenth_of_a_degree():
    """Pre-switch error 0.02 deg (2x RMS = 0.04) -> the level is the 0.1 deg floor.

    Switch at 2 s (row 16 of 24); after it: 0.5, 0.15, 0.05, 0.15, then 0.05.  Last row above 0.1 is
    row 19 -> t_20 - 2 = 0.5 s.  Without the floor (level 0.04) it never settles (None); a floor of
    0.2 deg gives 0.125; a floor of 0.1 rad (5.7 deg) gives 0.0.  t2: zero error -> 0.0.
    """
    n = 24
    e = np.full(n, 0.02)
    e[16:] = [0.5, 0.15, 0.05, 0.15, 0.05, 0.05, 0.05, 0.05]
    m = compute_metrics(run(cols(e, np.zeros(n))), scenario(n, schedule=[[0, 0], [2.0, 2.0]]))
    assert m["t1"]["recovery_time_s"] == [0.5]
    assert m["t2"]["recovery_time_s"] == [0.0]


def test_recovery_error_at_the_level_counts_as_settled():
    """|e| exactly at the level is inside the band (|e| <= level, the usual settling-band convention).

    q_ref = 0 so that e is exactly 0.1 deg in floating point; zero error before the switch at 2 s ->
    level 0.1 deg.  After: 0.5, then 0.1 on every row -> only row 16 is above: 0.125 s (a strict
    "below" would never settle: None).
    """
    assert math.degrees(math.radians(0.1)) == 0.1  # the rows below really sit on the level
    n = 24
    e = np.zeros(n)
    e[16], e[17:] = 0.5, 0.1
    m = compute_metrics(run(cols(e, e), qref=(0.0, 0.0)), scenario(n, schedule=[[0, 0], [2.0, 2.0]]))
    assert m["t1"]["recovery_time_s"] == [0.125]


def test_recovery_time_from_a_switch_between_two_samples():
    """A switch at 2.0625 s (between rows 16 and 17) counts from 2.0625, its segment from row 17.

    Pre-switch window [1.0625, 2.0625) = rows 9..16: 0 except 0.4 deg on row 16 -> level
    2 x 0.4/sqrt(8) = 0.283 deg (row 8 at t = 1.0, 5 deg, is outside it).  After: row 17 1.0 deg,
    row 18 0.25, then 0.05 -> t_18 - 2.0625 = 0.1875 s (from row 17's time it would be 0.125; without
    row 16 in the window the level is 0.1 and the answer 0.3125).
    """
    n = 24
    e = np.zeros(n)
    e[8], e[16], e[17], e[18], e[19:] = 5.0, 0.4, 1.0, 0.25, 0.05
    m = compute_metrics(run(cols(e, np.zeros(n))), scenario(n, schedule=[[0, 0], [2.0625, 2.0]]))
    assert m["t1"]["recovery_time_s"] == [0.1875]
    assert m["t2"]["recovery_time_s"] == [0.0]


def test_recovery_switches_at_the_ends_of_the_run():
    """Only switches with 0 < ts < t_stop = N dt are reported; late segments may be one row or empty.

    N = 24 (t_stop = 3 s).  Schedule: the initial entry at 0 (no switch), 2.875 (= the last row's
    time: a one-row segment), 2.9375 (after the last row: an empty segment), 3.0 and 5.0 (not in the
    run).  t1: 1 deg on the last row, 0 before -> level 0.1, the one row is above -> None; the empty
    segment -> None.  t2: zero error -> 0.0 for the one-row segment, None for the empty one.
    """
    n = 24
    e = np.zeros(n)
    e[-1] = 1.0
    sched = [[0, 0], [2.875, 2.0], [2.9375, 0.0], [3.0, 2.0], [5.0, 0.0]]
    m = compute_metrics(run(cols(e, np.zeros(n))), scenario(n, schedule=sched))
    assert m["t1"]["recovery_time_s"] == [None, None]
    assert m["t2"]["recovery_time_s"] == [0.0, None]


# ----------------------------------------------------------------------------------------------
# How a run ended; supervisor duty; no rows


def test_diverged_run():
    """A 5 s scenario that diverged in its 24th control period (rows up to t = 2.875 logged).

    A MuJoCo warning at 2.9375 s ended it: diverged_at = t_end = 2.9375 (neither the last row's time
    nor N dt = 3.0).  The steady-state metrics need a complete run: None (NaN made
    JSON-clean), so the dict serialises with allow_nan=False.  The rest is over the logged rows
    (constant 0.5 deg: RMS 0.5, ISE 3 c^2).  Of the switches at 2 and 4 s only the one before the
    end is reported (error below level 1.0 throughout -> 0.0).
    """
    n = 24
    msg = "MuJoCo warning before t = 2.9375 s: mjWARN_BADQACC"
    res = run(np.full((n, 2), 0.5), status="diverged", message=msg, t_end=2.9375)
    m = compute_metrics(res, scenario(n, duration=5.0, schedule=[[0, 0], [2.0, 2.0], [4.0, 0.0]]))
    json.dumps(m, allow_nan=False)
    assert (m["status"], m["message"], m["t_end"], m["diverged_at"], m["rows"]) == \
        ("diverged", msg, 2.9375, 2.9375, 24)
    for name in ("t1", "t2"):
        check(m[name], {
            "rms_error_deg_last_period": None, "mean_error_deg_last_period": None,
            "rms_error_deg": 0.5, "rms_error_deg_after_transient": 0.5, "ise": 3.0 * math.radians(0.5) ** 2,
            "recovery_time_s": [0.0],
        })


def test_failed_run_has_no_divergence_time():
    """A run that failed at 1.5 s (a controller fault): diverged_at None, no steady-state metrics."""
    n = 12
    res = run(np.full((n, 2), 0.5), status="failed", message="controller raised", t_end=1.5)
    m = compute_metrics(res, scenario(n, duration=3.0))
    assert (m["status"], m["message"], m["t_end"], m["diverged_at"], m["rows"]) == \
        ("failed", "controller raised", 1.5, None, 12)
    for name in ("t1", "t2"):
        check(m[name], {"rms_error_deg_last_period": None, "mean_error_deg_last_period": None, "max_error_deg": 0.5})


def test_supervisor_duty_is_the_share_of_rows_with_the_supervisor_on():
    """telemetry "supervisor" per row: on in 3 of 8 rows -> 0.375; no such telemetry -> None.

    A flag logged as a float that is not exactly 0/1 is read as on above one half: [0, 0.9, 1, 0.2,
    0, 0, 1, 0.4] is on in 3 rows, 0.375 (the mean of the values, 3.5/8, is not a share of periods).
    """
    e = np.zeros((8, 2))
    tel = {"supervisor": [0, 1, 1, 0, 0, 0, 1, 0], "V_e": np.arange(8.0)}
    assert compute_metrics(run(e, telemetry=tel), scenario(8))["supervisor_duty"] == 0.375
    tel = {"supervisor": [0, 0.9, 1, 0.2, 0, 0, 1, 0.4]}
    assert compute_metrics(run(e, telemetry=tel), scenario(8))["supervisor_duty"] == 0.375
    assert compute_metrics(run(e, telemetry={"V_e": np.ones(8)}), scenario(8))["supervisor_duty"] is None


def test_run_with_no_rows():
    """A run that failed before its first sample: 0 rows.

    Means, RMS and maxima of nothing are undefined: None.  Integrals and sums over an empty run are 0.
    No switch is reported (t_stop = 0, though the scenario switches at 2 s); an empty supervisor
    column gives None.  The dict is JSON without NaN.
    """
    res = run(np.zeros((0, 2)), status="failed", message="raised in configure/reset", t_end=0.0,
              telemetry={"supervisor": np.zeros(0)})
    m = compute_metrics(res, scenario(0, duration=3.0, schedule=[[0, 0], [2.0, 2.0]]))
    json.dumps(m, allow_nan=False)
    assert (m["rows"], m["t_end"], m["diverged_at"], m["supervisor_duty"]) == (0, 0.0, None, None)
    for name in ("t1", "t2"):
        assert set(m[name]) == JOINT_KEYS
        undefined = ["rms_error_deg", "max_error_deg", "rms_error_deg_last_period", "rms_error_deg_after_transient",
                     "max_error_deg_after_transient", "rms_torque", "max_torque", "torque_rate_rms",
                     "rms_torque_commanded", "max_torque_commanded", "mean_error_deg_last_period",
                     "rms_error_deg_transient", "settling_time_s", "rms_error_deg_loaded", "rms_torque_after_transient",
                     "max_torque_after_transient", "max_torque_startup", "max_torque_after_startup"]
        check(m[name], {k: None for k in undefined})
        check(m[name], {"ise": 0.0, "iae": 0.0, "itae": 0.0, "control_energy": 0.0, "torque_total_variation": 0.0,
                        "recovery_time_s": []})


def test_run_with_one_row():
    """One row (0.5 deg, 2 N m): the error and torque statistics are that row; no torque rate (None).

    The row at t = 0 is the whole last period and is before the 1 s transient window (None).
    ISE = dt c^2, ITAE = 0 (t = 0), energy = dt tau^2, total variation 0.
    """
    m = compute_metrics(run(np.full((1, 2), 0.5), tau=np.full((1, 2), 2.0)), scenario(1))
    c = math.radians(0.5)
    check(m["t1"], {
        "rms_error_deg": 0.5, "rms_error_deg_last_period": 0.5, "mean_error_deg_last_period": 0.5,
        "rms_error_deg_after_transient": None, "max_error_deg_after_transient": None,
        "ise": DT * c * c, "iae": DT * c, "itae": 0.0, "rms_torque": 2.0, "control_energy": DT * 4.0,
        "torque_total_variation": 0.0, "torque_rate_rms": None,
    })


def test_torque_windows_of_the_start_up_and_the_transient():
    """tau = k N m on row k (t_k = k dt, dt = 0.125 s, N = 24).

    Start-up (t < 0.2 s): rows 0 and 1, peak 1; after it: peak 23.  After the transient (t >= 1 s):
    rows 8..23, peak 23 and RMS sqrt(4184 / 16) (sum of k^2 over 8..23 = 4324 - 140).  The error metrics
    of the transient (t < 1 s): e = k deg on rows 0..7, RMS sqrt(140 / 8).
    """
    n = 24
    k = np.arange(n, dtype=float)
    m = compute_metrics(run(cols(k, k), tau=cols(k, -k)), scenario(n))
    for name in ("t1", "t2"):
        check(m[name], {"max_torque_startup": 1.0, "max_torque_after_startup": 23.0,
                        "max_torque_after_transient": 23.0, "rms_torque_after_transient": math.sqrt(4184 / 16),
                        "rms_error_deg_transient": math.sqrt(140 / 8)})


def test_settling_time_is_the_first_row_of_the_last_stretch_within_the_band():
    """|e| = 2 deg on rows 0..9, then 0.5 deg: settled from row 10, t = 1.25 s; 0.999 deg later on is within
    the band, 1.001 deg is not.  An excursion on the last row: never settled (None); a diverged run: None."""
    n = 24
    e = np.where(np.arange(n) < 10, 2.0, 0.5)
    e2 = e.copy()
    e2[15:] = 0.999  # just inside the band
    m = compute_metrics(run(cols(e, e2)), scenario(n))
    check(m["t1"], {"settling_time_s": 1.25})
    check(m["t2"], {"settling_time_s": 1.25})
    e2[20] = 1.001
    assert compute_metrics(run(cols(e, e2)), scenario(n))["t2"]["settling_time_s"] == 21 * DT
    e3 = e.copy()
    e3[-1] = 1.5
    assert compute_metrics(run(cols(e3, e3)), scenario(n))["t1"]["settling_time_s"] is None
    assert compute_metrics(run(cols(e, e), status="diverged"), scenario(n))["t1"]["settling_time_s"] is None


def test_loaded_window_is_the_last_period_of_the_last_long_enough_loaded_segment():
    """Payload on from 0.5 s to 2.5 s (2 periods of the 1 Hz reference): the window is [1.5, 2.5) s,
    rows 12..19, where e = k deg: RMS sqrt(sum k^2 / 8) over k = 12..19.  A later segment of 0.875 s
    (shorter than two periods) is not used; none at all gives None; so does a run that did not finish."""
    n = 24
    k = np.arange(n, dtype=float)
    rows = np.arange(12, 20)
    want = math.sqrt(np.sum(rows.astype(float) ** 2) / 8)
    sched = [[0.0, 0.0], [0.5, 2.0], [2.5, 0.0], [2.625, 1.0]]
    m = compute_metrics(run(cols(k, 2 * k)), scenario(n, schedule=sched))
    check(m["t1"], {"rms_error_deg_loaded": want})
    check(m["t2"], {"rms_error_deg_loaded": 2 * want})
    short = [[0.0, 0.0], [0.5, 2.0], [2.375, 0.0]]  # 1.875 s: not two periods
    assert compute_metrics(run(cols(k, k)), scenario(n, schedule=short))["t1"]["rms_error_deg_loaded"] is None
    # a segment that runs to the end of the run ends there: [1, 3) s -> window [2, 3), rows 16..23
    to_end = [[0.0, 0.0], [1.0, 2.0]]
    tail = np.arange(16, 24)
    check(compute_metrics(run(cols(k, k)), scenario(n, schedule=to_end))["t1"],
          {"rms_error_deg_loaded": math.sqrt(np.sum(tail.astype(float) ** 2) / 8)})
    assert compute_metrics(run(cols(k, k), status="diverged"), scenario(n, schedule=sched))["t1"]["rms_error_deg_loaded"] is None


# -- pinned for the mutation score (docs/mutation.md) ----------------------------------------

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
