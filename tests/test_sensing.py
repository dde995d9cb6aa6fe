"""The measurement chain: encoder quantisation to the count, the differenced velocity's filter, noise order."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tt3000.runner.config.scenario import ScenarioError, load_scenario
from tt3000.runner.sim.actuator import Sensor, encoder_quantum, quantise, velocity_filter_gain
from tt3000.runner.sim.loop import simulate


class Recorder:
    """Applies a fixed torque and records the measured state it is given."""

    name = "recorder"

    def __init__(self, tau):
        self.tau = np.asarray(tau, dtype=float)
        self.q, self.qd = [], []

    def configure(self, arm):
        pass

    def reset(self, t, state):
        pass

    def update(self, t, dt, state, ref):
        self.q.append(np.array(state.q))
        self.qd.append(np.array(state.qd))
        return self.tau.copy()

    def telemetry(self):
        return {}


def _hold(over: dict) -> dict:
    return {"duration": 0.5, "reference.kind": "hold", "disturbance.amplitude": [0.0, 0.0],
            "payload.schedule": [[0.0, 0.0]], **over}


def test_quantum_per_side():
    assert encoder_quantum(0, "link", 100.0) == 0.0
    assert encoder_quantum(16384, "link", 100.0) == 2 * math.pi / 16384
    assert encoder_quantum(10000, "motor", 80.0) == 2 * math.pi / 800000


def test_quantisation_is_exact_to_the_count():
    """Every reported angle is a whole count, the count is floor(angle / quantum) (the error lies in
    [0, quantum)), and angles half a count past a count k report k exactly, on both signs."""
    cpr = 16384
    quantum = 2 * math.pi / cpr
    k = np.arange(-cpr // 2, cpr // 2, 37)
    mid = (k + 0.5) * quantum
    np.testing.assert_array_equal(np.round(quantise(mid, quantum) / quantum), k)
    rng = np.random.default_rng(3)
    angle = rng.uniform(-2.6, 2.6, (50, 2))  # a (B, n) batch
    rep = quantise(angle, quantum)
    counts = rep / quantum
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)
    err = angle - rep
    assert np.all(err >= -1e-15) and np.all(err < quantum)
    assert quantise(angle, 0.0) is angle


@pytest.mark.parametrize("side, gear", [("link", 100.0), ("motor", 100.0), ("motor", 50.0)])
def test_the_controller_sees_the_encoders_counts(side, gear):
    """In a run, the measured q is the logged true q truncated to the side's count (motor: cpr x N per rev)."""
    cpr = 4096
    sc = load_scenario("paper", _hold({"sensing.encoder_cpr": cpr, "sensing.encoder_side": side,
                                       "drive.gear_ratio": gear}))
    ctl = Recorder([30.0, -15.0])
    res = simulate(sc, ctl)
    assert res.status == "ok", res.message
    quantum = 2 * math.pi / (cpr * (gear if side == "motor" else 1.0))
    measured = np.array(ctl.q)
    np.testing.assert_array_equal(measured, np.floor(res.q / quantum) * quantum)
    assert np.max(np.abs(measured - res.q)) > 0.3 * quantum  # the counts are visible
    np.testing.assert_array_equal(np.array(ctl.qd), res.qd)  # the velocity stays the true one


def test_filter_step_response_is_the_sampled_first_order_lag():
    """A ramp from sample 5 on (a velocity step of v): the estimate follows v (1 - exp(-2 pi f (k - 5) dt)),
    the continuous lag's step response at the samples (exact for a held input)."""
    dt, f, v = 0.001, 40.0, 0.7
    sc = load_scenario("paper", {"sensing.velocity": "difference", "sensing.velocity_filter_hz": f})
    s = Sensor(sc.noise, np.random.default_rng(0), sc.sensing, sc.drive, dt)
    est = []
    for k in range(60):
        q = np.array([0.2, -0.1]) + v * max(0, k - 5) * dt * np.array([1.0, -2.0])
        qd = np.full(2, 99.0)
        s.measure(q, qd)
        est.append(qd.copy())
    est = np.array(est)
    kk = np.arange(60)
    expected = v * np.where(kk > 5, -np.expm1(-2 * math.pi * f * (kk - 5) * dt), 0.0)
    np.testing.assert_allclose(est[:, 0], expected, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(est[:, 1], -2 * expected, rtol=1e-9, atol=1e-12)
    assert velocity_filter_gain(math.inf, dt) == 1.0


def test_unfiltered_difference_is_the_backward_difference():
    sc = load_scenario("paper", {"sensing.velocity": "difference"})
    s = Sensor(sc.noise, np.random.default_rng(0), sc.sensing, sc.drive, 0.002)
    qs = np.array([[0.0, 0.0], [0.01, -0.004], [0.025, -0.004], [0.02, 0.001]])
    out = []
    for q in qs:
        qd = np.zeros(2)
        s.measure(q.copy(), qd)
        out.append(qd)
    np.testing.assert_allclose(out, np.vstack([[0.0, 0.0], np.diff(qs, axis=0) / 0.002]), rtol=1e-12)


def test_differenced_velocity_of_the_counts_in_a_run():
    """In a run the estimate is built from the quantised angles (the chain's order), reset at t = 0."""
    cpr, f = 8192, 100.0
    sc = load_scenario("paper", _hold({"sensing.encoder_cpr": cpr, "sensing.velocity": "difference",
                                       "sensing.velocity_filter_hz": f}))
    ctl = Recorder([25.0, 12.0])
    res = simulate(sc, ctl)
    assert res.status == "ok"
    quantum, dt = 2 * math.pi / cpr, sc.control_dt
    qm = np.floor(res.q / quantum) * quantum
    alpha = 1 - math.exp(-2 * math.pi * f * dt)
    v = np.zeros(2)
    expected = [v.copy()]
    for k in range(1, len(qm)):
        v = v + alpha * ((qm[k] - qm[k - 1]) / dt - v)
        expected.append(v.copy())
    np.testing.assert_allclose(np.array(ctl.qd), np.array(expected), rtol=1e-9, atol=1e-9)
    # the estimate lags the true velocity and carries quantisation steps of quantum / dt before the filter
    assert np.max(np.abs(np.array(ctl.qd)[-100:] - res.qd[-100:])) > 0.0


def test_noise_draws_are_those_of_the_old_chain():
    """With the new keys off the draws and results are the old ones: q + N(0,1) q_std, then qd + N(0,1) qd_std."""
    sc = load_scenario("suite-noise-high")
    s = Sensor(sc.noise, np.random.default_rng(11), sc.sensing, sc.drive, sc.control_dt)
    ref = np.random.default_rng(11)
    for _ in range(5):
        q, qd = np.array([0.3, 0.4]), np.array([1.0, -2.0])
        eq = q + ref.normal(0.0, 1.0, 2) * np.array(sc.noise.q_std)
        eqd = qd + ref.normal(0.0, 1.0, 2) * np.array(sc.noise.qd_std)
        s.measure(q, qd)
        np.testing.assert_array_equal(q, eq)
        np.testing.assert_array_equal(qd, eqd)


def test_noise_sits_after_quantisation_and_before_the_difference():
    sc = load_scenario("paper", {"sensing.encoder_cpr": 1000, "sensing.velocity": "difference",
                                 "noise.q_std": 1e-3, "noise.qd_std": 0.0})
    s = Sensor(sc.noise, np.random.default_rng(5), sc.sensing, sc.drive, 0.001)
    ref = np.random.default_rng(5)
    quantum = 2 * math.pi / 1000
    prev = None
    for q0 in ([0.1, 0.2], [0.1005, 0.2003]):
        q, qd = np.array(q0), np.zeros(2)
        s.measure(q, qd)
        n_q = ref.normal(0.0, 1.0, 2) * 1e-3
        ref.normal(0.0, 1.0, 2)  # the qd draw (std 0)
        expect = np.floor(np.array(q0) / quantum) * quantum + n_q
        np.testing.assert_array_equal(q, expect)
        np.testing.assert_allclose(qd, 0.0 if prev is None else (expect - prev) / 0.001, rtol=1e-12)
        prev = expect


@pytest.mark.parametrize("key, value, match", [
    ("sensing.encoder_cpr", -1, "sensing.encoder_cpr"),
    ("sensing.encoder_cpr", 1.5, "expected an integer"),
    ("sensing.encoder_side", "rotor", "one of link, motor"),
    ("sensing.velocity", "estimated", "one of true, difference"),
    ("sensing.velocity_filter_hz", 0.0, "sensing.velocity_filter_hz"),
])
def test_bad_sensing_keys_name_the_key(key, value, match):
    with pytest.raises(ScenarioError, match=match):
        load_scenario("paper", {key: value})


def test_keys_at_their_default_stay_out_of_the_scenario_data():
    """A scenario that does not use the new keys keeps its data (config.json, identities, derived seeds)."""
    base = load_scenario("paper")
    assert "sensing" not in base.data and "drive" not in base.data
    same = load_scenario("paper", {"sensing.encoder_cpr": 0, "sensing.velocity": "true"})
    assert same.data == base.data
    on = load_scenario("paper", {"sensing.encoder_cpr": 1024})
    assert on.data["sensing"] == {"encoder_cpr": 1024}
    from tt3000.runner.config.scenario import from_dict

    assert from_dict(on.data).sensing == on.sensing
