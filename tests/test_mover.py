import gymnasium as gym
import numpy as np
import pytest

import rse  # noqa: F401
from rse.envs.mover import OBSTACLE_RADIUS, STEP_GAIN


def test_state_layout_and_dense_reward():
    env = gym.make("rse/MoverObstacle-v0")
    obs, _ = env.reset(seed=0)
    u = env.unwrapped
    np.testing.assert_allclose(obs[0:2], u.p, atol=1e-6)
    np.testing.assert_array_equal(obs[2:4], 0.0)
    np.testing.assert_allclose(obs[4:6], u.target, atol=1e-6)
    np.testing.assert_allclose(obs[6:8], u.obstacle, atol=1e-6)
    np.testing.assert_allclose(obs[8:10], u.p - u.target, atol=1e-6)
    np.testing.assert_allclose(obs[10:12], u.p - u.obstacle, atol=1e-6)
    obs, r, _, _, info = env.step(np.array([0.5, -1.0], dtype=np.float32))
    np.testing.assert_allclose(obs[2:4], [0.5 * STEP_GAIN, -STEP_GAIN], atol=1e-6)
    assert r == pytest.approx(-info["distance"] + info["obstacle_distance"])  # eq. 18


def test_eq18_is_flat_behind_the_target_and_the_target_reward_is_not():
    """Eq. 18 pays the same at the target and anywhere on the ray from the obstacle through
    it (why its agents overshoot, page of §4.2); ``reward="target"`` pays the target most."""
    rewards = {}
    for kind in ("dense", "target"):
        env = gym.make("rse/MoverObstacle-v0", reward=kind)
        env.reset(seed=0)
        u = env.unwrapped
        ray = (u.target - u.obstacle) / np.linalg.norm(u.target - u.obstacle)
        rewards[kind] = []
        for behind in (0.0, 0.05, 0.1):  # inside the arena at seed 0
            u.p = u.target + behind * ray
            _, r, _, _, _ = env.step(np.zeros(2, dtype=np.float32))
            rewards[kind].append(r)
    np.testing.assert_allclose(rewards["dense"], np.linalg.norm(u.target - u.obstacle))
    np.testing.assert_allclose(rewards["target"], [0.0, -0.05, -0.1], atol=1e-9)
    with pytest.raises(ValueError, match="reward must be"):
        gym.make("rse/MoverObstacle-v0", reward="sparse")


def test_point_cannot_enter_the_obstacle():
    env = gym.make("rse/MoverObstacle-v0")
    env.reset(seed=1)
    u = env.unwrapped
    u.p = u.obstacle + np.array([OBSTACLE_RADIUS + 0.05, 0.0])
    hits = 0
    for _ in range(20):  # push straight into it
        _, _, _, _, info = env.step(np.array([-1.0, 0.0], dtype=np.float32))
        assert info["obstacle_distance"] >= OBSTACLE_RADIUS - 1e-9
        hits += info["collided"]
    assert hits > 10


def test_starts_are_random_and_separated():
    env = gym.make("rse/MoverObstacle-v0")
    starts = []
    for seed in range(100):
        obs, info = env.reset(seed=seed)
        assert info["distance"] >= 0.8
        assert info["obstacle_distance"] >= OBSTACLE_RADIUS + 0.1
        starts.append(obs[:8])
    assert np.unique(np.round(starts, 6), axis=0).shape[0] == 100


def test_render_draws_the_three_discs():
    env = gym.make("rse/MoverObstacle-v0", render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    assert img.shape == (200, 200, 3)
    for colour in ((255, 105, 180), (220, 30, 30), (30, 170, 60)):
        assert np.all(img == colour, axis=-1).any()


def test_guide_reaches_targets_around_the_obstacle_imperfectly():
    from rse.scripted_experts import MoverGuide

    env = gym.make("rse/MoverObstacle-v0")
    guide = MoverGuide(seed=0)
    reached, collisions, paths = 0, 0, []
    for seed in range(20):
        obs, info = env.reset(seed=seed)
        guide.reset(1)
        start_distance, length, done = info["distance"], 0.0, False
        while not done:
            obs, _, term, trunc, info = env.step(guide(obs))
            length += np.linalg.norm(obs[2:4])
            collisions += info["collided"]
            done = term or trunc
        reached += info["distance"] < 0.05
        paths.append(length / start_distance)
    assert reached >= 18  # it gets there
    assert collisions <= 20  # and mostly around the obstacle
    assert np.mean(paths) > 1.05  # not on the straight, optimal line


def test_recorder_saves_state_only_episodes_headless(tmp_path, monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    from rse.demos import Demos
    from rse.recorders import action_towards, pixel_to_arena, record_mover

    np.testing.assert_allclose(pixel_to_arena(250, 250), [0, 0])
    np.testing.assert_allclose(pixel_to_arena(0, 0), [-1, 1])
    np.testing.assert_allclose(action_towards([0, 0], [1, -0.001]), [1, -0.05], rtol=1e-6)
    demos = record_mover(2, tmp_path / "d.npz", seed=3, max_steps=15, fps=1000)
    back = Demos.load(tmp_path / "d.npz", state_shape=(12,))
    assert back.n_episodes == 2 and [len(s) for s in back.states] == [16, 16]
    assert back.checksum() == demos.checksum()


def test_a_constant_control_pays_the_estimated_rewards_expert_mean(tmp_path):
    """The control of LSTM (19) trains on the env as LSTM does, but every step pays the
    mean per step that LSTM's reward paid the held-out expert (the stored reward check);
    the env's own reward moves to info, and the episode ends where the env's does."""
    import json

    from rse.configs import make_config
    from rse.errors import RseInputError
    from rse.pipeline.context import make_env, store_for
    from rse.store_layout import REWARD_CHECK

    config = make_config("mover", "smoke")
    by = {v.name: v for v in config.variants}
    store = store_for(config, "smoke", tmp_path)
    with pytest.raises(ValueError, match="needs the store"):
        make_env(config, by["lstm_control"])
    check = store.path(REWARD_CHECK)
    check.mkdir(parents=True)
    cell = {"mean": 0.37, "low": 0.37, "high": 0.37, "episodes": 1, "per_episode": [0.37]}
    cells = {"expert": cell, "random": cell, "still": cell, "expert_first": False}
    seeds = {"expert": [0], "random": [0], "still": [0]}
    (check / "result.json").write_text(json.dumps({"seeds": seeds, "rewards": {"lstm": cells}}))
    (check / "provenance.json").write_text(json.dumps({"git_commit": "t", "wall_time_s": 0.0}))
    plain, control = make_env(config), make_env(config, by["lstm_control"], store)
    plain.reset(seed=3)
    control.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(50):
        a = rng.uniform(-1, 1, size=2).astype(np.float32)
        s1, r1, term1, trunc1, _ = plain.step(a)
        s2, r2, term2, trunc2, info = control.step(a)
        assert np.array_equal(s1, s2) and (term1, trunc1) == (term2, trunc2)
        assert r2 == 0.37 and info["env_reward"] == r1
        if term1 or trunc1:
            break
    with pytest.raises(RseInputError, match="no reward check of 'lstm_selected'"):
        make_env(config, by["lstm_selected_control"], store)
