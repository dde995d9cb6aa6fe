"""The baselines (PD, computed torque) against formulas written out here, and in closed loop."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from tt3000.controllers.base import ConfigError, JointState, Reference
from tt3000.controllers.computed_torque import ComputedTorque, _eigen_floor
from tt3000.controllers.pd import PD
from tt3000.models import fit_inertia
from tt3000.runner.config.scenario import load_scenario
from tt3000.runner.results.metrics import compute_metrics
from tt3000.runner.sim.loop import simulate
from tt3000.runner.sim.plant import Plant

FRICTION = {"fvm": np.array([11.49036, 7.9495]), "fvp": np.array([10.9504, 8.5941]),
            "fcm": np.array([-7.2718, -4.2873]), "fcp": np.array([8.1348, 4.2454])}


def eq42_tau(q, qd, qdd, a=(0.653, 0.204, 0.335)):
    a1, a2, a3 = a
    c, s = math.cos(q[1]), math.sin(q[1])
    M = np.array([[a1 + 2 * a3 * c, a2 + a3 * c], [a2 + a3 * c, a2]])
    h = np.array([-a3 * (2 * qd[0] * qd[1] + qd[1] ** 2) * s, a3 * qd[0] ** 2 * s])
    f = np.where(qd > 0, FRICTION["fvp"] * qd + FRICTION["fcp"], 0.0) + np.where(qd < 0, FRICTION["fvm"] * qd + FRICTION["fcm"], 0.0)
    return M @ qdd + h + f


@pytest.fixture(scope="module")
def arm():
    return Plant(load_scenario("paper")).arm_info()


def test_pd_is_the_pd_law(arm):
    c = PD(kp=[100.0, 50.0], kd=[3.0, 2.0])
    c.configure(arm)
    st, ref = JointState([0.1, -0.2], [0.5, 1.0]), Reference([0.3, 0.1], [0.0, -1.0], [2.0, 3.0])
    np.testing.assert_allclose(c.update(0.0, 0.001, st, ref), [100 * 0.2 + 3 * -0.5, 50 * 0.3 + 2 * -2.0])


def test_computed_torque_is_eq42_inverse_dynamics(arm):
    c = ComputedTorque(kp=400.0, kv=30.0, friction="measured")
    c.configure(arm)
    rng = np.random.default_rng(3)
    for _ in range(50):
        q, qd, qm, qdm, qddm = (rng.uniform(-2, 2, 2) for _ in range(5))
        v = qddm + 30.0 * (qdm - qd) + 400.0 * (qm - q)
        got = c.update(0.0, 0.001, JointState(q, qd), Reference(qm, qdm, qddm))
        np.testing.assert_allclose(got, eq42_tau(q, qd, v), rtol=1e-12, atol=1e-9)


def test_eigen_floor_against_numpy():
    rng = np.random.default_rng(0)
    for _ in range(200):
        A = rng.normal(size=(2, 2))
        M = A + A.T
        w, V = np.linalg.eigh(M)
        np.testing.assert_allclose(_eigen_floor(M, 0.3), (V * np.maximum(w, 0.3)) @ V.T, atol=1e-12)


def test_computed_torque_with_exact_knowledge_tracks(arm):
    """Given the plant's fitted inertia (not eq. 4.2), computed torque makes e'' + Kv e' + Kp e ~ 0."""
    fit = fit_inertia.fit()
    truth = dataclasses.replace(arm.nominal, a1=fit.b1, a2=fit.b2, a3=fit.b3, a4=fit.b2 + fit.j2)
    sc = load_scenario("paper", {"disturbance.amplitude": [0.0, 0.0], "payload.schedule": [[0.0, 0.0]], "duration": 3.0})

    class Informed(ComputedTorque):
        def configure(self, a):
            super().configure(dataclasses.replace(a, nominal=truth))

    res = simulate(sc, Informed())
    m = compute_metrics(res, sc)
    assert res.status == "ok"
    assert m["t1"]["rms_error_deg_last_period"] < 0.2 and m["t2"]["rms_error_deg_last_period"] < 0.2


def test_computed_torque_feedforward_friction(arm):
    """Default: friction at the desired velocity (feedforward), not the measured one."""
    c = ComputedTorque()
    c.configure(arm)
    q, qd, qm, qdm, qddm = np.array([0.2, 0.4]), np.array([0.3, -0.2]), np.array([0.25, 0.3]), np.array([-0.5, 0.6]), np.zeros(2)
    v = 45.0 * (qdm - qd) + 500.0 * (qm - q)
    f_des = np.where(qdm > 0, FRICTION["fvp"] * qdm + FRICTION["fcp"], FRICTION["fvm"] * qdm + FRICTION["fcm"])
    f_meas = np.where(qd > 0, FRICTION["fvp"] * qd + FRICTION["fcp"], FRICTION["fvm"] * qd + FRICTION["fcm"])
    np.testing.assert_allclose(c.update(0.0, 0.001, JointState(q, qd), Reference(qm, qdm, qddm)),
                               eq42_tau(q, qd, v) - f_meas + f_des, rtol=1e-12)


def test_computed_torque_on_eq42_with_measured_friction_diverges():
    """Erratum 1 made visible: with eq. 4.2's indefinite M_hat and friction compensated at the measured
    velocity, computed torque diverges on paper; flooring M_hat's eigenvalues removes it."""
    sc = load_scenario("paper", {"duration": 3.0})
    assert simulate(sc, ComputedTorque(friction="measured")).status == "diverged"
    assert simulate(sc, ComputedTorque(friction="measured", min_eig=0.03)).status == "ok"


def test_unknown_and_bad_parameters_name_the_key():
    with pytest.raises(ConfigError, match="'kq'"):
        PD(kq=1.0)
    with pytest.raises(ConfigError, match="parameter 'friction'"):
        ComputedTorque(friction="sometimes")
    with pytest.raises(ConfigError, match="parameter 'kp'"):
        PD(kp=-1.0)


# -- pinned for the mutation score (docs/mutation.md) ----------------------------------------

FVM, FVP = np.array([11.49036, 7.9495]), np.array([10.9504, 8.5941])
FCM, FCP = np.array([-7.2718, -4.2873]), np.array([8.1348, 4.2454])


def friction(qd):
    return np.where(qd > 0, FVP * qd + FCP, 0.0) + np.where(qd < 0, FVM * qd + FCM, 0.0)


def eq42(q, qd, a=(0.653, 0.204, 0.335), a4=0.204):
    a1, a2, a3 = a
    c, s = math.cos(q[1]), math.sin(q[1])
    M = np.array([[a1 + 2 * a3 * c, a2 + a3 * c], [a2 + a3 * c, a4]])
    h = np.array([-a3 * (2 * qd[0] * qd[1] + qd[1] ** 2) * s, a3 * qd[0] ** 2 * s])
    return M, h


ST = JointState([0.2, 0.4], [0.3, -0.2])
REF = Reference([0.25, 0.3], [-0.5, 0.6], [1.5, -2.0])


def test_pd_default_gains_and_friction_feedforward(arm):
    e, ed = REF.q_m - ST.q, REF.qd_m - ST.qd
    c = PD()
    c.configure(arm)
    assert c.arm is arm
    np.testing.assert_allclose(c.update(0.0, 0.001, ST, REF), 1500.0 * e + 20.0 * ed, rtol=1e-14)
    c = PD(kp=200.0, kd=[4.0, 6.0], friction_ff=True)
    c.configure(arm)
    want = 200.0 * e + np.array([4.0, 6.0]) * ed + friction(REF.qd_m)
    np.testing.assert_allclose(c.update(0.0, 0.001, ST, REF), want, rtol=1e-12)
    assert c.telemetry() == {}


@pytest.mark.parametrize("mode", ["measured", "desired", "none"])
def test_computed_torque_friction_modes(arm, mode):
    c = ComputedTorque(kp=[400.0, 300.0], kv=[30.0, 20.0], friction=mode)
    c.configure(arm)
    assert c.arm is arm
    e, ed = REF.q_m - ST.q, REF.qd_m - ST.qd
    v = REF.qdd_m + np.array([30.0, 20.0]) * ed + np.array([400.0, 300.0]) * e
    M, h = eq42(ST.q, ST.qd)
    want = M @ v + h + {"measured": friction(ST.qd), "desired": friction(REF.qd_m), "none": 0.0}[mode]
    np.testing.assert_allclose(c.update(0.0, 0.001, ST, REF), want, rtol=1e-12)
    assert c.telemetry() == {}


def test_computed_torque_payload_is_a_point_mass_at_the_flange(arm):
    m = 1.5
    l1, l2 = arm.nominal.link_lengths
    c = ComputedTorque(payload=m, friction="none")
    c.configure(arm)
    assert c.model.a1 == pytest.approx(arm.nominal.a1 + m * (l1 * l1 + l2 * l2))
    e, ed = REF.q_m - ST.q, REF.qd_m - ST.qd
    v = REF.qdd_m + 45.0 * ed + 500.0 * e
    M, h = eq42(ST.q, ST.qd, (0.653 + m * (l1**2 + l2**2), 0.204 + m * l2**2, 0.335 + m * l1 * l2), 0.204 + m * l2**2)
    np.testing.assert_allclose(c.update(0.0, 0.001, ST, REF), M @ v + h, rtol=1e-12)
    c0 = ComputedTorque()
    c0.configure(arm)
    assert c0.model is arm.nominal  # payload 0: the nominal model itself


def test_computed_torque_min_eig_floors_the_mass_matrix(arm):
    """At q2 = 0.2 rad eq. 4.2's M is indefinite (erratum 1): the floor replaces its eigenvalues below it."""
    floor = 0.05
    c = ComputedTorque(min_eig=floor, friction="none")
    c.configure(arm)
    st = JointState([0.1, 0.2], [0.0, 0.0])
    ref = Reference([0.1, 0.2], [0.0, 0.0], [3.0, -1.0])  # e = 0: v = qdd_m
    M, h = eq42(st.q, st.qd)
    w, V = np.linalg.eigh(M)
    assert w[0] < 0.0
    want = (V * np.maximum(w, floor)) @ V.T @ ref.qdd_m
    np.testing.assert_allclose(c.update(0.0, 0.001, st, ref), want, rtol=1e-10)
    raw = ComputedTorque(friction="none")
    raw.configure(arm)
    np.testing.assert_allclose(raw.update(0.0, 0.001, st, ref), M @ ref.qdd_m, rtol=1e-12)


def test_eigen_floor_branches():
    M = np.array([[2.0, 0.5], [0.5, 1.0]])
    assert _eigen_floor(M, 0.1) is M  # already above: untouched
    lo = 1.5 - math.hypot(0.5, 0.5)
    assert _eigen_floor(M, lo) is M  # at the floor: untouched (>=)
    np.testing.assert_array_equal(_eigen_floor(np.diag([0.2, 0.2]), 0.5), np.diag([0.5, 0.5]))  # r = 0
    np.testing.assert_array_equal(_eigen_floor(np.diag([-1.0, -1.0]), 0.25), np.diag([0.25, 0.25]))
    # one eigenvalue below, one above: only the low one moves
    M = np.array([[1.0, 2.0], [2.0, 1.0]])  # eigenvalues -1 and 3
    w, V = np.linalg.eigh(M)
    np.testing.assert_allclose(_eigen_floor(M, 0.5), (V * np.maximum(w, 0.5)) @ V.T, atol=1e-14)
    np.testing.assert_allclose(np.linalg.eigvalsh(_eigen_floor(M, 4.0)), [4.0, 4.0], atol=1e-14)


@pytest.mark.parametrize("cls", [PD, ComputedTorque])
def test_configure_keeps_the_arm_as_the_base_class_documents(arm, cls):
    """ControllerBase.configure stores the ArmInfo in self.arm (a plug-in that subclasses a built-in
    reads it there); the built-ins call it first, with the arm they were given."""
    c = cls()
    c.configure(arm)
    assert c.arm is arm
