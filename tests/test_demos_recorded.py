"""Recorded demonstrations against their source, for every expert kind: each episode's
first state is the observation of ``reset(seed)`` for its recorded seed, and replaying
its recorded actions from that seed reproduces every recorded state (and position).

The first recorder kept each episode's first state as a view of a buffer that later
steps overwrote, so s_0 was the episode's last state; these tests fail on it."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from rse import pipeline
from rse.configs import make_config
from rse.demos import Demos


def assert_matches_env(demos: Demos, make_env, position_key: str | None = None) -> None:
    assert demos.seeds is not None and demos.actions is not None
    env = make_env()
    discrete = isinstance(env.action_space, gym.spaces.Discrete)
    for i, seed in enumerate(demos.seeds):
        states, actions = demos.states[i], demos.actions[i]
        obs, info = env.reset(seed=seed)
        np.testing.assert_array_equal(states[0], obs, err_msg=f"episode {i}: s_0 ≠ reset({seed})")
        if position_key:
            np.testing.assert_array_equal(demos.positions[i][0], info[position_key])
        for t, a in enumerate(actions):
            obs, _, _, _, info = env.step(int(a[0]) if discrete else a)
            np.testing.assert_array_equal(
                states[t + 1], obs, err_msg=f"episode {i}: replay differs at step {t + 1}"
            )
            if position_key:
                np.testing.assert_array_equal(demos.positions[i][t + 1], info[position_key])
    env.close()


def test_ddpg_expert_rollout_matches_env():
    """The rollout of a DDPG actor (untrained: the same code path as the trained one)."""
    from stable_baselines3.common.env_util import make_vec_env

    from rse.agents import make_ddpg

    config = make_config("reacher_random", "smoke")
    venv = make_vec_env(lambda: pipeline.make_env(config), n_envs=1)
    actor = make_ddpg(venv, config.ddpg, seed=0).policy.actor

    @torch.no_grad()
    def policy(obs):
        return actor(torch.as_tensor(obs, dtype=torch.float32)).numpy()

    demos = pipeline.rollout(config, policy, seeds=range(5, 9), batch=3, progress=False)
    assert demos.seeds == (5, 6, 7, 8)
    assert_matches_env(demos, lambda: pipeline.make_env(config))
    # s_0 differs from s_T (the old recorder's signature)
    assert not np.allclose(demos.states[0][0], demos.states[0][-1])


def test_guide_rollout_matches_env():
    from rse.scripted_experts import MoverGuide

    config = make_config("mover", "smoke")
    demos = pipeline.rollout(config, MoverGuide(seed=0), seeds=range(3), batch=2, progress=False)
    assert_matches_env(demos, lambda: pipeline.make_env(config))


def test_planner_rollout_matches_env():
    from rse.scripted_experts import FlappyPlanner

    config = make_config("flappy", "smoke")
    demos = pipeline.rollout(config, FlappyPlanner(horizon=20), seeds=[0, 1], progress=False)
    assert demos.positions is not None
    assert_matches_env(demos, lambda: pipeline.make_env(config), position_key="bird_position")


@pytest.mark.parametrize("which", ["mover", "flappy"])
def test_recorders_headless_match_env(tmp_path, monkeypatch, which):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    from rse import recorders

    if which == "mover":
        recorders.record_mover(2, tmp_path / "d.npz", seed=3, max_steps=15, fps=1000)
        make, key = (lambda: gym.make("rse/MoverObstacle-v0")), None
    else:
        recorders.record_flappy(2, tmp_path / "d.npz", seed=4, max_steps=40, fps=1000)
        make, key = (lambda: gym.make("rse/FlappyBird-v0")), "bird_position"
    demos = Demos.load(tmp_path / "d.npz")
    assert demos.seeds is not None and len(demos.seeds) == 2
    assert_matches_env(demos, make, position_key=key)
