"""K independent DDPG agents trained in one process as batched networks.

The algorithm is stable-baselines3's DDPG (its TD3 with one critic, no target-policy
noise and an actor update every step) with the settings of :class:`DDPGSettings`; what
changes is only how the arithmetic is laid out. Agent ``k``'s weights are slice ``k`` of
stacked tensors ``(K, in, out)``, every layer of every agent is one ``baddbmm``, the
backward pass is written out by hand (about twice autograd's speed at these sizes), one
Adam updates all agents' stacked tensors (Adam is elementwise, so that is K separate Adams
with the same step count), and denormal floats are flushed to zero (Adam's moments of dead
ReLU units go subnormal and otherwise halve the speed). Each agent has its own replay
buffer, OU noise, random generators and environment, so agent ``k``'s run does not depend
on the other agents of its batch (tested, to float32 tolerance: the batched GEMMs and a
shared reward model's call may round differently with another batch size, and training
amplifies that, so a curve is bitwise reproducible only in the same batch), and one
update equals SB3's on the same weights and batch (tested, to float32 tolerance).

An estimated reward is computed when a minibatch first needs it, not at its step
(:class:`AgentRewards`, :meth:`ReplayBuffers.settle`): the transitions of many steps go
to the state model in one call, which for the mover's LSTM is several times cheaper than
a call per step. The agent trains on the same rewards (to the float32 rounding of the
model's batch size) at the same updates; only ``info["estimated_reward"]`` is not filled.

Shapes: ``K`` agents, ``B`` the minibatch, ``O`` the observation size, ``A`` the action
size.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from rse.agents import DDPGSettings

#: the learner's name and version, recorded with every run it trains
LEARNER = "rse.batched.BatchedDDPG 2"
# 1: the estimated reward computed at every step; 2: when a minibatch needs it


def _uniform(shape: tuple[int, ...], bound: float, gen: torch.Generator) -> torch.Tensor:
    return (torch.rand(shape, generator=gen) * 2 - 1) * bound


class BatchedMLP:
    """K MLPs of one shape: ReLU between layers, ``tanh`` or nothing on the output.

    Attributes:
        weights: per layer ``(K, out, in)`` (``nn.Linear.weight``'s layout, which makes
            the backward GEMMs ~10-15% faster here than ``(K, in, out)``).
        biases: per layer ``(K, 1, out)``.
    """

    def __init__(self, weights: list[torch.Tensor], biases: list[torch.Tensor], tanh: bool):
        self.weights, self.biases, self.tanh = weights, biases, tanh

    @classmethod
    def init(
        cls,
        sizes: Sequence[int],
        gens: Sequence[torch.Generator],
        final_bound: float,
        tanh: bool,
    ) -> BatchedMLP:
        """PyTorch's ``nn.Linear`` initialization, ``U(±1/√fan_in)`` for weights and
        biases, except the last layer's ``U(±final_bound)`` (§6.1); agent ``k`` draws from
        ``gens[k]`` alone."""
        weights, biases = [], []
        n = len(sizes) - 1
        for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
            bound = final_bound if i == n - 1 else 1 / math.sqrt(a)
            w, c = [], []
            for g in gens:  # weight then bias, per agent, as nn.Linear draws them
                w.append(_uniform((b, a), bound, g))
                c.append(_uniform((1, b), bound, g))
            weights.append(torch.stack(w))
            biases.append(torch.stack(c))
        return cls(weights, biases, tanh)

    @property
    def params(self) -> list[torch.Tensor]:
        return [*self.weights, *self.biases]

    def clone(self) -> BatchedMLP:
        return BatchedMLP(
            [w.clone() for w in self.weights], [b.clone() for b in self.biases], self.tanh
        )

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """``(K, B, in)`` → ``(K, B, out)`` and the layers' inputs, for :meth:`backward`."""
        inputs = []
        h = x
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            inputs.append(h)
            h = torch.baddbmm(b, h, w.transpose(1, 2))
            if i < last:
                h = h.clamp_min_(0.0)
        if self.tanh:
            h = torch.tanh(h)
        return h, inputs

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        return self.forward(x)[0]

    def backward(
        self,
        out: torch.Tensor,
        inputs: list[torch.Tensor],
        grad_out: torch.Tensor,
        param_grads: bool = True,
        input_grad: bool = False,
    ) -> tuple[list[torch.Tensor] | None, torch.Tensor | None]:
        """Gradients of a loss with ``∂loss/∂out = grad_out`` ``(K, B, out)``.

        Returns:
            ``(grads, input grad)``: the gradients in :attr:`params`' order (or ``None``)
            and ``∂loss/∂x`` ``(K, B, in)`` (or ``None``).
        """
        d = grad_out * (1 - out * out) if self.tanh else grad_out
        gw: list[torch.Tensor] = [None] * len(self.weights)  # type: ignore[list-item]
        gb: list[torch.Tensor] = [None] * len(self.weights)  # type: ignore[list-item]
        dx = None
        for i in range(len(self.weights) - 1, -1, -1):
            h = inputs[i]
            if param_grads:
                gw[i] = torch.bmm(d.transpose(1, 2), h)
                gb[i] = d.sum(1, keepdim=True)
            if i > 0 or input_grad:
                dh = torch.bmm(d, self.weights[i])
                if i > 0:  # h = relu(previous layer): pass the gradient where h > 0
                    d = torch.ops.aten.threshold_backward(dh, h, 0.0)
                else:
                    dx = dh
        return ([*gw, *gb] if param_grads else None), dx


@dataclass
class Batch:
    """A minibatch per agent: ``obs``/``next_obs`` ``(K, B, O)``, ``actions`` ``(K, B, A)``
    in [-1, 1], ``rewards`` and ``dones`` ``(K, B, 1)`` (``dones``: terminated, not
    truncated)."""

    obs: torch.Tensor
    actions: torch.Tensor
    next_obs: torch.Tensor
    rewards: torch.Tensor
    dones: torch.Tensor


class ReplayBuffers:
    """One replay buffer per agent, preallocated ``(K, capacity, ·)`` float32 arrays
    (``22·capacity·4`` bytes per agent for the 9-d reacher: 88 MB at the paper's 1M; the
    pages are touched only as they fill). Circular, as SB3's, and sampled uniformly from
    what each holds, by each agent's own generator.

    A transition may be added with its reward *pending* (an estimated reward not computed
    yet): :attr:`settle` is then called, and must fill every pending reward, before a
    minibatch that holds one is taken and before a pending slot is overwritten.
    """

    def __init__(self, k: int, capacity: int, obs_dim: int, act_dim: int) -> None:
        self.k, self.capacity = k, capacity
        self.obs = np.zeros((k, capacity, obs_dim), np.float32)
        self.next_obs = np.zeros((k, capacity, obs_dim), np.float32)
        self.actions = np.zeros((k, capacity, act_dim), np.float32)
        self.rewards = np.zeros((k, capacity, 1), np.float32)
        self.dones = np.zeros((k, capacity, 1), np.float32)
        self.pending = np.zeros((k, capacity), bool)
        self.settle: Callable[[], None] | None = None
        self.pos, self.size = 0, 0

    @staticmethod
    def bytes_per_agent(capacity: int, obs_dim: int, act_dim: int) -> int:
        return 4 * capacity * (2 * obs_dim + act_dim + 2) + capacity

    def add(self, obs, actions, next_obs, rewards, dones, pending=None) -> None:
        """One transition per agent: ``(K, O)``, ``(K, A)``, ``(K, O)``, ``(K,)``, ``(K,)``;
        ``pending`` ``(K,)`` marks the agents whose reward :attr:`settle` fills later."""
        p = self.pos
        if self.pending[:, p].any():  # about to be overwritten
            self._settle()
        self.obs[:, p] = obs
        self.actions[:, p] = actions
        self.next_obs[:, p] = next_obs
        self.rewards[:, p, 0] = rewards
        self.dones[:, p, 0] = dones
        self.pending[:, p] = False if pending is None else pending
        self.pos = (p + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def _settle(self) -> None:
        if self.settle is None:
            raise RuntimeError("pending rewards in a replay buffer with no settle")
        self.settle()
        if self.pending.any():
            raise RuntimeError("settle left rewards pending")

    def sample(self, batch_size: int, rngs: Sequence[np.random.Generator]) -> Batch:
        idx = np.stack([r.integers(0, self.size, batch_size) for r in rngs])  # (K, B)
        rows = np.arange(self.k)[:, None]
        if self.pending[rows, idx].any():
            self._settle()

        def take(a: np.ndarray) -> torch.Tensor:
            return torch.from_numpy(a[rows, idx])

        return Batch(
            take(self.obs),
            take(self.actions),
            take(self.next_obs),
            take(self.rewards),
            take(self.dones),
        )


class OUNoise:
    """SB3's ``OrnsteinUhlenbeckActionNoise`` (``dt = 0.01``) for each of K agents, each
    drawing from its own generator: ``x ← x + θ(μ − x)dt + σ√dt·N(0, 1)``."""

    def __init__(self, k: int, act_dim: int, theta: float, sigma: float, dt: float = 1e-2):
        self.theta, self.sigma, self.dt = theta, sigma, dt
        self.x = np.zeros((k, act_dim))

    def __call__(self, rngs: Sequence[np.random.Generator]) -> np.ndarray:
        z = np.stack([r.normal(size=self.x.shape[1]) for r in rngs])
        self.x = self.x - self.theta * self.x * self.dt + self.sigma * math.sqrt(self.dt) * z
        return self.x

    def reset(self, which: np.ndarray) -> None:
        self.x[which] = 0.0


class GaussianNoise:
    """SB3's ``NormalActionNoise``, ``N(0, σ²)`` drawn anew at every step, for each agent
    from its own generator (as many as it is given): the exploration :func:`rse.imitate`
    gives DDPG and TD3 (:data:`rse.agents.ACTION_NOISE`)."""

    def __init__(self, act_dim: int, sigma: float):
        self.act_dim, self.sigma = act_dim, sigma

    def __call__(self, rngs: Sequence[np.random.Generator]) -> np.ndarray:
        return np.stack([r.normal(0.0, self.sigma, self.act_dim) for r in rngs])

    def reset(self, which: np.ndarray) -> None:
        """Nothing to reset: no step's noise depends on the last."""


class BatchedDDPG:
    """K DDPG agents of one shape (see the module docstring).

    Args:
        obs_dim, act_dim: the observation and action sizes (actions in [-1, 1]).
        settings: the §6.1 settings shared by all agents.
        seeds: one per agent; agent ``k``'s initialization, exploration and minibatches
            come from generators seeded by ``seeds[k]`` alone.
        noise: the exploration noise (:class:`OUNoise`, :class:`GaussianNoise`);
            ``None``: OU noise of ``settings`` (§6.1).
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        settings: DDPGSettings,
        seeds: Sequence[int],
        noise: OUNoise | GaussianNoise | None = None,
    ) -> None:
        torch.set_flush_denormal(True)
        self.settings, self.k = settings, len(seeds)
        self.obs_dim, self.act_dim = obs_dim, act_dim
        gens = [torch.Generator().manual_seed(int(s)) for s in seeds]
        hidden = list(settings.net_arch)
        bound = settings.final_layer_init
        self.actor = BatchedMLP.init([obs_dim, *hidden, act_dim], gens, bound, tanh=True)
        self.critic = BatchedMLP.init([obs_dim + act_dim, *hidden, 1], gens, bound, tanh=False)
        self.actor_target, self.critic_target = self.actor.clone(), self.critic.clone()
        self.rngs = [np.random.default_rng(int(s)) for s in seeds]
        self.buffers = ReplayBuffers(self.k, settings.buffer_size, obs_dim, act_dim)
        if noise is None:
            noise = OUNoise(self.k, act_dim, settings.ou_theta, settings.ou_sigma)
        self.noise = noise
        self._make_optimizers()
        self.n_updates = 0

    def _make_optimizers(self) -> None:
        lr = self.settings.learning_rate
        self.actor_opt = torch.optim.Adam(self.actor.params, lr=lr, fused=True)
        self.critic_opt = torch.optim.Adam(self.critic.params, lr=lr, fused=True)

    # -- acting -------------------------------------------------------------------
    @torch.no_grad()
    def predict(self, obs: np.ndarray) -> np.ndarray:
        """The deterministic actions ``(K, A)`` of observations ``(K, O)``."""
        x = torch.as_tensor(np.asarray(obs, np.float32)).reshape(self.k, 1, self.obs_dim)
        return self.actor(x)[:, 0].numpy()

    def explore(self, obs: np.ndarray, steps_done: int) -> np.ndarray:
        """Actions as SB3's DDPG collects them: uniform in [-1, 1] before
        ``learning_starts``, then the actor's; the noise added, clipped to [-1, 1]."""
        if steps_done < self.settings.learning_starts:
            a = np.stack([r.uniform(-1, 1, self.act_dim) for r in self.rngs]).astype(np.float32)
        else:
            a = self.predict(obs)
        return np.clip(a + self.noise(self.rngs), -1, 1).astype(np.float32)

    # -- learning -----------------------------------------------------------------
    @torch.no_grad()
    def update(self, batch: Batch) -> None:
        """One gradient step of every agent on its minibatch: the critic on the TD
        target of the target networks, then the actor on −Q(s, μ(s)) of the updated
        critic, then Polyak averaging of both targets with τ (SB3's ``TD3.train`` with
        DDPG's settings)."""
        s = self.settings
        n = batch.obs.shape[1]
        next_a = self.actor_target(batch.next_obs).clamp_(-1, 1)
        next_q = self.critic_target(torch.cat([batch.next_obs, next_a], -1))
        target = batch.rewards + (1 - batch.dones) * s.gamma * next_q
        # critic: mean over the batch of (Q − y)², per agent
        q, q_in = self.critic.forward(torch.cat([batch.obs, batch.actions], -1))
        grads, _ = self.critic.backward(q, q_in, (q - target) * (2.0 / n))
        for p, g in zip(self.critic.params, grads):
            p.grad = g
        self.critic_opt.step()
        # actor: −mean over the batch of Q(s, μ(s)), through the updated critic
        a, a_in = self.actor.forward(batch.obs)
        q, q_in = self.critic.forward(torch.cat([batch.obs, a], -1))
        _, dx = self.critic.backward(
            q, q_in, torch.full_like(q, -1.0 / n), param_grads=False, input_grad=True
        )
        grads, _ = self.actor.backward(a, a_in, dx[..., self.obs_dim :])
        for p, g in zip(self.actor.params, grads):
            p.grad = g
        self.actor_opt.step()
        for net, tgt in ((self.critic, self.critic_target), (self.actor, self.actor_target)):
            torch._foreach_lerp_(tgt.params, net.params, s.tau)
        self.n_updates += 1

    def train_step(self) -> None:
        """``gradient_steps`` updates on minibatches from each agent's buffer."""
        for _ in range(self.settings.gradient_steps):
            self.update(self.buffers.sample(self.settings.batch_size, self.rngs))

    # -- SB3 interchange ------------------------------------------------------------
    def actor_state_dict(self, k: int) -> dict[str, torch.Tensor]:
        """Agent ``k``'s actor as the ``state_dict`` of SB3's DDPG actor."""
        out = {}
        for i, (w, b) in enumerate(zip(self.actor.weights, self.actor.biases)):
            out[f"mu.{2 * i}.weight"] = w[k].clone()
            out[f"mu.{2 * i}.bias"] = b[k, 0].clone()
        return out

    def sb3_layers(self, model) -> list[tuple[torch.Tensor, torch.Tensor, torch.nn.Linear]]:
        """``(weights, biases, SB3's nn.Linear)`` of every layer of actor, critic and their
        targets, this learner's stacked tensors beside an SB3 DDPG's layers."""
        pol = model.policy
        pairs = (
            (self.actor, pol.actor.mu),
            (self.actor_target, pol.actor_target.mu),
            (self.critic, pol.critic.qf0),
            (self.critic_target, pol.critic_target.qf0),
        )
        out = []
        for net, seq in pairs:
            linears = [m for m in seq if isinstance(m, torch.nn.Linear)]
            out += list(zip(net.weights, net.biases, linears))
        return out

    def load_sb3(self, k: int, model) -> None:
        """Copy an SB3 DDPG's actor, critic and their targets into slot ``k`` (for the
        equivalence tests), and reset the optimizers' state."""
        for w, b, lin in self.sb3_layers(model):
            w[k].copy_(lin.weight.detach())
            b[k, 0].copy_(lin.bias.detach())
        self._make_optimizers()


# -- the rollout loop -------------------------------------------------------------------


class AgentRewards:
    """Each agent's training reward: its env's own, or an estimated reward that replaces
    it (plus an ``info`` term such as r_env). Agents whose rewards share one state model
    (the same object: several seeds of a variant, or variants that differ only in ψ)
    share its calls; each then applies its own formula
    (:meth:`rse.rewards.EstimatedReward.of_error`).

    :meth:`step` notes a step's model inputs (each agent's history window, action and
    target, copied) and :meth:`settle` computes every noted step in one model call per
    model, in chunks of :attr:`CHUNK` transitions: the error of a transition does not
    depend on when it is computed (up to the float32 rounding of the batch size).

    Args:
        rewards: per agent ``None`` (the env's reward) or ``(reward, env_term,
            target_key)`` as :class:`rse.rewards.VecEstimatedReward` takes them.
    """

    #: transitions per model call at most (the LSTM's cost per transition is lowest
    #: from about 50 to 250 at a time)
    CHUNK = 256

    def __init__(self, rewards: Sequence[tuple | None]) -> None:
        from rse.rewards import HistoryWindows

        self.rewards = list(rewards)
        by_model: dict[int, list[int]] = {}
        for k, r in enumerate(rewards):
            if r is not None:
                by_model.setdefault(id(r[0].model), []).append(k)
        self.groups: list[tuple[np.ndarray, Any, str | None, HistoryWindows]] = []
        for idx in by_model.values():
            first = rewards[idx[0]]
            if any(rewards[i][2] != first[2] for i in idx):
                raise ValueError("agents sharing a model must compare it with the same target")
            hist = HistoryWindows(first[0].history_length)
            self.groups.append((np.array(idx), first[0].model, first[2], hist))
        # per group, per noted step: (slot, windows, actions, targets, env terms)
        self._noted: list[list[tuple]] = [[] for _ in self.groups]
        self.estimated = np.array([r is not None for r in rewards])  # (K,) bool

    def reset(self, obs: np.ndarray, which: np.ndarray | None = None) -> None:
        """Restart the history windows of all agents (``which=None``) or of the agents
        of the boolean mask ``which`` ``(K,)`` at their observations ``(K, O)``."""
        for idx, _, _, hist in self.groups:
            if which is None:
                hist.reset(obs[idx])
            elif which[idx].any():
                hist.reset(obs[idx], which=which[idx])

    def step(
        self, slot: int, env_rewards: np.ndarray, actions: np.ndarray, next_obs: np.ndarray, infos
    ) -> tuple[np.ndarray, np.ndarray]:
        """Note one step for :meth:`settle`: ``next_obs`` ``(K, O)`` is each agent's
        ``s_{t+1}`` (its terminal observation at an episode's end), ``slot`` the step's
        replay position. Returns the rewards ``(K,)`` known now (the env's for the agents
        on it, NaN for the others) and ``(K,)`` which are pending;
        ``info["env_reward"]`` is each env's."""
        out = np.asarray(env_rewards, np.float64).copy()
        for i, info in enumerate(infos):
            info["env_reward"] = float(env_rewards[i])
        for noted, (idx, _, target_key, hist) in zip(self._noted, self.groups):
            target = next_obs[idx]
            if target_key is not None:
                target = np.stack([np.asarray(infos[i][target_key]) for i in idx])
            terms = [self.rewards[i][1] for i in idx]
            env = np.array([float(infos[i][t]) if t else 0.0 for i, t in zip(idx, terms)])
            noted.append((slot, hist.buf.copy(), actions[idx].copy(), np.array(target), env))
            out[idx] = np.nan
            hist.push(next_obs[idx])
        return out, self.estimated

    def settle(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
        """Compute every noted step and forget them. Returns per model ``(agents (n,),
        slots (T,), estimated (T, n), total (T, n))``: the estimated reward and the
        training reward (estimated plus the info term) of agent ``agents[j]`` at the
        ``T`` noted steps."""
        out = []
        for noted, (idx, model, _, _) in zip(self._noted, self.groups):
            if not noted:
                continue
            slots, windows, actions, targets, env = (np.stack(c) for c in zip(*noted))
            noted.clear()
            t, n = len(slots), len(idx)
            flat = [a.reshape(t * n, *a.shape[2:]) for a in (windows, actions, targets)]
            errors = np.concatenate(
                [
                    model.prediction_error(*(a[c : c + self.CHUNK] for a in flat))
                    for c in range(0, t * n, self.CHUNK)
                ]
            ).reshape(t, n)
            est = np.stack(
                [self.rewards[i][0].of_error(errors[:, j]) for j, i in enumerate(idx)], 1
            )
            out.append((idx, slots, est, est + env))
        return out

    def __call__(
        self, env_rewards: np.ndarray, actions: np.ndarray, next_obs: np.ndarray, infos: list
    ) -> np.ndarray:
        """One step's training rewards ``(K,)`` at once (:meth:`step`, then
        :meth:`settle`); the estimated reward's value also goes to
        ``info["estimated_reward"]``."""
        out, _ = self.step(0, env_rewards, actions, next_obs, infos)
        for idx, _, est, total in self.settle():
            out[idx] = total[0]
            for j, i in enumerate(idx):
                infos[i]["estimated_reward"] = float(est[0, j])
        return out

    def settle_into(self, buffers: ReplayBuffers) -> None:
        """Write every noted step's training reward into ``buffers`` (its
        :attr:`ReplayBuffers.settle`)."""
        for idx, slots, _, total in self.settle():
            buffers.rewards[idx[None, :], slots[:, None], 0] = total
            buffers.pending[idx[None, :], slots[:, None]] = False


def to_env_action(space, actions: np.ndarray) -> np.ndarray:
    """Actions in [-1, 1] ``(…, A)`` to the env's Box ``[low, high]``, as SB3's
    ``unscale_action`` (the identity for the [-1, 1] boxes of the reacher and mover)."""
    low, high = space.low, space.high
    return (low + 0.5 * (actions + 1.0) * (high - low)).astype(space.dtype)


def run_agents(
    agent: BatchedDDPG,
    envs: Sequence,
    seeds: Sequence[int],
    total_steps: int,
    rewards: AgentRewards | None = None,
    on_episode_end=None,
    progress: bool = False,
    on_step: Callable[[int], None] | None = None,
) -> None:
    """Train every agent ``total_steps`` steps in its own gymnasium env, as SB3's
    ``learn`` with one env and ``train_freq=1`` (the buffers keep actions in [-1, 1],
    the envs get them scaled to their Box, :func:`to_env_action`): agent ``k``'s env is reset with
    ``seeds[k]`` first and without a seed after each episode; a gradient step follows
    every env step once more than ``learning_starts`` steps are done. A truncated
    episode is not terminal for the TD target (SB3's ``handle_timeout_termination``).

    Args:
        on_episode_end: called as ``f(agent_indices, steps_done)`` after the steps at
            which episodes ended, before that step's update (where SB3 calls its
            callbacks).
        on_step: called as ``f(steps_done)`` after every step, after ``on_episode_end``
            and before that step's update (SB3's ``BaseCallback._on_step``).
    """
    from tqdm.auto import tqdm

    k, space = agent.k, envs[0].action_space
    obs = np.stack([env.reset(seed=int(s))[0] for env, s in zip(envs, seeds)]).astype(np.float32)
    buffers = agent.buffers
    if rewards is not None:
        rewards.reset(obs)
        buffers.settle = lambda: rewards.settle_into(buffers)
    starts = agent.settings.learning_starts
    for t in tqdm(range(total_steps), desc=f"train {k} agents", disable=not progress):
        actions = agent.explore(obs, t)
        steps = [env.step(a) for env, a in zip(envs, to_env_action(space, actions))]
        next_obs = np.stack([s[0] for s in steps]).astype(np.float32)
        env_r = np.array([s[1] for s in steps], np.float64)
        terminated = np.array([s[2] for s in steps], bool)
        done = terminated | np.array([s[3] for s in steps], bool)
        infos = [dict(s[4]) for s in steps]
        if rewards is None:
            buffers.add(obs, actions, next_obs, env_r, terminated)
        else:
            r, pending = rewards.step(buffers.pos, env_r, actions, next_obs, infos)
            buffers.add(obs, actions, next_obs, r, terminated, pending)
        obs = next_obs.copy()
        if done.any():
            for i in np.flatnonzero(done):
                obs[i] = envs[i].reset()[0]
            agent.noise.reset(done)
            if rewards is not None:
                rewards.reset(obs, which=done)
            if on_episode_end is not None:
                on_episode_end(np.flatnonzero(done), t + 1)
        if on_step is not None:
            on_step(t + 1)
        if t + 1 > starts:
            agent.train_step()
    if rewards is not None:
        buffers.settle()  # the buffers complete, as after the per-step computation


def evaluate_agents(
    agent: BatchedDDPG,
    which: Sequence[int],
    envs: Sequence,
    seeds: Sequence[int],
    info_key: str,
    reduce: str,
) -> np.ndarray:
    """:func:`rse.evaluation.evaluate` for several agents at once: agent ``which[j]``'s
    deterministic actor plays one episode per seed in ``envs[j]``, all of them in
    lockstep with one batched forward pass per step.

    Returns:
        ``(len(which), len(seeds))``: the per-episode measure.
    """
    from rse.evaluation import REDUCE

    which = list(which)
    sub = BatchedDDPG.__new__(BatchedDDPG)  # the actors of ``which`` alone
    sub.k, sub.obs_dim = len(which), agent.obs_dim
    idx = torch.as_tensor(which)
    sub.actor = BatchedMLP(
        [w[idx] for w in agent.actor.weights], [b[idx] for b in agent.actor.biases], True
    )
    out = np.empty((len(which), len(seeds)))
    for n, seed in enumerate(seeds):
        obs = np.stack([env.reset(seed=int(seed))[0] for env in envs[: len(which)]])
        values: list[list[float]] = [[] for _ in which]
        active = np.ones(len(which), bool)
        while active.any():
            actions = to_env_action(envs[0].action_space, sub.predict(obs))
            for j in np.flatnonzero(active):
                o, _, term, trunc, info = envs[j].step(actions[j])
                obs[j] = o
                values[j].append(info[info_key])
                active[j] = not (term or trunc)
        out[:, n] = [REDUCE[reduce](v) for v in values]
    return out
