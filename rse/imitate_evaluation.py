"""How ``rse imitate`` evaluates an agent: on the env's own reward (and the learned
one) over the run's evaluation episodes (:func:`evaluation_seeds`), at the due env
steps of its training (:class:`DueEvaluations`), as ``result.json``'s curve
(:func:`curve`)."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

#: the first reset seed of ``rse imitate``'s evaluation episodes (:func:`evaluation_seeds`)
EVAL_SEED = 1_000


def evaluation_seeds(seed: int, episodes: int) -> list[int]:
    """The reset seeds of training seed ``seed``'s evaluation episodes: ``episodes``
    consecutive ones from ``EVAL_SEED + seed · episodes`` (seed 0: 1000 … 1004, seed 1:
    1005 … 1009 at 5 episodes), so that no two training seeds at the same
    ``eval_episodes`` play an evaluation episode alike, and seed 0's are those of
    before (``1000 + seed …``, where neighbouring seeds shared all but one).

    :param seed: the training seed (``rse imitate --seed``), ≥ 0.
    :param episodes: episodes per evaluation (``--eval-episodes``), ≥ 1.
    :returns: ``episodes`` reset seeds, the same at every evaluation of the run.
    """
    first = EVAL_SEED + seed * episodes
    return list(range(first, first + episodes))


@dataclass(frozen=True)
class Evaluation:
    """One evaluation of a policy on the run's evaluation episodes (:func:`policy_returns`)."""

    #: the mean return on the env's own reward
    env_return: float
    #: the mean return on the learned reward (``None`` where there is none)
    estimated_return: float | None
    #: the mean number of steps of an episode
    mean_episode_length: float
    #: how many of the episodes the env terminated (rather than truncated at its limit)
    terminated_episodes: int


def policy_returns(
    act: Callable[[np.ndarray], np.ndarray],
    env: gym.Env,
    seeds: list[int],
    score: Callable[[np.ndarray, np.ndarray], float] | None = None,
) -> Evaluation:
    """The policy ``act`` on one episode per reset seed: its mean return on the env's own
    reward and on the learned one (``env`` is an :class:`rse.rewards.EstimatedRewardWrapper`, its
    reward the estimated one and ``info["env_reward"]`` the env's, or, with ``score`` (a
    transition's learned reward), the env itself; ``None`` where there is neither), the
    episodes' mean length and how many ended by termination."""
    env_total, learned_total, lengths, terminations = [], [], [], 0
    for seed in seeds:
        obs, _ = env.reset(seed=int(seed))
        done, r_env, r_learned, length = False, 0.0, 0.0, 0
        while not done:
            nxt, reward, terminated, truncated, info = env.step(act(obs))
            r_env += float(info.get("env_reward", reward))
            r_learned += float(reward) if score is None else score(obs, nxt)
            obs, done, length = nxt, terminated or truncated, length + 1
        env_total.append(r_env)
        learned_total.append(r_learned)
        lengths.append(length)
        terminations += bool(terminated)
    learned = None if score is None and "env_reward" not in info else float(np.mean(learned_total))
    return Evaluation(float(np.mean(env_total)), learned, float(np.mean(lengths)), terminations)


def curve(rows: Sequence[tuple[int, Evaluation]]) -> dict[str, list]:
    """``result.json``'s curve: per evaluation its step, the env's and the learned
    reward's mean return, the episodes' mean length and how many terminated."""
    return {
        "steps": [steps for steps, _ in rows],
        "env_return": [e.env_return for _, e in rows],
        "estimated_return": [e.estimated_return for _, e in rows],
        "mean_episode_length": [e.mean_episode_length for _, e in rows],
        "terminated_episodes": [e.terminated_episodes for _, e in rows],
    }


def _ends(e: Evaluation, episodes: int) -> str:
    return (
        f"episodes of {e.mean_episode_length:.4g} steps on average, "
        f"{e.terminated_episodes} of {episodes} terminated"
    )


class DueEvaluations:
    """The agent's evaluations at the due env steps (the first before training), and
    with ``tensorboard``, the env's and the estimated reward per step through
    stable-baselines3's logger (``reward/env``, ``reward/estimated``, ``eval/env_return``)."""

    def __init__(self, env, seeds, due, score=None, log=None) -> None:
        self.env, self.seeds, self.due, self.score = env, seeds, due, score
        self.rows: list[tuple[int, Evaluation]] = []
        self.log, self.start = log, time.perf_counter()

    def callback(self):
        from stable_baselines3.common.callbacks import BaseCallback

        outer = self

        class Evaluate(BaseCallback):
            def _on_training_start(self) -> None:
                outer._evaluate(self, 0)

            def _on_step(self) -> bool:
                for info in self.locals.get("infos", []):
                    for key, tag in (("env_reward", "env"), ("estimated_reward", "estimated")):
                        if key in info:
                            self.logger.record_mean(f"reward/{tag}", info[key])
                # the last one after training (:meth:`final`): of the agent as saved,
                # after the updates that follow the last env step
                if self.num_timesteps in outer.due[1:-1]:
                    outer._evaluate(self, self.num_timesteps)
                return True

        return Evaluate()

    def final(self, learner) -> None:
        """The last due evaluation, of ``learner`` (stable-baselines3's) as training left
        it: the agent that is saved."""
        if len(self.due) > 1:
            steps = self.due[-1]
            row = self.evaluate(lambda obs: learner.predict(obs, deterministic=True)[0], steps)
            learner.logger.record("eval/env_return", row.env_return)
            learner.logger.dump(steps)

    def _evaluate(self, cb, steps: int) -> None:
        def act(obs: np.ndarray) -> np.ndarray:
            return cb.model.predict(obs, deterministic=True)[0]

        row = self.evaluate(act, steps)
        cb.logger.record("eval/env_return", row.env_return)
        cb.logger.dump(steps)  # each evaluation at its own step, not at the next log

    def evaluate(self, act: Callable[[np.ndarray], np.ndarray], steps: int) -> Evaluation:
        """One evaluation of the policy ``act`` after ``steps`` env steps, kept in
        :attr:`rows` as ``(steps, evaluation)``."""
        row = policy_returns(act, self.env, self.seeds, self.score)
        self.rows.append((steps, row))
        if self.log is not None:  # one line per evaluation: a long run is not silent
            learned = (
                ""
                if row.estimated_return is None
                else f", learned reward's return {row.estimated_return:.4g}"
            )
            self.log(
                f"evaluation {len(self.rows)}/{len(self.due)} at step {steps:,}: the env's "
                f"return {row.env_return:.4g}{learned}; {_ends(row, len(self.seeds))} "
                f"({time.perf_counter() - self.start:,.0f} s)"
            )
        return row
