"""The batched DDPG learner is SB3's DDPG: one update equals SB3's on the same weights and
batch, agents of a batch are independent, runs are seeded, and it learns as SB3 does."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from scipy import stats
from stable_baselines3.common.logger import configure
from stable_baselines3.common.type_aliases import ReplayBufferSamples

from rse.agents import DDPGSettings, make_ddpg
from rse.batched import AgentRewards, Batch, BatchedDDPG, evaluate_agents, run_agents
from rse.rewards import EstimatedReward

SETTINGS = DDPGSettings(net_arch=(400, 300), buffer_size=1000)


def _random_batch(rng, k: int, n: int = 64) -> Batch:
    arrays = (
        rng.normal(size=(k, n, 3)),
        rng.uniform(-1, 1, (k, n, 1)),
        rng.normal(size=(k, n, 3)),
        rng.normal(size=(k, n, 1)),
        (rng.random((k, n, 1)) < 0.1),
    )
    return Batch(*(torch.as_tensor(np.asarray(a, np.float32)) for a in arrays))


def _max_difference(agent: BatchedDDPG, k: int, model) -> float:
    layers = agent.sb3_layers(model)
    assert len(layers) == 12  # 3 layers × actor, critic and their targets
    worst = 0.0
    for w, b, lin in layers:
        worst = max(worst, float((w[k] - lin.weight.detach()).abs().max()))
        worst = max(worst, float((b[k, 0] - lin.bias.detach()).abs().max()))
    return worst


@pytest.mark.parametrize("k", [1, 3])
def test_update_equals_sb3(k):
    """Each slice of a batch of K, after 1 and after 5 updates, equals an SB3 DDPG given
    the same initial weights and minibatches (float32 tolerance)."""
    env = gym.make("Pendulum-v1")
    agent = BatchedDDPG(3, 1, SETTINGS, seeds=range(k))
    models = [make_ddpg(env, SETTINGS, seed=10 + i) for i in range(k)]
    for i, m in enumerate(models):
        agent.load_sb3(i, m)  # SB3's initial weights, not the batch's own
        m.set_logger(configure(None, []))
    rng = np.random.default_rng(0)
    for step in range(5):
        batch = _random_batch(rng, k)
        for i, m in enumerate(models):
            sample = ReplayBufferSamples(
                batch.obs[i], batch.actions[i], batch.next_obs[i], batch.dones[i], batch.rewards[i]
            )
            m.replay_buffer.sample = lambda *_, s=sample, **__: s
            m.train(gradient_steps=1, batch_size=64)
        before = [w.clone() for w in agent.actor.weights]
        agent.update(batch)
        assert any(not torch.equal(a, b) for a, b in zip(before, agent.actor.weights))
        if step in (0, 4):
            for i, m in enumerate(models):
                # float32 sums in other orders (bmm against mm): measured at most 1.4e-6
                # on AVX2 (K = 3, from the first update on); a wrong update is ~1e-3
                assert _max_difference(agent, i, m) < 5e-6


def test_actor_exports_as_sb3_actor():
    env = gym.make("Pendulum-v1")
    agent = BatchedDDPG(3, 1, SETTINGS, seeds=[0, 1])
    model = make_ddpg(env, SETTINGS, seed=0)
    model.policy.actor.load_state_dict(agent.actor_state_dict(1))
    obs = np.random.default_rng(0).normal(size=(5, 3)).astype(np.float32)
    with torch.no_grad():
        sb3 = model.policy.actor(torch.as_tensor(obs)).numpy()
    ours = np.stack([agent.predict(np.stack([o, o]))[1] for o in obs])
    np.testing.assert_allclose(ours, sb3, atol=1e-6)


def _train(seeds, steps=300, rewards=None, arch=(64, 64)):
    settings = DDPGSettings(net_arch=arch, buffer_size=1000, learning_starts=50)
    envs = [gym.make("Pendulum-v1") for _ in seeds]
    agent = BatchedDDPG(3, 1, settings, seeds=seeds)
    ends: list[tuple[int, int]] = []
    run_agents(
        agent,
        envs,
        seeds,
        steps,
        rewards,
        on_episode_end=lambda which, t: ends.extend((int(i), t) for i in which),
    )
    return agent, ends


def test_agents_of_a_batch_are_independent():
    """Agent with seed 7 alone, and in slot 2 of a batch of 4 whose other agents have
    other seeds: the same weights after 300 steps (200 updates)."""
    alone, _ = _train([7])
    batch, _ = _train([3, 11, 7, 5])
    for w_alone, w_batch in zip(
        alone.actor.params + alone.critic.params, batch.actor.params + batch.critic.params
    ):
        torch.testing.assert_close(w_batch[2], w_alone[0], atol=1e-6, rtol=0)


def test_same_seeds_same_runs():
    a, ends_a = _train([0, 1], steps=450)
    b, ends_b = _train([0, 1], steps=450)
    assert ends_a == ends_b == [(0, 200), (1, 200), (0, 400), (1, 400)]
    for x, y in zip(a.actor.params, b.actor.params):
        assert torch.equal(x, y)
    c, _ = _train([2, 1], steps=450)
    assert not torch.equal(c.actor.weights[0][0], a.actor.weights[0][0])
    assert torch.equal(c.actor.weights[0][1], a.actor.weights[0][1])


class _CountingModel:
    """A state model whose error is 0.5 everywhere, counting its calls."""

    history_length = 1

    def __init__(self) -> None:
        self.calls: list[int] = []

    def prediction_error(self, history, action, next_state):
        assert history.shape == (len(next_state), 1, 3)
        self.calls.append(len(next_state))
        return np.full(len(next_state), 0.5)


def test_each_agent_trains_on_its_own_reward():
    """Agents 0 and 2 have two rewards on one model (ψ tanh and linear): the model's
    calls serve both, many steps at a time; agent 1 has the env's; the buffers hold what
    each was paid."""
    model = _CountingModel()
    tanh = EstimatedReward(model, psi="tanh", scale=2.0)  # tanh(−1)
    linear = EstimatedReward(model, psi="linear", scale=1.0, offset=1.0)  # 1 − 0.5
    rewards = AgentRewards([(tanh, None, None), None, (linear, None, None)])
    agent, _ = _train([0, 1, 2], steps=60, rewards=rewards)
    assert sum(model.calls) == 2 * 60 and len(model.calls) < 20
    assert not agent.buffers.pending.any()
    np.testing.assert_allclose(agent.buffers.rewards[0, :60], np.tanh(-1.0), rtol=1e-6)
    np.testing.assert_allclose(agent.buffers.rewards[2, :60], 0.5)
    assert np.all(agent.buffers.rewards[1, :60] < 0)  # Pendulum's own reward


class _PerStep(AgentRewards):
    """The estimated rewards computed at every step (``rse.batched.LEARNER`` 1)."""

    def step(self, slot, env_rewards, actions, next_obs, infos):
        out, _ = super().step(slot, env_rewards, actions, next_obs, infos)
        for idx, _, _, total in self.settle():
            out[idx] = total[0]
        return out, np.zeros(len(out), bool)


class _Cost(gym.Wrapper):
    """Pendulum with an action cost in ``info`` (the reacher's r_env term)."""

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(action)
        return obs, r, term, trunc, {**info, "cost": -0.1 * float(np.square(action).sum())}


def test_rewards_computed_when_sampled_are_the_rewards_of_their_steps():
    """An LSTM's rewards (two ψ on one model, one with an info term) computed when a
    minibatch first needs them, against the same run computing them at every step: the
    same rewards in the buffers (to float32 rounding), the same agents, far fewer calls."""
    from rse.models.predictive import LSTMModel

    model = LSTMModel(3, dict(history=4, units=16, layers=2, dropout=0.0, dense=0))
    calls: list[int] = []
    predict = model.predict
    model.predict = lambda x: calls.append(len(x)) or predict(x)
    psi = EstimatedReward(model, psi="gaussian", scale=0.5)
    tanh = EstimatedReward(model, psi="tanh", scale=2.0)
    spec = [(psi, None, None), None, (tanh, "cost", None)]
    # The two runs' rewards differ in float32's last bits (batch sizes), and training
    # amplifies that: by 700 steps agent 2's actions differed by 0.26 on an AVX-512 Xeon
    # (1e-5 at 300 steps), so the run is short enough to stay within rounding.
    settings = DDPGSettings(net_arch=(32, 32), buffer_size=150, learning_starts=50, batch_size=16)
    out = []
    for kind in (AgentRewards, _PerStep):
        calls.clear()
        agent = BatchedDDPG(3, 1, settings, seeds=[0, 1, 2])
        envs = [_Cost(gym.make("Pendulum-v1")) for _ in range(3)]
        run_agents(agent, envs, [0, 1, 2], 300, kind(spec))  # the buffer is overwritten once
        out.append((agent, len(calls)))
    (deferred, n_deferred), (per_step, n_per_step) = out
    assert n_per_step == 300 and n_deferred < 300 / 3
    assert not deferred.buffers.pending.any()
    np.testing.assert_allclose(deferred.buffers.rewards, per_step.buffers.rewards, rtol=1e-5)
    assert np.abs(deferred.buffers.rewards[1] - per_step.buffers.rewards[1]).max() == 0
    for a, b in zip(deferred.actor.params, per_step.actor.params):
        torch.testing.assert_close(a, b, atol=1e-4, rtol=0)


class _Angle(gym.Wrapper):
    """Pendulum with its angle and reward in ``info`` (what evaluation reads)."""

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(action)
        return obs, r, term, trunc, {**info, "th": float(self.env.unwrapped.state[0]), "ret": r}


def test_evaluation_is_each_agents_deterministic_actor():
    """Agent 1 evaluated alone or beside agent 0: the same episodes; and they are its
    actor's (replayed here step by step with ``predict``)."""
    agent, _ = _train([0, 1], steps=60)
    envs = [_Angle(gym.make("Pendulum-v1")) for _ in range(2)]
    both = evaluate_agents(agent, [0, 1], envs, [5, 6], "th", "mean")
    one = evaluate_agents(agent, [1], envs, [5, 6], "th", "mean")
    np.testing.assert_allclose(one[0], both[1])
    env = envs[0]
    obs, _ = env.reset(seed=6)
    angles, done = [], False
    while not done:
        obs, _, term, trunc, info = env.step(2 * agent.predict(np.stack([obs, obs]))[1])
        angles.append(info["th"])
        done = term or trunc
    assert both[1, 1] == pytest.approx(np.mean(angles))


def _returns_sb3(seed: int, settings: DDPGSettings, steps: int) -> float:
    model = make_ddpg(gym.make("Pendulum-v1"), settings, seed=seed)
    model.learn(steps)
    env = gym.make("Pendulum-v1")
    total = 0.0
    for s in range(3):
        obs, _ = env.reset(seed=100 + s)
        done = False
        while not done:
            obs, r, term, trunc, _ = env.step(model.predict(obs, deterministic=True)[0])
            total += r
            done = term or trunc
    return total / 3


@pytest.mark.slow
def test_learns_pendulum_like_sb3():
    """gymnasium's Pendulum with its own reward, 5 seeds each, the same settings (64-64
    nets, stronger OU noise than §6.1's so that 6k steps suffice): the final returns of
    SB3's DDPG and of the batched learner are indistinguishable (Welch's t-test,
    p > 0.05), and both learned (mean return above −600; a random policy scores about
    −1200)."""
    settings = DDPGSettings(
        net_arch=(64, 64), buffer_size=10_000, learning_starts=500, ou_sigma=0.5
    )
    steps, seeds = 6000, list(range(5))
    sb3 = [_returns_sb3(s, settings, steps) for s in seeds]
    envs = [_Angle(gym.make("Pendulum-v1")) for _ in seeds]
    agent = BatchedDDPG(3, 1, settings, seeds=seeds)
    run_agents(agent, envs, seeds, steps)
    eval_envs = [_Angle(gym.make("Pendulum-v1")) for _ in seeds]
    ours = evaluate_agents(agent, range(5), eval_envs, [100, 101, 102], "ret", "mean").mean(1) * 200
    assert np.mean(sb3) > -600 and np.mean(ours) > -600, (sb3, ours)
    assert stats.ttest_ind(sb3, ours, equal_var=False).pvalue > 0.05, (sb3, ours)
