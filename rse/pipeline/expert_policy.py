"""The experts (one class per ``config.expert_kind``, in :data:`EXPERTS`): how each
is made or loaded and stored with the score references, what its demonstrations are, and
what the reward check rolls out as its held-out episodes. A new kind of expert is one
class here."""

from __future__ import annotations

import dataclasses
import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.env_util import make_vec_env

from rse.agents import make_ddpg
from rse.atomic_write import save_torch
from rse.configs import ExperimentConfig
from rse.demos import Demos
from rse.errors import RseInputError
from rse.evaluation import EvalCurveCallback, sb3_policy
from rse.pipeline.context import make_env, policy_measure, random_measure, rollout, score_references
from rse.pipeline.training import learner_name, train_ddpg_agents
from rse.store import ResultsStore
from rse.store_layout import ACTOR_FILE, EXPERT, ScoreReferences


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


VIDEO_EXPERT = "rule-based runner (rse.scripted_experts.MarioRunner), recorded to mp4"


def record_runner(seed: int, path: str | os.PathLike) -> dict:
    """Record one game of :class:`rse.scripted_experts.MarioRunner` to an mp4; its last frame's
    ``frames``, ``x_pos``, ``flag_get`` and ``score``."""
    from rse.scripted_experts import MarioRunner, play_mario

    return play_mario(MarioRunner(seed), video=str(path))


@dataclasses.dataclass(frozen=True)
class ExpertHandle:
    """The experiment's expert as :func:`ensure_expert` gives it.

    :param policy: what the expert's kind acts with, what :meth:`Expert.demonstrations`
        and :meth:`Expert.check_policy` take: a trained actor ``(…, obs) → (…, act)``
        (``ddpg``), a scripted policy (``scripted``), or for a video expert (Mario's
        runner) the paths of its recorded games.
    :param result: the expert's stored result (``store.result(EXPERT)``): its score
        references (the normalized score's 0 and 1) and what its kind records.
    """

    policy: Any
    result: dict[str, Any]


class Expert:
    """One kind of expert (``config.expert_kind``). Subclasses say how it is made (or
    loaded) and stored, and may change what its demonstrations and its held-out episodes
    for the reward check are; the defaults roll the expert's policy out in the
    experiment's env."""

    #: the ``expert_kind`` it serves
    kind: str = ""

    def ensure(self, config: ExperimentConfig, store: ResultsStore, progress: bool) -> ExpertHandle:
        """Make the expert unless the store has it, with the references of the
        normalized score (the measure of a random policy, score 0, and of the expert,
        score 1). Returns an :class:`ExpertHandle`, its policy what :meth:`demonstrations`
        and :meth:`check_policy` take."""
        raise NotImplementedError

    def demonstrations(self, config: ExperimentConfig, expert: Any, progress: bool) -> Demos:
        """τ^2k made anew: ``demo_episodes`` episodes from seed ``demo_seed`` on."""
        seeds = range(config.demo_seed, config.demo_seed + config.demo_episodes)
        return rollout(config, expert, seeds, progress=progress)

    def check_policy(self, config: ExperimentConfig, expert: Any, first_seed: int) -> Any:
        """The policy whose held-out episodes (from ``first_seed`` on) the reward check
        rolls out."""
        return expert

    def held_out(
        self,
        config: ExperimentConfig,
        store: ResultsStore,
        policy: Any,
        seeds: list[int],
        folder: Path,
    ) -> tuple[Demos, list[int]]:
        """The expert's held-out episodes for the reward check and their seeds."""
        return rollout(config, policy, seeds, progress=False), seeds


class TrainedExpert(Expert):
    """DDPG trained on the dense reward for ``expert_episodes`` episodes (the batched
    learner or SB3's, as the config's ``learner``); its deterministic actor is stored."""

    kind = "ddpg"

    def ensure(self, config: ExperimentConfig, store: ResultsStore, progress: bool) -> ExpertHandle:
        name = EXPERT
        if not store.is_done(name):
            torch.set_num_threads(1)
            with store.writing(name) as tmp:
                eval_env = make_env(config)
                total = config.expert_episodes * config.episode_steps
                if config.learner == "batched":
                    agent, (rows,) = train_ddpg_agents(
                        config, store, [(None, config.expert_seed)], total, progress
                    )
                    save_torch(agent.actor_state_dict(0), tmp / ACTOR_FILE)
                    policy = lambda obs: agent.predict(np.asarray(obs)[None])[0]  # noqa: E731
                else:
                    env = make_vec_env(lambda: make_env(config), n_envs=1, seed=config.expert_seed)
                    model = make_ddpg(env, config.ddpg, seed=config.expert_seed)
                    cb = EvalCurveCallback(
                        lambda pol: policy_measure(config, eval_env, pol),
                        **config.eval_every,
                        progress=progress,
                    )
                    model.learn(total, callback=cb)
                    save_torch(model.policy.actor.state_dict(), tmp / ACTOR_FILE)
                    rows, policy = cb.rows, sb3_policy(model)
                curve = {
                    "episode": [r[0] for r in rows],
                    "timesteps": [r[1] for r in rows],
                    config.measure: [r[2] for r in rows],
                }
                refs = score_references(config, eval_env, policy)
                store.finish(tmp, {"curve": curve, "learner": learner_name(config), **refs})
        return ExpertHandle(_load_actor(config, store.path(name) / ACTOR_FILE), store.result(name))


class ScriptedExpert(Expert):
    """The policy of ``config.scripted_expert(seed)`` (the mover's guide, Flappy Bird's
    planner): nothing to train, only the score references to store."""

    kind = "scripted"

    def ensure(self, config: ExperimentConfig, store: ResultsStore, progress: bool) -> ExpertHandle:
        if not store.is_done(EXPERT):
            with store.writing(EXPERT) as tmp:
                expert = config.scripted_expert(seed=config.eval_seed)
                refs = score_references(config, make_env(config), expert)
                store.finish(tmp, {"kind": config.expert_description, **refs})
        return ExpertHandle(config.scripted_expert(seed=config.demo_seed), store.result(EXPERT))

    def demonstrations(self, config: ExperimentConfig, expert: Any, progress: bool) -> Demos:
        """τ^2k made anew by a fresh policy (the planner draws from its own generator:
        ``expert`` may have drawn already, and the same demonstrations must come out
        every time, as :func:`rse.pipeline.ensure_demos` checks)."""
        fresh = config.scripted_expert(seed=config.demo_seed)
        return super().demonstrations(config, fresh, progress)

    def check_policy(self, config: ExperimentConfig, expert: Any, first_seed: int) -> Any:
        # a fresh one: its draws do not depend on whether demos were made just now
        return config.scripted_expert(seed=first_seed)


class VideoExpert(Expert):
    """§4.4's gameplay videos: the rule-based runner plays 1-1 from seed ``demo_seed``
    on, and the first ``demo_episodes`` games that clear the stage are kept as mp4
    files, as the paper's videos were all of cleared games. The videos are not
    committed: missing ones are recorded again from their seeds (the game and the
    runner are deterministic) and the demonstrations' checksum checks them. The expert
    is the list of video paths; the result's ``expert_x_pos`` is the videos' mean
    farthest x, ``random_x_pos`` a random policy's."""

    kind = "video"

    def ensure(self, config: ExperimentConfig, store: ResultsStore, progress: bool) -> ExpertHandle:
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
                        **ScoreReferences(
                            m,
                            random_measure(config, make_env(config)),
                            float(np.mean([g[m] for g in games])),
                        ).as_result(),
                    },
                )
        result = store.result(EXPERT)
        paths = [store.path(EXPERT) / "videos" / f"runner-{s}.mp4" for s in result["seeds"]]
        for seed, path in zip(result["seeds"], paths):
            if not path.is_file():
                record_runner(seed, path)
        return ExpertHandle(paths, result)

    def demonstrations(self, config: ExperimentConfig, expert: Any, progress: bool) -> Demos:
        from rse.video import demos_from_videos

        return demos_from_videos(expert, frame_skip=config.video_frame_skip)

    def held_out(
        self,
        config: ExperimentConfig,
        store: ResultsStore,
        policy: Any,
        seeds: list[int],
        folder: Path,
    ) -> tuple[Demos, list[int]]:
        """The runner's next cleared games after the demonstrations', read from their
        videos at the agent's frame spacing (what the agent's reward reads); the seeds
        are the runner's."""
        from rse.envs.mario import FRAME_SKIP
        from rse.video import demos_from_videos

        videos, seeds = held_out_games(config, store.result(EXPERT), len(seeds), folder / "videos")
        demos = demos_from_videos(videos, frame_skip=FRAME_SKIP)
        shutil.rmtree(folder / "videos")
        return demos, seeds


#: ``expert_kind`` → its :class:`Expert`
EXPERTS: dict[str, Expert] = {e.kind: e for e in (TrainedExpert(), ScriptedExpert(), VideoExpert())}


def expert_for(config: ExperimentConfig) -> Expert:
    """The :class:`Expert` of a config's ``expert_kind``."""
    if config.expert_kind not in EXPERTS:
        raise RseInputError(
            f"{config.experiment}: unknown expert_kind {config.expert_kind!r}; known: "
            f"{', '.join(EXPERTS)}"
        )
    return EXPERTS[config.expert_kind]


def ensure_expert(
    config: ExperimentConfig, store: ResultsStore, progress: bool = True
) -> ExpertHandle:
    """The experiment's expert, made unless the store has it (:meth:`Expert.ensure`):
    its :class:`ExpertHandle`, ``.policy`` a policy (a trained actor ``(…, obs) → (…,
    act)``, a scripted policy) or a list of videos, ``.result`` its stored result."""
    return expert_for(config).ensure(config, store, progress)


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
