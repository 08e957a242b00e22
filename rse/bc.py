"""Behaviour cloning, the paper's supervised baseline: an actor regressed on the
expert's (state, action) pairs, or a classifier of its discrete actions from frames."""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
import numpy as np
import torch
from torch import nn
from tqdm.auto import tqdm


class BCActor(nn.Module):
    """Behaviour cloning: an actor shaped like DDPG's (hidden ReLU layers, tanh output)
    regressed on the expert's (state, action) pairs."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: Sequence[int]) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        last = obs_dim
        for h in hidden:
            layers += [nn.Linear(last, h), nn.ReLU()]
            last = h
        layers += [nn.Linear(last, act_dim), nn.Tanh()]
        self.net = nn.Sequential(*layers)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs)

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """``(obs_dim,)`` or ``(B, obs_dim)`` observations → actions in [-1, 1]."""
        self.eval()
        return self.net(torch.as_tensor(obs, dtype=torch.float32)).numpy()


def fit_bc(
    states: np.ndarray,
    actions: np.ndarray,
    hidden: Sequence[int],
    epochs: int,
    batch_size: int,
    learning_rate: float,
    seed: int,
    progress: bool = True,
) -> BCActor:
    """Fit :class:`BCActor` by mean-squared error.

    Args:
        states: ``(N, obs_dim)``. actions: ``(N, act_dim)``, clipped to [-1, 1] first.
    """
    if len(states) != len(actions):
        raise ValueError(f"{len(states)} states but {len(actions)} actions")
    gen = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    actor = BCActor(states.shape[1], actions.shape[1], hidden)
    opt = torch.optim.Adam(actor.parameters(), lr=learning_rate)
    x = torch.as_tensor(states, dtype=torch.float32)
    y = torch.as_tensor(np.clip(actions, -1.0, 1.0), dtype=torch.float32)
    actor.train()
    for _ in tqdm(range(epochs), desc="behaviour cloning", disable=not progress, leave=False):
        perm = torch.randperm(len(x), generator=gen)
        for i in range(0, len(x), batch_size):
            idx = perm[i : i + batch_size]
            loss = nn.functional.mse_loss(actor(x[idx]), y[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
    actor.eval()
    return actor


class BCClassifier(nn.Module):
    """Behaviour cloning for a discrete action from frames: the DQN's network (SB3's
    NatureCNN, §6.4) with a logit per action, fit by cross-entropy to the expert's
    actions."""

    def __init__(self, observation_space: gym.spaces.Box, n_actions: int) -> None:
        from stable_baselines3.common.torch_layers import NatureCNN

        super().__init__()
        self.obs_ndim = len(observation_space.shape)
        self.cnn = NatureCNN(observation_space, features_dim=512)
        self.logits = nn.Linear(512, n_actions)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.logits(self.cnn(obs.float() / 255.0))

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """``(*obs_shape)`` or ``(B, *obs_shape)`` uint8 frames → the likeliest action."""
        self.eval()
        x = torch.as_tensor(np.asarray(obs))
        single = x.dim() == self.obs_ndim
        out = self(x[None] if single else x).argmax(-1).numpy()
        return out[0] if single else out


def fit_bc_classifier(
    observations: np.ndarray,
    actions: np.ndarray,
    observation_space: gym.spaces.Box,
    n_actions: int,
    epochs: int,
    batch_size: int,
    learning_rate: float,
    seed: int,
    progress: bool = True,
) -> BCClassifier:
    """Fit :class:`BCClassifier` by cross-entropy.

    Args:
        observations: ``(N, *obs_shape)`` uint8 frames. actions: ``(N,)`` or ``(N, 1)``
            action indices.
    """
    actions = np.asarray(actions).reshape(-1).astype(np.int64)
    if len(observations) != len(actions):
        raise ValueError(f"{len(observations)} observations but {len(actions)} actions")
    gen = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    model = BCClassifier(observation_space, n_actions)
    opt = torch.optim.Adam(model.parameters(), lr=learning_rate)
    x, y = torch.as_tensor(observations), torch.as_tensor(actions)
    model.train()
    for _ in tqdm(range(epochs), desc="behaviour cloning", disable=not progress, leave=False):
        perm = torch.randperm(len(x), generator=gen)
        for i in range(0, len(x), batch_size):
            idx = perm[i : i + batch_size]
            loss = nn.functional.cross_entropy(model(x[idx]), y[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
    model.eval()
    return model
