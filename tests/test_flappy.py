"""Flappy Bird (§4.3): the game's rules, the planner expert, the position model and the
reward that compares positions."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from rse import EstimatedReward, EstimatedRewardWrapper
from rse.demos import Demos
from rse.envs import flappy
from rse.models import fit_state_model, load_state_model
from rse.scripted_experts import FlappyPlanner
from tests.test_models_rewards import permutation_p_value


def _env(steps: int = 400):
    return gym.make("rse/FlappyBird-v0", max_episode_steps=steps)


def test_flap_gravity_and_fall_speed_follow_lau():
    y, vy = flappy.advance_bird(200, 0, flap=True)
    assert (y, vy) == (191, flappy.FLAP_SPEED) == (191, -9)  # a flap: up 9 px at once
    speeds = []
    for _ in range(25):
        y, vy = flappy.advance_bird(y, vy, flap=False)
        speeds.append(vy)
    assert speeds[:3] == [-8, -7, -6]  # gravity 1 per frame
    assert max(speeds) == flappy.MAX_FALL_SPEED == 10
    assert flappy.advance_bird(0, -9, flap=True)[0] == 0  # the top of the screen holds
    ground = int(flappy.BASE_Y - flappy.BIRD_HEIGHT)
    assert flappy.advance_bird(ground - 3, 10, flap=False)[0] == ground


def test_pipes_scroll_and_rewards_of_eq_21():
    env = _env()
    _, info = env.reset(seed=0)
    x0 = info["pipe_state"][:, 0].copy()
    _, r, terminated, _, info = env.step(1)
    np.testing.assert_array_equal(info["pipe_state"][:, 0], x0 + flappy.PIPE_SPEED)
    assert r == pytest.approx(0.1) and not terminated  # alive
    planner, rewards = FlappyPlanner(), []
    while info["pipes"] < 2:
        _, r, terminated, _, info = env.step(planner.act(info))
        rewards.append(r)
        assert not terminated
    assert rewards.count(1.0) == 2 and set(rewards) == {0.1, 1.0}  # +1 per pipe
    # no flapping: the bird falls into a pipe or to the ground, the episode ends with −1
    steps = 0
    while not terminated:
        _, r, terminated, _, info = env.step(0)
        steps += 1
    assert r == -1.0 and steps < 40


def test_crash_uses_the_bird_mask_against_pipes():
    gap = 200
    pipes = np.array([[flappy.BIRD_X, gap]])
    assert not flappy.crashed(gap + 30, pipes)  # inside the gap
    assert flappy.crashed(gap - 5, pipes)  # into the upper pipe
    assert flappy.crashed(gap + flappy.PIPE_GAP - flappy.BIRD_HEIGHT + 5, pipes)  # lower
    # the box's corner overlaps the pipe's corner, the ellipse does not
    corner = np.array([[flappy.BIRD_X + flappy.BIRD_WIDTH - 2, gap]])
    assert not flappy.crashed(gap - 1, corner)


def test_observation_shows_the_bird_where_info_says():
    env = _env()
    obs, info = env.reset(seed=1)
    frame = obs[-1]
    assert obs.dtype == np.uint8 and set(np.unique(frame)) <= {0, 255}
    rows = np.flatnonzero(frame[:, 20])  # the column through the bird (x = 57..91)
    y = info["bird_position"][1] * flappy.SCREEN_HEIGHT
    bird_rows = rows[rows < 60]
    assert bird_rows.size and abs(bird_rows.mean() * 512 / 80 - (y + 12)) < 8


def test_planner_plays_well():
    env = _env(1000)
    _, info = env.reset(seed=5)
    planner, done = FlappyPlanner(), False
    while not done:
        _, _, terminated, truncated, info = env.step(planner.act(info))
        done = terminated or truncated
    assert not terminated and info["pipes"] >= 25


def _rollouts(policy, seeds, steps=150):
    env = _env(steps)
    states, actions, positions = [], [], []
    for seed in seeds:
        obs, info = env.reset(seed=int(seed))
        s, a, p = [obs], [], [info["bird_position"]]
        done = False
        while not done:
            act = policy(info)
            obs, _, terminated, truncated, info = env.step(act)
            s.append(obs)
            a.append([act])
            p.append(info["bird_position"])
            done = terminated or truncated
        states.append(np.stack(s))
        actions.append(np.array(a, np.float32))
        positions.append(np.stack(p))
    return Demos.from_trajectories(states, actions, "flappy test", positions=positions)


@pytest.fixture(scope="module")
def flappy_data():
    planner = FlappyPlanner()
    rng = np.random.default_rng(0)
    expert = _rollouts(planner.act, range(6))
    heldout = _rollouts(planner.act, range(100, 106))
    rand = _rollouts(lambda _: int(rng.random() < 0.5), range(200, 206))
    model = fit_state_model("cnn_lstm", expert, seed=0, progress=False, epochs=4)
    return model, heldout, rand


def _trajectory_rewards(reward, demos):
    out = []
    for i in range(demos.n_episodes):
        d = Demos.from_trajectories(
            [demos.states[i]], [demos.actions[i]], positions=[demos.positions[i]]
        )
        windows, _, actions = d.transitions(history=1)
        out.append(reward(windows, actions, d.next_positions()).mean())
    return np.array(out)


def test_position_model_ranks_expert_above_random(flappy_data):
    model, heldout, rand = flappy_data
    reward = EstimatedReward(model, psi="gaussian", scale=1 / (2 * 0.02**2))
    expert_r, random_r = _trajectory_rewards(reward, heldout), _trajectory_rewards(reward, rand)
    assert permutation_p_value(expert_r, random_r) < 0.01
    assert expert_r.mean() > 0.5


def test_position_model_save_load_and_shape_checks(flappy_data, tmp_path):
    model, heldout, _ = flappy_data
    model.save(tmp_path / "m.pt")
    back = load_state_model(tmp_path / "m.pt")
    x = heldout.states[0][:20]
    np.testing.assert_allclose(back.predict(x), model.predict(x), rtol=1e-6)
    with pytest.raises(ValueError, match="expects inputs of shape"):
        model.predict(x[:, :3])
    with pytest.raises(ValueError, match="compares positions"):
        model.prediction_error(x[:, None], None, np.zeros((20, 3)))


def test_wrapper_compares_the_info_position(flappy_data):
    model, _, _ = flappy_data
    reward = EstimatedReward(model, psi="gaussian", scale=1 / (2 * 0.02**2))
    env = EstimatedRewardWrapper(_env(), reward, target_key="bird_position")
    obs, _ = env.reset(seed=3)
    next_obs, r, _, _, info = env.step(0)
    expected = np.exp(
        -1 / (2 * 0.02**2) * np.sum((info["bird_position"] - model.predict(obs[None])[0]) ** 2)
    )
    assert r == pytest.approx(expected, rel=1e-5)
    assert info["env_reward"] == pytest.approx(0.1)


def test_demos_keep_frames_uint8_and_positions_round_trip(flappy_data, tmp_path):
    _, heldout, _ = flappy_data
    assert heldout.states[0].dtype == np.uint8
    heldout.save(tmp_path / "d.npz")
    back = Demos.load(tmp_path / "d.npz", state_shape=(4, 80, 80))
    assert back.checksum() == heldout.checksum()
    np.testing.assert_array_equal(back.next_positions(), heldout.next_positions())
    with pytest.raises(Exception, match="positions"):
        Demos.from_trajectories(heldout.states[:1], positions=[heldout.positions[0][:-1]])


def test_recorder_saves_frames_and_positions_headless(tmp_path, monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    from rse.recorders import record_flappy

    demos = record_flappy(2, tmp_path / "f.npz", seed=0, fps=1000)
    back = Demos.load(tmp_path / "f.npz", state_shape=(4, 80, 80))
    assert back.n_episodes == 2 and back.positions is not None
    assert back.checksum() == demos.checksum()
    # nobody pressed a key: the bird fell and the game ended on the ground
    assert np.all(back.actions[0] == 0) and back.positions[0][-1, 1] > 0.7
