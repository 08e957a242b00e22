"""Agents on stable-baselines3, configured as the paper's appendix; evaluation; BC."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import A2C, DDPG, DQN
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.noise import OrnsteinUhlenbeckActionNoise
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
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


def fast_numerics(enabled: bool = True) -> dict:
    """Flush denormal floats to zero in this process (Adam's moments of dead ReLU units
    turn subnormal after a few hundred updates and halve the speed) and return the
    ``optimizer_kwargs`` of a fused Adam: the same arithmetic, measured faster
    (``benchmarks/throughput.py``)."""
    if enabled:
        torch.set_flush_denormal(True)
        return {"fused": True}
    return {}


def make_ddpg(env: VecEnv | gym.Env, settings: DDPGSettings, seed: int, fast: bool = True) -> DDPG:
    """A DDPG agent with tanh actor output (SB3's default for DDPG) and OU noise;
    ``fast``: see :func:`fast_numerics`."""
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
        policy_kwargs={
            "net_arch": list(settings.net_arch),
            "optimizer_kwargs": fast_numerics(fast),
        },
        seed=seed,
        device="cpu",
        verbose=0,
    )
    init_final_layers(model, settings.final_layer_init)
    return model


@dataclass(frozen=True)
class DQNSettings:
    """DQN as in paper §6.4 (Flappy Bird). The network is SB3's ``CnnPolicy`` (NatureCNN):
    convolutions 8×8/4×4/3×3 with 32/64/64 filters and strides 4/2/1, a 512-unit layer,
    ReLU after each, then the Q layer, exactly §6.4's. Other settings "follow the
    repository (Lau 2017)" where the paper says so."""

    buffer_size: int = 2_000_000  # §6.4: replay memory 2M
    batch_size: int = 256  # §6.4
    target_update_interval: int = 100  # §4.3: "update frequency of deep network is 100 steps"
    learning_rate: float = 1e-6  # Lau (2017): Adam, 1e-6
    gamma: float = 0.99  # Lau (2017)
    learning_starts: int = 100_000  # Lau (2017): OBSERVE, frames before training
    exploration_initial_eps: float = 0.1  # Lau (2017)'s README, training from scratch
    exploration_final_eps: float = 1e-4  # Lau (2017)
    exploration_fraction: float = 0.5  # not in the paper (Lau: over 2M frames)
    train_freq: int = 1  # Lau (2017): a gradient step every frame
    loss: str = "mse"  # §6.4: mean squared error; "huber": SB3's Huber loss (ablation)


class _HuberAsMSE:
    """``torch.nn.functional`` as SB3's DQN module sees it, with its Huber loss replaced
    by the squared error (everything else passed through)."""

    def __getattr__(self, name: str):
        if name == "smooth_l1_loss":
            return torch.nn.functional.mse_loss
        return getattr(torch.nn.functional, name)


class MSEDQN(DQN):
    """SB3's DQN with the mean squared TD error of §6.4 in place of its Huber loss: the
    same ``train``, with the one loss call it makes swapped (tested against a
    hand-computed update)."""

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        import stable_baselines3.dqn.dqn as sb3_dqn

        functional = sb3_dqn.F
        sb3_dqn.F = _HuberAsMSE()
        try:
            super().train(gradient_steps, batch_size)
        finally:
            sb3_dqn.F = functional


#: DQNSettings.loss → the DQN class that minimizes it
DQN_LOSSES: dict[str, type[DQN]] = {"mse": MSEDQN, "huber": DQN}


def make_dqn(env: VecEnv | gym.Env, settings: DQNSettings, seed: int) -> DQN:
    """An SB3 DQN with the network of §6.4, Adam (SB3's default optimizer) and the loss
    of ``settings.loss`` (:data:`DQN_LOSSES`), with the flush-to-zero and fused Adam of
    :func:`fast_numerics`."""
    if settings.loss not in DQN_LOSSES:
        raise ValueError(f"unknown DQN loss {settings.loss!r}; known: {', '.join(DQN_LOSSES)}")
    return DQN_LOSSES[settings.loss](
        "CnnPolicy",
        env,
        learning_rate=settings.learning_rate,
        buffer_size=settings.buffer_size,
        learning_starts=settings.learning_starts,
        batch_size=settings.batch_size,
        gamma=settings.gamma,
        train_freq=settings.train_freq,
        target_update_interval=settings.target_update_interval,
        exploration_initial_eps=settings.exploration_initial_eps,
        exploration_final_eps=settings.exploration_final_eps,
        exploration_fraction=settings.exploration_fraction,
        policy_kwargs={"optimizer_kwargs": fast_numerics()},
        seed=seed,
        device="cpu",
        verbose=0,
    )


class PathakCNN(BaseFeaturesExtractor):
    """The convolutional trunk of Pathak et al. (2017)'s A3C agent for Mario: four 3×3
    convolutions of 32 filters, stride 2, ELU (288 features on 4×42×42 frames), then a
    256-unit layer where their agent has an LSTM of 256 (SB3's A2C is not recurrent).
    A stable-baselines3 features extractor (``policy_kwargs["features_extractor_class"]``).
    """

    def __init__(self, observation_space: gym.spaces.Box, features_dim: int = 256) -> None:
        super().__init__(observation_space, features_dim)
        layers: list[nn.Module] = []
        last = observation_space.shape[0]
        for _ in range(4):
            layers += [nn.Conv2d(last, 32, 3, stride=2, padding=1), nn.ELU()]
            last = 32
        self.cnn = nn.Sequential(*layers, nn.Flatten())
        with torch.no_grad():
            self.conv_features = self.cnn(torch.zeros(1, *observation_space.shape)).shape[1]
        self.linear = nn.Sequential(nn.Linear(self.conv_features, features_dim), nn.ELU())

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.linear(self.cnn(obs))


@dataclass(frozen=True)
class A2CSettings:
    """A2C, the synchronous form of the A3C of paper §4.4, with the settings of Pathak
    et al. (2017)'s implementation where they carry over."""

    n_envs: int = 20  # Pathak et al. (2017): 20 workers for Mario
    n_steps: int = 20  # Pathak et al. (2017): 20-step rollouts
    learning_rate: float = 1e-4  # Pathak et al. (2017), with Adam
    gamma: float = 0.99  # Pathak et al. (2017)
    ent_coef: float = 0.01  # Pathak et al. (2017)
    vf_coef: float = 0.5  # Pathak et al. (2017)
    max_grad_norm: float = 40.0  # Pathak et al. (2017)


def make_a2c(env: VecEnv, settings: A2CSettings, seed: int) -> A2C:
    """An SB3 A2C on :class:`PathakCNN` features, optimized by Adam as Pathak's A3C, with
    the flush-to-zero and fused Adam of :func:`fast_numerics`."""
    return A2C(
        "CnnPolicy",
        env,
        learning_rate=settings.learning_rate,
        n_steps=settings.n_steps,
        gamma=settings.gamma,
        ent_coef=settings.ent_coef,
        vf_coef=settings.vf_coef,
        max_grad_norm=settings.max_grad_norm,
        policy_kwargs={
            "features_extractor_class": PathakCNN,
            "optimizer_class": torch.optim.Adam,
            "optimizer_kwargs": fast_numerics(),
        },
        seed=seed,
        device="cpu",
        verbose=0,
    )


Policy = Callable[[np.ndarray], np.ndarray]

#: how :func:`evaluate` makes one number of an episode's per-step measure
REDUCE: dict[str, Callable[[list[float]], float]] = {
    "mean": lambda v: float(np.mean(v)),
    "last": lambda v: float(v[-1]),
    "max": lambda v: float(np.max(v)),
}


def evaluate(
    env: gym.Env,
    policy: Policy,
    seeds: Sequence[int],
    info_key: str = "distance",
    reduce: str = "mean",
) -> np.ndarray:
    """Run one episode per seed with a deterministic policy.

    Args:
        env: an environment with its own reward (not an estimated one).
        policy: maps an observation ``(*obs_shape,)`` to an action; a scripted expert
            with ``uses_info`` maps ``[info]`` to ``[action]`` instead.
        seeds: reset seeds, the same for every agent compared.
        info_key: the per-step ``info`` value that measures the task.
        reduce: ``"mean"`` over the episode's steps (a distance), its ``"last"`` value
            (a running count, such as pipes passed) or its ``"max"`` (the farthest x).

    Returns:
        ``(len(seeds),)``: the per-episode measure.
    """
    if reduce not in REDUCE:
        raise ValueError(f"reduce must be one of {', '.join(REDUCE)}, got {reduce!r}")
    out = np.empty(len(seeds))
    for k, seed in enumerate(seeds):
        obs, info = env.reset(seed=int(seed))
        if hasattr(policy, "reset"):  # a stateful scripted policy starts a new episode
            policy.reset(1)
        values, done = [], False
        uses_info = getattr(policy, "uses_info", False)
        while not done:
            action = policy([info])[0] if uses_info else policy(obs)
            obs, _, terminated, truncated, info = env.step(action)
            values.append(info[info_key])
            done = terminated or truncated
        out[k] = REDUCE[reduce](values)
    return out


def sb3_policy(model) -> Policy:
    """The deterministic policy of an SB3 model as a plain function."""
    return lambda obs: model.predict(obs, deterministic=True)[0]


class EvalCurveCallback(BaseCallback):
    """Evaluate every ``every_episodes`` training episodes and/or every ``every_steps``
    environment steps (``None``: not on that schedule), and before training.

    Appends rows ``(episode, timesteps, value)`` to :attr:`rows` where ``value`` is the
    output of ``evaluate_fn(policy)`` (e.g. a normalized score).
    """

    def __init__(
        self,
        evaluate_fn: Callable[[Policy], float],
        every_episodes: int | None,
        progress: bool,
        every_steps: int | None = None,
    ) -> None:
        super().__init__()
        self.evaluate_fn = evaluate_fn
        self.every_episodes = every_episodes
        self.every_steps = every_steps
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
            if self.every_episodes and self.episodes % self.every_episodes == 0:
                self._record()
        if self.every_steps is not None and self.num_timesteps % self.every_steps == 0:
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


class EpisodeCurveCallback(BaseCallback):
    """The task's measure on the training episodes themselves, as A3C curves are drawn
    (paper Fig. 7): each finished episode's largest ``info[key]`` (Mario's x position)
    is kept, and every ``every_steps`` environment steps a row ``(episodes, timesteps,
    value)`` is appended to :attr:`rows`, ``value`` the mean over the episodes that
    ended since the previous row (if none did, over the episodes still running, at
    their largest value so far).

    Attributes:
        episode_values: ``(n_episodes,)`` the measure of every finished episode.
        episode_timesteps: ``(n_episodes,)`` the step count (all envs) when each ended.
        episode_lengths: ``(n_episodes,)`` each episode's own steps.
    """

    def __init__(self, key: str, every_steps: int, progress: bool) -> None:
        super().__init__()
        self.key, self.every_steps = key, every_steps
        self.rows: list[tuple[int, int, float]] = []
        self.episode_values: list[float] = []
        self.episode_timesteps: list[int] = []
        self.episode_lengths: list[int] = []
        self._progress, self._bar, self._since = progress, None, 0
        self._running, self._steps = np.empty(0), np.empty(0, dtype=int)

    def _on_training_start(self) -> None:
        self._running = np.full(self.training_env.num_envs, -np.inf)
        self._steps = np.zeros(self.training_env.num_envs, dtype=int)
        total = self.locals.get("total_timesteps")
        self._bar = tqdm(total=total, desc="train", disable=not self._progress, leave=False)

    def _on_step(self) -> bool:
        for i, (info, done) in enumerate(zip(self.locals["infos"], self.locals["dones"])):
            self._running[i] = max(self._running[i], float(info[self.key]))
            self._steps[i] += 1
            if done:
                self.episode_values.append(float(self._running[i]))
                self.episode_timesteps.append(int(self.num_timesteps))
                self.episode_lengths.append(int(self._steps[i]))
                self._running[i], self._steps[i] = -np.inf, 0
        if self._bar is not None:
            self._bar.update(self.training_env.num_envs)
        if self.num_timesteps % self.every_steps == 0:
            self._record()
        return True

    def _record(self) -> None:
        ended = self.episode_values[self._since :]
        running = self._running[np.isfinite(self._running)]
        value = float(np.mean(ended)) if ended else float(np.mean(running))
        self._since = len(self.episode_values)
        self.rows.append((len(self.episode_values), int(self.num_timesteps), value))
        if self._bar is not None:
            self._bar.set_postfix(episodes=len(self.episode_values), value=f"{value:.4g}")

    def _on_training_end(self) -> None:
        if self._bar is not None:
            self._bar.close()
