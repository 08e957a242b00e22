"""Which frame spacing should Mario's 3D-CNN learn from? Paper §4.4 trains it on video
frames 36 apart but leaves the agent's 6; the reward then reads the agent's frames.

Records the runner's first 17 cleared games (15 to train on, 2 held out), fits the 3D-CNN
at ``frame_skip`` (50 epochs at 36, as the paper; 8 at 6, the same number of samples) and
prints its error ‖s_{t+1} − h(s_t)‖₂ (pixels in [0, 1]) on the held-out games at both
spacings and on the agent's own transitions under a random policy, standing still
(NOOP) and running right. About 15 minutes per spacing on one core:

    python benchmarks/mario_frame_skip.py 36 50
    python benchmarks/mario_frame_skip.py 6 8
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import rse  # noqa: F401  (registers the envs)
from rse.evaluation import play_transitions
from rse.models import fit_state_model
from rse.pipeline import record_runner
from rse.report import error_table
from rse.video import demos_from_videos

TRAIN = [0, 4, 5, 12, 13, 14, 18, 21, 22, 24, 28, 30, 31, 35, 36]  # the default's seeds
HELD_OUT = [37, 38]  # the runner's next two cleared games


def env_errors(model, policy, steps: int = 300, seed: int = 0) -> np.ndarray:
    """The model's errors on the agent's own transitions under ``policy(rng)``."""
    env = gym.make("rse/Mario-1-1-v0")
    rng = np.random.default_rng(seed)
    before, after = play_transitions(env, lambda _: policy(rng), steps, seed=seed)
    env.close()
    return model.prediction_error(before[:, None], None, after)


def main(skip: int, epochs: int) -> None:
    torch.set_num_threads(1)
    out = Path(tempfile.mkdtemp())
    videos = {s: out / f"runner-{s}.mp4" for s in TRAIN + HELD_OUT}
    for seed, path in videos.items():
        assert record_runner(seed, path)["flag_get"], seed
    demos = demos_from_videos([videos[s] for s in TRAIN], frame_skip=skip)
    print(f"frame_skip {skip}: {demos.n_transitions} transitions, {epochs} epochs")
    model = fit_state_model("cnn3d", demos, epochs=epochs, progress=False)
    held = [videos[s] for s in HELD_OUT]
    errors = {}
    for s in (6, 36):
        windows, nexts, _ = demos_from_videos(held, frame_skip=s).transitions(history=1)
        errors[f"held-out games, frames {s} apart"] = model.prediction_error(windows, None, nexts)
    for name, policy in {
        "random policy": lambda rng: int(rng.integers(14)),
        "standing still (NOOP)": lambda rng: 0,
        "running right (right + A + B)": lambda rng: 10,
    }.items():
        errors[f"{name}, the agent's frames"] = env_errors(model, policy)
    print(error_table(errors), end="")


if __name__ == "__main__":
    main(int(sys.argv[1]), int(sys.argv[2]))
