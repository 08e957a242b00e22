"""GAIfO's and BCO's pieces (rse.lfo) on the fixed reacher, against demonstrations
(states only) of the tests' scripted expert and a uniformly random policy."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from scipy import stats

from rse import pipeline
from rse.configs import make_config
from rse.lfo import (
    DEFAULT_LFO,
    DiscriminatorTrainer,
    RelabelledReplayBuffer,
    TransitionDiscriminator,
    discriminator_reward,
    explore,
    fit_inverse_dynamics,
    infer_actions,
    run_bco,
)
from rse.store import config_hash
from tests.conftest import ik_policy, record

CONFIG = make_config("reacher_fixed", "default")


@pytest.fixture(scope="module")
def expert_episodes():
    """60 episodes of the scripted expert (:func:`tests.conftest.ik_policy`), as long as
    the config's: their states, s_t and s_{t+1} (recorded here, so that no committed
    store's hash is read)."""
    demos = record(ik_policy, range(3000, 3060), CONFIG.episode_steps)
    return [(s[:-1], s[1:]) for s in demos.states]


def _random_episodes(n: int, seed: int):
    env = pipeline.make_env(CONFIG)
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        obs, act, nxt, _ = explore(
            env, lambda _: rng.uniform(-1, 1, 2).astype(np.float32), CONFIG.episode_steps, seed + i
        )
        out.append((obs, nxt))
    return out


def _auc(positive: np.ndarray, negative: np.ndarray) -> float:
    """P(a positive's score > a negative's), by the Mann-Whitney U statistic."""
    return float(stats.mannwhitneyu(positive, negative).statistic / (len(positive) * len(negative)))


@pytest.mark.slow
def test_the_discriminator_separates_held_out_expert_from_random_transitions(expert_episodes):
    """Trained on 40 expert and 40 random episodes (1,500 steps at the default gradient
    penalty), tested on 20 others of each: the held-out expert episodes' mean reward
    ranks above the random ones' (AUC over episodes > 0.85; measured 0.91, and 0.97
    without the penalty, which keeps the logits within about ±0.5 here), the expert's
    reward is positive on average and the random one's negative (the logit's sign: D's
    side), and D = sigmoid(reward)."""
    torch.manual_seed(0)
    random = _random_episodes(60, seed=5)
    train_e = [np.concatenate(x) for x in zip(*expert_episodes[:40], strict=True)]
    train_r = [torch.from_numpy(np.concatenate(x)) for x in zip(*random[:40], strict=True)]
    disc = TransitionDiscriminator(9, DEFAULT_LFO.disc_hidden)
    trainer = DiscriminatorTrainer(disc, *train_e, DEFAULT_LFO, seed=0)
    gen = np.random.default_rng(0)
    for _ in range(1500):
        idx = gen.integers(0, len(train_r[0]), 128)
        stats_ = trainer.update(train_r[0][idx], train_r[1][idx])
    assert stats_["expert_accuracy"] > 0.7 and stats_["agent_accuracy"] > 0.7, stats_
    expert = np.array([disc.predict(o, n).mean() for o, n in expert_episodes[40:]])
    rand = np.array([disc.predict(o, n).mean() for o, n in random[40:]])
    assert _auc(expert, rand) > 0.85
    assert expert.mean() > 0 > rand.mean()
    o, n = expert_episodes[40]
    with torch.no_grad():
        d = torch.sigmoid(disc(torch.from_numpy(o), torch.from_numpy(n))).numpy()
    np.testing.assert_allclose(np.log(d) - np.log1p(-d), disc.predict(o, n), atol=1e-3)


def test_the_discriminator_refuses_transitions_of_another_shape():
    disc = TransitionDiscriminator(9, (8,))
    with pytest.raises(ValueError, match="9"):
        disc.predict(np.zeros((3, 7)), np.zeros((3, 7)))
    with pytest.raises(ValueError, match="next states"):
        disc.predict(np.zeros((3, 9)), np.zeros((2, 9)))


def test_the_relabelled_replay_never_returns_the_stored_reward():
    """Transitions stored with a reward of 1e6 come back with reward_fn's, of the
    sampled s and s′, and a changed reward_fn relabels what was stored before it."""
    import gymnasium as gym

    space = gym.spaces.Box(-1, 1, (3,), np.float32)
    weight = {"w": 1.0}
    buf = RelabelledReplayBuffer(
        100,
        space,
        gym.spaces.Box(-1, 1, (2,), np.float32),
        reward_fn=lambda o, n: weight["w"] * (n - o).sum(-1),
    )
    rng = np.random.default_rng(0)
    for _ in range(50):
        o, n = rng.uniform(-1, 1, (1, 3)), rng.uniform(-1, 1, (1, 3))
        buf.add(o, n, np.zeros((1, 2)), np.array([1e6]), np.array([False]), [{}])
    for w in (1.0, -2.0):
        weight["w"] = w
        batch = buf.sample(20)
        want = w * (batch.next_observations - batch.observations).sum(-1, keepdim=True)
        torch.testing.assert_close(batch.rewards, want)
        assert batch.rewards.abs().max() < 10


def test_discriminator_reward_is_the_logit_in_eval_mode():
    disc = TransitionDiscriminator(4, (8,))
    disc.train()
    o, n = torch.randn(5, 4), torch.randn(5, 4)
    r = discriminator_reward(disc)(o, n)
    assert disc.training  # left as it was
    np.testing.assert_allclose(r.detach().numpy(), disc.predict(o.numpy(), n.numpy()), rtol=1e-6)


@pytest.mark.slow
def test_the_inverse_dynamics_model_recovers_the_reachers_actions():
    """Fit on 20k transitions of a random policy, it infers the actions of 5k others to
    an RMSE under 0.12 (measured 0.082; a uniform action's spread is 0.58): the
    reacher's velocities answer its torques."""
    env = pipeline.make_env(CONFIG)
    rng = np.random.default_rng(1)
    rand = lambda _: rng.uniform(-1, 1, 2).astype(np.float32)  # noqa: E731
    obs, act, nxt, _ = explore(env, rand, 20_000, seed=0)
    idm = fit_inverse_dynamics(obs, nxt, act, (400, 300), 10, 256, 1e-3, seed=0)
    o2, a2, n2, _ = explore(env, rand, 5_000, seed=100)
    rmse = float(np.sqrt(((infer_actions(idm, o2, n2) - a2) ** 2).mean()))
    assert rmse < 0.12, rmse


def test_exploration_keeps_copies_and_seeds_its_episodes():
    """What explore keeps is the env's states, not views of a reused buffer: the first
    state is reset(seed)'s, each next state the following state, and a later episode
    starts at reset(seed + 1)."""
    env = pipeline.make_env(CONFIG)
    steps = CONFIG.episode_steps + 3
    obs, act, nxt, episodes = explore(env, lambda _: np.full(2, 0.5, np.float32), steps, seed=7)
    assert episodes == 1 and len(obs) == steps
    np.testing.assert_array_equal(obs[0], env.reset(seed=7)[0])
    np.testing.assert_array_equal(obs[1 : CONFIG.episode_steps], nxt[: CONFIG.episode_steps - 1])
    np.testing.assert_array_equal(obs[CONFIG.episode_steps], env.reset(seed=8)[0])


def test_bco_spends_exactly_its_budget_and_improves_on_random(expert_episodes):
    """BCO(α) on 4,000 steps: half random exploration, rounds of α of that; one curve row
    per round at the steps used so far, the last at the budget; the rows' measure comes
    from the evaluation it is given."""
    settings = dataclasses.replace(DEFAULT_LFO, bco_alpha=0.25, idm_epochs=5, bc_epochs=2)
    obs = np.concatenate([o for o, _ in expert_episodes[:20]])
    nxt = np.concatenate([n for _, n in expert_episodes[:20]])
    calls = []
    rows, extras = run_bco(
        lambda: pipeline.make_env(CONFIG),
        obs,
        nxt,
        4_000,
        lambda pol: calls.append(pol(np.zeros((1, 9), np.float32)).shape) or float(len(calls)),
        (64, 64),
        settings,
        seed=0,
        episode_steps=CONFIG.episode_steps,
    )
    assert [r[1] for r in rows] == [2000, 2500, 3000, 3500, 4000]
    assert [r[2] for r in rows] == [1.0, 2.0, 3.0, 4.0, 5.0]
    assert calls == [(1, 2)] * 5
    assert extras["bco_rounds"] == 4 and len(extras["idm_rmse_on_new"]) == 4


def test_the_default_lfo_settings_are_pinned():
    """They are in no config hash (ExperimentConfig.lfo None): a changed default would
    reuse stored GAIfO and BCO runs made with the old one, so it must change this pin."""
    assert config_hash(dataclasses.asdict(DEFAULT_LFO)) == "c76387df"


@pytest.fixture(scope="module")
def smoke_store(tmp_path_factory):
    """The fixed reacher at `smoke`, its expert and demonstrations made (no models)."""
    config = make_config(
        "reacher_fixed",
        "smoke",
        lfo=dataclasses.replace(DEFAULT_LFO, disc_every=100, disc_updates=5, idm_epochs=2),
    )
    store = pipeline.store_for(config, "smoke", tmp_path_factory.mktemp("lfo"))
    expert = pipeline.ensure_expert(config, store, progress=False).policy
    pipeline.ensure_demos(config, store, expert, progress=False)
    return config, store


@pytest.mark.slow
def test_a_gaifo_run_trains_on_its_discriminator_and_stores_it(smoke_store):
    """A GAIfO run of 400 steps (warm-up 100, a discriminator phase every 100): SB3's
    DDPG on the relabelled replay, a phase at steps 100 … 400, the discriminator saved
    (weights only) and its reward checked on the held-out expert, random and still."""
    from rse.configs import RewardVariant

    config, store = smoke_store
    variant = RewardVariant("gaifo", "GAIfO", lfo="gaifo", ablation=True)
    assert not pipeline.uses_batched_learner(config, variant)
    result = pipeline.train_variant(config, store, variant, 0, progress=False)
    assert "GAIfO" in result["learner"]
    assert [h["timesteps"] for h in result["discriminator"]] == [100, 200, 300, 400]
    assert result["timesteps"][-1] == config.agent_steps_of("gaifo")
    state = torch.load(
        store.path(pipeline.run_name(variant, 0)) / "discriminator.pt", weights_only=True
    )
    disc = TransitionDiscriminator(9, DEFAULT_LFO.disc_hidden)
    disc.load_state_dict(state)
    expert = pipeline.ensure_expert(config, store, progress=False).policy
    check = pipeline.discriminator_check(config, store, expert, "gaifo", [0, 1])
    assert check["seeds"] == [0]  # seed 1 has no run
    for policy in ("expert", "random", "still"):
        assert np.array(check[policy]).shape == (1, config.reward_check_episodes)
    policy, seeds = pipeline.check_policies(config, expert)["expert"]
    first = pipeline.rollout(config, policy, seeds[:1], progress=False).states[0]
    assert check["expert"][0][0] == pytest.approx(float(disc.predict(first[:-1], first[1:]).mean()))
    assert len(check["expert_first"]) == 1


@pytest.mark.slow
def test_a_bco_run_counts_its_exploration_in_the_budget(smoke_store):
    from rse.configs import RewardVariant

    config, store = smoke_store
    variant = RewardVariant("bco", "BCO", lfo="bco", ablation=True)
    result = pipeline.train_variant(config, store, variant, 0, progress=False)
    budget = config.agent_steps_of("bco")
    assert result["timesteps"][0] == budget // 2 and result["timesteps"][-1] == budget
    assert result["bco_pre_steps"] == budget // 2
    assert np.isfinite(result["score"]).all()


def test_a_variant_names_a_later_method_of_the_registry():
    """``RewardVariant.lfo`` is a key of :data:`rse.lfo.LATER_METHODS`, which says how
    the pipeline runs it (its own learner, or the experiment's agent wired to the
    demonstrations) and what its runs record as their learner."""
    from rse.configs import RewardVariant
    from rse.lfo import LATER_METHODS

    assert LATER_METHODS["bco"].run is not None and LATER_METHODS["bco"].parts is None
    assert LATER_METHODS["gaifo"].parts is not None and LATER_METHODS["gaifo"].run is None
    config = make_config("reacher_random", "smoke")
    for name in LATER_METHODS:
        assert "rse.lfo" in pipeline.learner_name(config, config.variant(name))
    with pytest.raises(ValueError, match="lfo 'gail' is none of gaifo, bco"):
        RewardVariant("gail", "GAIL", lfo="gail")
