"""Shared fixtures: a cheap scripted reacher expert, so tests need no trained agent."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import rse  # noqa: F401  (registers the environments)
from rse.demos import Demos
from rse.scripted_experts import record_episodes

torch.set_num_threads(1)


def ik_policy(obs: np.ndarray) -> np.ndarray:
    """Steer the joints toward the inverse-kinematics solution of the target (test expert).

    Reads only the observation: elbow position p2 → θ1, θ2 from obs[2], target obs[5:7].
    """
    obs = np.atleast_2d(obs)
    p2, theta2, target = obs[:, 0:2], obs[:, 2], obs[:, 5:7]
    theta1 = np.arctan2(p2[:, 1], p2[:, 0])
    l1, l2 = 0.1, 0.11
    d2 = np.clip((target**2).sum(1), (l1 - l2) ** 2, (l1 + l2) ** 2)
    c2 = np.clip((d2 - l1**2 - l2**2) / (2 * l1 * l2), -1, 1)
    goal2 = np.arccos(c2) * np.sign(theta2 + 1e-9)
    goal1 = np.arctan2(target[:, 1], target[:, 0]) - np.arctan2(
        l2 * np.sin(goal2), l1 + l2 * np.cos(goal2)
    )
    err1 = (goal1 - theta1 + np.pi) % (2 * np.pi) - np.pi
    act = np.clip(np.stack([err1, goal2 - theta2], 1) / 0.05, -1, 1)
    return act.astype(np.float32).squeeze(0) if act.shape[0] == 1 else act.astype(np.float32)


def record(policy, seeds, steps: int = 100) -> Demos:
    """Episodes of ``policy`` on the fixed reacher, ``steps`` long (the package's
    recorder, :func:`rse.scripted_experts.record_episodes`)."""
    return record_episodes(
        lambda: gym.make("rse/ReacherFixed-v0", max_episode_steps=steps),
        policy,
        seeds,
        steps,
        batch=10,
        source="test rollouts",
    )


@pytest.fixture(scope="session")
def expert_demos() -> Demos:
    return record(ik_policy, range(40))


@pytest.fixture(scope="session")
def heldout_expert_demos() -> Demos:
    return record(ik_policy, range(1000, 1012))


@pytest.fixture(scope="session")
def random_demos() -> Demos:
    rng = np.random.default_rng(0)
    return record(
        lambda obs: rng.uniform(-1, 1, (len(obs), 2)).astype(np.float32), range(2000, 2012)
    )
