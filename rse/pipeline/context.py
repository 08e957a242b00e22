"""What every step of the pipeline shares: an experiment's store, its step names,
its environment, and the task's measure of a policy (the numbers every curve and the
normalized score are made of)."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence

import gymnasium as gym
import numpy as np

from rse.configs import ExperimentConfig, RewardVariant
from rse.demos import Demos
from rse.errors import RseInputError
from rse.evaluation import evaluate
from rse.reward_check_rule import RewardCheck
from rse.rewards import ConstantReward, normalized_score
from rse.store import REPO_ROOT, ResultsStore
from rse.store_layout import DEMOS, EXPERT, REWARD_CHECK, ScoreReferences, model_key, run_key

DEFAULT_RESULTS = REPO_ROOT / "data" / "results"


def store_for(config: ExperimentConfig, profile: str, results: str | os.PathLike) -> ResultsStore:
    """The config's store under ``results``, knowing which step is made from which
    (:func:`step_inputs`)."""
    return ResultsStore(results, config.experiment, profile, config.hash(), step_inputs(config))


def step_inputs(config: ExperimentConfig) -> dict[str, tuple[str, ...]]:
    """What each step is made from, so that a step redone makes every step made from it
    corrupt, and redone too (:class:`rse.store.ResultsStore`): the demonstrations from
    the expert, a state model from the demonstrations, a run from its state model (an
    estimated reward) or from the demonstrations (BC, GAIfO, BCO), keyed by the
    variant's name for all its runs. The reward check is judged cell by cell instead
    (:func:`rse.pipeline.ensure_reward_check` recomputes a reward whose model was
    redone since, keeping the others), and a run reads it only for a constant
    control's one number."""
    inputs: dict[str, tuple[str, ...]] = {DEMOS: (EXPERT,)}
    for m in config.state_models:
        inputs[model_key(m.name)] = (DEMOS,)
    for v in config.variants:
        used = (model_key(v.model),) if v.model else ()
        used += (DEMOS,) if v.behaviour_cloning or v.lfo else ()
        if used:
            inputs[v.name] = used  # every run of the variant (ResultsStore.inputs)
    return inputs


def run_name(variant: RewardVariant, seed: int) -> str:
    """The store name of one curve (:func:`rse.store_layout.run_key`)."""
    return run_key(variant.name, seed)


def run_names(config: ExperimentConfig, seeds: Sequence[int]) -> list[str]:
    """Every curve of the figure at these seeds."""
    return [run_name(v, s) for v in config.variants for s in seeds]


def step_names(config: ExperimentConfig, seeds: Sequence[int]) -> list[str]:
    """Every step of the pipeline in the store, in order: expert, demonstrations, state
    models, the reward check, the curves."""
    models = [model_key(m.name) for m in config.state_models]
    return [EXPERT, DEMOS, *models, REWARD_CHECK, *run_names(config, seeds)]


def make_env(
    config: ExperimentConfig,
    variant: RewardVariant | None = None,
    store: ResultsStore | None = None,
) -> gym.Env:
    """The experiment's env as a variant trains on it (``None``: as it is evaluated); a
    constant control (``variant.control_of``) reads its value from ``store``."""
    env = gym.make(
        config.env_id, max_episode_steps=config.episode_steps, **config.env_kwargs(variant)
    )
    if variant is not None and variant.control_of is not None:
        if store is None:
            raise ValueError(f"{variant.name}: a constant control needs the store's reward check")
        env = ConstantReward(env, control_value(store, variant))
    return env


def control_value(store: ResultsStore, variant: RewardVariant) -> float:
    """A constant control's reward per step: the mean per step that the estimated reward
    of ``variant.control_of`` pays the held-out expert, from the stored reward check."""
    check = RewardCheck.from_json(store.result(REWARD_CHECK)).rewards
    if variant.control_of not in check:
        raise RseInputError(
            f"{store.path(REWARD_CHECK)}: no reward check of {variant.control_of!r}, which "
            f"{variant.name!r} controls"
        )
    return float(check[variant.control_of].expert.mean)


def state_shape(config: ExperimentConfig) -> tuple[int, ...]:
    """The observation shape of the experiment's environment."""
    env = make_env(config)
    shape = env.observation_space.shape
    env.close()
    return shape


def rollout(
    config: ExperimentConfig,
    policy: Callable[[np.ndarray], np.ndarray],
    seeds: Sequence[int],
    batch: int = 50,
    progress: bool = True,
) -> Demos:
    """One episode of ``policy`` per reset seed in the experiment's env, at most
    ``episode_steps`` long and ended where ``config.demo_ends(info)``, with
    ``info[config.position_key]`` when the config names one
    (:func:`rse.scripted_experts.record_episodes`)."""
    from rse.scripted_experts import record_episodes

    return record_episodes(
        lambda: make_env(config),
        policy,
        seeds,
        config.episode_steps,
        position_key=config.position_key,
        batch=batch,
        progress=progress,
        stop=config.demo_ends,
    )


def policy_measure(config: ExperimentConfig, env: gym.Env, policy) -> float:
    """The task's measure of a policy, averaged over the evaluation episodes."""
    return float(
        evaluate(env, policy, config.eval_seeds, config.measure, config.measure_reduce).mean()
    )


def random_measure(config: ExperimentConfig, eval_env: gym.Env) -> float:
    """The measure of a uniformly random policy over the evaluation episodes (score 0)."""
    rng = np.random.default_rng(config.eval_seed)
    space = eval_env.action_space
    if isinstance(space, gym.spaces.Discrete):
        rand = lambda _: int(rng.integers(0, space.n))  # noqa: E731
    else:
        rand = lambda _: rng.uniform(space.low, space.high).astype(np.float32)  # noqa: E731
    return policy_measure(config, eval_env, rand)


def score_references(config: ExperimentConfig, eval_env: gym.Env, expert) -> dict[str, float]:
    """The measure of a uniformly random policy (score 0) and of the expert (score 1)
    over the evaluation episodes, as an expert's result stores them."""
    random = random_measure(config, eval_env)
    return ScoreReferences(
        config.measure, random, policy_measure(config, eval_env, expert)
    ).as_result()


def score_of(config: ExperimentConfig, expert_result: dict, measure: np.ndarray) -> np.ndarray:
    """The normalized score of the task's ``measure`` (any shape) by the stored expert's
    references."""
    refs = ScoreReferences.of(expert_result, config.measure)
    return normalized_score(measure, refs.random, refs.expert)
