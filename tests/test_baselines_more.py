"""PD and computed torque: every parameter against the law written out here (eq. 4.2 by hand, the payload
as a point mass, the eigenvalue floor by numpy's eigh).  Written for the mutation run (docs/mutation.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tt3000.controllers.base import JointState, Reference
from tt3000.controllers.computed_torque import ComputedTorque, _eigen_floor
from tt3000.controllers.pd import PD
from tt3000.runner.config.scenario import load_scenario
from tt3000.runner.sim.plant import Plant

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


@pytest.fixture(scope="module")
def arm():
    return Plant(load_scenario("paper")).arm_info()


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
