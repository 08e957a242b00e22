"""Throughput figures: env steps/s raw and with the estimated reward, DDPG (SB3 and the
batched learner side by side), DQN and A2C training steps/s, and (``--only pipeline``)
a real ``default`` batch of the DDPG experiments against its learner alone, with the
pipeline's time by part and, last, one ``pipeline over learner: X.XX (EXPERIMENT)`` line
each. Prints a markdown table per group and writes it to
``benchmarks/results-<group>.md`` (``results.md`` holds the whole table of 2026-12-14;
the book's engineering notes show them). Run on an otherwise idle machine: ``make
benchmark`` (or ``--only ddpg``)."""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from dataclasses import fields, replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.env_util import make_vec_env

import rse
from rse import EstimatedReward, EstimatedRewardWrapper, VecEstimatedReward
from rse.agents import DDPGSettings, make_ddpg, make_dqn
from rse.store import cpu_description

torch.set_num_threads(1)
ENV = "rse/ReacherFixed-v0"


def gm_model():
    rng = np.random.default_rng(0)
    states = [rng.normal(size=(101, 9)).astype(np.float32) for _ in range(4)]
    return rse.fit_state_model(
        "gm", rse.Demos.from_trajectories(states), epochs=1, batch_size=256, progress=False
    )


def env_steps_per_s(env: gym.Env, steps: int) -> float:
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, 2)).astype(np.float32)
    start = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - start)


def vec_steps_per_s(venv, steps: int) -> float:
    venv.reset()
    n = venv.num_envs
    actions = np.random.default_rng(0).uniform(-1, 1, (steps // n, n, 2)).astype(np.float32)
    start = time.perf_counter()
    for a in actions:
        venv.step(a)
    return (steps // n) * n / (time.perf_counter() - start)


def ddpg_steps_per_s(
    steps: int, net_arch: tuple[int, ...] = (400, 300), cheap_wins: bool = False, warmup: int = 1000
) -> float:
    """SB3's DDPG on the fixed reacher, one agent; ``cheap_wins``: flush-to-zero and fused
    Adam (``rse.agents.make_ddpg``'s default), else SB3 as it comes. The first
    ``warmup`` updates are not timed: Adam's moments of dead units turn subnormal only
    after a few hundred, and a shorter run would hide their cost."""
    torch.set_flush_denormal(cheap_wins)
    settings = DDPGSettings(
        net_arch=net_arch, buffer_size=steps + warmup + 200, learning_starts=100
    )
    venv = make_vec_env(ENV, n_envs=1, seed=0)
    agent = make_ddpg(venv, settings, seed=0, fast=cheap_wins)
    agent.learn(warmup + 100)
    start = time.perf_counter()
    agent.learn(steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - start)


def batched_ddpg_steps_per_s(
    steps: int, k: int, net_arch: tuple[int, ...] = (400, 300), warmup: int = 1000
) -> float:
    """``rse.batched``: K agents on K fixed reachers in one process, aggregate env steps/s
    (each agent steps its env and takes one gradient step per step, as SB3's)."""
    from rse.batched import BatchedDDPG, run_agents

    settings = DDPGSettings(
        net_arch=net_arch, buffer_size=steps + warmup + 200, learning_starts=100
    )
    envs = [gym.make(ENV) for _ in range(k)]
    agent = BatchedDDPG(9, 2, settings, seeds=range(k))
    run_agents(agent, envs, range(k), warmup + 100)
    settings_late = replace(settings, learning_starts=0)  # already past the warm-up
    agent.settings = settings_late
    start = time.perf_counter()
    run_agents(agent, envs, range(k), steps)
    return k * steps / (time.perf_counter() - start)


def ddpg_rows(steps: int) -> list[tuple[str, float]]:
    """SB3 and the batched learner side by side, both network sizes, K = 1, 7, 21."""
    rows = []
    for arch in ((400, 300), (64, 64)):
        name = "-".join(map(str, arch))
        n = steps if arch == (400, 300) else 4 * steps
        rows.append((f"SB3 DDPG {name}, as it comes", ddpg_steps_per_s(n, arch)))
        rows.append(
            (f"SB3 DDPG {name}, flush-to-zero + fused Adam", ddpg_steps_per_s(n, arch, True))
        )
        for k in (1, 7, 21):
            rows.append(
                (
                    f"batched DDPG {name}, K = {k}",
                    batched_ddpg_steps_per_s(max(n // k, 200), k, arch),
                )
            )
    return rows


def update_flop(obs_dim: int, act_dim: int, net_arch: tuple[int, ...], batch: int) -> int:
    """FLOPs of one agent's DDPG update (2 per multiply-add; GEMMs only): the target
    actor and critic, the critic and its backward (weights, and inputs past the first
    layer), then the actor, the updated critic, its backward to the action, and the
    actor's backward: per sample ``4A + 6C − A₀ − C₀`` multiply-adds for actor and critic
    layer sums ``A``, ``C`` and first layers ``A₀``, ``C₀``."""

    def macs(sizes):
        return [a * b for a, b in zip(sizes[:-1], sizes[1:])]

    actor = macs([obs_dim, *net_arch, act_dim])
    critic = macs([obs_dim + act_dim, *net_arch, 1])
    per_sample = 4 * sum(actor) + 6 * sum(critic) - actor[0] - critic[0]
    return 2 * batch * per_sample


def gemm_gflops(k: int, m: int, n: int, p: int, dtype: torch.dtype, repeats: int = 300) -> float:
    """GFLOP/s of ``torch.bmm`` on ``(k, m, n) @ (k, n, p)`` in ``dtype``."""
    a, b = torch.randn(k, m, n).to(dtype), torch.randn(k, n, p).to(dtype)
    for _ in range(30):
        torch.bmm(a, b)
    start = time.perf_counter()
    for _ in range(repeats):
        torch.bmm(a, b)
    return 2 * k * m * n * p * repeats / (time.perf_counter() - start) / 1e9


#: the profiler's ops of the batched update, by what they do
OP_GROUPS = {
    "aten::bmm": "GEMMs",
    "aten::baddbmm": "GEMMs",
    "aten::_fused_adam_": "Adam",
    "Optimizer.step#Adam.step": "Adam",
    "aten::lerp_": "Polyak averaging",
}


def batched_update_profile(k: int = 7, updates: int = 100) -> tuple[float, dict[str, float]]:
    """One batched update of ``k`` 400-300 agents, batch 64, past Adam's first 800 steps
    (its moments' denormals have set in): ms per update and each op group's share of
    the profiled self time."""
    from torch.profiler import profile

    from rse.batched import BatchedDDPG

    settings = DDPGSettings(net_arch=(400, 300), buffer_size=5000, learning_starts=0)
    agent = BatchedDDPG(9, 2, settings, seeds=range(k))
    rng = np.random.default_rng(0)
    for _ in range(3000):
        agent.buffers.add(
            rng.normal(size=(k, 9)),
            rng.uniform(-1, 1, (k, 2)),
            rng.normal(size=(k, 9)),
            rng.normal(size=k),
            np.zeros(k),
        )
    for _ in range(800):
        agent.train_step()
    start = time.perf_counter()
    for _ in range(updates):
        agent.train_step()
    ms = 1000 * (time.perf_counter() - start) / updates
    with profile() as prof:
        for _ in range(updates):
            agent.train_step()
    groups: dict[str, float] = {}
    for e in prof.key_averages():
        name = OP_GROUPS.get(e.key, "other")
        groups[name] = groups.get(name, 0.0) + e.self_cpu_time_total
    total = sum(groups.values())
    return ms, {g: t / total for g, t in sorted(groups.items(), key=lambda x: -x[1])}


def ddpg_ceiling(rows: dict[str, float]) -> str:
    """Markdown: the update's FLOPs, this core's GEMM rates, the FLOP limit they put on
    the learners, and where a batched update's time goes (K = 7, 400-300)."""
    flop = update_flop(9, 2, (400, 300), 64)
    f32 = gemm_gflops(7, 64, 400, 300, torch.float32)
    bf16 = gemm_gflops(7, 64, 400, 300, torch.bfloat16)
    limit = f32 * 1e9 / flop
    ms, shares = batched_update_profile()
    gemm_bound = 7 / (ms * shares["GEMMs"] / 1000)
    sb3, k7 = rows["SB3 DDPG 400-300, as it comes"], rows["batched DDPG 400-300, K = 7"]
    split = ", ".join(f"{g} {share:.0%}" for g, share in shares.items())
    return (
        f"\nThe ceiling (same run). One agent's update, 400-300 networks, batch 64: "
        f"{flop / 1e6:.0f} MFLOP in GEMMs. `torch.bmm` of K = 7 × (64×400 @ 400×300) runs at "
        f"{f32:.0f} GFLOP/s in float32 and {bf16:.0f} GFLOP/s in bfloat16 on this core, so "
        f"the float32 FLOP limit is {limit:,.0f} env steps/s per core: the batched "
        f"learner at K = 7 reaches {k7 / limit:.0%} of it, SB3 as it comes {sb3 / limit:.0%}. "
        f"One batched update at K = 7 takes {ms:.1f} ms ({split} of the profiled time); its "
        f"GEMMs alone, at their speed inside the update, would allow {gemm_bound:,.0f} env "
        f"steps/s ({gemm_bound / sb3:.1f}× SB3 as it comes) if everything else took no time.\n"
    )


def flappy_steps_per_s(steps: int, planner: bool = False) -> float:
    """Flappy Bird frames per second under random actions (10% flaps, so that games
    last), or with the planner deciding every frame."""
    from rse.scripted_experts import FlappyPlanner

    env = gym.make("rse/FlappyBird-v0")
    expert = FlappyPlanner()
    rng = np.random.default_rng(0)
    _, info = env.reset(seed=0)
    start = time.perf_counter()
    for _ in range(steps):
        action = expert.act(info) if planner else int(rng.random() < 0.1)
        _, _, term, trunc, info = env.step(action)
        if term or trunc:
            _, info = env.reset()
    return steps / (time.perf_counter() - start)


def dqn_steps_per_s(steps: int, with_lstm_reward: bool) -> float:
    """DQN as the Flappy `default` profile trains it, on eq. 21 or on eq. 22."""
    from rse.configs import make_config

    config = make_config("flappy", "default")
    venv = make_vec_env("rse/FlappyBird-v0", n_envs=1, seed=0)
    if with_lstm_reward:
        demos = rse.Demos.from_trajectories(
            [np.zeros((11, 4, 80, 80), np.uint8)] * 2,
            positions=[np.zeros((11, 2), np.float32)] * 2,
        )
        model = rse.fit_state_model("cnn_lstm", demos, epochs=1, progress=False)
        reward = EstimatedReward(model, psi="gaussian", scale=config.lstm_scale)
        venv = VecEstimatedReward(venv, reward, target_key="bird_position")
    agent = make_dqn(venv, replace(config.dqn, learning_starts=200), seed=0)
    agent.learn(400)  # warm up, past learning_starts
    start = time.perf_counter()
    agent.learn(steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - start)


def a2c_steps_per_s(steps: int, subprocess: bool, cnn3d_reward: bool = False) -> float:
    """A2C on Mario as the `default` profile trains it (20 envs), the envs in this
    process or in subprocesses, on eq. 24 or on the 3D-CNN's reward (eq. 28)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from rse.agents import make_a2c
    from rse.configs import make_config

    config = make_config("mario", "default")
    venv = make_vec_env(
        "rse/Mario-1-1-v0",
        n_envs=config.n_envs,
        seed=0,
        vec_env_cls=SubprocVecEnv if subprocess else DummyVecEnv,
    )
    if cnn3d_reward:
        demos = rse.Demos.from_trajectories([np.zeros((11, 4, 42, 42), np.uint8)] * 2)
        model = rse.fit_state_model("cnn3d", demos, epochs=1, progress=False)
        reward = EstimatedReward(model, psi="relu", scale=config.error_scale, offset=0.01)
        venv = VecEstimatedReward(venv, reward)
    agent = make_a2c(venv, config.a2c, seed=0)
    agent.learn(800)  # warm up
    start = time.perf_counter()
    agent.learn(steps, reset_num_timesteps=False)
    venv.close()
    return steps / (time.perf_counter() - start)


def env_rows(args) -> list[tuple[str, float]]:
    reward = EstimatedReward(gm_model(), psi="tanh", scale=100.0)
    return [
        ("env, raw (1 env)", env_steps_per_s(gym.make(ENV), args.steps)),
        (
            "env + EstimatedRewardWrapper (GM, 1 env)",
            env_steps_per_s(EstimatedRewardWrapper(gym.make(ENV), reward), args.steps),
        ),
        ("DummyVecEnv, raw (8 envs)", vec_steps_per_s(make_vec_env(ENV, n_envs=8), args.steps)),
        (
            "DummyVecEnv + VecEstimatedReward (GM, 8 envs, one model call per step)",
            vec_steps_per_s(VecEstimatedReward(make_vec_env(ENV, n_envs=8), reward), args.steps),
        ),
    ]


def flappy_rows(args) -> list[tuple[str, float]]:
    return [
        ("Flappy Bird, raw (1 env)", flappy_steps_per_s(args.steps)),
        ("Flappy Bird, the planner deciding every frame", flappy_steps_per_s(2_000, planner=True)),
        (
            "DQN on Flappy Bird, eq. 21 (`default`: batch 32 every 4 frames)",
            dqn_steps_per_s(args.dqn_steps, with_lstm_reward=False),
        ),
        (
            "DQN on Flappy Bird, eq. 22 (CNN-LSTM reward, one model call per frame)",
            dqn_steps_per_s(args.dqn_steps, with_lstm_reward=True),
        ),
    ]


def mario_rows(args) -> list[tuple[str, float]]:
    return [
        (
            "A2C on Mario, 20 envs in one process, eq. 24",
            a2c_steps_per_s(args.a2c_steps, subprocess=False),
        ),
        (
            "A2C on Mario, 20 envs in subprocesses (both cores), eq. 24",
            a2c_steps_per_s(args.a2c_steps, subprocess=True),
        ),
        (
            "A2C on Mario, 20 envs in one process, 3D-CNN reward (eq. 28)",
            a2c_steps_per_s(args.a2c_steps, subprocess=False, cnn3d_reward=True),
        ),
    ]


GROUP_ROWS = {"env": env_rows, "flappy": flappy_rows, "mario": mario_rows}

# -- the pipeline against its learner -------------------------------------------------

#: agent steps of one measured batch: at least two evaluations after the first, and
#: about a minute or more on an idle core (at the profile-cost table's rates)
PIPELINE_STEPS = {"reacher_fixed": 3_000, "reacher_random": 3_000, "mover": 12_000}


class Timers:
    """Seconds spent in named methods, each second counted once: time inside an inner
    timed call is the inner bucket's, except inside an ``inclusive`` one, which keeps
    everything it calls (an evaluation's env steps are the evaluation's)."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self.calls: dict[str, int] = {}
        self._stack: list[list[float]] = []
        self._inside_inclusive = 0

    def wrap(self, owner, attr: str, bucket: str, inclusive: bool = False):
        original = getattr(owner, attr)
        timers = self

        def timed(*args, **kwargs):
            if timers._inside_inclusive:
                return original(*args, **kwargs)
            start = time.perf_counter()
            timers._stack.append([0.0])
            timers._inside_inclusive += inclusive
            try:
                return original(*args, **kwargs)
            finally:
                timers._inside_inclusive -= inclusive
                inner = timers._stack.pop()[0]
                spent = time.perf_counter() - start
                timers.seconds[bucket] = timers.seconds.get(bucket, 0.0) + spent - inner
                timers.calls[bucket] = timers.calls.get(bucket, 0) + 1
                if timers._stack:
                    timers._stack[-1][0] += spent

        setattr(owner, attr, timed)
        return original

    def run(self, wraps: list[tuple], fn) -> float:
        """``fn()`` with each ``(owner, attr, bucket, inclusive)`` of ``wraps`` timed
        (every one restored afterwards); returns its wall time, and what no bucket holds
        goes to :attr:`seconds` as "the rest"."""
        saved = [(o, a, self.wrap(o, a, b, inclusive)) for o, a, b, inclusive in wraps]
        try:
            start = time.perf_counter()
            fn()
            total = time.perf_counter() - start
        finally:
            for owner, attr, original in saved:
                setattr(owner, attr, original)
        self.seconds["the rest"] = total - sum(self.seconds.values())
        return total


def pipeline_runs(experiment: str) -> list:
    """Seed 0 of every variant the batched learner trains."""
    from rse import pipeline
    from rse.configs import make_config

    config = make_config(experiment, "default")
    return [(v, 0) for v in config.variants if pipeline.uses_batched_learner(config, v)]


def pipeline_over_learner(experiment: str, steps: int) -> tuple[float, float, int, dict]:
    """One real ``default`` batch of ``experiment`` (seed 0 of every DDPG variant, with
    the committed store's models, the config's evaluation schedule and envs) through
    :func:`rse.pipeline.train_ddpg_agents` for ``steps`` agent steps, timed by part; then
    the same number of :meth:`BatchedDDPG.train_step` calls alone (same K, networks and
    settings, buffers pre-filled). Returns ``(pipeline s, learner s, updates, parts)``."""
    import rse.batched as batched
    from rse import pipeline
    from rse.configs import make_config

    config = make_config(experiment, "default")
    store = pipeline.store_for(config, "default", pipeline.DEFAULT_RESULTS)
    runs = pipeline_runs(experiment)
    timers = Timers()
    wraps = [
        (gym.wrappers.TimeLimit, "step", "env step", False),
        (batched.AgentRewards, "step", "reward model", False),
        (batched.AgentRewards, "settle", "reward model", False),
        (batched, "evaluate_agents", "evaluation", True),
        (batched.BatchedDDPG, "train_step", "update", False),
        (batched.BatchedDDPG, "explore", "actions", False),
        (batched.ReplayBuffers, "add", "replay add", False),
    ]
    pipeline_s = timers.run(
        wraps, lambda: pipeline.train_ddpg_agents(config, store, runs, steps, progress=False)
    )
    parts = dict(timers.seconds)
    env = pipeline.make_env(config)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    env.close()
    updates = steps - config.ddpg.learning_starts
    agent = batched.BatchedDDPG(obs_dim, act_dim, config.ddpg, [s for _, s in runs])
    rng = np.random.default_rng(0)
    k, fill = agent.k, config.ddpg.learning_starts + updates
    for _ in range(fill):
        agent.buffers.add(
            rng.normal(size=(k, obs_dim)).astype(np.float32),
            rng.uniform(-1, 1, (k, act_dim)).astype(np.float32),
            rng.normal(size=(k, obs_dim)).astype(np.float32),
            rng.normal(size=k),
            np.zeros(k),
        )
    start = time.perf_counter()
    for _ in range(updates):
        agent.train_step()
    learner = time.perf_counter() - start
    return pipeline_s, learner, updates, parts


def pipeline_rows(experiments: list[str], rates: dict) -> tuple[list[str], list[str]]:
    """The DDPG experiments' table rows and ratio lines; each one's agent steps per
    second of this core go to ``rates``."""
    rows, ratios = [], []
    for name in experiments:
        pipeline_s, learner, updates, parts = pipeline_over_learner(name, PIPELINE_STEPS[name])
        rates[name] = PIPELINE_STEPS[name] * len(pipeline_runs(name)) / pipeline_s
        share = ", ".join(f"{k} {v:.1f} s ({v / pipeline_s:.0%})" for k, v in parts.items())
        # what the ratio could reach were everything but the estimated rewards' model
        # calls free: their FLOPs are the paper's models', not overhead
        ceiling = learner / (learner + parts.get("reward model", 0.0))
        rows.append(
            f"| {name} | {PIPELINE_STEPS[name]:,} steps in {pipeline_s:.1f} s | "
            f"{updates:,} updates in {learner:.1f} s | {learner / pipeline_s:.2f} "
            f"(at most {ceiling:.2f} beside its reward model) | {share} |"
        )
        ratios.append(f"pipeline over learner: {learner / pipeline_s:.2f} ({name})")
    return rows, ratios


#: the SB3 experiments' measured run: (variant, agent steps): past ``learning_starts``
#: and an evaluation for Flappy Bird (5,000 and every 5,000), five A2C updates of 20
#: envs × 20 steps for Mario
SB3_PIPELINE = {"flappy": ("lstm", 9_000), "mario": ("cnn3d", 2_000)}


def sb3_pipeline(experiment: str) -> tuple[float, float, int, dict, str]:
    """One ``default`` run of ``experiment``'s estimated-reward variant (seed 0) through
    :func:`rse.pipeline.train_variant` for :data:`SB3_PIPELINE`'s steps, its envs in this
    process, with the committed expert and models in a scratch store, timed by part;
    then its reference alone for the same work: Flappy Bird's DQN updates on a filled
    buffer, or Mario's emulator stepping the same envs with random actions. Returns
    ``(pipeline s, reference s, reference calls, parts, what the reference is)``."""
    import shutil
    import tempfile

    import stable_baselines3.common.vec_env as sb3_vec
    from stable_baselines3.common.logger import Logger

    import rse.pipeline.training as training
    from rse import pipeline
    from rse.agents import make_agent
    from rse.configs import make_config
    from rse.store_layout import EXPERT, model_key

    variant_name, steps = SB3_PIPELINE[experiment]
    committed = make_config(experiment, "default")
    changes: dict = {f: steps for f in committed.budget_fields}
    if "subprocess_envs" in {f.name for f in fields(committed)}:
        changes["subprocess_envs"] = False
    config = replace(committed, **changes)
    source = pipeline.store_for(committed, "default", pipeline.DEFAULT_RESULTS)
    probe = pipeline.make_env(config)
    agent_class = type(make_agent(probe, config.agent_settings, 0))  # whose train to time
    probe.close()
    timers = Timers()
    wraps = [
        (sb3_vec.DummyVecEnv, "step_wait", "env step", False),
        (VecEstimatedReward, "step_wait", "reward model", False),
        (training, "policy_measure", "evaluation", True),
        (agent_class, "train", "update", False),
    ]
    with tempfile.TemporaryDirectory() as tmp:
        store = pipeline.store_for(config, "default", Path(tmp))
        for name in (EXPERT, *(model_key(m.name) for m in config.state_models)):
            shutil.copytree(source.path(name), store.path(name))
        variant = config.variant(variant_name)
        pipeline_s = timers.run(
            wraps, lambda: pipeline.train_variant(config, store, variant, 0, progress=False)
        )
    parts = dict(timers.seconds)
    venv = sb3_vec.DummyVecEnv([lambda: pipeline.make_env(config)] * config.n_envs)
    venv.seed(0)
    venv.reset()
    space = venv.action_space
    rng = np.random.default_rng(0)
    if experiment == "mario":  # the emulator alone, the same env steps
        n = timers.calls["env step"]
        start = time.perf_counter()
        for _ in range(n):
            venv.step(rng.integers(0, space.n, venv.num_envs))
        alone = time.perf_counter() - start
        venv.close()
        return pipeline_s, alone, n, parts, "emulator"
    agent = make_agent(venv, config.agent_settings, 0)  # DQN: its updates alone
    agent.set_logger(Logger(None, []))
    obs = venv.reset()
    for _ in range(2 * agent.batch_size):
        actions = rng.integers(0, space.n, venv.num_envs)
        next_obs, rewards, dones, infos = venv.step(actions)
        agent.replay_buffer.add(obs, next_obs, actions, rewards, dones, infos)
        obs = next_obs
    n = timers.calls["update"]
    start = time.perf_counter()
    for _ in range(n):
        agent.train(gradient_steps=agent.gradient_steps, batch_size=agent.batch_size)
    alone = time.perf_counter() - start
    venv.close()
    return pipeline_s, alone, n, parts, "learner"


def sb3_pipeline_rows(experiments: list[str], rates: dict) -> tuple[list[str], list[str]]:
    """Flappy Bird's and Mario's table rows and ratio lines (and rates, as
    :func:`pipeline_rows`)."""
    rows, ratios = [], []
    for name in experiments:
        pipeline_s, alone, n, parts, what = sb3_pipeline(name)
        rates[name] = SB3_PIPELINE[name][1] / pipeline_s
        share = ", ".join(f"{k} {v:.1f} s ({v / pipeline_s:.0%})" for k, v in parts.items())
        unit = "vector env steps" if what == "emulator" else "updates"
        rows.append(
            f"| {name} | {SB3_PIPELINE[name][1]:,} steps in {pipeline_s:.1f} s | {what} alone: "
            f"{n:,} {unit} in {alone:.1f} s | {alone / pipeline_s:.2f} | {share} |"
        )
        ratios.append(f"pipeline over {what}: {alone / pipeline_s:.2f} ({name})")
    return rows, ratios


def pipeline_text(experiments: list[str], rates_file: Path | None = None) -> str:
    """The group's file: one table of every experiment, then the ratio lines last. With
    ``rates_file``, each experiment's agent steps per second on this core are merged into
    it (JSON; the book's profile costs read them, ``rse.book.idle_rates``)."""
    rates: dict[str, float] = {}
    ddpg = pipeline_rows([e for e in experiments if e in PIPELINE_STEPS], rates)
    sb3 = sb3_pipeline_rows([e for e in experiments if e in SB3_PIPELINE], rates)
    load = os.getloadavg()[0]
    if rates_file is not None:
        known = json.loads(rates_file.read_text()) if rates_file.exists() else {}
        for name, rate in rates.items():
            known[name] = {
                "agent_steps_per_s": round(rate, 1),
                "measured": time.strftime("%Y-%m-%d"),
                "cpu": cpu_description(),
                "load_average": round(load, 2),
            }
        rates_file.write_text(json.dumps(dict(sorted(known.items())), indent=1) + "\n")
    lines = [
        f"Measured {time.strftime('%Y-%m-%d')} on {cpu_description()}, one torch thread, "
        f"load average {load:.2f} at the end (1.0: this process alone on its core). DDPG: "
        "`train_ddpg_agents` on seed 0 of every DDPG variant against `train_step` alone for "
        "the same updates. Flappy Bird and Mario: `train_variant` on the estimated reward, "
        "seed 0, envs in this process, against DQN's updates alone / the emulator alone.",
        "",
        "| experiment | pipeline | alone, the same work | alone / pipeline | "
        "the pipeline's time by part |",
        "|---|---|---|---|---|",
        *ddpg[0],
        *sb3[0],
        "",
        *ddpg[1],
        *sb3[1],
    ]
    return "\n".join(lines) + "\n"


def table(rows: list[tuple[str, float]], note: str = "") -> str:
    load = os.getloadavg()[0]
    lines = [
        f"Measured {time.strftime('%Y-%m-%d')} on {platform.machine()} "
        f"({platform.processor() or 'cpu'}), {os.cpu_count()} cores, one torch thread, "
        f"load average {load:.2f} at the end; torch {torch.__version__}.{note}",
        "",
        "| what | env steps/s (all agents of a process) |",
        "|---|---|",
        *(f"| {name} | {value:,.0f} |" for name, value in rows),
    ]
    return "\n".join(lines) + "\n"


#: one group of rows per results file
GROUPS = ("env", "ddpg", "flappy", "mario", "pipeline")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--only", choices=GROUPS, action="append", help="groups to run (default all)")
    p.add_argument("--steps", type=int, default=20_000)
    p.add_argument("--ddpg-steps", type=int, default=1_500)
    p.add_argument("--dqn-steps", type=int, default=2_000)
    p.add_argument("--a2c-steps", type=int, default=4_000)
    p.add_argument(
        "--experiment",
        choices=[*PIPELINE_STEPS, *SB3_PIPELINE],
        action="append",
        help="pipeline group: these experiments only (default all)",
    )
    args = p.parse_args()
    here = Path(__file__).parent
    for group in args.only or GROUPS:
        if group == "ddpg":
            rows = ddpg_rows(args.ddpg_steps)
            text = table(rows, " This process alone on its core; see the load average.")
            sb3 = dict(rows)["SB3 DDPG 400-300, as it comes"]
            ratio = dict(rows)["batched DDPG 400-300, K = 7"] / sb3
            ratio64 = (
                dict(rows)["batched DDPG 64-64, K = 21"] / dict(rows)["SB3 DDPG 64-64, as it comes"]
            )
            text += ddpg_ceiling(dict(rows))
            text += (
                f"\nbatched over SB3 as it comes: {ratio64:.2f}× (K=21, 64-64)\n"
                f"ddpg speedup over stable-baselines3: {ratio:.2f}× (K=7, 400-300)\n"
            )
        elif group == "pipeline":
            text = pipeline_text(
                args.experiment or [*PIPELINE_STEPS, *SB3_PIPELINE],
                here / "results-pipeline.json",
            )
        else:
            text = table(GROUP_ROWS[group](args))
        print(text, end="")
        (here / f"results-{group}.md").write_text(text)


if __name__ == "__main__":
    main()
