"""Train SAC (stable-baselines3) as a residual on the tuned pd controller, and ship it as a policy file.

The environment: ``tt3000:tt3000/ArmTracking-v0`` in residual mode (``base_controller="pd"`` with
the gains of runner/gains/pd.toml), one decision every 10 control periods (decimation 10: 100 Hz on
the 1 kHz loop), normalised actions of 100 N m per joint, float32 observations.  Training members:
four of the tuning protocol's training set (runner/gains/tune.md), none that a verdict reads
(paper, suite-study, suite-payload-500g / 2kg / 2kg-offset): suite-payload-1kg,
suite-friction-plus25, suite-mismatch-link2-mass-plus30, suite-disturbance-150pct, 3 s episodes,
one environment each (a DummyVecEnv), under SB3's VecNormalize (observations and returns).

Reward: the environment's, r = -(e^T W e) per period summed over the step's 10 periods, with
W = 57 / rad^2 (about -1 per step for pd's after-transient error) and a divergence cost of 1 per
period left; for training only, each step's reward is clipped at -10 so that the study's 1 rad
initial error does not drown the tracking afterwards (the base controller handles the transient).

    nice -n 10 python examples/train_sac.py --timesteps 100000 --out controllers/learned/sac_residual.toml

(the shipped file is that run's checkpoint at 80 000 steps: 529 s of CPU time, docs/gym.md) writes the
policy file (a TOML header with the wrapper stack and provenance, and an .npz of the
actor's weights and VecNormalize's frozen observation statistics; no pickle), which
``tt3000 run --controller mlp_policy --param policy=FILE`` runs in numpy (docs/gym.md).
Needs the ``rl`` extra (stable-baselines3, torch).  Deterministic for a given seed and budget on one
machine (torch's CPU kernels, one thread).
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from importlib.metadata import version
from pathlib import Path

import gymnasium
import numpy as np

TRAIN = ("suite-payload-1kg", "suite-friction-plus25", "suite-mismatch-link2-mass-plus30", "suite-disturbance-150pct")
DURATION = 3.0
DECIMATION = 10
ACTION_SCALE = 100.0
ERROR_WEIGHT = 57.0
DIVERGENCE_COST = 1.0
REWARD_FLOOR = -10.0
BASE = "pd"
BASE_PARAMS = {"kp": 882.6098297016348, "kd": 7.620649601612523}  # runner/gains/pd.toml
NET = [64, 64]
#: The entropy coefficient's start (SB3's "auto_<start>"): with returns normalised by VecNormalize, the
#: default start of 1 made exploration outweigh tracking (20 000 steps, returns falling; docs/gym.md).
ENT_COEF0 = 0.01
ENV_ID = "tt3000.runner.envs:tt3000/ArmTracking-v0"  # resolves in any process


def make_env(member: str) -> gymnasium.Env:
    env = gymnasium.make(ENV_ID, scenario=member, overrides={"duration": DURATION}, decimation=DECIMATION,
                         action_scale=ACTION_SCALE, base_controller=BASE, base_params=dict(BASE_PARAMS),
                         error_weight=ERROR_WEIGHT, divergence_cost=DIVERGENCE_COST)
    return gymnasium.wrappers.TransformReward(env, lambda r: max(float(r), REWARD_FLOOR))


def export(model, venv, out: Path, meta: dict) -> None:
    """The actor's deterministic policy, tanh(mu(latent(obs))), and the frozen observation statistics."""
    from tt3000.controllers.mlp_policy import save_policy

    actor = model.actor
    linears = [m for m in actor.latent_pi if m.__class__.__name__ == "Linear"] + [actor.mu]
    arrays = {}
    for i, lin in enumerate(linears):
        arrays[f"W{i}"] = lin.weight.detach().cpu().numpy().astype(np.float32)
        arrays[f"b{i}"] = lin.bias.detach().cpu().numpy().astype(np.float32)
    arrays["obs_mean"] = np.asarray(venv.obs_rms.mean, dtype=np.float64)
    arrays["obs_var"] = np.asarray(venv.obs_rms.var, dtype=np.float64)
    header = {
        "network": {"weights": out.with_suffix(".npz").name, "layers": [10, *NET, 2],
                    "hidden_activation": "relu", "output_activation": "tanh"},
        "observation": {"dtype": "float32", "normalize": True, "epsilon": float(venv.epsilon),
                        "clip": float(venv.clip_obs)},
        "action": {"mode": "normalized", "scale": [ACTION_SCALE, ACTION_SCALE], "decimation": DECIMATION,
                   "control_dt": 0.001},
        "base": {"controller": BASE, "params": dict(BASE_PARAMS)},
        "train": meta,
    }
    save_policy(out, arrays, header)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, help="policy file to write (.toml; the .npz goes beside it)")
    ap.add_argument("--timesteps", type=int, default=100_000, help="agent steps over all environments (default 100000)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--checkpoint", type=int, default=10_000, help="write the policy file every N steps too")
    args = ap.parse_args(argv)
    out = Path(args.out)
    if out.suffix != ".toml":
        ap.error("--out: a .toml policy header")
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        import torch
        from stable_baselines3 import SAC
        from stable_baselines3.common.callbacks import BaseCallback
        from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize
    except ImportError as exc:
        print(f"error: {exc}; install the rl extra: pip install 'tt3000-bench[rl]'", file=sys.stderr)
        return 2
    torch.set_num_threads(1)
    venv = VecNormalize(DummyVecEnv([lambda m=m: make_env(m) for m in TRAIN]), norm_obs=True, norm_reward=True,
                        clip_obs=10.0, gamma=0.98)
    venv.seed(args.seed)
    model = SAC("MlpPolicy", venv, policy_kwargs={"net_arch": NET}, learning_rate=3e-4, buffer_size=200_000,
                batch_size=256, gamma=0.98, tau=0.01, learning_starts=2_000, train_freq=1, gradient_steps=2,
                ent_coef=f"auto_{ENT_COEF0}",
                seed=args.seed, device="cpu", verbose=0)
    command = f"python examples/train_sac.py --timesteps {args.timesteps} --seed {args.seed} --out {args.out}"
    t0, c0 = time.perf_counter(), time.process_time()

    def meta(steps: int) -> dict:
        return {"method": "SAC (stable-baselines3), residual on pd", "command": command, "seed": args.seed,
                "timesteps": steps, "train": list(TRAIN), "train_duration_s": DURATION,
                "error_weight": ERROR_WEIGHT, "divergence_cost": DIVERGENCE_COST, "reward_floor": REWARD_FLOOR,
                "net_arch": NET, "gamma": 0.98, "batch_size": 256, "learning_rate": 3e-4, "gradient_steps": 2,
                "ent_coef": f"auto_{ENT_COEF0}",
                "wall_time_s": round(time.perf_counter() - t0, 1), "cpu_time_s": round(time.process_time() - c0, 1),
                "versions": {"python": platform.python_version(), "torch": torch.__version__,
                             "stable_baselines3": version("stable-baselines3"), "gymnasium": version("gymnasium")}}

    class Progress(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.returns: list[float] = []
            self.ep = np.zeros(len(TRAIN))

        def _on_step(self) -> bool:
            self.ep += venv.get_original_reward()
            for i, done in enumerate(self.locals["dones"]):
                if done:
                    self.returns.append(float(self.ep[i]))
                    self.ep[i] = 0.0
            n = self.num_timesteps
            if n % 2000 < len(TRAIN):
                recent = self.returns[-8:]
                print(f"{n:7d} steps  {time.perf_counter() - t0:7.1f} s wall  {time.process_time() - c0:7.1f} s cpu  "
                      f"return (last {len(recent)}) {np.mean(recent) if recent else float('nan'):9.2f}", flush=True)
            if args.checkpoint and n % args.checkpoint < len(TRAIN):
                export(model, venv, out, meta(n))
            return True

    model.learn(total_timesteps=args.timesteps, callback=Progress())
    export(model, venv, out, meta(model.num_timesteps))
    print(f"wrote {out} after {model.num_timesteps} steps: {time.perf_counter() - t0:.1f} s wall, "
          f"{time.process_time() - c0:.1f} s cpu", flush=True)
    import tt3000

    for member in TRAIN:
        r = tt3000.run("mlp_policy", member, overrides={"duration": DURATION}, params={"policy": str(out)})
        b = tt3000.run("pd", member, overrides={"duration": DURATION}, params=dict(BASE_PARAMS))
        f = "rms_error_deg_after_transient"
        print(f"{member}: {r.status} {r.metrics['t1'][f]:.3f} / {r.metrics['t2'][f]:.3f} deg "
              f"(base pd alone {b.metrics['t1'][f]:.3f} / {b.metrics['t2'][f]:.3f})", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
