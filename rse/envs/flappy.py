"""Flappy Bird as the re-implementation the paper used (Lau 2017, §4.3), from pixels.

The game's rules and constants follow ``wrapped_flappy_bird.py`` of
yenchenlin/DeepLearningFlappyBird (itself after sourabhv/FlapPyBird); the drawing does
not use sprites: the bird is an ellipse in the red bird sprite's 34×24 box, pipes and
ground are solid, on black, which is what that repository's preprocessing (gray, then
threshold at 1) makes of its frames anyway. The physics is in plain functions
(:func:`advance_bird`, :func:`crashed`) so a planner can look ahead with the game's own
rules.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

SCREEN_WIDTH, SCREEN_HEIGHT = 288, 512  # Lau (2017)
FPS = 30
PIPE_GAP = 100  # PIPEGAPSIZE
BASE_Y = SCREEN_HEIGHT * 0.79  # top of the ground, 404.48
BIRD_WIDTH, BIRD_HEIGHT = 34, 24  # redbird-*.png
PIPE_WIDTH, PIPE_HEIGHT = 52, 320  # pipe-green.png
BIRD_X = int(SCREEN_WIDTH * 0.2)  # 57: the bird never moves sideways
PIPE_SPEED = -4  # pipeVelX
FLAP_SPEED = -9  # playerFlapAcc
GRAVITY = 1  # playerAccY
MAX_FALL_SPEED = 10  # playerMaxVelY
#: the gap's top is one of these plus int(BASE_Y * 0.2) (getRandomPipe)
GAP_OFFSETS = np.array([20, 30, 40, 50, 60, 70, 80, 90])
FRAME_SIZE = 80  # the observation's frames are 80×80 (§4.3)
FRAME_STACK = 4  # four consecutive frames (§4.3)

ALIVE_REWARD, PIPE_REWARD, CRASH_REWARD = 0.1, 1.0, -1.0  # eq. 21

# the bird's hit mask: an ellipse filling its box (the sprite's alpha mask is close to it)
_yy, _xx = np.mgrid[0:BIRD_HEIGHT, 0:BIRD_WIDTH]
BIRD_MASK = ((_xx + 0.5 - BIRD_WIDTH / 2) / (BIRD_WIDTH / 2)) ** 2 + (
    (_yy + 0.5 - BIRD_HEIGHT / 2) / (BIRD_HEIGHT / 2)
) ** 2 <= 1.0
# pixel centres sampled for the 80×80 frames (rows: y, columns: x)
_ROWS = ((np.arange(FRAME_SIZE) + 0.5) * SCREEN_HEIGHT / FRAME_SIZE).astype(int)
_COLS = ((np.arange(FRAME_SIZE) + 0.5) * SCREEN_WIDTH / FRAME_SIZE).astype(int)
# label → colour of the rgb_array render: background, pipe, ground, bird
_PALETTE = np.array([[20, 24, 40], [84, 180, 60], [222, 216, 149], [240, 200, 40]], np.uint8)


def advance_bird(y: int, vy: int, flap: bool) -> tuple[int, int]:
    """One frame of the bird's vertical motion (Lau's ``frame_step``): a flap sets the
    speed to −9, otherwise gravity adds 1 up to 10; the bird stops on the ground and
    cannot leave the top of the screen.

    Returns:
        ``(y, vy)`` after the frame; ``y`` is the top of the bird in pixels.
    """
    flapped = False
    if flap and y > -2 * BIRD_HEIGHT:
        vy, flapped = FLAP_SPEED, True
    if vy < MAX_FALL_SPEED and not flapped:
        vy += GRAVITY
    y += min(vy, int(BASE_Y - y - BIRD_HEIGHT))
    return max(y, 0), vy


def crashed(y: int, pipes: np.ndarray) -> bool:
    """Whether the bird at height ``y`` touches the ground or a pipe.

    Args:
        pipes: ``(n, 2)`` int array of each pipe pair's left edge x and gap top y.
    """
    if y + BIRD_HEIGHT >= BASE_Y - 1:
        return True
    for px, gap in pipes:
        left, right = max(BIRD_X, px), min(BIRD_X + BIRD_WIDTH, px + PIPE_WIDTH)
        if left >= right:
            continue
        cols = slice(left - BIRD_X, right - BIRD_X)
        # rows of the bird's box above the gap (upper pipe) or below it (lower pipe)
        above = max(0, min(BIRD_HEIGHT, gap - y))
        below = max(0, min(BIRD_HEIGHT, gap + PIPE_GAP - y))
        if BIRD_MASK[:above, cols].any() or BIRD_MASK[below:, cols].any():
            return True
    return False


class FlappyBirdEnv(gym.Env):
    """Flappy Bird from pixels (paper §4.3; the game of Lau 2017).

    ## Description
    The bird stays at x = 57 while pipe pairs scroll left at 4 px per frame; each frame
    the agent flaps or not. Screen 288×512 at 30 frames per second; gap 100 px; flap
    speed −9, gravity 1, maximum fall speed 10; two pipe pairs at the start, a new one
    when the first nears the left edge, gap tops drawn from Lau's eight heights.

    ## Action space
    ``Discrete(2)``: 0 do nothing, 1 flap.

    ## Observation space
    ``Box(0, 255, (4, 80, 80), uint8)``: the last four frames, oldest first, each the
    screen sampled at 80×80 pixel centres (rows are y), white where the bird, a pipe or
    the ground is, black elsewhere. At reset the first frame fills all four.

    ## Rewards
    Eq. 21: +0.1 per frame alive, +1 on passing a pipe (instead of +0.1), −1 on a
    crash. ``info``: ``bird_position`` (the absolute position of eq. 22: x/288, y/512 of
    the bird's top-left corner), ``bird_y`` and ``bird_speed`` (pixels, pixels per
    frame), ``pipes`` (pipes passed so far) and ``pipe_state`` (``(n, 2)`` int: left
    edge and gap top of each pipe pair on screen).

    ## Starting state
    The bird at y = 244 with speed 0; pipe pairs at x = 288 and 432 with random gaps.

    ## Episode end
    Terminates on a crash (ground or pipe). Truncated by the registration's
    ``max_episode_steps`` (2000 frames, about 50 pipes).

    ## Arguments
    ``render_mode``: ``None`` or ``"rgb_array"`` (the full 512×288 screen in colour).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": FPS}

    def __init__(self, render_mode: str | None = None) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.action_space = spaces.Discrete(2)
        self.observation_space = spaces.Box(
            0, 255, (FRAME_STACK, FRAME_SIZE, FRAME_SIZE), dtype=np.uint8
        )
        self._labels = np.zeros((SCREEN_HEIGHT, SCREEN_WIDTH), np.uint8)
        self._frames = np.zeros(self.observation_space.shape, np.uint8)

    # -- game ---------------------------------------------------------------------
    def _random_gap(self) -> int:
        return int(self.np_random.choice(GAP_OFFSETS)) + int(BASE_Y * 0.2)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.y, self.vy, self.score = int((SCREEN_HEIGHT - BIRD_HEIGHT) / 2), 0, 0
        gaps = [self._random_gap(), self._random_gap()]
        self.pipes = np.array(
            [[SCREEN_WIDTH, gaps[0]], [SCREEN_WIDTH + SCREEN_WIDTH // 2, gaps[1]]], dtype=int
        )
        frame = self._draw()
        self._frames[:] = frame
        return self._frames.copy(), self._info()

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        flap = int(np.asarray(action).item())  # an int, a numpy integer or a (1,) array
        if flap not in (0, 1):
            raise ValueError(f"action must be 0 (nothing) or 1 (flap), got {action!r}")
        reward = ALIVE_REWARD
        bird_mid = BIRD_X + BIRD_WIDTH / 2
        for px, _ in self.pipes:  # scored before anything moves, as Lau's game does
            pipe_mid = px + PIPE_WIDTH / 2
            if pipe_mid <= bird_mid < pipe_mid + 4:
                self.score += 1
                reward = PIPE_REWARD
        self.y, self.vy = advance_bird(self.y, self.vy, flap == 1)
        self.pipes[:, 0] += PIPE_SPEED
        if 0 < self.pipes[0, 0] < 5:
            self.pipes = np.vstack([self.pipes, [SCREEN_WIDTH + 10, self._random_gap()]])
        if self.pipes[0, 0] < -PIPE_WIDTH:
            self.pipes = self.pipes[1:]
        terminated = crashed(self.y, self.pipes)
        if terminated:
            reward = CRASH_REWARD
        self._frames[:-1] = self._frames[1:]
        self._frames[-1] = self._draw()
        return self._frames.copy(), reward, terminated, False, self._info()

    def _info(self) -> dict[str, Any]:
        return {
            "bird_position": np.array(
                [BIRD_X / SCREEN_WIDTH, self.y / SCREEN_HEIGHT], dtype=np.float32
            ),
            "bird_y": self.y,
            "bird_speed": self.vy,
            "pipes": self.score,
            "pipe_state": self.pipes.copy(),
        }

    # -- drawing ------------------------------------------------------------------
    def _draw(self) -> np.ndarray:
        """Label the full screen (0 background, 1 pipe, 2 ground, 3 bird) and return
        the 80×80 binary frame sampled from it."""
        lab = self._labels
        lab[:] = 0
        for px, gap in self.pipes:
            cols = slice(max(px, 0), max(min(px + PIPE_WIDTH, SCREEN_WIDTH), 0))
            lab[max(gap - PIPE_HEIGHT, 0) : max(gap, 0), cols] = 1
            lab[gap + PIPE_GAP : gap + PIPE_GAP + PIPE_HEIGHT, cols] = 1
        lab[int(BASE_Y) :, :] = 2
        box = lab[self.y : self.y + BIRD_HEIGHT, BIRD_X : BIRD_X + BIRD_WIDTH]
        box[BIRD_MASK[: box.shape[0]]] = 3
        return np.where(lab[_ROWS][:, _COLS] > 0, 255, 0).astype(np.uint8)

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        return _PALETTE[self._labels]


#: the ids this module registers (collected by ``rse.envs``): id → (entry point,
#: episode length). §4.3 gives no length; 2000 frames is about 50 pipes.
REGISTRATION = {"rse/FlappyBird-v0": ("rse.envs.flappy:FlappyBirdEnv", 2000)}
