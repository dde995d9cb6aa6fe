"""The drive's current loop (a first-order lag) and torque ripple, against closed forms and scipy's lsim."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from scipy import signal

from tt3000.runner.config.scenario import ScenarioError, load_scenario
from tt3000.runner.sim.actuator import lag_torque, ripple_torque
from tt3000.runner.sim.loop import Callbacks, Session, simulate
from tt3000.runner.sim.plant import Plant


def _hold(over: dict) -> dict:
    return {"duration": 0.2, "reference.kind": "hold", "disturbance.amplitude": [0.0, 0.0],
            "payload.schedule": [[0.0, 0.0]], "integrator": "Euler", **over}


class Steps:
    """A controller whose command changes every period (a known, rich input)."""

    name = "steps"

    def __init__(self):
        self.k = 0

    def configure(self, arm):
        pass

    def reset(self, t, state):
        self.k = 0

    def update(self, t, dt, state, ref):
        self.k += 1
        return np.array([20.0 + 15.0 * math.sin(0.9 * self.k), -10.0 * (1 + (self.k // 7) % 3)])

    def telemetry(self):
        return {}


def _torque_at_every_step(sc, controller):
    """(time, actuator force) at every physics step of a run (Euler: the force the step integrates)."""
    s = Session(sc, label="test")
    s.reset()
    controller.reset(0.0, s.state())
    m, d = s.plant.model, s.plant.data
    times, forces, commands = [], [], []
    with Callbacks(s):
        while not s.done:
            t, meas, ref = s.observe()
            tau = controller.update(t, sc.control_dt, meas, ref)
            s.act(tau)
            commands.append(s.tau_app_log[s.row - 1].copy())
            for _ in range(s.spc):
                mujoco.mj_step(m, d)
                times.append(d.time - sc.sim_dt)
                forces.append(d.actuator_force.copy())
            s.step += s.spc
    return np.array(times), np.array(forces), np.array(commands)


def test_lag_step_response_is_exp():
    tau = lag_torque(np.zeros(2), np.array([10.0, -4.0]), 2 * math.pi * 50.0, np.array([[0.0], [0.001], [0.01]]))
    np.testing.assert_allclose(tau, np.array([[0.0, 0.0], [1.0, 1.0], [1.0, 1.0]])
                               * (1 - np.exp(-2 * math.pi * 50.0 * np.array([[0.0], [0.001], [0.01]])))
                               * np.array([10.0, -4.0]), rtol=1e-12)
    u = np.array([3.0, 4.0])
    assert lag_torque(np.zeros(2), u, math.inf, 0.0) is u


def test_lag_in_a_run_is_the_continuous_first_order_system():
    """The torque at every physics step (four per control period) equals scipy's lsim of
    1 / (s / omega + 1) driven by the held commands: exact within and across periods."""
    f = 60.0
    sc = load_scenario("paper", _hold({"drive.current_bandwidth_hz": f, "sim_dt": 0.00025}))
    times, forces, commands = _torque_at_every_step(sc, Steps())
    w = 2 * math.pi * f
    sys = signal.lti([w], [1.0, w])
    u = np.repeat(commands, sc.steps_per_control, axis=0)
    for j in range(2):
        _, y, _ = signal.lsim(sys, u[:, j], times, interp=False)
        np.testing.assert_allclose(forces[:, j], y, atol=1e-9 * np.abs(u).max())
    assert np.max(np.abs(forces - u)) > 1.0  # the lag is visible


def test_without_the_lag_the_torque_is_the_held_command():
    sc = load_scenario("paper", _hold({"sim_dt": 0.00025}))
    _, forces, commands = _torque_at_every_step(sc, Steps())
    np.testing.assert_array_equal(forces, np.repeat(commands, sc.steps_per_control, axis=0))


def test_the_lag_changes_the_motion_not_the_logged_command():
    """A 30 Hz current loop moves the joint differently; tau_applied stays the drive's input (the command)."""
    f = 30.0
    sc_lag = load_scenario("paper", _hold({"drive.current_bandwidth_hz": f, "integrator": "RK4",
                                           "sim_dt": 0.0001, "duration": 0.3}))
    res = simulate(sc_lag, Steps())
    assert res.status == "ok"
    res0 = simulate(load_scenario("paper", _hold({"integrator": "RK4", "sim_dt": 0.0001, "duration": 0.3})), Steps())
    assert np.max(np.abs(res.q - res0.q)) > 1e-4
    np.testing.assert_array_equal(res.tau_applied, res0.tau_applied)  # the logged command is the drive's input


@pytest.mark.parametrize("fraction, amp", [(0.05, [0.0, 0.0]), (0.0, [0.5, 0.2]), (0.03, [0.4, 0.0])])
def test_ripple_is_periodic_in_the_motor_angle(fraction, amp):
    """ctrl = tau (1 + r sin(p N theta)) + A sin(p N theta) at any angle; one ripple period is 2 pi / (p N)."""
    sc = load_scenario("paper", _hold({"drive.ripple_fraction": fraction, "drive.ripple_nm": amp,
                                       "drive.ripple_per_rev": 6, "drive.gear_ratio": 80.0}))
    plant = Plant(sc)
    plant.reset()
    d = plant.data
    plant.command(12.0, -7.0)
    period = 2 * math.pi / (6 * 80.0)
    for theta in ([0.3, -1.1], [0.3 + period / 4, -1.1 + period / 3], [0.3 + 17 * period, -1.1 - 5 * period]):
        d.qpos[:2] = theta
        got = plant.drive_torque(d)
        s = np.sin(6 * 80.0 * np.array(theta))
        np.testing.assert_allclose(got, np.array([12.0, -7.0]) * (1 + fraction * s) + np.array(amp) * s, atol=1e-9)
    d.qpos[:2] = [0.3, -1.1]
    a = plant.drive_torque(d)
    d.qpos[:2] = [0.3 + 3 * period, -1.1 - 2 * period]
    np.testing.assert_allclose(plant.drive_torque(d), a, atol=1e-9)


def test_ripple_in_a_run_follows_the_motor_angle():
    """At every physics step of a run the applied torque is the ripple formula at the state the step starts from."""
    sc = load_scenario("paper", _hold({"drive.ripple_fraction": 0.1, "drive.ripple_nm": [0.3, 0.3],
                                       "drive.ripple_per_rev": 2, "sim_dt": 0.0005}))
    s = Session(sc, label="test")
    s.reset()
    m, d = s.plant.model, s.plant.data
    rows = []
    with Callbacks(s):
        for _ in range(100):
            s.observe()
            s.act(np.array([30.0, 15.0]))
            for _ in range(s.spc):
                q = d.qpos[:2].copy()
                mujoco.mj_step(m, d)
                rows.append((q, d.actuator_force.copy()))
            s.step += s.spc
    q = np.array([r[0] for r in rows])
    f = np.array([r[1] for r in rows])
    sn = np.sin(2 * 100.0 * q)
    np.testing.assert_allclose(f, np.array([30.0, 15.0]) * (1 + 0.1 * sn) + 0.3 * sn, atol=1e-9)
    assert np.ptp(f[:, 0]) > 3.0


def test_ripple_function_batches():
    tau = np.ones((4, 2))
    theta = np.linspace(0, 1, 8).reshape(4, 2)
    out = ripple_torque(tau, theta, 0.1, np.array([0.2, 0.0]), 200.0)
    assert out.shape == (4, 2)
    np.testing.assert_allclose(out, 1 + 0.1 * np.sin(200 * theta) + np.array([0.2, 0.0]) * np.sin(200 * theta))


@pytest.mark.parametrize("key, value", [("drive.current_bandwidth_hz", 0.0), ("drive.ripple_fraction", 0.9),
                                        ("drive.ripple_nm", -1.0), ("drive.ripple_per_rev", 0),
                                        ("drive.gear_ratio", 0.5)])
def test_bad_drive_keys_name_the_key(key, value):
    with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
        load_scenario("paper", {key: value})
