"""Super Mario Bros 1-1 as paper §4.4 plays it (after Pathak et al. 2017).

The emulator is nes-py with gym-super-mario-bros (their package ships the game's ROM;
it never enters this repository). Install them apart from the lock's other packages:
``pip install --no-deps --ignore-requires-python nes-py==9.0.1
gym-super-mario-bros==9.1.0`` (``make venv`` does).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from rse.errors import RseInputError

#: the 14 actions of Pathak et al. (2017) (the paper's footnote 10), as NES buttons
ACTIONS: tuple[tuple[str, ...], ...] = (
    ("NOOP",),
    ("up",),
    ("down",),
    ("left",),
    ("left", "A"),
    ("left", "B"),
    ("left", "A", "B"),
    ("right",),
    ("right", "A"),
    ("right", "B"),
    ("right", "A", "B"),
    ("A",),
    ("B",),
    ("A", "B"),
)
#: the controller byte of each button (nes-py's ``JoypadSpace`` bitmap)
BUTTONS = {"right": 128, "left": 64, "down": 32, "up": 16, "B": 2, "A": 1, "NOOP": 0}
FRAME_SKIP = 6  # footnote 10: an action is repeated for six frames
FRAME_SIZE = 42  # §4.4: 42×42 gray frames
FRAME_STACK = 4  # §4.4: four of them
REWARDS = ("zero", "distance", "score")  # eq. 23, 24, 25


def action_byte(buttons: tuple[str, ...]) -> int:
    """The controller byte that presses ``buttons`` together."""
    out = 0
    for b in buttons:
        out |= BUTTONS[b]
    return out


ACTION_BYTES = tuple(action_byte(a) for a in ACTIONS)


def preprocess(screen: np.ndarray) -> np.ndarray:
    """An emulator screen ``(240, 256, 3)`` uint8 → a gray ``(42, 42)`` uint8 frame:
    luma (ITU-R 601 weights), then an area-averaging resize. Returns a new array, never
    a view of the emulator's buffer."""
    from PIL import Image

    screen = np.asarray(screen)
    if screen.ndim != 3 or screen.shape[2] != 3:
        raise ValueError(f"expected an RGB screen (H, W, 3), got shape {screen.shape}")
    gray = screen.astype(np.float32) @ np.array([0.299, 0.587, 0.114], np.float32)
    image = Image.fromarray(gray.round().clip(0, 255).astype(np.uint8))
    return np.asarray(image.resize((FRAME_SIZE, FRAME_SIZE), Image.Resampling.BOX)).copy()


def _emulator():
    try:
        from gym_super_mario_bros import SuperMarioBrosEnv, smb_env
    except ImportError as e:  # installed apart from the lock (see the module docstring)
        raise RseInputError(
            "rse/Mario-1-1-v0 needs nes-py and gym-super-mario-bros: pip install --no-deps "
            "--ignore-requires-python nes-py==9.0.1 gym-super-mario-bros==9.1.0"
        ) from e
    rom = Path(smb_env.smb1_rom_path())  # the file the emulator reads (its package's)
    if not rom.is_file():
        raise RseInputError(
            f"{rom}: the Super Mario Bros ROM is missing (it comes with gym-super-mario-bros; "
            "reinstall it, `make venv`)"
        )
    try:
        return SuperMarioBrosEnv(target=(1, 1))
    except (OSError, ValueError) as e:  # nes-py's checks of the ROM's header and size
        raise RseInputError(f"{rom}: not a usable ROM ({e})") from e


class MarioEnv(gym.Env):
    """Super Mario Bros, world 1 stage 1, from the start every episode (paper §4.4).

    ## Description
    The NES game through nes-py's emulator. Every episode starts at the beginning of
    1-1 (no checkpoints); an agent step repeats its action for 6 emulator frames.

    ## Action space
    ``Discrete(14)``: the buttons of :data:`ACTIONS` (NOOP, up, down, left, left+A,
    left+B, left+A+B, right, right+A, right+B, right+A+B, A, B, A+B).

    ## Observation space
    ``Box(0, 255, (4, 42, 42), uint8)``: the last four agent steps' screens (the last
    emulator frame of each), gray and resized to 42×42, oldest first. At reset the first
    frame fills all four.

    ## Rewards
    ``reward="distance"`` (eq. 24): the change of Mario's x position; ``"score"``
    (eq. 25): the change of the game score; ``"zero"`` (eq. 23): 0. ``info`` has
    ``x_pos`` (pixels from the stage's start), ``score``, ``flag_get``, ``life``,
    ``time`` and ``env_reward`` (gym-super-mario-bros' own shaped reward).

    ## Starting state
    The start of 1-1. The game has no randomness: every seed gives the same episode
    under the same actions (the seed is accepted for the gymnasium API).

    ## Episode end
    Terminates when Mario dies or reaches the flag. Truncated by the registration's
    ``max_episode_steps`` (1000 agent steps, 6000 frames).

    ## Arguments
    ``reward``: one of :data:`REWARDS`. ``render_mode``: ``None`` or ``"rgb_array"``
    (the last emulator screen, 240×256×3, copied).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 60 // FRAME_SKIP}

    def __init__(self, reward: str = "distance", render_mode: str | None = None) -> None:
        if reward not in REWARDS:
            raise ValueError(f"reward must be one of {REWARDS}, got {reward!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.reward, self.render_mode = reward, render_mode
        self.action_space = spaces.Discrete(len(ACTIONS))
        self.observation_space = spaces.Box(
            0, 255, (FRAME_STACK, FRAME_SIZE, FRAME_SIZE), dtype=np.uint8
        )
        self._nes = _emulator()
        self._frames = np.zeros(self.observation_space.shape, np.uint8)
        self._screen = np.zeros((240, 256, 3), np.uint8)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        screen, info = self._nes.reset()
        self._screen = np.array(screen, copy=True)  # the emulator reuses its buffer
        self._frames[:] = preprocess(self._screen)
        self._x, self._score = int(info["x_pos"]), int(info["score"])
        return self._frames.copy(), self._info(info, 0.0)

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = int(np.asarray(action).item())
        if not 0 <= a < len(ACTIONS):
            raise ValueError(f"action must be in 0..{len(ACTIONS) - 1}, got {action!r}")
        env_reward, terminated, truncated = 0.0, False, False
        for _ in range(FRAME_SKIP):
            screen, r, terminated, truncated, info = self._nes.step(ACTION_BYTES[a])
            env_reward += r
            if terminated or truncated:
                break
        self._screen = np.array(screen, copy=True)
        self._frames[:-1] = self._frames[1:]
        self._frames[-1] = preprocess(self._screen)
        x, score = int(info["x_pos"]), int(info["score"])
        reward = {"zero": 0.0, "distance": float(x - self._x), "score": float(score - self._score)}
        self._x, self._score = x, score
        return (
            self._frames.copy(),
            reward[self.reward],
            terminated,
            truncated,
            self._info(info, env_reward),
        )

    @staticmethod
    def _info(info: dict[str, Any], env_reward: float) -> dict[str, Any]:
        keys = ("x_pos", "y_pos", "score", "coins", "flag_get", "life", "time")
        return {**{k: info[k] for k in keys}, "env_reward": env_reward}

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        return self._screen.copy()

    def close(self) -> None:
        if self._nes is not None:  # nes-py refuses a second close
            self._nes.close()
            self._nes = None


def standing_still(steps: int) -> np.ndarray:
    """The observations ``(steps + 1, 4, 42, 42)`` uint8 of Mario standing still (NOOP)
    at the start of 1-1 for ``steps`` agent steps (fewer if he dies), the reset
    observation first: what §4.4 calibrates ζ of eq. 28 on."""
    env = MarioEnv(reward="zero")
    try:
        obs, _ = env.reset()
        out = [obs]
        for _ in range(steps):
            obs, _, terminated, truncated, _ = env.step(0)
            out.append(obs)
            if terminated or truncated:
                break
    finally:
        env.close()
    return np.stack(out)


#: the ids this module registers (collected by ``rse.envs``): id → (entry point,
#: episode length). §4.4 gives no length; 1000 agent steps (6000 frames) is five times
#: what clearing 1-1 takes, and within the game's own timer.
REGISTRATION = {"rse/Mario-1-1-v0": ("rse.envs.mario:MarioEnv", 1000)}
