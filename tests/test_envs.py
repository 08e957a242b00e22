import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import rse  # noqa: F401
from rse.envs import ENV_IDS
from rse.envs.reacher import (
    FIXED_TARGET,
    action_cost,
    dense_reward,
    forward_kinematics,
    sparse_reward,
)
from rse.scripted_experts import FlappyPlanner


@pytest.mark.parametrize("env_id", list(ENV_IDS))
def test_passes_check_env(env_id):
    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("env_id", list(ENV_IDS))
def test_registered_episode_length(env_id):
    env = gym.make(env_id)
    if env_id == "rse/Mario-1-1-v0":  # no policy here survives 1000 steps of 1-1
        assert env.spec.max_episode_steps == ENV_IDS[env_id]
        return
    _, info = env.reset(seed=0)
    # Flappy Bird ends on a crash: the planner keeps it flying to the time limit
    planner = FlappyPlanner() if env_id == "rse/FlappyBird-v0" else None
    steps, done = 0, False
    while not done:
        action = planner.act(info) if planner else env.action_space.sample()
        _, _, terminated, truncated, info = env.step(action)
        steps += 1
        done = terminated or truncated
    assert steps == ENV_IDS[env_id] and truncated and not terminated


@pytest.mark.parametrize("env_id", list(ENV_IDS))
def test_deterministic_under_seed(env_id):
    def trajectory(seed):
        env = gym.make(env_id)
        env.action_space.seed(seed)
        obs, _ = env.reset(seed=seed)
        out = [obs.ravel()]
        for _ in range(50):
            obs, r, *_ = env.step(env.action_space.sample())
            out.append(np.append(obs, r))
        env.close()
        return np.concatenate(out)

    np.testing.assert_array_equal(trajectory(3), trajectory(3))
    assert not np.array_equal(trajectory(3), trajectory(4))


def test_state_layout_and_kinematics():
    env = gym.make("rse/ReacherFixed-v0")
    obs, info = env.reset(seed=1)
    theta = env.unwrapped._theta
    p2, p_ee = forward_kinematics(theta[0], theta[1])
    np.testing.assert_allclose(obs[0:2], p2, atol=1e-6)
    assert obs[2] == pytest.approx(theta[1], abs=1e-6)
    np.testing.assert_array_equal(obs[3:5], 0.0)  # velocities start at zero
    np.testing.assert_allclose(obs[5:7], FIXED_TARGET, atol=1e-7)
    np.testing.assert_allclose(obs[7:9], p_ee - np.array(FIXED_TARGET), atol=1e-5)
    np.testing.assert_allclose(info["p_ee"], p_ee, atol=1e-5)  # pybullet agrees with FK


def test_action_sets_joint_angle_change():
    env = gym.make("rse/ReacherFixed-v0")
    env.reset(seed=2)
    env.unwrapped._set_joints(np.array([0.0, 0.0]))
    env.unwrapped._theta = np.array([0.0, 0.0])
    obs, *_ = env.step(np.array([1.0, -0.5], dtype=np.float32))
    np.testing.assert_allclose(obs[3:5], [0.05, -0.025], atol=1e-4)  # dθ = 0.05·a
    obs, *_ = env.step(np.array([5.0, -5.0], dtype=np.float32))  # clipped to [-1, 1]
    np.testing.assert_allclose(obs[3:5], [0.05, -0.05], atol=1e-4)


def test_rewards_dense_and_sparse():
    for kind in ("dense", "sparse"):
        env = gym.make("rse/ReacherFixed-v0", reward=kind)
        env.reset(seed=5)
        a = np.array([0.3, -0.4], dtype=np.float32)
        _, r, _, _, info = env.step(a)
        d = info["distance"]
        cost = -0.05 * 0.5  # r_env = −w‖a‖, w = 0.05, ‖(0.3, −0.4)‖ = 0.5
        expected = -d + cost if kind == "dense" else -np.tanh(100 * d) + cost
        assert r == pytest.approx(expected, abs=1e-6)
        assert info["action_cost"] == pytest.approx(cost, abs=1e-6)
    env = gym.make("rse/ReacherFixed-v0", action_cost_weight=1.0)  # the paper's literal −‖a‖
    env.reset(seed=5)
    assert env.step(a)[4]["action_cost"] == pytest.approx(-0.5, abs=1e-6)


def test_bad_arguments():
    with pytest.raises(ValueError, match="reward"):
        gym.make("rse/ReacherFixed-v0", reward="shaped")
    with pytest.raises(ValueError, match="action_cost_weight"):
        gym.make("rse/ReacherFixed-v0", action_cost_weight=-1.0)


def test_render_rgb_array():
    env = gym.make("rse/ReacherFixed-v0", render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    assert (img[..., 0] > 200).any()  # the red target is drawn


def test_states_at_end_effector_put_the_end_effector_there():
    from rse.envs.reacher import states_at_end_effector

    pts = np.array([[0.1, 0.1], [-0.15, 0.05], [0.0, -0.2]])
    s = states_at_end_effector(pts, 50, np.random.default_rng(0))
    assert s.shape == (3, 50, 9)
    np.testing.assert_allclose(s[..., 7:9] + s[..., 5:7], np.repeat(pts[:, None], 50, 1), atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(s[..., 0:2], axis=-1), 0.1, atol=1e-6)  # |p2| = l1
    assert (s[..., 2] > 0).any() and (s[..., 2] < 0).any()  # both elbow solutions


def test_random_target_reacher_draws_targets_and_drops_relative_position():
    env = gym.make("rse/ReacherRandom-v0")
    targets = []
    for seed in range(200):
        obs, info = env.reset(seed=seed)
        assert obs.shape == (7,)
        np.testing.assert_allclose(obs[5:7], env.unwrapped.target, atol=1e-7)
        targets.append(obs[5:7])
    targets = np.array(targets)
    assert np.abs(targets).max() <= 0.27 and np.abs(targets).max() > 0.25
    assert (np.linalg.norm(targets, axis=1) > 0.21).any()  # some are out of reach
    _, _, _, _, info = env.step(np.zeros(2, dtype=np.float32))
    assert info["distance"] == pytest.approx(
        np.linalg.norm(info["p_ee"] - env.unwrapped.target), abs=1e-9
    )


def test_sparse_alpha_is_the_configs():
    """α of eq. 7 reaches the env from the config: a different α, a different reward."""
    import dataclasses

    from rse import pipeline
    from rse.configs import make_config

    config = make_config("reacher_fixed", "smoke")
    sparse = next(v for v in config.variants if v.name == "sparse")
    rewards = []
    a = np.array([0.3, -0.8], np.float32)
    for alpha in (100.0, 10.0):
        env = pipeline.make_env(dataclasses.replace(config, alpha=alpha), sparse)
        env.reset(seed=0)
        _, r, _, _, info = env.step(a)
        weight = env.unwrapped.action_cost_weight
        assert r == float(sparse_reward(np.float64(info["distance"]), a, weight, alpha))
        rewards.append(r)
        env.close()
    assert rewards[0] != pytest.approx(rewards[1])


def test_the_envs_rewards_are_eq_6_and_7():
    """Every step's reward is exactly :func:`dense_reward` / :func:`sparse_reward` of its
    distance and action, and ``info["action_cost"]`` is r_env of that action."""
    rng = np.random.default_rng(0)
    for env_id in ("rse/ReacherFixed-v0", "rse/ReacherRandom-v0"):
        for kind, formula in (("dense", dense_reward), ("sparse", sparse_reward)):
            env = gym.make(env_id, reward=kind)
            env.reset(seed=1)
            w = env.unwrapped.action_cost_weight
            for _ in range(50):
                a = rng.uniform(-1, 1, 2).astype(np.float32)
                _, r, _, _, info = env.step(a)
                assert r == float(formula(np.float64(info["distance"]), a, w))
                assert info["action_cost"] == float(action_cost(a, w))
            env.close()


def test_envs_import_nothing_of_the_learned_reward_layer():
    """rse/envs/*.py import no torch, stable-baselines3, models, rewards or pipeline."""
    import ast
    from pathlib import Path

    banned = (
        "torch",
        "stable_baselines3",
        "rse.rewards",
        "rse.models",
        "rse.pipeline",
        "rse.agents",
        "rse.evaluation",
        "rse.bc",
        "rse.batched",
        "rse.plots",
        "rse.configs",
    )
    for path in (Path(__file__).parent.parent / "rse" / "envs").glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for name in names:
                assert not name.startswith(banned), f"{path.name} imports {name}"
