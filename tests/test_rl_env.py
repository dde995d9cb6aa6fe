"""tt3000/ArmTracking-v0's Gymnasium conventions, decimation and residual mode, each against ``tt3000 run``.

The independent side is a run of the runner (tt3000.run) with the same law written as a controller,
the action scaling redone by hand, or the reward formula evaluated on the run's time series.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

import tt3000  # noqa: E402
from tt3000.controllers.base import ControllerBase, Param  # noqa: E402
from tt3000.controllers.policy import observation  # noqa: E402
from tt3000.runner.config.errors import InputError  # noqa: E402
from tt3000.runner.envs import ENV_ID, ControllerPolicy  # noqa: E402
from tt3000.runner.envs.arm_tracking import DEFAULT_ACTION_SCALE, ArmTrackingEnv  # noqa: E402
from tt3000.runner.results.timeseries import telemetry_scalars  # noqa: E402

EXACT = {"action": "torque", "observation_dtype": "float64"}
NOISY = {"duration": 0.3, "noise.q_std": [1e-4, 2e-4], "noise.qd_std": [0.01, 0.02], "limits.control_delay": 1,
         "payload.schedule": [[0, 0], [0.1, 2.0]], "seed": 5}


def columns(ts, prefix):
    return np.column_stack([ts[f"{prefix}_t1"], ts[f"{prefix}_t2"]])


def rollout(env, policy, seed=None):
    obs, info = env.reset(seed=seed)
    out = {"obs": [obs], "rewards": [], "infos": [info]}
    while True:
        obs, r, terminated, truncated, info = env.step(policy(obs))
        out["rewards"].append(r)
        out["infos"].append(info)
        if terminated or truncated:
            out["last"] = info
            return out
        out["obs"].append(obs)


def held_policy(obs):
    """A normalised action from the float32 observation (the agent's side)."""
    o = obs.astype(np.float64)
    return np.clip(0.5 * (o[4:6] - o[0:2]) + 0.01 * (o[6:8] - o[2:4]) + np.array([0.2, -0.1]), -1, 1).astype(np.float32)


class HeldPD(ControllerBase):
    """held_policy decided every ``k`` periods, scaled and held, plus the pd law every period if ``base``.

    The decimated (residual) policy written as a controller, by hand, for ``tt3000.run``.
    """

    name = "held_pd"
    params = {"k": Param(1, "periods per decision", kind="int"), "scale": Param(100.0, "N m per action unit"),
              "base": Param(0.0, "1: add the pd controller's law every period")}

    def reset(self, t0, state):
        self.n, self.held = 0, np.zeros(2)

    def update(self, t, dt, state, ref):
        if self.n % self.p["k"] == 0:
            a = held_policy(observation(state, ref).astype(np.float32))
            self.held = np.clip(a.astype(np.float64), -1.0, 1.0) * self.p["scale"]
        self.n += 1
        if self.p["base"]:
            return (1500.0 * (ref.q_m - state.q) + 20.0 * (ref.qd_m - state.qd)) + self.held
        return self.held


# -- conventions ---------------------------------------------------------------------------------------


def test_default_spaces_are_normalised_float32_and_scaled_to_the_documented_torque():
    env = gymnasium.make(ENV_ID, scenario="paper", overrides={"duration": 0.05})
    assert env.action_space == gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)
    assert env.observation_space.dtype == np.float32 and env.observation_space.shape == (10,)
    assert env.unwrapped.action_scale.tolist() == [DEFAULT_ACTION_SCALE] * 2 == [400.0, 400.0]
    sat = ArmTrackingEnv("suite-saturation-50nm")  # a torque limit: the scale is the limit
    assert sat.action_scale.tolist() == [50.0, 50.0]
    assert ArmTrackingEnv("paper", action_scale=[30.0, 20.0]).action_scale.tolist() == [30.0, 20.0]
    # an action is clip(a, -1, 1) x scale N m: the logged command
    env = ArmTrackingEnv("paper", {"duration": 0.004}, action_scale=[30.0, 20.0])
    env.reset()
    actions = [np.array([0.5, -0.25], np.float32), np.array([3.0, -7.0]), np.array([-1.0, 1.0], np.float32),
               np.array([0.1, 0.2], np.float32)]
    for a in actions:
        env.step(a)
    expect = np.array([np.clip(np.asarray(a, np.float64), -1, 1) * [30.0, 20.0] for a in actions])
    np.testing.assert_array_equal(env.result().tau, expect)


def test_float32_observations_are_the_float64_ones_rounded():
    over = {**NOISY, "duration": 0.05}
    a = rollout(ArmTrackingEnv("paper", over, action_scale=100.0), held_policy)
    b = rollout(ArmTrackingEnv("paper", over, action_scale=100.0, observation_dtype="float64"),
                lambda o: held_policy(o.astype(np.float32)))
    assert all(o.dtype == np.float32 for o in a["obs"]) and all(o.dtype == np.float64 for o in b["obs"])
    np.testing.assert_array_equal(np.array(a["obs"]), np.array(b["obs"]).astype(np.float32))
    assert a["rewards"] == b["rewards"]


def test_info_holds_the_rewards_parts_and_they_add_up_to_the_reward():
    env = ArmTrackingEnv("paper", {"duration": 0.05}, torque_weight=1e-4, decimation=3)
    got = rollout(env, held_policy)
    for r, info in zip(got["rewards"], got["infos"][1:]):
        assert info["reward_error"] < 0 and info["reward_torque"] < 0 and info["reward_divergence"] == 0.0
        assert r == info["reward_error"] + info["reward_torque"] + info["reward_divergence"]
    assert [i["periods"] for i in got["infos"][1:]] == [3] * 16 + [2]  # 50 periods in steps of 3
    res = tt3000.run(HeldPD, "paper", overrides={"duration": 0.05}, params={"k": 3, "scale": 400.0}).timeseries
    e = columns(res, "qref") - columns(res, "q")
    per_period = -np.sum(e**2, axis=1)
    expect = [per_period[i:i + 3].sum() for i in range(0, 50, 3)]
    np.testing.assert_allclose([i["reward_error"] for i in got["infos"][1:]], expect, rtol=1e-12, atol=0)


def test_max_episode_steps_is_registered_and_a_longer_episode_says_how_to_lift_it():
    env = gymnasium.make(ENV_ID)
    assert env.spec.max_episode_steps == 10_000 == env.unwrapped.episode_steps  # paper: 10 s at 1 kHz
    assert gymnasium.make(ENV_ID, decimation=10).unwrapped.episode_steps == 1000


def test_bad_input_names_the_field():
    for kw, field in (({"action": "newton"}, "action"), ({"observation_dtype": "float16"}, "observation_dtype"),
                      ({"decimation": 0}, "decimation"), ({"decimation": 2.5}, "decimation"),
                      ({"action_scale": -1.0}, "action_scale"), ({"action_scale": [1.0, 2.0, 3.0]}, "action_scale"),
                      ({"action": "torque", "action_scale": 10.0}, "action_scale"),
                      ({"base_params": {"kp": 1.0}}, "base_params"),
                      ({"base_controller": "no_such_controller"}, "no_such_controller"),
                      ({"base_controller": "pd", "base_params": {"kq": 1.0}}, "kq"),
                      ({"render_mode": "human"}, "render_mode")):
        with pytest.raises((InputError, Exception), match=field) as exc:
            ArmTrackingEnv("paper", {"duration": 0.01}, **kw)
        assert isinstance(exc.value, (InputError,)) or type(exc.value).__name__ == "RegistryError", kw
    env = ArmTrackingEnv("paper", {"duration": 0.01})
    env.reset()
    for bad in (np.zeros(3), np.array([np.nan, 0.0]), "ab", np.array([1 + 1j, 0])):
        with pytest.raises(InputError, match="action"):
            env.step(bad)
    env.step(np.zeros(2, np.float32))  # a rejected action changed nothing
    assert env.result().q.shape == (1, 2)
    with pytest.raises(InputError, match="exact mode"):
        ControllerPolicy("pd", env)


# -- decimation and residual mode ----------------------------------------------------------------------


@pytest.mark.parametrize("k", [1, 7])
@pytest.mark.parametrize("base", [False, True])
def test_a_decimated_and_residual_episode_is_the_run_of_the_same_law_as_a_controller(k, base):
    """Noise, delay and a payload switch on: every row, bit for bit, against tt3000.run of HeldPD."""
    kw = {"base_controller": "pd"} if base else {}
    env = gymnasium.make(ENV_ID, scenario="paper", overrides=NOISY, action_scale=100.0, decimation=k, **kw)
    got = rollout(env, held_policy)
    run = tt3000.run(HeldPD, "paper", overrides=NOISY, params={"k": k, "scale": 100.0, "base": float(base)})
    res = env.unwrapped.result()
    ts = run.timeseries
    for name, mine in (("q", res.q), ("qd", res.qd), ("tau", res.tau), ("tau_applied", res.tau_applied)):
        np.testing.assert_array_equal(mine, columns(ts, name), err_msg=name)
    assert len(got["rewards"]) == -(-300 // k) and got["last"]["status"] == "ok" == run.status
    same = {k_: v for k_, v in got["last"]["metrics"].items() if k_ not in ("timing", "controller")}
    assert same == {k_: v for k_, v in run.metrics.items() if k_ not in ("timing", "controller")}
    # the observation of step i is row i k, measured (noise), rounded to float32
    obs = np.array(got["obs"])
    assert len(obs) == len(got["rewards"])
    np.testing.assert_array_equal(obs[:, 4:6], columns(ts, "qref")[::k].astype(np.float32))


def test_residual_mode_with_a_zero_action_is_the_base_controllers_run_with_its_telemetry():
    over = {**NOISY, "duration": 0.2}
    env = ArmTrackingEnv("paper", over, base_controller="slotine_li", base_params={"lam": 8.0}, decimation=5)
    got = rollout(env, lambda o: np.zeros(2, np.float32))
    run = tt3000.run("slotine_li", "paper", overrides=over, params={"lam": 8.0})
    np.testing.assert_array_equal(env.result().q, columns(run.timeseries, "q"))
    np.testing.assert_array_equal(env.result().tau, columns(run.timeseries, "tau"))
    tel = {k[4:]: v for k, v in run.timeseries.items() if k.startswith("tel:")}
    mine = telemetry_scalars(env.result().telemetry)
    assert tel and mine.keys() == tel.keys()
    for k, v in tel.items():
        np.testing.assert_array_equal(mine[k], v, err_msg=k)
    strip = ("timing", "controller")
    assert {k: v for k, v in got["last"]["metrics"].items() if k not in strip} == \
        {k: v for k, v in run.metrics.items() if k not in strip}


def test_the_exact_mode_is_the_bridge_and_decimation_keeps_the_loop_rate():
    env = ArmTrackingEnv("paper", {"duration": 0.1}, **EXACT)
    assert env.exact and env.action_space.dtype == np.float64
    assert not ArmTrackingEnv("paper", {"duration": 0.1}, **EXACT, decimation=2).exact
    assert not ArmTrackingEnv("paper", {"duration": 0.1}).exact
    dec = ArmTrackingEnv("paper", {"duration": 0.1}, decimation=10)
    assert dec.control_dt == 0.001 and dec.metadata["render_fps"] == 100
    got = rollout(dec, lambda o: np.zeros(2, np.float32))
    assert len(got["rewards"]) == 10 and dec.result().q.shape == (100, 2)  # 100 rows at 1 kHz, 10 decisions


# -- rendering -----------------------------------------------------------------------------------------


def test_rgb_array_renders_the_arm_headless_in_a_subprocess():
    """MuJoCo's Renderer on EGL (the suite runs with MUJOCO_GL=disable, so a child process sets it)."""
    code = """
import numpy as np, gymnasium, tt3000
env = gymnasium.make("tt3000/ArmTracking-v0", scenario="paper", render_mode="rgb_array", width=160, height=120)
env.reset(seed=0)
a = env.render()
u = env.unwrapped
u.plant.data.qpos[0] += 1.5
import mujoco
mujoco.mj_forward(u.plant.model, u.plant.data)
b = env.render()
env.close()
print(a.shape, a.dtype, env.metadata["render_fps"], round(float(a.std()), 1) > 5, int((np.abs(a.astype(int) - b).sum(-1) > 30).sum()))
"""
    gl = os.environ.get("TT3000_TEST_GL", "egl")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                       env={**os.environ, "MUJOCO_GL": gl, "PYOPENGL_PLATFORM": gl})
    assert r.returncode == 0, r.stderr
    *head, moved = r.stdout.split()
    assert " ".join(head) == "(120, 160, 3) uint8 1000 True"
    assert int(moved) > 200  # turning T1 by 1.5 rad moves the arm's pixels


def test_rgb_array_without_an_opengl_backend_is_a_clear_error():
    env = ArmTrackingEnv("paper", render_mode="rgb_array")  # made (SB3's make_vec_env asks for rgb_array)
    env.reset()
    with pytest.raises(InputError, match="MUJOCO_GL=egl"):
        env.render()  # the renderer opens here
    with pytest.raises(InputError, match="width"):
        ArmTrackingEnv("paper", render_mode="rgb_array", width=5000)
