"""Sliding-mode control (controllers/sliding_mode.py) against independent computations.

* The law evaluated by hand on a state: eq. 4.2's M, the Christoffel C and the friction table
  written out here, the switching gain from the stated bounds term by term.
* The reaching condition the source proves: on a plant inside the designer's bounds, each s_i
  reaches its boundary layer within |s_i(0)| / eta_i (decoupled double integrators with friction
  and an adversarial disturbance); with a disturbance above the stated bound it does not.
* The contract kit, loading by name, bad parameters.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from tt3000.controllers.base import ConfigError, FrictionLaw, JointState, NominalModel, Reference
from tt3000.controllers.sliding_mode import SlidingMode, inertia_error_bound, mass_bound
from tt3000.runner.testing import check_controller, nominal_arm_info

L1, L2 = 0.35, 0.30


def friction_by_hand(f: FrictionLaw, qd: np.ndarray) -> np.ndarray:
    out = np.zeros(2)
    for i in range(2):
        if qd[i] > 0:
            out[i] = f.fv_plus[i] * qd[i] + f.fc_plus[i]
        elif qd[i] < 0:
            out[i] = f.fv_minus[i] * qd[i] + f.fc_minus[i]
    return out


def test_the_law_by_hand_on_a_state():
    arm = nominal_arm_info(0.001)
    lam, K, eta, dM, dF, dmax = np.array([15.0, 25.0]), np.array([30.0, 12.0]), np.array([4.0, 7.0]), 0.3, 0.4, 80.0
    ctrl = SlidingMode(lam=lam.tolist(), kd=K.tolist(), eta=eta.tolist(), inertia_uncertainty=dM,
                       friction_uncertainty=dF, disturbance=dmax)
    ctrl.configure(arm)
    q, qd = np.array([0.4, 0.9]), np.array([0.7, -1.3])
    qm, qdm, qddm = np.array([0.45, 0.8]), np.array([0.5, -1.0]), np.array([3.0, -8.0])
    ctrl.reset(0.0, JointState(q, qd))
    tau = ctrl.update(0.0, 0.001, JointState(q, qd), Reference(qm, qdm, qddm))

    e, ed = q - qm, qd - qdm
    s = ed + lam * e
    qr, qrr = qdm - lam * e, qddm - lam * ed
    # eq. 4.2 with 1 kg (half the 2 kg rating) at the flange, written out
    a1 = 0.653 + 1.0 * (L1**2 + L2**2)
    a2 = 0.204 + 1.0 * L2**2
    a3 = 0.335 + 1.0 * L1 * L2
    a4 = 0.204 + 1.0 * L2**2
    c, sn = math.cos(q[1]), math.sin(q[1])
    M = np.array([[a1 + 2 * a3 * c, a2 + a3 * c], [a2 + a3 * c, a4]])
    C = a3 * sn * np.array([[-qd[1], -(qd[0] + qd[1])], [qd[0], 0.0]])
    F = friction_by_hand(arm.nominal.friction, qd)
    # the bounds: |b_j err| <= dM |b_j,nominal| + 1 kg x (payload column) (payload anywhere in [0, 2] kg)
    bb1 = dM * 0.653 + (L1**2 + L2**2)
    bb2 = dM * 0.204 + L2**2
    bb3 = dM * 0.335 + L1 * L2
    bb4 = dM * 0.204 + L2**2
    fr = arm.nominal.friction
    fbar = dF * np.array([fr.fv_plus[0] * qd[0] + fr.fc_plus[0], -(fr.fv_minus[1] * qd[1] + fr.fc_minus[1])])
    rho1 = (bb1 * abs(qrr[0]) + bb2 * abs(qrr[1])
            + bb3 * abs(c * (2 * qrr[0] + qrr[1]) - sn * (qd[1] * qr[0] + (qd[0] + qd[1]) * qr[1])) + fbar[0])
    rho2 = bb2 * abs(qrr[0]) + bb3 * abs(c * qrr[0] + sn * qd[0] * qr[0]) + bb4 * abs(qrr[1]) + fbar[1]
    m_bar = ctrl.m_bar
    k = np.array([rho1, rho2]) + dmax + m_bar * eta
    phi = k / K
    sat = np.clip(s / phi, -1.0, 1.0)
    expected = M @ qrr + C @ qr + F - k * sat
    np.testing.assert_allclose(tau, expected, rtol=1e-12, atol=1e-10)
    tel = ctrl.telemetry()
    np.testing.assert_allclose(tel["k"], k, rtol=1e-12)
    np.testing.assert_allclose(tel["phi"], phi, rtol=1e-12)
    np.testing.assert_allclose(tel["s"], s, rtol=1e-12)
    assert list(tel["in_layer"]) == [float(abs(s[i]) <= phi[i]) for i in range(2)]


def test_mass_bound_covers_every_plant_inside_the_bounds():
    arm = nominal_arm_info()
    b_hat = np.array([0.653, 0.204, 0.335, 0.204]) + 1.0 * np.array([L1**2 + L2**2, L2**2, L1 * L2, L2**2])
    b_bar = inertia_error_bound(arm, 1.0, 0.5)
    m_bar = mass_bound(b_hat, b_bar)
    rng = np.random.default_rng(3)
    worst = 0.0
    for _ in range(2000):
        b = b_hat + b_bar * rng.uniform(-1, 1, 4)
        q2 = rng.uniform(-math.pi, math.pi)
        c = math.cos(q2)
        M = np.array([[b[0] + 2 * b[2] * c, b[1] + b[2] * c], [b[1] + b[2] * c, b[3]]])
        worst = max(worst, float(np.linalg.eigvalsh(M)[-1]))
    assert worst <= m_bar
    assert worst > 0.6 * m_bar  # not a vacuous bound


def decoupled_arm(dt: float):
    """ArmInfo of two decoupled joints: eq. 4.2 with a2 = a3 = 0 and no payload (M = diag(a1, a4))."""
    arm = nominal_arm_info(dt)
    nom = arm.nominal
    nominal = NominalModel(a1=nom.a1, a2=0.0, a3=0.0, a4=nom.a4, friction=nom.friction, link_lengths=nom.link_lengths)
    return dataclasses.replace(arm, nominal=nominal, payload_rating=0.0)


def reach_times(designer_disturbance: float, true_disturbance: float, eta: np.ndarray, t_end: float = 4.0):
    """Simulate the decoupled plant M qdd + F(qd) = tau + d under sliding_mode (ZOH at 0.2 ms, RK4 inside);
    the plant is heavier than the model by the full stated bound, its friction 40 % above the table,
    and d_i = true_disturbance * sign(s_i) pushes s away from the surface.  Returns (s(0), first time
    |s_i| <= Phi_i per joint (inf if never), the control's s history)."""
    dt, sub = 2e-4, 4
    arm = decoupled_arm(dt)
    delta = 0.5
    ctrl = SlidingMode(lam=10.0, kd=[40.0, 20.0], eta=eta.tolist(), payload=0.0, inertia_uncertainty=delta,
                       friction_uncertainty=0.5, disturbance=designer_disturbance)
    ctrl.configure(arm)
    m_true = np.array([arm.nominal.a1, arm.nominal.a4]) * (1.0 + delta)
    fric = arm.nominal.friction.scaled(1.4)
    amp, w = np.array([0.5, 0.8]), 2 * math.pi * 0.5

    def ref(t: float) -> Reference:
        return Reference(amp * (1 - math.cos(w * t)), amp * w * math.sin(w * t), amp * w * w * math.cos(w * t))

    q, qd = np.array([0.6, -0.9]), np.array([3.0, -6.0])
    ctrl.reset(0.0, JointState(q, qd))
    reach = np.full(2, np.inf)
    s0 = None
    t = 0.0
    while t < t_end - 1e-12:
        r = ref(t)
        tau = ctrl.update(t, dt, JointState(q, qd), r)
        tel = ctrl.telemetry()
        s, phi = tel["s"], tel["phi"]
        if s0 is None:
            s0 = s.copy()
        for i in range(2):
            if reach[i] == np.inf and abs(s[i]) <= phi[i]:
                reach[i] = t
        d = true_disturbance * np.sign(s)
        h = dt / sub

        def f(y, u=tau + d):
            return np.concatenate([y[2:], (u - fric.torque(y[2:])) / m_true])
        y = np.concatenate([q, qd])
        for _ in range(sub):
            k1 = f(y)
            k2 = f(y + 0.5 * h * k1)
            k3 = f(y + 0.5 * h * k2)
            k4 = f(y + h * k3)
            y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        q, qd = y[:2], y[2:]
        t += dt
    return s0, reach


def test_s_reaches_the_boundary_layer_within_the_time_the_source_bounds():
    eta = np.array([4.0, 8.0])
    s0, reach = reach_times(designer_disturbance=60.0, true_disturbance=60.0, eta=eta)
    bound = np.abs(s0) / eta
    assert np.all(np.abs(s0) > 1.0)  # each joint starts well outside its layer
    assert np.all(reach <= bound), (reach, bound)
    assert np.all(reach > 0.05 * bound)  # the adversarial plant makes the reaching take real time


def test_a_disturbance_above_the_stated_bound_breaks_the_reaching_guarantee():
    eta = np.array([4.0, 8.0])
    s0, reach = reach_times(designer_disturbance=0.0, true_disturbance=60.0, eta=eta)
    assert np.any(reach > np.abs(s0) / eta)


def test_contract_kit_and_name():
    assert check_controller("sliding_mode").cls is SlidingMode
    check_controller(SlidingMode, lam=[10.0, 30.0], kd=5.0, eta=0.0, disturbance=0.0, payload=2.0)


def test_bad_parameters_name_themselves():
    with pytest.raises(ConfigError, match="payload"):
        SlidingMode(payload=3.0).configure(nominal_arm_info())
    with pytest.raises(ConfigError, match="kd"):
        SlidingMode(kd=0.0)
    with pytest.raises(ConfigError, match="eta"):
        SlidingMode(eta=-1.0)
