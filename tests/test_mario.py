"""Super Mario Bros 1-1 (§4.4): the action mapping, frame preprocessing, the emulator's
buffer and the rewards of eq. 23-25."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from rse.envs import mario


def test_fourteen_actions_press_the_buttons_joypadspace_would():
    from nes_py.wrappers import JoypadSpace

    assert len(mario.ACTIONS) == 14
    assert mario.ACTIONS[0] == ("NOOP",) and mario.ACTIONS[10] == ("right", "A", "B")
    joypad = JoypadSpace(gym.Env(), [list(a) for a in mario.ACTIONS])
    assert [joypad._action_map[i] for i in range(14)] == list(mario.ACTION_BYTES)
    assert mario.action_byte(("right", "A")) == 0b10000001


def test_preprocess_gray_42_and_a_copy():
    screen = np.zeros((240, 256, 3), np.uint8)
    screen[..., 0] = 255  # pure red
    frame = mario.preprocess(screen)
    assert frame.shape == (42, 42) and frame.dtype == np.uint8
    assert np.all(frame == round(0.299 * 255))
    screen[:] = 0
    assert np.all(frame == 76)  # not a view of the screen
    half = np.zeros((240, 256, 3), np.uint8)
    half[:, 128:] = 255
    row = mario.preprocess(half)[0]
    assert row[0] == 0 and row[-1] == 255 and 0 < row[20:22].mean() < 255  # area resize
    with pytest.raises(ValueError, match="RGB screen"):
        mario.preprocess(np.zeros((240, 256)))


@pytest.fixture(scope="module")
def env():
    e = gym.make("rse/Mario-1-1-v0", render_mode="rgb_array")
    yield e
    e.close()


def test_observations_are_copies_of_the_emulator_screen(env):
    obs, _ = env.reset(seed=0)
    first, screen = obs.copy(), env.render()
    for _ in range(10):
        obs, *_ = env.step(7)  # right
    np.testing.assert_array_equal(first[-1], mario.preprocess(screen))  # unchanged
    assert not np.array_equal(first, obs)


def test_distance_reward_is_the_x_change_and_right_moves_right(env):
    _, info = env.reset(seed=0)
    x0, total = info["x_pos"], 0.0
    for _ in range(20):
        _, r, terminated, _, info = env.step(7)
        total += r
        assert not terminated
    assert info["x_pos"] > x0 + 50 and total == info["x_pos"] - x0
    assert {"x_pos", "score", "flag_get", "env_reward"} <= set(info)


@pytest.mark.parametrize("reward", ["zero", "score"])
def test_zero_and_score_rewards(reward):
    env = gym.make("rse/Mario-1-1-v0", reward=reward)
    _, info = env.reset(seed=0)
    score0, rewards = info["score"], []
    for _ in range(40):
        _, r, terminated, _, info = env.step(10)  # right + A + B
        rewards.append(r)
        if terminated:
            break
    if reward == "zero":
        assert set(rewards) == {0.0}
    else:
        assert sum(rewards) == info["score"] - score0
    env.close()


def test_bad_action_and_reward_are_rejected():
    with pytest.raises(ValueError, match="reward must be"):
        mario.MarioEnv(reward="coins")
    env = mario.MarioEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must be"):
        env.step(14)
    env.close()


def test_3d_cnn_fits_saves_loads_and_checks_shapes(tmp_path):
    """The 3D-CNN's contract (its reward's ranking is measured on the Mario page)."""
    from rse.demos import Demos
    from rse.models import fit_state_model, load_state_model

    rng = np.random.default_rng(0)
    frames = rng.integers(0, 255, (2, 12, 4, 42, 42), dtype=np.uint8)
    demos = Demos.from_trajectories(list(frames))
    model = fit_state_model("cnn3d", demos, seed=0, progress=False, epochs=2, filters=8)
    x = frames[0][:5]
    assert model.predict(x).shape == (5, 42 * 42)
    model.save(tmp_path / "m.pt")
    np.testing.assert_allclose(load_state_model(tmp_path / "m.pt").predict(x), model.predict(x))
    err = model.prediction_error(x[:, None], None, frames[0][1:6])
    assert err.shape == (5,) and np.all(err > 0)
    with pytest.raises(ValueError, match="next observations"):
        model.prediction_error(x[:, None], None, x[:, :2])


def test_3d_cnn_predicts_in_bfloat16_when_asked_and_close_to_float32(tmp_path):
    """``inference_dtype="bfloat16"`` changes only ``predict``'s arithmetic: the outputs
    are float32, differ from the float32 model's (bfloat16 is really used) by bfloat16's
    rounding, and the setting survives save/load; an unknown dtype is one clear error."""
    from rse.demos import Demos
    from rse.errors import RseInputError
    from rse.models import fit_state_model, load_state_model

    rng = np.random.default_rng(0)
    frames = rng.integers(0, 255, (2, 12, 4, 42, 42), dtype=np.uint8)
    demos = Demos.from_trajectories(list(frames))
    f32 = fit_state_model("cnn3d", demos, seed=0, progress=False, epochs=1, filters=8)
    bf16 = fit_state_model(
        "cnn3d", demos, seed=0, progress=False, epochs=1, filters=8, inference_dtype="bfloat16"
    )
    x = frames[0][:5]
    a, b = f32.predict(x), bf16.predict(x)
    assert b.dtype == np.float32 and not np.array_equal(a, b)
    np.testing.assert_allclose(b, a, rtol=0, atol=2e-2 * np.abs(a).max())
    bf16.save(tmp_path / "m.pt")
    np.testing.assert_array_equal(load_state_model(tmp_path / "m.pt").predict(x), b)
    with pytest.raises(RseInputError, match="inference_dtype must be one of"):
        fit_state_model("cnn3d", demos, progress=False, epochs=1, inference_dtype="float16")


def test_emulated_bfloat16_is_native_bfloat16_up_to_the_order_of_sums(monkeypatch):
    """On a CPU without bfloat16 kernels ``predict`` emulates autocast in float32: its
    outputs are native autocast's (here oneDNN's slow reference kernels) within a few
    bfloat16 roundings, far closer to them than float32's are, and the weights are
    restored after."""
    import rse.models.base as base
    from rse.demos import Demos
    from rse.models import fit_state_model

    rng = np.random.default_rng(1)
    frames = rng.integers(0, 255, (2, 12, 4, 42, 42), dtype=np.uint8)
    demos = Demos.from_trajectories(list(frames))
    model = fit_state_model(
        "cnn3d", demos, seed=0, progress=False, epochs=1, filters=4, inference_dtype="bfloat16"
    )
    before = [p.detach().clone() for p in model.parameters()]
    x = frames[1][:2]
    monkeypatch.setattr(base, "native_bfloat16", lambda: True)
    native = model.predict(x)
    monkeypatch.setattr(base, "native_bfloat16", lambda: False)
    emulated = model.predict(x)
    model.hyper["inference_dtype"] = "float32"
    f32 = model.predict(x)
    assert all(torch.equal(a, b) for a, b in zip(before, model.parameters()))
    to_native = np.abs(emulated - native).mean()
    assert to_native < 0.2 * np.abs(f32 - native).mean()  # emulates bfloat16, not float32
    scale = np.abs(native - x[:, -1].reshape(2, -1) / 255).max()  # the predicted change
    assert np.abs(emulated - native).max() <= 4 * 2**-8 * scale  # a few bf16 roundings
    with pytest.raises(ValueError, match="cannot emulate bfloat16 autocast of LSTM"):
        with base.emulated_bfloat16(torch.nn.Sequential(torch.nn.LSTM(2, 2))):
            pass


def test_recorder_saves_video_and_demos_headless(tmp_path, monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    from rse.demos import Demos
    from rse.recorders import record_mario
    from rse.video import read_video

    demos = record_mario(1, tmp_path / "me.npz", max_steps=60, fps=10_000)
    assert len(list(read_video(tmp_path / "me-0.mp4"))) == 61  # the start and 60 frames
    back = Demos.load(tmp_path / "me.npz", state_shape=(4, 42, 42))
    assert back.checksum() == demos.checksum() and back.n_transitions == 60 // 6


@pytest.mark.slow
def test_icm_forward_loss_falls_and_it_replaces_the_reward():
    from stable_baselines3.common.env_util import make_vec_env

    from rse.curiosity import VecCuriosityReward

    venv = VecCuriosityReward(
        make_vec_env("rse/Mario-1-1-v0", n_envs=2, seed=0), update_every=4, learning_rate=1e-3
    )
    venv.reset()
    rng = np.random.default_rng(0)
    rewards, env_rewards = [], []
    for _ in range(240):
        venv.step_async(rng.integers(0, 14, 2))
        _, r, _, infos = venv.step_wait()
        rewards.append(r)
        env_rewards.append([i["env_reward"] for i in infos])
    venv.close()
    inverse, forward = np.array(venv.history).T
    assert len(inverse) == 60
    assert forward[-10:].mean() < 0.5 * forward[:10].mean()
    # under random play many of the 14 actions look alike (NOOP, up, down…): in 60
    # updates the inverse model stays near chance, ln 14, without diverging
    assert np.all(np.isfinite(inverse)) and inverse[-10:].mean() < np.log(14) + 0.1
    rewards = np.array(rewards)
    assert np.all(rewards >= 0) and not np.allclose(rewards, np.array(env_rewards))


def test_a2c_has_pathaks_network_and_adam():
    import torch
    from stable_baselines3.common.env_util import make_vec_env

    from rse.agents import A2CSettings, PathakCNN, make_a2c

    venv = make_vec_env("rse/Mario-1-1-v0", n_envs=2, seed=0)
    agent = make_a2c(venv, A2CSettings(n_envs=2, n_steps=5), seed=0)
    extractor = agent.policy.features_extractor
    assert isinstance(extractor, PathakCNN) and extractor.conv_features == 288  # 32·3·3
    convs = [m for m in extractor.cnn if isinstance(m, torch.nn.Conv2d)]
    assert [(c.out_channels, c.kernel_size, c.stride) for c in convs] == [(32, (3, 3), (2, 2))] * 4
    assert isinstance(agent.policy.optimizer, torch.optim.Adam)
    before = [p.detach().clone() for p in agent.policy.parameters()]
    agent.learn(20)  # two updates of 2 envs × 5 steps change the weights
    assert any(not torch.equal(a, b) for a, b in zip(before, agent.policy.parameters()))
    venv.close()


class _Hill(gym.Env):
    """Five-step episodes whose ``x_pos`` climbs to 3 and falls back: 1, 2, 3, 2, 1."""

    observation_space = gym.spaces.Box(0, 255, (4, 42, 42), np.uint8)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self.observation_space.sample() * 0, {"x_pos": 0}

    def step(self, action):
        self.t += 1
        info = {"x_pos": 3 - abs(3 - self.t)}
        return self.observation_space.sample() * 0, 0.0, self.t == 5, False, info


def test_episode_curve_records_each_training_episodes_farthest_x():
    from stable_baselines3 import A2C
    from stable_baselines3.common.vec_env import DummyVecEnv

    from rse.evaluation import EpisodeCurveCallback

    venv = DummyVecEnv([_Hill, _Hill])
    cb = EpisodeCurveCallback("x_pos", every_steps=10, progress=False)
    A2C("CnnPolicy", venv, n_steps=5, seed=0, policy_kwargs={"normalize_images": False}).learn(
        40, callback=cb
    )
    # 2 envs × 20 steps: 8 episodes, each counted at its largest x (3), not its last (1)
    assert cb.episode_values == [3.0] * 8
    assert cb.episode_timesteps == [10, 10, 20, 20, 30, 30, 40, 40]
    assert cb.rows == [(2, 10, 3.0), (4, 20, 3.0), (6, 30, 3.0), (8, 40, 3.0)]


@pytest.fixture(scope="module")
def runner_videos(tmp_path_factory):
    """Three cleared games of the rule-based runner as mp4 (seeds 0, 4, 5 clear 1-1)."""
    from rse.pipeline import record_runner

    out = tmp_path_factory.mktemp("runner")
    paths = {s: out / f"runner-{s}.mp4" for s in (0, 4, 5)}
    for seed, path in paths.items():
        assert record_runner(seed, path)["flag_get"]
    return paths


@pytest.mark.slow
def test_3d_cnn_predicts_held_out_expert_video_forward_not_backward(runner_videos):
    """A model of the expert's frame sequences: on a game it has not seen, its error is
    lower when the frames run forward than on the same frames played backwards (Mario
    runs left, the screen scrolls the wrong way), segment by segment (permutation test),
    and lower than copying the last frame. Which is not the same as ranking expert play
    above every other play: the Mario page measures random play near the start, which
    is easier to predict than the expert's scrolling screen."""
    from rse.demos import Demos, history_windows
    from rse.models import fit_state_model
    from rse.video import demos_from_videos
    from tests.test_models_rewards import permutation_p_value

    train = demos_from_videos([runner_videos[0], runner_videos[4]], frame_skip=6)
    model = fit_state_model("cnn3d", train, seed=0, progress=False, epochs=2, filters=8)
    forward = demos_from_videos([runner_videos[5]], frame_skip=6)
    frames = forward.states[0][:, -1]  # the newest frame of each state: the video's frames
    backward = Demos.from_trajectories([history_windows(frames[::-1].copy(), 4)])

    def segment_errors(demos, n=20):
        windows, nexts, _ = demos.transitions(history=1)
        e = model.prediction_error(windows, None, nexts)
        return np.array([e[i : i + n].mean() for i in range(0, len(e) - n + 1, n)]), e

    fwd, fwd_all = segment_errors(forward)
    bwd, _ = segment_errors(backward)
    assert permutation_p_value(-fwd, -bwd) < 0.01  # the reward −‖e‖ ranks forward higher
    windows, nexts, _ = forward.transitions(history=1)
    copy_last = np.linalg.norm(
        (nexts[:, -1] - windows[:, 0, -1].astype(np.float32)) / 255, axis=(1, 2)
    )
    assert fwd_all.mean() < 0.85 * copy_last.mean()


@pytest.mark.slow
def test_icm_inverse_loss_falls_where_actions_are_visible():
    """ICM's inverse model learns ``a_t`` from ``(s_t, s_{t+1})`` when the action shows
    in the frames: each of 4 actions moves a bright square a different way."""
    import torch

    from rse.curiosity import BETA, ICM

    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    icm = ICM((4, 42, 42), n_actions=4)
    opt = torch.optim.Adam(icm.parameters(), lr=1e-3)
    shifts = [(0, 4), (0, -4), (4, 0), (-4, 0)]  # right, left, down, up
    losses = []
    for _ in range(150):
        obs = np.zeros((32, 4, 42, 42), np.uint8)
        for o, (y, x) in zip(obs, rng.integers(8, 26, (32, 2))):
            o[:, y : y + 8, x : x + 8] = 255
        actions = rng.integers(0, 4, 32)
        nxt = np.stack([np.roll(o, shifts[a], axis=(1, 2)) for o, a in zip(obs, actions)])
        _, inverse, forward = icm.losses(
            torch.as_tensor(obs), torch.as_tensor(actions), torch.as_tensor(nxt)
        )
        opt.zero_grad()
        ((1 - BETA) * inverse + BETA * forward).backward()
        opt.step()
        losses.append(float(inverse.detach()))
    assert np.mean(losses[:10]) > 0.9 * np.log(4)  # chance at the start
    assert np.mean(losses[-10:]) < 0.5 * np.log(4)


@pytest.mark.slow
def test_a_mario_run_killed_mid_way_resumes_to_the_same_result(tmp_path, monkeypatch):
    """``train_variant`` on the real emulator in subprocesses, killed after a checkpoint
    and run again: the stored run is the uninterrupted one (its curve and every
    episode), says where it resumed, counts both segments' wall time, and leaves no
    checkpoint behind. The emulators are brought back by replaying their episodes."""
    import json

    from rse import pipeline
    from rse.configs import make_config
    from rse.evaluation import EpisodeCurveCallback
    from rse.store_layout import EXPERT

    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    config = make_config("mario", "smoke", checkpoint_every_steps=160)
    variant = next(v for v in config.variants if v.name == "distance")

    def stored_run(root):
        store = pipeline.store_for(config, "smoke", root)
        with store.writing(EXPERT) as tmp:  # the score's references, not a real expert
            store.finish(tmp, {"random_x_pos": 500.0, "expert_x_pos": 3000.0})
        return store

    whole = pipeline.train_variant(config, stored_run(tmp_path / "a"), variant, 0, progress=False)
    assert "segments" not in whole

    store = stored_run(tmp_path / "b")
    real = EpisodeCurveCallback._on_step

    def killed(self):
        real(self)
        if self.num_timesteps >= 400:
            raise KeyboardInterrupt("killed")
        return True

    monkeypatch.setattr(EpisodeCurveCallback, "_on_step", killed)
    with pytest.raises(KeyboardInterrupt):
        pipeline.train_variant(config, store, variant, 0, progress=False)
    name = pipeline.run_name(variant, 0)
    assert store.checkpoint_path(name).is_dir() and not store.is_done(name)
    assert store.status([name])[0].checkpoint_steps == 320
    monkeypatch.setattr(EpisodeCurveCallback, "_on_step", real)
    resumed = pipeline.train_variant(config, store, variant, 0, progress=False)
    for key in ("x_pos", "timesteps", "episode_values", "episode_timesteps", "episode_lengths"):
        assert resumed[key] == whole[key], key
    assert [s["from_steps"] for s in resumed["segments"]] == [0, 320]
    prov = json.loads((store.path(name) / "provenance.json").read_text())
    assert prov["wall_time_s"] >= resumed["earlier_wall_time_s"] > 0
    assert not store.checkpoint_path(name).exists()
