"""A run resumed from a checkpoint is the run that was never stopped (rse.resume)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from stable_baselines3 import A2C
from stable_baselines3.common.env_util import make_vec_env

from rse.demos import Demos
from rse.evaluation import EpisodeCurveCallback
from rse.models import fit_state_model
from rse.resume import ActionLog, learn_resumable
from rse.rewards import EstimatedReward, VecEstimatedReward

TOTAL, EVERY, KILL_AT = 300, 60, 200


class Walk(gym.Env):
    """A walk on a line from a random start (drawn at every reset, automatic ones
    included, so a replay must restore the random state): ±0.1 per step, ends past ±1
    or after 15 steps; ``info["x"]`` is the distance from 0."""

    observation_space = spaces.Box(-2.0, 2.0, (2,), np.float32)
    action_space = spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x, self.t = float(self.np_random.uniform(-0.5, 0.5)), 0
        return self._obs(), {"x": abs(self.x)}

    def _obs(self):
        return np.array([self.x, self.t / 15], np.float32)

    def step(self, action):
        self.x += 0.1 if int(action) else -0.1
        self.t += 1
        return self._obs(), -abs(self.x), abs(self.x) > 1, self.t >= 15, {"x": abs(self.x)}


class Killed(EpisodeCurveCallback):
    """The curve callback of a process killed at ``KILL_AT`` steps."""

    def _on_step(self) -> bool:
        super()._on_step()
        if self.num_timesteps >= KILL_AT:
            raise KeyboardInterrupt("killed")
        return True


@pytest.fixture(scope="module")
def reward():
    rng = np.random.default_rng(0)
    demos = Demos.from_trajectories([rng.normal(size=(16, 2)).astype(np.float32)] * 2)
    return EstimatedReward(fit_state_model("ns", demos, progress=False, epochs=1), psi="tanh")


def _run(reward, path, curve_cls=EpisodeCurveCallback):
    venv = make_vec_env(Walk, n_envs=3, seed=0, wrapper_class=ActionLog)
    agent = A2C("MlpPolicy", VecEstimatedReward(venv, reward), n_steps=5, seed=0, device="cpu")
    curve = curve_cls("x", 30, progress=False)
    extras = learn_resumable(agent, TOTAL, curve, path, EVERY)
    return agent, curve, extras


def test_a_resumed_run_is_the_run_never_stopped(reward, tmp_path):
    whole, whole_curve, whole_extras = _run(reward, tmp_path / "whole")
    assert whole_extras == {}
    with pytest.raises(KeyboardInterrupt):
        _run(reward, tmp_path / "cut", Killed)
    assert (tmp_path / "cut").is_dir()  # a checkpoint at 180 steps
    resumed, curve, extras = _run(reward, tmp_path / "cut")
    assert resumed.num_timesteps == whole.num_timesteps == TOTAL
    for (k, a), b in zip(whole.policy.state_dict().items(), resumed.policy.state_dict().values()):
        assert torch.equal(a, b), k
    assert curve.rows == whole_curve.rows and len(curve.rows) == TOTAL // 30
    assert curve.episode_values == whole_curve.episode_values
    assert curve.episode_lengths == whole_curve.episode_lengths
    assert [(s["from_steps"], s["to_steps"]) for s in extras["segments"]] == [(0, 180), (180, 300)]
    assert extras["earlier_wall_time_s"] == extras["segments"][0]["wall_time_s"]


def test_a_replay_that_does_not_repeat_is_an_error(reward, tmp_path):
    with pytest.raises(KeyboardInterrupt):
        _run(reward, tmp_path / "cut", Killed)
    arrays = dict(np.load(tmp_path / "cut" / "arrays.npz"))
    arrays["last_obs"][1, 0] += 0.5  # env 1 left off elsewhere than its actions lead
    np.savez(tmp_path / "cut" / "arrays.npz", **arrays)
    with pytest.raises(RuntimeError, match="env 1's replay"):
        _run(reward, tmp_path / "cut")


def test_a_failed_save_keeps_the_previous_checkpoint(reward, tmp_path, monkeypatch):
    """A checkpoint is replaced whole or not at all."""
    import rse.resume

    with pytest.raises(KeyboardInterrupt):
        _run(reward, tmp_path / "cut", Killed)
    before = (tmp_path / "cut" / "state.json").read_text()

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(rse.resume.np, "savez_compressed", broken)
    with pytest.raises(OSError, match="disk full"):
        _run(reward, tmp_path / "cut")
    assert (tmp_path / "cut" / "state.json").read_text() == before
    assert [p.name for p in tmp_path.iterdir()] == ["cut"]  # no temporary folder left


def test_a_kill_between_the_two_renames_resumes_from_the_previous_checkpoint(reward, tmp_path):
    with pytest.raises(KeyboardInterrupt):
        _run(reward, tmp_path / "cut", Killed)
    (tmp_path / "cut").rename(tmp_path / ".cut.old")  # moved aside, its successor not in yet
    (tmp_path / ".cut.x1y2").mkdir()  # a successor being written when the kill came
    _, _, extras = _run(reward, tmp_path / "cut")
    assert extras["segments"][0]["to_steps"] == 180
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cut"]
