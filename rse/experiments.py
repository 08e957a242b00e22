"""The steps of Algorithm 1 that make a figure, for any experiment config:
expert → demonstrations → state models → reward check → agents on each reward →
results store. Reading the store back (claims, tables, figures) is ``rse.report``'s."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import shutil
import tempfile
import warnings
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

from rse.agents import make_agent, make_ddpg
from rse.bc import fit_bc, fit_bc_classifier
from rse.configs import ExperimentConfig, RewardVariant, StateModelSpec
from rse.demos import Demos
from rse.errors import RseInputError
from rse.evaluation import EpisodeCurveCallback, EvalCurveCallback, evaluate, sb3_policy
from rse.models import StateModel, fit_state_model, load_state_model
from rse.resume import ActionLog, learn_resumable
from rse.rewards import EstimatedReward, VecEstimatedReward, normalized_score
from rse.stats import bootstrap_mean
from rse.store import (
    DEMOS,
    DEMOS_FILE,
    EXPERT,
    RE_RECORDED_FILE,
    REWARD_CHECK,
    ResultsStore,
    cpu_description,
    model_key,
    provenance,
    run_key,
    save_torch,
    write_json,
)

DEFAULT_RESULTS = Path(__file__).resolve().parent.parent / "data" / "results"


def store_for(config: ExperimentConfig, profile: str, results: str | os.PathLike) -> ResultsStore:
    return ResultsStore(results, config.experiment, profile, config.hash())


def run_names(config: ExperimentConfig, seeds: Sequence[int]) -> list[str]:
    """Every curve of the figure at these seeds."""
    return [run_name(v, s) for v in config.variants for s in seeds]


def step_names(config: ExperimentConfig, seeds: Sequence[int]) -> list[str]:
    """Every step of the pipeline in the store, in order: expert, demonstrations, state
    models, the reward check, the curves."""
    models = [model_key(m.name) for m in config.state_models]
    return [EXPERT, DEMOS, *models, REWARD_CHECK, *run_names(config, seeds)]


def state_shape(config: ExperimentConfig) -> tuple[int, ...]:
    """The observation shape of the experiment's environment."""
    env = make_env(config)
    shape = env.observation_space.shape
    env.close()
    return shape


def make_env(config: ExperimentConfig, variant: RewardVariant | None = None) -> gym.Env:
    """The experiment's env as a variant trains on it (``None``: as it is evaluated)."""
    return gym.make(
        config.env_id, max_episode_steps=config.episode_steps, **config.env_kwargs(variant)
    )


# -- expert ---------------------------------------------------------------------------


def _load_actor(config: ExperimentConfig, path: Path) -> Callable[[np.ndarray], np.ndarray]:
    """The expert's deterministic actor from its saved weights (``weights_only``)."""
    env = make_vec_env(lambda: make_env(config), n_envs=1)
    model = make_ddpg(env, dataclasses.replace(config.ddpg, buffer_size=1), seed=0)
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
        model.policy.actor.load_state_dict(state)
    except Exception as e:  # torch raises several types for a corrupt or foreign file
        raise RseInputError(
            f"{path}: unreadable expert actor ({type(e).__name__}); remove its folder "
            f"{path.parent} to train the expert again"
        ) from e
    actor = model.policy.actor.eval()

    @torch.no_grad()
    def act(obs: np.ndarray) -> np.ndarray:
        batch = np.asarray(obs, dtype=np.float32)
        out = actor(torch.as_tensor(batch.reshape(-1, batch.shape[-1]))).numpy()
        return out.reshape(*batch.shape[:-1], out.shape[-1])

    return act


def ensure_expert(config: ExperimentConfig, store: ResultsStore, progress: bool = True):
    """Train the expert (DDPG on the dense reward) unless the store has it.

    Also measures the references of the normalized score on the evaluation seeds: the
    mean end-effector distance of a uniformly random policy (score 0) and of the expert
    (score 1).

    Returns:
        ``(actor, result)``: the expert's deterministic policy ``(…, 9) → (…, 2)`` and its
        stored result (curve, references).
    """
    name = EXPERT
    if config.expert_kind == "video":
        return _ensure_video_expert(config, store)
    if config.expert_kind == "scripted":
        return _ensure_scripted(config, store)
    if not store.is_done(name):
        torch.set_num_threads(1)
        with store.writing(name) as tmp:
            eval_env = make_env(config)
            total = config.expert_episodes * config.episode_steps
            if config.learner == "batched":
                agent, (rows,) = train_ddpg_agents(
                    config, store, [(None, config.expert_seed)], total, progress
                )
                save_torch(agent.actor_state_dict(0), tmp / "actor.pt")
                policy = lambda obs: agent.predict(np.asarray(obs)[None])[0]  # noqa: E731
            else:
                env = make_vec_env(lambda: make_env(config), n_envs=1, seed=config.expert_seed)
                model = make_ddpg(env, config.ddpg, seed=config.expert_seed)
                cb = EvalCurveCallback(
                    lambda pol: _measure(config, eval_env, pol),
                    **config.eval_every,
                    progress=progress,
                )
                model.learn(total, callback=cb)
                save_torch(model.policy.actor.state_dict(), tmp / "actor.pt")
                rows, policy = cb.rows, sb3_policy(model)
            curve = {
                "episode": [r[0] for r in rows],
                "timesteps": [r[1] for r in rows],
                config.measure: [r[2] for r in rows],
            }
            refs = _score_references(config, eval_env, policy)
            store.finish(tmp, {"curve": curve, "learner": learner_name(config), **refs})
    return _load_actor(config, store.path(name) / "actor.pt"), store.result(name)


def _measure(config: ExperimentConfig, env: gym.Env, policy) -> float:
    """The task's measure of a policy, averaged over the evaluation episodes."""
    return float(
        evaluate(env, policy, config.eval_seeds, config.measure, config.measure_reduce).mean()
    )


def _random_measure(config: ExperimentConfig, eval_env: gym.Env) -> float:
    """The measure of a uniformly random policy over the evaluation episodes (score 0)."""
    rng = np.random.default_rng(config.eval_seed)
    space = eval_env.action_space
    if isinstance(space, gym.spaces.Discrete):
        rand = lambda _: int(rng.integers(0, space.n))  # noqa: E731
    else:
        rand = lambda _: rng.uniform(space.low, space.high).astype(np.float32)  # noqa: E731
    return _measure(config, eval_env, rand)


def _score_references(config: ExperimentConfig, eval_env: gym.Env, expert) -> dict[str, float]:
    """The measure of a uniformly random policy (score 0) and of the expert (score 1)
    over the evaluation episodes."""
    m = config.measure
    return {
        f"random_{m}": _random_measure(config, eval_env),
        f"expert_{m}": _measure(config, eval_env, expert),
    }


VIDEO_EXPERT = "rule-based runner (rse.experts.MarioRunner), recorded to mp4"


def record_runner(seed: int, path: str | os.PathLike) -> dict:
    """Record one game of :class:`rse.experts.MarioRunner` to an mp4; its last frame's
    ``frames``, ``x_pos``, ``flag_get`` and ``score``."""
    from rse.experts import MarioRunner, play_mario

    return play_mario(MarioRunner(seed), video=str(path))


def _ensure_video_expert(config: ExperimentConfig, store: ResultsStore):
    """§4.4's gameplay videos: the rule-based runner plays 1-1 from seed ``demo_seed``
    on, and the first ``demo_episodes`` games that clear the stage are kept as mp4
    files, as the paper's videos were all of cleared games. The videos are not
    committed: missing ones are recorded again from their seeds (the game and the
    runner are deterministic) and the demonstrations' checksum checks them.

    Returns:
        ``(video paths, stored result)``; the result's ``expert_x_pos`` is the videos'
        mean farthest x, ``random_x_pos`` a random policy's.
    """
    if not store.is_done(EXPERT):
        with store.writing(EXPERT) as tmp:
            seeds, games, seed = [], [], config.demo_seed
            while len(seeds) < config.demo_episodes:
                if seed - config.demo_seed >= 20 * config.demo_episodes:
                    raise RuntimeError(
                        f"the runner cleared 1-1 in only {len(seeds)} of {seed} games"
                    )
                path = tmp / "videos" / f"runner-{seed}.mp4"
                game = record_runner(seed, path)
                if game["flag_get"]:
                    seeds.append(seed)
                    games.append(game)
                else:
                    path.unlink()
                seed += 1
            m = config.measure
            store.finish(
                tmp,
                {
                    "kind": VIDEO_EXPERT,
                    "seeds": seeds,
                    "games": games,
                    f"random_{m}": _random_measure(config, make_env(config)),
                    f"expert_{m}": float(np.mean([g[m] for g in games])),
                },
            )
    result = store.result(EXPERT)
    paths = [store.path(EXPERT) / "videos" / f"runner-{s}.mp4" for s in result["seeds"]]
    for seed, path in zip(result["seeds"], paths):
        if not path.is_file():
            record_runner(seed, path)
    return paths, result


def _ensure_scripted(config: ExperimentConfig, store: ResultsStore):
    """A scripted expert: nothing to train, only the score references."""
    if not store.is_done(EXPERT):
        with store.writing(EXPERT) as tmp:
            expert = config.scripted_expert(seed=config.eval_seed)
            refs = _score_references(config, make_env(config), expert)
            store.finish(tmp, {"kind": config.expert_description, **refs})
    return config.scripted_expert(seed=config.demo_seed), store.result(EXPERT)


# -- demonstrations -------------------------------------------------------------------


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
    (:func:`rse.experts.record_episodes`)."""
    from rse.experts import record_episodes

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


def ensure_demos(
    config: ExperimentConfig, store: ResultsStore, expert, progress: bool = True
) -> Demos:
    """τ^2k: the expert's ``demo_episodes`` episodes. The ``.npz`` is committed with its
    checksum; a missing one is regenerated from the committed expert, and a file (read
    or regenerated) whose checksum is neither the recorded one nor that of a documented
    re-recording (:func:`re_record_demos`) is an error."""
    name = DEMOS
    path = store.demos_path
    if store.is_done(name):
        accepted = accepted_demo_checksums(store)
        if path.is_file():
            demos = Demos.load(path, state_shape=state_shape(config))
            _check_recorded(demos, accepted, path, store)
        else:  # regenerate; keep the file only if it matches (or is accepted)
            demos = generate_demos(config, expert, progress)
            _check_recorded(demos, accepted, path, store)
            demos.save(path)
        return demos
    with store.writing(name) as tmp:
        demos = generate_demos(config, expert, progress)
        demos.save(tmp / DEMOS_FILE)
        store.finish(
            tmp,
            {
                "checksum": demos.checksum(),
                "n_episodes": demos.n_episodes,
                "n_transitions": demos.n_transitions,
            },
        )
    return Demos.load(store.demos_path, state_shape=state_shape(config))


def generate_demos(config: ExperimentConfig, expert, progress: bool = True) -> Demos:
    """The expert's ``demo_episodes`` episodes from seed ``demo_seed`` on (or its videos'
    frames), made anew: what :func:`ensure_demos` stores and checks."""
    if config.expert_kind == "video":  # the expert is a list of gameplay videos
        from rse.video import demos_from_videos

        return demos_from_videos(expert, frame_skip=config.video_frame_skip)
    seeds = range(config.demo_seed, config.demo_seed + config.demo_episodes)
    return rollout(config, expert, seeds, progress=progress)


def accepted_demo_checksums(store: ResultsStore) -> list[str]:
    """The recorded checksum, then a documented re-recording's (if any)."""
    accepted = [store.result(DEMOS)["checksum"]]
    note = store.path(DEMOS) / RE_RECORDED_FILE
    if note.is_file():
        accepted.append(json.loads(note.read_text())["checksum"])
    return accepted


def _check_recorded(demos: Demos, accepted: list[str], path: Path, store: ResultsStore) -> None:
    """A regenerated (or replaced) demonstrations file must match an accepted sha256."""
    if demos.checksum() in accepted:
        return
    recorded_on = store.provenance(DEMOS).get("cpu", "an unrecorded processor")
    message = (
        f"{path}: the demonstrations differ from the recorded ones (sha256 {accepted[0][:12]}…, "
        f"recorded on {recorded_on}; now {demos.checksum()[:12]}… on {cpu_description()}): "
        "the expert, the simulator or the floating-point hardware differs"
    )
    if os.environ.get("RSE_ACCEPT_DEMOS") != "1":
        raise RuntimeError(
            message + "; set RSE_ACCEPT_DEMOS=1 to use them anyway (the stored models and runs "
            "were trained on the recorded ones)"
        )
    warnings.warn(message + "; using them (RSE_ACCEPT_DEMOS=1)", stacklevel=3)


def re_record_demos(store: ResultsStore, demos: Demos, why: str) -> None:
    """Keep ``demos``, a regeneration (:func:`generate_demos`) of a recording that is
    lost and cannot be made again bitwise (another processor's floating point), beside a
    ``re_recorded.json`` that says so: its checksum, where and when it was made, and
    ``why``. The step's ``result.json`` is left as recorded: it names the recording that
    the store's models, checks and runs were made from. :func:`demos_note` is the
    sentence a page shows.

    A regeneration that matches the recording is simply kept, with no note.

    Raises:
        RseInputError: the demonstrations step is not stored, or the regeneration has
            other episodes or lengths (not the same demonstrations).
    """
    if not store.is_done(DEMOS):
        raise RseInputError(f"{store.path(DEMOS)}: no recorded demonstrations to re-record")
    recorded = store.result(DEMOS)
    if demos.checksum() == recorded["checksum"]:
        demos.save(store.demos_path)
        return
    if (demos.n_episodes, demos.n_transitions) != (
        recorded["n_episodes"],
        recorded["n_transitions"],
    ):
        raise RseInputError(
            f"{store.demos_path}: the regeneration has {demos.n_episodes} episodes and "
            f"{demos.n_transitions} transitions, the recording {recorded['n_episodes']} and "
            f"{recorded['n_transitions']}: not the same demonstrations"
        )
    demos.save(store.demos_path)
    write_json(
        store.path(DEMOS) / RE_RECORDED_FILE,
        {
            "checksum": demos.checksum(),
            "recorded_checksum": recorded["checksum"],
            "why": why,
            **{k: v for k, v in provenance(0.0).items() if k != "wall_time_s"},
        },
    )


def demos_note(store: ResultsStore) -> str:
    """One sentence for a page: empty when the committed demonstrations are the
    recording itself; else what :func:`re_record_demos` wrote."""
    note = store.path(DEMOS) / RE_RECORDED_FILE
    if not note.is_file():
        return ""
    re = json.loads(note.read_text())
    first = store.provenance(DEMOS)
    return (
        f"These demonstrations are a re-recording (sha256 {re['checksum'][:12]}…, "
        f"{re['finished_utc'][:10]}, {re['cpu']}): the recording this store's state models, "
        f"reward checks and agents were made from (sha256 {re['recorded_checksum'][:12]}…, "
        f"{first['finished_utc'][:10]}) was not kept, and {re['why']}. Same seeds, "
        f"{store.result(DEMOS)['n_episodes']:,} episodes and "
        f"{store.result(DEMOS)['n_transitions']:,} transitions."
    )


def demo_subset(config: ExperimentConfig, demos: Demos) -> Demos:
    """τ^1k: ``demo_subset_episodes`` of τ^2k at random (seeded)."""
    return demos.subset(config.demo_subset_episodes, seed=config.demo_seed)


# -- state models ---------------------------------------------------------------------


def ensure_state_model(
    config: ExperimentConfig,
    store: ResultsStore,
    spec: StateModelSpec,
    demos: Demos,
    progress: bool = True,
) -> StateModel:
    """Fit (or load) one of ``config.state_models``."""
    name = model_key(spec.name)
    if not store.is_done(name):
        torch.set_num_threads(1)
        data = demos if spec.demos == "all" else demo_subset(config, demos)
        with store.writing(name) as tmp:
            model = fit_state_model(
                spec.kind, data, seed=0, progress=progress, **config.model_hyper(spec)
            )
            model.save(tmp / "model.pt")
            store.finish(
                tmp,
                {
                    "losses": model.hyper["losses"],
                    "n_episodes": data.n_episodes,
                    **({"zeta": calibrate_zeta(config, model)} if config.calibrates_zeta else {}),
                },
            )
    return load_state_model(store.path(name) / "model.pt")


# -- the reward check -------------------------------------------------------------------


def held_out_games(
    config: ExperimentConfig, expert_result: dict, n: int, folder: str | os.PathLike
) -> tuple[list[Path], list[int]]:
    """The runner's next ``n`` cleared games after the demonstrations' (a video
    expert's held-out episodes), recorded to ``folder``: ``(video paths, their seeds)``."""
    folder = Path(folder)
    paths, seeds, seed = [], [], max(expert_result["seeds"]) + 1
    while len(seeds) < n:
        path = folder / f"runner-{seed}.mp4"
        if record_runner(seed, path)["flag_get"]:
            paths.append(path)
            seeds.append(seed)
        else:
            path.unlink()
        seed += 1
    return paths, seeds


def check_policies(config: ExperimentConfig, expert) -> dict[str, tuple[Any, list[int]]]:
    """The policies every estimated reward is checked on, with their reset seeds: the
    expert on episodes it did not demonstrate (seeds after the demonstrations'), a
    uniformly random policy and standing still (action 0: in Flappy Bird never flapping),
    each on ``reward_check_episodes`` episodes."""
    n = config.reward_check_episodes
    first = config.demo_seed + config.demo_episodes
    held_out = list(range(first, first + n))
    if config.expert_kind == "scripted":  # a fresh one: its draws do not depend on
        expert = config.scripted_expert(seed=first)  # whether demos were made just now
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


def per_episode_reward(
    config: ExperimentConfig, reward: EstimatedReward, demos: Demos
) -> tuple[np.ndarray, np.ndarray]:
    """The mean estimated reward of each episode's transitions (ψ of the model's error
    alone, without an r_env term), ``(n_episodes,)``, and the same over its moving phase
    alone: the transitions where the state changed by more than ``config.still_below``
    (max-norm), the moving phase of an expert that rests (episodes without one are left
    out). One model call per episode serves both."""
    every, moving = [], []
    for i in range(demos.n_episodes):
        one = Demos.from_trajectories(
            demos.states[i : i + 1],
            None if demos.actions is None else demos.actions[i : i + 1],
            positions=None if demos.positions is None else demos.positions[i : i + 1],
        )
        w, nxt, a = one.transitions(history=max(reward.history_length, 1))
        r = reward(w, a, one.next_positions() if config.position_key else nxt)
        every.append(float(r.mean()))
        change = np.abs(nxt.astype(np.float64) - w[:, -1]).reshape(len(nxt), -1).max(1)
        if (change > config.still_below).any():
            moving.append(float(r[change > config.still_below].mean()))
    return np.array(every), np.array(moving)


def bootstrap_interval(values: np.ndarray, seed: int = 0, n: int = 2000) -> tuple[float, float]:
    """95% percentile bootstrap interval of the mean of ``values`` ``(n_values,)``."""
    _, low, high = bootstrap_mean(values, resamples=n, seed=seed)
    return float(low), float(high)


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
    seeds stored for them are the runner's."""
    name = REWARD_CHECK
    if not store.is_done(name):
        with store.writing(name) as tmp:
            policies = check_policies(config, expert)
            rollouts = {
                k: rollout(config, policy, seeds, progress=False)
                for k, (policy, seeds) in policies.items()
                if not (k == "expert" and config.expert_kind == "video")
            }
            if config.expert_kind == "video":
                from rse.envs.mario import FRAME_SKIP
                from rse.video import demos_from_videos

                n = config.reward_check_episodes
                videos, seeds = held_out_games(config, store.result(EXPERT), n, tmp / "videos")
                rollouts = {"expert": demos_from_videos(videos, frame_skip=FRAME_SKIP)} | rollouts
                policies["expert"] = (None, seeds)
                shutil.rmtree(tmp / "videos")
            rows: dict[str, Any] = {}
            for v in config.variants:
                if v.model is None:
                    continue
                reward = estimated_reward(config, store, v)
                cells = {}
                for k, demos in rollouts.items():
                    every, moving = per_episode_reward(config, reward, demos)
                    for label, values in ((k, every), ("expert_moving", moving)):
                        if label == "expert_moving" and k != "expert":
                            continue
                        low, high = bootstrap_interval(values)
                        cells[label] = {
                            "mean": float(values.mean()),
                            "low": low,
                            "high": high,
                            "episodes": len(values),
                            "per_episode": values.tolist(),
                        }
                e = cells["expert"]
                cells["expert_first"] = bool(
                    e["low"] > cells["random"]["high"] and e["low"] > cells["still"]["high"]
                )
                rows[v.name] = cells
            seeds = {k: s for k, (_, s) in policies.items()}
            store.finish(tmp, {"seeds": seeds, "still_below": config.still_below, "rewards": rows})
    return store.result(name)


def calibrate_zeta(config: ExperimentConfig, model: StateModel) -> float:
    """ζ of eq. 28 calibrated as §4.4 says: the mean error (on the scale of eq. 28) of
    Mario standing still at the start for ``zeta_steps`` steps, stored with the model."""
    from rse.envs.mario import standing_still

    frames = standing_still(config.zeta_steps)
    error = model.prediction_error(frames[:-1, None], None, frames[1:])
    return float(config.error_scale * error.mean())


# -- agents ---------------------------------------------------------------------------


def score_of(config: ExperimentConfig, expert_result: dict, measure: np.ndarray) -> np.ndarray:
    m = config.measure
    return normalized_score(measure, expert_result[f"random_{m}"], expert_result[f"expert_{m}"])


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
    with store.writing(name) as tmp:
        if variant.behaviour_cloning:
            learner = "behaviour cloning (rse.bc)"
            value = _measure(config, eval_env, _behaviour_cloning(config, store, seed, progress))
            steps = config.agent_steps_of(variant.name)
            rows = [(0, 0, value), (steps // config.episode_steps, steps, value)]
        else:
            # an on-policy run on the training episodes' curve can resume (rse.resume);
            # curiosity's ICM keeps state a checkpoint does not hold
            resumable = (
                config.checkpoint_every_steps > 0
                and config.curve_source == "training"
                and not variant.curiosity
            )
            venv = make_vec_env(
                lambda: make_env(config, variant),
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
            agent = make_agent(venv, config.agent_settings, seed)
            learner = learner_name(config)
            if config.curve_source == "training":
                cb = EpisodeCurveCallback(
                    config.measure, config.eval_every["every_steps"], progress=progress
                )
            else:
                cb = EvalCurveCallback(
                    lambda pol: _measure(config, eval_env, pol),
                    **config.eval_every,
                    progress=progress,
                )
            steps = config.agent_steps_of(variant.name)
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
                    agent.learn(steps, callback=cb)
            finally:
                venv.close()
            rows = cb.rows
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


def learner_name(config: ExperimentConfig) -> str:
    """The learner a config's agents train with, as the store records it."""
    import stable_baselines3

    if config.learner == "batched":
        from rse.batched import LEARNER

        return LEARNER
    return f"stable-baselines3 {stable_baselines3.__version__}"


def uses_batched_learner(config: ExperimentConfig, variant: RewardVariant) -> bool:
    """Whether a run trains in a :class:`rse.batched.BatchedDDPG` batch."""
    return config.learner == "batched" and not variant.behaviour_cloning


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

    envs = [make_env(config, v) for v, _ in runs]
    eval_envs = [make_env(config) for _ in runs]
    models: dict[str, StateModel] = {}  # one object per model: one model call per step
    shared: dict[str, tuple] = {}

    def reward_of(v: RewardVariant | None) -> tuple | None:
        if v is None or v.model is None:
            return None
        if v.name not in shared:
            if v.model not in models:
                models[v.model] = load_state_model(store.path(model_key(v.model)) / "model.pt")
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


def run_name(variant: RewardVariant, seed: int) -> str:
    """The store name of one curve (:func:`rse.store.run_key`)."""
    return run_key(variant.name, seed)


def estimated_reward(
    config: ExperimentConfig,
    store: ResultsStore,
    variant: RewardVariant,
    model: StateModel | None = None,
) -> EstimatedReward:
    """A model variant's reward from its stored model (or ``model``, already loaded),
    its scale and offset from the config (a calibrated offset from the model's stored
    result)."""
    path = model_key(variant.model)
    return EstimatedReward(
        model if model is not None else load_state_model(store.path(path) / "model.pt"),
        psi=variant.psi,
        scale=config.reward_scale(variant),
        offset=config.reward_offset(variant, store.result(path)),
    )


def _train_task(
    config: ExperimentConfig, store: ResultsStore, runs: list, batched: bool, progress: bool
) -> list[str]:
    """One run, or one batch of runs (:func:`train_batch`); the names it stored."""
    if batched:
        return train_batch(config, store, runs, progress)
    ((variant, seed),) = runs
    train_variant(config, store, variant, seed, progress)
    return [run_name(variant, seed)]


def _job(args: tuple) -> list[str]:
    """A local pool's task: runs come by variant name (a variant may hold functions,
    which do not pickle) and are looked up in the config."""
    config, root, profile, named, batched = args
    variants = {v.name: v for v in config.variants}
    runs = [(variants[name], seed) for name, seed in named]
    return _train_task(config, store_for(config, profile, root), runs, batched, progress=False)


def batches(
    runs: Sequence[tuple[RewardVariant, int]], jobs: int, max_agents: int, agent_bytes: int
) -> list[list[tuple[RewardVariant, int]]]:
    """Split runs (in order) into batches of near-equal size: as few as keep each at
    most ``max_agents`` agents and within a share of the machine's memory (half of it
    over ``jobs`` processes at ``agent_bytes`` per agent), in a multiple of ``jobs`` so
    the processes finish together."""
    if not runs:
        return []
    memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    fit = max(1, min(max_agents, int(memory / 2 / max(jobs, 1) // max(agent_bytes, 1))))
    n = -(-len(runs) // fit)
    n = min(len(runs), -(-n // jobs) * jobs)
    size = -(-len(runs) // n)
    return [list(runs[i : i + size]) for i in range(0, len(runs), size)]


#: what a task's process needs beside its replay buffers: torch, the envs, a state model
TASK_BASE_BYTES = 1 << 30


def task_memory_bytes(config: ExperimentConfig, runs: Sequence[tuple[RewardVariant, int]]) -> int:
    """The memory one task needs (to place it on a cluster): :data:`TASK_BASE_BYTES`
    plus a full replay buffer per run of it (the agent's ``buffer_size`` transitions of
    observation, next observation, action, reward and done), none for A2C."""
    buffer = getattr(config.agent_settings, "buffer_size", 0)
    if not buffer:
        return TASK_BASE_BYTES
    env = make_env(config)
    obs, act = env.observation_space, env.action_space
    env.close()
    per_transition = (
        2 * obs.dtype.itemsize * int(np.prod(obs.shape)) + 4 * int(np.prod(act.shape) or 1) + 8
    )
    return TASK_BASE_BYTES + len(runs) * buffer * per_transition


BACKENDS = ("local", "ray")


def prepare(config: ExperimentConfig, store: ResultsStore, progress: bool = True) -> dict:
    """Every step before the agents, each skipped when stored: the expert, the
    demonstrations, the state models and the reward check. Returns the check."""
    expert, _ = ensure_expert(config, store, progress)
    demos = ensure_demos(config, store, expert, progress)
    for spec in config.state_models:
        ensure_state_model(config, store, spec, demos, progress)
    return ensure_reward_check(config, store, expert, progress)


def run_experiment(
    config: ExperimentConfig,
    profile: str,
    seeds: Sequence[int],
    results: str | os.PathLike = DEFAULT_RESULTS,
    jobs: int = 1,
    progress: bool = True,
    log: Callable[[str], None] = print,
    backend: str = "local",
    address: str | None = None,
    rewards: Sequence[str] | None = None,
) -> ResultsStore:
    """Every step of the figure; finished steps are skipped, interrupted ones redone.

    The expert, demonstrations, models and reward check are made in this process; the
    agent runs then train in ``jobs`` local processes or as tasks of a Ray cluster
    (:mod:`rse.cluster`). DDPG runs train in batches of :class:`rse.batched.BatchedDDPG`
    agents when the config's ``learner`` is ``"batched"`` (:func:`batches`, as many
    batches as processes or cluster CPUs allow); every other run alone.

    Args:
        seeds: the seeds of the curves (e.g. ``range(5)``).
        jobs: local backend: runs or batches trained in parallel processes (one torch
            thread each).
        backend: ``"local"`` or ``"ray"``.
        address: Ray backend: the cluster to join (``"auto"``: the one this machine
            belongs to; ``None``: start a local one).
        rewards: train only the curves of these variants (names); ``None``: all. The
            steps before the agents are made in any case.
    """
    if backend not in BACKENDS:
        raise RseInputError(f"unknown backend {backend!r}; one of {', '.join(BACKENDS)}")
    known = [v.name for v in config.variants]
    unknown = sorted(set(rewards or ()) - set(known))
    if unknown:
        raise RseInputError(
            f"unknown reward(s) {', '.join(unknown)} for {config.experiment}; known: "
            f"{', '.join(known)}"
        )
    chosen = [v for v in config.variants if rewards is None or v.name in rewards]
    store = store_for(config, profile, results)
    check_writable(store.root)
    log(f"store {store.dir}")
    started = False
    if backend == "ray":
        from rse import cluster

        started = cluster.connect(address)
    try:
        with store.lock(log):
            prepare(config, store, progress)
            # seed by seed, so that a profile cut short has every curve of its first seeds
            todo = [(v, s) for s in seeds for v in chosen if not store.is_done(run_name(v, s))]
            log(f"{store.dir}: {len(todo)} of {len(chosen) * len(seeds)} runs to train")
            workers = cluster.cluster_cpus() if backend == "ray" else jobs
            tasks = plan_tasks(config, todo, workers, log)
            if backend == "ray":
                memory = [task_memory_bytes(config, runs) for runs, _ in tasks]
                cluster.run_tasks(config, profile, store, tasks, memory, log, progress)
            elif jobs <= 1:
                for runs, batched in tasks:
                    log(f"done {', '.join(_train_task(config, store, runs, batched, progress))}")
            else:
                args = [
                    (config, str(results), profile, [(v.name, s) for v, s in runs], b)
                    for runs, b in tasks
                ]
                _pool_run(_job, args, jobs, lambda names: log(f"done {', '.join(names)}"))
    finally:
        if started:
            cluster.shutdown()
    return store


def check_writable(root: str | os.PathLike, option: str = "--results") -> None:
    """That something can be written at the folder ``root``: an existing, writable
    folder, or a path whose nearest existing parent is one (an input error naming
    ``option`` and the path, before any work)."""
    root = Path(root)
    probe = root
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise RseInputError(
            f"{option} {root}: is a file, not a folder"
            if probe == root
            else f"{option} {root}: {probe} is a file, so nothing can be written under it"
        )
    try:  # writing a file is the one test that holds for root and read-only mounts too
        with tempfile.TemporaryFile(dir=probe):
            pass
    except OSError as e:
        raise RseInputError(f"{option} {root}: {probe} is not writable ({e.strerror})") from e


#: how often a pool worker checks that the process that started it still lives (s)
WATCH_PARENT_S = 1.0
#: how long a worker told to stop may clean up before it exits regardless (s)
STOP_GRACE_S = 10.0


def _worker_init(parent: int) -> None:
    """In each local pool worker: ignore SIGINT (the parent handles Ctrl-C and stops the
    workers), leave on SIGTERM after cleaning up (an unfinished run's temporary folder is
    removed as the exception unwinds it; the process exits within
    :data:`STOP_GRACE_S` whatever the pool does), and stop the same way when the parent
    dies (``kill -9``, an out-of-memory kill): the kernel's parent-death signal on Linux,
    and a thread that polls the parent's pid everywhere."""
    import signal
    import sys
    import threading
    import time

    def stop(signum: int, frame: Any) -> None:
        threading.Timer(STOP_GRACE_S, os._exit, (128 + signum,)).start()
        sys.exit(128 + signum)

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, stop)
    with contextlib.suppress(OSError, AttributeError):
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(WATCH_PARENT_S)
        os.kill(os.getpid(), signal.SIGTERM)

    if os.getppid() != parent:  # the parent died before the watch began
        os.kill(os.getpid(), signal.SIGTERM)
    threading.Thread(target=watch, daemon=True, name="rse-watch-parent").start()


def _pool_run(fn: Callable[[Any], Any], args: list, jobs: int, done: Callable[[Any], None]) -> None:
    """``fn`` over ``args`` in ``jobs`` spawned processes, ``done`` called with each
    result in order. On any exception or signal in the parent (Ctrl-C, or SIGTERM, which
    :func:`rse.cli.main` turns into one), the tasks not started are cancelled and the
    workers stopped at once: each removes its unfinished run's temporary folder, and
    the parent does not wait for them to finish their runs."""
    pool = ProcessPoolExecutor(
        jobs, mp_context=get_context("spawn"), initializer=_worker_init, initargs=(os.getpid(),)
    )
    try:
        for result in pool.map(fn, args):
            done(result)
    except BaseException:
        workers = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for w in workers:
            with contextlib.suppress(OSError, ValueError):
                w.terminate()
        for w in workers:
            w.join(STOP_GRACE_S + 5)
        raise
    pool.shutdown(wait=True)


def plan_tasks(
    config: ExperimentConfig,
    todo: Sequence[tuple[RewardVariant, int]],
    workers: int,
    log: Callable[[str], None],
) -> list[tuple[list[tuple[RewardVariant, int]], bool]]:
    """The runs of ``todo`` as tasks ``(runs, batched)``: the DDPG runs of a batched
    learner in :func:`batches` for ``workers`` processes, first; every other run alone."""
    tasks = [([r], False) for r in todo if not uses_batched_learner(config, r[0])]
    batchable = [r for r in todo if uses_batched_learner(config, r[0])]
    if batchable:
        from rse.batched import ReplayBuffers

        env = make_env(config)
        per_agent = ReplayBuffers.bytes_per_agent(
            config.ddpg.buffer_size, env.observation_space.shape[0], env.action_space.shape[0]
        )
        env.close()
        by_budget: dict[int, list[tuple[RewardVariant, int]]] = {}
        for r in batchable:  # a batch's agents train for the same steps
            by_budget.setdefault(config.agent_steps_of(r[0].name), []).append(r)
        groups = [
            g
            for same in by_budget.values()
            for g in batches(same, workers, config.batch_agents, per_agent)
        ]
        log(f"  {len(batchable)} DDPG runs in {len(groups)} batches of {len(groups[0])} agents")
        tasks = [(g, True) for g in groups] + tasks
    return tasks
