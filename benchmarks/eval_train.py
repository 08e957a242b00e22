"""Every stored state model in eval mode (what its reward reads) against train mode
(dropout on, if it has any): the median ‖target − prediction‖ on its store's
demonstrations (up to ``--sample`` transitions, drawn with seed 0), beside copying the
last state (the error of predicting no change). A model trained with dropout should
predict at least as well without it; where eval mode is worse, its reward is not the
network the fit trained.

    python benchmarks/eval_train.py        # writes benchmarks/eval_train.md
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from rse.configs import make_config
from rse.demos import Demos
from rse.models import load_state_model

RESULTS = Path(__file__).parents[1] / "data" / "results"


def errors(model, config, demos: Demos, sample: int) -> dict[str, float]:
    w, nxt, a = demos.transitions(history=max(model.history_length, 1))
    target = demos.next_positions() if config.position_key else nxt
    idx = np.random.default_rng(0).permutation(len(nxt))[:sample]
    w, target = w[idx], target[idx]
    a = None if a is None else a[idx]
    x, y = model.inputs_and_targets(w, a, target)
    out = {"eval": float(np.median(np.linalg.norm(y - model.predict(x), axis=1)))}
    torch.manual_seed(0)
    model.train()
    with torch.no_grad():
        pred = np.concatenate(
            [model(torch.from_numpy(x[i : i + 1024])).numpy() for i in range(0, len(x), 1024)]
        )
    model.eval()
    out["train"] = float(np.median(np.linalg.norm(y - pred, axis=1)))
    if model.history_length and not config.position_key and y.shape[1:] == w.shape[2:]:
        still = w[:, -1].reshape(len(w), -1)
        out["copy"] = float(np.median(np.linalg.norm(y.reshape(len(y), -1) - still, axis=1)))
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sample", type=int, default=20_000)
    p.add_argument("--image-sample", type=int, default=2_000)
    args = p.parse_args()
    torch.set_num_threads(1)
    lines = [
        f"Median ‖target − prediction‖ on up to {args.sample:,} transitions of each store's "
        f"demonstrations ({args.image_sample:,} for frame models), seed 0.",
        "",
        "| experiment | store | model | kind | dropout | eval mode | train mode "
        "| eval / train | predicting no change |",
        "|---|---|---|---|---:|---:|---:|---:|---:|",
    ]
    for store in sorted(RESULTS.glob("*/default-*")):
        experiment = store.parent.name
        config = make_config(experiment, "default")
        demos = Demos.load(store / "demos" / "demos.npz")
        for path in sorted(store.glob("models/*/model.pt")):
            model = load_state_model(path)
            image = len(demos.state_shape) > 1
            e = errors(model, config, demos, args.image_sample if image else args.sample)
            copy = f"{e['copy']:.4g}" if "copy" in e else "—"
            lines.append(
                f"| {experiment} | `{store.name}` | {path.parent.name} | {model.kind} "
                f"| {model.hyper.get('dropout') or 0:g} | {e['eval']:.4g} | {e['train']:.4g} "
                f"| {e['eval'] / e['train']:.2f} | {copy} |"
            )
            print(lines[-1], flush=True)
    text = "\n".join(lines) + "\n"
    Path(__file__).with_name("eval_train.md").write_text(text)


if __name__ == "__main__":
    main()
