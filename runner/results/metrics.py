"""Metrics of a run: pure numpy on the logged arrays (one row per control period).

Every metric is per joint (keys ``t1``, ``t2``).  Error e = q_ref - q (the study's sign), in degrees.
Torque tau is the torque the actuators applied (N m): the controller's command after the
scenario's control delay and torque saturation (equal to the command when both are off); the
command's own RMS and peak are ``rms_torque_commanded`` and ``max_torque_commanded``.  ``dt`` is the
control period.

=============================  =========  ==========================================================
key                            unit       definition
=============================  =========  ==========================================================
rms_error_deg                  deg        sqrt(mean e^2) over the whole run
max_error_deg                  deg        max |e| over the whole run
rms_error_deg_last_period      deg        sqrt(mean e^2) over the last period of the reference
                                          (1 / frequency_hz; the last 1 s for a "hold" reference):
                                          the steady-state error
rms_error_deg_after_transient  deg        sqrt(mean e^2) for t >= transient window (default 1 s)
max_error_deg_after_transient  deg        max |e| for t >= transient window
ise                            rad^2 s    integral of e^2 dt (e in rad)
iae                            rad s      integral of |e| dt
itae                           rad s^2    integral of t |e| dt
rms_torque                     N m        sqrt(mean tau^2)
max_torque                     N m        max |tau|
control_energy                 N^2 m^2 s  integral of tau^2 dt
torque_total_variation         N m        sum |tau[k+1] - tau[k]| (chattering)
torque_rate_rms                N m/s      sqrt(mean ((tau[k+1] - tau[k]) / dt)^2) (chattering)
rms_torque_commanded           N m        sqrt(mean u^2) of the controller's command u
max_torque_commanded           N m        max |u|
recovery_time_s                s          per payload switch: time after the switch until |e| stays
                                          below max(2 x the pre-switch RMS error, 0.1 deg) for the
                                          rest of the segment; null if it never does
mean_error_deg_last_period     deg        mean e over the last period (signed steady-state bias)
rms_error_deg_transient        deg        sqrt(mean e^2) for t < transient window (the transient)
settling_time_s                s          time from which |e| stays <= 1 deg to the end of the run;
                                          null if it never does or the run did not finish (with payload
                                          switches this is the recovery from the last one)
startup_settling_time_s        s          the start-up transient's own: time from which |e| stays
                                          <= 1 deg until the first payload switch (the end of the run
                                          without one); null if not by then or the run did not finish
switch_settling_time_max_s     s          per payload switch, the time after it from which |e| stays
                                          <= 1 deg until the next switch (the end); the worst of the
                                          switches, inf if one never settles; null without a switch
                                          or if the run did not finish
control_energy_transient       N^2 m^2 s  integral of tau^2 dt for t < transient window (the effort
                                          the transient error is bought with)
rms_error_deg_loaded           deg        sqrt(mean e^2) over the last reference period of the last
                                          loaded payload segment that lasts at least two periods
                                          (one to settle, one to measure): the steady state while
                                          carrying; null if there is none or the run did not reach
                                          its end
rms_torque_after_transient     N m        sqrt(mean tau^2) for t >= transient window
max_torque_after_transient     N m        max |tau| for t >= transient window
max_torque_startup             N m        max |tau| for t < 0.2 s (the start-up)
max_torque_after_startup       N m        max |tau| for t >= 0.2 s
=============================  =========  ==========================================================

Sign: e = q_ref - q, so e > 0 means the joint is behind (below) its reference.  Every metric above
is >= 0 except ``mean_error_deg_last_period``, which keeps the sign of e.  For every metric but
that one lower is better (the leaderboard ranks by it); for the signed bias, closer to 0 is better.
:data:`JOINT_METRICS` holds the same table for programs (unit, sign, direction).

Run-level keys: ``status`` (``ok``, ``diverged``, ``failed``), ``message``, ``t_end`` (s),
``diverged_at`` (s or null: divergence and its time), ``supervisor_duty`` (share of control periods
with the telemetry "supervisor" on, in [0, 1], when reported; lower is better), ``rows``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from tt3000.models import JOINTS
from tt3000.runner.config.files import jsonable
from tt3000.runner.config.scenario import Scenario
from tt3000.runner.sim.result import SimResult

TRANSIENT_S = 1.0
#: Start-up window (s) of max_torque_startup: an adaptive controller's first corrections.
STARTUP_S = 0.2
#: Band (deg) of settling_time_s.
SETTLE_BAND_DEG = 1.0


@dataclass(frozen=True)
class MetricInfo:
    """How to read a metric: unit, sign ("nonneg" or "signed"), better ("lower", "zero" or "none")."""

    unit: str
    sign: str
    better: str
    doc: str


#: Per-joint metrics (keys under ``t1`` and ``t2``), as in the module docstring.
JOINT_METRICS: dict[str, MetricInfo] = {
    "rms_error_deg": MetricInfo("deg", "nonneg", "lower", "RMS of e over the whole run"),
    "max_error_deg": MetricInfo("deg", "nonneg", "lower", "max |e| over the whole run"),
    "rms_error_deg_last_period": MetricInfo("deg", "nonneg", "lower", "RMS of e over the last reference period (steady state)"),
    "rms_error_deg_after_transient": MetricInfo("deg", "nonneg", "lower", "RMS of e after the transient window"),
    "max_error_deg_after_transient": MetricInfo("deg", "nonneg", "lower", "max |e| after the transient window"),
    "ise": MetricInfo("rad^2 s", "nonneg", "lower", "integral of e^2"),
    "iae": MetricInfo("rad s", "nonneg", "lower", "integral of |e|"),
    "itae": MetricInfo("rad s^2", "nonneg", "lower", "integral of t |e|"),
    "rms_torque": MetricInfo("N m", "nonneg", "lower", "RMS of the applied torque"),
    "max_torque": MetricInfo("N m", "nonneg", "lower", "peak |applied torque|"),
    "rms_torque_commanded": MetricInfo("N m", "nonneg", "lower", "RMS of the commanded torque"),
    "max_torque_commanded": MetricInfo("N m", "nonneg", "lower", "peak |commanded torque|"),
    "control_energy": MetricInfo("N^2 m^2 s", "nonneg", "lower", "integral of tau^2"),
    "torque_total_variation": MetricInfo("N m", "nonneg", "lower", "total variation of tau (chattering)"),
    "torque_rate_rms": MetricInfo("N m/s", "nonneg", "lower", "RMS rate of tau (chattering)"),
    "recovery_time_s": MetricInfo("s", "nonneg", "lower", "per payload switch, time until |e| settles (a list; null: never)"),
    "mean_error_deg_last_period": MetricInfo("deg", "signed", "zero", "mean e over the last reference period (bias)"),
    "rms_error_deg_transient": MetricInfo("deg", "nonneg", "lower", "RMS of e in the transient window"),
    "settling_time_s": MetricInfo("s", "nonneg", "lower", "time from which |e| stays within 1 deg (null: never)"),
    "startup_settling_time_s": MetricInfo("s", "nonneg", "lower", "time from which |e| stays within 1 deg until the "
                                          "first payload switch (null: not by then)"),
    "switch_settling_time_max_s": MetricInfo("s", "nonneg", "lower", "worst time after a payload switch until |e| stays "
                                             "within 1 deg to the next (inf: never; null: no switch)"),
    "control_energy_transient": MetricInfo("N^2 m^2 s", "nonneg", "lower", "integral of tau^2 in the transient window"),
    "rms_error_deg_loaded": MetricInfo("deg", "nonneg", "lower", "RMS of e over a steady-state period with the payload on"),
    "rms_torque_after_transient": MetricInfo("N m", "nonneg", "lower", "RMS of the applied torque after the transient"),
    "max_torque_after_transient": MetricInfo("N m", "nonneg", "lower", "peak |applied torque| after the transient"),
    "max_torque_startup": MetricInfo("N m", "nonneg", "lower", "peak |applied torque| in the first 0.2 s"),
    "max_torque_after_startup": MetricInfo("N m", "nonneg", "lower", "peak |applied torque| after 0.2 s"),
}

#: Run-level metrics.
RUN_METRICS: dict[str, MetricInfo] = {
    "diverged_at": MetricInfo("s", "nonneg", "none", "time of divergence (null unless status is 'diverged')"),
    "t_end": MetricInfo("s", "nonneg", "none", "last simulated time"),
    "supervisor_duty": MetricInfo("1", "nonneg", "lower", "share of control periods with the supervisor on (null: not reported)"),
}


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else math.nan


def _max_abs(x: np.ndarray) -> float:
    return float(np.max(np.abs(x))) if x.size else math.nan


def last_period_window(scenario: Scenario) -> float:
    """Length (s) of the window of ``rms_error_deg_last_period``."""
    ref = scenario.reference
    return 1.0 / float(ref.frequency_hz) if ref.kind == "cosine" else 1.0


def recovery_times(t: np.ndarray, err_deg: np.ndarray, switch_times: list[float], end: float) -> list[float | None]:
    """Per switch: seconds until |e| stays below max(2 x pre-switch RMS, 0.1 deg) until the next switch."""
    out: list[float | None] = []
    bounds = [*switch_times, end]
    for i, ts in enumerate(switch_times):
        before = (t >= ts - 1.0) & (t < ts)
        level = max(2.0 * _rms(err_deg[before]) if np.any(before) else 0.0, 0.1)
        seg = (t >= ts) & (t < bounds[i + 1])
        e = np.abs(err_deg[seg])
        ts_seg = t[seg]
        if e.size == 0:
            out.append(None)
            continue
        above = np.nonzero(e > level)[0]
        if above.size == 0:
            out.append(0.0)
        elif above[-1] == e.size - 1:
            out.append(None)
        else:
            out.append(float(ts_seg[above[-1] + 1] - ts))
    return out


def loaded_window(scenario: Scenario, t_stop: float) -> tuple[float, float] | None:
    """(start, end) s of the window of ``rms_error_deg_loaded``, or None (see the module docstring)."""
    w = last_period_window(scenario)
    sched = [(float(a), float(m)) for a, m in scenario.payload.schedule]
    bounds = [a for a, _ in sched[1:]] + [t_stop]
    best = None
    for (start, mass), end in zip(sched, bounds):
        end = min(end, t_stop)
        if mass > 0.0 and end - start >= 2.0 * w - 1e-9:
            best = (end - w, end)
    return best


def settling_time(t: np.ndarray, err_deg: np.ndarray, band: float = SETTLE_BAND_DEG) -> float | None:
    """Seconds until |e| stays within ``band`` deg to the end (0: always; None: not by the last row)."""
    outside = np.flatnonzero(np.abs(err_deg) > band)
    if outside.size == 0:
        return 0.0 if t.size else None
    if outside[-1] == t.size - 1:
        return None
    return float(t[outside[-1] + 1])


def settling_within(t: np.ndarray, err_deg: np.ndarray, start: float, end: float,
                    band: float = SETTLE_BAND_DEG) -> float | None:
    """On the rows start <= t < end: seconds after ``start`` from which |e| stays within ``band`` deg to the
    last of those rows (0: within from the first; None: outside on the last row, or no rows)."""
    rows = np.flatnonzero((t >= start) & (t < end))
    if rows.size == 0:
        return None
    outside = np.flatnonzero(np.abs(err_deg[rows]) > band)
    if outside.size == 0:
        return 0.0
    if outside[-1] == rows.size - 1:
        return None
    return float(t[rows[outside[-1] + 1]] - start)


def worst_switch_settling(t: np.ndarray, err_deg: np.ndarray, switch_times: list[float], end: float,
                          band: float = SETTLE_BAND_DEG) -> float | None:
    """The largest :func:`settling_within` over the switches' segments (inf if one never settles); None
    without a switch."""
    if not switch_times:
        return None
    bounds = [*switch_times[1:], end]
    times = [settling_within(t, err_deg, ts, b, band) for ts, b in zip(switch_times, bounds)]
    return math.inf if any(x is None for x in times) else max(times)  # type: ignore[type-var]


def compute_metrics(result: SimResult, scenario: Scenario, transient_s: float = TRANSIENT_S) -> dict[str, Any]:
    """All metrics of one run as a JSON-ready dict (see the module docstring)."""
    dt = float(scenario.control_dt)
    t = result.t
    e = result.qref - result.q
    e_deg = np.degrees(e)
    # Torque metrics use the torque the actuator applied (after delay and saturation): a controller
    # that clips its own command and one that leaves it to the actuator are judged alike.
    tau = result.tau_applied
    tau_cmd = result.tau
    window = last_period_window(scenario)
    t_stop = float(t[-1]) + dt if t.size else 0.0
    last = t >= t_stop - window - 1e-9 if t.size else np.zeros(0, bool)
    complete = result.status == "ok"
    after = t >= transient_s
    switches = [float(ts) for ts, _ in scenario.payload.schedule if ts > 0.0 and ts < t_stop]
    first_switch = switches[0] if switches else t_stop
    startup = t < STARTUP_S
    window_loaded = loaded_window(scenario, t_stop) if complete else None
    loaded = ((t >= window_loaded[0] - 1e-9) & (t < window_loaded[1] - 1e-9)) if window_loaded else None
    out: dict[str, Any] = {
        "status": result.status,
        "message": result.message,
        # What ended a run before its end (None: it ran to its end); "limit": a limit of the runner
        # (docs/limits.md), which says nothing about the control law.
        "ended_by": result.ended_by if result.ended_by is not None or result.status == "ok" else
        {"diverged": "divergence"}.get(result.status, "controller"),
        "t_end": float(result.t_end),
        "diverged_at": float(result.t_end) if result.status == "diverged" else None,
        "rows": int(t.size),
    }
    for j, name in enumerate(JOINTS):
        ej, edj, tj = e[:, j], e_deg[:, j], tau[:, j]
        dtau = np.diff(tj)
        out[name] = {
            "rms_error_deg": _rms(edj),
            "max_error_deg": _max_abs(edj),
            "rms_error_deg_last_period": _rms(edj[last]) if complete else math.nan,
            "rms_error_deg_after_transient": _rms(edj[after]),
            "max_error_deg_after_transient": _max_abs(edj[after]),
            "ise": float(np.sum(ej * ej) * dt),
            "iae": float(np.sum(np.abs(ej)) * dt),
            "itae": float(np.sum(t * np.abs(ej)) * dt),
            "rms_torque": _rms(tj),
            "max_torque": _max_abs(tj),
            "control_energy": float(np.sum(tj * tj) * dt),
            "torque_total_variation": float(np.sum(np.abs(dtau))),
            "torque_rate_rms": _rms(dtau / dt),
            "rms_torque_commanded": _rms(tau_cmd[:, j]),
            "max_torque_commanded": _max_abs(tau_cmd[:, j]),
            "recovery_time_s": recovery_times(t, edj, switches, t_stop),
            "mean_error_deg_last_period": float(np.mean(edj[last])) if complete and np.any(last) else math.nan,
            "rms_error_deg_transient": _rms(edj[~after]),
            "settling_time_s": settling_time(t, edj) if complete else None,
            "startup_settling_time_s": settling_within(t, edj, 0.0, first_switch) if complete else None,
            "switch_settling_time_max_s": worst_switch_settling(t, edj, switches, t_stop) if complete else None,
            "control_energy_transient": float(np.sum(tj[~after] * tj[~after]) * dt),
            "rms_error_deg_loaded": _rms(edj[loaded]) if loaded is not None and np.any(loaded) else math.nan,
            "rms_torque_after_transient": _rms(tj[after]),
            "max_torque_after_transient": _max_abs(tj[after]),
            "max_torque_startup": _max_abs(tj[startup]),
            "max_torque_after_startup": _max_abs(tj[~startup]),
        }
    sup = result.telemetry.get("supervisor")
    out["supervisor_duty"] = float(np.mean(sup > 0.5)) if sup is not None and sup.size else None
    return jsonable(out)


def run_metrics(result: SimResult, scenario: Scenario, controller: str) -> dict[str, Any]:
    """metrics.json of a run: the metrics, what ran, and (apart) its wall-clock timing."""
    metrics = compute_metrics(result, scenario)
    metrics["controller"] = controller
    metrics["scenario"] = scenario.name
    metrics["suite_version"] = scenario.suite_version
    # Wall-clock numbers vary between runs; they sit apart from the (bit-reproducible) metrics.
    metrics["timing"] = {"wall_time_s": result.wall_time, "controller_time_s": result.controller_time}
    return metrics
