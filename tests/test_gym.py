"""tt3000/ArmTracking-v0 and the bridge both ways, each claim against an independent computation.

The environment drives the runner's own Session; the independent side is always ``tt3000 run`` (as a
subprocess or through tt3000.run, which test_api.py ties to the command line), the seeded
generator redrawn by hand, or the reward formula evaluated on the run's time series.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

import tt3000  # noqa: E402 - registers the environment
from tt3000.controllers.base import ConfigError  # noqa: E402
from tt3000.controllers.linear_policy import LinearPolicy, pd_weights, read_weights  # noqa: E402
from tt3000.controllers.policy import OBSERVATION_LABELS, PolicyController, policy_controller  # noqa: E402
from tt3000.runner.config.errors import InputError  # noqa: E402
from tt3000.runner.envs import ENV_ID, ControllerPolicy  # noqa: E402
from tt3000.runner.envs.arm_tracking import ArmTrackingEnv  # noqa: E402
from tt3000.runner.results.timeseries import read_timeseries, telemetry_scalars  # noqa: E402
from tt3000.runner.testing import check_controller  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
KP, KD = 1500.0, 20.0  # the pd controller's default gains (controllers/pd.py)
#: The exact mode: N m actions and float64 observations, one control period per step.
EXACT = {"action": "torque", "observation_dtype": "float64"}
#: A short run with everything between the arm and the policy switched on: noise, delay,
#: saturation, payload switches (one on a control period, one between two).
HARD = {"duration": 0.6, "noise.q_std": [1e-4, 2e-4], "noise.qd_std": [0.01, 0.02], "limits.control_delay": 2,
        "limits.torque": [400.0, 300.0], "payload.schedule": [[0, 0], [0.2, 2.0], [0.4505, 0.5]], "seed": 11}


def pd_policy(obs):
    """The PD law in the observation's terms, written here (not the pd controller's code)."""
    return KP * (obs[4:6] - obs[0:2]) + KD * (obs[6:8] - obs[2:4])


def episode(env, policy, seed=None):
    """Run one episode; (observations, infos, rewards, terminated, truncated) with row-k lists."""
    obs, info = env.reset(seed=seed)
    if hasattr(policy, "reset"):
        policy.reset(obs, info)
    observations, infos, rewards = [obs], [info], []
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        rewards.append(reward)
        if terminated or truncated:
            return np.array(observations), infos, np.array(rewards), terminated, truncated, info
        observations.append(obs)
        infos.append(info)


def true_rows(infos):
    return np.array([i["q_true"] for i in infos]), np.array([i["qd_true"] for i in infos])


def columns(ts, prefix):
    return np.column_stack([ts[f"{prefix}_t1"], ts[f"{prefix}_t2"]])


def same_metrics(a, b):
    strip = ("timing", "controller")
    assert {k: v for k, v in a.items() if k not in strip} == {k: v for k, v in b.items() if k not in strip}


# -- registration ---------------------------------------------------------------------------------


def _fresh(code, **kw):
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd="/", **kw)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip().splitlines()


def test_the_module_form_id_resolves_in_a_fresh_process_with_nothing_imported():
    """Gymnasium's own resolution ("module:Env-v0"): what a vector env's child process does."""
    out = _fresh("import gymnasium, sys\n"
                 "env = gymnasium.make('tt3000:tt3000/ArmTracking-v0', scenario='paper', overrides={'duration': 0.01})\n"
                 "print(type(env.unwrapped).__name__, env.unwrapped.n_control, env.spec.max_episode_steps,\n"
                 "      type(env).__name__, 'tt3000/ArmTracking-v0' in gymnasium.registry)\n")
    assert out == ["ArmTrackingEnv 10 10000 TimeLimit True"]
    # the package form works whatever was imported before; the short form needs gymnasium imported before tt3000
    out = _fresh("import tt3000, gymnasium\n"
                 "try:\n    gymnasium.make('tt3000:tt3000/ArmTracking-v0')\nexcept Exception as exc:\n"
                 "    print(type(exc).__name__)\n"
                 "env = gymnasium.make('tt3000.runner.envs:tt3000/ArmTracking-v0', overrides={'duration': 0.01})\n"
                 "print(env.unwrapped.n_control)\n")
    assert out == ["NamespaceNotFound", "10"]


@pytest.mark.parametrize("how", ["gymnasium, then tt3000", "tt3000.runner.envs", "tt3000, then gymnasium"])
def test_registration_without_an_import_hook(how):
    """`import tt3000` registers only when gymnasium is there already; it never imports gymnasium or MuJoCo."""
    first = {"gymnasium, then tt3000": "import gymnasium; import tt3000", "tt3000.runner.envs": "import tt3000.runner.envs",
             "tt3000, then gymnasium": "import tt3000"}[how]
    light = _fresh("import sys, tt3000; print(sorted(m for m in ('gymnasium', 'numpy', 'mujoco') if m in sys.modules))")
    assert light == ["[]"]
    out = _fresh(f"import sys\n{first}\nimport gymnasium\n"
                 f"print({ENV_ID!r} in gymnasium.registry, [f for f in sys.meta_path if 'tt3000' in type(f).__module__],\n"
                 "      sorted(m for m in ('mujoco', 'tt3000.runner.envs.arm_tracking') if m in sys.modules))\n")
    registered = how != "tt3000, then gymnasium"
    assert out == [f"{registered} [] []"]
    spec = gymnasium.spec(ENV_ID)
    assert spec.entry_point == "tt3000.runner.envs.arm_tracking:ArmTrackingEnv" and spec.max_episode_steps == 10_000


def test_check_env_passes_without_warnings_on_the_default_spaces():
    from gymnasium.utils.env_checker import check_env

    for scenario, over in (("paper", {"duration": 0.05}), ("suite-saturation-50nm", {"duration": 0.05}),
                           ("paper", {**HARD, "duration": 0.05})):
        env = gymnasium.make(ENV_ID, scenario=scenario, overrides=over)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            check_env(env.unwrapped, skip_render_check=True)
        exact = gymnasium.make(ENV_ID, **EXACT, scenario=scenario, overrides=over)
        with warnings.catch_warnings(record=True) as caught:  # N m actions: the one warning Gymnasium gives
            warnings.simplefilter("always")
            check_env(exact.unwrapped, skip_render_check=True)
        assert any("symmetric and normalized" in str(w.message) for w in caught)


def test_check_env_of_stable_baselines3_passes_without_warnings():
    env_checker = pytest.importorskip("stable_baselines3.common.env_checker",
                                      reason="stable-baselines3 not installed (rl extra)")
    env = gymnasium.make(ENV_ID, scenario="paper", overrides={"duration": 0.05})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env_checker.check_env(env.unwrapped, warn=True)


# -- the plant and loop of `tt3000 run` --------------------------------------------------------------


@pytest.fixture(scope="module")
def cli_pd_paper(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "pd"
    r = subprocess.run([sys.executable, "-m", "tt3000", "run", "--controller", "pd", "--scenario", "paper",
                        "--out", str(out), "--no-record"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    return json.loads((out / "metrics.json").read_text()), read_timeseries(out)


def test_a_pd_policy_reproduces_tt3000_run_pd_on_paper_bit_for_bit(cli_pd_paper):
    metrics, ts = cli_pd_paper
    env = gymnasium.make(ENV_ID, **EXACT, scenario="paper")
    observations, infos, rewards, terminated, truncated, last = episode(env, pd_policy)
    q, qd = true_rows(infos)
    assert len(observations) == env.unwrapped.n_control == len(ts["t"]) == 10_000
    assert truncated and not terminated and len(rewards) == 10_000
    # every control period, bit for bit: the true state of row k, and observation k (no noise on paper)
    np.testing.assert_array_equal(q, columns(ts, "q"))
    np.testing.assert_array_equal(qd, columns(ts, "qd"))
    np.testing.assert_array_equal(observations[:, 0:2], columns(ts, "q"))
    np.testing.assert_array_equal(observations[:, 4:6], columns(ts, "qref"))
    np.testing.assert_array_equal(observations[:, 8:10], columns(ts, "qddref"))
    np.testing.assert_array_equal(env.unwrapped.result().tau_applied, columns(ts, "tau_applied"))
    # info at the end: metrics.json
    assert last["status"] == "ok" and last["metrics"]["controller"] == "policy"
    same_metrics(last["metrics"], metrics)
    assert set(last["metrics"]["timing"]) == set(metrics["timing"])


@pytest.mark.parametrize("controller", ["slotine_li", "iafc"])
def test_a_builtin_controller_as_a_policy_is_its_own_run(controller):
    """Noise, delay, saturation and payload switches on: the run's rows and metrics, bit for bit."""
    run = tt3000.run(controller, "paper", overrides=HARD)
    env = gymnasium.make(ENV_ID, **EXACT, scenario="paper", overrides=HARD, controller_name=controller)
    policy = ControllerPolicy(controller, env)
    observations, infos, _, terminated, truncated, last = episode(env, policy)
    res = env.unwrapped.result()
    ts = run.timeseries
    for name, mine in (("q", res.q), ("qd", res.qd), ("tau", res.tau), ("tau_applied", res.tau_applied),
                       ("tau_d", res.tau_d)):
        np.testing.assert_array_equal(mine, columns(ts, name), err_msg=name)
    np.testing.assert_array_equal(res.payload_mass, ts["payload_mass"])
    np.testing.assert_array_equal(true_rows(infos)[0], columns(ts, "q"))
    assert {k: v for k, v in last["metrics"].items() if k != "timing"} == \
        {k: v for k, v in run.metrics.items() if k != "timing"}
    assert all(o in env.observation_space for o in observations)
    # the adapter keeps the controller's telemetry: the last row of the run's tel:* columns
    last_tel = telemetry_scalars({k: np.asarray(v, dtype=float)[None] for k, v in policy.telemetry().items()})
    tel = {k[4:]: v[-1] for k, v in ts.items() if k.startswith("tel:")}
    assert tel and {k: float(v[0]) for k, v in last_tel.items()} == tel


def test_observation_k_is_row_k_measured_with_the_scenarios_noise():
    """Noise redrawn by hand: q, qd of the observation are the row's true state plus the sensor's draws."""
    seed = 4242
    over = {**HARD, "limits.control_delay": 0}
    env = gymnasium.make(ENV_ID, **EXACT, scenario="paper", overrides=over)
    observations, infos, *_ = episode(env, pd_policy, seed=seed)
    q, qd = true_rows(infos)
    rng = np.random.default_rng(seed)
    q_std, qd_std = np.array(over["noise.q_std"]), np.array(over["noise.qd_std"])
    expect_q, expect_qd = np.empty_like(q), np.empty_like(qd)
    for k in range(len(q)):  # the Sensor's order: 2 normals for q, then 2 for qd, at every sample
        expect_q[k] = q[k] + rng.normal(0.0, 1.0, 2) * q_std
        expect_qd[k] = qd[k] + rng.normal(0.0, 1.0, 2) * qd_std
    np.testing.assert_array_equal(observations[:, 0:2], expect_q)
    np.testing.assert_array_equal(observations[:, 2:4], expect_qd)
    assert np.all(observations[:, 0:2] != q)  # the noise is there
    # and the run with --set seed=4242 met the same noise: the same true trajectory
    run = tt3000.run(policy_controller(pd_policy, "pd_policy"), "paper", overrides={**over, "seed": seed})
    np.testing.assert_array_equal(q, columns(run.timeseries, "q"))
    quiet = gymnasium.make(ENV_ID, **EXACT, scenario="paper", overrides={"duration": 0.2})
    o, i, *_ = episode(quiet, pd_policy)
    np.testing.assert_array_equal(o[:, 0:2], true_rows(i)[0])  # no noise: measured = true


def test_seeds_follow_gymnasium_one_stream_per_environment_and_repeat_bit_for_bit():
    over = {**HARD, "duration": 0.1}
    env = ArmTrackingEnv("paper", over, **EXACT)
    runs = {}
    for s in (3, 11):
        res = tt3000.run(policy_controller(pd_policy, "pd_policy"), "paper", overrides={**over, "seed": s})
        runs[s] = columns(res.timeseries, "q")
    first = episode(env, pd_policy)  # no seed ever: the scenario's (HARD: 11), and np_random seeded with it
    assert first[1][0]["seed"] == 11
    np.testing.assert_array_equal(true_rows(first[1])[0], runs[11])
    later = episode(env, pd_policy)  # drawn from np_random
    assert later[1][0]["seed"] == int(np.random.default_rng(11).integers(0, 2**63 - 1, endpoint=True))
    seeded = episode(env, pd_policy, seed=3)  # an explicit seed: the scenario seed (--set seed=3)
    assert seeded[1][0]["seed"] == 3
    np.testing.assert_array_equal(true_rows(seeded[1])[0], runs[3])
    following = episode(env, pd_policy)
    assert following[1][0]["seed"] == int(np.random.default_rng(3).integers(0, 2**63 - 1, endpoint=True)) != 4
    again = episode(env, pd_policy, seed=3)
    np.testing.assert_array_equal(again[0], seeded[0])
    assert again[2].tolist() == seeded[2].tolist()
    assert episode(env, pd_policy)[1][0]["seed"] == following[1][0]["seed"]


def _noise(observations, infos):
    return observations[:, 0:4] - np.hstack(true_rows(infos))


def test_a_vector_env_never_shares_noise_between_its_environments():
    """Seeded 0, env A's second episode used to be env B's first (seed + 1); now every episode is its own."""
    from gymnasium.vector import SyncVectorEnv

    over = {"duration": 0.02, "noise.q_std": [1e-3, 1e-3], "noise.qd_std": [0.01, 0.01]}
    vec = SyncVectorEnv([lambda: gymnasium.make(ENV_ID, **EXACT, scenario="paper", overrides=over)] * 2)
    vec.reset(seed=0)
    seeds = {}
    for i, env in enumerate(vec.envs):
        for k in range(3):
            got = episode(env, pd_policy, seed=i if k == 0 else None)  # what reset(seed=0) gives env i, then on
            seeds[(i, k)] = got[1][0]["seed"]
            seeds[(i, k, "noise")] = _noise(got[0], got[1])
    assert seeds[(0, 0)] == 0 and seeds[(1, 0)] == 1 and seeds[(0, 1)] != 1
    draws = [seeds[(i, k, "noise")] for i in range(2) for k in range(3)]
    for a in range(len(draws)):
        for b in range(a + 1, len(draws)):
            assert not np.any(draws[a] == draws[b]), (a, b)
    vec.close()


def test_reward_is_the_lqr_stage_cost_on_the_runs_time_series():
    W = np.array([[2.0, 0.5], [0.5, 1.0]])
    c = 3e-7
    over = {**HARD, "duration": 0.3}
    env = gymnasium.make(ENV_ID, **EXACT, scenario="paper", overrides=over, error_weight=W.tolist(), torque_weight=c)
    _, _, rewards, *_ = episode(env, pd_policy)
    ts = tt3000.run(policy_controller(pd_policy, "pd_policy"), "paper", overrides=over).timeseries
    e = columns(ts, "qref") - columns(ts, "q")
    tau = columns(ts, "tau")  # the command, not the saturated torque
    expected = -np.einsum("ki,ij,kj->k", e, W, e) - c * np.sum(tau**2, axis=1)
    np.testing.assert_allclose(rewards, expected, rtol=1e-12, atol=0)
    applied = columns(ts, "tau_applied")  # delayed and saturated: another reward
    assert not np.allclose(rewards, -np.einsum("ki,ij,kj->k", e, W, e) - c * np.sum(applied**2, axis=1))


def bang_bang(obs):
    return np.array([900.0, -900.0])


def test_divergence_terminates_where_the_runner_stops():
    over = {"duration": 1.0}
    run = tt3000.run(policy_controller(bang_bang, "bang_bang"), "paper", overrides=over)
    assert run.status == "diverged"
    env = gymnasium.make(ENV_ID, **EXACT, scenario="paper", overrides=over, error_weight=1.0)
    observations, infos, rewards, terminated, truncated, last = episode(env, bang_bang)
    rows = len(run.timeseries["t"])
    assert terminated and not truncated and len(observations) == len(rewards) == rows < 1000
    assert last["status"] == "diverged" and last["message"] == run.message
    assert last["metrics"]["diverged_at"] == run.metrics["diverged_at"] == last["t"]
    assert "exceeds max_velocity" in last["message"]
    np.testing.assert_array_equal(true_rows(infos)[0], columns(run.timeseries, "q"))
    e = columns(run.timeseries, "qref")[-1] - columns(run.timeseries, "q")[-1]
    left = 1000 - rows
    expected_last = -(e @ e) - 1e-8 * 2 * 900.0**2 - left * 2 * math.pi**2
    assert rewards[-1] == pytest.approx(expected_last, rel=1e-12)
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(np.zeros(2))


def test_spaces_and_their_bounds():
    env = ArmTrackingEnv("suite-saturation-50nm", {"noise.q_std": 1e-3}, **EXACT)
    lo = np.radians([-150.0, -145.0])
    a, w = np.radians([30.0, 45.0]), 2 * math.pi
    low, high = env.observation_space.low, env.observation_space.high
    np.testing.assert_allclose(low[0:2], lo - 1.2e-3 * 50 - 8e-3)
    np.testing.assert_allclose(high[2:4], 50.0)
    np.testing.assert_allclose(high[4:6], 2 * a)
    np.testing.assert_allclose(low[4:6], 0.0)
    np.testing.assert_allclose(high[6:8], a * w)
    np.testing.assert_allclose(high[8:10], a * w * w)
    assert env.action_space.high.tolist() == [50.0, 50.0] and env.action_space.dtype == np.float64
    assert ArmTrackingEnv("paper", **EXACT).action_space.high.tolist() == [2000.0, 2000.0]
    assert ArmTrackingEnv("paper", **EXACT, torque_bound=800.0).action_space.high.tolist() == [800.0, 800.0]
    hold = ArmTrackingEnv("paper", {"reference.kind": "hold"}, **EXACT)
    np.testing.assert_array_equal(hold.observation_space.low[4:], [0.5, 1.0, 0, 0, 0, 0])
    np.testing.assert_array_equal(hold.observation_space.high[4:], [0.5, 1.0, 0, 0, 0, 0])
    assert len(OBSERVATION_LABELS) == 10 and OBSERVATION_LABELS[0] == "q_t1" and OBSERVATION_LABELS[-1] == "qdd_m_t2"


@pytest.mark.parametrize("scenario, torque", [("paper", 2000.0), ("suite-saturation-50nm", 60.0)])
def test_pressed_into_a_hard_stop_at_the_bound_the_observation_stays_in_the_space(scenario, torque):
    """The q bound covers how far the soft stops give under the action bound (STOP_COMPLIANCE)."""
    env = ArmTrackingEnv(scenario, {"duration": 0.8, "max_velocity": 1000.0, "disturbance.amplitude": 0.0}, **EXACT)
    for sign in (1.0, -1.0):
        observations, infos, *_ = episode(env, lambda obs, s=sign: np.array([s * torque, s * torque]))
        past = np.max(np.abs(true_rows(infos)[0]) - np.radians([150.0, 145.0]))
        assert past > 0.02  # it is pressed into the stop
        assert all(o in env.observation_space for o in observations)


def test_bad_input_names_the_field():
    with pytest.raises(InputError, match="key 'duratoin'"):
        gymnasium.make(ENV_ID, **EXACT, scenario="paper", overrides={"duratoin": 1.0})
    with pytest.raises(InputError, match="error_weight"):
        ArmTrackingEnv("paper", **EXACT, error_weight=[[1.0, 2.0], [0.0, 1.0]])
    with pytest.raises(InputError, match="torque_weight"):
        ArmTrackingEnv("paper", **EXACT, torque_weight=-1.0)
    with pytest.raises(InputError, match="render_mode"):
        ArmTrackingEnv("paper", **EXACT, render_mode="human")
    env = ArmTrackingEnv("paper", {"duration": 0.01}, **EXACT)
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(np.zeros(2))
    with pytest.raises(InputError, match="seed"):
        env.reset(seed=-1)
    env.reset()
    with pytest.raises(InputError, match=r"action: .*shape \(3,\)"):
        env.step(np.zeros(3))
    with pytest.raises(InputError, match="action: .*non-finite"):
        env.step(np.array([0.0, np.nan]))
    env.step(np.zeros(2))  # a rejected action changed nothing
    assert env.result().q.shape == (1, 2)


def test_two_environments_in_a_sync_vector_env_are_each_their_own_run():
    """The physics callbacks are process-global: interleaved steps of two plants must not mix."""
    from gymnasium.vector import SyncVectorEnv

    cases = [("paper", {"duration": 0.3}), ("suite-payload-2kg", {"duration": 0.3, "payload.schedule": [[0, 0], [0.1, 2.0]]})]
    vec = SyncVectorEnv([lambda s=s, o=o: gymnasium.make(ENV_ID, **EXACT, scenario=s, overrides=o) for s, o in cases])
    obs, _ = vec.reset(seed=[0, 0])
    steps = [obs]
    for k in range(300):
        obs, rewards, terminated, truncated, infos = vec.step(np.stack([pd_policy(o) for o in obs]))
        if k < 299:
            steps.append(obs)
    assert truncated.all() and not terminated.any() and infos["status"].tolist() == ["ok", "ok"]
    steps = np.array(steps)
    for i, (s, o) in enumerate(cases):
        alone = tt3000.run(policy_controller(pd_policy, "pd_policy"), s, overrides=o)
        np.testing.assert_array_equal(steps[:, i, 0:2], columns(alone.timeseries, "q"))
        assert infos["metrics"]["t1"]["rms_error_deg"][i] == alone.metrics["t1"]["rms_error_deg"]
    vec.close()


# -- a policy as a controller -----------------------------------------------------------------------


def test_a_policy_as_a_controller_passes_the_contract_kit(tmp_path):
    # In a module of its own: the kit imports the class's module afresh and refuses one that imports
    # mujoco (this test module does).
    path = tmp_path / "pd_policy.py"
    path.write_text("from tt3000.controllers.policy import policy_controller\n\n"
                    "def pd(obs):\n    return 1500.0 * (obs[4:6] - obs[0:2]) + 20.0 * (obs[6:8] - obs[2:4])\n\n"
                    "PdPolicy = policy_controller(pd, name='pd_policy')\n")
    report = check_controller(f"{path}:PdPolicy")
    assert report.updates > 0 and report.max_abs_tau > 0
    # and its run is the pd controller's, bit for bit (the same expression)
    a = tt3000.run(f"{path}:PdPolicy", "paper", overrides=HARD)
    b = tt3000.run("pd", "paper", overrides=HARD)
    np.testing.assert_array_equal(columns(a.timeseries, "q"), columns(b.timeseries, "q"))


def test_linear_policy_defaults_are_the_pd_controller_and_the_files_are_data(tmp_path):
    a = tt3000.run("linear_policy", "paper", overrides=HARD)
    b = tt3000.run("pd", "paper", overrides=HARD)
    # W obs sums the products in another order than Kp (q_m - q) + Kd (qd_m - qd): equal to rounding
    np.testing.assert_allclose(columns(a.timeseries, "q"), columns(b.timeseries, "q"), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(LinearPolicy().weights[0], pd_weights(KP, KD))
    rng = np.random.default_rng(0)
    obs = rng.normal(0, 1, 10)
    np.testing.assert_allclose(LinearPolicy().policy(obs), pd_policy(obs), rtol=1e-13)
    W, bias = pd_weights(900.0, 15.0) + rng.normal(0, 1, (2, 10)), np.array([3.0, -2.0])
    np.savez(tmp_path / "w.npz", W=W, b=bias, note=np.array("provenance"))
    flat = ", ".join(repr(float(v)) for v in W.ravel())
    (tmp_path / "w.toml").write_text(f'controller = "linear_policy"\n[params]\nW = [{flat}]\nb = [3.0, -2.0]\n'
                                     '[tune]\nseed = 1\n')
    for path in (tmp_path / "w.npz", tmp_path / "w.toml"):
        np.testing.assert_array_equal(read_weights(path)[0], W)
        np.testing.assert_array_equal(LinearPolicy(weights=str(path)).weights[1], bias)
    obs = rng.normal(0, 1, 10)
    np.testing.assert_allclose(LinearPolicy(weights=str(tmp_path / "w.npz")).policy(obs), W @ obs + bias, rtol=1e-14)
    with pytest.raises(ConfigError, match="'weights'.*not a file"):
        LinearPolicy(weights=str(tmp_path / "missing.npz"))
    with pytest.raises(ConfigError, match="'weights'.*not both"):
        LinearPolicy(weights=str(tmp_path / "w.npz"), b=1.0)
    np.savez(tmp_path / "bad.npz", W=np.zeros((2, 9)), b=bias)
    with pytest.raises(ConfigError, match="'weights'.*2 x 10"):
        LinearPolicy(weights=str(tmp_path / "bad.npz"))
    (tmp_path / "code.py").write_text("W = 1\n")
    with pytest.raises(ConfigError, match="'weights'.*unknown format"):
        LinearPolicy(weights=str(tmp_path / "code.py"))


def test_the_learned_baseline_file_runs_as_a_controller_both_ways():
    """benchmarks/learned/linear_policy.toml: a weights file (--param weights=) and a params file (--params-file)."""
    from tt3000.runner.config.params import load_params_file

    path = ROOT / "benchmarks" / "learned" / "linear_policy.toml"
    by_file = LinearPolicy(weights=str(path))
    by_params = LinearPolicy(**load_params_file(path, "linear_policy"))
    np.testing.assert_array_equal(by_file.weights[0], by_params.weights[0])
    np.testing.assert_array_equal(by_file.weights[1], by_params.weights[1])
    assert not np.array_equal(by_file.weights[0], pd_weights())  # it is not the default
    check_controller("linear_policy", weights=str(path))


# -- docs/gym.md ------------------------------------------------------------------------------------


def _blocks(lang):
    text = (ROOT / "docs" / "gym.md").read_text()
    return re.findall(rf"```{lang}\n(.*?)```", text, re.S)


def test_the_environment_example_of_docs_gym_runs(capsys):
    code = _blocks("python")[0]
    exec(compile(code, "docs/gym.md (environment)", "exec"), {})  # noqa: S102 - the documentation's example
    out = capsys.readouterr().out.strip().splitlines()
    assert out[0] == "(10,) Box(-2000.0, 2000.0, (2,), float64)"
    assert out[1].startswith("pd ok") and out[2].startswith("slotine_li ok")
    prose = " ".join((ROOT / "docs" / "gym.md").read_text().split())
    for line in out[1:]:
        assert f"`{line}`" in prose, line  # the numbers the page quotes are the example's


def test_the_policy_as_controller_example_of_docs_gym_runs(tmp_path, capsys):
    from tt3000.runner.cli import main

    path = tmp_path / "my_policy.py"
    path.write_text(_blocks("python")[1])
    check_controller(f"{path}:MyPolicy")
    check_controller(f"{path}:Damped")
    out = tmp_path / "run"
    assert main(["run", "--controller", f"{path}:MyPolicy", "--scenario", "paper", "--set", "duration=0.3",
                 "--out", str(out), "--no-record"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "ok" and metrics["controller"] == f"{path}:MyPolicy"
    capsys.readouterr()


def test_policy_controller_rejects_what_is_not_a_policy():
    with pytest.raises(TypeError, match="callable"):
        policy_controller(3, "three")

    class NoPolicy(PolicyController):
        pass

    ctrl = NoPolicy()
    with pytest.raises(NotImplementedError, match="implement policy"):
        ctrl.policy(np.zeros(10))
