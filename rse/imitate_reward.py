"""``rse imitate``'s estimated reward before an agent trains on it: ψ's scale
calibrated by a stated rule (:func:`calibrated_scale`, :data:`SCALE_RULES`) and the
reward check on the env (:func:`reward_check`: held-out expert episodes, random play,
standing still), judged by the pipeline's rule (:mod:`rse.reward_check_rule`), with the
warning of a reward nearly flat away from the demonstrations (:func:`flat_away`)."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from rse.demos import Demos
from rse.errors import RseInputError
from rse.models import StateModel
from rse.reward_check_rule import check_cell, check_failures, check_passes, expert_first
from rse.rewards import PSI, PSI_WORST, EstimatedReward

#: ψ whose scale :func:`calibrated_scale` can set (the others have an offset to choose)
CALIBRATED = ("tanh", "gaussian")
#: how ψ's scale is calibrated (:func:`calibrated_scale`): on whose transitions the
#: median error puts ψ's argument at 1
SCALE_RULES = {
    "expert": "1 / median held-out error ** p",
    "random": "1 / median random-policy error ** p",
}
#: the rule :func:`rse.imitate` uses unless told: chosen on the book's classic control
#: page by the rule committed there before its last runs (``benchmarks/classic_control.py``,
#: ``SCALE_RULE_MIN_TASKS``), after the expert rule left Pendulum's reward flat
DEFAULT_SCALE_RULE = "random"


def calibrated_scale(psi: str, errors: np.ndarray) -> float:
    """The scale that puts ψ's argument at 1 for the median of ``errors``:
    ``scale · median(‖e‖)^p = 1`` (``p`` = 2 for the Gaussian ψ, else 1).

    On held-out expert transitions (rule ``"expert"``), a typical expert
    transition earns ``-tanh(1) ≈ -0.76`` (tanh) or ``exp(-1) ≈ 0.37`` (Gaussian), and
    transitions far from the demonstrations about ``-1`` or 0, which can leave the
    reward nearly flat away from them (:func:`flat_away`). On a uniformly random
    policy's transitions (rule ``"random"``, :data:`DEFAULT_SCALE_RULE`), a typical
    random transition earns ``ψ(-1)`` and the expert's, predicted better, earn more:
    the reward slopes over the whole range between the two.

    Args:
        psi: ``"tanh"`` or ``"gaussian"`` (:data:`CALIBRATED`).
        errors: ``(n,)``, the model's ``‖e‖`` on the rule's transitions.
    """
    if psi not in CALIBRATED:
        raise RseInputError(f"psi {psi!r} has no calibration rule; give --scale")
    median = float(np.median(np.asarray(errors, dtype=np.float64)))
    if not math.isfinite(median) or median <= 0:
        raise RseInputError(
            f"the median error is {median}: the model reproduces these transitions "
            "exactly, so no scale can be calibrated; give --scale"
        )
    return 1.0 / median ** PSI[psi][1]


def random_policy_errors(env: gym.Env, model: StateModel, seed: int, episodes: int) -> np.ndarray:
    """The model's ``‖e‖`` ``(n,)`` on ``episodes`` episodes of a uniformly random policy
    on ``env`` (as many as the reward check plays, from other reset seeds than the
    check's: ``20000 + seed`` on)."""
    space = env.action_space
    space.seed(20_000 + seed)
    seeds = list(range(20_000 + seed, 20_000 + seed + episodes))
    played = rollouts(env, lambda _: space.sample(), seeds)
    windows, nexts, _ = played.transitions(history=max(model.history_length, 1))
    return model.prediction_error(windows, None, nexts)


def rollouts(env: gym.Env, policy, seeds: list[int]) -> Demos:
    """One episode of ``policy`` (observation → action) per reset seed, as ``Demos``."""
    states = []
    for seed in seeds:
        obs, _ = env.reset(seed=int(seed))
        episode, done = [np.array(obs, dtype=np.float32, copy=True)], False
        while not done:
            obs, _, terminated, truncated, _ = env.step(policy(obs))
            episode.append(np.array(obs, dtype=np.float32, copy=True))
            done = terminated or truncated
        if len(episode) >= 2:
            states.append(np.stack(episode))
    return Demos.from_trajectories(states, source="rollouts")


def _per_step(reward, demos: Demos) -> dict[str, Any]:
    """The learned reward per step of each episode, as a check's cell
    (:func:`rse.reward_check_rule.check_cell`: mean over episodes, its 95% bootstrap
    interval, the per-episode values; no episode count, as ``result.json`` has it)."""
    values = []
    for states in demos.states:
        one = Demos.from_trajectories([states])
        windows, nexts, _ = one.transitions(history=max(reward.history_length, 1))
        values.append(float(reward(windows, None, nexts).mean()))
    return check_cell(np.array(values), count=False)


def reward_check(
    env: gym.Env, reward: EstimatedReward, heldout: Demos, episodes: int, seed: int
) -> dict[str, Any]:
    """The estimated reward per step on held-out expert episodes, a uniformly random
    policy and standing still (the zero action, or action 0 of a ``Discrete`` space;
    left out where the zero action is not in the space), ``expert_first``: whether the
    held-out expert earns more than each of the others by intervals that do not overlap
    (:func:`rse.reward_check_rule.expert_first`), and, for an estimated reward,
    ``passes``: the pipeline's rule (:func:`rse.reward_check_rule.check_passes`: that,
    and a lead of 1% of ψ's range). ``reward`` may also be a learned reward without ψ
    (:class:`TransitionScore`), which gets no ``passes``."""
    space = env.action_space
    space.seed(seed)
    seeds = list(range(10_000 + seed, 10_000 + seed + episodes))
    cells = {"expert": _per_step(reward, heldout)}
    cells["random"] = _per_step(reward, rollouts(env, lambda _: space.sample(), seeds))
    still = 0 if isinstance(space, gym.spaces.Discrete) else np.zeros(space.shape, space.dtype)
    if space.contains(still):
        cells["still"] = _per_step(reward, rollouts(env, lambda _: still, seeds))
    cells["expert_first"] = expert_first(cells)
    if isinstance(reward, EstimatedReward):  # the pipeline's rule (a discriminator has no ψ)
        cells["passes"] = check_passes(cells, reward.psi, reward.offset)
    return cells


#: a policy of the reward check is paid "at ψ's worst" within this share of ψ's range
FLAT = 0.01


def flat_away(check: dict[str, Any], psi: str, offset: float = 0.0) -> list[str]:
    """The policies of a reward check (:func:`reward_check`) other than the expert that
    ψ (with ``offset``, :class:`rse.rewards.EstimatedReward`'s) pays within :data:`FLAT`
    of its range from its worst value per step, if that is all of them (else ``[]``):
    the reward is then nearly flat away from the demonstrations, and an agent gets
    little slope toward them until it nears their states."""
    worst = PSI_WORST[psi]
    if worst is None:
        return []
    best = float(PSI[psi][0](np.float64(offset)))
    others = {k: c["mean"] for k, c in check.items() if isinstance(c, dict) and k != "expert"}
    flat = [k for k, m in others.items() if abs(m - worst) <= FLAT * abs(best - worst)]
    return flat if others and len(flat) == len(others) else []


class TransitionScore:
    """A learned reward of transitions (GAIfO's discriminator) in the form
    :func:`reward_check` reads: ``(B, n, obs)`` windows and ``(B, obs)`` next states."""

    history_length = 1

    def __init__(self, discriminator) -> None:
        self.discriminator = discriminator

    def __call__(self, history: np.ndarray, action, next_state: np.ndarray) -> np.ndarray:
        return self.discriminator.predict(history[:, -1], next_state).astype(np.float64)


def check_line(check: dict[str, Any], psi: str | None = None, offset: float = 0.0) -> str:
    """The line ``rse imitate`` logs of a reward check: each policy's reward per step,
    then, where the check fails (:func:`rse.reward_check_rule.check_failures`), what
    fails (``psi`` ``None``: a reward without ψ, judged on the intervals alone)."""
    failures = check_failures(check, psi, offset)
    verdict = "the reward fails its check: " if psi is not None else ""
    return (
        "reward check, per step: "
        + ", ".join(f"{k} {v['mean']:.3f}" for k, v in check.items() if isinstance(v, dict))
        + (f" ({verdict}{'; '.join(failures)})" if failures else "")
    )
