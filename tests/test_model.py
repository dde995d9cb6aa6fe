"""The MJCF model against independent computations: eq. 4.2, the fit's closed form, point masses."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from tt3000 import models
from tt3000.models import fit_inertia
from tt3000.runner.config.scenario import load_scenario
from tt3000.runner.sim.plant import Plant, load_model

Q2_RANGE_DEG = 145.0


def full_m(m: mujoco.MjModel, d: mujoco.MjData, q) -> np.ndarray:
    d.qpos[:] = q
    d.qvel[:] = 0.0
    mujoco.mj_forward(m, d)
    out = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, out)
    return out


def eq42(q2: float) -> np.ndarray:
    a1, a2, a3 = models.EQ42["a1"], models.EQ42["a2"], models.EQ42["a3"]
    c = math.cos(q2)
    return np.array([[a1 + 2 * a3 * c, a2 + a3 * c], [a2 + a3 * c, a2]])


@pytest.fixture(scope="module")
def md():
    m = load_model()
    return m, mujoco.MjData(m)


@pytest.fixture(scope="module")
def fitted():
    return fit_inertia.fit()


def test_model_names_and_structure(md):
    m, _ = md
    assert m.nq == m.nv == 2 and m.nu == 2
    for j in ("t1", "t2"):
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)
        assert jid >= 0 and m.jnt_type[jid] == mujoco.mjtJoint.mjJNT_HINGE
        np.testing.assert_allclose(m.jnt_axis[jid], [0, 0, 1])  # vertical axes
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, j) >= 0
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tool") >= 0
    pid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "payload")
    assert pid >= 0 and m.body_mass[pid] == 0.0
    t2 = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "t2")
    assert math.degrees(m.jnt_range[t2][1]) >= Q2_RANGE_DEG


def test_model_found_from_installed_package():
    """The model and the built-in scenarios are package data: listed in the installed distribution's
    files (a wheel install, as CI makes: the wheel maps models/ to tt3000/models/) and found through
    importlib.resources either way.  An editable install lists no package files (they are read from the
    checkout); whether the install is editable is read from its direct_url.json (PEP 610), not guessed
    from the file list, so a wheel that lost its package data fails here instead of skipping."""
    import importlib.metadata as md
    import json

    assert models.MODEL_PATH.is_file() and (models.MODEL_DIR / "README.md").is_file()
    dist = md.distribution("tt3000-bench")
    direct = json.loads(dist.read_text("direct_url.json") or "{}")
    if direct.get("dir_info", {}).get("editable"):
        pytest.skip("editable install: package data is read from the checkout")
    files = {str(f) for f in (dist.files or [])}
    assert {"tt3000/models/tt3000.xml", "tt3000/models/README.md", "tt3000/models/fit_inertia.py",
            "tt3000/runner/scenarios/paper.toml"} <= files, sorted(f for f in files if "/models/" in f)


def test_no_gravity_torque(md):
    m, d = md
    rng = np.random.default_rng(1)
    for _ in range(20):
        d.qpos[:] = rng.uniform(-2.5, 2.5, 2)
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        np.testing.assert_allclose(d.qfrc_bias, 0.0, atol=1e-12)


def test_mass_matrix_matches_fit_closed_form(md, fitted):
    """mj_fullM equals the fitted closed form (b1 + 2 b3 c, b2 + b3 c, b2 + J2) everywhere."""
    m, d = md
    for q2 in np.radians(np.linspace(-Q2_RANGE_DEG, Q2_RANGE_DEG, 59)):
        M = full_m(m, d, [0.3, q2])
        c = math.cos(q2)
        expected = np.array([[fitted.b1 + 2 * fitted.b3 * c, fitted.b2 + fitted.b3 * c],
                             [fitted.b2 + fitted.b3 * c, fitted.b2 + fitted.j2]])
        np.testing.assert_allclose(M, expected, atol=2e-5)


def test_mass_matrix_close_to_eq42_and_well_conditioned(md):
    """Over the T2 range: lambda_min >= 0.01 kg m^2 and every entry within 0.12 kg m^2 of eq. 4.2."""
    m, d = md
    t2 = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "t2")
    lo, hi = m.jnt_range[t2]
    worst_dev, worst_eig = 0.0, np.inf
    for q1 in (-1.0, 0.0, 2.0):
        for q2 in np.linspace(lo, hi, 291):
            M = full_m(m, d, [q1, q2])
            worst_dev = max(worst_dev, float(np.max(np.abs(M - eq42(q2)))))
            worst_eig = min(worst_eig, float(np.linalg.eigvalsh(M)[0]))
    assert worst_eig >= 0.01
    assert worst_dev <= 0.12


def test_eq42_itself_is_not_physical():
    """The reason for the fit: eq. 4.2's M has a negative eigenvalue near q2 = 0."""
    assert np.linalg.eigvalsh(eq42(0.0))[0] < 0.0
    assert np.linalg.det(eq42(math.radians(25.0))) < 0.0 < np.linalg.det(eq42(math.radians(26.0)))


def test_fit_is_reproducible_and_satisfies_its_constraints(fitted):
    q2 = np.linspace(-np.pi, np.pi, 2001)
    lam = fit_inertia.min_eigenvalue(fitted.b1, fitted.b2, fitted.b3, fitted.j2, q2)
    assert lam.min() >= fit_inertia.LAMBDA_MIN - 1e-6
    assert fitted.b3**2 <= fit_inertia.RHO_MAX * fitted.b2 * (fitted.b1 - fitted.b2) * (1 + 1e-6)
    # the realisation: positive link inertias and the lumped parameters recovered
    assert fitted.i1 > 0 and fitted.i2 > 0 and fitted.m2 > 0 and 0 < fitted.lc2 < fit_inertia.L2
    l1 = fit_inertia.L1
    np.testing.assert_allclose(fitted.m2 * l1 * fitted.lc2, fitted.b3, rtol=1e-12)
    np.testing.assert_allclose(fitted.i2 + fitted.m2 * fitted.lc2**2, fitted.b2, rtol=1e-12)
    np.testing.assert_allclose(fitted.i1 + fitted.m2 * l1**2 + fitted.b2, fitted.b1, rtol=1e-12)


def test_bias_matches_eq42_form_with_fitted_a3(md, fitted):
    """qfrc_bias equals eq. 4.2's h with a3 replaced by the fitted b3, at random states."""
    m, d = md
    rng = np.random.default_rng(7)
    for _ in range(50):
        q = rng.uniform(-2.5, 2.5, 2)
        qd = rng.uniform(-6, 6, 2)
        d.qpos[:] = q
        d.qvel[:] = qd
        mujoco.mj_forward(m, d)
        s = math.sin(q[1])
        h = np.array([-fitted.b3 * (2 * qd[0] * qd[1] + qd[1] ** 2) * s, fitted.b3 * qd[0] ** 2 * s])
        np.testing.assert_allclose(d.qfrc_bias, h, atol=1e-4 * (1 + np.abs(h).max()))


@pytest.mark.parametrize("offset", [(0.0, 0.0, 0.0), (0.03, -0.02, 0.05)])
def test_payload_changes_m_as_point_mass_plus_sphere(offset):
    """M(payload) - M(0) against the rigid-body formula of a sphere at the load centre."""
    sc = load_scenario("paper", {"payload.offset": list(offset), "payload.schedule": [[0.0, 0.0]]})
    plant = Plant(sc)
    m, d = plant.model, plant.data
    l1, l2 = plant.arm_info().nominal.link_lengths
    r = plant.payload_radius
    mass = 2.0
    for q2 in (-2.0, -0.3, 0.0, 0.7, 2.4):
        plant.set_payload(0.0)
        M0 = full_m(m, d, [0.4, q2])
        plant.set_payload(mass)
        M1 = full_m(m, d, [0.4, q2])
        px, py = l2 + offset[0], offset[1]
        c, s = math.cos(q2), math.sin(q2)
        ip = 0.4 * mass * r * r
        rho2 = px * px + py * py
        cross = l1 * (px * c - py * s)
        dM = np.array([[ip + mass * (l1 * l1 + rho2 + 2 * cross), ip + mass * (rho2 + cross)],
                       [ip + mass * (rho2 + cross), ip + mass * rho2]])
        np.testing.assert_allclose(M1 - M0, dM, atol=1e-9)


def test_payload_point_mass_matches_nominal_model_formula():
    """NominalModel.with_payload adds m (l1^2 + l2^2), m l2^2, m l1 l2 (docs/study.md, section 1)."""
    plant = Plant(load_scenario("paper"))
    nom = plant.arm_info().nominal
    l1, l2 = nom.link_lengths
    heavy = nom.with_payload(2.0)
    assert heavy.a1 - nom.a1 == pytest.approx(2.0 * (l1**2 + l2**2))
    assert heavy.a2 - nom.a2 == pytest.approx(2.0 * l2**2)
    assert heavy.a3 - nom.a3 == pytest.approx(2.0 * l1 * l2)
    assert heavy.a4 - nom.a4 == pytest.approx(2.0 * l2**2)


def test_payload_switch_takes_effect_on_the_next_step():
    """The first step after set_payload accelerates the arm as the loaded rigid body (formula), not the old one."""
    # Euler: d.qacc after the step is the acceleration at the step's start state (RK4's is its last stage)
    sc = load_scenario("paper", {"payload.schedule": [[0.0, 0.0]], "disturbance.amplitude": [0.0, 0.0],
                                 "integrator": "Euler"})
    plant = Plant(sc)
    plant.reset()
    m, d = plant.model, plant.data
    M0 = full_m(m, d, [0.4, 0.9])  # unloaded, at rest
    l1, l2 = plant.arm_info().nominal.link_lengths
    mass, r, c = 2.0, plant.payload_radius, math.cos(0.9)
    ip = 0.4 * mass * r * r
    dM = np.array([[ip + mass * (l1 * l1 + l2 * l2 + 2 * l1 * l2 * c), ip + mass * (l2 * l2 + l1 * l2 * c)],
                   [ip + mass * (l2 * l2 + l1 * l2 * c), ip + mass * l2 * l2]])
    d.qpos[:] = [0.4, 0.9]
    d.qvel[:] = 0.0
    plant.set_payload(mass)
    d.ctrl[:] = [30.0, 20.0]  # above the stiction levels: the arm breaks away
    mujoco.mj_step(m, d)
    # at rest the bias is zero; qacc = M^-1 (tau + passive + constraint) with the loaded M
    rhs = d.ctrl + d.qfrc_passive + d.qfrc_constraint
    np.testing.assert_allclose(d.qacc, np.linalg.solve(M0 + dM, rhs), rtol=1e-9)
    assert not np.allclose(d.qacc, np.linalg.solve(M0, rhs), rtol=1e-3)


def test_set_payload_keeps_the_state():
    plant = Plant(load_scenario("paper"))
    plant.reset()
    mujoco.mj_step(plant.model, plant.data, nstep=10)
    q, qd, t = plant.data.qpos.copy(), plant.data.qvel.copy(), plant.data.time
    plant.set_payload(1.5)
    np.testing.assert_array_equal(plant.data.qpos, q)
    np.testing.assert_array_equal(plant.data.qvel, qd)
    assert plant.data.time == t


def test_model_steps_without_warnings(constant_torque):
    """menagerie's lesson: step the model through its range and fail on any MuJoCo warning."""
    from tt3000.runner.sim.loop import simulate

    sc = load_scenario("paper", {"duration": 2.0})
    res = simulate(sc, constant_torque([20.0, -8.0]))
    assert res.status == "ok", res.message


def test_a_mujoco_warning_is_caught_by_the_suite(md, _fail_on_mujoco_warning):
    """The autouse fixture records warnings of direct MuJoCo calls (and would fail the test)."""
    m, _ = md
    d = mujoco.MjData(m)
    d.ctrl[0] = 1e300  # MuJoCo warns: bad control
    mujoco.mj_step(m, d)
    assert _fail_on_mujoco_warning and "CTRL" in _fail_on_mujoco_warning[0].upper()
    _fail_on_mujoco_warning.clear()  # this test wanted the warning
