"""``rse.imitate`` / ``python -m rse imitate``: from a user's demonstrations to a trained
agent on a task nobody here wrote (gymnasium's Pendulum-v1, a scripted swing-up)."""

from __future__ import annotations

import json
import warnings

import gymnasium as gym
import numpy as np
import pytest

import rse
from rse.demos import Demos
from rse.errors import RseInputError
from rse.experts import pendulum_swing_up
from rse.imitation import calibrated_scale
from rse.models import fit_state_model, load_state_model
from tests.test_cli import _one_error_line, run_cli


def _pendulum_demos(episodes: int = 10) -> Demos:
    env = gym.make("Pendulum-v1")
    states = []
    for seed in range(episodes):
        obs, _ = env.reset(seed=seed)
        episode, done = [obs.copy()], False
        while not done:
            obs, _, terminated, truncated, _ = env.step(pendulum_swing_up(obs))
            episode.append(obs.copy())
            done = terminated or truncated
        states.append(np.stack(episode))
    return Demos.from_trajectories(states, source="swing-up")


@pytest.fixture(scope="module")
def pendulum_demos() -> Demos:
    return _pendulum_demos()


def test_imitate_trains_evaluates_and_writes_one_folder(tmp_path, pendulum_demos):
    out = tmp_path / "run"
    result = rse.imitate(
        "Pendulum-v1",
        pendulum_demos,
        results=out,
        steps=300,
        evaluations=2,
        eval_episodes=2,
        log=lambda _: None,
    )
    stored = json.loads((out / "result.json").read_text())
    assert stored == json.loads(json.dumps(result))
    assert stored["steps"] == [0, 300]
    assert len(stored["env_return"]) == len(stored["estimated_return"]) == 2
    assert all(-2000 < r < 0 for r in stored["env_return"])  # Pendulum's own return
    assert all(-400 <= r <= 0 for r in stored["estimated_return"])  # tanh: 200 steps
    assert stored["agent"] == "stable-baselines3 TD3" and stored["held_out_episodes"] == 1
    check = stored["reward_check"]
    assert set(check) == {"expert", "random", "still", "expert_first"}
    # the held-out swing-up is predicted better than random torques and doing nothing
    assert check["expert"]["mean"] > max(check["random"]["mean"], check["still"]["mean"])
    assert stored["scale"] == pytest.approx(1 / stored["median_held_out_error"])
    assert load_state_model(out / "model.pt").kind == "ns"
    assert (out / "curve.png").stat().st_size > 10_000
    assert "wall_time_s" in json.loads((out / "provenance.json").read_text())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_the_calibration_rule_is_the_stated_one():
    errors = np.array([1.0, 2.0, 3.0, 100.0])  # median 2.5
    assert calibrated_scale("tanh", errors) == pytest.approx(1 / 2.5)
    assert calibrated_scale("gaussian", errors) == pytest.approx(1 / 2.5**2)
    with pytest.raises(RseInputError, match="give --scale"):
        calibrated_scale("relu", errors)
    with pytest.raises(RseInputError, match="exactly"):
        calibrated_scale("tanh", np.zeros(3))


def test_imitate_refuses_what_it_cannot_do(tmp_path, pendulum_demos):
    for kwargs, message in (
        ({"agent": "dqn"}, "dqn cannot act in a Box"),
        ({"agent": "ppo2"}, "unknown agent"),
        ({"model": "fm"}, "states alone"),
        ({"steps": 0}, "steps must be"),
        ({"psi": "bogus"}, "unknown psi"),
    ):
        with pytest.raises(RseInputError, match=message):
            rse.imitate("Pendulum-v1", pendulum_demos, results=tmp_path / "x", **kwargs)
    with pytest.raises(RseInputError, match=r"states have shape \(3,\), CartPole-v1's"):
        rse.imitate("CartPole-v1", pendulum_demos, results=tmp_path / "x")
    assert not (tmp_path / "x").exists()


class _DictEnv(gym.Env):
    observation_space = gym.spaces.Dict(
        {"pos": gym.spaces.Box(-1, 1, (2,)), "vel": gym.spaces.Box(-1, 1, (1,))}
    )
    action_space = gym.spaces.Box(-1, 1, (1,))


def test_dict_observations_get_an_error_naming_their_keys(tmp_path, pendulum_demos):
    gym.register("rse-test/DictObs-v0", entry_point=_DictEnv, max_episode_steps=5)
    try:
        with pytest.raises(RseInputError, match="keys pos, vel.*--flatten"):
            rse.imitate("rse-test/DictObs-v0", pendulum_demos, results=tmp_path / "x")
    finally:
        del gym.registry["rse-test/DictObs-v0"]


def test_the_cli_runs_it_and_bad_input_is_one_line(tmp_path, pendulum_demos):
    pendulum_demos.save(tmp_path / "d.npz")
    args = ["imitate", "Pendulum-v1", "--demos", str(tmp_path / "d.npz")]
    line = _one_error_line(run_cli(*args, "--results", str(tmp_path / "r"), "--agent", "dqn"))
    assert "dqn cannot act" in line
    line = _one_error_line(run_cli("imitate", "Nope-v9", "--demos", "x.npz", "--results", "r"))
    assert "Nope-v9" in line
    fit_state_model("ns", pendulum_demos, epochs=2, progress=False).save(tmp_path / "ns.pt")
    args += ["--model-file", str(tmp_path / "ns.pt"), "--steps", "200", "--evaluations", "2"]
    proc = run_cli(*args, "--results", str(tmp_path / "r"))
    assert proc.returncode == 0, proc.stderr
    result = json.loads((tmp_path / "r" / "result.json").read_text())
    assert result["steps"] == [0, 200] and result["model"].startswith("ns from ")


def test_a_terminating_env_warns_once_with_the_rewards_sign():
    """CartPole ends its episodes: a tanh reward (≤ 0) pays an agent for ending them."""
    rng = np.random.default_rng(0)
    demos = Demos.from_trajectories([rng.normal(size=(30, 4)) for _ in range(3)])
    model = fit_state_model("ns", demos, epochs=1, progress=False)
    env = rse.EstimatedRewardWrapper(gym.make("CartPole-v1"), rse.EstimatedReward(model))
    env.reset(seed=0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for _ in range(3):  # three episodes, one warning
            done = False
            while not done:
                _, _, terminated, truncated, _ = env.step(1)
                done = terminated or truncated
            env.reset()
    said = [str(w.message) for w in caught if "terminated an episode" in str(w.message)]
    assert len(said) == 1 and "ending episodes early" in said[0]
