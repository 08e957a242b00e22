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
from rse.models import fit_state_model, load_state_model
from rse.own_task import calibrated_scale
from rse.own_task_methods import SCALE_RULES
from rse.scripted_experts import pendulum_swing_up
from tests.test_cli import _one_error_line, run_cli


def _pendulum_demos(episodes: int = 10, policy=pendulum_swing_up, first_seed: int = 0) -> Demos:
    """One Pendulum episode of ``policy`` per reset seed from ``first_seed`` on."""
    env = gym.make("Pendulum-v1")
    states = []
    for seed in range(first_seed, first_seed + episodes):
        obs, _ = env.reset(seed=seed)
        episode, done = [obs.copy()], False
        while not done:
            obs, _, terminated, truncated, _ = env.step(policy(obs))
            episode.append(obs.copy())
            done = terminated or truncated
        states.append(np.stack(episode))
    return Demos.from_trajectories(states, source="swing-up")


@pytest.fixture(scope="module")
def pendulum_demos() -> Demos:
    return _pendulum_demos()


@pytest.mark.slow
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
    # Pendulum's episodes all run to its 200-step limit: truncated, never terminated
    assert stored["mean_episode_length"] == [200.0, 200.0]
    assert stored["terminated_episodes"] == [0, 0]
    assert stored["eval_seeds"] == [1000, 1001] and stored["agent_kwargs"] == {}
    assert all(-2000 < r < 0 for r in stored["env_return"])  # Pendulum's own return
    assert all(-400 <= r <= 0 for r in stored["estimated_return"])  # tanh: 200 steps
    assert stored["agent"] == "stable-baselines3 TD3" and stored["held_out_episodes"] == 1
    check = stored["reward_check"]
    assert set(check) == {"expert", "random", "still", "expert_first", "passes"}
    assert check["passes"] is True  # the pipeline's rule (rse.pipeline.check_passes)
    # the held-out swing-up is predicted better than random torques and doing nothing
    assert check["expert"]["mean"] > max(check["random"]["mean"], check["still"]["mean"])
    # the default scale rule: a random policy's transitions (not the held-out expert's)
    assert stored["scale_rule"] == SCALE_RULES["random"]
    assert stored["scale"] != pytest.approx(1 / stored["median_held_out_error"])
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
        # before any model is fitted: ψ without a calibration rule, a worst it lacks
        ({"psi": "relu"}, "give --scale"),
        ({"psi": "linear", "scale": 1.0, "absorbing": "worst"}, "unbounded below"),
        ({"absorbing": "always"}, "'worst' or 'best'"),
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


@pytest.mark.slow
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


def _constant_episode(env, action, seed: int = 0) -> tuple[list[float], list[dict], bool]:
    env.reset(seed=seed)
    rewards, infos, terminated, truncated = [], [], False, False
    while not (terminated or truncated):
        _, r, terminated, truncated, info = env.step(action)
        rewards.append(r)
        infos.append(info)
    return rewards, infos, terminated


def test_a_shift_and_an_absorbing_state_pay_as_documented():
    """CartPole pushed one way falls (a termination): every step pays the estimated
    reward plus the shift, and the terminal step also γ·r_abs/(1 − γ); a time limit
    pays no absorbing value; no warning once termination is treated."""
    rng = np.random.default_rng(0)
    demos = Demos.from_trajectories([rng.normal(size=(30, 4)) for _ in range(3)])
    reward = rse.EstimatedReward(fit_state_model("ns", demos, epochs=1, progress=False))
    treat = rse.rewards.Termination.of_psi(reward, "worst", shift=0.5, gamma=0.9)
    assert treat.absorbing == pytest.approx(-0.5)  # tanh's worst, −1, shifted by 0.5
    assert treat.at_termination == pytest.approx(0.9 * -0.5 / 0.1)
    env = rse.EstimatedRewardWrapper(gym.make("CartPole-v1"), reward, termination=treat)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a treated termination does not warn
        rewards, infos, terminated = _constant_episode(env, 1)
    assert terminated and len(rewards) < 50
    paid = np.array(rewards) - np.array([i["estimated_reward"] for i in infos])
    np.testing.assert_allclose(paid[:-1], 0.5, rtol=1e-6)
    assert paid[-1] == pytest.approx(0.5 + treat.at_termination)
    # the VecEnv form pays the same, step by step
    from stable_baselines3.common.env_util import make_vec_env

    venv = rse.VecEstimatedReward(
        make_vec_env("CartPole-v1", n_envs=1, seed=0), reward, termination=treat
    )
    venv.reset()
    vec_rewards = []
    for _ in rewards:
        _, r, _, _ = venv.step(np.array([1]))
        vec_rewards.append(float(r[0]))
    np.testing.assert_allclose(vec_rewards, rewards, rtol=1e-5)
    # a time limit is not a termination: Pendulum's 200 steps pay no absorbing value,
    # in either wrapper (the VecEnv's over two episodes: its reset at the limit)
    pend = rse.Demos.from_trajectories([rng.normal(size=(30, 3)) for _ in range(3)])
    pend_reward = rse.EstimatedReward(fit_state_model("ns", pend, epochs=1, progress=False))
    worst = rse.rewards.Termination.of_psi(pend_reward, "worst")
    assert worst.at_termination == pytest.approx(-99.0)
    env = rse.EstimatedRewardWrapper(gym.make("Pendulum-v1"), pend_reward, termination=worst)
    rewards, infos, terminated = _constant_episode(env, np.zeros(1, np.float32))
    assert not terminated and len(rewards) == 200
    np.testing.assert_allclose(rewards, [i["estimated_reward"] for i in infos])
    venv = rse.VecEstimatedReward(
        make_vec_env("Pendulum-v1", n_envs=1, seed=0), pend_reward, termination=worst
    )
    venv.reset()
    for t in range(250):
        _, r, done, infos = venv.step(np.zeros((1, 1), np.float32))
        assert done[0] == (t == 199) and r[0] == pytest.approx(infos[0]["estimated_reward"])
    # ψ's best is ψ at zero error, ψ(offset)
    of_psi = rse.rewards.Termination.of_psi
    assert of_psi(rse.EstimatedReward(reward.model, "gaussian"), "best").absorbing == 1.0
    linear = rse.EstimatedReward(reward.model, "linear", offset=1.0)
    assert of_psi(linear, "best").absorbing == 1.0
    assert of_psi(rse.EstimatedReward(reward.model, "linear"), "best").absorbing == 0.0
    with pytest.raises(RseInputError, match="unbounded below"):
        of_psi(linear, "worst")


@pytest.mark.slow
def test_imitate_with_gaifo_checks_its_discriminator_at_the_end(tmp_path, pendulum_demos):
    out = tmp_path / "gaifo"
    result = rse.imitate(
        "Pendulum-v1",
        pendulum_demos,
        results=out,
        model="gaifo",
        steps=2_100,
        evaluations=2,
        eval_episodes=3,
        log=lambda _: None,
    )
    assert result["agent"] == "stable-baselines3 TD3, GAIfO (rse.lfo)"
    assert result["steps"] == [0, 2_100] and len(result["discriminator"]) == 2
    assert all(isinstance(r, float) for r in result["estimated_return"])
    check = result["reward_check"]
    # two discriminator phases against a barely trained agent: the held-out swing-up
    # reads as the expert's, random torques and doing nothing as the agent's
    assert check["expert"]["mean"] > 0 > max(check["random"]["mean"], check["still"]["mean"])
    assert sorted(p.name for p in out.iterdir()) == [
        "agent.zip",
        "curve.png",
        "discriminator.pt",
        "provenance.json",
        "result.json",
    ]


@pytest.mark.slow
def test_imitate_with_bco_counts_its_exploration_and_recovers_actions(tmp_path, pendulum_demos):
    result = rse.imitate(
        "Pendulum-v1",
        pendulum_demos,
        results=tmp_path / "bco",
        model="bco",
        steps=2_000,
        eval_episodes=2,
        log=lambda _: None,
    )
    # half the steps explore at random, then rounds of α = 0.1 of that: 10 rounds
    assert result["bco_pre_steps"] == 1_000 and result["bco_rounds"] == 10
    assert result["steps"] == list(range(1_000, 2_001, 100))
    assert result["reward_check"] is None and result["estimated_return"] == [None] * 11
    # the inverse dynamics model predicts the cloned policy's actions (in [-1, 1]) on
    # exploration it had not seen better than the zero guess does (RMSE ≈ 0.58 on
    # uniform actions; the cloned policy's are noisier than that or saturated)
    assert np.all(np.isfinite(result["idm_rmse_on_new"]))
    assert result["idm_rmse_on_new"][-1] < 0.3
    for kwargs, message in (
        ({"agent": "td3"}, "its own learner"),
        ({"model_file": "x.pt"}, "bco has none"),
        ({"shift": 1.0}, "not bco"),
        ({"scale": 2.0}, "bco has none"),
        ({"net_arch": (64, 64)}, "its layers are"),
    ):
        with pytest.raises(RseInputError, match=message):
            rse.imitate(
                "Pendulum-v1", pendulum_demos, results=tmp_path / "x", model="bco", **kwargs
            )
    with pytest.raises(RseInputError, match="replay: --agent one of ddpg"):
        rse.imitate(
            "Pendulum-v1", pendulum_demos, results=tmp_path / "x", model="gaifo", agent="a2c"
        )


def _minari_dataset(dataset_id: str, env: gym.Env, episodes: list[tuple]) -> None:
    """A Minari dataset written by Minari itself (``create_dataset_from_buffers``: its
    ``DataCollector`` needs jax, which the lock does not hold)."""
    import minari
    from minari.data_collector.episode_buffer import EpisodeBuffer

    buffers = [
        EpisodeBuffer(
            id=i,
            observations=obs,
            actions=acts,
            rewards=[0.0] * len(acts),
            terminations=[False] * len(acts),
            truncations=[False] * (len(acts) - 1) + [True],
            infos={},
        )
        for i, (obs, acts) in enumerate(episodes)
    ]
    with warnings.catch_warnings():  # that no author, description, code link is given
        warnings.simplefilter("ignore", UserWarning)
        minari.create_dataset_from_buffers(dataset_id, buffers, env=env, algorithm_name="test")


@pytest.mark.slow
def test_minari_datasets_are_demonstrations(tmp_path, monkeypatch, pendulum_demos):
    pytest.importorskip("minari")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    episodes = [(s, np.zeros((len(s) - 1, 1), np.float32)) for s in pendulum_demos.states[:4]]
    _minari_dataset("rse-test/pendulum-v0", gym.make("Pendulum-v1"), episodes)
    demos = Demos.from_minari("rse-test/pendulum-v0")
    assert demos.source == "minari:rse-test/pendulum-v0" and demos.n_episodes == 4
    for mine, theirs in zip(pendulum_demos.states, demos.states):
        np.testing.assert_array_equal(mine, theirs)
    assert demos.actions is not None and demos.actions[0].shape == (200, 1)
    with pytest.raises(RseInputError, match="not on this machine"):
        Demos.from_minari("rse-test/absent-v0")
    # Dict observations: an error naming the keys, or flattened as FlattenObservation does
    # (Minari keeps the env's spec: a registered entry point, not a class)
    gym.register("rse-test/DictObs-v0", entry_point="tests.test_imitate:_DictEnv")
    try:
        dict_env = gym.make("rse-test/DictObs-v0")
        obs = {"pos": np.full((3, 2), 0.5, np.float32), "vel": np.full((3, 1), -0.5, np.float32)}
        _minari_dataset("rse-test/dict-v0", dict_env, [(obs, np.zeros((2, 1), np.float32))])
        with pytest.raises(RseInputError, match="Dict observations.*keys pos, vel"):
            Demos.from_minari("rse-test/dict-v0")
        flat = Demos.from_minari("rse-test/dict-v0", flatten=True)
        flattened = gym.wrappers.FlattenObservation(dict_env).observation_space
        assert flat.state_shape == flattened.shape == (3,)
        np.testing.assert_array_equal(flat.states[0][0], [0.5, 0.5, -0.5])
    finally:
        del gym.registry["rse-test/DictObs-v0"]
    # and through the CLI, by id
    proc = run_cli(
        "imitate",
        "Pendulum-v1",
        "--demos",
        "minari:rse-test/pendulum-v0",
        "--results",
        str(tmp_path / "r"),
        "--steps",
        "100",
        "--evaluations",
        "2",
        "--eval-episodes",
        "1",
    )  # MINARI_DATASETS_PATH is set for it too
    assert proc.returncode == 0, proc.stderr
    assert json.loads((tmp_path / "r" / "result.json").read_text())["fit_episodes"] == 3


@pytest.mark.slow
def test_tensorboard_logs_the_env_and_the_estimated_reward(tmp_path, pendulum_demos):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    result = rse.imitate(
        "Pendulum-v1",
        pendulum_demos,
        results=tmp_path / "run",
        steps=1_000,
        evaluations=2,
        eval_episodes=1,
        tensorboard=tmp_path / "tb",
        log=lambda _: None,
    )
    (events,) = (tmp_path / "tb").glob("ns-seed0_1/events.out.tfevents.*")
    logged = EventAccumulator(str(events)).Reload()
    tags = set(logged.Tags()["scalars"])
    assert {"reward/env", "reward/estimated", "eval/env_return"} <= tags
    evaluations = [(e.step, e.value) for e in logged.Scalars("eval/env_return")]
    assert evaluations == [
        (s, pytest.approx(r, rel=1e-5)) for s, r in zip(result["steps"], result["env_return"])
    ]
    assert all(-1 < e.value <= 0 for e in logged.Scalars("reward/estimated"))  # tanh


@pytest.mark.parametrize(
    "env_id, expert, level",
    [
        ("CartPole-v1", "cartpole_balance", 500.0),  # the episode's limit, never falling
        ("Acrobot-v1", "acrobot_swing", -150.0),  # random: -500 (never reaching the line)
        ("MountainCarContinuous-v0", "mountain_car_pump", 85.0),  # random: below 0
        ("Pendulum-v1", "pendulum_swing_up", -400.0),  # random: about -1200
    ],
)
def test_the_scripted_classic_control_experts_do_their_task(env_id, expert, level):
    import rse.scripted_experts

    policy = getattr(rse.scripted_experts, expert)
    env = gym.make(env_id)
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        total, done = 0.0, False
        while not done:
            obs, r, terminated, truncated, _ = env.step(policy(obs))
            total += float(r)
            done = terminated or truncated
        assert total >= level, (env_id, seed, total)


@pytest.mark.slow
def test_the_controls_train_the_same_agent_on_the_envs_reward_and_on_zero(tmp_path, pendulum_demos):
    from rse.own_task_methods import _ZeroReward

    env = _ZeroReward(gym.make("Pendulum-v1"))
    rewards, infos, _ = _constant_episode(env, np.ones(1, np.float32))
    assert set(rewards) == {0.0} and all(i["env_reward"] < 0 for i in infos)
    out = {}
    for model in ("env", "zero"):
        out[model] = rse.imitate(
            "Pendulum-v1",
            pendulum_demos,
            results=tmp_path / model,
            model=model,
            agent="ppo",
            steps=4096,  # evaluated after the first of two PPO rollouts and its update
            evaluations=2,
            eval_episodes=1,
            log=lambda _: None,
        )
    assert out["env"]["agent"] == out["zero"]["agent"] == "stable-baselines3 PPO"
    assert out["zero"]["reward"] == "zero at every step"
    # the same seed: the same first evaluation (before any update), then the update on
    # zero reward (zero advantages) and on the env's reward part ways
    assert out["env"]["env_return"][0] == out["zero"]["env_return"][0]
    assert out["env"]["env_return"][1] != out["zero"]["env_return"][1]
    assert out["env"]["reward_check"] is None and out["env"]["estimated_return"] == [None] * 2


def _set_state(env: gym.Env, env_id: str, obs: np.ndarray) -> None:
    """Put a classic control env in the state its observation ``obs`` shows."""
    o = np.asarray(obs, dtype=np.float64)
    if env_id == "Pendulum-v1":  # (cos θ, sin θ, θ')
        state = [np.arctan2(o[1], o[0]), o[2]]
    elif env_id == "Acrobot-v1":  # (cos θ1, sin θ1, cos θ2, sin θ2, θ1', θ2')
        state = [np.arctan2(o[1], o[0]), np.arctan2(o[3], o[2]), o[4], o[5]]
    else:  # CartPole, MountainCarContinuous: the observation is the state
        state = o
    env.unwrapped.state = np.array(state, dtype=np.float64)


def test_the_committed_classic_control_demonstrations_replay():
    """``data/imitate/demos`` (benchmarks/classic_control.py): each episode's first
    state is its reset seed's observation, and its scripted expert, acting on each
    recorded state from that state, gives the next recorded one. One step at a time:
    run closed-loop the env drifts from the recording by the last bits that another SIMD
    level rounds otherwise (numpy's sin and cos), and a swinging pendulum grows them
    (1.2e-6 on an AVX2 EPYC, 1e-5 on an AVX-512 one, after some tens of steps). From
    the recorded state, the step's own rounding is all that differs: ``atol=1e-5``
    covers it (a state rebuilt from float32 observations); a wrong action, seed or
    policy moves the next state by 1e-3 or more."""
    from pathlib import Path

    import rse.scripted_experts as experts

    policies = {
        "CartPole-v1": experts.cartpole_balance,
        "Acrobot-v1": experts.acrobot_swing,
        "MountainCarContinuous-v0": experts.mountain_car_pump,
        "Pendulum-v1": experts.pendulum_swing_up,
    }
    files = sorted((Path(__file__).parents[1] / "data" / "imitate" / "demos").glob("*.npz"))
    if not files:
        pytest.skip("no committed classic control demonstrations")
    for path in files:
        env_id = path.stem
        demos = Demos.load(path)
        env = gym.make(env_id)
        assert demos.n_episodes == 50 and demos.seeds == tuple(range(50))
        for states, seed in zip(demos.states[:5], demos.seeds[:5]):
            obs, _ = env.reset(seed=seed)
            np.testing.assert_array_equal(states[0], obs)
            for t in range(len(states) - 1):
                _set_state(env, env_id, states[t])
                obs, *_ = env.step(policies[env_id](states[t]))
                np.testing.assert_allclose(
                    states[t + 1], obs, rtol=0, atol=1e-5, err_msg=f"{env_id} {seed} {t}"
                )


def test_gaifo_on_a_terminating_env_warns_once_what_ending_pays():
    from rse.own_task_methods import _WarnAtTermination

    env = _WarnAtTermination(gym.make("CartPole-v1"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for seed in range(3):  # three falls, one warning
            _constant_episode(env, 1, seed)
    said = [str(w.message) for w in caught if "GAIfO's reward" in str(w.message)]
    assert len(said) == 1 and "ending episodes early can pay" in said[0]


@pytest.mark.slow
def test_batched_ddpg_is_sb3_ddpg_as_imitate_runs_it(tmp_path, pendulum_demos):
    """``agent="batched_ddpg"``: stable-baselines3 DDPG's settings, the same actor before
    any update (the first evaluation equals SB3's), and it learns Pendulum on the env's
    reward in 6,000 steps (SB3's DDPG there: about −500 to −170; a random policy about
    −1,200)."""
    import stable_baselines3

    from rse.batched import GaussianNoise
    from rse.own_task_methods import ACTION_NOISE, batched_ddpg_settings

    sb3 = stable_baselines3.DDPG("MlpPolicy", "Pendulum-v1", gamma=0.99)
    settings = batched_ddpg_settings(None)
    assert settings.net_arch == tuple(sb3.policy.net_arch) == (400, 300)
    assert (settings.learning_rate, settings.buffer_size, settings.batch_size) == (
        sb3.learning_rate,
        sb3.buffer_size,
        sb3.batch_size,
    )
    assert (settings.tau, settings.gamma, settings.learning_starts) == (
        sb3.tau,
        sb3.gamma,
        sb3.learning_starts,
    )
    assert (settings.train_freq, settings.gradient_steps) == (
        sb3.train_freq.frequency,
        sb3.gradient_steps,
    )
    rngs = [np.random.default_rng(0)]
    noise = GaussianNoise(1, ACTION_NOISE)
    draws = np.concatenate([noise(rngs)[0] for _ in range(4000)])
    assert np.std(draws) == pytest.approx(ACTION_NOISE, rel=0.05)
    assert abs(np.corrcoef(draws[:-1], draws[1:])[0, 1]) < 0.05  # drawn anew each step

    common = dict(model="env", net_arch=(64, 64), evaluations=2, eval_episodes=3, seed=0)
    theirs = rse.imitate(
        "Pendulum-v1",
        pendulum_demos,
        results=tmp_path / "sb3",
        agent="ddpg",
        steps=1,
        log=lambda _: None,
        **common,
    )
    ours = rse.imitate(
        "Pendulum-v1",
        pendulum_demos,
        results=tmp_path / "ours",
        agent="batched_ddpg",
        steps=6000,
        log=lambda _: None,
        **common,
    )
    assert ours["agent"].startswith("rse.batched.BatchedDDPG") and ours["steps"] == [0, 6000]
    assert ours["env_return"][0] == pytest.approx(theirs["env_return"][0], rel=1e-6)
    assert ours["env_return"][1] > -600, ours["env_return"]

    est = rse.imitate(
        "Pendulum-v1",
        pendulum_demos,
        results=tmp_path / "ns",
        agent="batched_ddpg",
        steps=300,
        evaluations=2,
        eval_episodes=2,
        log=lambda _: None,
    )
    assert all(-400 <= r <= 0 for r in est["estimated_return"])  # tanh: 200 steps
    with pytest.raises(RseInputError, match="--tensorboard logs through stable-baselines3"):
        rse.imitate(
            "Pendulum-v1",
            pendulum_demos,
            results=tmp_path / "x",
            agent="batched_ddpg",
            tensorboard=tmp_path / "tb",
        )


@pytest.mark.slow
def test_a_reward_flat_away_from_the_demonstrations_is_named(tmp_path, pendulum_demos):
    """A scale so large that random torques and standing still are paid ψ's worst
    (tanh: −1) on every step warns that the agent gets little slope; a small one,
    where they are paid in between, does not."""
    common = dict(steps=1, evaluations=2, eval_episodes=1, log=lambda _: None)
    flat = "nearly flat away from the demonstrations: it pays random"
    with pytest.warns(UserWarning, match=flat):
        rse.imitate("Pendulum-v1", pendulum_demos, results=tmp_path / "a", scale=1e6, **common)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = rse.imitate(
            "Pendulum-v1", pendulum_demos, results=tmp_path / "b", scale=1.0, **common
        )
    assert not any("flat away" in str(w.message) for w in caught)
    assert out["reward_check"]["random"]["mean"] > -0.99  # paid in between


@pytest.mark.slow
def test_the_random_policy_rule_puts_a_random_transition_at_psis_argument_one(
    tmp_path, pendulum_demos
):
    """``scale_rule="random"``: the scale is 1 / the median error of random-policy
    episodes of the env (not the reward check's), so the check's random policy is paid
    about ψ(−1) = −tanh(1) per step, and the held-out expert more; ``"expert"``: 1 / the
    median error on the held-out demonstrations."""

    def calibrated(rule: str) -> dict:
        return rse.imitate(
            "Pendulum-v1",
            pendulum_demos,
            results=tmp_path / rule,
            scale_rule=rule,
            steps=1,
            evaluations=2,
            eval_episodes=3,
            log=lambda _: None,
        )

    out = calibrated("random")
    assert out["scale_rule"] == SCALE_RULES["random"]
    model = load_state_model(tmp_path / "random" / "model.pt")
    space = gym.make("Pendulum-v1").action_space
    space.seed(20_000)
    random = _pendulum_demos(3, lambda _: space.sample(), first_seed=20_000)
    windows, nexts, _ = random.transitions(history=1)
    median = np.median(model.prediction_error(windows, None, nexts))
    assert out["scale"] == pytest.approx(1 / median, rel=1e-5)
    check = out["reward_check"]
    assert -0.9 < check["random"]["mean"] < -0.5  # about -tanh(1) = -0.76
    assert check["expert"]["mean"] > check["random"]["mean"]
    expert = calibrated("expert")
    assert expert["scale_rule"] == SCALE_RULES["expert"]
    assert expert["scale"] == pytest.approx(1 / expert["median_held_out_error"])
    with pytest.raises(RseInputError, match="unknown scale rule"):
        rse.imitate("Pendulum-v1", pendulum_demos, results=tmp_path / "x", scale_rule="median")
    with pytest.raises(RseInputError, match="--scale-rule calibrates"):
        rse.imitate(
            "Pendulum-v1", pendulum_demos, results=tmp_path / "x", scale_rule="random", scale=1.0
        )


@pytest.mark.slow
def test_an_env_of_ones_own_by_its_module_by_import_or_as_a_function(tmp_path, pendulum_demos):
    """A user's env: gymnasium's ``module:EnvId``, ``--import MODULE`` then its id, or
    (the API) a function that makes it; a module that does not import, or an id nobody
    registered, is one error line naming it."""
    (tmp_path / "mytask.py").write_text(
        "import gymnasium as gym\n"
        "gym.register('MyPendulum-v0', entry_point='gymnasium.envs.classic_control:PendulumEnv',"
        " max_episode_steps=200)\n"
    )
    pendulum_demos.save(tmp_path / "d.npz")
    fit_state_model("ns", pendulum_demos, epochs=1, progress=False).save(tmp_path / "ns.pt")
    common = ["--demos", str(tmp_path / "d.npz"), "--model-file", str(tmp_path / "ns.pt")]
    common += ["--steps", "100", "--evaluations", "2", "--eval-episodes", "1"]
    env = {"PYTHONPATH": str(tmp_path)}
    for i, how in enumerate((["mytask:MyPendulum-v0"], ["MyPendulum-v0", "--import", "mytask"])):
        proc = run_cli("imitate", *how, *common, "--results", str(tmp_path / f"r{i}"), env=env)
        assert proc.returncode == 0, proc.stderr[-2000:]
        assert json.loads((tmp_path / f"r{i}" / "result.json").read_text())["env_id"] == how[0]
    line = _one_error_line(
        run_cli("imitate", "MyPendulum-v0", *common, "--results", str(tmp_path / "x"), env=env)
    )
    assert "unknown environment id 'MyPendulum-v0'" in line and "--import MODULE" in line
    line = _one_error_line(
        run_cli("imitate", "nomodule:X-v0", *common, "--results", str(tmp_path / "x"))
    )
    assert "cannot import module 'nomodule'" in line

    def my_pendulum() -> gym.Env:
        return gym.make("Pendulum-v1")

    result = rse.imitate(
        my_pendulum,
        pendulum_demos,
        results=tmp_path / "f",
        model_file=tmp_path / "ns.pt",
        steps=100,
        evaluations=2,
        eval_episodes=1,
        log=lambda _: None,
    )
    assert result["env_id"] == "my_pendulum"


@pytest.mark.slow
def test_the_trained_reward_and_agent_reload_and_score_as_in_training(tmp_path, pendulum_demos):
    """``rse.load_reward`` and ``rse.load_agent`` rebuild what ``imitate`` trained from
    its results folder: the reloaded agent on the reloaded reward, on the run's last
    evaluation's seeds, gets that evaluation's returns (the env's and the learned one's);
    one line per evaluation was logged while it trained."""
    from rse.rewards import EstimatedRewardWrapper

    out, lines = tmp_path / "run", []
    result = rse.imitate(
        "Pendulum-v1",
        pendulum_demos,
        results=out,
        steps=300,
        seed=1,
        evaluations=2,
        eval_episodes=2,
        log=lines.append,
    )
    evaluations = [x for x in lines if x.startswith("evaluation ")]
    assert len(evaluations) == 2 and "at step 300: the env's return" in evaluations[1]
    assert (out / "agent.zip").is_file()
    reward, termination = rse.load_reward(out)
    agent = rse.load_agent(out)
    env = EstimatedRewardWrapper(gym.make("Pendulum-v1"), reward, termination=termination)
    env_total, learned_total = [], []
    # seed 1's evaluation episodes: after seed 0's (1000, 1001), none shared with them
    assert result["eval_seeds"] == [1002, 1003]
    for seed in result["eval_seeds"]:
        obs, _ = env.reset(seed=seed)
        done, r_env, r_learned = False, 0.0, 0.0
        while not done:
            obs, r, terminated, truncated, info = env.step(
                agent.predict(obs, deterministic=True)[0]
            )
            r_env, r_learned = r_env + info["env_reward"], r_learned + r
            done = terminated or truncated
        env_total.append(r_env)
        learned_total.append(r_learned)
    assert np.mean(env_total) == pytest.approx(result["env_return"][-1], rel=1e-9)
    assert np.mean(learned_total) == pytest.approx(result["estimated_return"][-1], rel=1e-9)
    with pytest.raises(RseInputError, match="not a results folder"):
        rse.load_reward(tmp_path / "nothing")


def test_evaluation_seeds_of_different_training_seeds_are_disjoint():
    """Each training seed evaluates on its own reset seeds (before, seed ``s`` played
    ``1000 + s … 1000 + s + 4``: neighbours shared 4 of 5); seed 0's are unchanged."""
    from rse.own_task_methods import evaluation_seeds

    assert evaluation_seeds(0, 5) == [1000, 1001, 1002, 1003, 1004]
    assert set(evaluation_seeds(0, 5)).isdisjoint(evaluation_seeds(1, 5))
    for episodes in (1, 2, 5, 20):
        played = [evaluation_seeds(seed, episodes) for seed in range(200)]
        assert all(len(set(s)) == episodes for s in played)
        flat = [x for s in played for x in s]
        assert len(set(flat)) == len(flat)  # no reset seed played by two training seeds
    assert evaluation_seeds(3, 5) == evaluation_seeds(3, 5)  # deterministic


def _cartpole_model(tmp_path) -> tuple[Demos, str]:
    rng = np.random.default_rng(0)
    demos = Demos.from_trajectories([rng.normal(size=(30, 4)) for _ in range(3)])
    path = tmp_path / "cartpole-ns.pt"
    fit_state_model("ns", demos, epochs=1, progress=False).save(path)
    return demos, str(path)


def test_episode_ends_are_recorded_and_the_termination_warning_names_the_options(tmp_path):
    """On CartPole (an untrained DQN falls within tens of steps): ``result.json`` holds
    each evaluation's mean episode length and its terminations, as the saved agent
    replays them on the recorded seeds; the termination warning is said once (not by
    the evaluation's wrapper and the agent's VecEnv each), naming --absorbing and
    --shift; with ``--absorbing worst`` the log and ``result.json`` give the same
    r_abs and the same terminal payment, the one the reward really pays there."""
    demos, model_file = _cartpole_model(tmp_path)
    common = dict(model_file=model_file, steps=50, evaluations=2, eval_episodes=3)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = rse.imitate(
            "CartPole-v1", demos, results=tmp_path / "a", log=lambda _: None, **common
        )
    said = [str(w.message) for w in caught if "terminated an episode" in str(w.message)]
    assert len(said) == 1, said
    assert "--absorbing worst|best" in said[0] and "--shift" in said[0]
    assert "rse.rewards.Termination" not in said[0]
    assert result["agent"] == "stable-baselines3 DQN"
    agent, env = rse.load_agent(tmp_path / "a"), gym.make("CartPole-v1")
    lengths, terminated = [], 0
    for seed in result["eval_seeds"]:
        obs, _ = env.reset(seed=seed)
        done, n = False, 0
        while not done:
            obs, _, term, trunc, _ = env.step(agent.predict(obs, deterministic=True)[0])
            done, n = term or trunc, n + 1
        lengths.append(n)
        terminated += term
    assert result["mean_episode_length"][-1] == pytest.approx(np.mean(lengths))
    assert result["terminated_episodes"][-1] == terminated == 3  # every episode fell
    assert all(n < 500 for n in lengths)  # before CartPole's limit
    assert len(result["mean_episode_length"]) == len(result["terminated_episodes"]) == 2

    lines = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        treated = rse.imitate(
            "CartPole-v1",
            demos,
            results=tmp_path / "b",
            absorbing="worst",
            log=lines.append,
            **common,
        )
    assert not [w for w in caught if "terminated an episode" in str(w.message)]
    t = treated["termination"]
    assert t["absorbing_reward"] == -1.0  # tanh's worst, r_abs per step
    assert t["at_termination"] == pytest.approx(0.99 * -1.0 / (1 - 0.99))  # −99
    [said] = [x for x in lines if x.startswith("reward: ")]
    assert f"r_abs {t['absorbing_reward']:+.3g} per step" in said
    assert f"= {t['at_termination']:+.3g}" in said
    # what the reward rebuilt from the folder pays at a terminal step is that number
    reward, termination = rse.load_reward(tmp_path / "b")
    assert termination.at_termination == pytest.approx(t["at_termination"])
    wrapped = rse.EstimatedRewardWrapper(gym.make("CartPole-v1"), reward, termination=termination)
    rewards, infos, fell = _constant_episode(wrapped, 1)
    assert fell and rewards[-1] - infos[-1]["estimated_reward"] == pytest.approx(
        t["at_termination"]
    )


@pytest.mark.integration
def test_agent_kwargs_reach_the_agent_and_a_bad_one_is_one_line(tmp_path, pendulum_demos):
    """``--agent-kwargs``: the stable-baselines3 agent is built with them (the saved one
    has them) and ``result.json`` records them; not JSON, not an object, an argument
    the agent's ``__init__`` does not take, one rse sets, or a value the agent refuses
    is one error line with exit 2, before anything is fitted or written."""
    pendulum_demos.save(tmp_path / "d.npz")
    fit_state_model("ns", pendulum_demos, epochs=1, progress=False).save(tmp_path / "ns.pt")
    common = ["imitate", "Pendulum-v1", "--demos", str(tmp_path / "d.npz")]
    common += ["--model-file", str(tmp_path / "ns.pt"), "--steps", "20", "--evaluations", "2"]
    common += ["--eval-episodes", "1"]
    given = {"learning_rate": 3e-4, "buffer_size": 1000, "learning_starts": 5, "verbose": 1}
    proc = run_cli(*common, "--results", str(tmp_path / "r"), "--agent-kwargs", json.dumps(given))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "Using cpu device" in proc.stdout  # stable-baselines3's verbose=1
    assert json.loads((tmp_path / "r" / "result.json").read_text())["agent_kwargs"] == given
    agent = rse.load_agent(tmp_path / "r")
    assert (agent.learning_rate, agent.buffer_size, agent.learning_starts) == (3e-4, 1000, 5)
    for text, message in (
        ('{"learning_rate": 3e-4', "not valid JSON"),
        ("[1, 2]", "not a JSON object"),
    ):
        line = _one_error_line(
            run_cli(*common, "--results", str(tmp_path / "x"), "--agent-kwargs", text)
        )
        assert message in line and text in line
    line = _one_error_line(
        run_cli(*common, "--results", str(tmp_path / "x"), "--agent-kwargs", '{"n_epochs": 3}')
    )
    assert "--agent-kwargs n_epochs: TD3 takes no such argument" in line
    from rse.own_task_methods import parse_agent_kwargs

    with pytest.raises(RseInputError, match="not valid JSON"):
        parse_agent_kwargs('{"tau": NaN}')
    lines = []
    for kwargs, message in (
        ({"seed": 1}, "seed: --seed sets it"),
        ({"gamma": 0.9}, "gamma: rse sets γ = 0.99"),
        ({"tensorboard_log": "tb"}, "--tensorboard sets it"),
        ({"learning_rate": "fast"}, "TD3 refuses it"),
        ({"policy_kwargs": {"net_arch": [8]}, "verbose": 0}, "--net-arch 16 sets it too"),
        ({"policy_kwargs": {"widths": [8]}}, "policy_kwargs.widths: TD3Policy takes no such"),
        ({"tau": float("inf")}, "not a JSON value"),
    ):
        with pytest.raises(RseInputError, match=message):
            rse.imitate(
                "Pendulum-v1",
                pendulum_demos,
                results=tmp_path / "x",
                net_arch=(16,),
                agent_kwargs=kwargs,
                log=lines.append,
            )
    assert lines == [] and not (tmp_path / "x").exists()  # nothing fitted, nothing written
    # the batched learner: its settings of stable-baselines3 DDPG's, and nothing else
    from rse.own_task_methods import batched_ddpg_settings

    settings = batched_ddpg_settings(None, {"learning_rate": 1e-4, "learning_starts": 7})
    assert (settings.learning_rate, settings.learning_starts) == (1e-4, 7)
    for kwargs, message in (
        ({"verbose": 1}, "batched_ddpg takes only buffer_size, learning_rate"),
        ({"tau": 2}, "tau=2: must be a number in"),
        ({"batch_size": 0.5}, "batch_size=0.5: must be an integer"),
    ):
        with pytest.raises(RseInputError, match=message):
            rse.imitate(
                "Pendulum-v1",
                pendulum_demos,
                results=tmp_path / "x",
                agent="batched_ddpg",
                agent_kwargs=kwargs,
            )
    with pytest.raises(RseInputError, match="bco trains no stable-baselines3 agent"):
        rse.imitate(
            "Pendulum-v1",
            pendulum_demos,
            results=tmp_path / "x",
            model="bco",
            agent_kwargs={"learning_rate": 1e-3},
        )


def _cells(expert, random, still) -> dict:
    cells = {
        k: {"mean": m, "low": lo, "high": hi}
        for k, (m, lo, hi) in (("expert", expert), ("random", random), ("still", still))
    }
    others = (cells["random"], cells["still"])
    cells["expert_first"] = all(cells["expert"]["low"] > c["high"] for c in others)
    return cells


def test_the_reward_checks_verdict_says_what_fails_by_the_pipelines_rule():
    """The check's line names what fails, as ``check_passes`` judges: where the expert's
    mean is highest but its interval overlaps random play's, that overlap (not "the
    expert is not first"); a lead under 1% of ψ's range; a passing check says nothing."""
    from rse.own_task_methods import _check_line, check_failures
    from rse.pipeline.reward_check import check_passes

    overlap = _cells((-0.3, -0.5, -0.1), (-0.4, -0.6, -0.2), (-0.9, -0.95, -0.85))
    line = _check_line(overlap, "tanh")
    assert line.endswith(
        "(the reward fails its check: the held-out expert's 95% interval is not above "
        "random play's)"
    )
    assert "not first" not in line and not check_passes(overlap, "tanh")
    both = _cells((-0.3, -0.5, -0.1), (-0.4, -0.6, -0.2), (-0.35, -0.45, -0.25))
    assert "above neither random play's nor standing still's" in _check_line(both, "tanh")
    close = _cells((-0.300, -0.301, -0.299), (-0.305, -0.306, -0.304), (-0.9, -0.91, -0.89))
    assert check_failures(close, "tanh") == [
        "its mean leads random play's by 0.005, less than 1% of ψ's range (0.01)"
    ]
    assert not check_passes(close, "tanh")
    below = _cells((-0.5, -0.6, -0.4), (-0.3, -0.35, -0.25), (-0.9, -0.91, -0.89))
    assert "its mean is 0.2 below random play's" in check_failures(below, "tanh")
    good = _cells((-0.1, -0.15, -0.05), (-0.7, -0.75, -0.65), (-0.8, -0.85, -0.75))
    assert check_passes(good, "tanh") and _check_line(good, "tanh").endswith("still -0.800")
    # a reward without ψ (GAIfO's discriminator): the intervals alone, no "fails its check"
    assert _check_line(overlap).endswith(
        "(the held-out expert's 95% interval is not above random play's)"
    )
    # the same rule as the pipeline's, wherever the numbers fall
    rng = np.random.default_rng(0)
    for _ in range(500):
        m = rng.uniform(-1, 0, 3)
        w = rng.uniform(0, 0.05, 3)
        cells = _cells(*[(m[i], m[i] - w[i], m[i] + w[i]) for i in range(3)])
        assert bool(check_failures(cells, "tanh")) == (not check_passes(cells, "tanh"))
