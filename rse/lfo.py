"""Learning from observation after the paper, on the same state-only demonstrations:

- **GAIfO** (Torabi, Warnell and Stone 2018, *Generative Adversarial Imitation from
  Observation*, arXiv:1807.06158): a discriminator ``D(s, s′)`` separates the expert's
  transitions from the agent's, and the agent is rewarded by it. The original trains
  TRPO on-policy; here the experiment's own off-policy agent (SB3's DDPG) trains on its
  replay, whose rewards are the current discriminator's at every sample
  (:class:`RelabelledReplayBuffer`), and the discriminator on that same replay against
  the demonstrations (:class:`GAIfOCallback`), as off-policy adversarial imitation does
  (Kostrikov et al. 2019, *Discriminator-Actor-Critic*, arXiv:1809.02925).
- **BCO(α)** (Torabi, Warnell and Stone 2018, *Behavioral Cloning from Observation*,
  IJCAI, arXiv:1805.01954): an inverse dynamics model ``a ≈ M(s, s′)`` fit on the agent's
  own exploration, the demonstrations' actions inferred by it, a policy cloned from them;
  then α-sized rounds of running that policy, refitting both (:func:`run_bco`).

Neither reads the demonstrations' actions. The paper's own rewards are in
:mod:`rse.rewards`. GAIfO's wiring into one run (:func:`gaifo_parts`) is the same for
the experiments' runs (:mod:`rse.pipeline.training`) and ``rse imitate``'s
(:func:`rse.own_task_methods.train_gaifo`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from torch import nn

from rse.agents import A2CSettings, DDPGSettings, DQNSettings, NamedAgent, make_agent
from rse.atomic_write import save_torch
from rse.bc import BCActor, fit_bc

#: a GAIfO run's discriminator at the end of training (its state dict), in its folder
DISCRIMINATOR_FILE = "discriminator.pt"


@dataclass(frozen=True)
class LfOSettings:
    """GAIfO's and BCO's settings (the papers' where they apply to our agents, else ours).

    GAIfO's reward is the discriminator's logit, ``log D − log(1 − D)`` (positive where
    D takes a transition for the expert's, negative where for the agent's): unlike
    ``−log(1 − D)`` (always > 0, a bonus for surviving) or ``log D`` (always < 0, a bonus
    for ending early) it has no sign of its own (Kostrikov et al. 2019, §4.1, on this
    bias). It is not free of it: once D tells the agent's transitions apart they score
    below 0, and where an env terminates, ending early then pays. The reacher's and the
    mover's episodes end by their time limit only, where no end is the agent's to choose.
    """

    disc_hidden: tuple[int, ...] = (256, 256)  # ours (GAIfO's is a TRPO-sized MLP)
    disc_learning_rate: float = 3e-4  # ours
    disc_batch_size: int = 256  # half expert, half agent transitions; ours
    disc_every: int = 1000  # env steps between discriminator phases; ours
    disc_updates: int = 100  # Adam steps per phase; ours
    #: λ of the gradient penalty on expert-agent interpolates (Gulrajani et al. 2017),
    #: as off-policy adversarial imitation uses it (Kostrikov et al. 2019: λ = 10)
    gradient_penalty: float = 10.0
    #: BCO: the share of the run's steps spent on the pre-demonstration exploration (a
    #: uniformly random policy), |I^pre|
    bco_pre_share: float = 0.5
    #: BCO(α): each later round runs the cloned policy for α·|I^pre| steps
    bco_alpha: float = 0.1
    #: BCO: Gaussian noise on the cloned policy's actions while it explores (ours)
    bco_noise: float = 0.1
    #: BCO: epochs of each inverse dynamics fit (its hidden layers are the actor's); ours
    idm_epochs: int = 10
    #: BCO: each cloning's epochs on the demonstrations, and both fits' batch and Adam
    #: step (the reacher's behaviour cloning at `default`)
    bc_epochs: int = 3
    bc_batch_size: int = 256
    bc_learning_rate: float = 1e-3


#: The settings every experiment's GAIfO and BCO runs use (``ExperimentConfig.lfo``
#: ``None``); changing them changes no config hash, so a test pins them.
DEFAULT_LFO = LfOSettings()


def _as_transitions(obs: np.ndarray, next_obs: np.ndarray, what: str) -> tuple[np.ndarray, ...]:
    obs, next_obs = np.asarray(obs, np.float32), np.asarray(next_obs, np.float32)
    if obs.ndim != 2 or obs.shape != next_obs.shape:
        raise ValueError(
            f"{what}: (N, obs_dim) states and next states, got {obs.shape} and {next_obs.shape}"
        )
    return obs, next_obs


class TransitionDiscriminator(nn.Module):
    """GAIfO's ``D(s, s′)``: the logit that the transition ``s → s′`` is the expert's."""

    def __init__(self, obs_dim: int, hidden: Sequence[int]) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        last = 2 * obs_dim
        for h in hidden:
            layers += [nn.Linear(last, h), nn.ReLU()]
            last = h
        layers.append(nn.Linear(last, 1))
        self.net = nn.Sequential(*layers)
        self.obs_dim = obs_dim

    def forward(self, obs: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
        """``(B, obs_dim)`` and ``(B, obs_dim)`` → logits ``(B,)``, with gradients."""
        return self.net(torch.cat([obs, next_obs], dim=-1)).squeeze(-1)

    @torch.no_grad()
    def predict(self, obs: np.ndarray, next_obs: np.ndarray) -> np.ndarray:
        """GAIfO's reward ``log D − log(1 − D)`` (the logit) of ``(N, obs_dim)``
        transitions, ``(N,)`` float32; eval mode, no gradients."""
        obs, next_obs = _as_transitions(obs, next_obs, "TransitionDiscriminator.predict")
        if obs.shape[1] != self.obs_dim:
            raise ValueError(
                f"states of {obs.shape[1]} numbers, the discriminator's {self.obs_dim}"
            )
        was = self.training
        self.eval()
        out = self(torch.from_numpy(obs), torch.from_numpy(next_obs)).numpy()
        self.train(was)
        return out


class DiscriminatorTrainer:
    """Adam on the discriminator's binary cross-entropy (expert 1, agent 0) plus the
    gradient penalty ``λ (‖∇D(x̂)‖ − 1)²`` at random interpolates ``x̂`` of the two.

    Args:
        expert_obs, expert_next: ``(N, obs_dim)``: the demonstrations' transitions
            (states only).
    """

    def __init__(
        self,
        discriminator: TransitionDiscriminator,
        expert_obs: np.ndarray,
        expert_next: np.ndarray,
        settings: LfOSettings,
        seed: int,
    ) -> None:
        obs, nxt = _as_transitions(expert_obs, expert_next, "expert transitions")
        self.disc, self.settings = discriminator, settings
        self.expert = torch.from_numpy(np.concatenate([obs, nxt], axis=1))
        self.opt = torch.optim.Adam(discriminator.parameters(), lr=settings.disc_learning_rate)
        self.gen = torch.Generator().manual_seed(seed)

    def update(self, agent_obs: torch.Tensor, agent_next: torch.Tensor) -> dict[str, float]:
        """One Adam step against a batch of the agent's transitions (as many expert
        ones, drawn at random); returns the loss and each side's accuracy."""
        d = self.disc.obs_dim
        idx = torch.randint(len(self.expert), (len(agent_obs),), generator=self.gen)
        expert = self.expert[idx]
        agent = torch.cat([agent_obs, agent_next], dim=1).float()
        self.disc.train()
        e_logit = self.disc(expert[:, :d], expert[:, d:])
        a_logit = self.disc(agent[:, :d], agent[:, d:])
        bce = nn.functional.binary_cross_entropy_with_logits
        loss = bce(e_logit, torch.ones_like(e_logit)) + bce(a_logit, torch.zeros_like(a_logit))
        if self.settings.gradient_penalty > 0:
            u = torch.rand(len(agent), 1, generator=self.gen)
            mix = (u * expert + (1 - u) * agent).requires_grad_(True)
            (grad,) = torch.autograd.grad(
                self.disc(mix[:, :d], mix[:, d:]).sum(), mix, create_graph=True
            )
            loss = loss + self.settings.gradient_penalty * ((grad.norm(dim=1) - 1) ** 2).mean()
        self.opt.zero_grad()
        loss.backward()
        self.opt.step()
        return {
            "loss": float(loss.detach()),
            "expert_accuracy": float((e_logit > 0).float().mean()),
            "agent_accuracy": float((a_logit < 0).float().mean()),
        }


class RelabelledReplayBuffer(ReplayBuffer):
    """SB3's :class:`~stable_baselines3.common.buffers.ReplayBuffer` whose sampled
    rewards are ``reward_fn(obs, next_obs)`` at the time of sampling: the reward stored
    with a transition (the env's) is never read, and a reward that changes while the
    agent learns (GAIfO's discriminator) relabels the whole replay.

    Args:
        reward_fn: ``(B, obs_dim)`` and ``(B, obs_dim)`` tensors → ``(B,)`` rewards.
    """

    def __init__(
        self,
        *args: Any,
        reward_fn: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
        **kwargs: Any,
    ) -> None:
        super().__init__(*args, **kwargs)
        self.reward_fn = reward_fn

    def _get_samples(self, batch_inds: np.ndarray, env=None):  # noqa: ANN001 (SB3's)
        data = super()._get_samples(batch_inds, env)
        with torch.no_grad():
            reward = self.reward_fn(data.observations, data.next_observations)
        return data._replace(rewards=reward.reshape(-1, 1).to(data.rewards.dtype))


def discriminator_reward(discriminator: TransitionDiscriminator):
    """The replay's reward function of :class:`RelabelledReplayBuffer`: the
    discriminator's logit, in eval mode."""

    def reward(obs: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
        was = discriminator.training
        discriminator.eval()
        out = discriminator(obs.float(), next_obs.float())
        discriminator.train(was)
        return out

    return reward


class GAIfOCallback(BaseCallback):
    """Every ``disc_every`` env steps after the agent's warm-up, ``disc_updates``
    discriminator steps on batches of the agent's replay; a row of the last step's
    loss and accuracies per phase in :attr:`history`."""

    def __init__(self, trainer: DiscriminatorTrainer, learning_starts: int) -> None:
        super().__init__()
        self.trainer, self.learning_starts = trainer, learning_starts
        self.history: list[dict[str, float]] = []

    def _on_step(self) -> bool:
        s = self.trainer.settings
        n = self.num_timesteps
        if n >= self.learning_starts and n % s.disc_every == 0:
            for _ in range(s.disc_updates):
                batch = self.model.replay_buffer.sample(s.disc_batch_size // 2)
                stats = self.trainer.update(batch.observations, batch.next_observations)
            self.history.append({"timesteps": n, **stats})
        return True


@dataclass(frozen=True)
class GAIfOParts:
    """GAIfO's parts of one run: the discriminator, the off-policy agent whose replay it
    relabels (:class:`RelabelledReplayBuffer`), and the callback that trains it on that
    replay after the agent's warm-up (:class:`GAIfOCallback`)."""

    discriminator: TransitionDiscriminator
    agent: Any
    callback: GAIfOCallback

    def save(self, folder: Path) -> None:
        """The discriminator's weights in a run's folder (:data:`DISCRIMINATOR_FILE`)."""
        save_torch(self.discriminator.state_dict(), Path(folder) / DISCRIMINATOR_FILE)

    def extras(self) -> dict[str, Any]:
        """What a run's result keeps of them: the discriminator's training history."""
        return {"discriminator": self.callback.history}


def gaifo_parts(
    env: Any,
    agent: DDPGSettings | DQNSettings | A2CSettings | NamedAgent,
    expert_obs: np.ndarray,
    expert_next: np.ndarray,
    settings: LfOSettings,
    seed: int,
) -> GAIfOParts:
    """GAIfO wired into one run, the experiments' and ``rse imitate``'s alike: the
    discriminator (torch seeded with ``seed`` first), its trainer on the demonstrations'
    transitions, the agent :func:`rse.agents.make_agent` builds from ``agent`` on
    ``env`` with the discriminator's relabelled replay, and the callback that trains the
    discriminator from the agent's ``learning_starts`` on.

    :param env: the agent's VecEnv.
    :param agent: the agent's settings (an off-policy one: the pipeline's DDPG, or
        ``rse imitate``'s :class:`rse.agents.NamedAgent`).
    :param expert_obs: ``(N, obs_dim)``, the demonstrations' ``s`` (states only).
    :param expert_next: ``(N, obs_dim)``, their ``s′``.
    :param settings: the discriminator's settings (:class:`LfOSettings`).
    :param seed: the run's seed.
    """
    torch.manual_seed(seed)
    disc = TransitionDiscriminator(expert_obs.shape[1], settings.disc_hidden)
    trainer = DiscriminatorTrainer(disc, expert_obs, expert_next, settings, seed)
    learner = make_agent(
        env,
        agent,
        seed,
        replay_buffer_class=RelabelledReplayBuffer,
        replay_buffer_kwargs={"reward_fn": discriminator_reward(disc)},
    )
    return GAIfOParts(disc, learner, GAIfOCallback(trainer, learner.learning_starts))


def fit_inverse_dynamics(
    obs: np.ndarray,
    next_obs: np.ndarray,
    actions: np.ndarray,
    hidden: Sequence[int],
    epochs: int,
    batch_size: int,
    learning_rate: float,
    seed: int,
) -> BCActor:
    """BCO's inverse dynamics model ``M(s, s′) → a``: an actor-shaped MLP (tanh output,
    actions in [-1, 1]) regressed on ``(N, 2 obs_dim)`` inputs by mean-squared error."""
    obs, next_obs = _as_transitions(obs, next_obs, "fit_inverse_dynamics")
    return fit_bc(
        np.concatenate([obs, next_obs], axis=1),
        actions,
        hidden,
        epochs,
        batch_size,
        learning_rate,
        seed=seed,
        progress=False,
    )


def infer_actions(model: BCActor, obs: np.ndarray, next_obs: np.ndarray) -> np.ndarray:
    """The actions ``(N, act_dim)`` that ``model`` says led from ``obs`` to ``next_obs``."""
    obs, next_obs = _as_transitions(obs, next_obs, "infer_actions")
    return model.act(np.concatenate([obs, next_obs], axis=1))


def explore(
    env: gym.Env, policy: Callable[[np.ndarray], np.ndarray], steps: int, seed: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """``steps`` env steps of ``policy`` (episodes reset with seeds ``seed, seed+1, …``):
    ``(obs, actions, next_obs, episodes)``, copies (never views of the env's buffers)."""
    obs_l, act_l, nxt_l = [], [], []
    episode = 0
    obs, _ = env.reset(seed=seed)
    for _ in range(steps):
        action = np.asarray(policy(obs), dtype=np.float32)
        nxt, _, terminated, truncated, _ = env.step(action)
        obs_l.append(np.array(obs, np.float32))
        act_l.append(action.copy())
        nxt_l.append(np.array(nxt, np.float32))
        obs = nxt
        if terminated or truncated:
            episode += 1
            obs, _ = env.reset(seed=seed + episode)
    return np.stack(obs_l), np.stack(act_l), np.stack(nxt_l), episode


def run_bco(
    make_env: Callable[[], gym.Env],
    expert_obs: np.ndarray,
    expert_next: np.ndarray,
    steps: int,
    evaluate: Callable[[Callable[[np.ndarray], np.ndarray]], float],
    hidden: Sequence[int],
    settings: LfOSettings,
    seed: int,
    episode_steps: int,
) -> tuple[list[tuple[int, int, float]], dict[str, Any]]:
    """BCO(α) within ``steps`` env steps: ``bco_pre_share`` of them random exploration,
    then rounds of ``bco_alpha`` times that many steps of the cloned policy (with
    ``bco_noise``), each followed by refitting the inverse dynamics model on every
    transition so far, re-inferring the demonstrations' actions and cloning anew.

    Returns:
        the curve rows ``(episode, timesteps, measure)`` (``evaluate`` of the cloned
        policy after each round, at the env steps used so far; episodes counted as
        ``timesteps // episode_steps``) and extras (each round's inverse dynamics error
        on its newest exploration, before it was fit on it).
    """
    if not 0 < settings.bco_pre_share <= 1 or settings.bco_alpha <= 0:
        raise ValueError(f"BCO needs 0 < bco_pre_share <= 1 and bco_alpha > 0: {settings}")
    env = make_env()
    if not isinstance(env.action_space, gym.spaces.Box):
        raise ValueError(f"BCO here takes Box actions, not {env.action_space}")
    rng = np.random.default_rng(seed)
    space = env.action_space
    pre = max(1, int(settings.bco_pre_share * steps))
    rounds = max(1, int(settings.bco_alpha * pre))
    data = explore(env, lambda _: rng.uniform(space.low, space.high).astype(np.float32), pre, seed)
    obs, act, nxt = data[:3]
    used, rows, idm_errors = pre, [], []
    episode_seed = seed + 1_000_000  # the rounds' resets, apart from the exploration's
    k = 0
    while True:
        idm = fit_inverse_dynamics(
            obs,
            nxt,
            act,
            hidden,
            settings.idm_epochs,
            settings.bc_batch_size,
            settings.bc_learning_rate,
            seed + k,
        )
        guessed = infer_actions(idm, expert_obs, expert_next)
        policy = fit_bc(
            expert_obs,
            guessed,
            hidden,
            settings.bc_epochs,
            settings.bc_batch_size,
            settings.bc_learning_rate,
            seed=seed + k,
            progress=False,
        )
        rows.append((used // episode_steps, used, evaluate(policy.act)))
        todo = min(rounds, steps - used)
        if todo <= 0:
            break

        def noisy(o: np.ndarray, policy: BCActor = policy) -> np.ndarray:
            a = policy.act(o) + settings.bco_noise * rng.standard_normal(space.shape)
            return np.clip(a, space.low, space.high).astype(np.float32)

        o2, a2, n2, _ = explore(env, noisy, todo, episode_seed + k * 10_000)
        idm_errors.append(float(np.sqrt(((infer_actions(idm, o2, n2) - a2) ** 2).mean())))
        obs, act, nxt = (
            np.concatenate([obs, o2]),
            np.concatenate([act, a2]),
            np.concatenate([nxt, n2]),
        )
        used += todo
        k += 1
    env.close()
    return rows, {"bco_rounds": k, "bco_pre_steps": pre, "idm_rmse_on_new": idm_errors}


@dataclass(frozen=True)
class LaterMethod:
    """How the experiments' pipeline (:func:`rse.pipeline.training.train_variant`) runs
    one later method, which a ``RewardVariant.lfo`` names by its key in
    :data:`LATER_METHODS`: as its own learner (``run``, called as :func:`run_bco` is), or
    as the experiment's stable-baselines3 agent wired to the demonstrations (``parts``,
    called as :func:`gaifo_parts` is; what it returns has an ``agent``, a ``callback``
    trained beside it, ``save(folder)`` and ``extras()``, as :class:`GAIfOParts`)."""

    #: the learner as a run's result records it (``{sb3}``: stable-baselines3's version)
    learner: str
    run: Callable[..., tuple[list[tuple[int, int, float]], dict[str, Any]]] | None = None
    parts: Callable[..., Any] | None = None


#: the later methods by the name a ``RewardVariant.lfo`` gives them: a new one is its
#: function in this module, its entry here and its variant in an experiment's config
LATER_METHODS = {
    "gaifo": LaterMethod("stable-baselines3 {sb3} DDPG, GAIfO (rse.lfo)", parts=gaifo_parts),
    "bco": LaterMethod("BCO(alpha) (rse.lfo)", run=run_bco),
}
