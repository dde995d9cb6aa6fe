"""Neural-network adaptive control (controllers/nn_adaptive.py) against independent computations.

* The law of Lewis, Yesildirek and Liu (1996) evaluated by hand on a state, with the sigmoid's
  Jacobian written as the full (L + 1) x L matrix and F, G as matrices, then one explicit Euler step.
* Boundedness of the weights under the e-modification law: on a long drive with bounded r and x the
  weights stay inside the ball the law makes invariant, ||W|| <= B / kappa and
  ||V|| <= ||x||_max ||W||_max / (4 kappa); without the e-modification (kappa = 0) they drift out.
* Model-free: the nominal model in ArmInfo does not change a torque.  The contract kit.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from tt3000.controllers.base import ConfigError, JointState, NominalModel, Reference
from tt3000.controllers.nn_adaptive import NNAdaptive, net_input_scale
from tt3000.runner.testing import check_controller, nominal_arm_info


def test_the_law_by_hand_on_a_state():
    arm = nominal_arm_info(0.001)
    L, dt = 4, 0.001
    lam, kv, F, G, kappa, kz, zb = np.array([7.0, 12.0]), np.array([9.0, 3.0]), 30.0, 0.7, 0.05, 0.02, 11.0
    ctrl = NNAdaptive(hidden=L, lam=lam.tolist(), kv=kv.tolist(), F=F, G=G, kappa=kappa, kz=kz, zb=zb)
    ctrl.configure(arm)
    rng = np.random.default_rng(7)
    W = rng.normal(size=(L + 1, 2)) * 3.0
    V = rng.normal(size=(11, L))
    ctrl.W, ctrl.V = W.copy(), V.copy()
    q, qd = np.array([0.3, -0.5]), np.array([1.1, 0.4])
    qm, qdm, qddm = np.array([0.35, -0.4]), np.array([1.0, 0.9]), np.array([-4.0, 6.0])
    tau = ctrl.update(0.0, dt, JointState(q, qd), Reference(qm, qdm, qddm))

    e, ed = qm - q, qdm - qd
    r = ed + lam * e
    span = np.array([150.0, 145.0]) * math.pi / 180.0
    vmax = 2 * math.pi
    x = np.concatenate([[1.0], e / span, ed / vmax, qm / span, qdm / vmax, qddm / (vmax**2 / span)])
    z = V.T @ x
    sig = 1.0 / (1.0 + np.exp(-z))
    sig_hat = np.concatenate([[1.0], sig])
    jac = np.zeros((L + 1, L))                       # d sigma_hat / d z
    for j in range(L):
        jac[j + 1, j] = sig[j] * (1.0 - sig[j])
    Zn = math.sqrt(np.linalg.norm(W, "fro") ** 2 + np.linalg.norm(V, "fro") ** 2)
    v = -kz * (Zn + zb) * r
    expected = W.T @ sig_hat + kv * r - v
    np.testing.assert_allclose(tau, expected, rtol=1e-12, atol=1e-12)
    Fm, Gm = F * np.eye(L + 1), G * np.eye(11)
    rn = np.linalg.norm(r)
    W_dot = (Fm @ np.outer(sig_hat, r) - Fm @ np.outer(jac @ V.T @ x, r) - kappa * rn * Fm @ W)
    V_dot = Gm @ np.outer(x, jac.T @ W @ r) - kappa * rn * Gm @ V
    np.testing.assert_allclose(ctrl.W, W + dt * W_dot, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ctrl.V, V + dt * V_dot, rtol=1e-12, atol=1e-12)
    tel = ctrl.telemetry()
    np.testing.assert_allclose(tel["r"], r, rtol=1e-12)
    np.testing.assert_allclose(tel["nn"], W.T @ sig_hat, rtol=1e-12)


def test_input_scale_is_from_arminfo():
    arm = nominal_arm_info()
    s = net_input_scale(arm)
    assert s.shape == (11,)
    np.testing.assert_allclose(s[1:3], np.radians([150.0, 145.0]))
    np.testing.assert_allclose(s[9:11], (2 * math.pi) ** 2 / np.radians([150.0, 145.0]))


def drive(kappa: float, steps: int = 20000, L: int = 6):
    """Feed the controller's own update a long bounded drive: r of norm <= 3 rad/s whose direction
    barely changes (a constant push, what makes the pure gradient law drift), x inside the joint
    ranges.  Returns (max ||W||_F, max ||V||_F, max ||x||, the weight bounds of the invariant ball)."""
    dt = 0.001
    arm = nominal_arm_info(dt)
    F, G = 200.0, 2.0
    ctrl = NNAdaptive(hidden=L, lam=5.0, kv=10.0, F=F, G=G, kappa=kappa, v0=0.5, seed=3)
    ctrl.configure(arm)
    ctrl.reset(0.0, JointState(np.zeros(2), np.zeros(2)))
    rng = np.random.default_rng(11)
    w_max = v_max = x_max = 0.0
    W0, V0 = np.linalg.norm(ctrl.W), np.linalg.norm(ctrl.V)
    for k in range(steps):
        t = k * dt
        qm = np.array([0.8 * math.sin(0.7 * t), 1.1 * math.cos(0.3 * t)])
        qdm = np.array([0.56 * math.cos(0.7 * t), -0.33 * math.sin(0.3 * t)])
        qddm = np.array([-0.39 * math.sin(0.7 * t), -0.1 * math.cos(0.3 * t)])
        e = np.array([0.1, -0.05]) + 0.02 * rng.uniform(-1, 1, 2)   # e = q_m - q
        ed = np.array([1.5, -1.0]) + 0.3 * rng.uniform(-1, 1, 2)
        ctrl.update(t, dt, JointState(qm - e, qdm - ed), Reference(qm, qdm, qddm))
        x, _ = ctrl.net_input(JointState(qm - e, qdm - ed), Reference(qm, qdm, qddm))
        x_max = max(x_max, float(np.linalg.norm(x)))
        w_max = max(w_max, float(np.linalg.norm(ctrl.W)))
        v_max = max(v_max, float(np.linalg.norm(ctrl.V)))
    # ||sigma_hat - sigma_hat' V^T x|| <= sqrt(L + 1) + max_z |z sigma'(z)| sqrt(L)
    zs = np.linspace(0, 10, 100001)
    sg = 1 / (1 + np.exp(-zs))
    c = float(np.max(zs * sg * (1 - sg)))
    B = math.sqrt(L + 1) + c * math.sqrt(L)
    w_bound = max(W0, B / kappa) if kappa > 0 else math.inf
    v_bound = max(V0, x_max * 0.25 * w_bound / kappa) if kappa > 0 else math.inf
    return w_max, v_max, w_bound, v_bound


def test_weights_stay_bounded_under_the_e_modification():
    w_max, v_max, w_bound, v_bound = drive(kappa=0.5)
    assert w_max <= w_bound
    assert v_max <= v_bound
    assert w_max > 0.3 * w_bound  # the drive pushes the weights toward the edge of the ball


def test_without_the_e_modification_the_weights_drift_out_of_that_ball():
    w_max, _, _, _ = drive(kappa=0.0)
    _, _, w_bound, _ = drive(kappa=0.5, steps=10)
    assert w_max > 3.0 * w_bound


def test_model_free_the_nominal_model_changes_nothing():
    arm = nominal_arm_info()
    wrong = NominalModel(a1=50.0, a2=-3.0, a3=9.0, a4=0.001, friction=arm.nominal.friction.scaled(10.0),
                         link_lengths=(1.0, 2.0))
    out = []
    for a in (arm, dataclasses.replace(arm, nominal=wrong)):
        ctrl = NNAdaptive()
        ctrl.configure(a)
        state = JointState(np.array([0.5, 1.0]), np.zeros(2))
        ctrl.reset(0.0, state)
        taus = []
        for k in range(200):
            t = k * 0.001
            ref = Reference(np.array([math.sin(t), 0.5 * t]), np.array([math.cos(t), 0.5]), np.array([-math.sin(t), 0]))
            taus.append(ctrl.update(t, 0.001, JointState(np.array([0.5 - 0.001 * k, 1.0]), np.array([0.1, 0.0])), ref))
        out.append(np.array(taus))
    np.testing.assert_array_equal(out[0], out[1])


def test_contract_kit_and_name():
    assert check_controller("nn_adaptive").cls is NNAdaptive
    check_controller(NNAdaptive, hidden=3, v0=0.0, kappa=0.0, kz=0.0, lam=[10.0, 30.0])


def test_seed_draws_the_initial_input_weights():
    a, b, c = NNAdaptive(seed=1), NNAdaptive(seed=1), NNAdaptive(seed=2)
    for ctrl in (a, b, c):
        ctrl.configure(nominal_arm_info())
    np.testing.assert_array_equal(a.V0, b.V0)
    assert not np.array_equal(a.V0, c.V0)
    assert np.all(np.abs(a.V0) <= 1.0) and np.all(a.W0 == 0.0)


def test_bad_parameters_name_themselves():
    with pytest.raises(ConfigError, match="hidden"):
        NNAdaptive(hidden=0)
    with pytest.raises(ConfigError, match="kappa"):
        NNAdaptive(kappa=-0.1)
