"""Scripted demonstrators: stand-ins for the paper's human-guided demonstrations."""

from __future__ import annotations

import numpy as np

from rse.envs.mover import OBSTACLE_RADIUS


class MoverGuide:
    """A scripted guide for ``rse/MoverObstacle-v0`` that plays like an imperfect person.

    It heads for the target, and when the straight line passes the obstacle it aims at a
    waypoint beside the obstacle instead (on the side it happens to be on). Its
    imperfections are drawn from its own generator: a wandering heading (an
    Ornstein-Uhlenbeck process, σ = ``heading_noise`` rad), a preferred speed per episode
    between ``min_speed`` and 1, pauses of 5-20 steps (probability ``pause_rate`` per
    step), and a clearance around the obstacle that differs from episode to episode.

    Call :meth:`reset` with the number of environments at the start of their episodes,
    then call it on observations ``(n, 12)`` (or ``(12,)``) for actions ``(n, 2)``.
    """

    def __init__(
        self,
        seed: int,
        heading_noise: float = 0.35,
        min_speed: float = 0.5,
        pause_rate: float = 0.01,
    ) -> None:
        self.rng = np.random.default_rng(seed)
        self.heading_noise, self.min_speed, self.pause_rate = heading_noise, min_speed, pause_rate
        self.reset(1)

    def reset(self, n: int) -> None:
        self.n = n
        self.heading_error = np.zeros(n)
        self.speed = self.rng.uniform(self.min_speed, 1.0, n)
        self.clearance = OBSTACLE_RADIUS + self.rng.uniform(0.05, 0.15, n)
        self.pause = np.zeros(n, dtype=int)
        self.side = np.zeros(n)  # chosen side of the obstacle, 0 until needed

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        single = obs.ndim == 1
        obs = np.atleast_2d(obs)
        if len(obs) != self.n:
            self.reset(len(obs))
        p, target, obstacle = obs[:, 0:2], obs[:, 4:6], obs[:, 6:8]
        to_target = target - p
        dist = np.linalg.norm(to_target, axis=1)
        direction = to_target / np.maximum(dist, 1e-9)[:, None]
        # does the straight line pass the obstacle ahead, closer than the clearance?
        rel = obstacle - p
        along = (rel * direction).sum(1)
        normal = np.stack([-direction[:, 1], direction[:, 0]], 1)
        across = (rel * normal).sum(1)
        blocked = (along > 0) & (along < dist) & (np.abs(across) < self.clearance)
        self.side = np.where(blocked & (self.side == 0), -np.sign(across + 1e-12), self.side)
        waypoint = obstacle + normal * (self.side * self.clearance)[:, None]
        aim = np.where(blocked[:, None], waypoint - p, to_target)
        heading = np.arctan2(aim[:, 1], aim[:, 0])
        # a person's wandering hand: OU noise on the heading
        self.heading_error += -0.15 * self.heading_error + self.heading_noise * 0.4 * (
            self.rng.standard_normal(self.n)
        )
        heading = heading + self.heading_error
        speed = self.speed * np.clip(dist / 0.1, 0.15, 1.0)  # slow down on arrival
        action = speed[:, None] * np.stack([np.cos(heading), np.sin(heading)], 1)
        near = dist < 0.03
        action[near] = np.clip(to_target[near] / 0.02, -1, 1) * 0.5
        # hesitation: now and then a pause
        start = (self.pause == 0) & (self.rng.random(self.n) < self.pause_rate)
        self.pause[start] = self.rng.integers(5, 21, start.sum())
        paused = self.pause > 0
        action[paused] = self.rng.normal(0, 0.02, (paused.sum(), 2))
        self.pause[paused] -= 1
        action = np.clip(action, -1, 1).astype(np.float32)
        return action[0] if single else action
