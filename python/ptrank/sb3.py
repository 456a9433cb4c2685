"""A Stable-Baselines3 ``VecEnvWrapper`` that replaces every environment's reward with a learned one.

``LearnedRewardVecEnv(venv, model)`` scores all environments' next observations with one batched
``predict`` per step. When an episode ends, SB3 has already reset that environment, so the
observation scored is the episode's last one (``infos[i]["terminal_observation"]``), not the
first of the next episode. The environments' own rewards are kept in
``infos[i]["true_reward"]``. Needs stable-baselines3; ``import ptrank`` does not.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from ._errors import InvalidInputError
from ._ptrank import RewardModel

__all__ = ["LearnedRewardVecEnv"]


class LearnedRewardVecEnv(VecEnvWrapper):
    """Learned rewards for a vectorised environment (one batched ``predict`` per step)."""

    def __init__(self, venv: VecEnv, model: RewardModel) -> None:
        if not isinstance(model, RewardModel):
            raise InvalidInputError(f"model must be a ptrank.RewardModel, not {type(model).__name__}")
        shape = getattr(venv.observation_space, "shape", None)
        if shape is not None and tuple(shape) != tuple(model.obs_shape):
            raise InvalidInputError(
                f"the environments' observations have shape {tuple(shape)} but the {model.learner} model "
                f"expects {tuple(model.obs_shape)}"
            )
        super().__init__(venv)
        self.model = model

    def reset(self) -> Any:
        return self.venv.reset()

    def step_wait(self) -> tuple[Any, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        obs, rewards, dones, infos = self.venv.step_wait()
        scored = np.array(obs, copy=True)
        for i, done in enumerate(dones):
            if done and "terminal_observation" in infos[i]:
                scored[i] = infos[i]["terminal_observation"]
        learned = np.asarray(self.model(scored), dtype=np.float32)
        for i, info in enumerate(infos):
            info["true_reward"] = float(rewards[i])
        return obs, learned, dones, infos
