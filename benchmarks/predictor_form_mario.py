"""Mario's 3D-CNN: the paper's direct next-frame predictor against our residual one (the
last frame plus a predicted change), by the reward check, and ζ calibrated on each.

Fits, on the `default` profile's demonstrations (the runner's 15 cleared games, frames
``video_frame_skip`` apart), the 3D-CNN in both forms at the profile's epochs and batch,
and the direct form at the paper's settings as well (frames 36 apart, 50 epochs, batch
8; §4.4); the residual form at the default settings is the one in the results store.
For each model: ζ calibrated as the pipeline does (its config's ``model_calibration``),
then on the agent's transitions (frames 6 apart) of held-out runner games, of a uniformly
random policy and of standing still (NOOP), the mean per-pixel error ‖e‖ (95% bootstrap
interval over transitions), the share of transitions with ‖e‖ < ζ (what eq. 28 pays)
and the mean per-step reward of eq. 27 and eq. 28. Writes
``benchmarks/predictor_form-mario.md``. About 15 minutes per fitted model on one core:

    python benchmarks/predictor_form_mario.py
"""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

import numpy as np
import torch

from rse import pipeline
from rse.configs import make_config
from rse.models import fit_state_model
from rse.rewards import EstimatedReward
from rse.store_layout import EXPERT
from rse.video import demos_from_videos

HELD_OUT_GAMES = 3


def measure(config, model, policies: dict) -> dict:
    zeta = config.model_calibration(model)["zeta"]
    naive = EstimatedReward(model, psi="linear", scale=config.error_scale, offset=1.0)
    thresholded = EstimatedReward(model, psi="relu", scale=config.error_scale, offset=zeta)
    rows = {}
    for name, demos in policies.items():
        w, nxt, a = demos.transitions(history=1)
        e = config.error_scale * model.prediction_error(w, None, nxt)
        low, high = pipeline.bootstrap_interval(e)
        rows[name] = {
            "error": (float(e.mean()), low, high),
            "below_zeta": float(np.mean(e < zeta)),
            "naive": float(naive(w, a, nxt).mean()),
            "thresholded": float(thresholded(w, a, nxt).mean()),
            "n": len(e),
        }
    return {"zeta": zeta, "rows": rows}


def main() -> None:
    torch.set_num_threads(1)
    config = make_config("mario", "default")
    store = pipeline.store_for(config, "default", pipeline.DEFAULT_RESULTS)
    store_path = store.dir.relative_to(pipeline.DEFAULT_RESULTS.parents[1])  # repo-relative
    handle = pipeline.ensure_expert(config, store)
    expert, expert_result = handle.policy, handle.result
    demos = pipeline.ensure_demos(config, store, expert)
    folder = Path(tempfile.mkdtemp(prefix="rse-mario-form-"))
    held, _ = pipeline.held_out_games(config, expert_result, HELD_OUT_GAMES, folder)
    rng = np.random.default_rng(0)
    seeds = range(config.eval_seed, config.eval_seed + HELD_OUT_GAMES)
    policies = {
        f"held-out runner games ({HELD_OUT_GAMES})": demos_from_videos(held, frame_skip=6),
        "uniformly random policy": pipeline.rollout(
            config, lambda obs: rng.integers(0, 14, len(obs)), seeds, progress=False
        ),
        "standing still (NOOP)": pipeline.rollout(
            config, lambda obs: np.zeros(len(obs), dtype=np.int64), seeds[:1], progress=False
        ),
    }
    spec = config.state_models[0]
    models = {
        "residual (ours), default settings (the store's)": pipeline.ensure_state_model(
            config, store, spec, demos
        )
    }
    hyper = config.model_hyper(spec)
    models["direct (the paper's), default settings"] = fit_state_model(
        "cnn3d", demos, seed=0, progress=False, **hyper, residual=False
    )
    paper = dataclasses.replace(config, video_frame_skip=36, model_epochs=50, model_batch_size=8)
    paper_demos = demos_from_videos(expert, frame_skip=paper.video_frame_skip)
    models["direct (the paper's), the paper's settings"] = fit_state_model(
        "cnn3d", paper_demos, seed=0, progress=False, **paper.model_hyper(spec), residual=False
    )
    results = {name: measure(config, m, policies) for name, m in models.items()}
    lines = [
        "# Mario's 3D-CNN: direct against residual, by the reward check",
        "",
        "`python benchmarks/predictor_form_mario.py` (one core, under load from two "
        "training runs). Store: "
        f"`{store_path}` ({EXPERT}: {len(expert_result['games'])} games, frames "
        f"{config.video_frame_skip} apart at the default). Errors are per-pixel RMS "
        "(the ‖e‖ of eq. 27-28 here) on the agent's transitions, frames 6 apart; mean "
        "[95% bootstrap interval over transitions]. Eq. 27: 1 − ‖e‖; eq. 28: "
        "max(0, ζ − ‖e‖), mean per step.",
        "",
    ]
    for name, r in results.items():
        lines += [
            f"## {name}: ζ = {r['zeta']:.4f} (the paper's: 0.025)",
            "",
            "| transitions | n | mean ‖e‖ | share ‖e‖ < ζ | eq. 27 per step | eq. 28 per step |",
            "|---|---|---|---|---|---|",
        ]
        for policy, row in r["rows"].items():
            m, lo, hi = row["error"]
            lines.append(
                f"| {policy} | {row['n']} | {m:.4f} [{lo:.4f}, {hi:.4f}] | "
                f"{row['below_zeta']:.1%} | {row['naive']:.4f} | {row['thresholded']:.5f} |"
            )
        lines.append("")
    text = "\n".join(lines)
    print(text)
    Path(__file__).with_name("predictor_form-mario.md").write_text(text)


if __name__ == "__main__":
    main()
