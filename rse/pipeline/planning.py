"""How pending runs become tasks: DDPG runs in batches sized to the machine's memory
and processes, every other run alone; what a task needs to be placed on a cluster."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence

import numpy as np

from rse.configs import ExperimentConfig, RewardVariant
from rse.pipeline.context import make_env
from rse.pipeline.training import uses_batched_learner
from rse.replay import FrameReplayBuffer, is_frame_stack


def batches(
    runs: Sequence[tuple[RewardVariant, int]], jobs: int, max_agents: int, agent_bytes: int
) -> list[list[tuple[RewardVariant, int]]]:
    """Split runs (in order) into batches of near-equal size: as few as keep each at
    most ``max_agents`` agents and within a share of the machine's memory (half of it
    over ``jobs`` processes at ``agent_bytes`` per agent), in a multiple of ``jobs`` so
    the processes finish together."""
    if not runs:
        return []
    memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    fit = max(1, min(max_agents, int(memory / 2 / max(jobs, 1) // max(agent_bytes, 1))))
    n = -(-len(runs) // fit)
    n = min(len(runs), -(-n // jobs) * jobs)
    size = -(-len(runs) // n)
    return [list(runs[i : i + size]) for i in range(0, len(runs), size)]


#: what a task's process needs beside its replay buffers: torch, the envs, a state model
TASK_BASE_BYTES = 1 << 30


def task_memory_bytes(config: ExperimentConfig, runs: Sequence[tuple[RewardVariant, int]]) -> int:
    """The memory one task needs (to place it on a cluster): :data:`TASK_BASE_BYTES`
    plus a full replay buffer per run of it (the agent's ``buffer_size`` transitions of
    observation, next observation, action, reward and flags, or for stacks of frames a
    :class:`rse.replay.FrameReplayBuffer`), none for A2C."""
    buffer = getattr(config.agent_settings, "buffer_size", 0)
    if not buffer:
        return TASK_BASE_BYTES
    env = make_env(config)
    obs, act = env.observation_space, env.action_space
    env.close()
    flags = 4 * int(np.prod(act.shape) or 1) + 12  # action, reward, done, timeout
    if is_frame_stack(obs):  # each frame once (rse.replay)
        frames = FrameReplayBuffer.bytes_needed(buffer, obs.shape[1:], obs.shape[0])
        return TASK_BASE_BYTES + len(runs) * (frames + buffer * flags)
    per_transition = 2 * obs.dtype.itemsize * int(np.prod(obs.shape)) + flags
    return TASK_BASE_BYTES + len(runs) * buffer * per_transition


def plan_tasks(
    config: ExperimentConfig,
    todo: Sequence[tuple[RewardVariant, int]],
    workers: int,
    log: Callable[[str], None],
) -> list[tuple[list[tuple[RewardVariant, int]], bool]]:
    """The runs of ``todo`` as tasks ``(runs, batched)``: the DDPG runs of a batched
    learner in :func:`batches` for ``workers`` processes, first; every other run alone."""
    tasks = [([r], False) for r in todo if not uses_batched_learner(config, r[0])]
    batchable = [r for r in todo if uses_batched_learner(config, r[0])]
    if batchable:
        from rse.batched import ReplayBuffers

        env = make_env(config)
        per_agent = ReplayBuffers.bytes_per_agent(
            config.ddpg.buffer_size, env.observation_space.shape[0], env.action_space.shape[0]
        )
        env.close()
        by_budget: dict[int, list[tuple[RewardVariant, int]]] = {}
        for r in batchable:  # a batch's agents train for the same steps
            by_budget.setdefault(config.agent_steps_of(r[0].name), []).append(r)
        groups = [
            g
            for same in by_budget.values()
            for g in batches(same, workers, config.batch_agents, per_agent)
        ]
        log(f"  {len(batchable)} DDPG runs in {len(groups)} batches of {len(groups[0])} agents")
        tasks = [(g, True) for g in groups] + tasks
    return tasks
