"""The package's defaults on a task nobody here wrote: gymnasium's Pendulum-v1.

State-only demonstrations of a scripted swing-up controller; the NS model with
``rse.fit_state_model("ns", demos)``'s defaults (the paper's direct next-state form) and,
as the ablation, its residual form; ``EstimatedReward(model, psi="tanh", scale=1.0)``
replacing the env's reward. First the reward check (mean estimated reward per step on
held-out controller episodes, a random policy and standing still), then DDPG agents
(``rse.batched``, 64-64 networks, the settings of ``tests/test_batched.py``'s Pendulum
test) trained on the true reward, on zero reward and on each NS reward, 5 seeds each,
scored by the true return of their deterministic actor. Writes
``benchmarks/foreign_task.md``.

    python benchmarks/foreign_task.py
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from scipy import stats

import rse
from rse.agents import DDPGSettings
from rse.batched import AgentRewards, BatchedDDPG, evaluate_agents, run_agents
from rse.scripted_experts import pendulum_swing_up

SEEDS = list(range(5))
STEPS = 6000
SETTINGS = DDPGSettings(net_arch=(64, 64), buffer_size=10_000, learning_starts=500, ou_sigma=0.5)


controller = pendulum_swing_up


class Return(gym.Wrapper):
    """The env's reward in ``info["ret"]`` (what evaluation reads), and optionally
    replaced by zero for training."""

    def __init__(self, env: gym.Env, zero: bool = False) -> None:
        super().__init__(env)
        self.zero = zero

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(action)
        return obs, 0.0 if self.zero else r, term, trunc, {**info, "ret": float(r)}


def episodes(policy, seeds) -> tuple[list[np.ndarray], list[float]]:
    """One episode per seed: its states ``(T + 1, 3)`` and its true return."""
    env = gym.make("Pendulum-v1")
    states_out, returns = [], []
    for seed in seeds:
        obs, _ = env.reset(seed=int(seed))
        rng = np.random.default_rng(int(seed))
        states, total, done = [obs.copy()], 0.0, False
        while not done:
            obs, r, term, trunc, _ = env.step(policy(obs, rng))
            states.append(obs.copy())
            total += float(r)
            done = term or trunc
        states_out.append(np.stack(states).astype(np.float32))
        returns.append(total)
    return states_out, returns


POLICIES = {
    "controller": lambda obs, rng: controller(obs),
    "random": lambda obs, rng: rng.uniform(-2, 2, 1).astype(np.float32),
    "still (zero torque)": lambda obs, rng: np.zeros(1, np.float32),
}


def mean_reward(reward: rse.EstimatedReward, trajectories) -> tuple[float, float]:
    """Mean per-step estimated reward over episodes, and its standard error."""
    per_episode = []
    for states in trajectories:
        errors = reward.model.prediction_error(
            states[:-1, None, :], np.zeros((len(states) - 1, 1), np.float32), states[1:]
        )
        per_episode.append(reward.of_error(errors).mean())
    per_episode = np.array(per_episode)
    return float(per_episode.mean()), float(per_episode.std(ddof=1) / np.sqrt(len(per_episode)))


def main() -> None:
    torch.set_num_threads(1)
    start = time.time()
    demos = rse.Demos.from_trajectories(episodes(POLICIES["controller"], range(50))[0])
    rewards = {
        "NS, direct (default)": rse.EstimatedReward(
            rse.fit_state_model("ns", demos, progress=False), psi="tanh", scale=1.0
        ),
        "NS, residual": rse.EstimatedReward(
            rse.fit_state_model("ns", demos, residual=True, progress=False),
            psi="tanh",
            scale=1.0,
        ),
    }
    lines = [
        "Pendulum-v1, 50 state-only episodes of a scripted swing-up controller "
        '(`benchmarks/foreign_task.py`); `fit_state_model("ns", demos)` with its defaults, '
        '`EstimatedReward(model, psi="tanh", scale=1.0)`.',
        "",
        "**Reward check**: mean estimated reward per step (± standard error over 20 "
        "held-out episodes each):",
        "",
        "| reward | " + " | ".join(POLICIES) + " |",
        "|---|" + "---|" * len(POLICIES),
    ]
    held_out = {name: episodes(p, range(1000, 1020)) for name, p in POLICIES.items()}
    for name, reward in rewards.items():
        cells = [mean_reward(reward, held_out[p][0]) for p in POLICIES]
        lines.append(f"| {name} | " + " | ".join(f"{m:.3f} ± {e:.3f}" for m, e in cells) + " |")
    groups = {"true reward": None, "zero reward": "zero", **{n: r for n, r in rewards.items()}}
    envs, agent_rewards, seeds = [], [], []
    for kind in groups.values():
        for seed in SEEDS:
            envs.append(Return(gym.make("Pendulum-v1"), zero=kind == "zero"))
            agent_rewards.append(kind if isinstance(kind, rse.EstimatedReward) else None)
            seeds.append(seed)
    agent_rewards = [None if r is None else (r, None, None) for r in agent_rewards]
    agent = BatchedDDPG(3, 1, SETTINGS, seeds=seeds)
    run_agents(agent, envs, seeds, STEPS, AgentRewards(agent_rewards))
    eval_envs = [Return(gym.make("Pendulum-v1")) for _ in seeds]
    returns = evaluate_agents(agent, range(len(seeds)), eval_envs, range(100, 105), "ret", "mean")
    returns = returns.mean(1) * 200  # mean reward per step × 200 steps: the episode return
    by_group = {n: returns[i * len(SEEDS) : (i + 1) * len(SEEDS)] for i, n in enumerate(groups)}
    reference = {name: np.mean(held_out[name][1]) for name in POLICIES}
    lines += [
        "",
        f"**Agents** (DDPG, `rse.batched`, 64-64, {STEPS:,} steps, seeds {SEEDS}): true "
        "return of the deterministic actor, mean over 5 evaluation episodes per seed; "
        "on the held-out episodes the controller returns "
        f"{reference['controller']:.0f}, a random policy {reference['random']:.0f}, "
        f"zero torque {reference['still (zero torque)']:.0f}:",
        "",
        "| trained on | per seed | mean | Welch p against zero reward | against true reward |",
        "|---|---|---|---|---|",
    ]
    for name, values in by_group.items():
        p_zero = stats.ttest_ind(values, by_group["zero reward"], equal_var=False).pvalue
        p_true = stats.ttest_ind(values, by_group["true reward"], equal_var=False).pvalue
        lines.append(
            f"| {name} | {', '.join(f'{v:.0f}' for v in values)} | {values.mean():.0f} "
            f"| {p_zero:.3f} | {p_true:.3f} |"
        )
    lines += [
        "",
        f"Measured {time.strftime('%Y-%m-%d')}, {time.time() - start:.0f} s, load average "
        f"{os.getloadavg()[0]:.2f}.",
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    Path(__file__).with_name("foreign_task.md").write_text(text)


if __name__ == "__main__":
    main()
