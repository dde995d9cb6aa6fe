"""Stribeck friction: the steady-sliding curve against the formula, the break-away window, the step bound."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from scipy.optimize import brentq

from tt3000 import models
from tt3000.runner.config.scenario import ScenarioError, load_scenario
from tt3000.runner.sim.actuator import stribeck_friction
from tt3000.runner.sim.loop import simulate
from tt3000.runner.sim.plant import Plant

RATIO = [1.3, 1.4]
VS = [0.05, 0.04]
J = {"t1": 0, "t2": 1}


def formula(joint: str, v: float, ratio: float, vs: float, scale: float = 1.0) -> float:
    """F = [F_c + (F_s - F_c) exp(-(v / v_s)^2)] sign v + f_v v, by direction (written out here)."""
    fvm, fvp, fcm, fcp = (scale * x for x in models.EQ42_FRICTION[joint])
    fc, fv = (fcp, fvp) if v > 0 else (fcm, fvm)
    fs = ratio * fc
    return fc + (fs - fc) * math.exp(-((v / vs) ** 2)) + fv * v


def _sliding_friction(plant: Plant, v: float) -> np.ndarray:
    m, d = plant.model, plant.data
    d.qpos[:] = [0.3, 0.8]
    d.qvel[:] = [v, v]
    d.ctrl[:] = 0.0
    mujoco.set_mjcb_passive(plant.passive)
    try:
        mujoco.mj_forward(m, d)
    finally:
        mujoco.set_mjcb_passive(None)
    return -(d.qfrc_passive + d.qfrc_constraint)


@pytest.mark.parametrize("scale", [1.0, 1.25])
def test_sliding_friction_is_the_stribeck_curve(scale):
    """At velocities above the stiction constraint's creep speed (0.01 to 0.035 rad/s here) the plant's friction
    is the formula to 1e-9, on both sides (below it, the constraint creeps: the stiction model of the rigid
    plant too); far out it is the Coulomb + viscous law again."""
    plant = Plant(load_scenario("paper", {"friction.static_ratio": RATIO, "friction.stribeck_velocity": VS,
                                          "plant.friction_scale": scale}))
    for v in (0.04, 0.05, 0.07, 0.1, 0.2, 1.0, 3.0, -0.04, -0.06, -0.12, -2.0):
        f = _sliding_friction(plant, v)
        for joint, i in J.items():
            assert f[i] == pytest.approx(formula(joint, v, RATIO[i], VS[i], scale), abs=1e-9), (joint, v)
    fr = np.array([models.EQ42_FRICTION[j] for j in models.JOINTS]) * scale
    f = _sliding_friction(plant, 3.0)
    np.testing.assert_allclose(f, fr[:, 1] * 3.0 + fr[:, 3], atol=1e-6)  # exp(-(3 / 0.05)^2) = 0


def test_the_pure_function_matches_the_formula_batched():
    fr = np.array([models.EQ42_FRICTION[j] for j in models.JOINTS])
    v = np.array([[0.01, -0.02], [0.05, 0.3], [-1.0, 0.04]])
    out = stribeck_friction(v, fr[:, 0], fr[:, 1], fr[:, 2], fr[:, 3], np.array(RATIO), np.array(VS))
    expected = [[formula(j, v[b, i], RATIO[i], VS[i]) for j, i in J.items()] for b in range(3)]
    np.testing.assert_allclose(out, expected, rtol=1e-12)


def _drift(joint: str, tau: float, over: dict, constant_torque, duration: float = 1.0):
    i = J[joint]
    sc = load_scenario("paper", {"duration": duration, "reference.kind": "hold", "disturbance.amplitude": [0.0, 0.0],
                                 "payload.schedule": [[0.0, 0.0]], **over})
    torque = np.zeros(2)
    torque[i] = tau
    res = simulate(sc, constant_torque(torque))
    assert res.status == "ok", res.message
    return res, float(abs(res.q[-1, i] - sc.q0[i]))


@pytest.mark.parametrize("joint", ["t1", "t2"])
@pytest.mark.parametrize("side", [+1, -1])
def test_break_away_is_at_the_static_level(joint, side, constant_torque):
    """The stiction window widens to [F_s-, F_s+]: 95 % of F_s holds (where 1.2 F_c would slide), 105 % moves."""
    over = {"friction.static_ratio": RATIO, "friction.stribeck_velocity": VS}
    i = J[joint]
    fc = models.EQ42_FRICTION[joint][3 if side > 0 else 2]
    fs = RATIO[i] * fc
    assert 1.2 * abs(fc) < 0.95 * abs(fs)
    assert _drift(joint, 0.95 * fs, over, constant_torque)[1] < 0.01
    assert _drift(joint, 1.05 * fs, over, constant_torque)[1] > 0.05


@pytest.mark.parametrize("joint", ["t1", "t2"])
def test_steady_velocity_under_a_constant_torque_solves_tau_equals_f(joint, constant_torque):
    """Past break-away a constant torque settles at the velocity of the curve's rising branch where
    tau = F(v): brentq on the formula, independent of the plant, to 0.2 %."""
    i = J[joint]
    fcp = models.EQ42_FRICTION[joint][3]
    tau = 1.45 * fcp
    over = {"friction.static_ratio": RATIO, "friction.stribeck_velocity": VS}
    res, _ = _drift(joint, tau, over, constant_torque, duration=1.5)
    v_end = float(np.mean(res.qd[-100:, i]))
    v_root = brentq(lambda v: formula(joint, v, RATIO[i], VS[i]) - tau, 0.5 * VS[i], 20.0)
    assert v_end == pytest.approx(v_root, rel=2e-3)


def test_off_keeps_the_plant_as_it_was():
    a = Plant(load_scenario("paper"))
    b = Plant(load_scenario("paper", {"friction.stribeck_velocity": [0.2, 0.2]}))  # ratio 1: off
    assert not a.stribeck and not b.stribeck
    np.testing.assert_array_equal(a.model.dof_frictionloss, b.model.dof_frictionloss)
    for v in (0.03, -0.5):
        np.testing.assert_array_equal(_sliding_friction(a, v), _sliding_friction(b, v))


def test_the_step_bound_refuses_a_stribeck_velocity_too_small_for_sim_dt():
    """sim_dt x 0.858 (F_s - F_c) / v_s / lambda_min(M) < 2: T1 at ratio 1.5 needs v_s > 0.0581 rad/s at 1 ms."""
    with pytest.raises(ScenarioError, match=r"friction\.stribeck_velocity.*above 0\.0581 rad/s"):
        load_scenario("paper", {"friction.static_ratio": 1.5, "friction.stribeck_velocity": 0.05})
    load_scenario("paper", {"friction.static_ratio": 1.5, "friction.stribeck_velocity": 0.05, "sim_dt": 0.0005})
    slope = math.sqrt(2) * math.exp(-0.5)
    x = np.linspace(0, 5, 200001)
    assert slope == pytest.approx(np.max(np.gradient(-np.expm1(-x * x), x)), rel=1e-6)


def test_lambda_min_of_the_plant_is_the_bound_used():
    m = Plant(load_scenario("paper")).model
    d = mujoco.MjData(m)
    lam = []
    for q2 in np.linspace(-math.pi, math.pi, 721):
        d.qpos[:] = [0.0, q2]
        mujoco.mj_forward(m, d)
        M = np.zeros((2, 2))
        mujoco.mj_fullM(m, d, M)
        lam.append(np.linalg.eigvalsh(M)[0])
    assert min(lam) == pytest.approx(models.LAMBDA_MIN_PLANT, abs=2e-4)
