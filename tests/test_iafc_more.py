"""The IAFC (controllers/iafc.py): what tests/test_iafc.py leaves open, each against a computation written
out here.  Exact messages; the supervisor's threshold at V_e = V_bar exactly and at s = 0; the torque
limit; a zero period (no learning); the tracked norms against numpy; the designer model's armature on
both joints.  Written for the mutation run (docs/mutation.md).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from tt3000.controllers.base import ConfigError, ControllerError, JointState, Reference
from tt3000.controllers.iafc import IAFC, DesignerModel, _eig2, _least_armature, lyapunov_P
from tt3000.runner.config.scenario import load_scenario
from tt3000.runner.sim.plant import Plant

_ARM = []


def arm_info():
    if not _ARM:
        _ARM.append(Plant(load_scenario("paper")).arm_info())
    return _ARM[0]


def configured(arm=None, **params) -> IAFC:
    c = IAFC(**params)
    c.configure(arm or arm_info())
    return c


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


def test_eig2_against_numpy():
    rng = np.random.default_rng(1)
    a, b, d = rng.normal(size=(3, 50))
    lo, hi = _eig2(a, b, d)
    w = np.linalg.eigvalsh(np.stack([np.stack([a, b], -1), np.stack([b, d], -1)], -2))
    np.testing.assert_allclose(lo, w[:, 0], atol=1e-12)
    np.testing.assert_allclose(hi, w[:, 1], atol=1e-12)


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
