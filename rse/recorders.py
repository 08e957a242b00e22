"""Record your own state-only demonstrations by playing in a window.

``python -m rse.recorders mover --episodes 20 --out my_demos.npz``
``python -m rse.recorders flappy --episodes 10 --out my_flappy.npz``
``python -m rse.recorders mario --episodes 3 --out my_mario.npz``

The mover: the green point follows the mouse pointer at the env's speed (or the arrow
keys, while one is held); ``space`` ends the episode early, ``q`` or closing the window
stops and saves what was recorded. Flappy Bird: ``space`` or the up arrow flaps; an
episode ends when the bird crashes; ``q`` stops. Mario: the arrows move, ``z`` jumps,
``x`` runs; each game is also saved as a video beside the file. The file is an
``rse.Demos`` ``.npz``
(states, and the actions taken, which the paper's methods never read; for Flappy Bird
also the bird's positions, which its reward model learns to predict).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

from rse.demos import Demos
from rse.envs.mover import ARENA, STEP_GAIN

WINDOW = 500


def action_towards(p: np.ndarray, pointer: np.ndarray) -> np.ndarray:
    """The action that moves the point at ``p`` toward ``pointer`` (both arena
    coordinates), as fast as the env allows: ``(2,)`` float32 in [-1, 1]."""
    return np.clip((np.asarray(pointer) - np.asarray(p)) / STEP_GAIN, -1, 1).astype(np.float32)


def pixel_to_arena(x: float, y: float, size: int = WINDOW) -> np.ndarray:
    """Window pixel → arena coordinates (y up)."""
    return np.array([x / size * 2 * ARENA - ARENA, ARENA - y / size * 2 * ARENA])


def _window(size: tuple[int, int], caption: str):
    """pygame, a window of ``size`` and a frame clock."""
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    import pygame

    pygame.init()
    screen = pygame.display.set_mode(size)
    pygame.display.set_caption(caption)
    return pygame, screen, pygame.time.Clock()


def _quits(pygame, event) -> bool:
    """The window closed, or ``q`` pressed."""
    return event.type == pygame.QUIT or (event.type == pygame.KEYDOWN and event.key == pygame.K_q)


def record_mover(
    episodes: int,
    out: str | os.PathLike,
    seed: int = 0,
    max_steps: int | None = None,
    fps: int = 30,
) -> Demos | None:
    """Play ``episodes`` episodes of ``rse/MoverObstacle-v0`` in a pygame window and save
    them to ``out``. Returns the demonstrations (``None`` if none was completed).

    Args:
        max_steps: cut episodes shorter than the env's 500 steps.
        fps: steps per second of wall time (the paper's game runs at 30).
    """
    env = gym.make("rse/MoverObstacle-v0", render_mode="rgb_array")
    pygame, screen, clock = _window(
        (WINDOW, WINDOW), "rse: steer the green point to the red target"
    )
    keys = {
        pygame.K_LEFT: (-1, 0),
        pygame.K_RIGHT: (1, 0),
        pygame.K_UP: (0, 1),
        pygame.K_DOWN: (0, -1),
    }
    states, actions, seeds, quit_ = [], [], [], False
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        ep_s, ep_a = [obs], []
        limit = max_steps or env.spec.max_episode_steps
        for _ in range(limit):
            end = False
            for event in pygame.event.get():
                if _quits(pygame, event):
                    quit_ = True
                if event.type == pygame.KEYDOWN and event.key == pygame.K_SPACE:
                    end = True
            if quit_ or end:
                break
            pressed = pygame.key.get_pressed()
            held = [keys[k] for k in keys if pressed[k]]
            if held:
                action = np.clip(np.sum(held, axis=0), -1, 1).astype(np.float32)
            else:
                action = action_towards(obs[0:2], pixel_to_arena(*pygame.mouse.get_pos()))
            obs, _, terminated, truncated, _ = env.step(action)
            ep_s.append(obs)
            ep_a.append(action)
            frame = pygame.surfarray.make_surface(env.render().swapaxes(0, 1))
            screen.blit(pygame.transform.scale(frame, (WINDOW, WINDOW)), (0, 0))
            pygame.display.flip()
            clock.tick(fps)
            if terminated or truncated:
                break
        if len(ep_s) >= 2:
            states.append(np.stack(ep_s))
            actions.append(np.stack(ep_a))
            seeds.append(seed + episode)
        if quit_:
            break
    pygame.quit()
    env.close()
    if not states:
        return None
    demos = Demos.from_trajectories(states, actions, source="recorded by a person", seeds=seeds)
    demos.save(out)
    return demos


def record_flappy(
    episodes: int,
    out: str | os.PathLike,
    seed: int = 0,
    max_steps: int | None = None,
    fps: int = 30,
) -> Demos | None:
    """Play ``episodes`` games of ``rse/FlappyBird-v0`` in a pygame window (``space`` or
    up flaps) and save frames, actions and the bird's positions to ``out``. Returns the
    demonstrations (``None`` if none was recorded).

    Args:
        max_steps: cut games shorter than the env's 2000 frames.
        fps: frames per second of wall time (the game's own speed is 30).
    """
    from rse.envs.flappy import SCREEN_HEIGHT, SCREEN_WIDTH

    env = gym.make("rse/FlappyBird-v0", render_mode="rgb_array")
    pygame, screen, clock = _window((SCREEN_WIDTH, SCREEN_HEIGHT), "rse: space flaps")
    states, actions, positions, seeds, quit_ = [], [], [], [], False
    for episode in range(episodes):
        obs, info = env.reset(seed=seed + episode)
        ep_s, ep_a, ep_p = [obs], [], [info["bird_position"]]
        for _ in range(max_steps or env.spec.max_episode_steps):
            flap = 0
            for event in pygame.event.get():
                if _quits(pygame, event):
                    quit_ = True
                if event.type == pygame.KEYDOWN and event.key in (pygame.K_SPACE, pygame.K_UP):
                    flap = 1
            if quit_:
                break
            obs, _, terminated, truncated, info = env.step(flap)
            ep_s.append(obs)
            ep_a.append([flap])
            ep_p.append(info["bird_position"])
            screen.blit(pygame.surfarray.make_surface(env.render().swapaxes(0, 1)), (0, 0))
            pygame.display.flip()
            clock.tick(fps)
            if terminated or truncated:
                break
        if len(ep_s) >= 2:
            states.append(np.stack(ep_s))
            actions.append(np.array(ep_a, dtype=np.float32))
            positions.append(np.stack(ep_p))
            seeds.append(seed + episode)
        if quit_:
            break
    pygame.quit()
    env.close()
    if not states:
        return None
    demos = Demos.from_trajectories(
        states, actions, source="recorded by a person", positions=positions, seeds=seeds
    )
    demos.save(out)
    return demos


def record_mario(
    episodes: int,
    out: str | os.PathLike,
    seed: int = 0,
    max_steps: int | None = None,
    fps: int = 60,
    frame_skip: int = 6,
) -> Demos | None:
    """Play Super Mario Bros 1-1 in a pygame window (arrows move, ``z`` jumps (A), ``x``
    runs (B), ``q`` stops), one game per episode, and save each as a gameplay video
    ``<out stem>-<n>.mp4`` beside ``out``; the demonstrations read back from those
    videos (every ``frame_skip``-th frame, as :func:`rse.video.demos_from_videos`) go to
    ``out``. Returns them (``None`` if nothing was recorded).

    Args:
        max_steps: cut games after this many frames (default: the game's own end).
        fps: emulator frames per second of wall time (the NES runs at 60).
    """
    from rse.envs.mario import BUTTONS, _emulator
    from rse.video import demos_from_videos, write_video

    out = Path(out)
    pygame, screen, clock = _window(
        (512, 480), "rse: Super Mario Bros 1-1 (arrows, z jumps, x runs)"
    )
    keys = {
        pygame.K_RIGHT: "right",
        pygame.K_LEFT: "left",
        pygame.K_UP: "up",
        pygame.K_DOWN: "down",
        pygame.K_z: "A",
        pygame.K_x: "B",
    }
    videos, quit_ = [], False
    for episode in range(episodes):
        env = _emulator()
        env.reset(seed=seed + episode)

        def frames(env):
            nonlocal quit_
            yield env.screen.copy()  # the emulator reuses its buffer
            for _ in range(max_steps or 10**9):
                for event in pygame.event.get():
                    if _quits(pygame, event):
                        quit_ = True
                if quit_:
                    return
                pressed = pygame.key.get_pressed()
                byte = 0
                for k, button in keys.items():
                    if pressed[k]:
                        byte |= BUTTONS[button]
                _, _, terminated, truncated, _ = env.step(byte)
                picture = pygame.surfarray.make_surface(env.screen.swapaxes(0, 1))
                screen.blit(pygame.transform.scale(picture, (512, 480)), (0, 0))
                pygame.display.flip()
                clock.tick(fps)
                yield env.screen.copy()
                if terminated or truncated:
                    return

        path = out.with_name(f"{out.stem}-{episode}.mp4")
        if write_video(frames(env), path) >= 2 * frame_skip:
            videos.append(path)
        env.close()
        if quit_:
            break
    pygame.quit()
    if not videos:
        return None
    demos = demos_from_videos(videos, frame_skip=frame_skip)
    demos.save(out)
    return demos


RECORDERS = {"mover": record_mover, "flappy": record_flappy, "mario": record_mario}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m rse.recorders", description=__doc__.splitlines()[0])
    p.add_argument("env", choices=list(RECORDERS))
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    demos = RECORDERS[args.env](args.episodes, args.out, seed=args.seed)
    if demos is None:
        print("nothing recorded", file=sys.stderr)
        return 1
    print(f"wrote {args.out}: {demos!r}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
