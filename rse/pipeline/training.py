"""The agents: one run (SB3, BC) or a batch of DDPG runs (:mod:`rse.batched`) on a
variant's reward, evaluated on the task's measure, stored as one result per run.
:func:`train_task` is the entry point every backend calls (local processes, Ray)."""

from __future__ import annotations

import contextlib
import shutil
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.callbacks import CallbackList
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

from rse.agents import make_agent
from rse.bc import fit_bc, fit_bc_classifier
from rse.configs import ExperimentConfig, RewardVariant
from rse.demos import Demos
from rse.evaluation import EpisodeCurveCallback, EvalCurveCallback
from rse.lfo import LATER_METHODS
from rse.models import StateModel, load_state_model
from rse.pipeline.context import make_env, policy_measure, run_name, score_of, state_shape
from rse.pipeline.state_models import estimated_reward
from rse.resume import ActionLog, learn_resumable
from rse.rewards import VecEstimatedReward
from rse.store import ResultsStore
from rse.store_layout import EXPERT, MODEL_FILE, model_key


def _behaviour_cloning(
    config: ExperimentConfig, store: ResultsStore, seed: int, progress: bool
) -> Callable[[np.ndarray], np.ndarray]:
    """BC on the demonstrations' (observation, action) pairs: DDPG's actor shape for a
    continuous action, the DQN's network with a logit per action for a discrete one."""
    demos = Demos.load(store.demos_path, state_shape=state_shape(config))
    observations = np.concatenate([s[:-1] for s in demos.states])
    actions = np.concatenate(demos.actions)
    env = make_env(config)
    if isinstance(env.action_space, gym.spaces.Discrete):
        model = fit_bc_classifier(
            observations,
            actions,
            env.observation_space,
            int(env.action_space.n),
            config.bc_epochs,
            config.bc_batch_size,
            config.bc_learning_rate,
            seed=seed,
            progress=progress,
        )
    else:
        model = fit_bc(
            observations,
            actions,
            config.ddpg.net_arch,
            config.bc_epochs,
            config.bc_batch_size,
            config.bc_learning_rate,
            seed=seed,
            progress=progress,
        )
    return model.act


def train_variant(
    config: ExperimentConfig,
    store: ResultsStore,
    variant: RewardVariant,
    seed: int,
    progress: bool = True,
) -> dict[str, Any]:
    """Train (or load) one curve of the figure. The agent learns from the variant's
    reward; it is always evaluated on the task's own measure (``config.measure``, e.g.
    the mean end-effector distance) over ``config.eval_seeds``, stored with its
    normalized score."""
    name = run_name(variant, seed)
    if store.is_done(name):
        return store.result(name)
    torch.set_num_threads(1)
    expert_result = store.result(EXPERT)
    eval_env = make_env(config)
    extras: dict[str, Any] = {}
    method = LATER_METHODS[variant.lfo] if variant.lfo is not None else None
    with store.writing(name) as tmp:
        if variant.behaviour_cloning:
            learner = "behaviour cloning (rse.bc)"
            value = policy_measure(
                config, eval_env, _behaviour_cloning(config, store, seed, progress)
            )
            steps = config.agent_steps_of(variant.name)
            rows = [(0, 0, value), (steps // config.episode_steps, steps, value)]
        elif method is not None and method.run is not None:  # a learner of its own
            learner = learner_name(config, variant)
            obs, nxt = _expert_transitions(config, store)
            rows, extras = method.run(
                lambda: make_env(config, variant, store),
                obs,
                nxt,
                config.agent_steps_of(variant.name),
                lambda pol: policy_measure(config, eval_env, pol),
                config.ddpg.net_arch,
                config.lfo_settings,
                seed,
                config.episode_steps,
            )
        else:
            # an on-policy run on the training episodes' curve can resume (rse.resume);
            # curiosity's ICM keeps state a checkpoint does not hold
            resumable = (
                config.checkpoint_every_steps > 0
                and config.curve_source == "training"
                and not variant.curiosity
            )
            venv = make_vec_env(
                lambda: make_env(config, variant, store),
                n_envs=config.n_envs,
                seed=seed,
                vec_env_cls=SubprocVecEnv if config.subprocess_envs else DummyVecEnv,
                wrapper_class=ActionLog if resumable else None,
            )
            if variant.model is not None:
                reward = estimated_reward(config, store, variant)
                venv = VecEstimatedReward(
                    venv,
                    reward,
                    "action_cost" if variant.env_term else None,
                    target_key=config.position_key,
                )
            if variant.curiosity:
                from rse.curiosity import VecCuriosityReward

                venv = VecCuriosityReward(venv, seed=seed)
            parts = None
            if method is not None:  # the experiment's agent, wired to the demonstrations
                obs, nxt = _expert_transitions(config, store)
                parts = method.parts(
                    venv, config.agent_settings, obs, nxt, config.lfo_settings, seed
                )
                agent = parts.agent
            else:
                agent = make_agent(venv, config.agent_settings, seed)
            learner = learner_name(config, variant)
            if config.curve_source == "training":
                cb = EpisodeCurveCallback(
                    config.measure, config.eval_every["every_steps"], progress=progress
                )
            else:
                cb = EvalCurveCallback(
                    lambda pol: policy_measure(config, eval_env, pol),
                    **config.eval_every,
                    progress=progress,
                )
            steps = config.agent_steps_of(variant.name)
            callback = cb if parts is None else CallbackList([cb, parts.callback])
            try:
                if resumable:
                    extras = learn_resumable(
                        agent,
                        steps,
                        cb,
                        store.checkpoint_path(name),
                        config.checkpoint_every_steps,
                    )
                else:
                    agent.learn(steps, callback=callback)
            finally:
                venv.close()
            rows = cb.rows
            if parts is not None:  # GAIfO's reward at the end: rse.pipeline.discriminator_check
                parts.save(tmp)
                extras |= parts.extras()
            if isinstance(cb, EpisodeCurveCallback):
                extras |= {
                    "episode_values": cb.episode_values,
                    "episode_timesteps": cb.episode_timesteps,
                    "episode_lengths": cb.episode_lengths,
                }
        store.finish(
            tmp,
            run_result(config, expert_result, variant, seed, rows, {**extras, "learner": learner}),
        )
    shutil.rmtree(store.checkpoint_path(name), ignore_errors=True)  # the run is stored
    eval_env.close()
    return store.result(name)


def run_result(
    config: ExperimentConfig,
    expert_result: dict,
    variant: RewardVariant,
    seed: int,
    rows: Sequence[tuple[int, int, float]],
    extras: dict[str, Any],
) -> dict[str, Any]:
    """What a finished run stores: its curve rows ``(episode, timesteps, measure)``, the
    normalized score of each, and ``extras``."""
    measure = np.array([r[2] for r in rows])
    return {
        "variant": variant.name,
        "seed": seed,
        "episode": [r[0] for r in rows],
        "timesteps": [r[1] for r in rows],
        config.measure: measure.tolist(),
        "score": score_of(config, expert_result, measure).tolist(),
        **extras,
    }


def _expert_transitions(config: ExperimentConfig, store: ResultsStore) -> tuple[np.ndarray, ...]:
    """The demonstrations' transitions, states only: ``(N, obs_dim)`` s_t and s_{t+1}."""
    demos = Demos.load(store.demos_path, state_shape=state_shape(config))
    windows, nxt, _ = demos.transitions()
    return windows[:, -1], nxt


def learner_name(config: ExperimentConfig, variant: RewardVariant | None = None) -> str:
    """The learner a config's agents (or a variant's) train with, as the store records it."""
    import stable_baselines3

    if variant is not None and variant.lfo is not None:
        return LATER_METHODS[variant.lfo].learner.format(sb3=stable_baselines3.__version__)
    if config.learner == "batched":
        from rse.batched import LEARNER

        return LEARNER
    return f"stable-baselines3 {stable_baselines3.__version__}"


def uses_batched_learner(config: ExperimentConfig, variant: RewardVariant) -> bool:
    """Whether a run trains in a :class:`rse.batched.BatchedDDPG` batch."""
    return config.learner == "batched" and not variant.behaviour_cloning and variant.lfo is None


def train_ddpg_agents(
    config: ExperimentConfig,
    store: ResultsStore,
    runs: Sequence[tuple[RewardVariant | None, int]],
    total_steps: int,
    progress: bool = True,
):
    """Train one DDPG agent per ``(variant, seed)`` (``None``: the env's dense reward, as
    the expert) together in one :class:`rse.batched.BatchedDDPG`, each in its own env
    with its own reward, and evaluate each on the task's measure at the start and every
    ``eval_every_episodes`` of its episodes, as :class:`rse.evaluation.EvalCurveCallback`
    does for SB3.

    Returns:
        ``(agent, rows)``: the trained agents and, per run, the curve rows
        ``(episode, timesteps, measure)``.
    """
    from rse.batched import AgentRewards, BatchedDDPG, evaluate_agents, run_agents

    envs = [make_env(config, v, store) for v, _ in runs]
    eval_envs = [make_env(config) for _ in runs]
    models: dict[str, StateModel] = {}  # one object per model: one model call per step
    shared: dict[str, tuple] = {}

    def reward_of(v: RewardVariant | None) -> tuple | None:
        if v is None or v.model is None:
            return None
        if v.name not in shared:
            if v.model not in models:
                models[v.model] = load_state_model(store.path(model_key(v.model)) / MODEL_FILE)
            reward = estimated_reward(config, store, v, model=models[v.model])
            term = "action_cost" if v.env_term else None
            shared[v.name] = (reward, term, config.position_key)
        return shared[v.name]

    seeds = [s for _, s in runs]
    space = envs[0].action_space
    agent = BatchedDDPG(envs[0].observation_space.shape[0], space.shape[0], config.ddpg, seeds)
    rows: list[list[tuple[int, int, float]]] = [[] for _ in runs]
    episodes = np.zeros(len(runs), dtype=int)

    def record(which: Sequence[int], steps: int) -> None:
        values = evaluate_agents(
            agent,
            which,
            [eval_envs[i] for i in which],
            config.eval_seeds,
            config.measure,
            config.measure_reduce,
        ).mean(1)
        for i, v in zip(which, values):
            rows[i].append((int(episodes[i]), steps, float(v)))

    def on_episode_end(which: np.ndarray, steps: int) -> None:
        episodes[which] += 1
        due = [int(i) for i in which if episodes[i] % config.eval_every_episodes == 0]
        if due:
            record(due, steps)

    record(range(len(runs)), 0)
    rewards = AgentRewards([reward_of(v) for v, _ in runs])
    run_agents(agent, envs, seeds, total_steps, rewards, on_episode_end, progress)
    for env in envs + eval_envs:
        env.close()
    return agent, rows


def train_batch(
    config: ExperimentConfig,
    store: ResultsStore,
    runs: Sequence[tuple[RewardVariant, int]],
    progress: bool = True,
) -> list[str]:
    """Train the unfinished of ``runs`` as one batch (:func:`train_ddpg_agents`). Every
    run's folder is written under its temporary name while the batch trains, and all
    are stored at the batch's end, when every run of it finishes (they share one
    budget); a batch killed mid-way leaves none of them finished, and the next call
    redoes them. The provenance's wall time is the batch's, for all its runs; the
    result's ``batch`` says how many shared it and ``batch_runs`` which (a run's curve
    is bitwise reproducible in the same batch; batched with other runs it differs by
    floating-point rounding, which training amplifies)."""
    runs = [(v, s) for v, s in runs if not store.is_done(run_name(v, s))]
    if not runs:
        return []
    budgets = {config.agent_steps_of(v.name) for v, _ in runs}
    if len(budgets) > 1:
        raise ValueError(f"the runs of one batch must share a budget, got {sorted(budgets)}")
    torch.set_num_threads(1)
    expert_result = store.result(EXPERT)
    names = [run_name(v, s) for v, s in runs]
    extras = {"learner": learner_name(config), "batch": len(runs), "batch_runs": names}
    with contextlib.ExitStack() as stack:
        tmps = [stack.enter_context(store.writing(n)) for n in names]
        _, rows = train_ddpg_agents(config, store, runs, budgets.pop(), progress)
        for (v, s), tmp, r in zip(runs, tmps, rows):
            store.finish(tmp, run_result(config, expert_result, v, s, r, extras))
    return names


def train_task(
    config: ExperimentConfig, store: ResultsStore, runs: list, batched: bool, progress: bool
) -> list[str]:
    """One run, or one batch of runs (:func:`train_batch`); the names it stored."""
    if batched:
        return train_batch(config, store, runs, progress)
    ((variant, seed),) = runs
    train_variant(config, store, variant, seed, progress)
    return [run_name(variant, seed)]
