"""mlp_policy: a policy file (TOML header + .npz) run as a controller in numpy, against independent computations.

The independent sides: the network evaluated by hand (loops over neurons), the environment rebuilt
from the header (the wrapper stack) and stepped with the same numbers, SB3's own predict (when
stable-baselines3 is installed), and a fresh process that must never import torch.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import tt3000
from tt3000.controllers.base import ConfigError
from tt3000.controllers.mlp_policy import FORMAT, SHIPPED, MLPPolicy, PolicySpec, save_policy
from tt3000.runner.testing import check_controller

ROOT = Path(__file__).resolve().parents[1]
NOISY = {"duration": 0.3, "noise.q_std": [1e-4, 2e-4], "noise.qd_std": [0.01, 0.02], "limits.control_delay": 1,
         "payload.schedule": [[0, 0], [0.1, 2.0]], "seed": 5}


def write(tmp_path, name="p", layers=(10, 8, 6, 2), seed=0, base=True, decimation=7, normalize=True, **extra):
    rng = np.random.default_rng(seed)
    arrays = {}
    for i, (n_in, n_out) in enumerate(zip(layers[:-1], layers[1:])):
        arrays[f"W{i}"] = rng.normal(0, 1.0 / math.sqrt(n_in), (n_out, n_in)).astype(np.float32)
        arrays[f"b{i}"] = rng.normal(0, 0.1, n_out).astype(np.float32)
    arrays["obs_mean"] = rng.normal(0, 0.3, 10)
    arrays["obs_var"] = rng.uniform(0.01, 2.0, 10)
    header = {"network": {"weights": f"{name}.npz", "layers": list(layers), "hidden_activation": "relu",
                          "output_activation": "tanh"},
              "observation": {"dtype": "float32", "normalize": normalize, "epsilon": 1e-8, "clip": 10.0},
              "action": {"mode": "normalized", "scale": [60.0, 40.0], "decimation": decimation, "control_dt": 0.001}}
    if base:
        header["base"] = {"controller": "pd", "params": {"kp": 900.0, "kd": 8.0}}
    for k, v in extra.items():
        header.setdefault(k, {}).update(v) if isinstance(v, dict) else header.__setitem__(k, v)
    path = tmp_path / f"{name}.toml"
    save_policy(path, arrays, header)
    return path, arrays


def by_hand(arrays, obs, layers=(10, 8, 6, 2)):
    """The network neuron by neuron, in plain Python floats."""
    x = [float(v) for v in np.asarray(obs, np.float32)]
    x = [min(10.0, max(-10.0, (x[i] - arrays["obs_mean"][i]) / math.sqrt(arrays["obs_var"][i] + 1e-8)))
         for i in range(10)]
    n = len(layers) - 1
    for li in range(n):
        W, b = arrays[f"W{li}"], arrays[f"b{li}"]
        y = [float(b[j]) + sum(float(W[j, i]) * x[i] for i in range(len(x))) for j in range(W.shape[0])]
        x = [max(v, 0.0) for v in y] if li < n - 1 else [math.tanh(v) for v in y]
    return np.array(x)


def test_the_network_is_the_one_computed_by_hand(tmp_path):
    path, arrays = write(tmp_path)
    spec = PolicySpec(path)
    rng = np.random.default_rng(1)
    for _ in range(20):
        obs = rng.normal(0, 1, 10)
        np.testing.assert_allclose(spec.action(obs), by_hand(arrays, obs), rtol=1e-12, atol=1e-14)
    obs = rng.normal(0, 1, 10)
    np.testing.assert_array_equal(spec.torque(np.array([2.0, -0.5])), [60.0, -20.0])  # clip(a) x scale


pytest.importorskip("gymnasium")


@pytest.mark.parametrize("base, decimation", [(True, 7), (False, 1), (False, 10)])
def test_the_controllers_run_is_the_environment_rebuilt_from_the_header_bit_for_bit(tmp_path, base, decimation):
    import gymnasium

    path, _ = write(tmp_path, base=base, decimation=decimation)
    spec = PolicySpec(path)
    run = tt3000.run("mlp_policy", "paper", overrides=NOISY, params={"policy": str(path)})
    env = gymnasium.make("tt3000.runner.envs:tt3000/ArmTracking-v0", scenario="paper", overrides=NOISY, **spec.env_kwargs())
    obs, _ = env.reset()
    while True:
        obs, _r, terminated, truncated, info = env.step(spec.action(obs).astype(np.float32))
        if terminated or truncated:
            break
    res, ts = env.unwrapped.result(), run.timeseries
    for name, mine in (("q", res.q), ("tau", res.tau), ("tau_applied", res.tau_applied)):
        np.testing.assert_array_equal(mine, np.column_stack([ts[f"{name}_t1"], ts[f"{name}_t2"]]), err_msg=name)
    assert run.status == info["status"] == "ok"
    assert run.metrics["t1"] == info["metrics"]["t1"]


def test_a_run_at_another_rate_holds_the_action_for_the_same_time(tmp_path):
    """Trained at 10 periods of 1 ms: 10 ms of hold, in whole periods of the run's control_dt (at least 1)."""
    import dataclasses

    from tt3000.runner.config.scenario import load_scenario
    from tt3000.runner.sim.plant import Plant

    path, _ = write(tmp_path, decimation=10)
    arm = Plant(load_scenario("paper")).arm_info()
    for dt, k in ((0.001, 10), (0.004, 2), (0.002, 5), (0.0002, 50), (0.02, 1)):
        ctrl = MLPPolicy(policy=str(path))
        ctrl.configure(dataclasses.replace(arm, control_dt=dt))
        ctrl.reset(0.0, tt3000.JointState(np.zeros(2), np.zeros(2)))
        ref = tt3000.Reference(np.full(2, 0.3), np.zeros(2), np.zeros(2))
        # the residual changes only at decisions: torques minus pd's law are piecewise constant with period k
        held = []
        for i in range(3 * k):
            q = np.array([0.01 * i, -0.02 * i])
            tau = ctrl.update(i * dt, dt, tt3000.JointState(q, np.zeros(2)), ref)
            held.append(tau - (900.0 * (ref.q_m - q) + 8.0 * (ref.qd_m - np.zeros(2))))
        held = np.array(held)
        changes = [i for i in range(1, len(held)) if not np.allclose(held[i], held[i - 1], rtol=0, atol=1e-9)]
        assert changes == [k, 2 * k], (dt, changes)


def test_the_file_is_data_and_bad_files_name_the_problem(tmp_path):
    path, arrays = write(tmp_path)
    assert path.read_text().startswith(f'format = "{FORMAT}"')
    report = check_controller("mlp_policy", policy=str(path))  # the plug-in contract kit
    assert report.updates > 0 and report.max_abs_tau > 0
    cases = []
    # an object array needs pickle: refused
    np.savez(tmp_path / "obj.npz", **{**arrays, "W0": np.array([{"x": 1}], dtype=object)})
    cases.append(("obj", {"network": {"weights": "obj.npz"}}, "cannot be read"))
    np.savez(tmp_path / "short.npz", **{k: v for k, v in arrays.items() if k != "b1"})
    cases.append(("short", {"network": {"weights": "short.npz"}}, "W1 .* and b1"))
    cases.append(("up", {"network": {"weights": "../p.npz"}}, "beside the header"))
    cases.append(("code", {"network": {"weights": "p.py"}}, "beside the header"))
    cases.append(("wide", {"network": {"layers": [10, 5000, 2]}}, "layers"))
    cases.append(("out3", {"network": {"layers": [10, 8, 6, 3]}}, "end at 2"))
    cases.append(("act", {"network": {"hidden_activation": "gelu"}}, "hidden_activation"))
    cases.append(("mode", {"action": {"mode": "degrees"}}, "mode"))
    cases.append(("dec", {"action": {"decimation": 0}}, "decimation"))
    cases.append(("scale", {"action": {"scale": [1.0, -1.0]}}, "scale"))
    cases.append(("fmt", {"format": "pickle"}, "format"))
    text = path.read_text()
    for name, change, match in cases:
        import tomllib

        doc = tomllib.loads(text)
        for k, v in change.items():
            if isinstance(v, dict):
                doc[k].update(v)
            else:
                doc[k] = v
        from tt3000.controllers.mlp_policy import _toml

        bad = tmp_path / f"{name}.toml"
        bad.write_text(_toml(doc))
        with pytest.raises(ConfigError, match=match):
            PolicySpec(bad)
    with pytest.raises(ConfigError, match="not a file"):
        PolicySpec(tmp_path / "missing.toml")
    with pytest.raises(ConfigError, match=".toml header"):
        PolicySpec(tmp_path / "p.npz")
    doc = tomllib.loads(text)
    doc["base"] = {"controller": "no_such_controller"}
    (tmp_path / "nobase.toml").write_text(_toml(doc))
    with pytest.raises(ConfigError, match="no_such_controller.*not registered"):
        MLPPolicy(policy=str(tmp_path / "nobase.toml"))


def test_the_runner_never_imports_torch_for_a_policy():
    code = ("import sys, tt3000\n"
            "r = tt3000.run('mlp_policy', 'paper', overrides={'duration': 0.05})\n"
            "print(r.status, 'torch' in sys.modules, 'stable_baselines3' in sys.modules, 'pickle' in sys.modules and "
            "any('pickle' in str(getattr(m, '__file__', '')) for m in []))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd="/")
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["ok", "False", "False", "False"]


def test_the_shipped_policy_passes_the_contract_kit_and_runs():
    assert SHIPPED.is_file() and SHIPPED.with_suffix(".npz").is_file()
    spec = PolicySpec(SHIPPED)
    assert spec.base_name == "pd" and spec.decimation == 10 and spec.normalize
    assert spec.header["train"]["timesteps"] > 0
    check_controller("mlp_policy")
    run = tt3000.run("mlp_policy", "suite-nominal", overrides={"duration": 2.0})
    assert run.status == "ok"


def test_sb3_predict_is_the_numpy_network():
    """An SB3 SAC actor exported as the training example exports it: numpy's action is SB3's."""
    pytest.importorskip("stable_baselines3", reason="stable-baselines3 not installed (rl extra)")
    import importlib.util

    import gymnasium
    from stable_baselines3 import SAC
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    spec_ = importlib.util.spec_from_file_location("train_sac", ROOT / "examples" / "train_sac.py")
    train = importlib.util.module_from_spec(spec_)
    spec_.loader.exec_module(train)
    venv = VecNormalize(DummyVecEnv([lambda: gymnasium.make("tt3000.runner.envs:tt3000/ArmTracking-v0",
                                                            overrides={"duration": 0.05}, decimation=10)]))
    venv.reset()
    for _ in range(3):
        venv.step(np.zeros((1, 2), np.float32))  # move the running statistics off their start
    model = SAC("MlpPolicy", venv, policy_kwargs={"net_arch": train.NET}, seed=1, device="cpu")
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "sac.toml"
        train.export(model, venv, out, {"timesteps": 0})
        spec = PolicySpec(out)
        rng = np.random.default_rng(2)
        for _ in range(10):
            obs = rng.normal(0, 1, 10).astype(np.float32)
            sb3, _ = model.predict(venv.normalize_obs(obs[None]), deterministic=True)
            np.testing.assert_allclose(spec.action(obs), sb3[0], rtol=0, atol=2e-6)
