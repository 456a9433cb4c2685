"""A gymnasium wrapper that replaces an environment's reward with a learned one.

``LearnedReward(env, model)`` returns ``model(next_obs)`` from ``step``: the reward of the
observation the step leads to, ``r_t = R(s_{t+1})`` (``timing="s_next"``); ``timing="s_t"``
scores the observation before the step instead, ``r_t = R(s_t)``, as imitation's reward wrapper
and the PTR authors' control runs do (the names of ``reward_timing`` in ``ptrank train-policy``;
``"next"`` and ``"current"`` are older spellings). The environment's own reward
is kept in ``info["true_reward"]``. Needs gymnasium (``pip install gymnasium``); ``import ptrank``
does not.
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium
import numpy as np
from gymnasium.utils import RecordConstructorArgs

from ._errors import InvalidInputError
from ._ptrank import RewardModel

__all__ = ["LearnedReward"]

_TIMINGS = ("s_next", "s_t")
_OLD_TIMINGS = {"next": "s_next", "current": "s_t"}


def _timing(timing: str) -> str:
    if not isinstance(timing, str):
        raise InvalidInputError(f"timing must be one of {_TIMINGS}, not {timing!r}")
    timing = _OLD_TIMINGS.get(timing, timing)
    if timing not in _TIMINGS:
        raise InvalidInputError(f"timing must be one of {_TIMINGS}, not {timing!r}")
    return timing


def _check_space(space: Any, model: RewardModel, whose: str = "environment's") -> None:
    """Refuses observation spaces the model cannot score, before the first step."""
    shape = getattr(space, "shape", None)
    if shape is None:
        # Dict, Tuple, Sequence, Graph, Text: no array shape to score.
        raise InvalidInputError(
            f"the {whose} observation space is a {type(space).__name__}, not an array space; "
            "flatten it first (gymnasium.wrappers.FlattenObservation)"
        )
    if tuple(shape) != tuple(model.obs_shape):
        raise InvalidInputError(
            f"the {whose} observations have shape {tuple(shape)} but the {model.learner} model "
            f"expects {tuple(model.obs_shape)}"
        )


class LearnedReward(gymnasium.Wrapper, RecordConstructorArgs):
    """Replaces the reward of ``step`` with the learned reward (``info["true_reward"]`` keeps the
    environment's own).

    Parameters
    ----------
    env:
        Any gymnasium environment whose observations have the model's ``obs_shape``.
    model:
        A :class:`ptrank.RewardModel` (``ptrank.fit`` or ``ptrank.load_model``).
    timing:
        ``"s_next"`` (default): the reward of the observation after the step; ``"s_t"``: of the
        observation before it.
    """

    def __init__(self, env: gymnasium.Env, model: RewardModel, *, timing: str = "s_next") -> None:
        # Recorded so that ``env.spec.make()`` (and gymnasium's ``check_env``) rebuild the wrapper;
        # not deep-copied: the rebuilt wrapper shares the (read-only) model.
        RecordConstructorArgs.__init__(self, model=model, timing=timing, _disable_deepcopy=True)
        gymnasium.Wrapper.__init__(self, env)
        if not isinstance(model, RewardModel):
            raise InvalidInputError(f"model must be a ptrank.RewardModel, not {type(model).__name__}")
        timing = _timing(timing)
        _check_space(env.observation_space, model)
        self.model = model
        self.timing = timing
        self._last_obs: Any = None

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        # A copy: an environment may write its next observation into the same buffer.
        self._last_obs = np.array(obs, copy=True)
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        scored = obs if self.timing == "s_next" else self._last_obs
        if scored is None:
            raise InvalidInputError("step() before reset(): call reset() first")
        self._last_obs = np.array(obs, copy=True)
        info = dict(info)
        info["true_reward"] = float(reward)
        # A batch of one: the same arithmetic as LearnedRewardVecEnv's batched predict.
        learned = float(self.model(np.asarray(scored)[None])[0])
        return obs, learned, terminated, truncated, info
