"""Linear ADRC (controllers/ladrc.py): the law by hand, the observer's error poles, the contract, a closed loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tt3000.controllers.base import ConfigError, JointState, Reference
from tt3000.controllers.ladrc import LADRC
from tt3000.runner.testing import check_controller, nominal_arm_info

A1, A2, A3 = 0.653, 0.204, 0.335  # eq. 4.2 as printed (a4 = a2)


def configured(dt=0.001, torque_limit=math.inf, **params):
    """Gao's per-joint constant b0 unless b0 is given (the default is the decoupling 'matrix')."""
    params.setdefault("b0", "constant")
    c = LADRC(**params)
    c.configure(nominal_arm_info(dt, torque_limit))
    return c


def test_b0_constant_and_online_by_hand():
    c = configured(b0_q2=0.7)
    np.testing.assert_allclose(c.b0, [1.0 / (A1 + 2 * A3 * math.cos(0.7)), 1.0 / A2], rtol=1e-12)
    assert LADRC.params["b0_q2"].default == pytest.approx(math.pi / 4)
    c = configured(b0="online", b0_scale=2.0, inertia_floor=0.5)
    c.reset(0.0, JointState([0.1, 2.0], [0.0, 0.0]))
    m11 = A1 + 2 * A3 * math.cos(2.0)  # 0.374: times 2 is 0.75, above the floor; 2 a4 = 0.41 is below it
    np.testing.assert_allclose(c.b0, [1.0 / (2 * m11), 1.0 / 0.5], rtol=1e-12)
    c.update(0.001, 0.001, JointState([0.1, 0.3], [0.0, 0.0]), Reference([0.0, 0.0], [0.0, 0.0], [0.0, 0.0]))
    np.testing.assert_allclose(c.b0[0], 1.0 / (2 * (A1 + 2 * A3 * math.cos(0.3))), rtol=1e-12)


@pytest.mark.parametrize("disc", ["zoh", "euler"])
def test_law_by_hand_over_two_periods(disc):
    """tau = (w_c^2 (q_m - z1) + 2 w_c (qd_m - z2) + qdd_m - z3) / b0, the ESO written out with matrices here."""
    dt, wc, wo = 0.002, np.array([30.0, 20.0]), np.array([250.0, 150.0])
    c = configured(dt, wc=wc.tolist(), wo=wo.tolist(), discretisation=disc)
    b0 = c.b0
    q0, qd0 = np.array([0.2, -0.1]), np.array([0.5, 0.3])
    c.reset(0.0, JointState(q0, qd0))
    z = np.array([q0, qd0, np.zeros(2)])  # initial estimate: measured state, no disturbance
    Phi = np.array([[1.0, dt, dt * dt / 2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    Gam = np.array([dt * dt / 2, dt, 0.0])
    Ac = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    rng = np.random.default_rng(5)
    for k in range(2):
        q, qd = q0 + rng.normal(0, 0.01, 2), rng.normal(0, 1, 2)
        ref = Reference(rng.normal(0, 0.3, 2), rng.normal(0, 1, 2), rng.normal(0, 5, 2))
        tau = c.update((k + 1) * dt, dt, JointState(q, qd), ref)
        want = np.zeros(2)
        for i in range(2):
            zi = z[:, i].copy()
            L = c.L[:, i]
            if disc == "zoh":
                zi = zi + L * (q[i] - zi[0])  # current estimator: corrected by this measurement
            u = (wc[i] ** 2 * (ref.q_m[i] - zi[0]) + 2 * wc[i] * (ref.qd_m[i] - zi[1]) + ref.qdd_m[i] - zi[2]) / b0[i]
            want[i] = u
            if disc == "zoh":
                z[:, i] = Phi @ zi + Gam * b0[i] * u
            else:
                np.testing.assert_allclose(L, [3 * wo[i], 3 * wo[i] ** 2, wo[i] ** 3], rtol=1e-14)
                z[:, i] = zi + dt * (Ac @ zi + np.array([0.0, b0[i] * u, 0.0]) + L * (q[i] - zi[0]))
        np.testing.assert_allclose(tau, want, rtol=1e-11)
        np.testing.assert_allclose(c.z, z, rtol=1e-11, atol=1e-12)
        # velocities are never used by the observer (Gao's LADRC measures position only)
    tel = c.telemetry()
    assert set(tel) == {"z1", "z2", "z3", "f_torque", "b0"}


def _error_runs(c, joint, dt, steps):
    """The observer on the plant qdd = f + b0 tau (f constant, tau held over the period), started with a unit
    estimation error in q, qd or f of one joint: [(e0, the prediction errors after 1..steps periods)].

    The plant is sampled as the observer models it: exactly (ZOH) for 'zoh', by explicit Euler for 'euler' (on
    the exact plant Euler's truncation error adds a term driven by tau, so its error is not autonomous)."""
    euler = c.p["discretisation"] == "euler"
    reduced = c.p["eso"] == "reduced"  # then the state is (qd, f): the position is measured, not estimated
    runs = []
    for j in (1, 2) if reduced else range(3):
        e0 = np.eye(3)[j]
        x = np.zeros((3, 2))  # true (q, qd, f) of both joints
        x[2, joint] = e0[2]
        unit = np.eye(2)[joint]
        c.reset(0.0, JointState(x[0] - e0[0] * unit, x[1] - e0[1] * unit))  # z = (measured q, qd, 0): error e0
        errs = []
        for k in range(steps):
            tau = c.update(k * dt, dt, JointState(x[0], x[1]), Reference(np.zeros(2), np.zeros(2), np.zeros(2)))
            acc = x[2] + c.b0 * tau
            x = np.array([x[0] + dt * x[1] + (0.0 if euler else 0.5 * dt * dt * acc), x[1] + dt * acc, x[2]])
            errs.append((x - c.z)[1:, joint] if reduced else (x - c.z)[:, joint])  # c.z: the next prediction
        runs.append((e0[1:] if reduced else e0, errs))
    return runs


@pytest.mark.parametrize("eso", ["full", "reduced"])
@pytest.mark.parametrize("disc, wo, dt", [("zoh", 300.0, 0.001), ("zoh", 900.0, 0.004), ("euler", 300.0, 0.001),
                                          ("euler", 1500.0, 0.001)])
def test_observer_error_has_the_poles_its_bandwidth_places(disc, wo, dt, eso):
    """On the sampled plant the prediction error obeys e[k+1] = A e[k]; A's characteristic polynomial is
    (z - exp(-w_o dt))^3 for 'zoh', (z - (1 - w_o dt))^3 for 'euler' (the image of Gao's (s + w_o)^3); the
    reduced-order ESO on (qd, f) has the same pole, double."""
    c = configured(dt, wo=wo, wc=10.0, discretisation=disc, eso=eso)
    steps = 12
    runs = _error_runs(c, 1, dt, steps)
    # e[1] = A e[0] for the three unit errors gives A column by column; the later errors must be its powers
    A = np.column_stack([errs[0] for _, errs in runs])
    for e0, errs in runs:
        want = np.array([np.linalg.matrix_power(A, k + 1) @ e0 for k in range(steps)])
        scale = np.abs(want).max(axis=0)  # round-off is relative to each component's largest value
        assert np.all(np.abs(np.array(errs) - want) <= 1e-8 * scale), (disc, e0)
    pole = math.exp(-wo * dt) if disc == "zoh" else 1.0 - wo * dt
    order = 2 if eso == "reduced" else 3
    assert A.shape == (order, order)
    np.testing.assert_allclose(np.poly(A), np.poly([pole] * order), atol=1e-9)
    # and the continuous error matrix of Gao's gains has the triple pole -w_o
    b1, b2, b3 = 3 * wo, 3 * wo**2, wo**3
    Ae = np.array([[-b1, 1.0, 0.0], [-b2, 0.0, 1.0], [-b3, 0.0, 0.0]])
    np.testing.assert_allclose(np.poly(Ae) / np.poly([-wo] * 3), 1.0, rtol=1e-9)


@pytest.mark.parametrize("eso", ["full", "reduced"])
def test_observer_tracks_a_constant_disturbance_and_the_loop_settles(eso):
    """Exact decoupled plant with a constant unknown f: z3 -> f, and q -> q_m (the ESO cancels f)."""
    dt = 0.001
    c = configured(dt, wc=20.0, wo=200.0, eso=eso)
    f = np.array([-40.0, 25.0])  # rad/s^2
    x = np.zeros((3, 2))
    x[2] = f
    c.reset(0.0, JointState(x[0], x[1]))
    ref = Reference([0.3, -0.2], [0.0, 0.0], [0.0, 0.0])
    for k in range(2000):
        tau = c.update(k * dt, dt, JointState(x[0], x[1]), ref)
        acc = x[2] + c.b0 * tau
        x = np.array([x[0] + dt * x[1] + 0.5 * dt * dt * acc, x[1] + dt * acc, x[2]])
    np.testing.assert_allclose(c.telemetry()["z3"], f, rtol=1e-6)
    np.testing.assert_allclose(x[0], ref.q_m, atol=1e-6)
    np.testing.assert_allclose(c.telemetry()["f_torque"], f / c.b0, rtol=1e-6)


def test_the_observer_sees_the_clipped_torque():
    c = configured(0.001, torque_limit=5.0, wc=50.0)
    c.reset(0.0, JointState([0.0, 0.0], [0.0, 0.0]))
    tau = c.update(0.001, 0.001, JointState([0.0, 0.0], [0.0, 0.0]), Reference([1.0, -1.0], [0.0, 0.0], [0.0, 0.0]))
    np.testing.assert_array_equal(tau, [5.0, -5.0])
    dt = 0.001
    np.testing.assert_allclose(c.z[1], dt * c.b0 * tau, rtol=1e-12)  # z2 = dt b0 tau_applied, not the unclipped


def test_matrix_b0_decouples_with_the_floored_nominal_inertia():
    """b0 = 'matrix': tau = M0(q) (u0 - z3), M0 = eq. 4.2's M(q) with eigenvalues floored; the ESO sees M0^-1 tau."""
    dt, floor = 0.001, 0.05
    for q2 in (0.2, 1.2):  # indefinite (erratum) and positive definite
        c = configured(dt, b0="matrix", wc=30.0, wo=300.0, inertia_floor=floor, b0_scale=1.3)
        st = JointState([0.1, q2], [0.2, -0.1])
        c.reset(0.0, st)
        ref = Reference([0.3, q2 - 0.1], [1.0, 0.5], [4.0, -3.0])
        tau = c.update(dt, dt, st, ref)
        c2 = math.cos(q2)
        M = 1.3 * np.array([[A1 + 2 * A3 * c2, A2 + A3 * c2], [A2 + A3 * c2, A2]])
        w, V = np.linalg.eigh(M)
        assert (w[0] < floor) == (q2 == 0.2)
        M0 = (V * np.maximum(w, floor)) @ V.T
        z = np.array([st.q, st.qd, np.zeros(2)])  # innovation 0: the corrected estimate is the reset one
        u0 = 900.0 * (ref.q_m - z[0]) + 60.0 * (ref.qd_m - z[1]) + ref.qdd_m
        np.testing.assert_allclose(tau, M0 @ u0, rtol=1e-10)
        np.testing.assert_allclose(c.z[1], st.qd + dt * np.linalg.solve(M0, tau), rtol=1e-10)
        np.testing.assert_allclose(c.telemetry()["b0"], 1.0 / np.diag(M0), rtol=1e-12)
    # clipped: the ESO sees M0^-1 of the applied torque
    c = configured(dt, torque_limit=2.0, b0="matrix", wc=50.0)
    st = JointState([0.0, 1.0], [0.0, 0.0])
    c.reset(0.0, st)
    tau = c.update(dt, dt, st, Reference([1.0, 0.0], [0.0, 0.0], [0.0, 0.0]))
    np.testing.assert_array_equal(np.abs(tau), [2.0, 2.0])
    np.testing.assert_allclose(c.z[1], dt * np.linalg.solve(c.M0, tau), rtol=1e-10)


def test_defaults():
    c = LADRC()
    assert (c.p["b0"], c.p["wc"], c.p["wo"], c.p["discretisation"]) == ("matrix", 60.0, 800.0, "zoh")


def test_euler_stability_limit_is_a_config_error_naming_wo():
    with pytest.raises(ConfigError, match=r"parameter 'wo'.*w_o dt >= 2"):
        configured(0.004, wo=500.0, discretisation="euler")
    configured(0.004, wo=499.0, discretisation="euler")
    configured(0.004, wo=5000.0)  # the ZOH current estimator has no such limit


def test_bad_parameters_name_the_key():
    with pytest.raises(ConfigError, match="'discretisation'"):
        LADRC(discretisation="rk4")
    with pytest.raises(ConfigError, match="'wo'"):
        LADRC(wo=0.0)
    with pytest.raises(ConfigError, match="'omega'"):
        LADRC(omega=1.0)


@pytest.mark.parametrize("params", [{}, {"discretisation": "euler", "wo": 300.0}, {"b0": "online"}, {"b0": "constant"},
                                    {"eso": "reduced"}])
def test_contract(params):
    check_controller(LADRC, **params)
    check_controller("ladrc", **params)


def test_declared_tune_ranges_inside_the_allowed_ranges():
    for name, p in LADRC.params.items():
        if p.tune is not None:
            lo, hi = p.tune
            assert (p.low is None or lo >= p.low) and (p.high is None or hi <= p.high), name


# -- closed loop on the simulated arm (docs/ladrc.md's claims) ------------------------------------


def test_on_paper_it_rejects_the_disturbance_and_gaos_form_loses_its_margin_first():
    from tt3000.runner.config.scenario import load_scenario
    from tt3000.runner.results.metrics import compute_metrics
    from tt3000.runner.sim.loop import simulate

    sc = load_scenario("paper", {"duration": 3.0})
    res = simulate(sc, LADRC())
    m = compute_metrics(res, sc)
    assert res.status == "ok"
    # 100 N m at 1 Hz: about 3 f' / (w_o w_c^2) = 0.18 deg on T2 (docs/ladrc.md); a PD leaves degrees
    assert m["t1"]["rms_error_deg_last_period"] < 0.15 and m["t2"]["rms_error_deg_last_period"] < 0.4
    assert simulate(sc, LADRC(b0="constant", wc=40.0, wo=400.0)).status == "ok"
    assert simulate(sc, LADRC(b0="constant", wc=40.0, wo=600.0)).status == "diverged"  # the coupling's price


def test_reduced_order_law_by_hand():
    """eso = 'reduced': the measured q in the P term, the ESO corrects (qd, f) with the measured velocity."""
    dt, wc, wo = 0.001, 25.0, 200.0
    c = configured(dt, wc=wc, wo=wo, eso="reduced")
    q0, qd0 = np.array([0.2, -0.1]), np.array([0.5, 0.3])
    c.reset(0.0, JointState(q0, qd0))
    q, qd = np.array([0.21, -0.09]), np.array([0.7, 0.1])
    ref = Reference([0.3, 0.0], [1.0, -1.0], [2.0, 3.0])
    tau = c.update(dt, dt, JointState(q, qd), ref)
    beta = math.exp(-wo * dt)
    v_hat = qd0 + (1 - beta**2) * (qd - qd0)
    f_hat = (1 - beta) ** 2 / dt * (qd - qd0)
    u = wc**2 * (ref.q_m - q) + 2 * wc * (ref.qd_m - v_hat) + ref.qdd_m - f_hat
    np.testing.assert_allclose(tau, u / c.b0, rtol=1e-12)
    np.testing.assert_allclose(c.telemetry()["z1"], q, rtol=0)  # the position is the measurement
    np.testing.assert_allclose(c.z[1:], [v_hat + dt * (f_hat + u), f_hat], rtol=1e-12)
