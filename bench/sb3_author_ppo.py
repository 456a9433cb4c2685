#!/usr/bin/env python3
"""Stable-Baselines3 peer for the control-fidelity check: does the PTR authors' PPO for a
learned reward (PTR_RL's train.py: PPO("MlpPolicy", env, ent_coef=0.001, batch_size=1024,
learning_rate=1e-4), no observation normalisation) learn a task on its *true* reward within
the paper's 500 000 steps?

Peer only: never needed by the tests or the build. ptrank's side is

    printf '[ppo]\nlearning_rate = 1e-4\nbatch_size = 1024\n' > AUTHOR-PPO.toml
    ptrank train-policy --env pendulum --reward true --config AUTHOR-PPO.toml --seed S --out DIR

(train-policy's Pendulum default is lr 5e-4, batch 64; the file sets the generic recipe). Both
print the mean ± std of 100 deterministic test episodes; this script prints one JSON object at
the end, with the mean return of the last 10 training episodes every 50 000 steps in it.

Setup (a scratch venv outside the repo):

    python3 -m venv /work/venv-torch
    /work/venv-torch/bin/pip install torch numpy stable-baselines3 gymnasium==1.4.0

Run from the repo root:

    /work/venv-torch/bin/python bench/sb3_author_ppo.py --env Pendulum-v1 --steps 500000 --seed 0
"""

import os

os.environ["CUDA_VISIBLE_DEVICES"] = ""

import argparse
import json
import platform
import time

import gymnasium as gym
import numpy as np
import stable_baselines3 as sb3
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor


class Curve(BaseCallback):
    """Mean true return of the last 10 finished episodes every `every` steps."""

    def __init__(self, every):
        super().__init__()
        self.every = every
        self.returns = []
        self.points = []

    def _on_step(self):
        for info in self.locals.get("infos", []):
            if "episode" in info:
                self.returns.append(info["episode"]["r"])
        if self.num_timesteps % self.every == 0 and self.returns:
            self.points.append((self.num_timesteps, float(np.mean(self.returns[-10:]))))
        return True


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env", default="Pendulum-v1")
    p.add_argument("--steps", type=int, default=500_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    env = Monitor(gym.make(a.env))
    model = PPO(
        "MlpPolicy",
        env,
        seed=a.seed,
        ent_coef=0.001,
        batch_size=1024,
        learning_rate=1e-4,
        device="cpu",
    )
    curve = Curve(50_000)
    start = time.perf_counter()
    model.learn(a.steps, callback=curve)
    seconds = time.perf_counter() - start
    test_env = gym.make(a.env)
    test_env.reset(seed=a.seed + 1)
    mean, std = evaluate_policy(model, test_env, n_eval_episodes=a.episodes, deterministic=True)
    print(
        json.dumps(
            {
                "peer": "sb3-author-ppo",
                "env": a.env,
                "steps": a.steps,
                "seed": a.seed,
                "test_mean": float(mean),
                "test_std": float(std),
                "curve": curve.points,
                "train_s": seconds,
                "sb3": sb3.__version__,
                "torch": torch.__version__,
                "gymnasium": gym.__version__,
                "machine": platform.processor() or platform.machine(),
            }
        )
    )


if __name__ == "__main__":
    main()
