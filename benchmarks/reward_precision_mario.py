"""Mario's 3D-CNN reward in float32 against bfloat16 convolutions: what it would save and
what it would change.

The 3D-CNN's forward pass is Mario's bottleneck (about 1 GFLOP per agent step, half the
wall time of an A2C run on eq. 27 or eq. 28). This CPU runs bfloat16 GEMMs on AMX at
several times its float32 rate, so the reward could be computed in bfloat16 (the model's
``inference_dtype="bfloat16"``: ``predict`` under ``torch.autocast``, float32 weights and
accumulation). Whether that is allowed is decided by
the reward, not by the speed: on the committed model (the `default` store's), for the
transitions of the reward check (held-out runner games, a uniformly random policy,
standing still; frames 6 apart, what the agent's reward reads), this prints the
per-pixel error ‖e‖ in both precisions, their largest difference, ζ calibrated in each,
the share of transitions eq. 28 pays and how many of them change side of ζ, the mean
per-step reward of eq. 27 and eq. 28, and the time of one batch of 20 windows (the A2C
step's). Writes ``benchmarks/reward_precision-mario.md``. A few minutes on one core:

    python benchmarks/reward_precision_mario.py
"""

from __future__ import annotations

import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from rse import pipeline
from rse.configs import make_config
from rse.envs.mario import FRAME_SKIP
from rse.models import load_state_model
from rse.store_layout import EXPERT, model_key
from rse.video import demos_from_videos

PRECISIONS = ("float32", "bfloat16")


def batch_ms(model, windows: np.ndarray, repeats: int = 7) -> float:
    """Median wall time of one reward batch, ``windows`` ``(20, 4, 42, 42)``."""
    x, _ = model.inputs_and_targets(windows[:, None], None, windows)
    model.predict(x)  # warm up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        model.predict(x)
        times.append(1000 * (time.perf_counter() - start))
    return statistics.median(times)


def main() -> None:
    torch.set_num_threads(1)
    config = make_config("mario", "default")
    store = pipeline.store_for(config, "default", pipeline.DEFAULT_RESULTS)
    store_path = store.dir.relative_to(pipeline.DEFAULT_RESULTS.parents[1])  # repo-relative
    spec = config.state_models[0]
    model = load_state_model(store.path(model_key(spec.name)) / "model.pt")
    policies = pipeline.check_policies(config, None)  # the expert's are the held-out videos
    transitions = {
        k: pipeline.rollout(config, policy, seeds, progress=False)
        for k, (policy, seeds) in policies.items()
        if k != "expert"
    }
    with tempfile.TemporaryDirectory(prefix="rse-mario-precision-") as folder:
        videos, _ = pipeline.held_out_games(
            config, store.result(EXPERT), config.reward_check_episodes, folder
        )
        transitions = {"expert": demos_from_videos(videos, frame_skip=FRAME_SKIP)} | transitions
    errors: dict[str, dict[str, np.ndarray]] = {p: {} for p in PRECISIONS}
    zeta, speed = {}, {}
    windows = transitions["random"].transitions(history=1)[0][:20, 0]
    for p in PRECISIONS:
        model.hyper["inference_dtype"] = p
        zeta[p] = config.model_calibration(model)["zeta"]
        for k, demos in transitions.items():
            w, nxt, _ = demos.transitions(history=1)
            errors[p][k] = config.error_scale * model.prediction_error(w, None, nxt)
        speed[p] = batch_ms(model, windows)

    lines = [
        "# Mario's 3D-CNN reward: float32 against bfloat16 convolutions",
        "",
        f"`python benchmarks/reward_precision_mario.py`, {time.strftime('%Y-%m-%d')}, "
        f"{platform.machine()}, torch {torch.__version__}, one thread, load average "
        f"{os.getloadavg()[0]:.2f} (two training runs beside it). Store `{store_path}`, its "
        f"committed `{model_key(spec.name)}`; the reward check's transitions "
        f"({config.reward_check_episodes} episodes each), frames {FRAME_SKIP} apart. ‖e‖: "
        "per-pixel RMS error, the scale of eq. 27-28. Eq. 27: 1 − ‖e‖; eq. 28: "
        "max(0, ζ − ‖e‖), ζ calibrated in the same precision.",
        "",
        f"One reward batch of 20 windows (an A2C step of the default profile): float32 "
        f"{speed['float32']:.0f} ms, bfloat16 {speed['bfloat16']:.0f} ms "
        f"({speed['float32'] / speed['bfloat16']:.2f}× faster).",
        "",
        f"ζ: float32 {zeta['float32']:.5f}, bfloat16 {zeta['bfloat16']:.5f}.",
        "",
        "| transitions | n | mean ‖e‖ f32 | mean ‖e‖ bf16 | max abs Δ‖e‖ | eq. 28 pays f32 "
        "| eq. 28 pays bf16 | change side of ζ | eq. 27 f32 | eq. 27 bf16 | eq. 28 f32 "
        "| eq. 28 bf16 |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for k in transitions:
        a, b = errors["float32"][k], errors["bfloat16"][k]
        pa, pb = a < zeta["float32"], b < zeta["bfloat16"]
        r28a = np.maximum(0.0, zeta["float32"] - a).mean()
        r28b = np.maximum(0.0, zeta["bfloat16"] - b).mean()
        lines.append(
            f"| {k} | {len(a)} | {a.mean():.5f} | {b.mean():.5f} | {np.abs(a - b).max():.2e} | "
            f"{pa.mean():.2%} | {pb.mean():.2%} | {np.mean(pa != pb):.2%} | "
            f"{1 - a.mean():.5f} | {1 - b.mean():.5f} | {r28a:.3e} | {r28b:.3e} |"
        )
    text = "\n".join(lines) + "\n"
    print(text)
    Path(__file__).with_name("reward_precision-mario.md").write_text(text)


if __name__ == "__main__":
    main()
