"""Vector environments of tt3000/ArmTracking-v0 from a fresh process, each against the same episodes stepped here.

The children of a subprocess vector env (spawn or forkserver) import nothing of their parent's:
only the id "tt3000:tt3000/ArmTracking-v0", which Gymnasium resolves by importing tt3000, reaches
them.  Each case runs in a fresh interpreter (no tt3000 imported before the vector env is made) and
prints its observations; this test steps the same environments one by one and compares bit for bit.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from tt3000.runner.envs import ENV_ID_ANYWHERE  # noqa: E402

KWARGS = {"scenario": "paper", "overrides": {"duration": 0.02, "noise.q_std": [1e-3, 1e-3], "noise.qd_std": [0.01, 0.01]},
          "decimation": 2}
STEPS = 6
ACTION = [0.25, -0.5]


def _child(make_vec: str) -> np.ndarray:
    """Run ``make_vec`` (code that makes a vector env ``vec``) in a fresh interpreter; its observations."""
    make_vec = "\n    ".join(make_vec.strip().splitlines())
    code = f"""
import json, sys
import numpy as np
import gymnasium
ID, KW = {ENV_ID_ANYWHERE!r}, json.loads({json.dumps(json.dumps(KWARGS))})
assert "tt3000" not in sys.modules
if __name__ == "__main__":
    {make_vec}
    obs, _ = vec.reset(seed=0)
    out = [obs.tolist()]
    for _ in range({STEPS}):
        obs, *_ = vec.step(np.array([{ACTION!r}] * 2, dtype=np.float32))
        out.append(obs.tolist())
    vec.close()
    print(json.dumps(out))
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, cwd="/")
    assert r.returncode == 0, r.stderr[-3000:]
    return np.array(json.loads(r.stdout.strip().splitlines()[-1]), dtype=np.float32)


def _here() -> np.ndarray:
    """The same two environments, seeded as a vector env seeds them (0, 1), stepped one by one."""
    per_env = []
    for i in range(2):
        env = gymnasium.make(ENV_ID_ANYWHERE, **KWARGS)
        obs, _ = env.reset(seed=i)
        seq = [obs]
        for _ in range(STEPS):
            obs, _r, terminated, truncated, _ = env.step(np.array(ACTION, dtype=np.float32))
            if terminated or truncated:  # the vector env resets it (next-step autoreset): stop comparing there
                break
            seq.append(obs)
        per_env.append(np.array(seq))
    n = min(len(s) for s in per_env)
    return np.stack([s[:n] for s in per_env], axis=1)


@pytest.fixture(scope="module")
def expected():
    return _here()


def _check(got, expected):
    n = len(expected)
    np.testing.assert_array_equal(got[:n], expected)
    assert not np.array_equal(got[:, 0], got[:, 1])  # seeds 0 and 1: different noise


def test_gymnasium_async_vector_env_with_spawned_children(expected):
    _check(_child("vec = gymnasium.vector.AsyncVectorEnv([lambda: gymnasium.make(ID, **KW)] * 2, context='spawn')"),
           expected)


def test_gymnasium_make_vec_async_with_forkserver_children(expected):
    _check(_child("vec = gymnasium.make_vec(ID, num_envs=2, vectorization_mode='async', "
                  "vector_kwargs={'context': 'forkserver'}, **KW)"), expected)


def test_gymnasium_make_vec_sync(expected):
    _check(_child("vec = gymnasium.make_vec(ID, num_envs=2, vectorization_mode='sync', **KW)"), expected)


def test_stable_baselines3_make_vec_env_with_subproc_vec_env(expected):
    pytest.importorskip("stable_baselines3", reason="stable-baselines3 not installed (rl extra)")
    # SB3 seeds env i with seed + i, as Gymnasium's vector envs do; its VecEnv.reset() takes no seed.
    got = _child("""
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import SubprocVecEnv
vec = make_vec_env(ID, n_envs=2, seed=0, env_kwargs=KW, vec_env_cls=SubprocVecEnv)
vec.reset = lambda seed=None, _reset=vec.reset: (_reset(), {})
""")
    _check(got, expected)
