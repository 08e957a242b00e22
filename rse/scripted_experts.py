"""Scripted demonstrators: stand-ins for the paper's human-guided demonstrations."""

from __future__ import annotations

import numpy as np

from rse.envs.flappy import (
    BIRD_HEIGHT,
    BIRD_WIDTH,
    BIRD_X,
    PIPE_GAP,
    PIPE_SPEED,
    PIPE_WIDTH,
    advance_bird,
    crashed,
)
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


class FlappyPlanner:
    """An expert for ``rse/FlappyBird-v0``: a look-ahead search over the game's own
    physics (:func:`rse.envs.flappy.advance_bird`, :func:`~rse.envs.flappy.crashed`).

    Each frame it searches the flap / no-flap sequences of the next ``horizon`` frames,
    depth first with the pipes on screen moved as the game moves them (pipes not yet
    spawned are unknown to it), and takes the first action of a sequence that does not
    crash. It tries first the action that brings the bird toward the middle of the next
    gap. It reads the game state from ``info`` (``bird_y``, ``bird_speed``,
    ``pipe_state``), not from the pixels: a privileged demonstrator, as the paper's was a
    trained agent.

    Call it on a sequence of ``info`` dicts for actions ``(n,)``.
    """

    uses_info = True

    def __init__(self, horizon: int = 40) -> None:
        self.horizon = horizon

    def reset(self, n: int) -> None:  # stateless between frames
        pass

    def __call__(self, infos) -> np.ndarray:
        return np.array([self.act(i) for i in infos], dtype=np.int64)

    def act(self, info: dict) -> int:
        y, vy = int(info["bird_y"]), int(info["bird_speed"])
        pipes = np.asarray(info["pipe_state"], dtype=int)
        ahead = pipes[pipes[:, 0] + PIPE_WIDTH > BIRD_X - BIRD_WIDTH]
        gap = ahead[0, 1] if len(ahead) else int(pipes[-1, 1])
        target = gap + PIPE_GAP // 2 - BIRD_HEIGHT // 2 + 10  # a little below the middle
        failed: set[tuple[int, int, int]] = set()
        order = (1, 0) if y > target else (0, 1)
        for action in order:
            if self._survives(y, vy, action, 1, pipes, target, failed):
                return action
        return order[0]

    def _survives(self, y, vy, action, t, pipes, target, failed) -> bool:
        y, vy = advance_bird(y, vy, bool(action))
        moved = pipes.copy()
        moved[:, 0] += PIPE_SPEED * t
        if crashed(y, moved):
            return False
        if t >= self.horizon:
            return True
        key = (y, vy, t)
        if key in failed:
            return False
        order = (1, 0) if y > target else (0, 1)
        if any(self._survives(y, vy, a, t + 1, pipes, target, failed) for a in order):
            return True
        failed.add(key)
        return False


class MarioRunner:
    """A rule-based player of Super Mario Bros 1-1 that acts every frame on the game's
    RAM, a stand-in for the paper's human gameplay videos (§4.4).

    It runs right (right + B) and jumps (holding A for ``hold`` frames) when an enemy is
    close ahead, when it has stopped moving (a pipe or a wall), or just before one of
    1-1's three pits. Its imperfections, drawn per episode from its seed: the jump
    length, how early it jumps, and pauses (letting go of right for 5-20 frames) now and
    then. Not every episode clears the stage; the demonstrations keep those that do, as
    the paper's videos were all of cleared games.
    """

    #: the start and end x of 1-1's pits (pixels from the stage's start)
    PITS = ((1105, 1140), (1375, 1425), (2448, 2485))
    RIGHT, A, B = 128, 1, 2

    def __init__(self, seed: int, pause_rate: float = 0.004) -> None:
        self.rng = np.random.default_rng(seed)
        self.hold = int(self.rng.integers(20, 27))
        self.lead = int(self.rng.integers(24, 34))
        self.reach = int(self.rng.integers(36, 42))
        self.pause_rate = pause_rate
        self.xs: list[int] = []
        self.holding, self.released, self.paused = 0, True, 0

    def act(self, ram: np.ndarray) -> int:
        """The controller byte for this frame, from the emulator's RAM."""
        x = int(ram[0x6D]) * 256 + int(ram[0x86])
        y = int(ram[0xCE])
        on_ground = ram[0x1D] == 0
        self.xs.append(x)
        enemy = any(
            ram[0x0F + i]
            and 0 < int(ram[0x6E + i]) * 256 + int(ram[0x87 + i]) - x < self.reach
            and abs(int(ram[0xCF + i]) - y) < 40
            for i in range(5)
        )
        stuck = len(self.xs) > 10 and self.xs[-1] - self.xs[-10] < 4 and not self.paused
        pit = any(p0 - self.lead - 20 < x < p0 - self.lead + 10 for p0, _ in self.PITS)
        if self.paused:
            self.paused -= 1
        elif on_ground and not enemy and not pit and self.rng.random() < self.pause_rate:
            self.paused = int(self.rng.integers(5, 21))
        act = 0 if self.paused else self.RIGHT | self.B
        if self.holding > 0:
            act |= self.A
            self.holding -= 1
        elif on_ground and (enemy or stuck or pit) and self.released:
            act |= self.RIGHT | self.B | self.A
            self.holding, self.released, self.paused = self.hold, False, 0
        if not act & self.A:
            self.released = True
        return act


def pendulum_swing_up(obs: np.ndarray) -> np.ndarray:
    """A scripted expert of gymnasium's Pendulum-v1: energy pumping far from the top,
    PD control near it (its dynamics: θ̈ = 15 sin θ + 3u, so ½θ̇² + 15 cos θ is conserved
    without torque, 15 upright). ``(3,)`` observation → ``(1,)`` torque in [-2, 2]."""
    c, s, thdot = obs
    th = np.arctan2(s, c)
    if c > 0.9:
        u = -(12.0 * th + 2.5 * thdot)
    else:
        energy = 0.5 * thdot**2 + 15.0 * c
        u = 2.0 * np.sign(thdot) * np.sign(15.0 - energy) if abs(thdot) > 1e-3 else 2.0
    return np.array([np.clip(u, -2.0, 2.0)], np.float32)


def mountain_car_pump(obs: np.ndarray) -> np.ndarray:
    """A scripted expert of gymnasium's MountainCarContinuous-v0: full force in the
    direction of the car's velocity (energy pumping), rightwards from rest.
    ``(2,)`` observation (position, velocity) → ``(1,)`` force in [-1, 1]."""
    _, velocity = obs
    return np.array([1.0 if velocity >= 0 else -1.0], np.float32)


def cartpole_balance(obs: np.ndarray) -> int:
    """A scripted expert of gymnasium's CartPole-v1: push towards where the pole falls,
    by the sign of a PD term on its angle plus a small one on the cart's position.
    ``(4,)`` observation → action 0 (left) or 1 (right)."""
    x, x_dot, theta, theta_dot = obs
    return int(theta + 0.5 * theta_dot + 0.01 * x + 0.05 * x_dot > 0)


def acrobot_swing(obs: np.ndarray) -> int:
    """A scripted expert of gymnasium's Acrobot-v1: torque on the second joint in the
    direction of its own angular velocity, which pumps energy into the swing (the tip
    reaches the line in about 80 steps). ``(6,)`` observation (cos, sin of both angles,
    both angular velocities) → action 0 (−1 torque), 1 (none) or 2 (+1)."""
    return 2 if obs[5] > 0 else 0


def play_mario(player: MarioRunner, video: str | None = None, max_frames: int = 6000) -> dict:
    """Play 1-1 from the start, one decision per emulator frame, until Mario dies,
    reaches the flag or ``max_frames`` pass; optionally record every frame to ``video``
    (an mp4, as a gameplay video would be).

    Returns:
        ``{"frames": …, "x_pos": …, "flag_get": …, "score": …}`` of the last frame.
    """
    from rse.envs.mario import _emulator

    env = _emulator()
    env.reset()
    last: dict = {}

    def screens():
        yield env.screen.copy()  # the emulator reuses its buffer
        for frame in range(max_frames):
            _, _, terminated, truncated, info = env.step(player.act(env.ram))
            last.update(frames=frame + 1, x_pos=int(info["x_pos"]), score=int(info["score"]))
            last["flag_get"] = bool(info["flag_get"])
            yield env.screen.copy()
            if terminated or truncated:
                return

    try:
        if video is None:
            for _ in screens():
                pass
        else:
            from rse.video import write_video

            write_video(screens(), video, fps=60)
    finally:
        env.close()
    return last


def record_episodes(
    make_env,
    policy,
    seeds,
    max_steps: int,
    position_key: str | None = None,
    batch: int = 50,
    source: str = "expert rollouts",
    progress: bool = False,
    stop=None,
):
    """Record one episode of ``policy`` per reset seed as :class:`rse.Demos`.

    ``batch`` envs step together so the policy is called once per step for all of them
    (on the observations ``(n, *obs_shape)``, or on the ``info`` dicts for a scripted
    expert with ``uses_info``; a policy with ``reset(n)`` is reset at each batch's
    start). An episode ends when its env terminates or truncates, after ``max_steps``,
    or at a step whose ``info`` makes ``stop(info)`` true. States, actions (a discrete
    action as ``(1,)``, a continuous one clipped to the action space), ``info[position_key]``
    when given, and the seeds are kept.

    Every kept state is the env's own array for that step, never a row of the buffer
    that the policy reads (rows of a reused buffer are views: the first version of this
    loop kept such a view as each episode's first state, which by the end held its last
    state). ``tests/test_demos_recorded.py`` checks the result against the env: the
    first state is ``reset(seed)``'s observation, and replaying the actions from that
    seed gives every recorded state.

    Args:
        make_env: a function returning a fresh gymnasium env.
    """
    import gymnasium as gym
    from tqdm.auto import tqdm

    from rse.demos import Demos

    seeds = [int(s) for s in seeds]
    states, actions, positions = [], [], []
    uses_info = getattr(policy, "uses_info", False)
    envs = [make_env() for _ in range(min(batch, len(seeds)))]
    space = envs[0].action_space
    discrete = isinstance(space, gym.spaces.Discrete)
    for start in tqdm(range(0, len(seeds), batch), desc="demos", disable=not progress, leave=False):
        chunk = seeds[start : start + batch]
        if hasattr(policy, "reset"):
            policy.reset(len(chunk))
        resets = [env.reset(seed=s) for env, s in zip(envs, chunk)]
        ep_s = [[o] for o, _ in resets]
        ep_a: list[list[np.ndarray]] = [[] for _ in chunk]
        ep_p = [[i[position_key]] if position_key else [] for _, i in resets]
        obs = np.stack([o for o, _ in resets])  # the policy's input, rewritten every step
        infos = [i for _, i in resets]
        active = np.ones(len(chunk), dtype=bool)
        for _ in range(max_steps):
            act = policy(infos) if uses_info else policy(obs)
            for i, env in enumerate(envs[: len(chunk)]):
                if not active[i]:
                    continue
                a = act[i] if discrete else np.clip(act[i], space.low, space.high)
                o, _, terminated, truncated, info = env.step(a)
                ep_s[i].append(o)
                ep_a[i].append(np.atleast_1d(np.array(a, dtype=np.float32)))
                if position_key:
                    ep_p[i].append(info[position_key])
                obs[i], infos[i] = o, info
                active[i] = not (terminated or truncated or (stop is not None and stop(info)))
            if not active.any():
                break
        states += [np.stack(x) for x in ep_s]
        actions += [np.stack(x) for x in ep_a]
        positions += [np.stack(x) for x in ep_p] if position_key else []
    for env in envs:
        env.close()
    return Demos.from_trajectories(
        states, actions, source=source, positions=positions if position_key else None, seeds=seeds
    )
