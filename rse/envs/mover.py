"""The point mover with an obstacle of paper §4.2 (Fig. 4)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

#: Half side of the square arena.
ARENA = 1.0
#: Position change per unit action (position control).
STEP_GAIN = 0.02
#: Radius of the obstacle disc the point cannot enter.
OBSTACLE_RADIUS = 0.15
#: Distance to the target that counts as reached (for evaluation only).
REACHED = 0.05


class MoverObstacleEnv(gym.Env):
    """Move a point to a target around an obstacle (paper §4.2, Fig. 4).

    ## Description
    A point in the square ``[-1, 1]²`` with position control: each step moves it by
    ``0.02·a``. A disc obstacle of radius 0.15 blocks the way: a step that would enter it
    stops on its rim. Agent, target and obstacle start at random, the obstacle between
    agent and target often enough to matter (it is drawn near the segment joining them
    half of the time).

    ## Action space
    ``Box(-1, 1, (2,), float32)``: the position change in units of 0.02; clipped.

    ## Observation space
    ``Box((12,), float32)``, the state of §4.2: ``[p_t (2), ṗ_t (2), p_tgt (2), p_obs (2),
    p_t − p_tgt (2), p_t − p_obs (2)]`` with ``ṗ_t = p_t − p_{t−1}``.

    ## Rewards
    ``reward="dense"``: the dense reward of eq. 18, ``−‖p_t − p_tgt‖ + ‖p_t − p_obs‖``.
    By the triangle inequality it is at most ``‖p_tgt − p_obs‖``, with equality on the
    whole ray from the obstacle through the target and beyond it: eq. 18 does not prefer
    the target to any point behind it. ``reward="target"``: ``−‖p_t − p_tgt‖`` alone
    (eq. 18 without the obstacle term; an ablation), maximal at the target only. ``info`` has
    ``distance`` (to the target), ``obstacle_distance``, ``collided`` (this step hit the
    obstacle) and ``reached`` (within 0.05 of the target).

    ## Starting state
    Agent and target uniform in the arena at least 0.8 apart; obstacle at least 0.1 clear
    of both.

    ## Episode end
    Never terminates; truncated after 500 steps by the registration.

    ## Arguments
    ``reward``: ``"dense"`` (eq. 18) or ``"target"`` (above). ``render_mode``: ``None``
    or ``"rgb_array"`` (agent green, target red, obstacle pink).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}
    state_dim = 12

    def __init__(self, reward: str = "dense", render_mode: str | None = None) -> None:
        if reward not in ("dense", "target"):
            raise ValueError(f"reward must be 'dense' or 'target', got {reward!r}")
        self.reward_kind = reward
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        high = np.array([1, 1, 0.1, 0.1, 1, 1, 1, 1, 2, 2, 2, 2], dtype=np.float32) * 1.01
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        self.p = np.zeros(2)
        self.velocity = np.zeros(2)
        self.target = np.zeros(2)
        self.obstacle = np.zeros(2)

    def _sample(self, low: float = -ARENA * 0.9) -> np.ndarray:
        return self.np_random.uniform(low, -low, 2)

    def _state(self) -> np.ndarray:
        return np.concatenate(
            [
                self.p,
                self.velocity,
                self.target,
                self.obstacle,
                self.p - self.target,
                self.p - self.obstacle,
            ]
        ).astype(np.float32)

    def _info(self, collided: bool) -> dict[str, Any]:
        d = float(np.linalg.norm(self.p - self.target))
        return {
            "distance": d,
            "obstacle_distance": float(np.linalg.norm(self.p - self.obstacle)),
            "collided": collided,
            "reached": d < REACHED,
        }

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        while True:
            self.p, self.target = self._sample(), self._sample()
            if np.linalg.norm(self.p - self.target) >= 0.8:
                break
        clearance = OBSTACLE_RADIUS + 0.1
        while True:
            if self.np_random.random() < 0.5:  # on the way, with a sideways offset
                u = self.np_random.uniform(0.3, 0.7)
                normal = np.array([-(self.target - self.p)[1], (self.target - self.p)[0]])
                normal /= np.linalg.norm(normal)
                self.obstacle = self.p + u * (self.target - self.p)
                self.obstacle += normal * self.np_random.uniform(-0.1, 0.1)
            else:
                self.obstacle = self._sample()
            if (
                np.linalg.norm(self.obstacle - self.p) >= clearance
                and np.linalg.norm(self.obstacle - self.target) >= clearance
                and np.all(np.abs(self.obstacle) <= ARENA)
            ):
                break
        self.velocity = np.zeros(2)
        return self._state(), self._info(False)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(2), -1.0, 1.0)
        new = np.clip(self.p + STEP_GAIN * a, -ARENA, ARENA)
        offset = new - self.obstacle
        collided = bool(np.linalg.norm(offset) < OBSTACLE_RADIUS)
        if collided:  # stop on the rim, on the side the point came from
            new = self.obstacle + offset / max(np.linalg.norm(offset), 1e-9) * OBSTACLE_RADIUS
        self.velocity = new - self.p
        self.p = new
        info = self._info(collided)
        reward = -info["distance"]
        if self.reward_kind == "dense":
            reward += info["obstacle_distance"]  # eq. 18
        return self._state(), float(reward), False, False, info

    def render(self, size: int = 200) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        img = np.full((size, size, 3), 255, dtype=np.uint8)
        yy, xx = np.mgrid[0:size, 0:size]
        to_px = lambda p: ((p[0] + ARENA) / (2 * ARENA) * size, (ARENA - p[1]) / (2 * ARENA) * size)  # noqa: E731
        for centre, radius, colour in (
            (self.obstacle, OBSTACLE_RADIUS, (255, 105, 180)),
            (self.target, 0.04, (220, 30, 30)),
            (self.p, 0.04, (30, 170, 60)),
        ):
            cx, cy = to_px(centre)
            r = radius / (2 * ARENA) * size
            img[(xx - cx) ** 2 + (yy - cy) ** 2 <= r**2] = colour
        return img


#: the ids this module registers (collected by ``rse.envs``): id → (entry point, the
#: episode length the paper uses)
REGISTRATION = {"rse/MoverObstacle-v0": ("rse.envs.mover:MoverObstacleEnv", 500)}  # §4.2
