"""Agents on stable-baselines3, configured as the paper's appendix; evaluation; BC."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import DDPG
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.noise import OrnsteinUhlenbeckActionNoise
from stable_baselines3.common.vec_env import VecEnv
from torch import nn
from tqdm.auto import tqdm


@dataclass(frozen=True)
class DDPGSettings:
    """DDPG as in paper §6.1 (reacher) and §6.3 (mover); fields the paper leaves open
    take SB3's defaults unless stated."""

    net_arch: tuple[int, ...] = (400, 300)  # §6.1: actor and critic 400-300, ReLU
    final_layer_init: float = 3e-3  # §6.1: last layers drawn from U(-0.003, 0.003)
    ou_theta: float = 0.15  # §6.1
    ou_sigma: float = 0.01  # §6.1
    buffer_size: int = 1_000_000  # §6.1: replay memory 1M
    learning_rate: float = 1e-3  # not in the paper: SB3's default
    batch_size: int = 64  # not in the paper
    gamma: float = 0.99  # not in the paper: SB3's default
    tau: float = 0.005  # not in the paper: SB3's default
    learning_starts: int = 1000  # not in the paper: SB3's uniform-random warm-up steps
    train_freq: int = 1  # environment steps between gradient phases
    gradient_steps: int = 1  # gradient steps per phase


def init_final_layers(model: DDPG, bound: float) -> None:
    """Draw the last linear layer of actor and critic from U(-bound, bound) and copy the
    result into the target networks (paper §6.1)."""
    policy = model.policy
    for net in (policy.actor.mu, *policy.critic.q_networks):
        last = [m for m in net.modules() if isinstance(m, nn.Linear)][-1]
        nn.init.uniform_(last.weight, -bound, bound)
        nn.init.uniform_(last.bias, -bound, bound)
    policy.actor_target.load_state_dict(policy.actor.state_dict())
    policy.critic_target.load_state_dict(policy.critic.state_dict())


def make_ddpg(env: VecEnv | gym.Env, settings: DDPGSettings, seed: int) -> DDPG:
    """A DDPG agent with tanh actor output (SB3's default for DDPG) and OU noise."""
    n_actions = int(np.prod(env.action_space.shape))
    noise = OrnsteinUhlenbeckActionNoise(
        mean=np.zeros(n_actions),
        sigma=settings.ou_sigma * np.ones(n_actions),
        theta=settings.ou_theta,
    )
    model = DDPG(
        "MlpPolicy",
        env,
        learning_rate=settings.learning_rate,
        buffer_size=settings.buffer_size,
        learning_starts=settings.learning_starts,
        batch_size=settings.batch_size,
        tau=settings.tau,
        gamma=settings.gamma,
        train_freq=settings.train_freq,
        gradient_steps=settings.gradient_steps,
        action_noise=noise,
        policy_kwargs={"net_arch": list(settings.net_arch)},
        seed=seed,
        device="cpu",
        verbose=0,
    )
    init_final_layers(model, settings.final_layer_init)
    return model


Policy = Callable[[np.ndarray], np.ndarray]


def evaluate(
    env: gym.Env, policy: Policy, seeds: Sequence[int], info_key: str = "distance"
) -> np.ndarray:
    """Run one episode per seed with a deterministic policy.

    Args:
        env: an environment with its own reward (not an estimated one).
        policy: maps an observation ``(*obs_shape,)`` to an action.
        seeds: reset seeds, the same for every agent compared.
        info_key: the per-step ``info`` value to average (the task's true measure).

    Returns:
        ``(len(seeds),)``: the per-episode mean of ``info[info_key]``.
    """
    out = np.empty(len(seeds))
    for k, seed in enumerate(seeds):
        obs, info = env.reset(seed=int(seed))
        if hasattr(policy, "reset"):  # a stateful scripted policy starts a new episode
            policy.reset(1)
        values, done = [], False
        while not done:
            obs, _, terminated, truncated, info = env.step(policy(obs))
            values.append(info[info_key])
            done = terminated or truncated
        out[k] = np.mean(values)
    return out


def sb3_policy(model) -> Policy:
    """The deterministic policy of an SB3 model as a plain function."""
    return lambda obs: model.predict(obs, deterministic=True)[0]


class EvalCurveCallback(BaseCallback):
    """Evaluate every ``every_episodes`` training episodes (and before training).

    Appends rows ``(episode, timesteps, value)`` to :attr:`rows` where ``value`` is the
    output of ``evaluate_fn(policy)`` (e.g. a normalized score).
    """

    def __init__(
        self, evaluate_fn: Callable[[Policy], float], every_episodes: int, progress: bool
    ) -> None:
        super().__init__()
        self.evaluate_fn = evaluate_fn
        self.every_episodes = every_episodes
        self.episodes = 0
        self.rows: list[tuple[int, int, float]] = []
        self._bar = None
        self._progress = progress

    def _record(self) -> None:
        value = float(self.evaluate_fn(sb3_policy(self.model)))
        self.rows.append((self.episodes, self.num_timesteps, value))
        if self._bar is not None:
            self._bar.set_postfix(episode=self.episodes, evaluation=f"{value:.4g}")

    def _on_training_start(self) -> None:
        total = self.locals.get("total_timesteps")
        self._bar = tqdm(total=total, desc="train", disable=not self._progress, leave=False)
        self._record()

    def _on_step(self) -> bool:
        if self._bar is not None:
            self._bar.update(self.training_env.num_envs)
        finished = int(np.sum(self.locals["dones"]))
        for _ in range(finished):
            self.episodes += 1
            if self.episodes % self.every_episodes == 0:
                self._record()
        return True

    def _on_training_end(self) -> None:
        if self._bar is not None:
            self._bar.close()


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
