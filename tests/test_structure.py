"""Model structure of the structured controllers (Slotine-Li's ``regressor``, computed torque's ``structure``).

For each structure the regressor's columns times a parameter vector assembled here by name equal the
model torque written out by hand (eq. 4.2's rigid body with the Christoffel C, plus the structure's
friction law); the controllers use that regressor and that law; the default stays the exact one.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tt3000 import models
from tt3000.controllers.base import ArmInfo, ConfigError, FrictionLaw, JointState, NominalModel, Reference
from tt3000.controllers.computed_torque import ComputedTorque
from tt3000.controllers.slotine_li import REGRESSOR_PARAMS, SlotineLi, regressor
from tt3000.controllers.structure import friction_torque, symmetric_coefficients

B = {"b1": 0.653, "b2": 0.204, "b3": 0.335, "b4": 0.241}  # b4 != b2, so a swapped column shows
TABLE = {j: models.EQ42_FRICTION[j] for j in models.JOINTS}  # (fv-, fv+, fc-, fc+) per joint


def arm() -> ArmInfo:
    fr = np.array([TABLE[j] for j in models.JOINTS])
    nominal = NominalModel(a1=B["b1"], a2=B["b2"], a3=B["b3"], a4=B["b4"],
                           friction=FrictionLaw(fr[:, 0], fr[:, 1], fr[:, 2], fr[:, 3]), link_lengths=(0.35, 0.30))
    return ArmInfo(joint_names=models.JOINTS, control_dt=1e-3, torque_limit=np.full(2, np.inf),
                   q_range=np.radians([[-150.0, 150.0], [-145.0, 145.0]]), qd_max=np.full(2, 2 * math.pi),
                   nominal=nominal, payload_rating=2.0)


def by_name(structure: str) -> dict[str, float]:
    """The parameter values of each structure, by name: the symmetric law as the mean of both directions."""
    v = dict(B)
    for j in models.JOINTS:
        fvm, fvp, fcm, fcp = TABLE[j]
        if structure == "exact":
            v.update({f"fv_plus_{j}": fvp, f"fv_minus_{j}": fvm, f"fc_plus_{j}": fcp, f"fc_minus_{j}": fcm})
        elif structure == "symmetric":
            v.update({f"fv_{j}": (fvp + fvm) / 2, f"fc_{j}": (fcp - fcm) / 2})
    return v


def hand_friction(structure: str, qd: np.ndarray) -> np.ndarray:
    out = np.zeros(2)
    for i, j in enumerate(models.JOINTS):
        fvm, fvp, fcm, fcp = TABLE[j]
        v = qd[i]
        if structure == "exact":
            out[i] = fvp * v + fcp if v > 0 else (fvm * v + fcm if v < 0 else 0.0)
        elif structure == "symmetric":
            out[i] = (fvp + fvm) / 2 * v + (fcp - fcm) / 2 * (1.0 if v > 0 else (-1.0 if v < 0 else 0.0))
    return out


def hand_torque(structure: str, q, qd, qr_dot, qr_dd) -> np.ndarray:
    """M(q) qr_dd + C(q, qd) qr_dot + F(qd): eq. 4.2's form, C = b3 sin q2 [[-qd2, -(qd1 + qd2)], [qd1, 0]]."""
    c, s = math.cos(q[1]), math.sin(q[1])
    M = np.array([[B["b1"] + 2 * B["b3"] * c, B["b2"] + B["b3"] * c], [B["b2"] + B["b3"] * c, B["b4"]]])
    C = B["b3"] * s * np.array([[-qd[1], -(qd[0] + qd[1])], [qd[0], 0.0]])
    return M @ qr_dd + C @ qr_dot + hand_friction(structure, qd)


@pytest.mark.parametrize("structure", ["exact", "symmetric", "rigid"])
def test_regressor_times_parameters_is_the_model_torque(structure):
    names = REGRESSOR_PARAMS[structure]
    assert len(names) == {"exact": 12, "symmetric": 8, "rigid": 4}[structure]
    a = np.array([by_name(structure)[n] for n in names])
    rng = np.random.default_rng(5)
    for k in range(200):
        q = rng.uniform(-2.5, 2.5, 2)
        qd = rng.uniform(-6.0, 6.0, 2)
        if k % 10 == 0:
            qd[k % 20 // 10] = 0.0  # at rest on one joint: no friction there
        qr_dot, qr_dd = rng.uniform(-8.0, 8.0, 2), rng.uniform(-60.0, 60.0, 2)
        Y = regressor(q, qd, qr_dot, qr_dd, structure)
        assert Y.shape == (2, len(names))
        np.testing.assert_allclose(Y @ a, hand_torque(structure, q, qd, qr_dot, qr_dd), rtol=0, atol=1e-10)
    with pytest.raises(ValueError, match="regressor structure 'textbook'"):
        regressor(q, qd, qr_dot, qr_dd, "textbook")


def test_the_default_regressor_is_the_exact_one():
    rng = np.random.default_rng(1)
    for _ in range(20):
        x = [rng.uniform(-3, 3, 2) for _ in range(4)]
        np.testing.assert_array_equal(regressor(*x), regressor(*x, "exact"))
    assert SlotineLi().structure == "exact" and ComputedTorque().p["structure"] == "exact"


@pytest.mark.parametrize("structure", ["exact", "symmetric", "rigid"])
def test_slotine_li_runs_the_chosen_regressor(structure):
    """a_hat(0) is the nominal model in the structure's columns; each step follows the law with its regressor;
    the box and the gains have one entry per column; telemetry names them."""
    c = SlotineLi(regressor=structure, projection="none", gamma_inertia=[1.0, 2.0, 3.0, 4.0],
                  gamma_viscous=[30.0, 40.0], gamma_coulomb=[5.0, 6.0])
    c.configure(arm())
    names = REGRESSOR_PARAMS[structure]
    a = np.array([by_name(structure)[n] for n in names])
    np.testing.assert_allclose(c.a0, a, rtol=1e-15)
    gains = {"b1": 1.0, "b2": 2.0, "b3": 3.0, "b4": 4.0}
    for j, gv, gc in zip(models.JOINTS, (30.0, 40.0), (5.0, 6.0)):
        gains.update({f"fv_plus_{j}": gv, f"fv_minus_{j}": gv, f"fc_plus_{j}": gc, f"fc_minus_{j}": gc,
                      f"fv_{j}": gv, f"fc_{j}": gc})
    gamma = np.array([gains[n] for n in names])
    np.testing.assert_array_equal(c.gamma, gamma)
    rng = np.random.default_rng(2)
    q = rng.uniform(-1, 1, 2)
    c.reset(0.0, JointState(q, np.zeros(2)))
    lam, kd, dt = 20.0, np.array([28.0, 5.0]), 1e-3
    for k in range(10):
        q, qd = rng.uniform(-1, 1, 2), rng.uniform(-2, 2, 2)
        ref = Reference(q + rng.normal(0, 0.05, 2), qd + rng.normal(0, 0.5, 2), rng.uniform(-10, 10, 2))
        e, ed = q - ref.q_m, qd - ref.qd_m
        s = ed + lam * e
        Y = regressor(q, qd, ref.qd_m - lam * e, ref.qdd_m - lam * ed, structure)
        a = a - dt * gamma * (Y.T @ s)
        np.testing.assert_allclose(c.update(k * dt, dt, JointState(q, qd), ref), Y @ a - kd * s, rtol=1e-12, atol=1e-9)
    assert {k for k in c.telemetry() if k.startswith("a_hat/")} == {f"a_hat/{n}" for n in names}


def test_the_box_and_explicit_bounds_follow_the_structure():
    c = SlotineLi(regressor="symmetric", friction_box=2.0)
    c.configure(arm())
    fv, fc = symmetric_coefficients(arm().nominal.friction)
    np.testing.assert_allclose(c.a_high[4:], 2.0 * np.abs([fv[0], fc[0], fv[1], fc[1]]), rtol=1e-15)
    np.testing.assert_allclose(c.a_low[4:], -c.a_high[4:], rtol=0)
    assert SlotineLi(regressor="rigid").configure(arm()) is None
    with pytest.raises(ConfigError, match=r"'a_low': expected 4 numbers for regressor = 'rigid' \(b1, b2, b3, b4\)"):
        SlotineLi(regressor="rigid", a_low=[0.0] * 12)
    with pytest.raises(ConfigError, match="'regressor'"):
        SlotineLi(regressor="textbook")


def test_symmetric_coefficients_and_friction_torque_are_the_hand_formulas():
    f = arm().nominal.friction
    fv, fc = symmetric_coefficients(f)
    for i, j in enumerate(models.JOINTS):
        fvm, fvp, fcm, fcp = TABLE[j]
        assert fv[i] == pytest.approx((fvp + fvm) / 2, rel=1e-15) and fc[i] == pytest.approx((fcp - fcm) / 2, rel=1e-15)
        assert fc[i] > 0
    for qd in ([1.3, -0.4], [-2.0, 0.0], [0.0, 0.7]):
        for structure in ("exact", "symmetric", "rigid"):
            np.testing.assert_allclose(friction_torque(structure, f, np.array(qd)), hand_friction(structure, np.array(qd)),
                                       rtol=1e-14, atol=0)
    with pytest.raises(ValueError, match="model structure 'x'"):
        friction_torque("x", f, np.zeros(2))


@pytest.mark.parametrize("structure", ["exact", "symmetric", "rigid"])
@pytest.mark.parametrize("mode", ["desired", "measured", "none"])
def test_computed_torque_feeds_forward_the_chosen_friction(structure, mode):
    """tau = M_hat (qdd_m + Kv e_dot + Kp e) + h_hat + F(v), F of the structure at the desired or measured v."""
    c = ComputedTorque(kp=400.0, kv=30.0, friction=mode, structure=structure)
    c.configure(arm())
    rng = np.random.default_rng(3)
    for _ in range(20):
        q, qd = rng.uniform(-2, 2, 2), rng.uniform(-3, 3, 2)
        ref = Reference(rng.uniform(-2, 2, 2), rng.uniform(-3, 3, 2), rng.uniform(-20, 20, 2))
        v = ref.qdd_m + 30.0 * (ref.qd_m - qd) + 400.0 * (ref.q_m - q)
        want = hand_torque("rigid", q, qd, qd, v) + (0.0 if mode == "none" else hand_friction(
            structure, ref.qd_m if mode == "desired" else qd))
        np.testing.assert_allclose(c.update(0.0, 1e-3, JointState(q, qd), ref), want, rtol=1e-12, atol=1e-9)
