"""The Indirect Adaptive Fuzzy Controller (controllers/iafc.py) against independent computations.

* P against the closed-form solution of the 2 x 2 Lyapunov equation and A built here from the gains.
* The designer's model, bounds and linguistic prior against eq. 4.2 evaluated here with numpy's inverse.
* Projection and invertibility over long numpy-driven runs with huge gains and random errors.
* The supervisor: I* = [V_e > V_bar] with V_e from the closed-form P; the sign form against A.3 written
  out here; the printed sign law against the true (MuJoCo) G; the sampled-time cap; on the MuJoCo plant
  with a deliberately wrong prior, V_e (recomputed here from the logged states) is driven below V_bar and
  stays bounded; the printed gains without the supervisor diverge.
* The ideal-ish case on the MuJoCo plant: last-period RMS error under 1 deg per joint.
* The start-up transient on paper against the same laws integrated in continuous time
  (benchmarks/iafc_continuous.py, an implementation of the laws of its own on MuJoCo's forward dynamics).
* Parameters, loading by name (and the project's contract kit), the CLI.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import math
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from tt3000.controllers.base import ConfigError, ControllerError, JointState, Reference
from tt3000.controllers.iafc import IAFC, DesignerModel, _least_armature, lyapunov_P
from tt3000.runner.cli.app import main
from tt3000.runner.config.errors import RegistryError
from tt3000.runner.config.registry import instantiate, resolve
from tt3000.runner.config.scenario import load_scenario
from tt3000.runner.results.metrics import compute_metrics
from tt3000.runner.sim.loop import simulate
from tt3000.runner.sim.plant import Plant

IDEAL = {"disturbance.amplitude": [0.0, 0.0], "payload.schedule": [[0.0, 0.0]]}
_ARM = []


def arm_info():
    """What the runner gives a controller on the paper scenario (eq. 4.2, ranges, qd_max, rating)."""
    if not _ARM:
        _ARM.append(Plant(load_scenario("paper")).arm_info())
    return _ARM[0]


def configured(arm=None, **params) -> IAFC:
    c = IAFC(**params)
    c.configure(arm or arm_info())
    return c


def analytic_P_block(kp: float, kv: float, q1: float, q2: float) -> np.ndarray:
    """A = [[0, 1], [-kp, -kv]], A^T P + P A = -diag(q1, q2) solved by hand: p12 = q1 / (2 kp),
    p22 = (q2 + 2 p12) / (2 kv), p11 = kp p22 + kv p12."""
    p12 = q1 / (2.0 * kp)
    p22 = (q2 + 2.0 * p12) / (2.0 * kv)
    return np.array([[kp * p22 + kv * p12, p12], [p12, p22]])


def reg_mass(c: IAFC, q2: float, payload: float = 0.0) -> np.ndarray:
    """The designer's M: eq. 4.2 (NominalModel, with the payload) plus diag(J1, J2)."""
    nm = c.arm.nominal.with_payload(payload) if payload else c.arm.nominal
    return nm.mass_matrix(np.array([0.0, q2])) + np.diag([c.model.J1, c.model.J2])


def sym_min_eig(T: np.ndarray) -> float:
    return float(np.linalg.eigvalsh(0.5 * (T + T.T))[0])


# ------------------------------------------------------------------------------------------------
# Lyapunov matrix, designer model, bounds, prior


@pytest.mark.parametrize(
    "kp, kv, Q",
    [((500.0, 500.0), (45.0, 45.0), (2000.0, 1.0, 2000.0, 1.0)), ((400.0, 900.0), (30.0, 60.0), (100.0, 2.0, 3000.0, 0.5))],
)
def test_P_solves_the_lyapunov_equation_and_is_positive_definite(kp, kv, Q):
    c = configured(kp=list(kp), kv=list(kv), Q=list(Q))
    A = np.zeros((4, 4))
    for i in range(2):
        A[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = [[0.0, 1.0], [-kp[i], -kv[i]]]  # erratum 3: -Kp, -Kv
    residual = A.T @ c.P + c.P @ A + np.diag(Q)
    assert np.max(np.abs(residual)) < 1e-9 * np.max(np.abs(Q))
    assert np.all(np.linalg.eigvalsh(c.P) > 0.0)
    for i in range(2):
        np.testing.assert_allclose(c.P[2 * i : 2 * i + 2, 2 * i : 2 * i + 2], analytic_P_block(kp[i], kv[i], Q[2 * i], Q[2 * i + 1]), rtol=1e-10)
    np.testing.assert_allclose(c.P[0:2, 2:4], 0.0, atol=1e-12)


def test_P_of_the_study_is_the_printed_block():
    c = configured()
    np.testing.assert_allclose(c.P[:2, :2], [[117.78, 2.0], [2.0, 0.0556]], atol=5e-3, rtol=0.0)  # printed to 4 digits
    np.testing.assert_allclose(c.P[2:, 2:], c.P[:2, :2])


def test_designer_model_is_physical_and_minimal():
    c = configured()
    floor = c.p["nominal_lambda_min"]
    q2s = np.radians(np.linspace(-145.0, 145.0, 581))
    lam = np.array([np.linalg.eigvalsh(reg_mass(c, q2))[0] for q2 in q2s])
    assert lam.min() >= floor * (1.0 - 1e-9)
    # eq. 4.2 itself is indefinite near q2 = 0 (erratum 1); the fix is rotor inertia on T2 only
    assert np.linalg.eigvalsh(c.arm.nominal.mass_matrix(np.zeros(2)))[0] < 0.0
    assert c.model.J1 == 0.0 and 0.03 < c.model.J2 < 0.05
    # minimal: a slightly smaller T2 armature breaks the floor at q2 = 0
    M0 = c.arm.nominal.mass_matrix(np.zeros(2)) + np.diag([0.0, c.model.J2 - 1e-4])
    assert np.linalg.eigvalsh(M0)[0] < floor


def test_bounds_hold_over_the_operating_range_with_their_margin():
    c = configured()
    arm = c.arm
    rng = np.random.default_rng(7)
    g_norm, g_low, f_norm = [], [], []
    for _ in range(3000):
        q2 = rng.uniform(*arm.q_range[1])
        qd = rng.uniform(-1.0, 1.0, 2) * arm.qd_max
        if rng.random() < 0.5:  # the box's corners carry the largest friction
            qd = np.sign(qd) * arm.qd_max
        m = rng.choice([0.0, arm.payload_rating]) if rng.random() < 0.5 else rng.uniform(0.0, arm.payload_rating)
        G = np.linalg.inv(reg_mass(c, q2, m))
        nm = arm.nominal.with_payload(m) if m else arm.nominal
        F = -G @ nm.inverse_dynamics(np.array([0.3, q2]), qd, np.zeros(2))  # -M^-1 (h + friction)
        g_norm.append(np.linalg.norm(G, 2))
        g_low.append(np.linalg.eigvalsh(G)[0])
        f_norm.append(np.linalg.norm(F))
    margin = 1.0 + c.p["bound_margin"]
    assert max(g_norm) <= c.G_u and min(g_low) >= c.G_l and max(f_norm) <= c.F_u
    # the margin is the documented factor, not more: the sampled extremes are within 5 % of it
    assert max(g_norm) * margin > 0.95 * c.G_u
    assert min(g_low) / margin < 1.05 * c.G_l
    assert max(f_norm) * margin > 0.95 * c.F_u
    # defaults of the constraint sets
    assert c.M_f == pytest.approx(math.sqrt(c.fz_f.n_rules) * c.F_u)
    assert c.M_g == pytest.approx(math.sqrt(2 * c.fz_g.n_rules) * c.G_u)
    assert c.g_floor == c.G_l


def test_designer_model_evaluates_the_nominal_models_own_methods():
    """F_box (four bias calls per q2, the bounds' grid) and F equal -M_reg^-1 (h + friction) from
    NominalModel.inverse_dynamics at zero acceleration, point by point, with and without the payload."""
    c = configured()
    rng = np.random.default_rng(5)
    q2 = rng.uniform(-2.5, 2.5, 7)
    qd = rng.uniform(-7.0, 7.0, (11, 2))
    qd[0] = 0.0  # friction's undefined point: 0 in the law
    for payload in (0.0, 2.0):
        nm = c.arm.nominal.with_payload(payload) if payload else c.arm.nominal
        box = c.model.F_box(q2, qd, payload)
        for a, x in enumerate(q2):
            Minv = np.linalg.inv(reg_mass(c, x, payload))
            for b, v in enumerate(qd):
                expected = -Minv @ nm.inverse_dynamics(np.array([0.4, x]), v, np.zeros(2))
                np.testing.assert_allclose(box[a, b], expected, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(c.model.F(q2, qd[:7], payload), np.array([box[k, k] for k in range(7)]), rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(c.model.mass_matrix(q2[0], payload), reg_mass(c, q2[0], payload), rtol=1e-14)


def test_designer_model_refuses_a_bias_that_is_not_quadratic_in_qd():
    """F_box's four-point reconstruction holds for rigid-body bias torques only; anything else is refused."""
    import dataclasses

    class Damped(type(arm_info().nominal)):
        def bias(self, q, qd):  # a velocity-linear term: not a rigid body's bias
            return super().bias(q, qd) + 0.3 * np.asarray(qd, dtype=float)

    nm = arm_info().nominal
    arm = dataclasses.replace(arm_info(), nominal=Damped(nm.a1, nm.a2, nm.a3, nm.a4, nm.friction, nm.link_lengths))
    with pytest.raises(ConfigError, match="not quadratic in qd"):
        IAFC().configure(arm)


def test_disturbance_bound_enters_F_u_through_G_u():
    """F^u must bound |F| with F = -G (h + friction - tau_d) for the true G, which only G^u bounds:
    F^u(d) - F^u(0) = G^u |d|, G^u = 1.5 max ||M_reg^-1||_2 computed here (not the unmargined max)."""
    base = configured()
    d = np.array([100.0, 60.0])
    c = configured(disturbance_bound=list(d))
    q2s = np.linspace(*base.arm.q_range[1], 1441)
    g_hi = 0.0
    for payload in (0.0, base.arm.payload_rating):
        g_hi = max(g_hi, max(np.linalg.norm(np.linalg.inv(reg_mass(base, q2, payload)), 2) for q2 in q2s))
    assert c.F_u - base.F_u == pytest.approx(1.5 * g_hi * np.linalg.norm(d), rel=1e-6)
    assert c.G_u == base.G_u and c.M_f == pytest.approx(math.sqrt(c.fz_f.n_rules) * c.F_u)


def test_nominal_prior_is_the_regularised_model_at_the_rule_centres():
    c = configured()
    for l, (_q1, q2) in enumerate(c.fz_g.rule_centres()):
        np.testing.assert_allclose(c.phi_g_init[:, :, l], np.linalg.inv(reg_mass(c, q2)), rtol=1e-10)
    for l, (q1, q2, qd1, qd2) in enumerate(c.fz_f.rule_centres()):
        tau = c.arm.nominal.inverse_dynamics(np.array([q1, q2]), np.array([qd1, qd2]), np.zeros(2))
        np.testing.assert_allclose(c.phi_f_init[:, l], -np.linalg.inv(reg_mass(c, q2)) @ tau, rtol=1e-10, atol=1e-9)
    # the prior lies inside the constraint sets
    assert np.all(np.linalg.norm(c.phi_f_init, axis=1) <= c.M_f)
    assert all(sym_min_eig(c.phi_g_init[:, :, l]) >= c.g_floor for l in range(c.fz_g.n_rules))


def test_zero_knowledge_prior():
    c = configured(prior="none")
    assert np.all(c.phi_f_init == 0.0)
    g0 = math.sqrt(c.G_l * c.G_u)
    for l in range(c.fz_g.n_rules):
        np.testing.assert_allclose(c.phi_g_init[:, :, l], g0 * np.eye(2))
    assert c.G_l < g0 < c.G_u


# ------------------------------------------------------------------------------------------------
# Projection and invertibility, numpy-driven


def random_drive(c: IAFC, steps: int, seed: int, check_every: int = 1):
    """Feed random states and references with large errors; check the constraint sets after every update."""
    rng = np.random.default_rng(seed)
    c.reset(0.0, JointState(np.zeros(2), np.zeros(2)))
    hits = {"f": 0.0, "g": 0.0, "floor": math.inf, "max_cond": 0.0}
    # ||G_hat|| <= max_l ||Theta_l||_F <= sqrt(n) M_g (row bounds), ||G_hat^-1|| <= 1 / g_floor
    bound_cond = math.sqrt(2.0) * c.M_g / c.g_floor
    for k in range(steps):
        q = rng.uniform([-0.6, -0.6], [1.7, 2.2])
        qd = rng.uniform(-8.0, 8.0, 2)
        ref = Reference(q + rng.normal(0.0, 0.5, 2), qd + rng.normal(0.0, 5.0, 2), rng.normal(0.0, 200.0, 2))
        G_before = c.phi_g @ c.fz_g.basis_full(q)  # independent (R x m) evaluation
        tau = c.update(k * 1e-3, 1e-3, JointState(q, qd), ref)
        tel = c.telemetry()
        assert tau.shape == (2,) and np.all(np.isfinite(tau))
        assert tel["cond_G_hat"] == pytest.approx(np.linalg.cond(G_before), rel=1e-6)
        if k % check_every:
            continue
        nf = np.linalg.norm(c.phi_f, axis=1)
        ng = np.linalg.norm(c.phi_g.reshape(2, -1), axis=1)
        assert np.all(nf <= c.M_f * (1.0 + 1e-9)), (k, nf, c.M_f)
        assert np.all(ng <= c.M_g * (1.0 + 1e-9)), (k, ng, c.M_g)
        np.testing.assert_allclose(tel["phi_f_norm"], nf, rtol=1e-6)
        np.testing.assert_allclose(tel["phi_g_norm"], ng, rtol=1e-6)
        S = 0.5 * (c.phi_g + c.phi_g.transpose(1, 0, 2))
        lam = np.linalg.eigvalsh(np.moveaxis(S, -1, 0))[:, 0]
        assert lam.min() >= c.g_floor * (1.0 - 1e-9), (k, lam.min(), c.g_floor)
        # G_hat anywhere: symmetric part above the floor, so invertible with a bounded condition number
        qx = rng.uniform(-3.0, 3.0, 2)
        Gx = c.phi_g @ c.fz_g.basis_full(qx)
        assert sym_min_eig(Gx) >= c.g_floor * (1.0 - 1e-9)
        cond = np.linalg.cond(Gx)
        assert cond <= bound_cond * (1.0 + 1e-9)
        hits["f"] = max(hits["f"], float(nf.max() / c.M_f))
        hits["g"] = max(hits["g"], float(ng.max() / c.M_g))
        hits["floor"] = min(hits["floor"], float(lam.min() / c.g_floor - 1.0))
        hits["max_cond"] = max(hits["max_cond"], cond)
    return hits


@pytest.mark.parametrize("prior", ["nominal", "none"])
def test_projection_keeps_the_bounds_and_G_hat_invertible_under_huge_gains(prior):
    c = configured(prior=prior, gamma=1e9, alpha=1e4, M_f=3000.0, M_g=60.0, supervisor="off")
    hits = random_drive(c, 4000, seed=11)
    # the constraints were active, not merely never approached
    assert hits["f"] > 0.999 and hits["g"] > 0.999
    assert hits["floor"] < 1e-6


def test_projection_with_default_bounds_and_gains_stays_inside():
    c = configured(gamma=1e8, alpha=1e3)
    hits = random_drive(c, 1500, seed=12, check_every=5)
    assert hits["max_cond"] < math.sqrt(2.0) * c.M_g / c.g_floor


def test_floor_correction_is_the_frobenius_nearest():
    c = configured()
    rng = np.random.default_rng(13)
    R = 40
    phi = rng.normal(0.0, 1.0, (2, 2, R))
    phi[:, :, 0] = 0.05 * np.eye(2)  # S = lambda I below the floor
    phi[:, :, 1] = [[0.1, 0.3], [-0.3, 0.05]]  # both eigenvalues below, antisymmetric part
    phi[:, :, 2] = [[5.0, 1.0], [2.0, 4.0]]  # well inside
    before = phi.copy()
    c._floor_g(phi)
    for l in range(R):
        T = before[:, :, l]
        S = 0.5 * (T + T.T)
        w, V = np.linalg.eigh(S)
        expected = T + V @ np.diag(np.maximum(w, c.g_floor) - w) @ V.T
        np.testing.assert_allclose(phi[:, :, l], expected, atol=1e-9)
    np.testing.assert_array_equal(phi[:, :, 2], before[:, :, 2])


# ------------------------------------------------------------------------------------------------
# Supervisory control


def true_G(q2: float) -> np.ndarray:
    """G = M^-1 of the simulated arm (MuJoCo's mass matrix, armature included)."""
    plant = Plant(load_scenario("paper"))
    m, d = plant.model, plant.data
    d.qpos[plant.dof] = [0.0, q2]
    mujoco.mj_forward(m, d)
    return np.linalg.inv(plant.mass_matrix())


def test_printed_sign_law_can_raise_V_e_on_this_coupled_arm_the_vector_law_cannot():
    """Why supervisor = "vector" is the default: s^T G tau_s must be > 0 for V_e to fall (eq. A.2)."""
    G = true_G(0.1)
    q = np.array([0.2, 0.1])
    e = np.array([0.5, 0.05])  # E = q_m - q with E_dot = 0: s = (2 e1, 2 e2) = (1, 0.1)
    state = JointState(q, np.zeros(2))
    ref = Reference(q + e, np.zeros(2), np.zeros(2))
    P = analytic_P_block(500.0, 45.0, 2000.0, 1.0)
    s = P[1, 0] * e
    V_e = 0.5 * P[0, 0] * float(e @ e)
    out = {}
    for form in ("vector", "sign"):
        c = configured(supervisor=form, gamma=0.0, alpha=0.0)
        c.reset(0.0, state)
        c.update(0.0, 1e-3, state, ref)
        tel = c.telemetry()
        assert tel["supervisor"] == 1.0 and tel["V_e"] == pytest.approx(V_e)
        out[form] = tel["tau_s"]
    assert float(s @ G @ out["vector"]) > 0.0
    assert float(s @ G @ out["sign"]) < 0.0
    # the vector law is kappa s / |s| with kappa = min(A.3's bound, the sampled-time cap)
    c = configured(gamma=0.0, alpha=0.0)
    c.reset(0.0, state)
    c.update(0.0, 1e-3, state, ref)
    tel = c.telemetry()
    G_hat = c.phi_g @ c.fz_g.basis_full(q)
    F_hat = c.phi_f @ c.fz_f.basis_full(np.concatenate([q, np.zeros(2)]))
    tc = tel["tau_c"]
    np.testing.assert_allclose(G_hat @ tc, 500.0 * e - F_hat, rtol=1e-10)  # eq. 3.6
    bound = (np.linalg.norm(F_hat) + c.F_u + np.linalg.norm(G_hat @ tc) + c.G_u * np.linalg.norm(tc)) / c.G_l
    cap = c.p["supervisor_rate"] * np.linalg.norm(s) / (1e-3 * c.G_u * P[1, 1])
    np.testing.assert_allclose(tel["tau_s"], min(bound, cap) * s / np.linalg.norm(s), rtol=1e-10)


def one_update(c: IAFC, q, qd, e, ed, qdd_m=(0.0, 0.0)):
    """Reset, one update at the state (q, qd) with E = e, E_dot = ed; returns (tau, telemetry)."""
    q, qd, e, ed = (np.asarray(x, dtype=float) for x in (q, qd, e, ed))
    state = JointState(q, qd)
    c.reset(0.0, state)
    tau = c.update(0.0, 1e-3, state, Reference(q + e, qd + ed, np.asarray(qdd_m, dtype=float)))
    return tau, c.telemetry()


def V_e_by_hand(e, ed) -> float:
    P = analytic_P_block(500.0, 45.0, 2000.0, 1.0)
    return 0.5 * sum(P[0, 0] * a * a + 2.0 * P[0, 1] * a * b + P[1, 1] * b * b for a, b in zip(e, ed))


@pytest.mark.parametrize("form", ["vector", "sign"])
def test_supervisor_is_on_exactly_when_V_e_exceeds_V_bar(form):
    """I* = 1 iff V_e > V_bar (A.3), with V_e = X^T P X / 2 from the closed-form P: just above the threshold
    tau_s acts (also at V_bar = 0.6 V_e, which a threshold moved to 2 V_bar would miss), just below it does not."""
    q, qd, e, ed = (0.3, 0.9), (0.4, -0.2), (0.05, -0.03), (0.4, 0.2)
    V = V_e_by_hand(e, ed)
    for V_bar, on in ((V * (1.0 - 1e-9), True), (V * (1.0 + 1e-9), False), (0.6 * V, True), (0.999 * V, True)):
        c = configured(supervisor=form, V_bar=V_bar, gamma=0.0, alpha=0.0)
        tau, tel = one_update(c, q, qd, e, ed)
        assert tel["V_e"] == pytest.approx(V, rel=1e-12)
        assert tel["supervisor"] == (1.0 if on else 0.0), (V_bar / V, tel["supervisor"])
        assert (np.abs(tel["tau_s"]).max() > 0.0) == on
        np.testing.assert_allclose(tau, tel["tau_c"] + tel["tau_s"], rtol=1e-12)
    off = configured(supervisor="off", V_bar=0.5 * V)
    _, tel = one_update(off, q, qd, e, ed)
    assert tel["supervisor"] == 0.0 and np.all(tel["tau_s"] == 0.0)


def test_sign_supervisor_is_the_printed_law_A3():
    """tau_s,i = I* sgn(X^T P B_i) G_l^-1 [|F_hat| + F^u + |G_hat tau_c| + |G^u tau_c|] (2-norms), sgn(0) = +1,
    not capped; everything recomputed here from the reference basis and the closed-form P."""
    q, qd = np.array([0.3, 0.9]), np.array([0.4, -0.2])
    e, ed = np.array([0.0, -0.3]), np.array([0.0, 0.5])  # s_1 = 0 exactly, s_2 = 2 (-0.3) + 0.0556 (0.5) < 0
    c = configured(supervisor="sign", gamma=0.0, alpha=0.0)
    tau, tel = one_update(c, q, qd, e, ed)
    P = analytic_P_block(500.0, 45.0, 2000.0, 1.0)
    s = P[0, 1] * e + P[1, 1] * ed
    assert s[0] == 0.0 and s[1] < 0.0 and V_e_by_hand(e, ed) > c.p["V_bar"]
    F_hat = c.phi_f @ c.fz_f.basis_full(np.concatenate([q, qd]))
    G_hat = c.phi_g @ c.fz_g.basis_full(q)
    tau_c = np.linalg.solve(G_hat, -F_hat + 45.0 * ed + 500.0 * e)
    kappa = (np.linalg.norm(F_hat) + c.F_u + np.linalg.norm(G_hat @ tau_c) + c.G_u * np.linalg.norm(tau_c)) / c.G_l
    np.testing.assert_allclose(tel["tau_c"], tau_c, rtol=1e-10)
    np.testing.assert_allclose(tel["tau_s"], [kappa, -kappa], rtol=1e-10)
    np.testing.assert_allclose(tau, tau_c + np.array([kappa, -kappa]), rtol=1e-10)
    # far beyond the vector form's sampled-time cap, which the printed law does not have
    cap = c.p["supervisor_rate"] * np.linalg.norm(s) / (1e-3 * c.G_u * P[1, 1])
    assert kappa > 10.0 * cap
    # the vector form at the same state: no push along s_1 = 0, capped along s_2
    _, tel_v = one_update(configured(gamma=0.0, alpha=0.0), q, qd, e, ed)
    np.testing.assert_allclose(tel_v["tau_s"], [0.0, -min(kappa, cap)], rtol=1e-10, atol=1e-12)


def test_printed_controller_without_supervisor_diverges_on_paper_with_it_stays_bounded():
    """gains = "paper" (gamma = alpha = 5) as printed: without the supervisor the paper scenario diverges
    within the first second (at 0.912 s); the vector supervisor keeps V_e (recomputed from the logged states)
    bounded over the same time."""
    sc = load_scenario("paper", {"duration": 1.0})
    off = simulate(sc, IAFC(gains="paper", supervisor="off"))
    assert off.status == "diverged" and 0.85 < off.t_end < 0.95, (off.status, off.t_end)
    on = simulate(sc, IAFC(gains="paper"))
    assert on.status == "ok", on.message
    V, V_off = lyapunov_of_run(on), lyapunov_of_run(off)
    assert V[on.t > 0.5].max() < 3.0 * 2.0 and V_off[off.t > 0.5].max() > 10.0 * V[on.t > 0.5].max()


def wrong_prior_run(params, overrides=None, duration=5.0):
    """The paper scenario with a deliberately wrong prior: friction pushing with the motion, G 3x too large."""
    sc = load_scenario("paper", {**(overrides or {}), "duration": duration})
    plant = Plant(sc)
    c = IAFC(**params)
    c.configure(plant.arm_info())
    c.phi_f_init = -c.phi_f_init
    c.phi_g_init = 3.0 * c.phi_g_init
    return simulate(sc, c, plant=plant, configure=False), c


def lyapunov_of_run(res) -> np.ndarray:
    """V_e = X^T P X / 2 from the logged states, with the analytic P of the study's gains."""
    P = analytic_P_block(500.0, 45.0, 2000.0, 1.0)
    e = res.qref - res.q
    ed = res.qdref - res.qd
    return 0.5 * np.sum(P[0, 0] * e * e + 2.0 * P[0, 1] * e * ed + P[1, 1] * ed * ed, axis=1)


def test_supervisor_drives_V_e_below_V_bar_and_keeps_it_bounded_with_a_wrong_prior():
    """Lemma 1 on the MuJoCo plant: learning off, so only the supervisor bounds V_e."""
    V_bar = 2.0
    res, _ = wrong_prior_run({"gamma": 0.0, "alpha": 0.0, "V_bar": V_bar})
    assert res.status == "ok", res.message
    V = lyapunov_of_run(res)
    np.testing.assert_allclose(res.telemetry["V_e"], V, rtol=1e-9, atol=1e-12)
    assert V[0] > 30.0 * V_bar
    below = int(np.argmax(V <= V_bar))
    assert V[below] <= V_bar and res.t[below] < 0.3
    assert V[below:].max() < 3.0 * V_bar  # sampled at 1 kHz: it re-enters the band, never escapes it
    assert res.telemetry["supervisor"][below:].mean() > 0.05  # it keeps acting
    # the same wrong prior without the supervisor leaves the band by far
    off, _ = wrong_prior_run({"gamma": 0.0, "alpha": 0.0, "V_bar": V_bar, "supervisor": "off"})
    V_off = lyapunov_of_run(off)
    assert V_off[below:].max() > 10.0 * V_bar


def test_supervisor_with_adaptation_and_a_wrong_prior():
    res, _ = wrong_prior_run({}, duration=3.0)
    assert res.status == "ok", res.message
    V = lyapunov_of_run(res)
    below = int(np.argmax(V <= 2.0))
    assert res.t[below] < 0.3 and V[below:].max() < 3.0 * 2.0


def test_uncapped_supervisor_overshoots_in_one_period_and_diverges():
    """Why kappa is capped: the bound of A.3 is thousands of N m, far beyond what 1 kHz sampling holds."""
    res, c = wrong_prior_run({"gamma": 0.0, "alpha": 0.0, "supervisor_rate": 0.0}, duration=1.0)
    assert res.status == "diverged"
    assert np.abs(res.tau).max() > 10_000.0
    capped, _ = wrong_prior_run({"gamma": 0.0, "alpha": 0.0}, duration=1.0)
    assert capped.status == "ok"


# ------------------------------------------------------------------------------------------------
# Tracking on the MuJoCo plant


def last_period_rms_deg(res) -> np.ndarray:
    last = res.t >= res.t[-1] + 1e-3 - 1.0
    return np.degrees(np.sqrt(np.mean((res.qref[last] - res.q[last]) ** 2, axis=0)))


def test_ideal_case_tracks_within_one_degree():
    sc = load_scenario("paper", {**IDEAL, "duration": 5.0})
    res = simulate(sc, IAFC())
    assert res.status == "ok", res.message
    rms = last_period_rms_deg(res)
    assert np.all(rms < 1.0), rms
    m = compute_metrics(res, sc)
    np.testing.assert_allclose([m["t1"]["rms_error_deg_last_period"], m["t2"]["rms_error_deg_last_period"]], rms, rtol=1e-6)
    # the supervisor was a safety net of the initial transient only
    assert res.telemetry["supervisor"][res.t > 1.0].max() == 0.0


def period_rms_deg(res, k: int) -> np.ndarray:
    sel = (res.t >= k) & (res.t < k + 1)
    return np.degrees(np.sqrt(np.mean((res.qref[sel] - res.q[sel]) ** 2, axis=0)))


def test_learning_acts_within_a_run_on_paper():
    """Default gains: the error falls period after period (the disturbance is learnt); frozen, it does not."""
    sc = load_scenario("paper")
    res = simulate(sc, IAFC())
    assert res.status == "ok", res.message
    second, last = period_rms_deg(res, 1), period_rms_deg(res, 9)
    assert np.all(last < 0.25 * second), (second, last)
    frozen = simulate(sc, IAFC(gamma=0.0, alpha=0.0))
    assert frozen.status == "ok", frozen.message
    assert np.all(period_rms_deg(frozen, 9) > 5.0 * last)


_CONTINUOUS: list = []


def continuous_law():
    """benchmarks/iafc_continuous.py: plant and IAFC laws as one ODE (solve_ivp), written apart from update()."""
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "iafc_continuous.py"
    if not path.is_file():
        pytest.skip("benchmarks/ is not next to the tests (installed package without the checkout)")
    if not _CONTINUOUS:
        spec = importlib.util.spec_from_file_location("iafc_continuous", path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules.setdefault("iafc_continuous", mod)  # dataclasses look their module up there
        spec.loader.exec_module(mod)
        _CONTINUOUS.append(mod)
    return _CONTINUOUS[0]


def continuous_default_run():
    """The default IAFC's laws in continuous time on paper, 0.5 s (computed once: ~4 s)."""
    ic = continuous_law()
    if len(_CONTINUOUS) == 1:
        _CONTINUOUS.append(ic.continuous_run({}, 0.5))
    return _CONTINUOUS[1]


def peaks(t, tau, lo, hi):
    sel = (t >= lo - 1e-9) & (t < hi - 1e-9)
    return np.abs(tau[sel]).max(axis=0)


def test_startup_transient_on_paper_is_the_continuous_time_laws():
    """Regression for the start-up transient (paper, 0.5 s, default IAFC at 1 kHz): its peak torques in the
    first 0.2 s and after it are those of the same laws integrated in continuous time (within 10 % and 15 %;
    measured +1 / -4 % and -3 / -2 %), and so are the errors (RMS within 5 %, measured 3 / 1 %)."""
    cont = continuous_default_run()
    assert cont.status == "ok" and not cont.extra["norm_bound_ever_active"]
    res = simulate(load_scenario("paper", {"duration": 0.5}), IAFC())
    assert res.status == "ok", res.message
    ratio_early = peaks(res.t, res.tau_applied, 0.0, 0.2) / peaks(cont.t, cont.tau, 0.0, 0.2)
    ratio_late = peaks(res.t, res.tau_applied, 0.2, 0.5) / peaks(cont.t, cont.tau, 0.2, 0.5)
    assert np.all(np.abs(ratio_early - 1.0) < 0.10), ratio_early
    assert np.all(np.abs(ratio_late - 1.0) < 0.15), ratio_late
    rms = np.sqrt(np.mean((res.qref - res.q) ** 2, axis=0))
    rms_c = np.sqrt(np.mean((cont.qref - cont.q) ** 2, axis=0))
    np.testing.assert_allclose(rms, rms_c, rtol=0.05)


def test_sampled_controller_converges_to_the_continuous_time_laws():
    """The project's update() at a 20 us control period (the vector cap held at its 1 ms value) against the
    independent ODE through the start-up transient (supervisor, G_hat floor and both laws active): peak
    torques within 0.5 %, errors within 0.1 deg at every sample (measured 0.1 % and 0.02 deg; at 1 kHz they
    differ by 1-4 % and up to 1.2 deg)."""
    ic = continuous_law()
    cont = continuous_default_run()
    T = 0.12
    fine = ic.sampled_run({}, T, control_dt=2e-5, cap_dt=1e-3)
    assert fine.status == "ok", fine.extra
    np.testing.assert_allclose(peaks(fine.t, fine.tau, 0.0, T), peaks(cont.t, cont.tau, 0.0, T), rtol=0.005)
    err_c = np.stack([np.interp(fine.t, cont.t, (cont.qref - cont.q)[:, j]) for j in range(2)], axis=1)
    assert np.degrees(np.abs((fine.qref - fine.q) - err_c)).max() < 0.1


def test_cli_run_on_paper_ends_ok(tmp_path):
    out = tmp_path / "iafc_paper"
    code = main(["run", "--controller", "iafc", "--scenario", "paper", "--out", str(out), "--no-record"])
    assert code == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "ok"
    for j in ("t1", "t2"):
        assert metrics[j]["rms_error_deg_last_period"] < 1.0


# ------------------------------------------------------------------------------------------------
# Parameters, loading, contract, telemetry, cost


@pytest.mark.parametrize(
    "params, fragment",
    [
        ({"gama": 5.0}, "'gama'"),
        ({"prior": "expert"}, "'prior'"),
        ({"supervisor": "bang"}, "'supervisor'"),
        ({"gamma": -1.0}, "'gamma'"),
        ({"kp": 0.0}, "'kp'"),
        ({"V_bar": -1.0}, "'V_bar'"),
        ({"gains": "textbook"}, "'gains'"),
        ({"sets_f": [5.0, 0.0, 5.0, 5.0]}, "'sets_f'"),
    ],
)
def test_invalid_parameters_at_construction(params, fragment):
    with pytest.raises(ConfigError, match=fragment):
        IAFC(**params)


@pytest.mark.parametrize(
    "params, fragment",
    [
        ({"sets_f": [5.0, 5.0, 5.0]}, "'sets_f': expected 4 integers"),
        ({"sets_g": [1.0, 2.5]}, "'sets_g': expected integers"),
        ({"Q": [1.0, 2.0, 3.0]}, "'Q': expected 4"),
        ({"q_low": [0.0, 2.0]}, "q_low < q_high"),
        ({"kp": [1.0, 2.0, 3.0]}, "'kp'"),
        ({"M_g": 0.5}, "'g_floor', 'M_g'"),
    ],
)
def test_invalid_parameters_at_configure(params, fragment):
    c = IAFC(**params)
    with pytest.raises(ConfigError, match=fragment):
        c.configure(arm_info())


def test_paper_preset_and_overrides():
    assert IAFC(gains="paper").p["gamma"] == 5.0 and IAFC(gains="paper").p["alpha"] == 5.0
    c = IAFC(gains="paper", gamma=7.0)
    assert c.p["gamma"] == 7.0 and c.p["alpha"] == 5.0
    assert IAFC().p["gamma"] == 3.0e5 and IAFC().p["alpha"] == 5.0


def test_loads_by_name():
    cls, _origin = resolve("iafc")
    assert cls is IAFC and cls.name == "iafc"
    with pytest.raises(RegistryError, match="'gama'"):
        instantiate("iafc", {"gama": 1.0})


def test_passes_the_contract_kit():
    testing = pytest.importorskip("tt3000.runner.testing")
    testing.check_controller("iafc")
    testing.check_controller(IAFC, gains="paper")
    testing.check_controller(IAFC, prior="none")


def test_telemetry_keys_and_shapes():
    c = configured()
    q = np.array([0.5, 1.0])
    c.reset(0.0, JointState(q, np.zeros(2)))
    c.update(0.0, 1e-3, JointState(q, np.zeros(2)), Reference(np.zeros(2), np.zeros(2), np.zeros(2)))
    tel = c.telemetry()
    assert set(tel) == {"V_e", "supervisor", "tau_c", "tau_s", "phi_f_norm", "phi_g_norm", "cond_G_hat"}
    for k in ("V_e", "supervisor", "cond_G_hat"):
        assert isinstance(tel[k], float)
    for k in ("tau_c", "tau_s", "phi_f_norm", "phi_g_norm"):
        assert tel[k].shape == (2,)
    assert tel["supervisor"] == 1.0  # V_e(0) = 73.6 > V_bar = 2
    assert tel["V_e"] == pytest.approx(0.5 * 117.7778 * (0.25 + 1.0), rel=1e-5)


def test_certainty_equivalent_control_and_adaptive_laws_one_step():
    """One update against eqs. 3.6, 3.24 and 3.25 written out here (constraint sets inactive):
    s_i = X^T P B_i with P from the closed form, xi from the (R rules x m inputs) reference form,
    tau_c = G_hat^-1 [-F_hat + qdd_m + Kv E_dot + Kp E],
    phi_f,i <- phi_f,i - dt gamma_i s_i xi_f,  phi_g,ij <- phi_g,ij - dt alpha_i s_i tau_c,j xi_g."""
    c = configured(supervisor="off", gamma=[2.0e5, 1.0e5], alpha=[5.0, 3.0])
    q, qd = np.array([0.4, 0.9]), np.array([0.5, -0.3])
    c.reset(0.0, JointState(q, qd))
    phi_f0, phi_g0 = c.phi_f.copy(), c.phi_g.copy()
    ref = Reference(q + np.array([0.002, -0.001]), qd + np.array([0.01, 0.02]), np.array([1.0, -2.0]))
    dt = 1e-3
    tau = c.update(0.0, dt, JointState(q, qd), ref)
    P = analytic_P_block(500.0, 45.0, 2000.0, 1.0)
    e, ed = ref.q_m - q, ref.qd_m - qd
    s = P[0, 1] * e + P[1, 1] * ed
    xi_f = c.fz_f.basis_full(np.concatenate([q, qd]))
    xi_g = c.fz_g.basis_full(q)
    F_hat = phi_f0 @ xi_f
    G_hat = phi_g0 @ xi_g
    tau_c = np.linalg.solve(G_hat, -F_hat + ref.qdd_m + 45.0 * ed + 500.0 * e)
    np.testing.assert_allclose(tau, tau_c, rtol=1e-10)
    gamma, alpha = np.array([2.0e5, 1.0e5]), np.array([5.0, 3.0])
    np.testing.assert_allclose(c.phi_f, phi_f0 - dt * (gamma * s)[:, None] * xi_f[None, :], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(
        c.phi_g, phi_g0 - dt * (alpha * s)[:, None, None] * tau_c[None, :, None] * xi_g[None, None, :],
        rtol=1e-12, atol=1e-12)


def test_the_true_dynamics_do_not_depend_on_q1():
    """Why F_hat and G_hat have a single set on q1: with vertical axes, the plant's F = -M^-1 (h + friction)
    and G = M^-1 (MuJoCo, with and without payload) are the same at every q1."""
    plant = Plant(load_scenario("paper"))
    m, d = plant.model, plant.data
    rng = np.random.default_rng(11)
    for payload in (0.0, 2.0):
        plant.set_payload(payload)
        for _ in range(10):
            q2, qd = rng.uniform(-2.0, 2.0), rng.uniform(-4.0, 4.0, 2)
            out = []
            for q1 in (-2.0, 0.0, 1.3):
                d.qpos[:] = [q1, q2]
                d.qvel[:] = qd
                mujoco.mj_forward(m, d)
                M = np.zeros((2, 2))
                mujoco.mj_fullM(m, d, M)
                out.append(np.concatenate([np.linalg.inv(M).ravel(), np.linalg.solve(M, d.qfrc_bias)]))
            np.testing.assert_allclose(out[0], out[1], atol=1e-12)
            np.testing.assert_allclose(out[0], out[2], atol=1e-12)


# -- pinned for the mutation score (docs/mutation.md) ----------------------------------------

def message(exc_info) -> str:
    return str(exc_info.value)


def P_block(kp, kv, q1, q2):
    """A = [[0, 1], [-kp, -kv]], A^T P + P A = -diag(q1, q2) by hand (see tests/test_iafc.py)."""
    p12 = q1 / (2.0 * kp)
    p22 = (q2 + 2.0 * p12) / (2.0 * kv)
    return np.array([[kp * p22 + kv * p12, p12], [p12, p22]])


def step(c, q, qd, e, ed, qdd_m=(0.0, 0.0), dt=1e-3, reset=True):
    q, qd, e, ed = (np.asarray(x, dtype=float) for x in (q, qd, e, ed))
    st = JointState(q, qd)
    if reset:
        c.reset(0.0, st)
    tau = c.update(0.0, dt, st, Reference(q + e, qd + ed, np.asarray(qdd_m, dtype=float)))
    return tau, c.telemetry()


# -- helpers of the module ----------------------------------------------------------------------------


def test_lyapunov_P_per_joint_blocks():
    kp, kv = np.array([400.0, 900.0]), np.array([30.0, 60.0])
    P = lyapunov_P(kp, kv, np.diag([100.0, 2.0, 3000.0, 0.5]))
    np.testing.assert_allclose(P[:2, :2], P_block(400.0, 30.0, 100.0, 2.0), rtol=1e-10)
    np.testing.assert_allclose(P[2:, 2:], P_block(900.0, 60.0, 3000.0, 0.5), rtol=1e-10)
    np.testing.assert_array_equal(P, P.T)
    np.testing.assert_allclose(P[:2, 2:], 0.0, atol=1e-12)


def brute_force_armature(M, lam):
    """Least J1 + J2 >= 0 with lambda_min(M + diag(J1, J2)) >= lam at every point, by a scan over J1 and
    bisection on J2 (numpy's eigvalsh, nothing of the module)."""
    def ok(j1, j2):
        return np.linalg.eigvalsh(M + np.diag([j1, j2]))[:, 0].min() >= lam

    def least_j2(j1):
        lo, hi = 0.0, 10.0
        if ok(j1, 0.0):
            return 0.0
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if ok(j1, mid) else (mid, hi)
        return hi

    best = min((j1 + least_j2(j1), j1) for j1 in np.linspace(0.0, 0.3, 301) if ok(j1, 10.0))
    return best


def test_least_armature_on_both_joints_against_a_brute_force_search():
    """A model whose M11 also drops below the floor: both rotors need inertia (need1 > 0)."""
    q2 = np.linspace(-2.5, 2.5, 61)
    c = np.cos(q2)
    a1, a2, a3, a4 = 0.10, 0.05, 0.06, 0.03  # M11 = 0.1 + 0.12 cos q2 < 0.02 where cos q2 < -2/3
    M = np.stack([np.stack([a1 + 2 * a3 * c, a2 + a3 * c], -1), np.stack([a2 + a3 * c, np.full_like(c, a4)], -1)], -2)
    lam = 0.02
    j1, j2 = _least_armature(M, lam)
    assert j1 > 0.0 and j2 > 0.0
    assert np.linalg.eigvalsh(M + np.diag([j1, j2]))[:, 0].min() >= lam * (1 - 1e-12)
    total, j1_bf = brute_force_armature(M, lam)
    assert j1 + j2 == pytest.approx(total, abs=2e-3)  # the scan's step is 1e-3
    assert j1 == pytest.approx(j1_bf, abs=2e-3)


def test_least_armature_of_a_model_that_needs_none():
    M = np.tile(np.diag([1.0, 0.5]), (5, 1, 1))
    assert _least_armature(M, 0.02) == (0.0, pytest.approx(0.0, abs=1e-11))


def test_designer_model_grid_and_payload():
    nom = arm_info().nominal
    dm = DesignerModel(nom, 0.02, (-4.0, 1.0))
    assert dm.q2_grid.size == 361 and dm.q2_grid[0] == -math.pi and dm.q2_grid[-1] == 1.0
    dm2 = DesignerModel(nom, 0.02, (-1.0, 5.0))
    assert dm2.q2_grid[0] == -1.0 and dm2.q2_grid[-1] == math.pi
    loaded = nom.with_payload(2.0)
    want = loaded.mass_matrix(np.array([0.0, 0.7])) + np.diag([dm.J1, dm.J2])
    np.testing.assert_allclose(dm.mass_matrix(0.7, payload=2.0), want, rtol=1e-14)
    np.testing.assert_allclose(dm.G(np.array([0.7]), 2.0)[0], np.linalg.inv(want), rtol=1e-12)
    qd = np.array([[1.5, -0.5]])
    h_f = loaded.inverse_dynamics(np.array([0.0, 0.7]), qd[0], np.zeros(2))
    np.testing.assert_allclose(dm.F(0.7, qd, 2.0)[0], -np.linalg.solve(want, h_f), rtol=1e-12)
    np.testing.assert_allclose(dm.F_box(np.array([0.7]), qd, 2.0)[0, 0], -np.linalg.solve(want, h_f), rtol=1e-12)


def test_F_box_message_names_the_point():
    class Damped(type(arm_info().nominal)):
        def bias(self, q, qd):
            return super().bias(q, qd) + 0.3 * np.asarray(qd, dtype=float)

    nm = arm_info().nominal
    dm = DesignerModel(Damped(nm.a1, nm.a2, nm.a3, nm.a4, nm.friction, nm.link_lengths), 0.02, (0.5, 0.5))
    with pytest.raises(ConfigError) as e:
        dm.F_box(np.array([0.5]), np.array([[1.0, 0.0], [2.0, 1.0]]))
    msg = message(e)
    assert msg.startswith("IAFC: the nominal model's bias(q, qd) is not quadratic in qd (at q2 = 0.5 rad, qd = [2.0, 1.0]: ")
    assert msg.endswith("); the designer model needs rigid-body bias torques")


# -- configuration -----------------------------------------------------------------------------------


@pytest.mark.parametrize("params, want", [
    ({"sets_f": [1.0, 5.0, 5.0]}, "parameter 'sets_f': expected 4 integers (one per input), got 3"),
    ({"sets_g": [1.0, 2.5]}, "parameter 'sets_g': expected integers, got [1.0, 2.5]"),
    ({"Q": [1.0, 2.0, 3.0]}, "parameter 'Q': expected 4 diagonal entries (e1, e1_dot, e2, e2_dot), got 3"),
    ({"q_low": [0.0, 2.0]}, "parameters 'q_low', 'q_high': need q_low < q_high per joint, got [0.0, 2.0], [1.3, 1.8]"),
    ({"q_low": [1.3, -0.2]}, "parameters 'q_low', 'q_high': need q_low < q_high per joint, got [1.3, -0.2], [1.3, 1.8]"),
])
def test_configure_messages(params, want):
    with pytest.raises(ConfigError) as e:
        configured(**params)
    assert message(e) == want


def test_configure_g_floor_message():
    with pytest.raises(ConfigError) as e:
        configured(g_floor=1.0, M_g=2.0)
    assert message(e) == ("parameters 'g_floor', 'M_g': the floor g_floor = 1 needs M_g > g_floor sqrt(n R_g) = "
                          f"{math.sqrt(14):g}, got M_g = 2")
    with pytest.raises(ConfigError):  # the boundary itself is refused (>=)
        configured(g_floor=1.0, M_g=math.sqrt(14))
    c = configured(g_floor=1.0, M_g=math.sqrt(14) * 1.001, gamma=0.0, alpha=0.0)
    assert c.g_floor == 1.0 and c.M_g == pytest.approx(math.sqrt(14) * 1.001)


def test_configure_needs_two_joints():
    arm = arm_info()
    three = dataclasses.replace(arm, joint_names=("a", "b", "c"))
    with pytest.raises(ConfigError) as e:
        IAFC().configure(three)
    assert message(e) == "IAFC: written for the two-link arm of eq. 4.2 (n = 2), got n = 3"


def test_explicit_bounds_and_floor_replace_the_defaults():
    c = configured(M_f=1234.0, M_g=77.0, g_floor=0.5)
    assert (c.M_f, c.M_g, c.g_floor) == (1234.0, 77.0, 0.5)
    assert np.all(np.linalg.norm(c.phi_f_init, axis=1) <= 1234.0)
    for l in range(c.fz_g.n_rules):
        assert np.linalg.eigvalsh(0.5 * (c.phi_g_init[:, :, l] + c.phi_g_init[:, :, l].T))[0] >= 0.5
    np.testing.assert_array_equal(c._anchor[:, :, 0], 0.5 * np.eye(2))


def test_grid_of_the_fuzzy_systems_from_the_parameters():
    c = configured(sets_f=[1, 3, 4, 2], sets_g=[2, 5], q_low=[-0.1, 0.2], q_high=[1.0, 1.5], qd_span=[3.0, 4.0],
                   width=0.8)
    assert c.fz_f.sets == (1, 3, 4, 2) and c.fz_g.sets == (2, 5)
    np.testing.assert_array_equal(c.fz_f.lows, [-0.1, 0.2, -3.0, -4.0])
    np.testing.assert_array_equal(c.fz_f.highs, [1.0, 1.5, 3.0, 4.0])
    np.testing.assert_array_equal(c.fz_g.lows, [-0.1, 0.2])
    np.testing.assert_array_equal(c.fz_g.highs, [1.0, 1.5])
    assert c.fz_f.width == 0.8 and c.fz_g.width == 0.8
    assert c.phi_f.shape == (2, 24) and c.phi_g.shape == (2, 2, 10)
    # P of the given gains and Q
    d = configured(kp=[400.0, 900.0], kv=[30.0, 60.0], Q=[100.0, 2.0, 3000.0, 0.5])
    np.testing.assert_allclose(d.P[2:, 2:], P_block(900.0, 60.0, 3000.0, 0.5), rtol=1e-10)
    assert d.p_vv == pytest.approx(max(P_block(400.0, 30.0, 100.0, 2.0)[1, 1], P_block(900.0, 60.0, 3000.0, 0.5)[1, 1]))
    np.testing.assert_allclose(d.PB, d.P[:, [1, 3]])


def test_bounds_scale_with_the_margin():
    a, b = configured(bound_margin=0.5), configured(bound_margin=1.0)
    assert b.G_u / a.G_u == pytest.approx(2.0 / 1.5)
    assert a.G_l / b.G_l == pytest.approx(2.0 / 1.5)
    assert b.F_u / a.F_u == pytest.approx(2.0 / 1.5)


def test_reset_before_configure_and_non_finite_state():
    with pytest.raises(ControllerError) as e:
        IAFC().reset(0.0, JointState([0.0, 0.0], [0.0, 0.0]))
    assert message(e) == "IAFC.reset: call configure(arm) first"
    c = configured()
    c.reset(0.0, JointState([0.0, 0.0], [0.0, 0.0]))
    for q, qd in (([math.nan, 0.0], [0.0, 0.0]), ([0.0, math.inf], [0.0, 0.0]), ([0.0, 0.0], [-math.inf, 0.0]),
                  ([0.0, 0.0], [0.0, math.nan])):
        with pytest.raises(ControllerError) as e:
            c.update(1.25, 1e-3, JointState(q, qd), Reference([0.0, 0.0], [0.0, 0.0], [0.0, 0.0]))
        assert message(e) == f"IAFC: non-finite joint state q = {q}, qd = {qd} at t = 1.2500 s"


# -- the supervisor's threshold and s = 0 -----------------------------------------------------------------


def test_supervisor_is_off_at_V_e_equal_to_V_bar():
    """A.3: I* = 1 iff V_e > V_bar; at V_bar equal to the (controller's own) V_e it stays off."""
    q, qd, e, ed = (0.3, 0.9), (0.4, -0.2), (0.05, -0.03), (0.4, 0.2)
    _, tel = step(configured(gamma=0.0, alpha=0.0), q, qd, e, ed)
    V = tel["V_e"]
    for form in ("vector", "sign"):
        _, tel = step(configured(supervisor=form, V_bar=V, gamma=0.0, alpha=0.0), q, qd, e, ed)
        assert tel["V_e"] == V and tel["supervisor"] == 0.0 and np.all(tel["tau_s"] == 0.0)


def test_vector_supervisor_does_not_push_at_s_zero():
    """s = X^T P B = 0 with E != 0 (E_dot = -p12/p22 E): V_e > V_bar = 0, I* = 1, but s / |s| is undefined:
    the vector form adds nothing; the printed sign form pushes +kappa on both joints."""
    c = configured(V_bar=0.0, gamma=0.0, alpha=0.0)
    P = c.P  # s = p12 e + p22 e_dot exactly zero in floating point: search the float next to the root
    e, ed = np.array([0.01, -0.02]), np.zeros(2)
    for i in range(2):
        x = -P[2 * i, 2 * i + 1] * e[i] / P[2 * i + 1, 2 * i + 1]
        for _ in range(200):
            if P[2 * i, 2 * i + 1] * e[i] + P[2 * i + 1, 2 * i + 1] * x == 0.0:
                break
            x = np.nextafter(x, math.inf)
        ed[i] = x
    assert np.all(P[[0, 2], [1, 3]] * e + P[[1, 3], [1, 3]] * ed == 0.0)
    q, qd = (0.0, 0.0), (0.0, 0.0)  # q_m = e, qd_m = e_dot exactly
    tau, tel = step(c, q, qd, e, ed)
    assert tel["supervisor"] == 1.0 and tel["V_e"] > 0.0
    assert np.all(tel["tau_s"] == 0.0)
    np.testing.assert_array_equal(tau, tel["tau_c"])
    _, tel = step(configured(V_bar=0.0, supervisor="sign", gamma=0.0, alpha=0.0), q, qd, e, ed)
    assert tel["tau_s"][0] == tel["tau_s"][1] > 0.0


def test_uncapped_vector_supervisor_is_the_bound_of_A3_along_s():
    """supervisor_rate = 0 removes the cap: tau_s = kappa s / |s| with A.3's kappa (recomputed here)."""
    q, qd = np.array([0.3, 0.9]), np.array([0.4, -0.2])
    e, ed = np.array([0.05, -0.03]), np.array([0.4, 0.2])
    c = configured(supervisor_rate=0.0, V_bar=0.0, gamma=0.0, alpha=0.0)
    _, tel = step(c, q, qd, e, ed)
    P = P_block(500.0, 45.0, 2000.0, 1.0)
    s = P[0, 1] * e + P[1, 1] * ed
    F_hat = c.phi_f @ c.fz_f.basis_full(np.concatenate([q, qd]))
    G_hat = c.phi_g @ c.fz_g.basis_full(q)
    tc = np.linalg.solve(G_hat, -F_hat + 45.0 * ed + 500.0 * e)
    kappa = (np.linalg.norm(F_hat) + c.F_u + np.linalg.norm(G_hat @ tc) + c.G_u * np.linalg.norm(tc)) / c.G_l
    np.testing.assert_allclose(tel["tau_s"], kappa * s / np.linalg.norm(s), rtol=1e-10)
    # a zero period cannot cap either (no division by dt): the same push
    _, tel0 = step(configured(V_bar=0.0, gamma=0.0, alpha=0.0), q, qd, e, ed, dt=0.0)
    np.testing.assert_allclose(tel0["tau_s"], tel["tau_s"], rtol=1e-12)
    # and with the default rate the cap is rate |s| / (dt G^u max p_vv)
    c2 = configured(V_bar=0.0, gamma=0.0, alpha=0.0, supervisor_rate=0.5)
    _, tel2 = step(c2, q, qd, e, ed, dt=2e-3)
    cap = 0.5 * np.linalg.norm(s) / (2e-3 * c2.G_u * P[1, 1])
    np.testing.assert_allclose(tel2["tau_s"], min(kappa, cap) * s / np.linalg.norm(s), rtol=1e-10)


# -- torque limit, zero period --------------------------------------------------------------------------


def test_torque_limit_clips_the_output():
    arm = dataclasses.replace(arm_info(), torque_limit=np.array([5.0, np.inf]))
    q, qd, e, ed = (0.3, 0.9), (0.4, -0.2), (0.05, -0.03), (0.4, 0.2)
    free, tel_free = step(configured(), q, qd, e, ed)
    lim, tel = step(configured(arm=arm), q, qd, e, ed)
    assert abs(free[0]) > 5.0
    assert lim[0] == math.copysign(5.0, free[0]) and lim[1] == free[1]
    np.testing.assert_array_equal(tel["tau_c"], tel_free["tau_c"])  # telemetry is before the limit


def test_a_zero_period_does_not_learn():
    c = configured()
    phi_f, phi_g = c.phi_f.copy(), c.phi_g.copy()
    step(c, (0.3, 0.9), (0.4, -0.2), (0.05, -0.03), (0.4, 0.2), dt=0.0)
    np.testing.assert_array_equal(c.phi_f, phi_f)
    np.testing.assert_array_equal(c.phi_g, phi_g)


def test_reset_restores_the_initial_consequents():
    c = configured(gamma=1e7, alpha=50.0)
    first = [step(c, (0.3, 0.9), (0.4, -0.2), (0.05, -0.03), (0.4, 0.2), reset=(k == 0))[0] for k in range(5)]
    assert not np.array_equal(c.phi_f, c.phi_f_init)
    again = [step(c, (0.3, 0.9), (0.4, -0.2), (0.05, -0.03), (0.4, 0.2), reset=(k == 0))[0] for k in range(5)]
    np.testing.assert_array_equal(np.array(first), np.array(again))
    c.reset(0.0, JointState([0.0, 0.0], [0.0, 0.0]))
    np.testing.assert_array_equal(c.phi_f, c.phi_f_init)
    np.testing.assert_array_equal(c.phi_g, c.phi_g_init)
    tel = c.telemetry()
    assert tel["V_e"] == 0.0 and tel["supervisor"] == 0.0 and tel["cond_G_hat"] == 1.0
    np.testing.assert_allclose(tel["phi_f_norm"], np.linalg.norm(c.phi_f, axis=1), rtol=1e-12)
    np.testing.assert_allclose(tel["phi_g_norm"], np.linalg.norm(c.phi_g.reshape(2, -1), axis=1), rtol=1e-12)
    np.testing.assert_array_equal(tel["tau_c"], [0.0, 0.0])
    np.testing.assert_array_equal(tel["tau_s"], [0.0, 0.0])


# -- the tracked norms and the learning laws over many steps ------------------------------------------------


def test_tracked_norms_and_G_hat_over_a_drive():
    """Every step: |phi_f,i|, |phi_g,i| in the telemetry against numpy's norms of the consequents, cond_G_hat
    against numpy's condition number, F_hat / G_hat against the reference basis; the laws (3.24, 3.25)."""
    c = configured(gamma=[3e6, 1e6], alpha=[20.0, 10.0], supervisor="off")
    rng = np.random.default_rng(21)
    c.reset(0.0, JointState([0.0, 0.0], [0.0, 0.0]))
    P = P_block(500.0, 45.0, 2000.0, 1.0)
    for k in range(300):
        q = rng.uniform([-0.2, -0.2], [1.3, 1.8])
        qd = rng.uniform(-4.0, 4.0, 2)
        e, ed = rng.normal(0.0, 0.02, 2), rng.normal(0.0, 0.2, 2)
        ref = Reference(q + e, qd + ed, rng.normal(0.0, 5.0, 2))
        xi_f = c.fz_f.basis_full(np.concatenate([q, qd]))
        xi_g = c.fz_g.basis_full(q)
        F0, G0 = c.phi_f @ xi_f, c.phi_g @ xi_g
        np.testing.assert_allclose(c.F_hat(q, qd), F0, rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(c.G_hat(q), G0, rtol=1e-10)
        phi_f0, phi_g0 = c.phi_f.copy(), c.phi_g.copy()
        tau = c.update(k * 1e-3, 1e-3, JointState(q, qd), ref)
        tel = c.telemetry()
        tc = np.linalg.solve(G0, -F0 + ref.qdd_m + 45.0 * ed + 500.0 * e)
        np.testing.assert_allclose(tau, tc, rtol=1e-9, atol=1e-9)
        assert tel["cond_G_hat"] == pytest.approx(np.linalg.cond(G0), rel=1e-9)
        s = P[0, 1] * e + P[1, 1] * ed
        want_f = phi_f0 - 1e-3 * (np.array([3e6, 1e6]) * s)[:, None] * xi_f[None, :]
        want_g = phi_g0 - 1e-3 * (np.array([20.0, 10.0]) * s)[:, None, None] * tc[None, :, None] * xi_g[None, None, :]
        if np.all(np.linalg.norm(want_f, axis=1) < c.M_f):
            np.testing.assert_allclose(c.phi_f, want_f, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(tel["phi_f_norm"], np.linalg.norm(c.phi_f, axis=1), rtol=1e-9)
        np.testing.assert_allclose(tel["phi_g_norm"], np.linalg.norm(c.phi_g.reshape(2, -1), axis=1), rtol=1e-9)
        S = 0.5 * (want_g + want_g.transpose(1, 0, 2))
        if np.linalg.eigvalsh(np.moveaxis(S, -1, 0))[:, 0].min() > c.g_floor:
            np.testing.assert_allclose(c.phi_g, want_g, rtol=1e-12, atol=1e-12)


def test_designer_model_defaults_to_no_payload():
    dm = configured().model
    nom = arm_info().nominal
    want = nom.mass_matrix(np.array([0.0, 0.7])) + np.diag([dm.J1, dm.J2])
    np.testing.assert_allclose(dm.mass_matrix(0.7), want, rtol=1e-14)
    np.testing.assert_allclose(dm.G(np.array([0.7]))[0], np.linalg.inv(want), rtol=1e-12)
    np.testing.assert_allclose(dm.mass_matrices(np.array([0.7]))[0], want, rtol=1e-14)


def test_torque_limit_clips_both_signs():
    arm = dataclasses.replace(arm_info(), torque_limit=np.array([3.0, 3.0]))
    for e in ((0.05, -0.03), (-0.05, 0.03)):
        free, _ = step(configured(), (0.3, 0.9), (0.4, -0.2), e, (0.4 * np.sign(e[0]), -0.2))
        lim, _ = step(configured(arm=arm), (0.3, 0.9), (0.4, -0.2), e, (0.4 * np.sign(e[0]), -0.2))
        assert np.all(np.abs(free) > 3.0)
        np.testing.assert_array_equal(lim, np.copysign(3.0, free))


def test_every_input_of_the_fuzzy_systems_is_read():
    """With sets on q1 as well (the default has one: the plant does not depend on q1), the update reads
    q1 into both systems: tau_c against F_hat and G_hat from the reference basis at the measured state."""
    c = configured(sets_f=[3, 3, 3, 3], sets_g=[3, 5], supervisor="off", gamma=0.0, alpha=0.0)
    rng = np.random.default_rng(31)
    c.reset(0.0, JointState([0.0, 0.0], [0.0, 0.0]))
    # a prior that depends on q1, so that reading q1 wrongly changes the torque
    c.phi_f[:] = rng.normal(0.0, 50.0, c.phi_f.shape)
    c.phi_g[:] = c.phi_g + 0.1 * np.abs(rng.normal(0.0, 1.0, c.phi_g.shape)) * np.eye(2)[:, :, None]
    c._sync()
    for _ in range(5):
        q, qd = rng.uniform([-0.2, -0.2], [1.3, 1.8]), rng.uniform(-4.0, 4.0, 2)
        e, ed = rng.normal(0.0, 0.02, 2), rng.normal(0.0, 0.2, 2)
        ref = Reference(q + e, qd + ed, np.zeros(2))
        F = c.phi_f @ c.fz_f.basis_full(np.concatenate([q, qd]))
        G = c.phi_g @ c.fz_g.basis_full(q)
        tau = c.update(0.0, 1e-3, JointState(q, qd), ref)
        np.testing.assert_allclose(tau, np.linalg.solve(G, -F + 45.0 * (ref.qd_m - qd) + 500.0 * (ref.q_m - q)),
                                   rtol=1e-9, atol=1e-9)


# -- added after the first full mutation run (docs/mutation.md) ---------------------------------------


def test_printed_sign_supervisor_pushes_each_joint_by_the_sign_of_its_own_s():
    """supervisor = "sign" (A.3 as printed): tau_s,i = sgn(s_i) kappa, the same kappa on both joints, with
    s = B^T P X from a Lyapunov solve written here; e of opposite signs gives pushes of opposite signs."""
    kp, kv = 500.0, 45.0
    c = configured(kp=kp, kv=kv, supervisor="sign", V_bar=0.0)
    e, ed = np.array([-0.1, 0.08]), np.array([0.0, 0.0])
    P = P_block(kp, kv, 2000.0, 1.0)
    s = np.array([P[1] @ [e[0], ed[0]], P[1] @ [e[1], ed[1]]])
    assert s[0] < 0.0 < s[1]
    _, tel = step(c, [0.3, 0.9], [0.0, 0.0], e, ed)
    ts = tel["tau_s"]
    assert tel["supervisor"] == 1.0 and abs(ts[0]) > 0.0
    assert abs(ts[0]) == abs(ts[1])
    np.testing.assert_array_equal(np.sign(ts), np.sign(s))


def test_the_supervisor_bounds_are_the_designer_models_extremes_over_its_grid():
    """F^u, G^u and G_l against the designer model evaluated point by point (DesignerModel.F and
    mass_matrix, not the vectorised F_box and mass_matrices the controller uses): the extremes over
    its q2 grid, both payloads (none and the rated one) and the 9 x 9 velocity grid of +-qd_max,
    times the margin (1 + bound_margin).  The arm's velocity limits are made unequal, so that the two
    axes of the grid are told apart."""
    arm = dataclasses.replace(arm_info(), qd_max=np.array([6.0, 4.5]))
    c = configured(arm)
    mdl, margin = c.model, 1.0 + c.p["bound_margin"]
    v = np.linspace(-1.0, 1.0, 9)
    box = np.array([(a * arm.qd_max[0], b * arm.qd_max[1]) for a in v for b in v])
    f_hi, g_hi, g_lo = 0.0, 0.0, math.inf
    q2s = np.repeat(mdl.q2_grid, len(box))
    qds = np.tile(box, (len(mdl.q2_grid), 1))
    for payload in (0.0, float(arm.payload_rating)):
        for q2 in mdl.q2_grid:
            lam = np.linalg.eigvalsh(mdl.mass_matrix(float(q2), payload))
            g_hi, g_lo = max(g_hi, 1.0 / lam[0]), min(g_lo, 1.0 / lam[1])
        f_hi = max(f_hi, float(np.linalg.norm(mdl.F(q2s, qds, payload), axis=1).max()))
    assert arm.payload_rating > 0.0
    assert c.G_u == pytest.approx(margin * g_hi, rel=1e-12)
    assert c.G_l == pytest.approx(g_lo / margin, rel=1e-12)
    assert c.F_u == pytest.approx(margin * f_hi, rel=1e-9)
