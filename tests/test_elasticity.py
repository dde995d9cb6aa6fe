"""The two-mass joint: resonances against sqrt(k (1/J_m + 1/J_l)) and sqrt(k / J_l), damping, backlash, rigid limit."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from tt3000 import models
from tt3000.models import fit_inertia
from tt3000.runner.config.scenario import ScenarioError, load_scenario
from tt3000.runner.sim.loop import simulate
from tt3000.runner.sim.plant import Plant, PlantError, elastic_model, load_model

K2 = 1.3e4
JM2 = 0.02


class Recorder:
    name = "recorder"

    def __init__(self, tau=(0.0, 0.0)):
        self.tau = np.asarray(tau, dtype=float)
        self.q = []

    def configure(self, arm):
        pass

    def reset(self, t, state):
        pass

    def update(self, t, dt, state, ref):
        self.q.append(np.array(state.q))
        return self.tau.copy()

    def telemetry(self):
        return {}


def _t2_link_inertia() -> float:
    """T2's link side about its axis with T1 held: b2 of the fit plus the armature left on the link."""
    return fit_inertia.fit().b2 + (0.027052 - JM2)


def _frequency(t: np.ndarray, x: np.ndarray) -> float:
    """Angular frequency from the mean spacing of the zero crossings of x - mean (linear interpolation)."""
    y = x - 0.5 * (x.max() + x.min())
    i = np.nonzero(np.signbit(y[:-1]) != np.signbit(y[1:]))[0]
    tc = t[i] - y[i] * (t[i + 1] - t[i]) / (y[i + 1] - y[i])
    return math.pi / float(np.mean(np.diff(tc)))


def _step_scenario(over: dict):
    """T2 elastic, T1 rigid and held by 10x its stiction; a 0.5 N m step on T2's link at t = 0 (tau_d at 0 Hz)."""
    return load_scenario("paper", {
        "duration": 0.25, "sim_dt": 1e-4, "control_dt": 1e-4, "reference.kind": "hold", "payload.schedule": [[0.0, 0.0]],
        "disturbance.amplitude": [0.0, 0.5], "disturbance.frequency_hz": 0.0, "disturbance.phase_deg": 90.0,
        "elasticity.stiffness": [math.inf, K2], "elasticity.rotor_inertia": [0.02, JM2],
        "sensing.encoder_side": "motor", **over})


def test_free_resonance_is_sqrt_k_over_the_reduced_inertia():
    """Rotor free (no friction on T2): the gear's deflection rings at sqrt(k (1/J_m + 1/J_l))."""
    sc = _step_scenario({"plant.friction_scale": [10.0, 0.0]})
    ctl = Recorder()
    res = simulate(sc, ctl)
    assert res.status == "ok", res.message
    rotor = np.array(ctl.q)[:, 1]  # the motor-side encoder reads the rotor (no quantisation)
    x = rotor - res.q[:, 1]
    jl = _t2_link_inertia()
    expected = math.sqrt(K2 * (1 / JM2 + 1 / jl))
    assert _frequency(res.t, x) == pytest.approx(expected, rel=2e-3)
    # the step's deflection swings about -A / (J_l k (1/J_m + 1/J_l)) = -A J_m / (k (J_m + J_l))
    centre = 0.5 * (x.max() + x.min())
    assert centre == pytest.approx(-0.5 * JM2 / (K2 * (JM2 + jl)), rel=1e-2)
    assert np.max(np.abs(res.q[:, 0] - sc.q0[0])) < 1e-4  # T1 held


def test_locked_resonance_is_sqrt_k_over_the_link():
    """Rotor held by stiction (10x friction): the link rings on the gear at sqrt(k / J_l), to 1 % (the
    stiction constraint holds the rotor through a finite impedance, not rigidly: 0.5 % here)."""
    sc = _step_scenario({"plant.friction_scale": [10.0, 10.0]})
    ctl = Recorder()
    res = simulate(sc, ctl)
    assert res.status == "ok", res.message
    rotor = np.array(ctl.q)[:, 1]
    assert np.ptp(rotor) < 2e-5  # the stiction constraint's creep
    expected = math.sqrt(K2 / _t2_link_inertia())
    assert _frequency(res.t, res.q[:, 1]) == pytest.approx(expected, rel=1e-2)
    free = math.sqrt(K2 * (1 / JM2 + 1 / _t2_link_inertia()))
    assert abs(_frequency(res.t, res.q[:, 1]) - free) > 0.5 * free
    # the gear's deflection (link - rotor) swings about the static A / k
    x = res.q[:, 1] - rotor
    assert 0.5 * (x.max() + x.min()) == pytest.approx(0.5 / K2, rel=1e-2)


def test_gear_damping_decays_at_c_over_two_reduced_inertia():
    """Free rotor, damping c: the deflection's envelope decays as exp(-c (1/J_m + 1/J_l) t / 2)."""
    c = 2.0
    sc = _step_scenario({"plant.friction_scale": [10.0, 0.0], "elasticity.damping": [0.0, c]})
    ctl = Recorder()
    res = simulate(sc, ctl)
    x = np.array(ctl.q)[:, 1] - res.q[:, 1]
    jl = _t2_link_inertia()
    x = x - (-0.5 * JM2 / (K2 * (JM2 + jl)))  # about the static deflection
    n = int(0.06 / sc.control_dt)  # the first eight periods, while the envelope is far above round-off
    peaks = [i for i in range(1, n) if x[i] > x[i - 1] and x[i] >= x[i + 1] and x[i] > 0]
    rate = -np.polyfit(res.t[peaks], np.log(x[peaks]), 1)[0]
    assert rate == pytest.approx(0.5 * c * (1 / JM2 + 1 / jl), rel=1e-2)


def test_backlash_is_a_dead_zone_of_the_gear_spring():
    """Rotor held: the gear's force is 0 inside [-b/2, b/2] of deflection and k (|x| - b/2) outside;
    under a step A the damped link settles at b/2 + A / k."""
    b, c = 0.004, 20.0
    plant = Plant(_step_scenario({"elasticity.backlash": [0.0, b], "plant.friction_scale": [10.0, 10.0]}))
    m, d = plant.model, plant.data
    for x in (0.0, 0.0015, -0.0019, 0.0025, -0.006):
        d.qpos[:] = 0.0
        d.qpos[plant.rotor_qpos[1]] = x  # deflection rotor - link
        mujoco.mj_forward(m, d)
        spring = -K2 * math.copysign(max(0.0, abs(x) - b / 2), x)  # on the rotor
        assert d.qfrc_passive[plant.rotor_dof[1]] == pytest.approx(spring, abs=1e-9)
        assert d.qfrc_passive[1] == pytest.approx(-spring, abs=1e-9)
    sc = _step_scenario({"elasticity.backlash": [0.0, b], "elasticity.damping": [0.0, c],
                         "plant.friction_scale": [10.0, 10.0], "duration": 0.6})
    ctl = Recorder()
    res = simulate(sc, ctl)
    deflection = res.q[-1, 1] - ctl.q[-1][1]  # link - rotor (the rotor creeps a little under the load)
    assert deflection == pytest.approx(b / 2 + 0.5 / K2, rel=1e-3)


def test_the_rigid_limit_has_the_rigid_mass_matrix():
    """Link block + the rotors' inertia on the diagonal = the rigid model's M, at any q2; the rotor block is J_m."""
    sc = load_scenario("paper", {"elasticity.stiffness": [2e4, 1e4], "elasticity.rotor_inertia": [0.015, 0.02],
                                 "sim_dt": 1e-4})
    el, rigid = elastic_model(sc), load_model()
    de, dr = mujoco.MjData(el), mujoco.MjData(rigid)
    for q2 in (-2.0, 0.0, 0.7, 2.4):
        de.qpos[:] = [0.3, q2, 0.3, q2]
        dr.qpos[:] = [0.3, q2]
        mujoco.mj_forward(el, de)
        mujoco.mj_forward(rigid, dr)
        Me, Mr = np.zeros((4, 4)), np.zeros((2, 2))
        mujoco.mj_fullM(el, de, Me)
        mujoco.mj_fullM(rigid, dr, Mr)
        np.testing.assert_allclose(Me[:2, :2] + np.diag([0.015, 0.02]), Mr, atol=1e-12)
        np.testing.assert_allclose(Me[2:, 2:], np.diag([0.015, 0.02]), atol=1e-12)
        np.testing.assert_allclose(Me[:2, 2:], 0.0, atol=1e-15)


def test_a_stiff_gear_tracks_as_the_rigid_arm():
    """k = 1e6 N m/rad (the gear deflects ~1e-4 rad under PD's torques): the PD run's tracking error is the
    rigid run's to 0.5 %, and after the start-up transient its path is within 1e-4 rad of it."""
    over = {"duration": 1.0, "sim_dt": 1e-4}
    from tt3000.runner.config.registry import instantiate

    rigid = simulate(load_scenario("paper", over), instantiate("pd", {})[0])
    stiff = simulate(load_scenario("paper", {**over, "elasticity.stiffness": [1e6, 1e6]}), instantiate("pd", {})[0])
    assert rigid.status == stiff.status == "ok"
    err = [np.sqrt(np.mean((r.q - r.qref) ** 2, axis=0)) for r in (rigid, stiff)]
    np.testing.assert_allclose(err[1], err[0], rtol=5e-3)
    assert np.max(np.abs(stiff.q[200:] - rigid.q[200:])) < 1e-4
    assert np.max(np.abs(stiff.q - rigid.q)) > 0.0


def test_friction_moves_to_the_rotor_and_the_disturbance_stays_on_the_link():
    plant = Plant(_step_scenario({}))
    m = plant.model
    assert m.nq == m.nv == 3 and list(plant.dof) == [0, 1] and plant.rotor_dof[1] == 2 and plant.rotor_dof[0] == 0
    fr = models.EQ42_FRICTION["t2"]
    assert m.dof_frictionloss[1] == 0.0 and m.dof_damping[1] == 0.0
    assert m.dof_frictionloss[2] == pytest.approx((fr[3] - fr[2]) / 2)
    assert m.dof_damping[2] == pytest.approx((fr[0] + fr[1]) / 2)
    assert m.actuator_trnid[1, 0] == mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "rotor_t2")
    d = plant.data
    plant.reset()
    mujoco.set_mjcb_passive(plant.passive)
    try:
        mujoco.mj_forward(m, d)
    finally:
        mujoco.set_mjcb_passive(None)
    np.testing.assert_allclose(d.qfrc_applied, [0.0, 0.5, 0.0], atol=1e-12)


def test_an_elastic_scenario_builds_its_own_model():
    with pytest.raises(PlantError, match="builds its own model"):
        Plant(_step_scenario({}), model=load_model())


@pytest.mark.parametrize("over, match", [
    ({"elasticity.rotor_inertia": [0.021, 0.02], "elasticity.stiffness": 1e4, "sim_dt": 1e-4}, "at most 0.02 kg m"),
    ({"elasticity.backlash": [0.0, 0.001]}, "needs a finite elasticity.stiffness"),
    ({"elasticity.stiffness": [1e6, 1e6]}, r"expected sim_dt below"),
    ({"elasticity.stiffness": -1.0}, "elasticity.stiffness"),
])
def test_bad_elasticity_names_the_key(over, match):
    with pytest.raises(ScenarioError, match=match):
        load_scenario("paper", over)
