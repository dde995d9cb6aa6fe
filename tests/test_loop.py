"""The simulation loop: zero-order hold, disturbance, payload timing, divergence, determinism."""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from tt3000.controllers.base import JointState, Reference
from tt3000.controllers.pd import PD
from tt3000.runner.config.scenario import load_scenario
from tt3000.runner.results.metrics import compute_metrics
from tt3000.runner.sim.loop import simulate
from tt3000.runner.sim.plant import Plant


class Recorder:
    """Records every call; torque is a deterministic function of the call index and state."""

    name = "recorder"

    def __init__(self):
        self.calls = []

    def configure(self, arm):
        self.arm = arm

    def reset(self, t, state):
        self.reset_state = state

    def update(self, t, dt, state, ref):
        self.calls.append((t, dt, state, ref))
        k = len(self.calls)
        return np.array([5.0 * math.sin(0.37 * k) - 40.0 * state.q[0] + 20.0, 3.0 * math.cos(0.11 * k) - 10.0 * state.qd[1]])

    def telemetry(self):
        return {"k": float(len(self.calls)), "vec": np.array([1.0, 2.0])}


def short(**over):
    base = {"duration": 0.5}
    base.update(over)
    return load_scenario("paper", base)


def test_controller_called_once_per_control_period_with_measured_state_only():
    sc = short(sim_dt=0.00025, control_dt=0.001)
    ctl = Recorder()
    res = simulate(sc, ctl)
    assert res.status == "ok"
    assert len(ctl.calls) == sc.n_control == res.n_rows == 500
    ts = np.array([c[0] for c in ctl.calls])
    np.testing.assert_allclose(ts, np.arange(500) * 0.001, atol=1e-12)
    assert all(c[1] == 0.001 for c in ctl.calls)
    for _t, _, state, ref in ctl.calls[:5]:
        assert isinstance(state, JointState) and isinstance(ref, Reference)
    # No accelerations, no simulator: the state has exactly q and qd, read-only.
    st = ctl.calls[3][2]
    assert {f.name for f in dataclasses.fields(st)} == {"q", "qd"} and not hasattr(st, "__dict__")
    assert {f.name for f in dataclasses.fields(ctl.calls[3][3])} == {"q_m", "qd_m", "qdd_m"}
    with pytest.raises(ValueError):
        st.q[0] = 1.0
    np.testing.assert_array_equal(np.array([c[2].q for c in ctl.calls]), res.q)
    assert res.telemetry["k"].shape == (500,) and res.telemetry["vec"].shape == (500, 2)


def test_zero_order_hold_matches_manual_stepping():
    """Independent computation: step MuJoCo by hand, setting ctrl once per control period."""
    sc = short(sim_dt=0.0005, control_dt=0.002, **{"disturbance.amplitude": [0.0, 0.0]})
    res = simulate(sc, Recorder())
    plant = Plant(sc)
    plant.reset()
    ctl = Recorder()
    ctl.configure(plant.arm_info())
    m, d = plant.model, plant.data
    from tt3000.runner.sim.reference import Trajectory

    ref = Trajectory(sc).at
    qs = []
    mujoco.set_mjcb_passive(plant.passive)
    try:
        for k in range(sc.n_control):
            t = k * sc.control_dt
            qs.append(d.qpos.copy())
            tau = ctl.update(t, sc.control_dt, JointState(d.qpos.copy(), d.qvel.copy()), Reference(*ref(t)))
            d.ctrl[:] = tau
            for _ in range(sc.steps_per_control):
                mujoco.mj_step(m, d)
    finally:
        mujoco.set_mjcb_passive(None)
    np.testing.assert_array_equal(np.array(qs), res.q)


def test_disturbance_is_a_plant_force_at_physics_rate():
    sc = short(**{"disturbance.amplitude": [100.0, -40.0], "disturbance.frequency_hz": 3.0})
    res = simulate(sc, Recorder())
    expected = np.outer(np.sin(2 * np.pi * 3.0 * res.t), [100.0, -40.0])
    np.testing.assert_allclose(res.tau_d, expected, atol=1e-9)
    # The commanded torque does not contain it: the controller never sees tau_d.
    # Physics check: a zero-torque arm at rest, disturbed on T2 only, accelerates as M^-1 tau_d.
    sc2 = load_scenario("paper", {"duration": 0.002, "sim_dt": 0.0001, "control_dt": 0.001, "integrator": "Euler",
                                  "disturbance.amplitude": [0.0, 300.0], "disturbance.phase_deg": 90.0,
                                  "plant.friction_scale": [0.0, 0.0], "reference.kind": "hold"})
    plant = Plant(sc2)

    class Zero(Recorder):
        def update(self, t, dt, state, ref):
            return np.zeros(2)

    res2 = simulate(sc2, Zero(), plant=plant)
    d = plant.data
    # the last physics step started at t_end - sim_dt; qfrc_applied holds tau_d of that time
    t_last = d.time - sc2.sim_dt
    np.testing.assert_allclose(d.qfrc_applied, [0.0, 300.0 * math.cos(2 * math.pi * t_last)], rtol=1e-12)
    # and it drives the arm: qacc = M^-1 (tau_d - bias) with no friction and no command
    M = plant.mass_matrix()
    np.testing.assert_allclose(d.qacc, np.linalg.solve(M, d.qfrc_applied - d.qfrc_bias), rtol=1e-9, atol=1e-9)
    assert np.abs(d.qacc).max() > 100.0
    assert res2.status == "ok"


def test_payload_switches_exactly_at_scheduled_times():
    sc = short(duration=1.0, **{"payload.schedule": [[0.0, 0.0], [0.25, 2.0], [0.6005, 0.5]]})
    res = simulate(sc, Recorder())
    t = res.t
    np.testing.assert_array_equal(res.payload_mass[t < 0.25 - 1e-12], 0.0)
    np.testing.assert_array_equal(res.payload_mass[(t >= 0.25 - 1e-12) & (t < 0.6005)], 2.0)
    np.testing.assert_array_equal(res.payload_mass[t >= 0.601 - 1e-12], 0.5)


def test_divergence_detected_within_one_control_period():
    class Kick(Recorder):
        def update(self, t, dt, state, ref):
            return np.array([1e5, 0.0]) if t >= 0.2 else np.zeros(2)

    sc = short(**{"disturbance.amplitude": [0.0, 0.0]}, max_velocity=20.0)
    res = simulate(sc, Kick())
    assert res.status == "diverged" and "max_velocity" in res.message
    assert 0.2 < res.t_end <= 0.2 + 2 * sc.control_dt
    assert res.n_rows == int(round(0.2 / sc.control_dt)) + 1  # data kept up to the divergence
    assert mujoco.get_mjcb_control() is None and mujoco.get_mjcb_passive() is None
    metrics = compute_metrics(res, sc)
    assert metrics["status"] == "diverged" and metrics["diverged_at"] == pytest.approx(res.t_end)


def test_mujoco_warning_is_divergence():
    class Huge(Recorder):
        def update(self, t, dt, state, ref):
            return np.array([1e30, 0.0]) if t >= 0.1 else np.zeros(2)

    res = simulate(short(max_velocity=1000.0), Huge())
    assert res.status == "diverged" and "MuJoCo warning" in res.message
    assert res.t_end <= 0.1 + 2 * 0.001


@pytest.mark.parametrize(
    "bad, fragment",
    [
        (lambda: np.array([np.nan, 0.0]), "non-finite"),
        (lambda: np.zeros(3), "shape (3,)"),
        (lambda: "torque", "expected an array"),
    ],
)
def test_bad_controller_output_fails_the_run(bad, fragment):
    class Bad(Recorder):
        def update(self, t, dt, state, ref):
            return bad() if t >= 0.1 else np.zeros(2)

    res = simulate(short(), Bad())
    assert res.status == "failed" and fragment in res.message and "Bad" in res.message
    assert mujoco.get_mjcb_control() is None


def test_controller_exception_fails_the_run_and_clears_callbacks():
    class Boom(Recorder):
        def update(self, t, dt, state, ref):
            if t >= 0.05:
                raise ZeroDivisionError("division in my controller")
            return np.zeros(2)

    res = simulate(short(), Boom())
    assert res.status == "failed" and "ZeroDivisionError" in res.message and "division in my controller" in res.message
    assert res.n_rows == 50
    assert mujoco.get_mjcb_control() is None and mujoco.get_mjcb_passive() is None


def test_ctrl_c_clears_callbacks_and_keeps_partial_data():
    import os
    import signal

    class CtrlC(Recorder):
        def update(self, t, dt, state, ref):
            if t >= 0.1:
                os.kill(os.getpid(), signal.SIGINT)  # a real Ctrl-C arrives during this update
            return np.zeros(2)

    # Python's own Ctrl-C handler, as in an interactive session (a CI job in the background may ignore SIGINT)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt) as info:
            simulate(short(), CtrlC())
        assert mujoco.get_mjcb_control() is None and mujoco.get_mjcb_passive() is None
        assert info.value.result.n_rows == 100
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, previous)


def test_a_keyboard_interrupt_the_controller_raises_itself_fails_its_run_only():
    class Raises(Recorder):
        def update(self, t, dt, state, ref):
            if t >= 0.1:
                raise KeyboardInterrupt("retry loop gave up")
            return np.zeros(2)

    res = simulate(short(), Raises())
    assert res.status == "failed" and res.n_rows == 100
    assert "raised KeyboardInterrupt (not a Ctrl-C" in res.message and "Raises" in res.message


def test_slow_controller_fails_the_run():
    """The limit counts the CPU time of one update (a loaded machine never trips it): a busy update over it fails."""
    import time

    class Slow(Recorder):
        def update(self, t, dt, state, ref):
            if t >= 0.01:
                c0 = time.thread_time()
                while time.thread_time() - c0 < 0.2:
                    pass
            return np.zeros(2)

    res = simulate(short(), Slow(), update_timeout=0.05)
    assert res.status == "failed" and res.ended_by == "limit" and res.n_rows == 10
    assert "used over 0.05 s of CPU time in one update at t = 0.0100 s" in res.message


def test_identical_runs_are_bit_identical():
    over = {"duration": 2.0, "noise.q_std": [1e-4, 1e-4], "noise.qd_std": [1e-3, 1e-3], "seed": 5}
    a = simulate(load_scenario("paper", over), PD())
    b = simulate(load_scenario("paper", over), PD())
    for name in ("q", "qd", "tau", "tau_applied", "payload_mass"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    c = simulate(load_scenario("paper", {**over, "seed": 6}), PD())
    assert not np.array_equal(a.tau, c.tau)  # the seed drives the noise


def test_sensor_noise_reaches_the_controller_only():
    over = {"duration": 0.2, "noise.q_std": [0.01, 0.0]}
    ctl = Recorder()
    res = simulate(load_scenario("paper", over), ctl)
    seen = np.array([c[2].q for c in ctl.calls])
    dev = seen - res.q
    assert 0.005 < dev[:, 0].std() < 0.015 and np.all(dev[:, 1] == 0.0)


def test_torque_limit_and_delay():
    ctl = Recorder()
    res = simulate(load_scenario("paper", {"duration": 0.2, "limits.torque": [10.0, 2.0], "limits.control_delay": 3}), ctl)
    assert np.all(np.abs(res.tau_applied) <= [10.0, 2.0])
    expected = np.clip(np.vstack([np.zeros((3, 2)), res.tau[:-3]]), [-10.0, -2.0], [10.0, 2.0])
    np.testing.assert_array_equal(res.tau_applied, expected)


@pytest.mark.parametrize("integrator", ["RK4", "implicitfast"])
def test_other_integrators_sample_once_per_period(integrator):
    ctl = Recorder()
    res = simulate(short(integrator=integrator), ctl)
    assert res.status == "ok" and len(ctl.calls) == 500


@pytest.mark.parametrize("spec", ["pd", "slotine_li", "iafc"])
def test_halving_sim_dt_changes_paper_metrics_by_less_than_one_percent(spec):
    from tt3000.runner.config.registry import instantiate

    keys = ("rms_error_deg", "max_error_deg", "rms_error_deg_last_period", "rms_error_deg_after_transient",
            "rms_torque", "max_torque")
    base = load_scenario("paper")
    out = []
    for dt in (base.sim_dt, base.sim_dt / 2):
        sc = load_scenario("paper", {"sim_dt": dt})
        out.append(compute_metrics(simulate(sc, instantiate(spec)[0]), sc))
    for j in ("t1", "t2"):
        for k in keys:
            assert out[0][j][k] == pytest.approx(out[1][j][k], rel=0.01), (j, k)


def test_update_that_never_returns_is_stopped():
    class Stuck(Recorder):
        def update(self, t, dt, state, ref):
            if t >= 0.01:
                while True:
                    pass
            return np.zeros(2)

    res = simulate(short(), Stuck(), update_timeout=0.2)
    assert res.status == "failed" and "(stopped;" in res.message and "t = 0.0100 s" in res.message
    assert res.ended_by == "limit"
    assert mujoco.get_mjcb_control() is None
    import signal

    assert signal.getitimer(signal.ITIMER_REAL)[0] == 0.0  # the watchdog's timer is off again


def test_configure_or_reset_that_raises_fails_the_run():
    class BadReset(Recorder):
        def reset(self, t, state):
            raise RuntimeError("no memory")

    res = simulate(short(), BadReset())
    assert res.status == "failed" and "RuntimeError in configure/reset: no memory" in res.message and res.n_rows == 0
