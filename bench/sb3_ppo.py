#!/usr/bin/env python3
"""Stable-Baselines3 PPO / gymnasium peer for the ptrank PPO benchmarks.

This is a side-by-side benchmark peer only. It is never needed by the tests or
the build. It measures, on the CPU:

  1. raw environment stepping: gymnasium Pendulum-v1 and Acrobot-v1, one env
     made with gym.make (its default wrappers only), random actions from a
     seeded action space, reset at the end of every episode, timed with
     time.perf_counter over --env-steps steps (default 200 000);
  2. SB3 PPO training throughput on the same two envs, with SB3's defaults
     PPO("MlpPolicy", env, seed=0, device="cpu") (n_steps=2048, batch 64,
     10 epochs, 64x64 tanh MLPs), the env wrapped as
     VecNormalize(DummyVecEnv([make]), norm_obs=True, norm_reward=False),
     which is what ptrank's Rust PPO does by default; --steps total timesteps
     (default 20480 = 10 rollouts of 2048) with torch.set_num_threads(--threads).
     Wall time covers model.learn() only (model construction is reported
     separately); it is also split into rollout collection and update time.

It prints one JSON object with the results, the versions and the machine.

Setup (a scratch venv outside the repo; the PyPI torch wheel is a CUDA build,
which is fine: the script hides the GPUs and uses device="cpu"):

    python3 -m venv /work/venv-torch
    /work/venv-torch/bin/pip install torch numpy stable-baselines3 gymnasium==1.4.0

Run from the repo root:

    /work/venv-torch/bin/python bench/sb3_ppo.py --steps 20480 --threads 2

Options: --steps N (PPO timesteps per env), --threads N (torch intra-op
threads), --env-steps N (raw stepping steps per env), --seed N,
--envs ID[,ID...] (default Pendulum-v1,Acrobot-v1), --skip-raw, --skip-ppo.
"""

import os

# Force the CPU even where the torch wheel is a CUDA build. Must precede the
# torch import.
os.environ["CUDA_VISIBLE_DEVICES"] = ""

import argparse
import json
import platform
import sys
import time

import gymnasium as gym
import numpy as np
import stable_baselines3 as sb3
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

DEFAULT_ENVS = ("Pendulum-v1", "Acrobot-v1")


def bench_raw_env(env_id, n_steps, seed):
    """Step one gym.make env with random actions; reset at episode end."""
    env = gym.make(env_id)
    env.action_space.seed(seed)
    env.reset(seed=seed)
    episodes = 0
    reward_sum = 0.0
    t0 = time.perf_counter()
    for _ in range(n_steps):
        action = env.action_space.sample()
        _, reward, terminated, truncated, _ = env.step(action)
        reward_sum += float(reward)
        if terminated or truncated:
            episodes += 1
            env.reset()
    wall = time.perf_counter() - t0
    env.close()
    return {
        "env": env_id,
        "steps": n_steps,
        "episodes_finished": episodes,
        "mean_reward_per_step": reward_sum / n_steps,
        "wall_s": wall,
        "steps_per_s": n_steps / wall,
        "us_per_step": 1e6 * wall / n_steps,
    }


class PhaseTimer(BaseCallback):
    """Splits learn() wall time into rollout collection and PPO updates."""

    def __init__(self):
        super().__init__(verbose=0)
        self.rollout_s = 0.0
        self.rollouts = 0
        self._start = None

    def _on_rollout_start(self):
        self._start = time.perf_counter()

    def _on_rollout_end(self):
        self.rollout_s += time.perf_counter() - self._start
        self.rollouts += 1

    def _on_step(self):
        return True


def bench_ppo(env_id, total_steps, seed):
    def make():
        return gym.make(env_id)

    t0 = time.perf_counter()
    venv = VecNormalize(DummyVecEnv([make]), norm_obs=True, norm_reward=False)
    model = PPO("MlpPolicy", venv, seed=seed, device="cpu", verbose=0)
    build_s = time.perf_counter() - t0

    timer = PhaseTimer()
    t0 = time.perf_counter()
    model.learn(total_timesteps=total_steps, callback=timer, progress_bar=False)
    wall = time.perf_counter() - t0
    done = int(model.num_timesteps)
    venv.close()
    return {
        "env": env_id,
        "requested_steps": total_steps,
        "timesteps": done,
        "n_steps": model.n_steps,
        "batch_size": model.batch_size,
        "n_epochs": model.n_epochs,
        "rollouts": timer.rollouts,
        "build_s": build_s,
        "wall_s": wall,
        "steps_per_s": done / wall,
        "rollout_s": timer.rollout_s,
        "update_s": wall - timer.rollout_s,
        "device": str(model.device),
    }


def versions(threads):
    return {
        "python": platform.python_version(),
        "torch": torch.__version__,
        "stable_baselines3": sb3.__version__,
        "gymnasium": gym.__version__,
        "numpy": np.__version__,
        "torch_threads": torch.get_num_threads(),
        "torch_interop_threads": torch.get_num_interop_threads(),
        "requested_threads": threads,
        "cuda_available": torch.cuda.is_available(),
    }


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=20480,
                   help="PPO total timesteps per env (default 20480)")
    p.add_argument("--threads", type=int, default=2,
                   help="torch.set_num_threads (default 2)")
    p.add_argument("--env-steps", type=int, default=200_000,
                   help="raw env steps per env (default 200000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--envs", default=",".join(DEFAULT_ENVS),
                   help="comma-separated gymnasium ids")
    p.add_argument("--skip-raw", action="store_true")
    p.add_argument("--skip-ppo", action="store_true")
    args = p.parse_args(argv)

    torch.set_num_threads(args.threads)
    env_ids = [e for e in args.envs.split(",") if e]

    out = {
        "bench": "sb3_ppo",
        "settings": {
            "steps": args.steps,
            "threads": args.threads,
            "env_steps": args.env_steps,
            "seed": args.seed,
            "envs": env_ids,
            "vec_env": "VecNormalize(DummyVecEnv, norm_obs=True, norm_reward=False)",
            "policy": "MlpPolicy (SB3 defaults)",
        },
        "versions": versions(args.threads),
        "machine": {
            "processor": platform.processor(),
            "cpu_count": os.cpu_count(),
            "platform": platform.platform(),
        },
        "raw_env": [],
        "ppo": [],
    }
    if not args.skip_raw:
        for env_id in env_ids:
            out["raw_env"].append(bench_raw_env(env_id, args.env_steps, args.seed))
    if not args.skip_ppo:
        for env_id in env_ids:
            out["ppo"].append(bench_ppo(env_id, args.steps, args.seed))

    json.dump(out, sys.stdout, indent=2)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
