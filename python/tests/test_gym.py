"""The gymnasium and Stable-Baselines3 wrappers."""

from __future__ import annotations

import numpy as np
import pytest

import ptrank

gymnasium = pytest.importorskip("gymnasium")


def pendulum_model() -> ptrank.RewardModel:
    env = gymnasium.make("Pendulum-v1")
    rng = np.random.default_rng(0)
    demos = []
    for k in range(3):
        obs, _ = env.reset(seed=k)
        frames = [obs]
        for _ in range(15):
            obs, *_ = env.step(rng.uniform(-2, 2, size=1).astype(np.float32))
            frames.append(obs)
        demos.append(np.array(frames))
    return ptrank.fit(demos, "gp-ptr", config={"advi": {"max_iterations": 200}})


def test_learned_reward_scores_the_next_observation_and_keeps_the_true_reward() -> None:
    from ptrank.gym import LearnedReward

    model = pendulum_model()
    wrapped = LearnedReward(gymnasium.make("Pendulum-v1"), model)
    bare = gymnasium.make("Pendulum-v1")
    obs_w, _ = wrapped.reset(seed=11)
    obs_b, _ = bare.reset(seed=11)
    np.testing.assert_array_equal(obs_w, obs_b)
    rng = np.random.default_rng(1)
    for _ in range(20):
        action = rng.uniform(-2, 2, size=1).astype(np.float32)
        obs_w, r_w, term_w, trunc_w, info = wrapped.step(action)
        obs_b, r_b, term_b, trunc_b, _ = bare.step(action)
        np.testing.assert_array_equal(obs_w, obs_b)
        assert r_w == model(obs_b[None])[0]
        assert info["true_reward"] == r_b
        assert (term_w, trunc_w) == (term_b, trunc_b)

    for timing in ("s_t", "current"):  # "current" is the older spelling
        current = LearnedReward(gymnasium.make("Pendulum-v1"), model, timing=timing)
        before, _ = current.reset(seed=3)
        after, r, *_ = current.step(np.zeros(1, dtype=np.float32))
        assert r == model(before[None])[0]
        _, r, *_ = current.step(np.zeros(1, dtype=np.float32))
        assert r == model(after[None])[0]


def test_wrappers_refuse_a_model_of_another_shape() -> None:
    from ptrank.gym import LearnedReward

    model = ptrank.fit([np.linspace(0, 1, 10)[:, None]], config={"advi": {"max_iterations": 100}})
    with pytest.raises(ValueError, match=r"shape \(3,\) but the gp-ptr model expects \(1,\)"):
        LearnedReward(gymnasium.make("Pendulum-v1"), model)
    with pytest.raises(ValueError, match="timing"):
        LearnedReward(gymnasium.make("MountainCarContinuous-v0"), ptrank.fit([np.zeros((3, 2)) + np.arange(3)[:, None]], config={"advi": {"max_iterations": 100}}), timing="later")


def test_sb3_vec_env_scores_a_batch_and_terminal_observations() -> None:
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_util import make_vec_env

    from ptrank.sb3 import LearnedRewardVecEnv

    model = pendulum_model()
    venv = LearnedRewardVecEnv(make_vec_env("Pendulum-v1", n_envs=2, seed=0), model)
    venv.reset()
    for _ in range(210):  # past Pendulum's 200-step limit: one reset per environment
        actions = np.zeros((2, 1), dtype=np.float32)
        obs, rewards, dones, infos = venv.step(actions)
        scored = np.array([info["terminal_observation"] if d else o for o, d, info in zip(obs, dones, infos)])
        np.testing.assert_allclose(rewards, model(scored).astype(np.float32))
        assert all("true_reward" in info for info in infos)
    # r_t = R(s_t): the observations the actions were chosen on, the reset ones after an episode end.
    venv = LearnedRewardVecEnv(make_vec_env("Pendulum-v1", n_envs=2, seed=0), model, timing="s_t")
    before = venv.reset()
    for _ in range(210):
        obs, rewards, dones, infos = venv.step(np.zeros((2, 1), dtype=np.float32))
        np.testing.assert_allclose(rewards, model(before).astype(np.float32))
        before = obs
