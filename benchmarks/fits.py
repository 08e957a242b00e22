"""What a state model's fit step costs at the paper's batch of 16, and what K fits at once
cost (``rse.models.stacked``): run on an idle machine, one torch thread.

    .venv/bin/python benchmarks/fits.py [--steps 300]

Per kind (GM, NS, FM at 400-300-400; the random reacher's LSTM, 2×128 + 40, history 5;
9-d states, 2-d actions, as the reachers' ``default``), each a mean over ``--steps``
steps after a warm-up:

- ``fit``: one step of today's single fit (:meth:`StateModel.fit_arrays`, one epoch of
  ``steps`` minibatches, minibatch assembly and loss bookkeeping included);
- ``floor``: the same network's forward, loss, backward and fused Adam step in a plain
  loop on one batch already built;
- ``arith``: the step's multiply-adds (forward, input and weight gradients) at this
  CPU's fp32 GEMM rate, measured here on a 16-row product of the network's own shape;
- ``K=1, 2, 5``: one step of K fits at once (``rse.models.stacked``), per step of all K.

The last lines are ``one fit over floor: X.XX (KIND)`` (``fit``/``floor``) and ``five
fits over one: X.XX (KIND)`` (``K=5``/``fit``: five fits at once over one of today's).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from rse.demos import Demos
from rse.models import FitJob, _prepare
from rse.models.stacked import fit_stacked
from rse.store import cpu_description

KINDS = {
    "gm": {},
    "ns": {},
    "fm": {},
    "lstm": {"history": 5, "units": 128, "layers": 2, "dense": 40, "dropout": 0.3},
}


def demos(steps: int, batch: int = 16) -> Demos:
    """Random 9-d states and 2-d actions: enough transitions for ``steps`` minibatches."""
    rng = np.random.default_rng(0)
    n_ep = -(-(steps * batch + 10) // 399) + 1
    states = [rng.normal(size=(400, 9)).astype(np.float32) for _ in range(n_ep)]
    actions = [rng.normal(size=(399, 2)).astype(np.float32) for _ in range(n_ep)]
    return Demos.from_trajectories(states, actions)


def gemm_rate() -> float:
    """fp32 multiply-adds per second of a 16-row product of the fits' widest layer."""
    a, b = torch.randn(16, 400), torch.randn(400, 300)
    for _ in range(50):
        a @ b
    n, t = 2000, time.perf_counter()
    for _ in range(n):
        a @ b
    return n * 16 * 400 * 300 / (time.perf_counter() - t)


def macs(model) -> int:
    """Multiply-adds of one training step per example: the forward pass, then the input
    and weight gradients of every matrix product (3× the forward's)."""
    total = 0
    for name, p in model.named_parameters():
        if p.dim() == 2:
            steps = model.history_length if "lstm" in name else 1
            total += p.numel() * steps
    return 3 * total


def time_fit(kind: str, hyper: dict, steps: int) -> dict[str, float]:
    d = demos(steps)
    job = FitJob(kind, d, 0, {**hyper, "epochs": 1})
    model, h, x, y = _prepare(job)
    x, y = x[: steps * 16], y[: steps * 16]
    model.fit_arrays(x[:320], y[:320], 1, 16, 1e-3, 0, progress=False)  # warm-up
    t = time.perf_counter()
    model.fit_arrays(x, y, 1, 16, 1e-3, 0, progress=False)
    out = {"fit": (time.perf_counter() - t) / steps}
    # the floor: the same network, one batch already built
    model.train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-3, fused=True)
    xb, yb = torch.as_tensor(x[:16]), torch.as_tensor(y[:16])
    for i in range(steps // 5 + 10):
        if i == 10:
            t = time.perf_counter()
        loss = ((model(xb) - yb) ** 2).sum(-1).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    out["floor"] = (time.perf_counter() - t) / (steps // 5)
    out["macs"] = macs(model) * 16
    for k in (1, 2, 5):
        prepared = [_prepare(FitJob(kind, d, s, {**hyper, "epochs": 1})) for s in range(k)]
        data = [(p[2][: steps * 16], p[3][: steps * 16]) for p in prepared]
        warm = [(a[:320], b[:320]) for a, b in data]
        fit_stacked([p[0] for p in prepared], warm, list(range(k)), 1, 16, 1e-3, progress=False)
        prepared = [_prepare(FitJob(kind, d, s, {**hyper, "epochs": 1})) for s in range(k)]
        t = time.perf_counter()
        fit_stacked([p[0] for p in prepared], data, list(range(k)), 1, 16, 1e-3, progress=False)
        out[f"K={k}"] = (time.perf_counter() - t) / steps
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300)
    args = parser.parse_args()
    torch.set_num_threads(1)
    rate = gemm_rate()
    print(
        f"{cpu_description()}, torch {torch.__version__}, 1 thread; fp32 GEMM "
        f"(16 × 400 · 400 × 300): {2 * rate / 1e9:.1f} GFLOP/s; ms per step, mean of "
        f"{args.steps} steps\n"
    )
    print("| kind | fit (ms) | floor (ms) | arith (ms) | K=1 (ms) | K=2 (ms) | K=5 (ms) |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    rows = {}
    for kind, hyper in KINDS.items():
        r = time_fit(kind, hyper, args.steps)
        rows[kind] = r
        arith = r["macs"] / rate
        cells = [r["fit"], r["floor"], arith, r["K=1"], r["K=2"], r["K=5"]]
        print(f"| {kind} | " + " | ".join(f"{1000 * c:.2f}" for c in cells) + " |")
    for kind, r in rows.items():
        print(f"single fit over its arithmetic: {r['fit'] * rate / r['macs']:.2f} ({kind})")
    for kind, r in rows.items():
        print(f"one fit over floor: {r['fit'] / r['floor']:.2f} ({kind})")
    for kind, r in rows.items():
        print(f"five fits over one: {r['K=5'] / r['fit']:.2f} ({kind})")


if __name__ == "__main__":
    main()
