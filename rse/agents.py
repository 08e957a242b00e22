"""The stable-baselines3 agents of the paper's appendix (DDPG §6.1/6.3, DQN §6.4, A2C for
§4.4's A3C): their settings, how each is built, and the numerics they run with; and
``rse imitate``'s agents, stable-baselines3's algorithms by name at their library's
defaults (:class:`NamedAgent`). :func:`make_agent` builds either."""

from __future__ import annotations

import dataclasses
import inspect
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import A2C, DDPG, DQN
from stable_baselines3.common.noise import OrnsteinUhlenbeckActionNoise
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.vec_env import VecEnv
from torch import nn

from rse.replay import FrameReplayBuffer, is_frame_stack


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


def make_ddpg(
    env: VecEnv | gym.Env,
    settings: DDPGSettings,
    seed: int,
    fast: bool = True,
    replay_buffer_class: type | None = None,
    replay_buffer_kwargs: dict | None = None,
) -> DDPG:
    """A DDPG agent with tanh actor output (SB3's default for DDPG) and OU noise;
    ``fast``: see :func:`fast_numerics`; ``replay_buffer_class``/``_kwargs``: SB3's
    (GAIfO's relabelled replay, :class:`rse.lfo.RelabelledReplayBuffer`)."""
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
        replay_buffer_class=replay_buffer_class,
        replay_buffer_kwargs=replay_buffer_kwargs,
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
    :func:`fast_numerics`; stacks of frames go to a :class:`rse.replay.FrameReplayBuffer`."""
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
        # stacks of frames: each frame kept once, the same samples (rse.replay)
        replay_buffer_class=FrameReplayBuffer if is_frame_stack(env.observation_space) else None,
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


#: the agents ``rse imitate --agent`` names (stable-baselines3's algorithms, and
#: :data:`BATCHED`), and the action spaces they take
AGENTS: dict[str, tuple[str, tuple[type, ...]]] = {
    "ddpg": ("DDPG", (gym.spaces.Box,)),
    "td3": ("TD3", (gym.spaces.Box,)),
    "sac": ("SAC", (gym.spaces.Box,)),
    "dqn": ("DQN", (gym.spaces.Discrete,)),
    "a2c": ("A2C", (gym.spaces.Box, gym.spaces.Discrete)),
    "ppo": ("PPO", (gym.spaces.Box, gym.spaces.Discrete)),
    "batched_ddpg": ("BatchedDDPG", (gym.spaces.Box,)),
}
#: :class:`rse.batched.BatchedDDPG` with stable-baselines3 DDPG's defaults as
#: ``agent="ddpg"`` runs it (:func:`batched_ddpg_settings`): the same algorithm in the
#: batched learner's float32 arithmetic, one agent here
BATCHED = "batched_ddpg"
#: the stable-baselines3 agents that learn from a replay (GAIfO relabels it)
OFF_POLICY = ("ddpg", "td3", "sac", "dqn")
#: DDPG's and TD3's exploration: Gaussian noise of this σ on actions scaled to [-1, 1],
#: a tenth of the half-range (stable-baselines3 adds none by default; RL Baselines3
#: Zoo's TD3 uses 0.1)
ACTION_NOISE = 0.1
#: the discount of ``rse imitate``'s agents (stable-baselines3's default for every agent
#: of :data:`AGENTS`), also that of an absorbing state's value
#: (:class:`rse.rewards.Termination`)
GAMMA = 0.99


@dataclass(frozen=True)
class NamedAgent:
    """A stable-baselines3 algorithm of :data:`AGENTS` by name, with an ``MlpPolicy`` at
    the library's defaults but :data:`GAMMA`, CPU, no output and, for DDPG and TD3,
    Gaussian noise of :data:`ACTION_NOISE` (``rse imitate``'s agents; the paper's are
    configured by :class:`DDPGSettings`, :class:`DQNSettings`, :class:`A2CSettings`).

    :param kind: a key of :data:`AGENTS` but :data:`BATCHED`.
    :param kwargs: the constructor's keyword arguments on top (``--agent-kwargs``,
        checked by :func:`rse.agent_kwargs.check_agent_kwargs`; ``verbose`` and
        ``device`` among them replace rse's).
    :param tensorboard: stable-baselines3's ``tensorboard_log`` folder, or ``None``.
    """

    kind: str
    kwargs: Mapping[str, Any] = field(default_factory=dict)
    tensorboard: str | None = None


def make_named_agent(env: VecEnv, agent: NamedAgent, seed: int, **replay: Any):
    """The stable-baselines3 agent :class:`NamedAgent` describes, on ``env``; ``replay``:
    constructor arguments besides (GAIfO's relabelled replay), which ``agent.kwargs``
    come after."""
    import stable_baselines3
    from stable_baselines3.common.noise import NormalActionNoise

    kwargs = {**replay, **agent.kwargs}
    if agent.kind in ("ddpg", "td3"):  # SB3 adds it to actions scaled to [-1, 1]
        n = int(np.prod(env.action_space.shape))
        kwargs.setdefault("action_noise", NormalActionNoise(np.zeros(n), np.full(n, ACTION_NOISE)))
    cls = getattr(stable_baselines3, AGENTS[agent.kind][0])
    # ``verbose`` and ``device`` are the user's to set (--agent-kwargs); the others
    # rse's (:data:`rse.agent_kwargs.RSE_SETS`)
    settings = {"verbose": 0, "device": "cpu", **kwargs}
    return cls(
        "MlpPolicy", env, seed=seed, gamma=GAMMA, tensorboard_log=agent.tensorboard, **settings
    )


def batched_ddpg_settings(
    net_arch: Sequence[int] | None, overrides: Mapping[str, Any] | None = None
) -> DDPGSettings:
    """stable-baselines3 DDPG's defaults (2.x: 400-300 layers initialized as
    ``nn.Linear`` is, learning rate 1e-3, batch 256, 100 uniform warm-up steps, τ 0.005,
    a gradient step per env step, replay 1M) in :class:`DDPGSettings`, with
    :data:`GAMMA`: :data:`BATCHED`'s settings.

    :param net_arch: the hidden layers; ``None``: 400-300.
    :param overrides: settings of :data:`rse.agent_kwargs.BATCHED_KWARGS` that replace
        the defaults (``--agent-kwargs``, checked by
        :func:`rse.agent_kwargs.check_agent_kwargs`).
    """
    import stable_baselines3

    defaults = inspect.signature(stable_baselines3.DDPG.__init__).parameters
    arch = tuple(net_arch) if net_arch is not None else (400, 300)  # TD3Policy's default
    settings = DDPGSettings(
        net_arch=arch,
        final_layer_init=1 / math.sqrt(arch[-1]),  # nn.Linear's U(±1/√fan_in)
        **{
            f: defaults[f].default
            for f in (
                "buffer_size",
                "learning_rate",
                "batch_size",
                "tau",
                "learning_starts",
                "train_freq",
                "gradient_steps",
            )
        },
        gamma=GAMMA,
    )
    return dataclasses.replace(settings, **dict(overrides or {}))


def make_agent(
    env: VecEnv,
    settings: DDPGSettings | DQNSettings | A2CSettings | NamedAgent,
    seed: int,
    **replay: Any,
):
    """The one factory of the stable-baselines3 agents, the pipeline's and ``rse
    imitate``'s: the agent that ``settings`` configure (the paper's DDPG, DQN or A2C), or
    the algorithm a :class:`NamedAgent` names (:func:`make_named_agent`). ``replay``:
    the replay buffer's options (:func:`make_ddpg`'s; GAIfO's relabelled replay), for
    DDPG and the named agents."""
    if isinstance(settings, NamedAgent):
        return make_named_agent(env, settings, seed, **replay)
    if isinstance(settings, DDPGSettings):
        return make_ddpg(env, settings, seed=seed, **replay)
    if replay:
        raise TypeError(f"replay buffer options are DDPG's: {sorted(replay)}")
    if isinstance(settings, DQNSettings):
        return make_dqn(env, settings, seed=seed)
    if isinstance(settings, A2CSettings):
        return make_a2c(env, settings, seed=seed)
    raise TypeError(f"no agent for settings of type {type(settings).__name__}")
