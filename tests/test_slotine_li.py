"""Slotine and Li's controller against independent computations.

* The regressor against MuJoCo's own inverse dynamics (mj_inverse on a friction-free copy of the
  model) plus eq. 4.2's friction law written out here, and against the Christoffel form of
  C(q, qd) qr_dot from finite differences of MuJoCo's mass matrix.
* The ideal case on the MuJoCo plant: V = s^T M s / 2 + a_tilde^T Gamma^-1 a_tilde / 2, with M and a
  from MuJoCo, does not rise beyond discretisation error, and the tracking error converges.
* The paper scenario: the inertial estimates follow the payload toward MuJoCo's true values.
* The update itself, the projection, parameter validation, loading by name, determinism.
"""

from __future__ import annotations

import dataclasses
import json
import math

import mujoco
import numpy as np
import pytest

from tt3000 import models
from tt3000.controllers.base import ArmInfo, ConfigError, FrictionLaw, JointState, NominalModel, Reference
from tt3000.controllers.slotine_li import N_PARAMS, PARAM_NAMES, SlotineLi, mass_matrix, regressor
from tt3000.runner.cli.app import main
from tt3000.runner.config.errors import RegistryError
from tt3000.runner.config.registry import instantiate, resolve
from tt3000.runner.config.scenario import load_scenario
from tt3000.runner.results.metrics import compute_metrics
from tt3000.runner.sim.loop import simulate
from tt3000.runner.sim.plant import Plant

L1, L2 = 0.35, 0.30            # link lengths in the MJCF's custom numerics (m)
RADIUS = 0.04                  # payload sphere radius in the paper scenario (m)
RATING = 2.0                   # rated payload (kg)
RNG_SEED = 20260314


# ------------------------------------------------------------------------------------------------
# Independent truth: MuJoCo's model and eq. 4.2's friction law written out here.

def mujoco_model(payload: float = 0.0, friction_free: bool = True) -> mujoco.MjModel:
    """The MJCF with a payload sphere at the tool site; joint damping and frictionloss removed."""
    m = mujoco.MjModel.from_xml_path(str(models.MODEL_PATH))
    if friction_free:
        m.dof_damping[:] = 0.0
        m.dof_frictionloss[:] = 0.0
    pid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "payload")
    i = 0.4 * payload * RADIUS**2
    m.body_mass[pid] = payload
    m.body_inertia[pid] = (i, i, i)
    m.body_ipos[pid] = (0.0, 0.0, 0.0)
    d = mujoco.MjData(m)
    mujoco.mj_setConst(m, d)
    return m


def full_mass_matrix(m: mujoco.MjModel, q: np.ndarray) -> np.ndarray:
    d = mujoco.MjData(m)
    d.qpos[:] = q
    mujoco.mj_forward(m, d)
    M = np.zeros((2, 2))
    mujoco.mj_fullM(m, d, M)
    return M


def true_inertia(payload: float = 0.0) -> np.ndarray:
    """(b1, b2, b3, b4) of MuJoCo's M: M(q2 = pi/2) gives b1, b2, b4; M11(0) - M11(pi/2) = 2 b3."""
    m = mujoco_model(payload)
    M0 = full_mass_matrix(m, np.array([0.0, 0.0]))
    M90 = full_mass_matrix(m, np.array([0.0, math.pi / 2]))
    b1, b2, b4 = M90[0, 0], M90[0, 1], M90[1, 1]
    b3 = 0.5 * (M0[0, 0] - b1)
    return np.array([b1, b2, b3, b4])


def eq42_friction(qd: np.ndarray) -> np.ndarray:
    """F_i = f_v+ qd + f_c+ (qd > 0), f_v- qd + f_c- (qd < 0), 0 at rest, from models.EQ42_FRICTION."""
    out = np.zeros(2)
    for i, joint in enumerate(models.JOINTS):
        fvm, fvp, fcm, fcp = models.EQ42_FRICTION[joint]
        v = qd[i]
        out[i] = fvp * v + fcp if v > 0 else (fvm * v + fcm if v < 0 else 0.0)
    return out


def true_vector(payload: float = 0.0) -> np.ndarray:
    """The exact parameter vector of the plant, assembled by name."""
    b = true_inertia(payload)
    values = {"b1": b[0], "b2": b[1], "b3": b[2], "b4": b[3]}
    for joint in models.JOINTS:
        fvm, fvp, fcm, fcp = models.EQ42_FRICTION[joint]
        values.update({f"fv_minus_{joint}": fvm, f"fv_plus_{joint}": fvp,
                       f"fc_minus_{joint}": fcm, f"fc_plus_{joint}": fcp})
    return np.array([values[n] for n in PARAM_NAMES])


def random_state(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    q = rng.uniform(np.radians([-140.0, -140.0]), np.radians([140.0, 140.0]))
    qd = rng.uniform(-6.0, 6.0, 2)
    return q, qd


def christoffel_C(m: mujoco.MjModel, q: np.ndarray, qd: np.ndarray, h: float = 1e-5) -> np.ndarray:
    """C_ij = sum_k c_ijk qd_k, c_ijk = (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) / 2, dM by central differences."""
    dM = np.zeros((2, 2, 2))  # dM[k] = dM/dq_k
    for k in range(2):
        dq = np.zeros(2)
        dq[k] = h
        dM[k] = (full_mass_matrix(m, q + dq) - full_mass_matrix(m, q - dq)) / (2 * h)
    C = np.zeros((2, 2))
    for i in range(2):
        for j in range(2):
            C[i, j] = sum(0.5 * (dM[k][i, j] + dM[j][i, k] - dM[i][j, k]) * qd[k] for k in range(2))
    return C


# ------------------------------------------------------------------------------------------------
# 1. Regressor identity

@pytest.mark.parametrize("payload", [0.0, 1.7])
def test_regressor_times_true_parameters_is_mujoco_inverse_dynamics_plus_friction(payload):
    """Y(q, qd, qd, qdd) a = M qdd + C qd + F(qd): mj_inverse (no damping, no frictionloss) + eq. 4.2."""
    m = mujoco_model(payload)
    d = mujoco.MjData(m)
    a = true_vector(payload)
    rng = np.random.default_rng(RNG_SEED)
    worst = 0.0
    for _ in range(300):
        q, qd = random_state(rng)
        qdd = rng.uniform(-60.0, 60.0, 2)
        d.qpos[:], d.qvel[:], d.qacc[:] = q, qd, qdd
        mujoco.mj_inverse(m, d)
        expected = d.qfrc_inverse + eq42_friction(qd)
        got = regressor(q, qd, qd, qdd) @ a
        worst = max(worst, float(np.max(np.abs(got - expected))))
    assert worst < 1e-8


def test_armature_makes_b4_differ_from_b2():
    """The plant needs its own M22 parameter: b4 - b2 is T2's armature."""
    b = true_inertia()
    m = mujoco_model()
    assert b[3] - b[1] == pytest.approx(m.dof_armature[1], abs=1e-12)
    assert m.dof_armature[1] > 0.02


def test_regressor_with_reference_velocity_is_christoffel_form():
    """Y(q, qd, qr_dot, qr_dd) a = M qr_dd + C(q, qd) qr_dot + F(qd), C from finite differences of M."""
    m = mujoco_model()
    a = true_vector()
    rng = np.random.default_rng(RNG_SEED + 1)
    for _ in range(50):
        q, qd = random_state(rng)
        qr_dot = rng.uniform(-8.0, 8.0, 2)
        qr_dd = rng.uniform(-60.0, 60.0, 2)
        M = full_mass_matrix(m, q)
        expected = M @ qr_dd + christoffel_C(m, q, qd) @ qr_dot + eq42_friction(qd)
        np.testing.assert_allclose(regressor(q, qd, qr_dot, qr_dd) @ a, expected, rtol=0, atol=1e-7)


def test_regressor_with_reference_velocity_is_mujoco_bias_by_polarisation():
    """The same to 1e-8 from MuJoCo alone: the Christoffel C(q, v) w is the symmetric bilinear form of
    the bias h(q, v) = C(q, v) v, so C(q, qd) qr_dot = [h(qd + qr_dot) - h(qd - qr_dot)] / 4 (qfrc_bias)."""
    m = mujoco_model()
    d = mujoco.MjData(m)
    a = true_vector()
    rng = np.random.default_rng(RNG_SEED + 3)

    def bias(q: np.ndarray, v: np.ndarray) -> np.ndarray:
        d.qpos[:], d.qvel[:] = q, v
        mujoco.mj_forward(m, d)
        return d.qfrc_bias.copy()

    for _ in range(100):
        q, qd = random_state(rng)
        qr_dot = rng.uniform(-8.0, 8.0, 2)
        qr_dd = rng.uniform(-60.0, 60.0, 2)
        d.qpos[:], d.qvel[:], d.qacc[:] = q, 0.0, qr_dd
        mujoco.mj_inverse(m, d)
        expected = d.qfrc_inverse + (bias(q, qd + qr_dot) - bias(q, qd - qr_dot)) / 4.0 + eq42_friction(qd)
        np.testing.assert_allclose(regressor(q, qd, qr_dot, qr_dd) @ a, expected, rtol=0, atol=1e-8)


def test_regressor_coriolis_makes_mdot_minus_2c_skew():
    """x^T (M_dot - 2 C) x = 0 for the C inside the regressor (the property the Lyapunov proof uses)."""
    m = mujoco_model()
    a = true_vector()
    rng = np.random.default_rng(RNG_SEED + 2)
    h = 1e-5
    for _ in range(50):
        q, qd = random_state(rng)
        x = rng.uniform(-5.0, 5.0, 2)
        m_dot = (full_mass_matrix(m, q + h * qd) - full_mass_matrix(m, q - h * qd)) / (2 * h)
        c_x = regressor(q, qd, x, np.zeros(2)) @ a - eq42_friction(qd)   # C(q, qd) x
        assert x @ m_dot @ x - 2.0 * x @ c_x == pytest.approx(0.0, abs=1e-7)


# ------------------------------------------------------------------------------------------------
# The update, telemetry and projection on single steps (no simulation)

def nominal_arm() -> ArmInfo:
    fr = np.array([models.EQ42_FRICTION[j] for j in models.JOINTS])
    nominal = NominalModel(a1=0.653, a2=0.204, a3=0.335, a4=0.204,
                           friction=FrictionLaw(fr[:, 0], fr[:, 1], fr[:, 2], fr[:, 3]), link_lengths=(L1, L2))
    return ArmInfo(joint_names=models.JOINTS, control_dt=1e-3, torque_limit=np.full(2, np.inf),
                   q_range=np.radians([[-150.0, 150.0], [-145.0, 145.0]]), qd_max=np.full(2, 2 * math.pi),
                   nominal=nominal, payload_rating=RATING)


def eq42_vector() -> np.ndarray:
    values = {"b1": 0.653, "b2": 0.204, "b3": 0.335, "b4": 0.204}
    for joint in models.JOINTS:
        fvm, fvp, fcm, fcp = models.EQ42_FRICTION[joint]
        values.update({f"fv_minus_{joint}": fvm, f"fv_plus_{joint}": fvp,
                       f"fc_minus_{joint}": fcm, f"fc_plus_{joint}": fcp})
    return np.array([values[n] for n in PARAM_NAMES])


def expected_gamma(gi=3.0, gv=30.0, gc=10.0) -> np.ndarray:
    g = {"b1": gi, "b2": gi, "b3": gi, "b4": gi}
    for joint in models.JOINTS:
        g.update({f"fv_minus_{joint}": gv, f"fv_plus_{joint}": gv, f"fc_minus_{joint}": gc, f"fc_plus_{joint}": gc})
    return np.array([g[n] for n in PARAM_NAMES])


def random_inputs(rng):
    q, qd = random_state(rng)
    ref = Reference(q + rng.normal(0, 0.05, 2), qd + rng.normal(0, 0.5, 2), rng.uniform(-20, 20, 2))
    return JointState(q, qd), ref


def test_update_follows_the_law_and_telemetry_is_consistent():
    """tau = Y a_hat[k+1] - K_D s with a_hat[k+1] = a_hat[k] - dt Gamma Y^T s; V = s^T M_hat s / 2."""
    c = SlotineLi(projection="none")
    c.configure(nominal_arm())
    rng = np.random.default_rng(RNG_SEED + 3)
    state, ref = random_inputs(rng)
    c.reset(0.0, state)
    a = eq42_vector()
    gamma = expected_gamma()
    lam, kd, dt = 20.0, np.array([28.0, 5.0]), 1e-3
    for k in range(20):
        state, ref = random_inputs(rng)
        e, ed = state.q - ref.q_m, state.qd - ref.qd_m
        s = ed + lam * e
        Y = regressor(state.q, state.qd, ref.qd_m - lam * e, ref.qdd_m - lam * ed)
        a = a - dt * gamma * (Y.T @ s)
        tau = c.update(k * dt, dt, state, ref)
        np.testing.assert_allclose(tau, Y @ a - kd * s, rtol=1e-12, atol=1e-9)
        tel = c.telemetry()
        np.testing.assert_allclose([tel[f"a_hat/{n}"] for n in PARAM_NAMES], a, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(tel["s"], s, rtol=1e-12, atol=1e-12)
        M_hat = NominalModel(*a[:4], friction=nominal_arm().nominal.friction, link_lengths=(L1, L2)).mass_matrix(state.q)
        assert tel["V"] == pytest.approx(0.5 * s @ M_hat @ s, rel=1e-12)
        assert all(isinstance(v, (float, np.ndarray)) for v in tel.values())


def test_initial_estimate_nominal_and_zero():
    c = SlotineLi()
    c.configure(nominal_arm())
    np.testing.assert_allclose(c.a_hat, eq42_vector())
    z = SlotineLi(a0="zero")
    z.configure(nominal_arm())
    assert np.all(z.a_hat == 0.0)


def test_default_box_from_nominal_model_and_rated_payload():
    """Inertia in [0, 1.5 x (eq. 4.2 + 2 kg point mass at the flange)], friction within +-3 x |nominal|."""
    c = SlotineLi()
    c.configure(nominal_arm())
    m = RATING
    loaded = np.array([0.653 + m * (L1**2 + L2**2), 0.204 + m * L2**2, 0.335 + m * L1 * L2, 0.204 + m * L2**2])
    np.testing.assert_allclose(c.a_low[:4], 0.0)
    np.testing.assert_allclose(c.a_high[:4], 1.5 * loaded)
    np.testing.assert_allclose(c.a_high[4:], 3.0 * np.abs(eq42_vector()[4:]))
    np.testing.assert_allclose(c.a_low[4:], -3.0 * np.abs(eq42_vector()[4:]))
    truth = true_vector(RATING)
    assert np.all((truth >= c.a_low) & (truth <= c.a_high)), "the box must contain the loaded plant"


def test_projection_clips_and_never_increases_the_weighted_distance_to_a_point_in_the_box():
    """Clipping is the Gamma^-1-weighted projection: for any a inside the box, |a_hat - a|_{Gamma^-1} shrinks."""
    lo = eq42_vector() - 0.01 * np.abs(eq42_vector()) - 0.001
    hi = eq42_vector() + 0.01 * np.abs(eq42_vector()) + 0.001
    c = SlotineLi(a_low=list(lo), a_high=list(hi))
    c.configure(nominal_arm())
    gamma = expected_gamma()
    rng = np.random.default_rng(RNG_SEED + 4)
    state, ref = random_inputs(rng)
    c.reset(0.0, state)
    clipped = 0
    for k in range(50):
        state, ref = random_inputs(rng)
        before = c.a_hat.copy()
        e, ed = state.q - ref.q_m, state.qd - ref.qd_m
        s = ed + 20.0 * e
        Y = regressor(state.q, state.qd, ref.qd_m - 20.0 * e, ref.qdd_m - 20.0 * ed)
        raw = before - 1e-3 * gamma * (Y.T @ s)
        c.update(k * 1e-3, 1e-3, state, ref)
        np.testing.assert_allclose(c.a_hat, np.minimum(np.maximum(raw, lo), hi), rtol=1e-12, atol=1e-12)
        clipped += int(np.any(raw != c.a_hat))
        inside = rng.uniform(lo, hi)
        assert np.sum((c.a_hat - inside) ** 2 / gamma) <= np.sum((raw - inside) ** 2 / gamma) + 1e-15
        assert c.telemetry()["a_hat_on_bound"] == float(np.count_nonzero((c.a_hat <= lo) | (c.a_hat >= hi)))
    assert clipped > 10


def test_same_inputs_same_outputs_and_reset_restarts():
    rng = np.random.default_rng(RNG_SEED + 5)
    inputs = [random_inputs(rng) for _ in range(100)]
    c = SlotineLi()
    c.configure(nominal_arm())
    runs = []
    for _ in range(2):
        c.reset(0.0, inputs[0][0])
        runs.append(np.array([c.update(k * 1e-3, 1e-3, st, ref) for k, (st, ref) in enumerate(inputs)]))
    fresh = SlotineLi()
    fresh.configure(nominal_arm())
    fresh.reset(0.0, inputs[0][0])
    runs.append(np.array([fresh.update(k * 1e-3, 1e-3, st, ref) for k, (st, ref) in enumerate(inputs)]))
    assert np.array_equal(runs[0], runs[1]) and np.array_equal(runs[0], runs[2])


# ------------------------------------------------------------------------------------------------
# 3. Parameter validation and loading by name

def test_unknown_parameter_is_an_error_naming_it():
    with pytest.raises(ConfigError, match="'gama_inertia'"):
        SlotineLi(gama_inertia=1.0)


@pytest.mark.parametrize("params, fragment", [
    ({"gamma_inertia": [1.0, 2.0]}, "'gamma_inertia': expected one number or four"),
    ({"gamma_viscous": -1.0}, "'gamma_viscous': -1 is below"),
    ({"kd": "high"}, "'kd': expected a number"),
    ({"a0": "identified"}, "'a0': 'identified' is not one of"),
    ({"projection": "sometimes"}, "'projection'"),
    ({"inertia_box": [2.0, 1.0]}, "'inertia_box': expected two factors"),
    ({"a_low": [0.0] * 11}, "'a_low': expected 12 numbers"),
    ({"a_high": [1.0] * 12, "projection": "none"}, "'a_high': bounds need projection"),
])
def test_bad_parameters_are_errors_naming_them(params, fragment):
    with pytest.raises(ConfigError, match=fragment):
        SlotineLi(**params)


def test_initial_estimate_outside_explicit_bounds_is_an_error_at_configure():
    c = SlotineLi(a_low=[1.0] * 12, a_high=[100.0] * 12)
    with pytest.raises(ConfigError, match="initial estimate .* outside the bounds for b1, b2, b3, b4, fc_minus_t1"):
        c.configure(nominal_arm())
    crossed = SlotineLi(a_low=[1.0] * 12)   # explicit lower side above the default box's upper side
    with pytest.raises(ConfigError, match="lower bound above upper bound for b2, b3, b4"):
        crossed.configure(nominal_arm())


def test_loads_by_name():
    cls, _origin = resolve("slotine_li")
    assert cls is SlotineLi and cls.name == "slotine_li"
    with pytest.raises(RegistryError, match="'lamda'"):
        instantiate("slotine_li", {"lamda": 20.0})


# ------------------------------------------------------------------------------------------------
# 2. On the MuJoCo plant, through the runner

IDEAL = {"disturbance.amplitude": [0.0, 0.0], "payload.schedule": [[0.0, 0.0]]}


def lyapunov(res, b: np.ndarray, a_true: np.ndarray, a0: np.ndarray, gamma: np.ndarray, lam: float) -> np.ndarray:
    """V_k = s_k^T M(q_k) s_k / 2 + a_tilde_k^T Gamma^-1 a_tilde_k / 2 from the logged arrays.

    a_tilde_k uses the estimate held at sample k before its update (row k of the telemetry is after it).
    """
    e, ed = res.q - res.qref, res.qd - res.qdref
    s = ed + lam * e
    c2 = np.cos(res.q[:, 1])
    m11, m12 = b[0] + 2 * b[2] * c2, b[1] + b[2] * c2
    v_s = 0.5 * (m11 * s[:, 0] ** 2 + 2 * m12 * s[:, 0] * s[:, 1] + b[3] * s[:, 1] ** 2)
    a_hat = np.column_stack([res.telemetry[f"a_hat/{n}"] for n in PARAM_NAMES])
    a_before = np.vstack([a0, a_hat[:-1]])
    v_a = 0.5 * np.sum((a_before - a_true) ** 2 / gamma, axis=1)
    return v_s + v_a


def test_ideal_case_lyapunov_function_does_not_rise_and_error_converges():
    """Nominal knowledge = MuJoCo's truth, no payload change, no disturbance."""
    sc = load_scenario("paper", IDEAL)
    plant = Plant(sc)
    arm = plant.arm_info()
    b = true_inertia()
    fr = np.array([models.EQ42_FRICTION[j] for j in models.JOINTS])
    exact = dataclasses.replace(arm.nominal, a1=b[0], a2=b[1], a3=b[2], a4=b[3],
                                friction=FrictionLaw(fr[:, 0], fr[:, 1], fr[:, 2], fr[:, 3]))
    c = SlotineLi()
    c.configure(dataclasses.replace(arm, nominal=exact))
    res = simulate(sc, c, plant=plant, configure=False)
    assert res.status == "ok", res.message
    a_true = true_vector()
    V = lyapunov(res, b, a_true, a_true, expected_gamma(), 20.0)
    V0 = V[0]
    assert V0 > 100.0  # the paper's initial error: s(0) = (10, 20) rad/s
    # Never more than 0.1 % of V(0) above its running minimum (measured: 0.03 %); sampled friction
    # switching and the O(dt^2) term of the discrete update are the only sources.
    rise = np.max(V - np.minimum.accumulate(V))
    assert rise < 1e-3 * V0, f"V rose by {rise:.3g} J (V0 = {V0:.3g} J)"
    assert V[-1] < 1e-2 * V0
    metrics = compute_metrics(res, sc)
    for j in ("t1", "t2"):
        assert metrics[j]["rms_error_deg_last_period"] < 0.05, metrics[j]


@pytest.fixture(scope="module")
def paper_run():
    sc = load_scenario("paper")
    c = SlotineLi()
    res = simulate(sc, c, plant=Plant(sc))
    return sc, c, res


def segment_mean(res, t0: float, t1: float) -> np.ndarray:
    sel = (res.t >= t0) & (res.t < t1)
    return np.array([res.telemetry[f"a_hat/{n}"][sel].mean() for n in ("b1", "b2", "b3", "b4")])


def test_paper_scenario_inertial_estimates_follow_the_payload(paper_run):
    """At each pick and place the estimates move toward MuJoCo's inertia for the new load."""
    sc, _c, res = paper_run
    assert res.status == "ok", res.message
    schedule = sc.data["payload"]["schedule"]
    ends = [row[0] for row in schedule[1:]] + [sc.duration]
    for i in range(1, len(schedule)):
        t_switch, mass = schedule[i]
        prev_mass = schedule[i - 1][1]
        before = segment_mean(res, t_switch - 0.5, t_switch)          # adapted to the old load
        after = segment_mean(res, ends[i] - 0.5, ends[i])              # adapted to the new load
        truth_new, truth_old = true_inertia(mass), true_inertia(prev_mass)
        change_true = truth_new - truth_old
        # closer to the new truth, by a wide margin
        assert np.linalg.norm(after - truth_new) < 0.5 * np.linalg.norm(before - truth_new), (t_switch, before, after)
        # and moved along the true change by at least 40 % of it
        assert (after - before) @ change_true > 0.4 * change_true @ change_true, (t_switch, before, after)


def test_paper_scenario_estimates_stay_in_the_box_and_the_box_is_used(paper_run):
    _sc, c, res = paper_run
    a_hat = np.column_stack([res.telemetry[f"a_hat/{n}"] for n in PARAM_NAMES])
    assert np.all(a_hat >= c.a_low) and np.all(a_hat <= c.a_high)
    assert np.max(res.telemetry["a_hat_on_bound"]) >= 1.0
    assert res.telemetry["s"].shape == (res.n_rows, 2)


def test_without_projection_the_default_gains_diverge_on_paper():
    """Why the box is on by default (module docstring): the initial transient kicks the estimates."""
    sc = load_scenario("paper", {"duration": 1.0})
    res = simulate(sc, SlotineLi(projection="none"), plant=Plant(sc))
    assert res.status == "diverged"
    assert res.t_end < 0.2


def test_cli_run_reports_metrics(tmp_path):
    out = tmp_path / "sl"
    code = main(["run", "--controller", "slotine_li", "--scenario", "paper", "--out", str(out), "--no-record"])
    assert code == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "ok"
    for j in ("t1", "t2"):
        assert metrics[j]["rms_error_deg_last_period"] < 0.5
    config = json.loads((out / "config.json").read_text())
    assert config["controller"]["resolved_params"]["kd"] == [28.0, 5.0]


# -- pinned for the mutation score (docs/mutation.md) ----------------------------------------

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
    ({"a_high": [0.0] * 11}, f"parameter 'a_high': expected 12 numbers for regressor = 'exact' ({', '.join(PARAM_NAMES)}), got 11"),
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
