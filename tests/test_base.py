"""The plug-in contract (controllers/base.py) against hand computations: the data classes, the friction
law and its split, the nominal model against a Lagrangian computed here by finite differences, the
parameter declarations with their exact messages, and ControllerBase's constructor.

Written for the mutation run (docs/mutation.md): each test pins a behaviour the rest of the suite
only used in passing.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tt3000.controllers.base import (
    ArmInfo,
    ConfigError,
    ControllerBase,
    FrictionLaw,
    JointState,
    NominalModel,
    Param,
    Reference,
)

LAW = FrictionLaw(fv_minus=[11.0, 7.0], fv_plus=[10.0, 8.0], fc_minus=[-7.0, -4.0], fc_plus=[8.0, 5.0])


def message(exc_info) -> str:
    return str(exc_info.value)


# -- JointState, Reference ----------------------------------------------------------------------------


def test_joint_state_copies_into_read_only_float_arrays():
    q_in, qd_in = [1, 2], np.array([0.5, -0.5])
    st = JointState(q_in, qd_in)
    assert st.q.dtype == np.float64 and st.qd.dtype == np.float64
    np.testing.assert_array_equal(st.q, [1.0, 2.0])
    np.testing.assert_array_equal(st.qd, [0.5, -0.5])
    assert not st.q.flags.writeable and not st.qd.flags.writeable
    qd_in[0] = 99.0  # a copy: the caller's array does not reach the state
    assert st.qd[0] == 0.5
    with pytest.raises(ValueError):
        st.q[0] = 3.0
    st2 = JointState([[1.0], [2.0]], [0.0, 0.0])  # reshaped to (n,)
    assert st2.q.shape == (2,)


def test_joint_state_and_reference_shape_messages():
    with pytest.raises(ValueError) as e:
        JointState([0.0, 0.0], [0.0, 0.0, 0.0])
    assert message(e) == "JointState.qd: expected shape (2,), got (3,)"
    with pytest.raises(ValueError) as e:
        Reference([0.0, 0.0], [0.0], [0.0, 0.0])
    assert message(e) == "Reference.qd_m: expected shape (2,), got (1,)"
    with pytest.raises(ValueError) as e:
        Reference([0.0, 0.0], [0.0, 0.0], [0.0, 0.0, 1.0])
    assert message(e) == "Reference.qdd_m: expected shape (2,), got (3,)"


def test_reference_holds_each_array_read_only():
    ref = Reference([1.0, 2.0], [3.0, 4.0], [5.0, 6.0])
    np.testing.assert_array_equal(ref.q_m, [1.0, 2.0])
    np.testing.assert_array_equal(ref.qd_m, [3.0, 4.0])
    np.testing.assert_array_equal(ref.qdd_m, [5.0, 6.0])
    assert not (ref.q_m.flags.writeable or ref.qd_m.flags.writeable or ref.qdd_m.flags.writeable)


def test_read_only_vectors_are_kept_and_anything_else_is_copied():
    """The runner's arrays (read-only float64 vectors, owner read-only too) are used as given, so a state costs
    no copy; a writable array, a read-only view of a writable one, or another dtype is copied first, so
    the caller's later writes cannot reach the state."""
    q, qd = np.array([1.0, 2.0]), np.array([3.0, 4.0])
    q.flags.writeable = qd.flags.writeable = False
    st = JointState(q, qd)
    assert st.q is q and st.qd is qd
    rows = np.array([[0.0, 1.0], [2.0, 3.0], [4.0, 5.0]])
    rows.flags.writeable = False
    ref = Reference(rows[0], rows[1], rows[2])
    assert np.shares_memory(ref.q_m, rows) and np.shares_memory(ref.qdd_m, rows)
    owner = np.array([5.0, 6.0])
    view = owner[:]
    view.flags.writeable = False
    for given in (np.array([5.0, 6.0]), view, np.array([5, 6]), np.array([5.0, 6.0], dtype=np.float32)):
        st = JointState(given, [0.0, 0.0])
        assert st.q is not given and not np.shares_memory(st.q, owner) and not st.q.flags.writeable
    owner[0] = -1.0
    np.testing.assert_array_equal(JointState(view, [0.0, 0.0]).q, [-1.0, 6.0])  # copied when built
    with pytest.raises(ValueError, match=r"JointState.qd: expected shape \(2,\), got \(3,\)"):
        JointState(q, np.zeros(3))


# -- friction --------------------------------------------------------------------------------------


@pytest.mark.parametrize("qd, want", [
    ([0.5, -2.0], [10.0 * 0.5 + 8.0, 7.0 * -2.0 - 4.0]),
    ([-0.5, 2.0], [11.0 * -0.5 - 7.0, 8.0 * 2.0 + 5.0]),
    ([0.0, 0.0], [0.0, 0.0]),  # undefined at rest: 0
])
def test_friction_torque_by_direction(qd, want):
    np.testing.assert_allclose(LAW.torque(qd), want, rtol=1e-15)


def test_friction_scaled_multiplies_every_coefficient():
    s = LAW.scaled([2.0, 0.5])
    np.testing.assert_array_equal(s.fv_minus, [22.0, 3.5])
    np.testing.assert_array_equal(s.fv_plus, [20.0, 4.0])
    np.testing.assert_array_equal(s.fc_minus, [-14.0, -2.0])
    np.testing.assert_array_equal(s.fc_plus, [16.0, 2.5])
    np.testing.assert_allclose(LAW.scaled(3.0).torque([1.0, -1.0]), 3.0 * LAW.torque([1.0, -1.0]))


def test_friction_parts_rebuild_the_law():
    p = LAW.parts()
    np.testing.assert_array_equal(p.viscous, [10.5, 7.5])
    np.testing.assert_array_equal(p.coulomb, [7.5, 4.5])
    np.testing.assert_array_equal(p.viscous_asym, [-0.5, 0.5])
    np.testing.assert_array_equal(p.offset, [0.5, 0.5])
    for v in (np.array([0.7, -1.3]), np.array([-0.2, 2.5])):
        rebuilt = p.viscous * v + p.coulomb * np.sign(v) + p.viscous_asym * np.abs(v) + p.offset
        np.testing.assert_allclose(rebuilt, LAW.torque(v), rtol=1e-14)


def test_friction_fields_are_read_only_float_arrays():
    law = FrictionLaw([1, 2], [3, 4], [-5, -6], [7, 8])
    for name in ("fv_minus", "fv_plus", "fc_minus", "fc_plus"):
        a = getattr(law, name)
        assert a.dtype == np.float64 and not a.flags.writeable


# -- the nominal model against a Lagrangian -------------------------------------------------------------

MODEL = NominalModel(a1=0.65, a2=0.2, a3=0.33, a4=0.25, friction=LAW, link_lengths=(0.4, 0.3))


def _M(q2, a1=0.65, a2=0.2, a3=0.33, a4=0.25):
    c = math.cos(q2)
    return np.array([[a1 + 2 * a3 * c, a2 + a3 * c], [a2 + a3 * c, a4]])


def _bias_from_lagrangian(q, qd, h=1e-6):
    """h_i = sum_jk (dM_ij/dq_k - 1/2 dM_jk/dq_i) qd_j qd_k with dM/dq by central differences."""
    dM = [np.zeros((2, 2)), (_M(q[1] + h) - _M(q[1] - h)) / (2 * h)]  # M depends on q2 only
    out = np.zeros(2)
    for i in range(2):
        for j in range(2):
            for k in range(2):
                out[i] += (dM[k][i, j] - 0.5 * dM[i][j, k]) * qd[j] * qd[k]
    return out


def test_nominal_model_mass_matrix_bias_and_inverse_dynamics():
    rng = np.random.default_rng(5)
    assert MODEL.n == 2
    for _ in range(20):
        q, qd, qdd = rng.uniform(-2, 2, 2), rng.uniform(-3, 3, 2), rng.uniform(-5, 5, 2)
        np.testing.assert_allclose(MODEL.mass_matrix(q), _M(q[1]), rtol=1e-15)
        np.testing.assert_allclose(MODEL.bias(q, qd), _bias_from_lagrangian(q, qd), rtol=1e-7, atol=1e-9)
        want = _M(q[1]) @ qdd + _bias_from_lagrangian(q, qd)
        np.testing.assert_allclose(MODEL.inverse_dynamics(q, qd, qdd, friction=False), want, rtol=1e-7, atol=1e-8)
        np.testing.assert_allclose(MODEL.inverse_dynamics(q, qd, qdd), want + LAW.torque(qd), rtol=1e-7, atol=1e-8)


def test_with_payload_is_a_point_mass_at_the_flange():
    """A point mass m at distance l1 + l2 (arm straight): its inertia about T1 is m (l1 + l2)^2 =
    m (l1^2 + l2^2) + 2 m l1 l2 = the change of M11 at q2 = 0; about T2 it is m l2^2."""
    m = 2.0
    loaded = MODEL.with_payload(m)
    l1, l2 = 0.4, 0.3
    assert loaded.a1 == pytest.approx(0.65 + m * (l1**2 + l2**2))
    assert loaded.a2 == pytest.approx(0.2 + m * l2**2)
    assert loaded.a3 == pytest.approx(0.33 + m * l1 * l2)
    assert loaded.a4 == pytest.approx(0.25 + m * l2**2)
    dM = loaded.mass_matrix([0.0, 0.0]) - MODEL.mass_matrix([0.0, 0.0])
    assert dM[0, 0] == pytest.approx(m * (l1 + l2) ** 2)
    assert dM[1, 1] == pytest.approx(m * l2**2)
    assert loaded.friction is LAW and loaded.link_lengths == (0.4, 0.3)


def test_arm_info_n_is_the_number_of_joints():
    arm = ArmInfo(("a", "b", "c"), 0.001, np.full(3, np.inf), np.zeros((3, 2)), np.ones(3), MODEL, 2.0)
    assert arm.n == 3 and dict(arm.extra) == {}


# -- Param -------------------------------------------------------------------------------------------


@pytest.mark.parametrize("param, value, want", [
    (Param("a", "", kind="str"), 3, "parameter 'x': expected a string, got 3"),
    (Param("a", "", kind="str", choices=("a", "b")), "c", "parameter 'x': 'c' is not one of 'a', 'b'"),
    (Param(True, "", kind="bool"), 1, "parameter 'x': expected true or false, got 1"),
    (Param(1, "", kind="int"), 1.5, "parameter 'x': expected an integer, got 1.5"),
    (Param(1, "", kind="int"), True, "parameter 'x': expected an integer, got True"),
    (Param(1, "", kind="int", low=2), 1, "parameter 'x': 1 is below the allowed minimum 2"),
    (Param(1.0, "", high=2.5), 3.0, "parameter 'x': 3 is above the allowed maximum 2.5"),
    (Param(1.0, ""), "1", "parameter 'x': expected a number, got '1'"),
    (Param(1.0, ""), False, "parameter 'x': expected a number, got False"),
    (Param(1.0, ""), math.inf, "parameter 'x': expected a finite number, got inf"),
    (Param(1.0, "", kind="vector", low=0.0), [1.0, -1.0], "parameter 'x': -1 is below the allowed minimum 0"),
    (Param(1.0, "", kind="vector"), "a", "parameter 'x': expected a number, got 'a'"),
    (Param((1.0,), "", kind="list"), [], "parameter 'x': expected a non-empty list of numbers"),
    (Param((1.0,), "", kind="list"), 2.0, "parameter 'x': expected a list of numbers, got 2.0"),
])
def test_param_coerce_messages(param, value, want):
    with pytest.raises(ConfigError) as e:
        param.coerce("x", value)
    assert message(e) == want


def test_a_param_of_an_unknown_kind_is_refused_when_declared():
    with pytest.raises(ConfigError) as e:
        Param(1.0, "", kind="matrix")
    assert message(e) == ("Param: unknown kind 'matrix' in its declaration; one of float, int, bool, str, vector, "
                          "list")


def test_param_coerce_values():
    assert Param("a", "", kind="str", choices=("a", "b")).coerce("x", "b") == "b"
    assert Param("a", "", kind="str").coerce("x", "anything") == "anything"
    assert Param(True, "", kind="bool").coerce("x", False) is False
    v = Param(1, "", kind="int", low=0, high=3).coerce("x", np.int64(3))
    assert v == 3 and type(v) is int
    assert Param(1, "", kind="int", low=0).coerce("x", 0) == 0  # the bounds are closed
    f = Param(1.0, "", low=0.5, high=2.0).coerce("x", 2)
    assert f == 2.0 and type(f) is float
    assert Param(1.0, "", low=0.5).coerce("x", 0.5) == 0.5
    assert Param(1.0, "", kind="vector").coerce("x", 3) == 3.0
    assert Param(1.0, "", kind="vector").coerce("x", [3]) == 3.0  # one entry is a scalar
    assert Param(1.0, "", kind="vector").coerce("x", (1, 2)) == (1.0, 2.0)
    assert Param(1.0, "", kind="vector").coerce("x", np.array([1.0, 2.0])) == (1.0, 2.0)
    assert Param((1.0,), "", kind="list").coerce("x", [4]) == (4.0,)  # a list stays a tuple
    assert Param((1.0,), "", kind="list", high=5.0).coerce("x", [5.0, 1.0]) == (5.0, 1.0)
    assert Param(1.0, "").coerce("x", np.float32(0.5)) == 0.5


# -- ControllerBase ----------------------------------------------------------------------------------


class Demo(ControllerBase):
    name = "demo"
    params = {"k": Param(1.0, "gain", kind="vector", low=0.0), "mode": Param("a", "mode", kind="str", choices=("a", "b"))}
    presets = {"fast": {"k": 5.0}, "slow": {"k": 0.5, "mode": "b"}}


class Plain(ControllerBase):
    params = {"k": Param(2.0, "gain")}


def test_controller_base_defaults_presets_and_explicit_values():
    assert Demo().p == {"k": 1.0, "mode": "a", "gains": "default"}
    assert Demo(gains="fast").p == {"k": 5.0, "mode": "a", "gains": "fast"}
    assert Demo(gains="slow").p == {"k": 0.5, "mode": "b", "gains": "slow"}
    assert Demo(gains="slow", k=[1.0, 2.0]).p["k"] == (1.0, 2.0)  # explicit beats the preset
    assert Plain().p == {"k": 2.0}  # no presets: no 'gains'
    assert Demo().arm is None


def test_controller_base_messages():
    with pytest.raises(ConfigError) as e:
        Demo(kk=1.0, a=2)
    assert message(e) == "Demo: unknown parameter 'a', 'kk'; allowed: gains, k, mode"
    with pytest.raises(ConfigError) as e:
        Plain(gains="fast")
    assert message(e) == "Plain: unknown parameter 'gains'; allowed: k"

    class Nothing(ControllerBase):
        pass

    with pytest.raises(ConfigError) as e:
        Nothing(k=1)
    assert message(e) == "Nothing: unknown parameter 'k'; allowed: (none)"
    with pytest.raises(ConfigError) as e:
        Demo(gains="medium")
    assert message(e) == "parameter 'gains': 'medium' is not one of 'default', 'fast', 'slow'"
    with pytest.raises(ConfigError) as e:
        Demo(k=[1.0, 2.0, 3.0]).vector("k", 2)
    assert message(e) == "parameter 'k': expected one number or 2 (one per joint), got 3"


def test_declared_params_adds_gains_only_with_presets():
    d = Demo.declared_params()
    assert sorted(d) == ["gains", "k", "mode"]
    assert d["gains"].kind == "str" and d["gains"].choices == ("default", "fast", "slow")
    assert d["gains"].default == "default" and d["gains"].doc == "named gain preset"
    assert sorted(Plain.declared_params()) == ["k"]
    assert Plain.declared_params() is not Plain.params  # a copy


def test_vector_broadcasts_a_scalar_and_keeps_a_list():
    v = Demo(k=3.0).vector("k", 2)
    assert v.dtype == np.float64
    np.testing.assert_array_equal(v, [3.0, 3.0])
    np.testing.assert_array_equal(Demo(k=[1.0, 2.0]).vector("k", 2), [1.0, 2.0])
    np.testing.assert_array_equal(Demo(k=4).vector("k", 3), [4.0, 4.0, 4.0])


def test_base_lifecycle_defaults():
    c = Plain()
    arm = object()
    c.configure(arm)
    assert c.arm is arm
    assert c.reset(0.0, JointState([0.0], [0.0])) is None
    assert c.telemetry() == {}
    with pytest.raises(NotImplementedError):
        c.update(0.0, 0.001, JointState([0.0], [0.0]), Reference([0.0], [0.0], [0.0]))


# -- added after the first full mutation run (docs/mutation.md) ---------------------------------------


@pytest.mark.parametrize("kind, value", [("vector", [1.0, "x"]), ("list", (2.0, math.inf))])
def test_a_bad_element_of_a_vector_or_list_parameter_is_reported_under_the_parameters_name(kind, value):
    p = Param((1.0, 1.0), "two numbers", kind=kind)
    with pytest.raises(ConfigError) as exc:
        p.coerce("gains_of_joints", value)
    assert str(exc.value).startswith("parameter 'gains_of_joints': expected a")


def test_parameters_and_scenario_keys_share_one_vocabulary_of_kinds():
    """Param and the scenario's Key name their kinds from controllers.kinds, and refuse any other name."""
    from tt3000.controllers.kinds import KEY_KINDS, KINDS, PARAM_KINDS
    from tt3000.runner.config.scenario import SCHEMA, Key

    assert set(PARAM_KINDS) <= set(KINDS) and set(KEY_KINDS) <= set(KINDS)
    assert {k.kind for k in SCHEMA} <= set(KEY_KINDS)
    assert {"vector", "str"} <= set(PARAM_KINDS) & {k.kind for k in SCHEMA}  # the per-joint and string kinds: one name
    with pytest.raises(ValueError, match=r"scenario key 'plant.x': unknown kind 'vec' in its declaration"):
        Key("plant", "x", "vec", [1.0, 1.0], "", "")
    with pytest.raises(ValueError, match="choices need the kind 'str'"):
        Key("", "x", "int", 1, "", "", choices=("a",))
