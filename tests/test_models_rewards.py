import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv

from rse import EstimatedReward, EstimatedRewardWrapper, VecEstimatedReward
from rse.envs.reacher import dense_reward, sparse_reward
from rse.errors import RseInputError
from rse.models import fit_state_model, load_state_model, training_loss
from rse.rewards import normalized_score

GM_FAST = {"epochs": 15, "batch_size": 64}
EP5 = {"max_episode_steps": 5}  # short episodes, so that tests cross episode boundaries


#: kind → (fit_state_model kind, hyperparameters) of every model under test
KINDS = {
    "gm": ("gm", {}),
    "gm_action": ("gm", {"use_action": True}),
    "ns": ("ns", {}),
    "fm": ("fm", {}),
    "lstm": ("lstm", {"history": 4, "units": 32}),
    "lstm_selected": ("lstm", {"history": 4, "units": 32, "dense": 0, "target": [3, 4]}),
}


@pytest.fixture(scope="module")
def fitted(expert_demos):
    cache = {}

    def get(name):
        if name not in cache:
            kind, hyper = KINDS[name]
            cache[name] = fit_state_model(
                kind, expert_demos, seed=0, progress=False, **GM_FAST, **hyper
            )
        return cache[name]

    return get


@pytest.fixture(scope="module")
def gm(fitted):
    return fitted("gm")


def trajectory_rewards(reward: EstimatedReward, demos, history: int) -> np.ndarray:
    """Mean estimated reward of each trajectory."""
    out = []
    for s, a in zip(demos.states, demos.actions):
        windows, nexts, _ = type(demos).from_trajectories([s]).transitions(history)
        out.append(reward(windows, a, nexts).mean())
    return np.array(out)


def permutation_p_value(a: np.ndarray, b: np.ndarray, n: int = 5000, seed: int = 0) -> float:
    """One-sided p of mean(a) − mean(b) under random relabelling."""
    rng = np.random.default_rng(seed)
    observed = a.mean() - b.mean()
    pooled = np.concatenate([a, b])
    count = 0
    for _ in range(n):
        rng.shuffle(pooled)
        count += pooled[: len(a)].mean() - pooled[len(a) :].mean() >= observed
    return (count + 1) / (n + 1)


@pytest.mark.parametrize("name", list(KINDS))
def test_model_ranks_expert_above_random(name, fitted, heldout_expert_demos, random_demos):
    model = fitted(name)
    reward = EstimatedReward(model, psi="tanh", scale=10.0)
    h = max(model.history_length, 1)
    expert = trajectory_rewards(reward, heldout_expert_demos, h)
    rand = trajectory_rewards(reward, random_demos, h)
    assert permutation_p_value(expert, rand) < 0.01


@pytest.mark.parametrize("name", list(KINDS))
def test_save_load_round_trip_every_kind(name, fitted, tmp_path, expert_demos):
    model = fitted(name)
    model.save(tmp_path / "m.pt")
    back = load_state_model(tmp_path / "m.pt")
    w, n, a = expert_demos.transitions(history=max(model.history_length, 1))
    np.testing.assert_array_equal(
        model.prediction_error(w[:64], a[:64], n[:64]),
        back.prediction_error(w[:64], a[:64], n[:64]),
    )
    assert back.kind == model.kind and back.history_length == model.history_length


def test_lstm_predicts_the_selected_part(fitted, expert_demos):
    model = fitted("lstm_selected")
    w, n, a = expert_demos.transitions(history=4)
    assert model.predict(w[:5]).shape == (5, 2)
    x, y = model.inputs_and_targets(w[:5], a[:5], n[:5])
    np.testing.assert_array_equal(y, n[:5, 3:5])


@pytest.mark.parametrize("name", ["ns", "fm", "lstm"])
def test_sequence_models_reject_short_history(name, fitted, expert_demos):
    model = fitted(name)
    w, n, a = expert_demos.transitions(history=1)
    short = w[:8, :0] if model.history_length == 1 else w[:8]
    with pytest.raises(ValueError, match=f"needs a history of {model.history_length} state"):
        model.prediction_error(short, a[:8], n[:8])


def test_gm_loss_falls(gm):
    losses = gm.hyper["losses"]
    assert losses[-1] < 0.5 * losses[0]


@pytest.mark.parametrize("kind, hyper", [("gm", {}), ("gm", {"use_action": True}), ("ns", {})])
def test_training_loss_is_the_fits_loss_at_its_weights(kind, hyper, expert_demos):
    """With a learning rate too small to move the weights, the last epoch's mean loss is
    the loss of the final weights: training_loss reads the data the fit minimized over."""
    model = fit_state_model(
        kind, expert_demos, progress=False, epochs=1, batch_size=64, learning_rate=1e-12, **hyper
    )
    loss = training_loss(model, expert_demos, sample=None)
    assert loss == pytest.approx(model.hyper["losses"][-1], rel=1e-4)
    # and a sample of the transitions estimates it
    assert training_loss(model, expert_demos, sample=200) == pytest.approx(loss, rel=0.3)


def test_training_loss_with_dropout_on_averages_the_draws_the_fit_saw(expert_demos):
    """With a learning rate too small to move the weights, an LSTM with dropout: the
    last epoch's mean loss (one draw of dropout per step) is near the loss with dropout
    on, one draw at a time; the mean of many draws is below that (averaging removes
    their noise); without dropout, train mode is eval mode and the three agree."""
    kw = dict(progress=False, epochs=1, batch_size=64, learning_rate=1e-12, history=2)
    noisy = fit_state_model("lstm", expert_demos, dropout=0.5, **kw)
    torch.manual_seed(123)
    before = torch.random.get_rng_state()
    one = training_loss(noisy, expert_demos, sample=None, dropout_draws=1)
    assert torch.equal(torch.random.get_rng_state(), before)  # the caller's RNG untouched
    assert training_loss(noisy, expert_demos, sample=None, dropout_draws=1) == one  # seeded
    assert one == pytest.approx(noisy.hyper["losses"][-1], rel=0.1)
    assert training_loss(noisy, expert_demos, sample=None, dropout_draws=20) < one
    assert noisy.training is False  # left as predict leaves it
    plain = fit_state_model("lstm", expert_demos, dropout=0.0, **kw)
    eval_mode = training_loss(plain, expert_demos, sample=None)
    assert training_loss(plain, expert_demos, sample=None, dropout_draws=3) == pytest.approx(
        eval_mode, rel=1e-5
    )


def test_fit_is_seeded(expert_demos):
    a = fit_state_model("gm", expert_demos, seed=3, progress=False, epochs=1, batch_size=256)
    b = fit_state_model("gm", expert_demos, seed=3, progress=False, epochs=1, batch_size=256)
    x = expert_demos.all_states()[:50]
    np.testing.assert_array_equal(a.predict(x), b.predict(x))


def test_load_rejects_bad_files(tmp_path):
    with pytest.raises(RseInputError, match="not found"):
        load_state_model(tmp_path / "none.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a model")
    with pytest.raises(RseInputError, match="junk.pt: unreadable"):
        load_state_model(tmp_path / "junk.pt")


class Arbitrary:
    """Any class: weights_only loading must refuse to unpickle it."""


def test_load_refuses_pickled_objects(tmp_path):
    torch.save({"kind": "gm", "obj": Arbitrary()}, tmp_path / "evil.pt")
    with pytest.raises(RseInputError, match="evil.pt: unreadable"):
        load_state_model(tmp_path / "evil.pt")


def test_predict_checks_shape(gm):
    with pytest.raises(ValueError, match="expects inputs of shape"):
        gm.predict(np.zeros((3, 5)))


def test_forward_keeps_gradients(gm):
    x = torch.zeros(2, 9, requires_grad=True)
    gm(x).sum().backward()
    assert x.grad is not None and torch.any(x.grad != 0)


def test_unknown_kind_and_hyper(expert_demos):
    with pytest.raises(RseInputError, match="unknown state model 'vae'"):
        fit_state_model("vae", expert_demos)
    with pytest.raises(RseInputError, match="unknown hyperparameter"):
        fit_state_model("gm", expert_demos, widht=3)


def test_gm_action_needs_actions(expert_demos):
    from rse.demos import Demos

    no_actions = Demos.from_trajectories(list(expert_demos.states))
    with pytest.raises(RseInputError, match="needs demo actions"):
        fit_state_model("gm", no_actions, use_action=True)


@pytest.mark.parametrize(
    "psi, offset, expected",
    [
        ("tanh", 0.0, lambda e: np.tanh(-7.0 * e)),
        ("gaussian", 0.0, lambda e: np.exp(-7.0 * e**2)),
        ("gaussian_unsquared", 0.0, lambda e: np.exp(-7.0 * e)),
        ("linear", 0.0, lambda e: -7.0 * e),
        ("linear", 1.0, lambda e: 1.0 - 7.0 * e),  # eq. 27
        # eq. 28, ζ the median error's (a fixed ζ would cut all or none on another
        # processor's fit)
        ("relu", "median", None),
    ],
)
def test_psi(gm, psi, offset, expected, expert_demos):
    w, n, a = expert_demos.transitions()
    err = gm.prediction_error(w[:20], a[:20], n[:20]).astype(np.float64)
    if offset == "median":
        offset = 7.0 * float(np.median(err))
        expected = lambda e: np.maximum(0.0, offset - 7.0 * e)  # noqa: E731
    r = EstimatedReward(gm, psi=psi, scale=7.0, offset=offset)(w[:20], a[:20], n[:20])
    np.testing.assert_allclose(r, expected(err), rtol=1e-6)
    if psi == "relu":  # the threshold really cuts: some transitions pay 0, some more
        assert np.any(r == 0.0) and np.any(r > 0.0)


def test_hand_designed_rewards():
    a = np.array([[0.6, 0.8]])
    assert dense_reward(np.array([0.2]), a, weight=1.0)[0] == pytest.approx(-1.2)
    assert dense_reward(np.array([0.2]), a, weight=0.05)[0] == pytest.approx(-0.25)
    assert sparse_reward(np.array([0.2]), a, weight=1.0)[0] == pytest.approx(-np.tanh(20) - 1.0)
    assert normalized_score(0.1, worst=0.2, best=0.0) == pytest.approx(0.5)


def _run(env, actions, seed=0):
    """Step through ``actions``, resetting (unseeded, as a VecEnv does) at episode ends."""
    obs, _ = env.reset(seed=seed)
    out = []
    for act in actions:
        obs, r, term, trunc, info = env.step(act)
        out.append((obs, r, info))
        if term or trunc:
            env.reset()
    return out


def test_wrapper_replaces_reward_and_keeps_original(gm):
    acts = np.random.default_rng(0).uniform(-1, 1, (30, 2)).astype(np.float32)
    plain = _run(gym.make("rse/ReacherFixed-v0"), acts)
    reward = EstimatedReward(gm, psi="tanh", scale=100.0)
    for env_term in (None, "action_cost"):
        wrapped = _run(
            EstimatedRewardWrapper(gym.make("rse/ReacherFixed-v0"), reward, env_term), acts
        )
        for (o1, r1, _), (o2, r2, info), a in zip(plain, wrapped, acts):
            np.testing.assert_array_equal(o1, o2)
            assert info["env_reward"] == r1  # the original is kept
            expected = float(reward(o2[None, None], a[None], o2[None])[0])
            assert info["estimated_reward"] == pytest.approx(expected)
            extra = -0.05 * np.linalg.norm(np.clip(a, -1, 1)) if env_term else 0.0
            assert r2 == pytest.approx(expected + extra, abs=1e-6)  # and really replaced
            assert r2 != pytest.approx(r1)


def test_vec_wrapper_matches_single_env_wrapper(gm):
    """Two envs in one VecEnv across an episode boundary give the same rewards as the
    gymnasium wrapper, with one model call per step."""
    reward = EstimatedReward(gm, psi="tanh", scale=100.0)
    calls = []
    original = gm.prediction_error

    def counting(*args):
        calls.append(len(args[2]))
        return original(*args)

    steps = 12
    venv = VecEstimatedReward(
        make_vec_env("rse/ReacherFixed-v0", n_envs=2, seed=7, env_kwargs=EP5), reward, "action_cost"
    )
    rng = np.random.default_rng(1)
    acts = rng.uniform(-1, 1, (steps, 2, 2)).astype(np.float32)
    gm.prediction_error = counting
    try:
        venv.reset()
        vec_rewards = []
        for t in range(steps):
            _, r, _, infos = venv.step(acts[t])
            vec_rewards.append(r)
    finally:
        gm.prediction_error = original
    assert calls == [2] * steps
    for i in range(2):
        env = EstimatedRewardWrapper(gym.make("rse/ReacherFixed-v0", **EP5), reward, "action_cost")
        single = _run(env, acts[:, i], seed=7 + i)
        np.testing.assert_allclose(
            [v[i] for v in vec_rewards], [r for _, r, _ in single], rtol=1e-5, atol=1e-6
        )


def test_vec_wrapper_uses_terminal_observation(gm):
    reward = EstimatedReward(gm, psi="tanh", scale=100.0)
    env = gym.make("rse/ReacherFixed-v0", max_episode_steps=3)
    venv = VecEstimatedReward(DummyVecEnv([lambda: env]), reward)
    venv.seed(0)
    venv.reset()
    a = np.zeros((1, 2), dtype=np.float32)
    for _ in range(2):
        venv.step(a)
    obs, r, done, infos = venv.step(a)
    assert done[0]
    term = infos[0]["terminal_observation"]
    assert not np.array_equal(term, obs[0])  # obs is already the next episode's reset
    expected = reward(term[None, None], a, term[None])[0]
    assert r[0] == pytest.approx(expected, abs=1e-6)


@pytest.mark.parametrize("name", ["ns", "fm", "lstm"])
def test_residual_predictors_beat_copying(name, fitted, expert_demos, heldout_expert_demos):
    """Predicting s_{t+1} = s_t is the baseline a residual next-state model beats at
    these settings (15 epochs of 40 short episodes). The paper's direct form does not
    (its error is ~1.6-7× copying's here; the pipeline's reward check measures what that
    does to the reward on each experiment's own demonstrations)."""
    kind, hyper = KINDS[name]
    model = fit_state_model(
        kind, expert_demos, seed=0, progress=False, **GM_FAST, **hyper, residual=True
    )
    assert model.residual and not fitted(name).residual  # the paper's form is the default
    w, n, a = heldout_expert_demos.transitions(history=max(model.history_length, 1))
    error = model.prediction_error(w, a, n).mean()
    still = np.linalg.norm(n - w[:, -1], axis=-1).mean()
    assert error < 0.75 * still


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["gm", "lstm"])
def test_a_fit_cut_short_resumes_from_its_checkpoint_bitwise(
    expert_demos, tmp_path, kind, monkeypatch
):
    """A fit stopped after 2 of its 4 epochs (a session's end) and fitted again with its
    checkpoint takes only the 2 epochs left and ends with the weights and losses of one
    uninterrupted 4-epoch fit, the LSTM's dropout included, and with the first session's
    seconds; a checkpoint of another fit is refused by name."""
    steps = []
    adam_step = torch.optim.Adam.step
    monkeypatch.setattr(
        torch.optim.Adam, "step", lambda self, *a, **k: steps.append(1) or adam_step(self, *a, **k)
    )
    hyper = {"batch_size": 64, "learning_rate": 1e-3}
    whole = fit_state_model(kind, expert_demos, seed=1, progress=False, epochs=4, **hyper)
    per_epoch, steps[:] = len(steps) // 4, []
    ckpt = tmp_path / "fit.pt"
    fit_state_model(kind, expert_demos, seed=1, progress=False, epochs=2, checkpoint=ckpt, **hyper)
    steps[:] = []
    resumed = fit_state_model(
        kind, expert_demos, seed=1, progress=False, epochs=4, checkpoint=ckpt, **hyper
    )
    assert len(steps) == 2 * per_epoch  # the epochs left, not a new fit
    assert resumed.hyper["losses"] == whole.hyper["losses"]
    # the seconds of the first session are kept for the provenance's wall time
    assert whole.earlier_fit_s == 0 and resumed.earlier_fit_s > 0
    assert torch.load(ckpt, weights_only=True)["wall_time_s"] > resumed.earlier_fit_s
    for (k, a), b in zip(whole.state_dict().items(), resumed.state_dict().values()):
        assert torch.equal(a, b), k
    with pytest.raises(RseInputError, match="a checkpoint of another fit"):
        fit_state_model(
            kind, expert_demos, seed=2, progress=False, epochs=4, checkpoint=ckpt, **hyper
        )
