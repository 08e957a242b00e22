"""The frame-sharing replay buffer samples exactly what SB3's buffer samples."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3.common.buffers import ReplayBuffer

import rse  # noqa: F401
from rse.replay import FrameReplayBuffer

SIZE = 300


def _collect(n_envs: int, steps: int, seed: int):
    """Transitions as SB3's off-policy collection stores them: the terminal observation
    at an episode's end, the reset observation as the next transition's start."""
    envs = [gym.make("rse/FlappyBird-v0", max_episode_steps=60) for _ in range(n_envs)]
    rng = np.random.default_rng(seed)
    obs = np.stack([env.reset(seed=seed + i)[0] for i, env in enumerate(envs)])
    out = []
    for _ in range(steps):
        actions = rng.integers(0, 2, n_envs)
        steps_ = [env.step(int(a)) for env, a in zip(envs, actions)]
        next_obs = np.stack([s[0] for s in steps_])
        infos = [{"TimeLimit.truncated": s[3] and not s[2]} for s in steps_]
        rewards = np.array([s[1] for s in steps_], np.float32)
        dones = np.array([s[2] or s[3] for s in steps_])
        out.append((obs.copy(), next_obs.copy(), actions[:, None], rewards, dones, infos))
        obs = next_obs.copy()
        for i in np.flatnonzero(dones):
            obs[i] = envs[i].reset()[0]
    return envs[0].observation_space, envs[0].action_space, out


@pytest.mark.parametrize("n_envs", [1, 2])
def test_frame_buffer_samples_what_sb3s_buffer_samples(n_envs):
    """The same Flappy Bird transitions (resets, crashes, time limits; the buffer wraps
    three times) into both buffers: every sample, drawn from the same ``np.random``
    state, is bitwise the same, in a quarter of the memory or less."""
    obs_space, act_space, transitions = _collect(n_envs, 3 * SIZE + 37, seed=3)
    plain = ReplayBuffer(SIZE * n_envs, obs_space, act_space, "cpu", n_envs=n_envs)
    frames = FrameReplayBuffer(SIZE * n_envs, obs_space, act_space, "cpu", n_envs=n_envs)
    for t, transition in enumerate(transitions):
        plain.add(*transition)
        frames.add(*transition)
        if t in (5, SIZE - 1, SIZE + 11, len(transitions) - 1):
            for s in range(3):
                np.random.seed(s)  # noqa: NPY002 - SB3 samples from the global state
                a = plain.sample(64)
                np.random.seed(s)  # noqa: NPY002
                b = frames.sample(64)
                assert len(a) == len(b)
                for x, y in zip(a, b):  # discounts: None in both
                    assert (x is None and y is None) or torch.equal(x, y)
    assert sum(d for *_, d, _ in transitions).sum() > 10  # episodes did end
    stored = frames.frames.nbytes + frames.obs_refs.nbytes + frames.next_refs.nbytes
    assert stored < (plain.observations.nbytes + plain.next_observations.nbytes) / 4


def test_frame_buffer_refuses_to_overwrite_a_frame_still_needed():
    """Stacks that share no frame (no headroom for them): an error, not a sample of
    frames from other transitions."""
    space = gym.spaces.Box(0, 255, (4, 8, 8), np.uint8)
    buffer = FrameReplayBuffer(50, space, gym.spaces.Discrete(2), "cpu", frame_headroom=0.0)
    rng = np.random.default_rng(0)
    with pytest.raises(RuntimeError, match="raise frame_headroom"):
        for _ in range(60):
            o, n = rng.integers(0, 256, (2, 1, 4, 8, 8), dtype=np.uint8)
            buffer.add(o, n, np.zeros((1, 1)), np.zeros(1), np.zeros(1), [{}])


@pytest.mark.slow
def test_flappys_dqn_trains_as_with_sb3s_buffer():
    """``make_dqn`` on Flappy Bird's stacks uses the frame buffer, and 400 steps of DQN
    (75 updates, the buffer wrapped) end at bitwise the Q-network SB3's buffer gives."""
    from rse.agents import DQNSettings, make_dqn

    settings = DQNSettings(buffer_size=250, learning_starts=100, batch_size=32, train_freq=4)
    weights = []
    for plain in (False, True):
        env = gym.make("rse/FlappyBird-v0", max_episode_steps=80)
        model = make_dqn(env, settings, seed=0)
        assert isinstance(model.replay_buffer, FrameReplayBuffer)
        if plain:
            model.replay_buffer = ReplayBuffer(250, env.observation_space, env.action_space, "cpu")
        model.learn(400)
        assert model._n_updates > 50
        weights.append([p.detach().clone() for p in model.q_net.parameters()])
        env.close()
    assert all(torch.equal(a, b) for a, b in zip(*weights))
