"""From state-only demonstrations of your own task to a trained agent, in one call:
``rse.imitate(env_id, demos, ...)`` or ``python -m rse imitate ENV_ID --demos FILE``.

The steps are the paper's (Algorithm 1) on any gymnasium env with a ``Box``
observation: fit a state model to the demonstrations (or load one), check the estimated
reward on held-out demonstrations, a random policy and standing still before anything
trains on it, train a stable-baselines3 agent on the estimated reward alone, and
evaluate it on the env's own reward. Everything lands in one folder, written atomically
(:func:`rse.store.building`): ``result.json``, ``provenance.json``, ``model.pt`` and
``curve.png``.

**ψ's scale.** The experiments' configs keep the paper's constants. On a new task the
scale decides whether the reward is flat, so by default it is calibrated from the
demonstrations by one stated rule (:func:`calibrated_scale`): ψ's argument is 1 at the
median error of the model on held-out expert transitions.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from rse.demos import Demos
from rse.errors import RseInputError
from rse.models import STATE_MODELS, StateModel, fit_state_model, load_state_model
from rse.rewards import (
    PSI,
    PSI_RANGE,
    EstimatedReward,
    EstimatedRewardWrapper,
    VecEstimatedReward,
)
from rse.stats import bootstrap_interval
from rse.store import building, provenance, write_json

#: the stable-baselines3 algorithms ``agent`` names, and the action spaces they take
AGENTS: dict[str, tuple[str, tuple[type, ...]]] = {
    "ddpg": ("DDPG", (gym.spaces.Box,)),
    "td3": ("TD3", (gym.spaces.Box,)),
    "sac": ("SAC", (gym.spaces.Box,)),
    "dqn": ("DQN", (gym.spaces.Discrete,)),
    "a2c": ("A2C", (gym.spaces.Box, gym.spaces.Discrete)),
}
#: the state models that learn from states alone (``fm`` and the GM with actions need
#: the demonstrations' actions; the frame models need stacked frames)
MODELS = ("gm", "ns", "lstm")
#: ψ whose scale :func:`calibrated_scale` can set (the others have an offset to choose)
CALIBRATED = ("tanh", "gaussian")


def calibrated_scale(psi: str, heldout_errors: np.ndarray) -> float:
    """The scale that puts ψ's argument at 1 for the median held-out expert error:
    ``scale · median(‖e‖)^p = 1`` (``p`` = 2 for the Gaussian ψ, else 1). So a
    typical expert transition earns ``-tanh(1) ≈ -0.76`` (tanh) or ``exp(-1) ≈ 0.37``
    (Gaussian), and transitions far from the demonstrations earn about ``-1`` or 0.

    Args:
        psi: ``"tanh"`` or ``"gaussian"`` (:data:`CALIBRATED`).
        heldout_errors: ``(n,)``, the model's ``‖e‖`` on held-out expert transitions.
    """
    if psi not in CALIBRATED:
        raise RseInputError(f"psi {psi!r} has no calibration rule; give --scale")
    median = float(np.median(np.asarray(heldout_errors, dtype=np.float64)))
    if not math.isfinite(median) or median <= 0:
        raise RseInputError(
            f"the median held-out error is {median}: the model reproduces the held-out "
            "demonstrations exactly, so no scale can be calibrated; give --scale"
        )
    return 1.0 / median ** PSI[psi][1]


def _episodes(env: gym.Env, policy, seeds: list[int]) -> Demos:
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


def _per_step(reward: EstimatedReward, demos: Demos) -> dict[str, Any]:
    """The estimated reward per step of each episode: mean over episodes, its 95%
    bootstrap interval, and the per-episode values."""
    values = []
    for states in demos.states:
        one = Demos.from_trajectories([states])
        windows, nexts, _ = one.transitions(history=max(reward.history_length, 1))
        values.append(float(reward(windows, None, nexts).mean()))
    v = np.array(values)
    low, high = bootstrap_interval(v)
    return {"mean": float(v.mean()), "low": low, "high": high, "per_episode": values}


def reward_check(
    env: gym.Env, reward: EstimatedReward, heldout: Demos, episodes: int, seed: int
) -> dict[str, Any]:
    """The estimated reward per step on held-out expert episodes, a uniformly random
    policy and standing still (the zero action, or action 0 of a ``Discrete`` space;
    left out where the zero action is not in the space), and ``expert_first``: whether
    the held-out expert earns more than each of the others by intervals that do not
    overlap."""
    space = env.action_space
    space.seed(seed)
    seeds = list(range(10_000 + seed, 10_000 + seed + episodes))
    cells = {"expert": _per_step(reward, heldout)}
    cells["random"] = _per_step(reward, _episodes(env, lambda _: space.sample(), seeds))
    still = 0 if isinstance(space, gym.spaces.Discrete) else np.zeros(space.shape, space.dtype)
    if space.contains(still):
        cells["still"] = _per_step(reward, _episodes(env, lambda _: still, seeds))
    others = [c for k, c in cells.items() if k != "expert"]
    cells["expert_first"] = bool(all(cells["expert"]["low"] > c["high"] for c in others))
    return cells


def _make_agent(agent: str, venv, seed: int):
    import stable_baselines3

    cls = getattr(stable_baselines3, AGENTS[agent][0])
    return cls("MlpPolicy", venv, seed=seed, verbose=0, device="cpu")


def _returns(model, env: gym.Env, seeds: list[int]) -> tuple[float, float]:
    """Mean return of the agent's deterministic policy on the env's own reward and on
    the estimated one (``env`` is an :class:`EstimatedRewardWrapper`)."""
    env_total, est_total = [], []
    for seed in seeds:
        obs, _ = env.reset(seed=int(seed))
        done, r_env, r_est = False, 0.0, 0.0
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, estimated, terminated, truncated, info = env.step(action)
            r_env += float(info["env_reward"])
            r_est += float(estimated)
            done = terminated or truncated
        env_total.append(r_env)
        est_total.append(r_est)
    return float(np.mean(env_total)), float(np.mean(est_total))


def _figure(result: dict[str, Any], path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 3.6), layout="constrained")
    ax = fig.subplots()
    ax.plot(result["steps"], result["env_return"], marker="o", label="the env's return")
    ax.set_xlabel("agent steps")
    ax.set_ylabel("the env's own return")
    twin = ax.twinx()
    twin.plot(result["steps"], result["estimated_return"], color="grey", ls="--", label="estimated")
    twin.set_ylabel("estimated reward's return", color="grey")
    ax.set_title(f"{result['env_id']}: {result['agent']} on the {result['model']} reward")
    fig.savefig(path, dpi=110)


def imitate(
    env_id: str,
    demos: Demos | str | os.PathLike,
    *,
    results: str | os.PathLike,
    model: str = "ns",
    agent: str = "auto",
    steps: int = 20_000,
    seed: int = 0,
    psi: str = "tanh",
    scale: float | None = None,
    model_file: str | os.PathLike | None = None,
    evaluations: int = 10,
    eval_episodes: int = 5,
    held_out: float = 0.1,
    flatten: bool = False,
    log=print,
) -> dict[str, Any]:
    """Fit (or load) a state model of ``demos``, check its reward, train an agent on it
    and evaluate it on ``env_id``'s own reward; the result is also written under
    ``results`` (see the module docstring).

    Args:
        env_id: a registered gymnasium id with a ``Box`` observation (a ``Dict`` one
            with ``flatten=True``: gymnasium's ``FlattenObservation``).
        demos: state-only demonstrations (``Demos`` or a ``.npz`` of :meth:`Demos.save`).
        results: the folder to write (replaced if it exists).
        model: a state model that reads states alone (:data:`MODELS`).
        agent: a stable-baselines3 algorithm (:data:`AGENTS`); ``"auto"``: TD3 for a
            ``Box`` action, DQN for a ``Discrete`` one.
        steps: the agent's env steps.
        psi: ψ of the estimated reward (``rse.rewards.PSI``).
        scale: ψ's scale; ``None``: :func:`calibrated_scale`.
        model_file: a model saved by ``StateModel.save`` (or ``rse fit``) instead of
            fitting one.
        evaluations: evaluations of the agent, evenly spaced, the first before training.
        eval_episodes: episodes per evaluation and per policy of the reward check.
        held_out: the share of demonstration episodes kept out of the fit for the
            reward check and the calibration (at least one, where there are two or more).

    Returns:
        The stored result: ``steps`` and ``env_return`` (the env's mean return at each
        evaluation), ``estimated_return``, ``scale`` and how it was set, the reward
        check, and the settings.
    """
    start = time.time()
    if agent != "auto" and agent not in AGENTS:
        raise RseInputError(f"unknown agent {agent!r}; known: auto, {', '.join(AGENTS)}")
    if model not in MODELS:
        raise RseInputError(f"model {model!r} does not learn from states alone; one of {MODELS}")
    if psi not in PSI:
        raise RseInputError(f"unknown psi {psi!r}; known: {', '.join(PSI)}")
    for name, value, low in (("steps", steps, 1), ("evaluations", evaluations, 2)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise RseInputError(f"{name} must be an integer ≥ {low}, got {value!r}")
    if not isinstance(eval_episodes, int) or eval_episodes < 1:
        raise RseInputError(f"eval_episodes must be an integer ≥ 1, got {eval_episodes!r}")
    if not 0 <= seed < 2**32:
        raise RseInputError(f"seed must be from 0 to 2**32 - 1, got {seed}")
    if not 0 < held_out < 1:
        raise RseInputError(f"held_out must be a share in (0, 1), got {held_out}")
    import rse  # noqa: F401  (registers the package's ids)

    if env_id not in gym.registry:
        raise RseInputError(f"unknown environment id {env_id!r}")

    def make() -> gym.Env:
        env = gym.make(env_id)
        if isinstance(env.observation_space, gym.spaces.Dict):
            if not flatten:
                keys = ", ".join(env.observation_space.spaces)
                raise RseInputError(
                    f"{env_id}: Dict observations (keys {keys}); flatten them with "
                    "--flatten (gymnasium's FlattenObservation) or give a Box env"
                )
            env = gym.wrappers.FlattenObservation(env)
        if not isinstance(env.observation_space, gym.spaces.Box):
            raise RseInputError(
                f"{env_id}: observations must be a Box, got {type(env.observation_space).__name__}"
            )
        return env

    env = make()
    kind = agent
    if agent == "auto":
        kind = "dqn" if isinstance(env.action_space, gym.spaces.Discrete) else "td3"
    if not isinstance(env.action_space, AGENTS[kind][1]):
        raise RseInputError(
            f"{env_id}: {kind} cannot act in a {type(env.action_space).__name__} action space"
        )
    if not isinstance(demos, Demos):
        demos = Demos.load(demos, state_shape=env.observation_space.shape)
    elif demos.state_shape != env.observation_space.shape:
        raise RseInputError(
            f"{demos.source}: states have shape {demos.state_shape}, {env_id}'s are "
            f"{env.observation_space.shape}"
        )
    n_held = max(1, round(held_out * demos.n_episodes)) if demos.n_episodes >= 2 else 0
    order = np.random.default_rng(seed).permutation(demos.n_episodes)
    heldout_idx, fit_idx = sorted(order[:n_held]), sorted(order[n_held:])
    fit_demos = Demos.from_trajectories([demos.states[i] for i in fit_idx], source=demos.source)
    heldout = Demos.from_trajectories(
        [demos.states[i] for i in (heldout_idx or fit_idx)], source=f"{demos.source} (held out)"
    )
    torch.set_num_threads(1)
    if model_file is not None:
        state_model: StateModel = load_state_model(model_file)
        if state_model.uses_action:
            raise RseInputError(
                f"{model_file}: a {state_model.kind} model reads actions, which state-only "
                "demonstrations do not have"
            )
    else:
        epochs = STATE_MODELS[model][1]["epochs"]
        log(f"fitting {model} on {fit_demos.n_episodes} episodes ({epochs} epochs)")
        state_model = fit_state_model(model, fit_demos, seed=seed, progress=False)
    windows, nexts, _ = heldout.transitions(history=max(state_model.history_length, 1))
    errors = state_model.prediction_error(windows, None, nexts)
    rule = "given"
    if scale is None:
        scale, rule = calibrated_scale(psi, errors), "1 / median held-out error ** p"
    reward = EstimatedReward(state_model, psi=psi, scale=scale)
    wrapped = EstimatedRewardWrapper(make(), reward)  # checks the model against the env
    log(f"reward: ψ={psi}, scale {scale:.4g} ({rule}), rewards {PSI_RANGE[psi]}")
    check = reward_check(env, reward, heldout, eval_episodes, seed)
    log(
        "reward check, per step: "
        + ", ".join(f"{k} {v['mean']:.3f}" for k, v in check.items() if isinstance(v, dict))
        + ("" if check["expert_first"] else " (the held-out expert is not first)")
    )

    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    venv = VecEstimatedReward(make_vec_env(make, n_envs=1, seed=seed), reward)
    learner = _make_agent(kind, venv, seed)
    eval_seeds = list(range(1_000 + seed, 1_000 + seed + eval_episodes))
    due = sorted({round(i * steps / (evaluations - 1)) for i in range(evaluations)})
    rows: list[tuple[int, float, float]] = []

    class Evaluate(BaseCallback):
        def _on_training_start(self) -> None:
            rows.append((0, *_returns(self.model, wrapped, eval_seeds)))

        def _on_step(self) -> bool:
            if self.num_timesteps in due[1:]:
                rows.append((self.num_timesteps, *_returns(self.model, wrapped, eval_seeds)))
            return True

    learner.learn(steps, callback=Evaluate())
    venv.close()
    result = {
        "env_id": env_id,
        "model": model if model_file is None else f"{state_model.kind} from {model_file}",
        "agent": f"stable-baselines3 {AGENTS[kind][0]}",
        "psi": psi,
        "scale": float(scale),
        "scale_rule": rule,
        "seed": seed,
        "demos": demos.source,
        "fit_episodes": fit_demos.n_episodes,
        "held_out_episodes": len(heldout_idx),
        "median_held_out_error": float(np.median(errors)),
        "steps": [r[0] for r in rows],
        "env_return": [r[1] for r in rows],
        "estimated_return": [r[2] for r in rows],
        "reward_check": check,
    }
    with building(Path(results)) as tmp:
        state_model.save(tmp / "model.pt")
        write_json(tmp / "result.json", result)
        _figure(result, tmp / "curve.png")
        write_json(tmp / "provenance.json", provenance(time.time() - start))
    log(f"wrote {results}: the env's return {rows[0][1]:.4g} → {rows[-1][1]:.4g}")
    return result
