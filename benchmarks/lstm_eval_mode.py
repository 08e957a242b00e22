"""Why the random reacher's LSTM (16) predicts worse in eval mode than in train mode.

For the committed LSTM (16) (footnote 5's 30% dropout between the layers, 20 epochs),
its no-dropout twin, and the readings' fits of ``benchmarks/lstm_readings.py`` at the
epochs stored so far, on the reward check's 20 held-out expert episodes: the median
error ‖s_{t+1} − prediction‖

- in eval mode (what the reward reads: dropout off, the layer-1 outputs unscaled);
- with one dropout mask per transition (train mode), and with one mask shared by all;
- averaged over 20 masks (Monte Carlo dropout);

and what the network looks like: the mean |h| of the first layer's outputs, the norm of
the second layer's input weights, the gate pre-activations' spread from one mask.

    python benchmarks/lstm_eval_mode.py      # writes benchmarks/lstm_eval_mode.md
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from rse import pipeline
from rse.configs import make_config
from rse.demos import Demos
from rse.models import load_state_model
from rse.store_layout import model_key

HERE = Path(__file__).parent
WORK = HERE / "lstm_readings-work"


def errors(model, x: np.ndarray, y: np.ndarray) -> dict[str, float]:
    X = torch.from_numpy(x)
    med = lambda p: float(np.median(np.linalg.norm(y - p, axis=1)))  # noqa: E731
    out = {"eval": med(model.predict(x))}
    torch.manual_seed(0)
    model.train()
    with torch.no_grad():
        out["one mask each"] = med(model(X).numpy())
        out["mc20"] = med(np.mean([model(X).numpy() for _ in range(20)], 0))
        torch.manual_seed(1)
        shared = _shared_mask_prediction(model, X)
        out["one mask for all"] = med(shared) if shared is not None else float("nan")
    model.eval()
    return out


def _layers(model, z: torch.Tensor):
    """The LSTM layer by layer: first layer's outputs ``(B, T, H)``, and a function of
    them giving the network's output (normalized)."""
    lstm = model.lstm
    zeros = z.new_zeros(1, z.shape[0], lstm.hidden_size)

    def layer(h, i):
        w = [getattr(lstm, f"{n}_l{i}") for n in ("weight_ih", "weight_hh", "bias_ih", "bias_hh")]
        return torch._VF.lstm(h, (zeros, zeros), w, True, 1, 0.0, False, False, True)[0]

    h1 = layer(z, 0)
    return h1, lambda h: model.head(layer(h, 1)[:, -1])


def _shared_mask_prediction(model, X: torch.Tensor) -> np.ndarray | None:
    if model.lstm.num_layers != 2 or model.dropout_at != "between":
        return None
    z = (X - model.in_mean) / model.in_std
    h1, rest = _layers(model, z)
    p = float(model.hyper["dropout"])
    if not p:
        return None
    mask = torch.empty(1, h1.shape[1], h1.shape[2]).bernoulli_(1 - p) / (1 - p)
    out = model.out_mean + model.out_std * rest(h1 * mask)
    base = model._base(X)
    return (out if base is None else base + out).numpy()


def anatomy(model, x: np.ndarray) -> dict[str, float]:
    z = (torch.from_numpy(x) - model.in_mean) / model.in_std
    with torch.no_grad():
        h1, _ = _layers(model, z)
        w = model.lstm.weight_ih_l1.detach()
        p = float(model.hyper.get("dropout") or 0.3)
        mask = (torch.rand_like(h1) > p).float() / (1 - p)
        noise = (h1 * mask - h1) @ w.T
        pre = h1 @ w.T
    return {
        "mean abs(h1)": float(h1.abs().mean()),
        "‖W_ih of layer 2‖": float(w.norm()),
        "layer-2 gate input, mean abs": float(pre.abs().mean()),
        "its spread from one mask": float(noise.std()),
    }


def main() -> None:
    torch.set_num_threads(1)
    config = make_config("reacher_random", "default")
    store = pipeline.store_for(config, "default", pipeline.DEFAULT_RESULTS)
    held = Demos.load(WORK / "check-expert.npz")
    models = {
        "store: LSTM (16), 20 epochs": store.path(model_key("lstm")) / "model.pt",
        "store: LSTM (16) without dropout": store.path(model_key("lstm_no_dropout")) / "model.pt",
    }
    for path in sorted(WORK.glob("reading-*-epoch*.pt"), key=lambda p: p.stem):
        n, epoch = path.stem.split("-")[1], int(path.stem.split("epoch")[1])
        if epoch in (1, 3, 5) or epoch % 10 == 0:
            models[f"reading {n}, epoch {epoch}"] = path
    head = ["eval", "one mask each", "one mask for all", "mc20"]
    anat = [
        "mean abs(h1)",
        "‖W_ih of layer 2‖",
        "layer-2 gate input, mean abs",
        "its spread from one mask",
    ]
    lines = [
        "Median ‖s_{t+1} − prediction‖ on the reward check's 20 held-out expert episodes "
        "(8,000 transitions); predicting no change: "
        f"{np.median(np.linalg.norm(np.diff(np.concatenate(held.states), axis=0), axis=1)):.4f}.",
        "",
        "| model | " + " | ".join(head + anat) + " |",
        "|---|" + "---:|" * (len(head) + len(anat)),
    ]
    for label, path in models.items():
        m = load_state_model(path)
        w, nxt, _ = held.transitions(history=m.history_length)
        x, y = m.inputs_and_targets(w, None, nxt)
        e, a = errors(m, x, y), anatomy(m, x)
        cells = [f"{e[k]:.4f}" for k in head] + [f"{a[k]:.3g}" for k in anat]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
        print(lines[-1], flush=True)
    HERE.joinpath("lstm_eval_mode.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
