"""Cost of ptrank's Python layer (docs/PERFORMANCE.md, "Python package").

1. The gymnasium wrapper's overhead per environment step: `LearnedReward(Pendulum-v1, model)`
   against the bare `Pendulum-v1` step, for a GP-PTR and an ML-PTR model, and the cost of
   `predict` on one observation and on a batch of 8 (what `LearnedRewardVecEnv` does per step
   with 8 environments).
2. `ptrank.fit` against `ptrank fit` (the CLI, a subprocess: start-up, reading the .npz and
   writing the model folder included) on the same demonstrations, learner, config and seed.

Needs the package installed (`pip install ./python`), gymnasium, and a `ptrank` binary
(PTRANK_BIN, default target/release/ptrank). Prints one JSON line per measurement.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import gymnasium
import numpy as np

import ptrank

REPO = Path(__file__).resolve().parents[1]
BIN = os.environ.get("PTRANK_BIN", str(REPO / "target" / "release" / "ptrank"))


def per_call(f, n: int) -> float:
    f()  # warm
    best = float("inf")
    for _ in range(3):
        t = time.perf_counter()
        for _ in range(n):
            f()
        best = min(best, (time.perf_counter() - t) / n)
    return best


def pendulum_demos(count: int = 5, steps: int = 100) -> list[np.ndarray]:
    env = gymnasium.make("Pendulum-v1")
    rng = np.random.default_rng(0)
    demos = []
    for k in range(count):
        obs, _ = env.reset(seed=k)
        frames = [obs]
        for _ in range(steps):
            obs, *_ = env.step(rng.uniform(-2, 2, size=1).astype(np.float32))
            frames.append(obs)
        demos.append(np.array(frames, dtype=np.float32))
    return demos


def step_cost(env: gymnasium.Env, n: int) -> float:
    env.reset(seed=0)
    action = np.zeros(1, dtype=np.float32)

    def one() -> None:
        _, _, term, trunc, _ = env.step(action)
        if term or trunc:
            env.reset()

    return per_call(one, n)


def main() -> None:
    demos = pendulum_demos()
    models = {
        "gp-ptr": ptrank.fit(demos, "gp-ptr", seed=0),
        "ml-ptr": ptrank.fit(demos, "ml-ptr", seed=0, config={"states": {"epochs": 20}}),
    }
    n = 20000
    bare = step_cost(gymnasium.make("Pendulum-v1"), n)
    print(json.dumps({"what": "env step", "env": "Pendulum-v1", "us": round(bare * 1e6, 2)}))
    one = demos[0][:1]
    batch8 = demos[0][:8]
    for name, model in models.items():
        wrapped = step_cost(ptrank_gym(model), n)
        p1 = per_call(lambda: model.predict(one), n)
        p8 = per_call(lambda: model.predict(batch8), n)
        print(json.dumps({
            "what": "wrapped step", "learner": name, "us": round(wrapped * 1e6, 2),
            "overhead_us": round((wrapped - bare) * 1e6, 2), "ratio_to_bare": round(wrapped / bare, 2),
            "predict_1_us": round(p1 * 1e6, 2), "predict_8_us": round(p8 * 1e6, 2),
        }))
    with tempfile.TemporaryDirectory() as tmp:
        npz = Path(tmp) / "demos.npz"
        ptrank.Demonstrations(demos).save(npz)
        for learner, config in [("gp-ptr", None), ("ml-ptr", "[states]\nepochs = 20\n")]:
            args = [BIN, "fit", "--demos", str(npz), "--learner", learner, "--seed", "0", "--out", str(Path(tmp) / learner)]
            kwargs = {}
            if config:
                cfg = Path(tmp) / f"{learner}.toml"
                cfg.write_text(config)
                args += ["--config", str(cfg)]
                kwargs["config"] = cfg
            cli, py = [], []
            for _ in range(3):
                t = time.perf_counter()
                subprocess.run(args, check=True, capture_output=True)
                cli.append(time.perf_counter() - t)
                t = time.perf_counter()
                ptrank.fit(ptrank.Demonstrations(demos), learner, seed=0, **kwargs)
                py.append(time.perf_counter() - t)
            print(json.dumps({
                "what": "fit", "learner": learner, "frames": sum(len(d) for d in demos),
                "cli_s": round(min(cli), 4), "python_s": round(min(py), 4), "python_over_cli": round(min(py) / min(cli), 3),
            }))


def ptrank_gym(model: ptrank.RewardModel) -> gymnasium.Env:
    from ptrank.gym import LearnedReward

    return LearnedReward(gymnasium.make("Pendulum-v1"), model)


if __name__ == "__main__":
    sys.exit(main())
