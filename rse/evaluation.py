"""Evaluating a policy on the task's own measure, and the callbacks that record a
training run's curve."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from tqdm.auto import tqdm

Policy = Callable[[np.ndarray], np.ndarray]

#: how :func:`evaluate` makes one number of an episode's per-step measure
REDUCE: dict[str, Callable[[list[float]], float]] = {
    "mean": lambda v: float(np.mean(v)),
    "last": lambda v: float(v[-1]),
    "max": lambda v: float(np.max(v)),
}


def evaluate(
    env: gym.Env,
    policy: Policy,
    seeds: Sequence[int],
    info_key: str = "distance",
    reduce: str = "mean",
) -> np.ndarray:
    """Run one episode per seed with a deterministic policy.

    Args:
        env: an environment with its own reward (not an estimated one).
        policy: maps an observation ``(*obs_shape,)`` to an action; a scripted expert
            with ``uses_info`` maps ``[info]`` to ``[action]`` instead.
        seeds: reset seeds, the same for every agent compared.
        info_key: the per-step ``info`` value that measures the task.
        reduce: ``"mean"`` over the episode's steps (a distance), its ``"last"`` value
            (a running count, such as pipes passed) or its ``"max"`` (the farthest x).

    Returns:
        ``(len(seeds),)``: the per-episode measure.
    """
    if reduce not in REDUCE:
        raise ValueError(f"reduce must be one of {', '.join(REDUCE)}, got {reduce!r}")
    out = np.empty(len(seeds))
    for k, seed in enumerate(seeds):
        obs, info = env.reset(seed=int(seed))
        if hasattr(policy, "reset"):  # a stateful scripted policy starts a new episode
            policy.reset(1)
        values, done = [], False
        uses_info = getattr(policy, "uses_info", False)
        while not done:
            action = policy([info])[0] if uses_info else policy(obs)
            obs, _, terminated, truncated, info = env.step(action)
            values.append(info[info_key])
            done = terminated or truncated
        out[k] = REDUCE[reduce](values)
    return out


def play_transitions(
    env: gym.Env, policy: Policy, steps: int, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """One episode of ``policy`` (observation → action) from ``env.reset(seed=seed)``, at
    most ``steps`` steps: its states ``s_t`` and ``s_{t+1}``, ``(T, *obs_shape)`` each,
    copied (an env may hand out a buffer it reuses), what a state model's error is read
    on (:meth:`rse.models.StateModel.prediction_error` of ``(s_t[:, None], None,
    s_{t+1})``)."""
    obs, _ = env.reset(seed=seed)
    before, after = [], []
    for _ in range(steps):
        nxt, _, terminated, truncated, _ = env.step(policy(obs))
        before.append(np.array(obs, copy=True))
        after.append(np.array(nxt, copy=True))
        obs = nxt
        if terminated or truncated:
            break
    return np.stack(before), np.stack(after)


def sb3_policy(model) -> Policy:
    """The deterministic policy of an SB3 model as a plain function."""
    return lambda obs: model.predict(obs, deterministic=True)[0]


class EvalCurveCallback(BaseCallback):
    """Evaluate every ``every_episodes`` training episodes and/or every ``every_steps``
    environment steps (``None``: not on that schedule), and before training.

    Appends rows ``(episode, timesteps, value)`` to :attr:`rows` where ``value`` is the
    output of ``evaluate_fn(policy)`` (e.g. a normalized score).
    """

    def __init__(
        self,
        evaluate_fn: Callable[[Policy], float],
        every_episodes: int | None,
        progress: bool,
        every_steps: int | None = None,
    ) -> None:
        super().__init__()
        self.evaluate_fn = evaluate_fn
        self.every_episodes = every_episodes
        self.every_steps = every_steps
        self.episodes = 0
        self.rows: list[tuple[int, int, float]] = []
        self._bar = None
        self._progress = progress

    def _record(self) -> None:
        value = float(self.evaluate_fn(sb3_policy(self.model)))
        self.rows.append((self.episodes, self.num_timesteps, value))
        if self._bar is not None:
            self._bar.set_postfix(episode=self.episodes, evaluation=f"{value:.4g}")

    def _on_training_start(self) -> None:
        total = self.locals.get("total_timesteps")
        self._bar = tqdm(total=total, desc="train", disable=not self._progress, leave=False)
        self._record()

    def _on_step(self) -> bool:
        if self._bar is not None:
            self._bar.update(self.training_env.num_envs)
        finished = int(np.sum(self.locals["dones"]))
        for _ in range(finished):
            self.episodes += 1
            if self.every_episodes and self.episodes % self.every_episodes == 0:
                self._record()
        if self.every_steps is not None and self.num_timesteps % self.every_steps == 0:
            self._record()
        return True

    def _on_training_end(self) -> None:
        if self._bar is not None:
            self._bar.close()


class EpisodeCurveCallback(BaseCallback):
    """The task's measure on the training episodes themselves, as A3C curves are drawn
    (paper Fig. 7): each finished episode's largest ``info[key]`` (Mario's x position)
    is kept, and every ``every_steps`` environment steps a row ``(episodes, timesteps,
    value)`` is appended to :attr:`rows`, ``value`` the mean over the episodes that
    ended since the previous row (if none did, over the episodes still running, at
    their largest value so far).

    Attributes:
        episode_values: ``(n_episodes,)`` the measure of every finished episode.
        episode_timesteps: ``(n_episodes,)`` the step count (all envs) when each ended.
        episode_lengths: ``(n_episodes,)`` each episode's own steps.
    """

    def __init__(self, key: str, every_steps: int, progress: bool) -> None:
        super().__init__()
        self.key, self.every_steps = key, every_steps
        self.rows: list[tuple[int, int, float]] = []
        self.episode_values: list[float] = []
        self.episode_timesteps: list[int] = []
        self.episode_lengths: list[int] = []
        self._progress, self._bar, self._since = progress, None, 0
        self._running, self._steps = np.empty(0), np.empty(0, dtype=int)
        #: the running episodes' ``(largest value, steps)`` of a checkpoint to resume from
        #: (:func:`rse.resume.load_checkpoint`), else ``None``
        self.resume_from: tuple[np.ndarray, np.ndarray] | None = None

    def _on_training_start(self) -> None:
        if self.resume_from is not None:
            self._running, self._steps = (np.array(a) for a in self.resume_from)
        else:
            self._running = np.full(self.training_env.num_envs, -np.inf)
            self._steps = np.zeros(self.training_env.num_envs, dtype=int)
        total = self.locals.get("total_timesteps")
        self._bar = tqdm(
            total=total,
            initial=self.num_timesteps,
            desc="train",
            disable=not self._progress,
            leave=False,
        )

    def _on_step(self) -> bool:
        for i, (info, done) in enumerate(zip(self.locals["infos"], self.locals["dones"])):
            self._running[i] = max(self._running[i], float(info[self.key]))
            self._steps[i] += 1
            if done:
                self.episode_values.append(float(self._running[i]))
                self.episode_timesteps.append(int(self.num_timesteps))
                self.episode_lengths.append(int(self._steps[i]))
                self._running[i], self._steps[i] = -np.inf, 0
        if self._bar is not None:
            self._bar.update(self.training_env.num_envs)
        if self.num_timesteps % self.every_steps == 0:
            self._record()
        return True

    def _record(self) -> None:
        ended = self.episode_values[self._since :]
        running = self._running[np.isfinite(self._running)]
        value = float(np.mean(ended)) if ended else float(np.mean(running))
        self._since = len(self.episode_values)
        self.rows.append((len(self.episode_values), int(self.num_timesteps), value))
        if self._bar is not None:
            self._bar.set_postfix(episodes=len(self.episode_values), value=f"{value:.4g}")

    def _on_training_end(self) -> None:
        if self._bar is not None:
            self._bar.close()
