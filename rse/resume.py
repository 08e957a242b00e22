"""Checkpoints of an on-policy run (A2C on Mario), so that a run longer than a session
resumes where it stopped rather than from step 0.

An A2C run's state between two rollouts is the agent's (policy and optimizer weights,
the random states of torch, numpy and Python, the step counters, the last
observations), the reward wrapper's history windows, the curve callback's episodes so
far, and each environment's emulator in mid-episode. The emulator cannot be saved, so
each env records how its episode began (the seed, or the random state an automatic
reset drew from) and the actions taken since (:class:`ActionLog`); resuming replays
them in fresh envs and checks that every env arrives at the observation the agent last
saw (an emulator that does not repeat is an error, not a silently different run). On
one machine a resumed run is the uninterrupted run, bitwise (tested).

A checkpoint is a folder written whole or not at all (a temporary folder renamed into
place): ``state.pt`` (tensors, loaded ``weights_only``), ``arrays.npz`` and
``state.json``. Nothing in it is pickled.
"""

from __future__ import annotations

import json
import os
import random
import shutil
import tempfile
import time
from collections import deque
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.vec_env import VecEnv

from rse.atomic_write import save_torch
from rse.evaluation import EpisodeCurveCallback
from rse.rewards import VecEstimatedReward
from rse.store import cpu_description, process_commit
from rse.store_layout import CHECKPOINT_STATE_FILE

STATE_FILE, ARRAYS_FILE, JSON_FILE = "state.pt", "arrays.npz", CHECKPOINT_STATE_FILE


class ActionLog(gym.Wrapper):
    """Records how the current episode began and the actions since, and replays them
    (the outermost wrapper of each training env: every wrapper inside is restored by
    the replay). Observations, rewards and infos pass through unchanged."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self._log: dict[str, Any] = {"seed": None, "rng": None, "actions": []}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        rng = None if seed is not None else self.unwrapped.np_random.bit_generator.state
        self._log = {"seed": seed, "rng": rng, "actions": []}
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        self._log["actions"].append(np.asarray(action).tolist())
        return self.env.step(action)

    def action_log(self) -> dict[str, Any]:
        """The episode so far: ``{"seed", "rng", "actions"}`` (JSON-serializable)."""
        return json.loads(json.dumps(self._log))

    def replay(self, log: dict[str, Any] | None = None) -> np.ndarray:
        """Start the episode as ``log`` says and take its actions; the observation.
        Without ``log``, the one set as the attribute ``replay_log`` (a VecEnv's
        ``set_attr`` per env, then one ``env_method`` call: a SubprocVecEnv's envs replay
        in parallel)."""
        if log is None:
            log = self.__dict__.pop("replay_log")
        if log["seed"] is not None:
            obs, _ = self.reset(seed=log["seed"])
        else:
            self.unwrapped.np_random.bit_generator.state = log["rng"]
            obs, _ = self.reset()
        for action in log["actions"]:
            obs = self.step(np.asarray(action))[0]
        return obs


def _numpy_global_state() -> list[Any]:
    name, keys, pos, has_gauss, cached = np.random.get_state()  # noqa: NPY002 - SB3's
    return [name, keys.tolist(), int(pos), int(has_gauss), float(cached)]


def _previous(path: Path) -> Path:
    """Where a checkpoint is moved while its successor is renamed into place."""
    return path.with_name(f".{path.name}.old")


def _reward_wrapper(env: VecEnv) -> VecEstimatedReward | None:
    while hasattr(env, "venv"):
        if isinstance(env, VecEstimatedReward):
            return env
        env = env.venv
    return None


def save_checkpoint(
    path: str | os.PathLike,
    agent: OnPolicyAlgorithm,
    curve: EpisodeCurveCallback,
    segments: list[dict[str, Any]],
) -> None:
    """Write the run's state at a rollout boundary to ``path`` (replacing an older
    checkpoint there whole). ``segments``: the run's stretches so far, each
    ``{"from_steps", "to_steps", "wall_time_s", "git_commit", "cpu"}``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    env = agent.get_env()
    reward = _reward_wrapper(env)
    old = _previous(path)
    for stale in path.parent.glob(f".{path.name}.*"):  # a save killed mid-way
        if stale != old:
            shutil.rmtree(stale, ignore_errors=True)
    tmp = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}."))
    try:
        save_torch(
            {
                "policy": agent.policy.state_dict(),
                "optimizer": agent.policy.optimizer.state_dict(),
                "torch_rng": torch.get_rng_state(),
            },
            tmp / STATE_FILE,
        )
        arrays = {
            "last_obs": np.asarray(agent._last_obs),
            "last_episode_starts": np.asarray(agent._last_episode_starts),
            "curve_running": curve._running,
            "curve_steps": curve._steps,
        }
        if reward is not None:
            arrays["reward_history"] = reward._history.buf
        np.savez_compressed(tmp / ARRAYS_FILE, **arrays)
        state = {
            "num_timesteps": agent.num_timesteps,
            "n_updates": agent._n_updates,
            "episode_num": agent._episode_num,
            "ep_info_buffer": list(agent.ep_info_buffer or ()),
            "ep_success_buffer": list(agent.ep_success_buffer or ()),
            "curve": {
                "rows": curve.rows,
                "episode_values": curve.episode_values,
                "episode_timesteps": curve.episode_timesteps,
                "episode_lengths": curve.episode_lengths,
                "since": curve._since,
            },
            "envs": env.env_method("action_log"),
            # SB3 draws the rollout's sample order from numpy's global generator
            "numpy_rng": _numpy_global_state(),
            "python_rng": random.getstate(),
            "segments": segments,
        }
        (tmp / JSON_FILE).write_text(json.dumps(state))
        if path.exists():
            os.rename(path, old)
        os.rename(tmp, path)
        shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def load_checkpoint(
    path: str | os.PathLike, agent: OnPolicyAlgorithm, curve: EpisodeCurveCallback
) -> list[dict[str, Any]]:
    """Bring a freshly built agent, its envs (never reset) and its curve callback to the
    checkpoint at ``path``. Returns the run's segments before it.

    Raises:
        RuntimeError: an env's replay does not arrive at the checkpoint's observation.
    """
    path = Path(path)
    saved = torch.load(path / STATE_FILE, weights_only=True)
    with np.load(path / ARRAYS_FILE) as f:
        arrays = {k: f[k] for k in f.files}
    state = json.loads((path / JSON_FILE).read_text())
    agent.policy.load_state_dict(saved["policy"])
    agent.policy.optimizer.load_state_dict(saved["optimizer"])
    torch.set_rng_state(saved["torch_rng"])
    np.random.set_state(tuple(state["numpy_rng"]))  # noqa: NPY002 - SB3 draws from it
    version, internal, gauss = state["python_rng"]
    random.setstate((version, tuple(internal), gauss))
    env = agent.get_env()
    for i, log in enumerate(state["envs"]):
        env.set_attr("replay_log", log, indices=[i])
    for i, (log, obs) in enumerate(zip(state["envs"], env.env_method("replay"))):
        if not np.array_equal(obs, arrays["last_obs"][i]):
            raise RuntimeError(
                f"{path}: env {i}'s replay of its {len(log['actions'])} actions does not reach "
                "the checkpoint's observation (the environment does not repeat)"
            )
    reward = _reward_wrapper(env)
    if reward is not None:
        reward._history.buf = arrays["reward_history"]
    agent._last_obs = arrays["last_obs"]
    agent._last_episode_starts = arrays["last_episode_starts"]
    agent.num_timesteps = state["num_timesteps"]
    agent._n_updates = state["n_updates"]
    agent._episode_num = state["episode_num"]
    agent.ep_info_buffer = deque(state["ep_info_buffer"], maxlen=agent._stats_window_size)
    agent.ep_success_buffer = deque(state["ep_success_buffer"], maxlen=agent._stats_window_size)
    c = state["curve"]
    curve.rows = [tuple(r) for r in c["rows"]]
    curve.episode_values = c["episode_values"]
    curve.episode_timesteps = c["episode_timesteps"]
    curve.episode_lengths = c["episode_lengths"]
    curve._since = c["since"]
    curve.resume_from = (arrays["curve_running"], arrays["curve_steps"])
    return state["segments"]


class Checkpoints(BaseCallback):
    """Save a checkpoint at the first rollout boundary after every ``every_steps``
    steps of this segment (never at its start)."""

    def __init__(
        self,
        path: str | os.PathLike,
        every_steps: int,
        curve: EpisodeCurveCallback,
        earlier: list[dict[str, Any]],
    ) -> None:
        super().__init__()
        self.path, self.every_steps, self.curve = Path(path), every_steps, curve
        self.earlier = earlier
        self._start_time, self._start_steps, self._last = time.time(), 0, 0

    def _on_training_start(self) -> None:
        self._start_time = time.time()
        self._start_steps = self._last = self.num_timesteps

    def segments(self) -> list[dict[str, Any]]:
        """The earlier segments and this one up to now."""
        return [
            *self.earlier,
            {
                "from_steps": self._start_steps,
                "to_steps": self.num_timesteps,
                "wall_time_s": round(time.time() - self._start_time, 2),
                "git_commit": process_commit(),
                "cpu": cpu_description(),
            },
        ]

    def _on_rollout_start(self) -> None:
        if self.num_timesteps - self._last >= self.every_steps:
            save_checkpoint(self.path, self.model, self.curve, self.segments())
            self._last = self.num_timesteps

    def _on_step(self) -> bool:
        return True


def learn_resumable(
    agent: OnPolicyAlgorithm,
    total_steps: int,
    curve: EpisodeCurveCallback,
    path: str | os.PathLike,
    every_steps: int,
) -> dict[str, Any]:
    """``agent.learn`` to ``total_steps`` with ``curve``, from the checkpoint at ``path``
    if there is one, saving one every ``every_steps`` steps. The agent's envs must be
    wrapped in :class:`ActionLog` (outermost) and not yet reset.

    Returns:
        What the run's result adds: ``{}`` for a run that never resumed, else
        ``{"segments": [...], "earlier_wall_time_s": s}`` (the wall time of the segments
        before this process, which :meth:`rse.store.ResultsStore.writing` adds to the
        provenance's).
    """
    path = Path(path)
    if not path.is_dir() and _previous(path).is_dir():  # killed between the two renames
        os.rename(_previous(path), path)
    earlier = load_checkpoint(path, agent, curve) if path.is_dir() else []
    saver = Checkpoints(path, every_steps, curve, earlier)
    agent.learn(
        total_steps - agent.num_timesteps,
        callback=CallbackList([curve, saver]),
        reset_num_timesteps=not earlier,
    )
    if not earlier:
        return {}
    return {
        "segments": saver.segments(),
        "earlier_wall_time_s": round(sum(s["wall_time_s"] for s in earlier), 2),
    }
