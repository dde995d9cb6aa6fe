"""Slotine and Li's controller (controllers/slotine_li.py): what tests/test_slotine_li.py leaves open, each
against a computation written out here.  Exact messages, the per-parameter gains, a change of the
control period, explicit bounds replacing one side of the box, the bound counter, the mass matrix of a
parameter vector.  Written for the mutation run (docs/mutation.md)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from tt3000.controllers.base import ArmInfo, ConfigError, FrictionLaw, JointState, NominalModel, Reference
from tt3000.controllers.slotine_li import N_PARAMS, PARAM_NAMES, SlotineLi, mass_matrix, regressor

FR = FrictionLaw(fv_minus=[11.5, 7.9], fv_plus=[10.9, 8.6], fc_minus=[-7.3, -4.3], fc_plus=[8.1, 4.2])
NOM = NominalModel(a1=0.653, a2=0.204, a3=0.335, a4=0.25, friction=FR, link_lengths=(0.35, 0.30))
ARM = ArmInfo(("t1", "t2"), 1e-3, np.full(2, np.inf), np.radians([[-150.0, 150.0], [-145.0, 145.0]]),
              np.full(2, 2 * math.pi), NOM, 2.0)
A_NOM = np.array([0.653, 0.204, 0.335, 0.25, 10.9, 11.5, 8.1, -7.3, 8.6, 7.9, 4.2, -4.3])


def configured(**params) -> SlotineLi:
    c = SlotineLi(**params)
    c.configure(ARM)
    return c


def message(exc_info) -> str:
    return str(exc_info.value)


def law(c, state, ref, a, dt, gamma, lam, kd):
    """One step of the law written out: s, the regressor at the reference velocity, a_hat, tau."""
    e, ed = state.q - ref.q_m, state.qd - ref.qd_m
    s = ed + lam * e
    Y = regressor(state.q, state.qd, ref.qd_m - lam * e, ref.qdd_m - lam * ed)
    a = a - dt * gamma * (Y.T @ s)
    return Y @ a - kd * s, a, s


def test_nominal_vector_and_mass_matrix():
    c = configured()
    np.testing.assert_array_equal(c.a0, A_NOM)
    assert N_PARAMS == 12 and len(PARAM_NAMES) == 12
    for q2 in (-1.0, 0.0, 0.7):
        np.testing.assert_allclose(mass_matrix(A_NOM, q2), NOM.mass_matrix(np.array([0.0, q2])), rtol=1e-15)


def test_per_parameter_gains_and_a_change_of_period():
    """gamma_inertia with four values, per-joint viscous / Coulomb gains, lam and kd per joint; dt changes
    from one update to the next (the cached dt Gamma must follow)."""
    gi, gv, gc = (1.0, 2.0, 3.0, 4.0), (30.0, 40.0), (5.0, 6.0)
    lam, kd = np.array([15.0, 25.0]), np.array([7.0, 3.0])
    c = configured(gamma_inertia=list(gi), gamma_viscous=list(gv), gamma_coulomb=list(gc), lam=list(lam),
                   kd=list(kd), projection="none")
    gamma = np.array([*gi, 30.0, 30.0, 5.0, 5.0, 40.0, 40.0, 6.0, 6.0])
    np.testing.assert_array_equal(c.gamma, gamma)
    rng = np.random.default_rng(8)
    a = A_NOM.copy()
    c.reset(0.0, JointState([0.0, 0.3], [0.0, 0.0]))
    for k, dt in enumerate((1e-3, 1e-3, 2e-3, 5e-4, 2e-3)):
        q, qd = rng.uniform(-1, 1, 2), rng.uniform(-2, 2, 2)
        st = JointState(q, qd)
        ref = Reference(q + rng.normal(0, 0.05, 2), qd + rng.normal(0, 0.5, 2), rng.uniform(-10, 10, 2))
        want, a, s = law(c, st, ref, a, dt, gamma, lam, kd)
        np.testing.assert_allclose(c.update(k * 1e-3, dt, st, ref), want, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(c.a_hat, a, rtol=1e-12, atol=1e-12)
    tel = c.telemetry()
    assert "a_hat_on_bound" not in tel  # no box, no counter
    assert set(tel) == {f"a_hat/{n}" for n in PARAM_NAMES} | {"s", "V"}


def test_scalar_gamma_inertia_is_used_for_all_four():
    c = configured(gamma_inertia=2.5)
    np.testing.assert_array_equal(c.gamma[:4], [2.5] * 4)
    np.testing.assert_array_equal(c.gamma[4:], [30.0, 30.0, 10.0, 10.0] * 2)


def test_zero_initial_estimate_with_a_box_that_holds_it():
    c = configured(a0="zero", friction_box=1.0)
    np.testing.assert_array_equal(c.a_hat, np.zeros(12))
    np.testing.assert_allclose(c.a_high[4:], np.abs(A_NOM[4:]))


def test_explicit_bounds_replace_one_side_of_the_box():
    hi = list(A_NOM + 1.0)
    c = configured(a_high=hi)
    np.testing.assert_array_equal(c.a_high, hi)
    d = configured()
    np.testing.assert_array_equal(c.a_low, d.a_low)  # the other side stays the box's
    lo = list(A_NOM - 1.0)
    e = configured(a_low=lo)
    np.testing.assert_array_equal(e.a_low, lo)
    np.testing.assert_array_equal(e.a_high, d.a_high)


def test_box_factors():
    c = configured(inertia_box=[0.5, 2.0], friction_box=2.0)
    loaded = NOM.with_payload(2.0)
    b_nom = np.array([NOM.a1, NOM.a2, NOM.a3, NOM.a4])
    b_load = np.array([loaded.a1, loaded.a2, loaded.a3, loaded.a4])
    np.testing.assert_allclose(c.a_low[:4], 0.5 * b_nom)
    np.testing.assert_allclose(c.a_high[:4], 2.0 * b_load)
    np.testing.assert_allclose(c.a_high[4:], 2.0 * np.abs(A_NOM[4:]))
    np.testing.assert_allclose(c.a_low[4:], -2.0 * np.abs(A_NOM[4:]))
    same = configured(inertia_box=[1.0, 1.0])  # low = high is allowed
    assert same.a_low[0] == NOM.a1


def test_bound_counter_counts_parameters_on_either_side():
    """a_low = a_high = a0 for the friction parameters: all eight sit on both bounds; the inertia ones are free."""
    lo = list(A_NOM[:4] - 1.0) + list(A_NOM[4:])
    hi = list(A_NOM[:4] + 1.0) + list(A_NOM[4:])
    c = configured(a_low=lo, a_high=hi)
    st = JointState([0.1, 0.4], [0.5, -0.5])
    c.reset(0.0, st)
    c.update(0.0, 1e-3, st, Reference([0.12, 0.38], [0.4, -0.3], [1.0, 2.0]))
    assert c.telemetry()["a_hat_on_bound"] == 8.0
    np.testing.assert_array_equal(c.a_hat[4:], A_NOM[4:])
    lo2 = list(A_NOM - 1.0)
    lo2[7] = A_NOM[7]  # only fc_minus_t1 on its lower bound, nothing on an upper one
    d = configured(a_low=lo2, a_high=list(A_NOM + 1.0), gamma_coulomb=0.0)
    d.reset(0.0, st)
    d.update(0.0, 1e-3, st, Reference([0.12, 0.38], [0.4, -0.3], [1.0, 2.0]))
    assert d.telemetry()["a_hat_on_bound"] == 1.0


def test_telemetry_V_and_s_from_the_last_update():
    c = configured(projection="none")
    st = JointState([0.2, 0.7], [0.3, -0.1])
    ref = Reference([0.25, 0.6], [0.1, 0.2], [0.0, 0.0])
    c.reset(0.0, st)
    c.update(0.0, 1e-3, st, ref)
    tel = c.telemetry()
    s = (st.qd - ref.qd_m) + 20.0 * (st.q - ref.q_m)
    np.testing.assert_allclose(tel["s"], s, rtol=1e-12)
    a = np.array([tel[f"a_hat/{n}"] for n in PARAM_NAMES])
    assert tel["V"] == pytest.approx(0.5 * s @ mass_matrix(a, 0.7) @ s, rel=1e-12)
    c.reset(0.0, st)
    tel = c.telemetry()
    np.testing.assert_array_equal(tel["s"], [0.0, 0.0])
    assert tel["V"] == 0.0
    np.testing.assert_array_equal([tel[f"a_hat/{n}"] for n in PARAM_NAMES], A_NOM)


@pytest.mark.parametrize("params, want", [
    ({"gamma_inertia": [1.0, 2.0]}, "parameter 'gamma_inertia': expected one number or four (b1..b4), got 2"),
    ({"inertia_box": [2.0, 1.0]}, "parameter 'inertia_box': expected two factors (low, high) with low <= high, got [2.0, 1.0]"),
    ({"inertia_box": [0.0, 1.0, 2.0]}, "parameter 'inertia_box': expected two factors (low, high) with low <= high, got [0.0, 1.0, 2.0]"),
    ({"a_low": [0.0] * 12, "projection": "none"}, "parameter 'a_low': bounds need projection = 'box' (it is 'none')"),
    ({"a_high": [0.0] * 11}, f"parameter 'a_high': expected 12 numbers ({', '.join(PARAM_NAMES)}), got 11"),
])
def test_constructor_messages(params, want):
    with pytest.raises(ConfigError) as e:
        SlotineLi(**params)
    assert message(e) == want


def test_configure_messages():
    with pytest.raises(ConfigError) as e:
        SlotineLi().configure(dataclasses.replace(ARM, joint_names=("a", "b", "c")))
    assert message(e) == "SlotineLi: the regressor is for the two-link TT-3000 (2 joints), got 3"
    with pytest.raises(ConfigError) as e:
        configured(a_low=list(A_NOM + 10.0), a_high=list(A_NOM + 20.0))
    assert message(e) == ("projection box: the initial estimate (a0 = 'nominal') lies outside the bounds for "
                          f"{', '.join(PARAM_NAMES)}; widen the bounds or change 'a0'")
    lo = list(A_NOM - 1.0)
    lo[0] = 100.0
    with pytest.raises(ConfigError) as e:
        configured(a_low=lo, a_high=list(A_NOM + 1.0))
    assert message(e) == "parameters 'a_low', 'a_high': lower bound above upper bound for b1"
    with pytest.raises(ConfigError) as e:  # the initial estimate above the upper side alone
        configured(a_high=list(A_NOM - 0.01))
    assert message(e).endswith(f"outside the bounds for {', '.join(PARAM_NAMES)}; widen the bounds or change 'a0'")


def test_regressor_at_rest_has_no_friction_columns():
    """At qd_i = 0 eq. 4.2's friction is undefined and the law gives 0 (FrictionLaw.torque): every friction
    column of that joint is zero, whichever direction."""
    for qd in ([0.0, 0.5], [0.0, -0.5], [0.7, 0.0], [-0.7, 0.0], [0.0, 0.0]):
        qd = np.array(qd)
        Y = regressor(np.array([0.1, 0.4]), qd, np.array([0.3, -0.2]), np.array([1.0, 2.0]))
        np.testing.assert_allclose(Y[:, 4:] @ A_NOM[4:], FR.torque(qd), rtol=1e-14, atol=0)
        for j in range(2):
            if qd[j] == 0.0:
                assert np.all(Y[j, 4 + 4 * j: 8 + 4 * j] == 0.0)


def test_five_inertia_gains_are_refused_and_the_arm_is_kept():
    with pytest.raises(ConfigError) as e:
        SlotineLi(gamma_inertia=[1.0, 2.0, 3.0, 4.0, 5.0])
    assert message(e) == "parameter 'gamma_inertia': expected one number or four (b1..b4), got 5"
    c = configured()
    assert c.arm is ARM


def test_without_projection_the_bounds_are_infinite():
    c = configured(projection="none")
    assert np.all(c.a_low == -np.inf) and np.all(c.a_high == np.inf)
    assert c.a_low.dtype == np.float64 and c.a_high.dtype == np.float64
