"""Policies as controllers (controllers/policy.py, linear_policy.py) without a simulation: the observation's
order, the class policy_controller builds, the output conversion, and every message of the weights reader.
Written for the mutation run (docs/mutation.md)."""

from __future__ import annotations

import numpy as np
import pytest

from tt3000.controllers.base import ArmInfo, ConfigError, JointState, NominalModel, Param, Reference
from tt3000.controllers.linear_policy import LinearPolicy, _bias, _matrix, pd_weights, read_weights
from tt3000.controllers.policy import OBSERVATION_LABELS, PolicyController, observation, policy_controller

ST = JointState([1.0, 2.0], [3.0, 4.0])
REF = Reference([5.0, 6.0], [7.0, 8.0], [9.0, 10.0])


def message(exc_info) -> str:
    return str(exc_info.value)


def test_observation_order_and_labels():
    obs = observation(ST, REF)
    np.testing.assert_array_equal(obs, np.arange(1.0, 11.0))
    assert obs.dtype == np.float64
    assert OBSERVATION_LABELS == ("q_t1", "q_t2", "qd_t1", "qd_t2", "q_m_t1", "q_m_t2", "qd_m_t1", "qd_m_t2",
                                  "qdd_m_t1", "qdd_m_t2")


def test_policy_controller_builds_a_named_class():
    def my_law(obs):
        """Half the reference position.

        More text."""
        return 0.5 * obs[4:6]

    cls = policy_controller(my_law, "my-fine_law")
    assert cls.__name__ == "MyFineLaw" and cls.name == "my-fine_law"
    assert cls.description == "Half the reference position."
    assert cls.__module__ == __name__
    assert cls.__doc__ == f"The policy {my_law.__qualname__} run as a controller."
    assert issubclass(cls, PolicyController) and cls.params == {}
    out = cls().update(0.0, 0.001, ST, REF)
    np.testing.assert_array_equal(out, [2.5, 3.0])
    assert policy_controller(my_law, "x", description="given").description == "given"
    assert policy_controller(lambda obs: obs[:2], "__").__name__ == "Policy"
    assert policy_controller(lambda obs: obs[:2], "lam").description == "policy lam"


def test_policy_controller_passes_declared_params():
    def scaled(obs, gain):
        return gain * obs[0:2]

    cls = policy_controller(scaled, "scaled", params={"gain": Param(2.0, "gain")})
    np.testing.assert_array_equal(cls().update(0.0, 0.001, ST, REF), [2.0, 4.0])
    np.testing.assert_array_equal(cls(gain=3.0).update(0.0, 0.001, ST, REF), [3.0, 6.0])
    assert sorted(cls.params) == ["gain"]


def test_policy_controller_messages():
    with pytest.raises(TypeError) as e:
        policy_controller(3, "three")
    assert message(e) == "policy_controller: fn must be callable, got int"
    for bad in ("", "  ", 5):
        with pytest.raises(TypeError) as e:
            policy_controller(lambda obs: obs, bad)
        assert message(e) == "policy_controller: name must be a non-empty string"

    class NoPolicy(PolicyController):
        pass

    with pytest.raises(NotImplementedError) as e:
        NoPolicy().policy(np.zeros(10))
    assert message(e) == "NoPolicy: implement policy(obs) -> torques (2,) N m"


def test_update_converts_numbers_to_float64_and_passes_anything_else():
    as32 = policy_controller(lambda obs: obs[:2].astype(np.float32), "f32")
    out = as32().update(0.0, 0.001, ST, REF)
    assert out.dtype == np.float64
    np.testing.assert_array_equal(out, [1.0, 2.0])
    ints = policy_controller(lambda obs: [1, 2], "ints")
    out = ints().update(0.0, 0.001, ST, REF)
    assert out.dtype == np.float64 and out.tolist() == [1.0, 2.0]
    unsigned = policy_controller(lambda obs: np.array([1, 2], dtype=np.uint8), "u8")
    assert unsigned().update(0.0, 0.001, ST, REF).dtype == np.float64
    text = ["a", "b"]
    assert policy_controller(lambda obs: text, "text")().update(0.0, 0.001, ST, REF) is text
    flags = np.array([True, False])
    assert policy_controller(lambda obs: flags, "flags")().update(0.0, 0.001, ST, REF) is flags


# -- linear_policy ------------------------------------------------------------------------------------


def test_pd_weights_is_the_pd_law():
    kp, kd = 300.0, 7.0
    W = pd_weights(kp, kd)
    obs = observation(ST, REF)
    np.testing.assert_allclose(W @ obs, kp * (REF.q_m - ST.q) + kd * (REF.qd_m - ST.qd), rtol=1e-15)
    np.testing.assert_array_equal(pd_weights()[:, :8], pd_weights(1500.0, 20.0)[:, :8])
    assert np.count_nonzero(W) == 8
    np.testing.assert_array_equal(LinearPolicy().weights[1], [0.0, 0.0])


def test_linear_policy_from_parameters():
    W = np.arange(20.0).reshape(2, 10) / 10
    pol = LinearPolicy(W=W.ravel().tolist(), b=[1.0, -1.0])
    np.testing.assert_array_equal(pol.weights[0], W)
    obs = observation(ST, REF)
    np.testing.assert_allclose(pol.update(0.0, 0.001, ST, REF), W @ obs + [1.0, -1.0], rtol=1e-15)
    np.testing.assert_array_equal(LinearPolicy(b=2.0).weights[1], [2.0, 2.0])
    Wr, br = pol.weights
    assert not Wr.flags.writeable and not br.flags.writeable
    with pytest.raises(ConfigError) as e:
        LinearPolicy(W=[1.0] * 19)
    assert message(e) == ("parameter 'W': W must be 2 x 10 numbers (2 rows of 10, or 20 row by row), got (19,)")
    with pytest.raises(ConfigError) as e:
        LinearPolicy(b=[1.0, 2.0, 3.0])
    assert message(e) == "parameter 'b': b must be 2 finite numbers (N m), got (1.0, 2.0, 3.0)"


def test_matrix_and_bias_checks():
    np.testing.assert_array_equal(_matrix(np.ones((2, 10)), "w"), np.ones((2, 10)))
    with pytest.raises(ConfigError) as e:
        _matrix(np.ones((4, 5)), "w")
    assert message(e) == "w: W must be 2 x 10 numbers (2 rows of 10, or 20 row by row), got (4, 5)"
    with pytest.raises(ConfigError) as e:
        _matrix(np.ones((2, 10, 1)), "w")
    assert "got (2, 10, 1)" in message(e)
    with pytest.raises(ConfigError) as e:
        _matrix("twenty", "w")
    assert message(e) == "w: W must be 2 x 10 numbers (2 rows of 10, or 20 row by row), got str"
    bad = np.ones(20)
    bad[3] = np.nan
    with pytest.raises(ConfigError) as e:
        _matrix(bad, "w")
    assert message(e) == "w: W has non-finite entries"
    with pytest.raises(ConfigError) as e:
        _bias("ab", "w")
    assert message(e) == "w: b must be 2 finite numbers (N m), got 'ab'"
    with pytest.raises(ConfigError) as e:
        _bias([1.0, np.inf], "w")
    assert message(e) == "w: b must be 2 finite numbers (N m), got [1.0, inf]"
    np.testing.assert_array_equal(_bias([[1.0], [2.0]], "w"), [1.0, 2.0])


def _toml(path, body):
    path.write_text(body)
    return path


def test_read_weights_messages(tmp_path):
    W = np.arange(20.0).reshape(2, 10)
    flat = ", ".join(str(v) for v in W.ravel())
    ok = _toml(tmp_path / "ok.TOML", f"[params]\nW = [{flat}]\nb = [1.0, 2.0]\n")
    Wr, br = read_weights(ok)  # the suffix in any case
    np.testing.assert_array_equal(Wr, W)
    np.testing.assert_array_equal(br, [1.0, 2.0])
    qualified = _toml(tmp_path / "q.toml", 'controller = "tt3000.controllers.linear_policy:LinearPolicy"\n'
                      f"[params]\nW = [{flat}]\nb = [0.0, 0.0]\n")
    np.testing.assert_array_equal(read_weights(str(qualified))[0], W)
    np.savez(tmp_path / "ok.npz", W=W, b=np.array([3.0, 4.0]))
    np.testing.assert_array_equal(read_weights(tmp_path / "ok.npz")[1], [3.0, 4.0])

    def err(path):
        with pytest.raises(ConfigError) as e:
            read_weights(path)
        return message(e)

    where = f"parameter 'weights': {str(tmp_path / 'x.toml')!r}"
    assert err(tmp_path / "x.toml") == f"{where} is not a file (give an .npz or .toml weights file; relative to the working directory)"
    _toml(tmp_path / "x.toml", "controller = 'x'\n")
    assert err(tmp_path / "x.toml") == f"{where} has no [params] table with W and b"
    _toml(tmp_path / "x.toml", "controller = 'pd'\n[params]\nW = 1\n")
    assert err(tmp_path / "x.toml") == f"{where} is for controller 'pd', not linear_policy"
    _toml(tmp_path / "x.toml", "[params]\nW = 1\nb = 2\nc = 3\nd = 4\n")
    assert err(tmp_path / "x.toml") == f"{where}: unknown key(s) c, d in [params]; allowed: W, b"
    _toml(tmp_path / "x.toml", "[params]\n")
    assert err(tmp_path / "x.toml") == f"{where}: [params] has no W, b"
    _toml(tmp_path / "x.toml", "[params]\nW = 1\n")
    assert err(tmp_path / "x.toml") == f"{where}: [params] has no b"
    _toml(tmp_path / "x.toml", "[params\n")
    assert err(tmp_path / "x.toml").startswith(f"{where} cannot be read: TOMLDecodeError: ")
    np.savez(tmp_path / "x.npz", b=np.zeros(2))
    where_npz = f"parameter 'weights': {str(tmp_path / 'x.npz')!r}"
    assert err(tmp_path / "x.npz") == f"{where_npz} has no array W (it has b)"
    np.savez(tmp_path / "x.npz")
    assert err(tmp_path / "x.npz") == f"{where_npz} has no array W, b (it has none)"
    (tmp_path / "y.npz").write_bytes(b"not a zip file")
    assert err(tmp_path / "y.npz").startswith(f"parameter 'weights': {str(tmp_path / 'y.npz')!r} cannot be read: ")
    (tmp_path / "w").write_text("")
    assert err(tmp_path / "w") == f"parameter 'weights': {str(tmp_path / 'w')!r}: unknown format (no suffix); expected .npz or .toml"
    (tmp_path / "w.json").write_text("{}")
    assert err(tmp_path / "w.json").endswith(": unknown format .json; expected .npz or .toml")


def test_linear_policy_file_or_parameters_not_both(tmp_path):
    np.savez(tmp_path / "w.npz", W=np.ones((2, 10)), b=np.zeros(2))
    for given, names in ((dict(W=[0.0] * 20), "W"), (dict(b=1.0), "b"), (dict(W=[0.0] * 20, b=1.0), "W and b")):
        with pytest.raises(ConfigError) as e:
            LinearPolicy(weights=str(tmp_path / "w.npz"), **given)
        assert message(e) == f"parameter 'weights': give either a weights file or {names}, not both"
    pol = LinearPolicy(weights=str(tmp_path / "w.npz"))
    assert not pol.weights[0].flags.writeable


def test_linear_policy_configure_needs_two_joints():
    from tt3000.controllers.base import FrictionLaw

    law = FrictionLaw(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))
    nom = NominalModel(1.0, 1.0, 0.1, 1.0, law, (0.4, 0.3))
    arm3 = ArmInfo(("a", "b", "c"), 0.001, np.full(3, np.inf), np.zeros((3, 2)), np.ones(3), nom, 1.0)
    pol = LinearPolicy()
    with pytest.raises(ConfigError) as e:
        pol.configure(arm3)
    assert message(e) == "linear_policy: the weights are for 2 joints, the arm has 3"
    arm2 = ArmInfo(("a", "b"), 0.001, np.full(2, np.inf), np.zeros((2, 2)), np.ones(2), nom, 1.0)
    pol.configure(arm2)
    assert pol.arm is arm2


def test_weights_files_name_the_file_in_every_message(tmp_path):
    where = f"parameter 'weights': {str(tmp_path / 'w.npz')!r}"
    np.savez(tmp_path / "w.npz", W=np.ones((2, 10)), b=np.zeros(3))
    with pytest.raises(ConfigError) as e:
        read_weights(tmp_path / "w.npz")
    assert message(e) == f"{where}: b must be 2 finite numbers (N m), got array([0., 0., 0.])"
    where = f"parameter 'weights': {str(tmp_path / 'w.toml')!r}"
    _toml(tmp_path / "w.toml", "[params]\nW = [1.0, 2.0]\nb = [0.0, 0.0]\n")
    with pytest.raises(ConfigError) as e:
        read_weights(tmp_path / "w.toml")
    assert message(e) == f"{where}: W must be 2 x 10 numbers (2 rows of 10, or 20 row by row), got (2,)"
    flat = ", ".join(["1.0"] * 20)
    _toml(tmp_path / "w.toml", f"[params]\nW = [{flat}]\nb = [0.0]\n")
    with pytest.raises(ConfigError) as e:
        read_weights(tmp_path / "w.toml")
    assert message(e) == f"{where}: b must be 2 finite numbers (N m), got [0.0]"


def test_weights_files_never_unpickle(tmp_path):
    """allow_pickle=False: an .npz whose W is an object array (pickled) is refused, not loaded."""
    W = np.empty((2, 10), dtype=object)
    W[...] = 1.0
    np.savez(tmp_path / "w.npz", W=W, b=np.zeros(2))
    with pytest.raises(ConfigError) as e:
        read_weights(tmp_path / "w.npz")
    assert message(e).startswith(f"parameter 'weights': {str(tmp_path / 'w.npz')!r} cannot be read: ValueError: ")


def test_policy_controller_of_callables_without_a_qualname_or_a_module():
    class Gain:
        def __call__(self, obs):
            return 2.0 * obs[:2]

    cls = policy_controller(Gain(), "gain_law")
    assert cls.__doc__ == "The policy gain_law run as a controller."  # no __qualname__: the name
    assert cls.__module__ == __name__  # the instance's class's module
    np.testing.assert_array_equal(cls().update(0.0, 0.001, ST, REF), [2.0, 4.0])

    class Opaque:
        def __getattribute__(self, name):
            if name in ("__module__", "__qualname__"):
                raise AttributeError(name)
            return object.__getattribute__(self, name)

        def __call__(self, obs):
            return obs[:2]

    cls = policy_controller(Opaque(), "opaque")
    assert cls.__module__ == "tt3000.controllers.policy"  # type()'s default, not the callable's
    assert cls.description == "policy opaque"


def test_a_float64_output_is_passed_through_without_a_copy():
    """update runs at every control period: an output that is float64 already is returned as it is."""
    out = np.array([1.0, 2.0])
    assert policy_controller(lambda obs: out, "same")().update(0.0, 0.001, ST, REF) is out


def test_integer_weight_files_give_float_weights(tmp_path):
    np.savez(tmp_path / "w.npz", W=np.ones((2, 10), dtype=np.int64), b=np.array([1, 2]))
    W, b = read_weights(tmp_path / "w.npz")
    assert W.dtype == np.float64 and b.dtype == np.float64
    np.testing.assert_array_equal(b, [1.0, 2.0])
    np.savez(tmp_path / "x.npz", b=np.zeros(2), c=np.zeros(2))
    with pytest.raises(ConfigError) as e:
        read_weights(tmp_path / "x.npz")
    assert message(e) == f"parameter 'weights': {str(tmp_path / 'x.npz')!r} has no array W (it has b, c)"
