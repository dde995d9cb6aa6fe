"""Repetitive control (controllers/repetitive.py): the learning update by hand, the memory's length, the Q filter,
convergence on a periodic disturbance, where it stops helping, and the contract."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tt3000.controllers.base import ConfigError, JointState, Reference
from tt3000.controllers.repetitive import Repetitive, q_filter, samples
from tt3000.runner.testing import check_controller, nominal_arm_info


def configured(dt=0.001, torque_limit=math.inf, **params):
    c = Repetitive(**params)
    c.configure(nominal_arm_info(dt, torque_limit))
    return c


def test_q_filter_taps():
    np.testing.assert_allclose(q_filter(1, 1.0), [0.25, 0.5, 0.25], rtol=1e-15)
    np.testing.assert_array_equal(q_filter(0, 0.9), [0.9])
    for m, g in ((3, 1.0), (10, 0.95)):
        taps = q_filter(m, g)
        assert taps.shape == (2 * m + 1,)
        assert taps.sum() == pytest.approx(g, rel=1e-14)  # DC gain g
        np.testing.assert_array_equal(taps, taps[::-1])  # symmetric: zero phase
        assert np.all(taps > 0)
        w = np.linspace(0.0, math.pi, 200)
        resp = np.exp(-1j * np.outer(w, np.arange(-m, m + 1))) @ taps
        np.testing.assert_allclose(resp.imag, 0.0, atol=1e-14)  # real: no phase
        assert np.all(np.abs(resp) <= g + 1e-12)  # |Q| <= g < ... 1 at every frequency


def test_learning_update_by_hand_and_the_memory_is_n_samples():
    """u_rc[k] = sum_i q_i (u_rc[k-N+i] + k_rc tau_fb[k-N+d+i]) on random inputs, written with whole arrays here."""
    dt, period, lead, width = 0.001, 0.012, 0.003, 0.002
    N, d, m = 12, 3, 2
    kp, kd, krc = np.array([300.0, 200.0]), np.array([10.0, 4.0]), np.array([0.6, 0.3])
    c = configured(dt, kp=kp.tolist(), kd=kd.tolist(), k_rc=krc.tolist(), period=period, lead=lead, q_width=width,
                   q_gain=0.9, feedforward="none", learn_after=0.0035)
    assert (c.N, c.d, c.m) == (N, d, m)
    taps = q_filter(m, 0.9)
    rng = np.random.default_rng(1)
    K = 5 * N
    q, qd = rng.normal(0, 0.1, (K, 2)), rng.normal(0, 1, (K, 2))
    qm, qdm = rng.normal(0, 0.1, (K, 2)), rng.normal(0, 1, (K, 2))
    c.reset(0.0, JointState(q[0], qd[0]))
    fb = kp * (qm - q) + kd * (qdm - qd)
    learned = fb * (np.arange(K) >= 4)[:, None]  # learn_after = 3.5 ms: the memory records from k = 4 on
    u = np.zeros((K, 2))
    at = lambda a, j: a[j] if j >= 0 else np.zeros(2)  # noqa: E731 - zero before the first sample
    for k in range(K):
        u[k] = sum(taps[i + m] * (at(u, k - N + i) + krc * at(learned, k - N + d + i)) for i in range(-m, m + 1))
        tau = c.update(k * dt, dt, JointState(q[k], qd[k]), Reference(qm[k], qdm[k], np.zeros(2)))
        np.testing.assert_allclose(tau, fb[k] + u[k], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(c.telemetry()["u_rc"], u[k], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(c.memory(), u[K - N:], rtol=1e-12, atol=1e-12)
    assert np.all(u[: N - m - d + 4] == 0.0)  # nothing is learned before a period has passed
    assert np.any(u[N - m - d + 4] != 0.0)


def test_an_impulse_comes_back_exactly_one_period_later_minus_the_lead():
    """Q = 1, k_rc = 1: a feedback torque at one sample k0 only returns as u_rc at k0 + N - d, then every N."""
    dt, N, d = 0.001, 50, 4
    c = configured(dt, kp=100.0, kd=0.0, k_rc=1.0, period=N * dt, lead=d * dt, q_width=0.0, feedforward="none",
                   learn_after=0.0)
    c.reset(0.0, JointState([0.0, 0.0], [0.0, 0.0]))
    k0 = 7
    out = []
    for k in range(4 * N):
        e = 0.01 if k == k0 else 0.0
        tau = c.update(k * dt, dt, JointState([0.0, 0.0], [0.0, 0.0]), Reference([e, 0.0], [0.0, 0.0], [0.0, 0.0]))
        out.append(tau[0] - 100.0 * e)
    out = np.array(out)
    hits = np.flatnonzero(out)
    np.testing.assert_array_equal(hits, [k0 + N - d, k0 + 2 * N - d, k0 + 3 * N - d])
    np.testing.assert_allclose(out[hits], 1.0, rtol=1e-12)


J = np.array([1.0, 0.25])  # kg m^2, the test plant: two independent rotors


def _simulate(c, periods, N, dt, dist, amp=(0.5, 0.8)):
    """Two rotors J qdd = tau + dist (dist held over each period of the control, exactly N-periodic when dist is),
    tracking the study's cosine shape; RMS error (rad) of each period, (periods, 2)."""
    x, v = np.zeros(2), np.zeros(2)
    c.reset(0.0, JointState(x, v))
    amp, w = np.asarray(amp, dtype=float), 2.0 * math.pi / (N * dt)
    err = np.zeros((periods * N, 2))
    for k in range(periods * N):
        t = k * dt
        ref = Reference(amp * (1 - math.cos(w * t)), amp * w * math.sin(w * t), amp * w * w * math.cos(w * t))
        err[k] = ref.q_m - x
        tau = c.update(t, dt, JointState(x, v), ref)
        a = (tau + dist(t + 0.5 * dt)) / J
        x, v = x + dt * v + 0.5 * dt * dt * a, v + dt * a
    return np.sqrt((err.reshape(periods, N, 2) ** 2).mean(axis=1))


def _periodic(t):
    s = 2.0 * math.pi * t
    return np.array([30 * math.sin(s) + 10 * math.sin(3 * s + 1.0), 8 * math.sin(s + 0.3) + 4 * math.cos(2 * s)])


GAINS = {"kp": 400.0, "kd": 40.0, "k_rc": 0.5, "lead": 0.01, "feedforward": "none", "learn_after": 0.0}


def test_converges_period_over_period_on_a_periodic_disturbance():
    """Hara's result: with Q = 1 the error of a periodic task goes to zero; here it halves every period."""
    dt, N, periods = 0.001, 1000, 10
    rms = _simulate(configured(dt, q_width=0.0, q_gain=1.0, **GAINS), periods, N, dt, _periodic)
    assert np.all(rms[1:] < 0.75 * rms[:-1]), rms
    assert np.all(rms[-1] < 5e-3 * rms[0]), rms  # 0.5 % of the first period after nine
    # the PD alone (no learning) keeps its first-period error
    pd = _simulate(configured(dt, q_width=0.0, **{**GAINS, "k_rc": 0.0}), 3, N, dt, _periodic)
    np.testing.assert_allclose(pd[2], pd[1], rtol=1e-6)  # periodic steady state, not decaying
    np.testing.assert_allclose(pd[0], rms[0], rtol=1e-4)  # the same until learning starts, d samples before 1 s
    # Q < 1 (the default Hann filter and some forgetting) trades the exact zero for robustness: a small floor
    robust = _simulate(configured(dt, q_gain=0.98, **GAINS), periods, N, dt, _periodic)
    assert np.all(robust[-1] < 0.1 * robust[0]) and np.all(robust[-1] > rms[-1]), (robust, rms)


def test_it_stops_helping_when_the_disturbance_is_not_periodic_with_the_memory():
    """A disturbance at sqrt(2) times the memory's frequency, a constant reference: the repetitive part does
    not lower the error (it learns last period's disturbance, which is not this period's)."""
    dt, N, periods = 0.001, 1000, 6
    f = math.sqrt(2.0)

    def incommensurate(t):
        return np.array([30 * math.sin(2 * math.pi * f * t), 8 * math.sin(2 * math.pi * f * t)])

    rc = _simulate(configured(dt, **GAINS), periods, N, dt, incommensurate, amp=(0.0, 0.0))
    pd = _simulate(configured(dt, **{**GAINS, "k_rc": 0.0}), periods, N, dt, incommensurate, amp=(0.0, 0.0))
    rc_last, pd_last = np.sqrt((rc[2:] ** 2).mean(axis=0)), np.sqrt((pd[2:] ** 2).mean(axis=0))
    assert np.all(rc_last > 0.8 * pd_last), (rc_last, pd_last)


def test_feedforward_is_the_nominal_inverse_dynamics_and_the_limit_clips():
    arm = nominal_arm_info(0.001)
    c = configured(kp=10.0, kd=1.0)
    st, ref = JointState([0.2, 0.4], [0.3, -0.2]), Reference([0.25, 0.3], [-0.5, 0.6], [1.5, -2.0])
    c.reset(0.0, st)
    want = 10.0 * (ref.q_m - st.q) + 1.0 * (ref.qd_m - st.qd) + arm.nominal.inverse_dynamics(ref.q_m, ref.qd_m,
                                                                                              ref.qdd_m)
    np.testing.assert_allclose(c.update(0.0, 0.001, st, ref), want, rtol=1e-12)
    c = configured(torque_limit=3.0, kp=1000.0)
    c.reset(0.0, st)
    np.testing.assert_array_equal(c.update(0.0, 0.001, st, Reference([1.0, -1.0], [0.0, 0.0], [0.0, 0.0])),
                                  [3.0, -3.0])


def test_learn_after_keeps_the_start_up_transient_out_and_counts_from_the_reset():
    """From the reset's time t0: feedback before t0 + learn_after is never replayed."""
    dt, N = 0.001, 20
    c = configured(dt, kp=100.0, kd=0.0, k_rc=1.0, period=N * dt, lead=0.0, q_width=0.0, feedforward="none",
                   learn_after=0.005)
    t0 = 3.0
    c.reset(t0, JointState([0.0, 0.0], [0.0, 0.0]))
    e = 0.01
    out = []
    for k in range(2 * N):
        tau = c.update(t0 + k * dt, dt, JointState([0.0, 0.0], [0.0, 0.0]), Reference([e, 0.0], [0.0, 0.0], [0.0, 0.0]))
        out.append(tau[0] - 100.0 * e)
    out = np.array(out)
    np.testing.assert_array_equal(out[:N + 5], 0.0)  # the first 5 samples (t - t0 < 5 ms) are not recorded
    np.testing.assert_allclose(out[N + 5:], 1.0, rtol=1e-12)


def test_computed_torque_base_by_hand():
    """base = 'computed_torque': tau_fb = M0 (ct_kp e + ct_kv e_dot), feedforward M0 qdd_m + h(q, qd) + F(qd_m)."""
    arm = nominal_arm_info(0.001)
    nom = arm.nominal
    floor = 0.05
    for q2, ff in ((0.2, "nominal"), (1.1, "none")):  # 0.2 rad: eq. 4.2's M is indefinite, the floor acts
        c = configured(base="computed_torque", ct_kp=[400.0, 300.0], ct_kv=[30.0, 20.0], feedforward=ff,
                       inertia_floor=floor)
        st, ref = JointState([0.2, q2], [0.3, -0.2]), Reference([0.25, q2 + 0.1], [-0.5, 0.6], [1.5, -2.0])
        c.reset(0.0, st)
        w, V = np.linalg.eigh(nom.mass_matrix(st.q))
        assert (w[0] < floor) == (q2 == 0.2)
        M0 = (V * np.maximum(w, floor)) @ V.T
        fb = M0 @ (np.array([400.0, 300.0]) * (ref.q_m - st.q) + np.array([30.0, 20.0]) * (ref.qd_m - st.qd))
        want = fb + (M0 @ ref.qdd_m + nom.bias(st.q, st.qd) + nom.friction.torque(ref.qd_m) if ff == "nominal" else 0.0)
        np.testing.assert_allclose(c.update(0.0, 0.001, st, ref), want, rtol=1e-10)
        np.testing.assert_allclose(c.telemetry()["tau_fb"], fb, rtol=1e-10)


def test_reference_feedforward_is_eq42_at_every_state():
    arm = nominal_arm_info(0.001)
    c = configured(kp=0.0, kd=0.0, k_rc=0.0)
    rng = np.random.default_rng(9)
    for k in range(100):
        qm, qdm, qddm = rng.uniform(-3, 3, 2), rng.uniform(-6, 6, 2), rng.uniform(-50, 50, 2)
        if k % 4 == 0:
            qdm[k % 2] = 0.0  # at rest the law's friction is 0
        st = JointState(rng.uniform(-3, 3, 2), rng.uniform(-6, 6, 2))
        c.reset(0.0, st)
        want = arm.nominal.inverse_dynamics(qm, qdm, qddm)
        np.testing.assert_allclose(c.update(0.0, 0.001, st, Reference(qm, qdm, qddm)), want, rtol=1e-12, atol=1e-12)


def test_period_must_be_whole_control_periods_and_the_lead_in_the_past():
    assert samples(1.0, 0.004, "period") == 250 and samples(1.0, 0.0002, "period") == 5000
    with pytest.raises(ConfigError, match=r"parameter 'period'.*whole number of control periods"):
        configured(0.001, period=0.0125 + 0.0004)
    with pytest.raises(ConfigError, match=r"'lead', 'q_width'.*d \+ m <= N - 1"):
        configured(0.001, period=0.02, lead=0.015, q_width=0.005)
    configured(0.001, period=0.02, lead=0.014, q_width=0.005)  # d + m = 19 = N - 1: allowed
    with pytest.raises(ConfigError, match="'k_rc'"):
        Repetitive(k_rc=-0.1)
    with pytest.raises(ConfigError, match="'memory'"):
        Repetitive(memory=3)


@pytest.mark.parametrize("params", [{}, {"q_width": 0.0, "q_gain": 0.95, "lead": 0.0}, {"feedforward": "none"},
                                    {"base": "computed_torque"}])
def test_contract(params):
    check_controller(Repetitive, **params)
    check_controller("repetitive", **params)


def test_declared_tune_ranges_inside_the_allowed_ranges():
    for name, p in Repetitive.params.items():
        if p.tune is not None:
            lo, hi = p.tune
            assert (p.low is None or lo >= p.low) and (p.high is None or hi <= p.high), name


# -- closed loop on the simulated arm (docs/repetitive.md's claims) -------------------------------


def test_on_the_arm_it_learns_the_periodic_disturbance_and_not_the_incommensurate_one():
    from tt3000.runner.config.scenario import load_scenario
    from tt3000.runner.results.metrics import compute_metrics
    from tt3000.runner.sim.loop import simulate

    def last(name, **params):
        sc = load_scenario(name, {"duration": 7.0})
        res = simulate(sc, Repetitive(**params))
        assert res.status == "ok"
        m = compute_metrics(res, sc)
        return np.array([m["t1"]["rms_error_deg_last_period"], m["t2"]["rms_error_deg_last_period"]])

    learned, base = last("suite-disturbance-100pct"), last("suite-disturbance-100pct", k_rc=0.0)
    assert np.all(learned < 0.1) and np.all(base > 1.0), (learned, base)  # 100 N m at 1 Hz: learned away
    inc, inc_base = last("suite-disturbance-incommensurate"), last("suite-disturbance-incommensurate", k_rc=0.0)
    assert np.all(inc > 0.9 * inc_base), (inc, inc_base)  # at sqrt(2) Hz learning does not help
