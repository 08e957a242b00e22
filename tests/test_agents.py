"""Agents as the pipeline builds them: the DQN of §6.4 minimizes the squared TD error."""

from __future__ import annotations

import copy

import gymnasium as gym
import torch
import torch.nn.functional as F
from stable_baselines3 import DQN
from stable_baselines3.common.logger import configure
from stable_baselines3.common.type_aliases import ReplayBufferSamples

from rse.agents import MSEDQN


def _one_update(cls, batch):
    model = cls("MlpPolicy", gym.make("CartPole-v1"), learning_rate=1e-2, seed=0, device="cpu")
    model.set_logger(configure(None, []))
    model.replay_buffer.sample = lambda *_, **__: batch
    q_net, target = copy.deepcopy(model.q_net), copy.deepcopy(model.q_net_target)
    model.train(gradient_steps=1, batch_size=len(batch.rewards))
    return model, q_net, target


def _batch(scale: float) -> ReplayBufferSamples:
    g = torch.Generator().manual_seed(0)
    n = 32
    return ReplayBufferSamples(
        torch.randn(n, 4, generator=g),
        torch.randint(0, 2, (n, 1), generator=g),
        torch.randn(n, 4, generator=g),
        (torch.rand(n, 1, generator=g) < 0.1).float(),
        scale * torch.randn(n, 1, generator=g),
    )


def test_mse_dqn_takes_the_squared_error_step():
    batch = _batch(scale=10.0)  # TD errors well past Huber's quadratic zone
    model, q_net, target = _one_update(MSEDQN, batch)
    with torch.no_grad():
        nxt = target(batch.next_observations).max(1, keepdim=True)[0]
        y = batch.rewards + (1 - batch.dones) * model.gamma * nxt
    q = q_net(batch.observations).gather(1, batch.actions.long())
    opt = torch.optim.Adam(q_net.parameters(), lr=1e-2)
    opt.zero_grad()
    F.mse_loss(q, y).backward()
    torch.nn.utils.clip_grad_norm_(q_net.parameters(), model.max_grad_norm)
    opt.step()
    for a, b in zip(model.q_net.parameters(), q_net.parameters()):
        torch.testing.assert_close(a, b, atol=1e-6, rtol=0)
    huber, _, _ = _one_update(DQN, batch)
    assert any(
        not torch.allclose(a, b, atol=1e-4)
        for a, b in zip(huber.q_net.parameters(), model.q_net.parameters())
    )
    import stable_baselines3.dqn.dqn as sb3_dqn

    assert sb3_dqn.F is F  # the swap is undone
