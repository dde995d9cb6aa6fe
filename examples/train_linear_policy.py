"""Train a linear policy for tt3000/ArmTracking-v0 by augmented random search (ARS), numpy only.

The policy is ``linear_policy``'s law, tau = W obs + b, searched in error form (per joint pair i, j):

    tau_i = sum_j Kp_ij e_j + Kd_ij e_dot_j + Kv_ij qd_m,j + Ka_ij qdd_m,j + b_i,   e = q_m - q, e_dot = qd_m - qd

18 numbers, scaled so that one unit of the search moves each by a like amount (Kp 300 N m/rad,
Kd 5 N m s/rad, Kv 5 N m s/rad, Ka 0.1 kg m^2, b 2 N m), starting from the pd controller's gains
(Kp = 1500, Kd = 20 on the diagonal, the rest 0).  ARS (Mania, Guy and Recht 2018, basic random
search with the top-b directions and the reward's standard deviation as step scale): each iteration
evaluates theta +- nu delta for N Gaussian directions delta and steps along the best b of them.

Objective: the environment's own reward (the default r = -(e^T e) - 1e-8 tau^T tau) summed over the
rows at t >= 1 s (the leaderboard's after-transient window) and averaged over the training
scenarios; a diverging episode also pays the environment's divergence cost.  Training set:
suite-nominal, suite-payload-2kg and suite-friction-plus25, 3 s each (the payload is picked at 2 s),
never `paper`.  Every evaluation is deterministic, so the result depends on the seed and the budget
only, not on the number of workers.

    python examples/train_linear_policy.py --out benchmarks/learned/linear_policy.toml   # ~3-5 min on 2 cores

writes the weights as a linear_policy weights file that is also a params file (docs/gym.md):
``tt3000 run --controller linear_policy --param weights=FILE`` or ``--params-file FILE``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from importlib.metadata import version
from pathlib import Path

import gymnasium
import numpy as np

import tt3000  # noqa: F401 - registers tt3000/ArmTracking-v0

TRAIN = ("suite-nominal", "suite-payload-2kg", "suite-friction-plus25")
DURATION = 3.0
TRANSIENT = 1.0
#: Scale of one search unit for each block of the error form: Kp, Kd, Kv (2 x 2 each), Ka (2 x 2), b (2).
SCALES = np.concatenate([np.full(4, 300.0), np.full(4, 5.0), np.full(4, 5.0), np.full(4, 0.1), np.full(2, 2.0)])
KP0, KD0 = 1500.0, 20.0


def weights(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(W (2, 10), b (2,)) of the search point theta (18,), around the pd controller's gains."""
    x = theta * SCALES
    Kp = KP0 * np.eye(2) + x[0:4].reshape(2, 2)
    Kd = KD0 * np.eye(2) + x[4:8].reshape(2, 2)
    Kv, Ka, b = x[8:12].reshape(2, 2), x[12:16].reshape(2, 2), x[16:18]
    # obs = (q, qd, q_m, qd_m, qdd_m): e = q_m - q, e_dot = qd_m - qd
    W = np.hstack([-Kp, -Kd, Kp, Kd + Kv, Ka])
    return W, b.copy()


_ENVS: dict[str, gymnasium.Env] = {}


def _env(name: str) -> gymnasium.Env:
    if name not in _ENVS:
        _ENVS[name] = gymnasium.make("tt3000/ArmTracking-v0", scenario=name, overrides={"duration": DURATION},
                                     action="torque", observation_dtype="float64",
                                     disable_env_checker=True)
    return _ENVS[name]


def score(theta: np.ndarray) -> float:
    """The objective at theta: the mean over TRAIN of the return over t >= TRANSIENT (higher is better)."""
    W, b = weights(np.asarray(theta, dtype=float))
    total = 0.0
    for name in TRAIN:
        env = _env(name)
        obs, _info = env.reset(seed=0)
        first = int(round(TRANSIENT / env.unwrapped.control_dt))
        k = 0
        while True:
            obs, reward, terminated, truncated, _info = env.step(W @ obs + b)
            if k >= first or terminated:
                total += reward
            k += 1
            if terminated or truncated:
                break
    return total / len(TRAIN)


def metrics_of(theta: np.ndarray) -> dict[str, dict[str, float | str]]:
    """Per training scenario: status and the after-transient RMS errors (deg) of the episode's metrics."""
    W, b = weights(theta)
    out = {}
    for name in TRAIN:
        env = _env(name)
        obs, _ = env.reset(seed=0)
        while True:
            obs, _r, terminated, truncated, info = env.step(W @ obs + b)
            if terminated or truncated:
                break
        m = info["metrics"]
        out[name] = {"status": m["status"], "t1": m["t1"]["rms_error_deg_after_transient"],
                     "t2": m["t2"]["rms_error_deg_after_transient"]}
    return out


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    if isinstance(v, str):
        return json.dumps(v)
    return "[" + ", ".join(toml_value(x) for x in v) + "]"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, help="weights file to write (.toml)")
    ap.add_argument("--iterations", type=int, default=20, help="ARS iterations (default 20)")
    ap.add_argument("--directions", type=int, default=8, help="directions per iteration, N (default 8)")
    ap.add_argument("--top", type=int, default=4, help="best directions used per step, b (default 4)")
    ap.add_argument("--step-size", type=float, default=0.5, help="alpha, in search units (default 0.5)")
    ap.add_argument("--noise", type=float, default=0.3, help="nu, exploration std in search units (default 0.3)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the search directions (default 0)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="processes (default: cores)")
    args = ap.parse_args(argv)
    if not (1 <= args.top <= args.directions) or args.iterations < 1 or args.workers < 1:
        ap.error("need 1 <= --top <= --directions, --iterations >= 1, --workers >= 1")
    out = Path(args.out)
    if out.suffix != ".toml":
        ap.error("--out: a .toml weights file")

    rng = np.random.default_rng(args.seed)
    theta = np.zeros(SCALES.size)
    t0 = time.perf_counter()
    history = []
    with ProcessPoolExecutor(args.workers) as pool:
        start = score(theta)
        print(f"start (pd gains): objective {start:.6f}", flush=True)
        best_theta, best = theta.copy(), start
        for it in range(1, args.iterations + 1):
            deltas = rng.standard_normal((args.directions, SCALES.size))
            points = [theta + args.noise * d for d in deltas] + [theta - args.noise * d for d in deltas]
            r = np.array(list(pool.map(score, points)))
            r_plus, r_minus = r[: args.directions], r[args.directions:]
            order = np.argsort(-np.maximum(r_plus, r_minus))[: args.top]
            sigma = float(np.std(np.concatenate([r_plus[order], r_minus[order]])))
            if sigma > 0:
                step = (r_plus[order] - r_minus[order]) @ deltas[order]
                theta = theta + args.step_size / (args.top * sigma) * step
            j = score(theta)
            history.append(j)
            if j > best:
                best_theta, best = theta.copy(), j
            print(f"iteration {it:3d}: objective {j:.6f} (best {best:.6f}), {time.perf_counter() - t0:6.1f} s", flush=True)
    wall = time.perf_counter() - t0
    W, b = weights(best_theta)
    per = metrics_of(best_theta)
    pd = metrics_of(np.zeros(SCALES.size))
    command = "python examples/train_linear_policy.py " + " ".join(
        [f"--out {args.out}", f"--iterations {args.iterations}", f"--directions {args.directions}",
         f"--top {args.top}", f"--step-size {args.step_size}", f"--noise {args.noise}", f"--seed {args.seed}"])
    meta = {
        "method": "ARS (basic random search, top-b directions, reward-std step scale), Mania et al. 2018",
        "command": command,
        "seed": args.seed, "iterations": args.iterations, "directions": args.directions, "top": args.top,
        "step_size": args.step_size, "noise": args.noise,
        "budget_episodes": (2 * args.directions + 1) * args.iterations * len(TRAIN) + len(TRAIN),
        "train": list(TRAIN), "train_duration_s": DURATION, "train_seed": 0,
        "objective": "mean over train of the sum of the env's default reward -(e^T e) - 1e-8 tau^T tau "
                     f"over rows at t >= {TRANSIENT} s (plus the divergence cost)",
        "search_space": "error form around the pd gains: Kp, Kd, Kv (on qd_m), Ka (on qdd_m) 2 x 2 each, b; "
                        "scales 300, 5, 5, 0.1, 2",
        "objective_start": start, "objective_final": best,
        "objective_history": history,
        **{f"train_rms_after_transient_deg.{n}": [per[n]["t1"], per[n]["t2"]] for n in TRAIN},
        **{f"pd_rms_after_transient_deg.{n}": [pd[n]["t1"], pd[n]["t2"]] for n in TRAIN},
        "wall_time_s": round(wall, 1), "workers": args.workers, "cores": os.cpu_count() or 0,
        "python": platform.python_version(), "tt3000_bench": version("tt3000-bench"),
        "mujoco": version("mujoco"), "gymnasium": version("gymnasium"), "numpy": np.__version__,
    }
    lines = [
        "# A learned linear policy for tt3000-bench: tau = W obs + b, obs = (q, qd, q_m, qd_m, qdd_m) (docs/gym.md).",
        f"# Written by: {command}",
        "# Use: tt3000 run --controller linear_policy --param weights=THIS_FILE ... or --params-file THIS_FILE",
        'controller = "linear_policy"', "", "[params]",
        "# W (2 x 10) row by row: the torque of t1 from the 10 observations, then of t2 (N m per unit)",
        f"W = {toml_value([float(v) for v in W.ravel()])}",
        f"b = {toml_value([float(v) for v in b])}", "",
        "[tune]  # provenance, ignored when reading",
    ]
    lines += [f"{k if '.' not in k else json.dumps(k)} = {toml_value(v)}" for k, v in meta.items()]
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    print(f"wrote {out} in {wall:.0f} s; objective {start:.6f} (pd) -> {best:.6f}")
    for n in TRAIN:
        print(f"  {n}: rms after transient {per[n]['t1']:.3f} / {per[n]['t2']:.3f} deg "
              f"(pd {pd[n]['t1']:.3f} / {pd[n]['t2']:.3f}), {per[n]['status']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
