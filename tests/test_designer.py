"""The designer's knowledge (ArmInfo) is built once, from the MJCF: the numbers the controllers get are the file's."""

from __future__ import annotations

import mujoco
import numpy as np

from tt3000 import models
from tt3000.runner.config.arm import designer_arm
from tt3000.runner.sim.plant import Plant, load_model


def test_custom_numerics_read_without_mujoco_are_mujocos():
    m = load_model()
    assert m.nnumeric >= 4
    for i in range(m.nnumeric):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_NUMERIC, i)
        adr, size = m.numeric_adr[i], m.numeric_size[i]
        assert models.custom_numeric(name) == tuple(float(v) for v in m.numeric_data[adr:adr + size]), name


def test_the_designer_arm_is_the_files_and_the_plants():
    from tt3000.runner.config.scenario import load_scenario

    m = load_model()
    arm = designer_arm(0.002, (50.0, 40.0))
    lengths = models.custom_numeric("link_lengths")
    assert arm.nominal.link_lengths == lengths and len(lengths) == 2
    assert arm.payload_rating == models.custom_numeric("payload_rating")[0]
    ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in models.JOINTS]
    np.testing.assert_allclose(arm.q_range, [m.jnt_range[j] for j in ids], rtol=1e-12)
    np.testing.assert_array_equal(arm.torque_limit, [50.0, 40.0])
    plant = Plant(load_scenario("paper", {"control_dt": 0.002, "sim_dt": 0.001}))
    real = plant.arm_info()
    rn, kn = real.nominal, arm.nominal
    assert rn.link_lengths == kn.link_lengths and (rn.a1, rn.a2, rn.a3, rn.a4) == (kn.a1, kn.a2, kn.a3, kn.a4)
    np.testing.assert_array_equal(real.q_range, [m.jnt_range[j] for j in ids])  # the plant passes MuJoCo's own
    assert real.payload_rating == arm.payload_rating and real.control_dt == arm.control_dt
