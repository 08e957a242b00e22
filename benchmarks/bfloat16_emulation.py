"""Mario's 3D-CNN reward in bfloat16 on a CPU without bfloat16 kernels: native autocast
against its float32 emulation (``rse.models.base.emulated_bfloat16``).

The `default` profile computes the 3D-CNN's reward in bfloat16 (``inference_dtype``,
measured in ``benchmarks/reward_precision-mario.md`` on a CPU with AMX, 3× faster than
float32). Where oneDNN has no bfloat16 kernels (no AVX-512 or AMX), torch falls back to
reference code; ``predict`` then rounds each convolution's input, weights and output to
bfloat16 and accumulates in float32, as the native kernels do. On the committed model
and 20 windows of the committed demonstrations (an A2C step's batch), this prints the
time of one batch in native bfloat16, emulated and float32, and for the last two how
many predicted pixels equal native autocast's bitwise, the mean and largest difference
of a predicted pixel (in [0, 1] units) and the largest of the per-pixel error ‖e‖ (the
reward's argument). Writes ``benchmarks/bfloat16_emulation.md``; about a minute on one
core (native bfloat16 is the slow part):

    python benchmarks/bfloat16_emulation.py
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import torch

import rse.models.base as base
from rse import pipeline
from rse.configs import make_config
from rse.demos import Demos
from rse.models import load_state_model
from rse.store import cpu_description, git_commit
from rse.store_layout import model_key


def main() -> None:
    torch.set_num_threads(1)
    config = make_config("mario", "default")
    store = pipeline.store_for(config, "default", pipeline.DEFAULT_RESULTS)
    spec = config.state_models[0]
    model = load_state_model(store.path(model_key(spec.name)) / "model.pt")
    demos = Demos.load(store.demos_path)
    windows = demos.states[3][100:121].astype(np.float32)  # 21 frames: 20 transitions
    x, y = model.inputs_and_targets(windows[:-1, None], None, windows[1:])

    def run(mode: str) -> tuple[np.ndarray, float]:
        model.hyper["inference_dtype"] = "float32" if mode == "float32" else "bfloat16"
        base.native_bfloat16 = lambda: mode == "native"  # the switch under test
        model.predict(x[:2])  # warm up
        start = time.perf_counter()
        out = model.predict(x)
        return out, 1000 * (time.perf_counter() - start)

    native_kernels = torch.ops.mkldnn._is_mkldnn_bf16_supported()
    outs, ms = {}, {}
    for mode in ("float32", "emulated", "native"):
        outs[mode], ms[mode] = run(mode)
    err = {m: np.linalg.norm(y - o, axis=-1) / np.sqrt(y.shape[1]) for m, o in outs.items()}

    def row(mode: str) -> str:
        d = np.abs(outs[mode] - outs["native"])
        e = np.abs(err[mode] - err["native"])
        return (
            f"| {mode} | {ms[mode]:,.0f} | {(d == 0).mean():.2%} | {d.mean():.2e} | "
            f"{d.max():.2e} | {e.max():.2e} |"
        )

    lines = [
        "# Mario's 3D-CNN reward: native bfloat16 against its float32 emulation",
        "",
        f"`python benchmarks/bfloat16_emulation.py`, {time.strftime('%Y-%m-%d')}, commit "
        f"`{git_commit()[:7]}`, {cpu_description()} (oneDNN bfloat16 kernels: "
        f"{'yes' if native_kernels else 'no'}), torch {torch.__version__}, one thread, load "
        f"average {os.getloadavg()[0]:.2f}. The committed `{spec.name}` model of "
        f"`{store.dir.name}`, 20 transitions of its committed demonstrations (an A2C step's "
        "batch); ‖e‖ is the per-pixel RMS error, the argument of eq. 27-28 (ζ "
        f"{store.result(model_key(spec.name))['zeta']:.4f}).",
        "",
        "| computed as | one batch of 20 (ms) | outputs equal to native | mean abs Δ output "
        "| max abs Δ output | max abs Δ‖e‖ |",
        "|---|---|---|---|---|---|",
        row("native"),
        row("emulated"),
        row("float32"),
        "",
    ]
    text = "\n".join(lines)
    print(text)
    Path(__file__).with_name("bfloat16_emulation.md").write_text(text)


if __name__ == "__main__":
    main()
