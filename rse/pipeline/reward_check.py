"""The reward check: every estimated reward on the expert's held-out episodes, a
random policy and standing still, stored before any agent trains on it."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from rse.configs import ExperimentConfig
from rse.demos import Demos
from rse.lfo import DISCRIMINATOR_FILE, TransitionDiscriminator
from rse.models.base import StateModel
from rse.pipeline.context import make_env, rollout, state_shape
from rse.pipeline.expert_policy import expert_for
from rse.pipeline.state_models import estimated_reward
from rse.reward_check_rule import (  # noqa: F401  (the rule's names, also read from here)
    CHECK_MARGIN,
    check_cell,
    check_passes,
    expert_first,
    psi_range,
)
from rse.rewards import EstimatedReward
from rse.store import ResultsStore
from rse.store_layout import REWARD_CHECK, model_key, run_key


def check_policies(config: ExperimentConfig, expert) -> dict[str, tuple[Any, list[int]]]:
    """The policies every estimated reward is checked on, with their reset seeds: the
    expert on episodes it did not demonstrate (seeds after the demonstrations'), a
    uniformly random policy and standing still (action 0: in Flappy Bird never flapping),
    each on ``reward_check_episodes`` episodes."""
    n = config.reward_check_episodes
    first = config.demo_seed + config.demo_episodes
    held_out = list(range(first, first + n))
    expert = expert_for(config).check_policy(config, expert, first)
    others = list(range(config.eval_seed, config.eval_seed + n))
    rng = np.random.default_rng(config.eval_seed)
    space = make_env(config).action_space
    if isinstance(space, gym.spaces.Discrete):
        random = lambda obs: rng.integers(0, space.n, len(obs))  # noqa: E731
        still = lambda obs: np.zeros(len(obs), dtype=np.int64)  # noqa: E731
    else:
        random = lambda obs: rng.uniform(space.low, space.high, (len(obs), *space.shape)).astype(  # noqa: E731
            np.float32
        )
        still = lambda obs: np.zeros((len(obs), *space.shape), dtype=np.float32)  # noqa: E731
    return {"expert": (expert, held_out), "random": (random, others), "still": (still, others)}


def episode_errors(
    config: ExperimentConfig, model: StateModel, demos: Demos
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per episode, the model's error ``‖target − prediction‖`` at each transition and
    how far the state changed there (max-norm), from one model call per episode: what
    :func:`per_episode_reward` reads, shared by every reward on the same model."""
    out = []
    for i in range(demos.n_episodes):
        one = Demos.from_trajectories(
            demos.states[i : i + 1],
            None if demos.actions is None else demos.actions[i : i + 1],
            positions=None if demos.positions is None else demos.positions[i : i + 1],
        )
        w, nxt, a = one.transitions(history=max(model.history_length, 1))
        errors = model.prediction_error(w, a, one.next_positions() if config.position_key else nxt)
        change = np.abs(nxt.astype(np.float64) - w[:, -1]).reshape(len(nxt), -1).max(1)
        out.append((errors, change))
    return out


def per_episode_reward(
    config: ExperimentConfig,
    reward: EstimatedReward,
    demos: Demos,
    errors: list[tuple[np.ndarray, np.ndarray]] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The mean estimated reward of each episode's transitions (ψ of the model's error
    alone, without an r_env term), ``(n_episodes,)``, and the same over its moving phase
    alone: the transitions where the state changed by more than ``config.still_below``
    (max-norm), the moving phase of an expert that rests (episodes without one are left
    out). ``errors``: :func:`episode_errors` of the reward's model on ``demos``, if
    already computed."""
    if errors is None:
        errors = episode_errors(config, reward.model, demos)
    every, moving = [], []
    for e, change in errors:
        r = reward.of_error(e)
        every.append(float(r.mean()))
        if (change > config.still_below).any():
            moving.append(float(r[change > config.still_below].mean()))
    return np.array(every), np.array(moving)


def ensure_reward_check(
    config: ExperimentConfig, store: ResultsStore, expert, progress: bool = True
):
    """The reward check, stored before any agent trains (``checks/rewards``): every
    estimated reward of ``config.variants``, per step, on the expert's held-out
    episodes, on their moving phase, on a random policy and on standing still
    (:func:`check_policies`), each the mean over episodes with a 95% bootstrap interval.
    ``expert_first`` says whether the held-out expert earns more than both random play
    and standing still, by intervals that do not overlap; where it does not, an agent
    that fails on that reward fails on the reward, not as an agent. For a video expert
    (Mario) the held-out expert episodes are the runner's next cleared games, read from
    their videos at the agent's frame spacing (what the agent's reward reads), and the
    seeds stored for them are the runner's.

    A stored check that lacks an estimated reward of the config (a variant added since),
    or holds one whose model was redone after it, gets it: the same rollouts again, the
    missing rewards' cells computed and stored beside the others, which are kept as they
    were."""
    name = REWARD_CHECK
    estimated = [v for v in config.variants if v.model is not None]
    kept: dict[str, Any] = {}
    if store.is_done(name):
        kept = dict(store.result(name)["rewards"])
        made = store.provenance(name).get("finished_utc", "")
        for v in estimated:  # a reward whose model was redone since: checked again
            model = model_key(v.model)
            if v.name in kept and store.is_done(model):
                if store.provenance(model).get("finished_utc", "") > made:
                    del kept[v.name]
    if not store.is_done(name) or any(v.name not in kept for v in estimated):
        with store.writing(name) as tmp:
            policies = check_policies(config, expert)
            rollouts = {}
            for k, (policy, seeds) in policies.items():
                if k == "expert":  # as its kind says (a video expert: its next games)
                    rollouts[k], seeds = expert_for(config).held_out(
                        config, store, policy, seeds, tmp
                    )
                    policies[k] = (policy, seeds)
                else:
                    rollouts[k] = rollout(config, policy, seeds, progress=False)
            rows: dict[str, Any] = dict(kept)
            errors: dict[tuple[str, str], list] = {}  # (model, policy): shared by its rewards
            for v in estimated:
                if v.name in rows:
                    continue
                reward = estimated_reward(config, store, v)
                cells = {}
                for k, demos in rollouts.items():
                    if (v.model, k) not in errors:
                        errors[v.model, k] = episode_errors(config, reward.model, demos)
                    every, moving = per_episode_reward(config, reward, demos, errors[v.model, k])
                    for label, values in ((k, every), ("expert_moving", moving)):
                        if label == "expert_moving" and k != "expert":
                            continue
                        cells[label] = check_cell(values)
                cells["expert_first"] = expert_first(cells)
                rows[v.name] = cells
            rows = {v.name: rows[v.name] for v in estimated}  # the config's order
            seeds = {k: s for k, (_, s) in policies.items()}
            store.finish(tmp, {"seeds": seeds, "still_below": config.still_below, "rewards": rows})
    return store.result(name)


def discriminator_check(
    config: ExperimentConfig, store: ResultsStore, expert, variant: str, seeds: Sequence[int]
) -> dict[str, Any]:
    """What GAIfO's learned reward pays the reward check's policies at the end of
    training: each stored run's discriminator (``variant``'s seeds) on the same episodes
    of the held-out expert, a random policy and standing still (:func:`check_policies`,
    rolled out once), the mean reward (logit) per episode.

    Returns:
        ``{"seeds": [...], policy: (n_seeds, n_episodes) list, "expert_first": per seed,
        whether the expert's mean is above both others'}`` (seeds without a stored run
        are left out).
    """
    policies = check_policies(config, expert)
    out: dict[str, Any] = {"seeds": [], **{name: [] for name in policies}, "expert_first": []}
    paths = {
        seed: store.path(run_key(variant, seed)) / DISCRIMINATOR_FILE
        for seed in seeds
        if store.is_done(run_key(variant, seed))
    }
    if not paths:
        return out
    episodes = {
        name: [(s[:-1], s[1:]) for s in rollout(config, policy, run_seeds, progress=False).states]
        for name, (policy, run_seeds) in policies.items()
    }
    dim = state_shape(config)[0]
    for seed, path in paths.items():
        disc = TransitionDiscriminator(dim, config.lfo_settings.disc_hidden)
        disc.load_state_dict(torch.load(path, weights_only=True))
        out["seeds"].append(seed)
        for name, eps in episodes.items():
            out[name].append([float(disc.predict(o, n).mean()) for o, n in eps])
        means = {name: np.mean(out[name][-1]) for name in episodes}
        out["expert_first"].append(bool(means["expert"] > max(means["random"], means["still"])))
    return out
