"""K state models of one kind and shape fitted at once, as one stacked network.

Here model ``k``'s weights are slice ``k`` of stacked tensors
``(K, out, in)``, every layer of every model is one ``baddbmm`` (an LSTM layer: one for
its inputs over all time steps, then one per step for its recurrent state), the loss is
the sum of the K models' losses (so model ``k``'s gradient is its own loss's alone), and
one fused Adam updates every stacked tensor (Adam is elementwise, so that is K separate
Adams with the same step count). Each model keeps what K separate fits would: its
initial weights (drawn by :func:`rse.models.fit_state_model`'s construction), its data
order and its dropout masks (its own generators, seeded as a single fit seeds torch's),
its normalization and its Adam state. The fitted models are ordinary
:class:`~rse.models.StateModel` objects: :func:`rse.models.load_state_model` reads each
alone.

Numerics: a model fitted here equals its single fit (:meth:`StateModel.fit_arrays`) to
float32 rounding, not bitwise (``baddbmm`` and an LSTM written out step by step sum in
another order than ``nn.Linear`` and ``nn.LSTM``; training amplifies the last bits). In
a batch of two or more it has the same bits whatever its place and its batch-mates
(each slice of a batched matmul is its own GEMM, and each model's slice of a stacked
tensor is padded to 64 floats, so fused Adam rounds it alike anywhere; tested). Alone
(K = 1) it agrees to the last bits only: torch's ``bmm`` of one matrix takes another
kernel for some shapes on some CPUs. The fitter and the batch's size are recorded with
each model (``hyper["fitter"]``, ``hyper["fit_batch"]``).

Cost (``benchmarks/results-fits.md``, one thread): stacking does not make a fit cheaper
on the CPUs measured here. At batch 16 a single fit is already within 1.2× of its plain
PyTorch loop, and that loop is bound by GEMMs of 16 rows and by Adam, not by per-call
overhead; K models at once cost about K single fits for the MLPs (AMD EPYC: 4.6-7.3× one
fit for K = 5) and more for the LSTM, whose step-by-step cell runs about 1.8× slower
than ``nn.LSTM``'s fused kernel. What it buys is K fits in one process with one data
pass and the LSTM's dropout on its inputs, which ``nn.LSTM`` does not offer.

Shapes: ``K`` models, ``N`` training pairs, ``B`` the minibatch, ``T`` the history, ``D``
a state's size, ``H`` the LSTM's units.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from tqdm.auto import tqdm

from rse.atomic_write import save_torch
from rse.errors import RseInputError

#: ``hyper["fitter"]`` of a model fitted here
FITTER = "stacked"


class _Slot:
    """One model's part of a stacked fit: its data in network units and its generators."""

    def __init__(self, model, x: np.ndarray, y: np.ndarray, seed: int) -> None:
        xt = torch.as_tensor(x, dtype=torch.float32)
        yt = torch.as_tensor(y, dtype=torch.float32)
        model.set_normalization(xt, yt)
        self.z = (xt - model.in_mean) / model.in_std  # as StateModel.forward normalizes
        base = model._base(xt)
        self.base = None if base is None else base.contiguous()
        self.y = yt
        self.order = torch.Generator().manual_seed(seed)  # as fit_arrays' minibatch order
        self.noise = torch.Generator().manual_seed(seed)  # as fit_arrays' torch.manual_seed


def _linears(seq: nn.Sequential) -> list[nn.Linear]:
    return [m for m in seq if isinstance(m, nn.Linear)]


#: each model's part of a stacked tensor is padded to a multiple of this many floats:
#: fused Adam rounds an element differently in its vector body and in its tail, so
#: without it a model's bits would depend on its place in the batch and on K
_ALIGN = 64


class _Stack:
    """The trained tensors of K models: one leaf ``(K, P)`` per tensor (``P`` its size
    padded to :data:`_ALIGN`; the padding gets no gradient and stays 0), what Adam steps;
    :meth:`__getitem__` gives its ``(K, *shape)`` view, through which gradients flow."""

    def __init__(self) -> None:
        self.leaves: list[torch.Tensor] = []
        self.shapes: list[tuple[int, ...]] = []

    def add(self, per_model: Sequence[torch.Tensor]) -> int:
        shape = tuple(per_model[0].shape)
        size = math.prod(shape)
        padded = -(-size // _ALIGN) * _ALIGN
        leaf = torch.zeros(len(per_model), padded)
        leaf[:, :size] = torch.stack([t.detach().reshape(-1) for t in per_model])
        self.leaves.append(leaf.requires_grad_())
        self.shapes.append(shape)
        return len(self.leaves) - 1

    def __getitem__(self, i: int) -> torch.Tensor:
        leaf, shape = self.leaves[i], self.shapes[i]
        return leaf[:, : math.prod(shape)].view(len(leaf), *shape)

    def of_model(self, i: int, k: int) -> torch.Tensor:
        """Model ``k``'s tensor ``i``, detached, in its own shape."""
        return self[i][k].detach()


class _StackedMLP:
    """The linear layers of K ``nn.Sequential`` MLPs (ReLU between, linear output)."""

    def __init__(self, nets: Sequence[nn.Sequential], stack: _Stack) -> None:
        self.stack = stack
        self.layers = []
        for ms in zip(*(_linears(n) for n in nets)):
            w = stack.add([m.weight for m in ms])  # (K, out, in)
            b = stack.add([m.bias[None] for m in ms])  # (K, 1, out)
            self.layers.append((w, b))

    def __call__(self, h: torch.Tensor) -> torch.Tensor:
        """``(K, B, in)`` → ``(K, B, out)``."""
        last = len(self.layers) - 1
        for i, (w, b) in enumerate(self.layers):
            h = torch.baddbmm(self.stack[b], h, self.stack[w].transpose(1, 2))
            if i < last:
                h = torch.relu(h)
        return h

    def write_back(self, nets: Sequence[nn.Sequential]) -> None:
        with torch.no_grad():
            for k, net in enumerate(nets):
                for m, (w, b) in zip(_linears(net), self.layers):
                    m.weight.copy_(self.stack.of_model(w, k))
                    m.bias.copy_(self.stack.of_model(b, k)[0])


class _StackedLSTM:
    """K ``nn.LSTM`` (batch first, no projection) followed by their heads (``_StackedMLP``),
    with each model's dropout rate and placement (:data:`rse.models.predictive.DROPOUT_AT`)."""

    def __init__(self, models: Sequence[Any], stack: _Stack) -> None:
        self.stack = stack
        self.layers = models[0].lstm.num_layers
        self.units = models[0].lstm.hidden_size
        self.tensors = []  # per layer: indices of w_ih (K, 4H, in), w_hh, b_ih (K, 1, 4H), b_hh
        for layer in range(self.layers):
            ids = []
            for name in ("weight_ih", "weight_hh", "bias_ih", "bias_hh"):
                ts = [getattr(m.lstm, f"{name}_l{layer}") for m in models]
                ids.append(stack.add([t[None] if name.startswith("bias") else t for t in ts]))
            self.tensors.append(ids)
        self.head = _StackedMLP([m.head for m in models], stack)
        self.p = [float(m.hyper.get("dropout", 0.0)) for m in models]
        self.at = [m.hyper.get("dropout_at", "between") for m in models]

    def _masks(self, shape: tuple[int, int, int], place: str, slots: Sequence[_Slot]):
        """Each model's dropout mask of a layer's ``(B, T, F)`` values, ``(K, B, T, F)``
        (``None`` where no model drops there): drawn ``(T, B, F)`` from the model's own
        generator and scaled by ``1/(1-p)``, as ``nn.LSTM`` draws its own (tested equal)."""
        b, t, f = shape
        if not any(p and at == place for p, at in zip(self.p, self.at)):
            return None
        masks = []
        for p, at, slot in zip(self.p, self.at, slots):
            if p and at == place:
                m = torch.empty(t, b, f).bernoulli_(1 - p, generator=slot.noise).div_(1 - p)
                masks.append(m.transpose(0, 1))
            else:
                masks.append(torch.ones(b, t, f))
        return torch.stack(masks)

    def __call__(self, z: torch.Tensor, slots: Sequence[_Slot] | None) -> torch.Tensor:
        """``(K, B, T, D)`` → ``(K, B, out)``; ``slots``: training (dropout on), or
        ``None``."""
        k, b, t, _ = z.shape
        h_seq = z
        units = self.units
        for layer in range(self.layers):
            if slots is not None:
                m = self._masks((b, t, h_seq.shape[-1]), "inputs", slots)
                if m is not None:
                    h_seq = h_seq * m
            w_ih, w_hh, b_ih, b_hh = (self.stack[i] for i in self.tensors[layer])
            gates_in = torch.baddbmm(
                b_ih, h_seq.reshape(k, b * t, -1), w_ih.transpose(1, 2)
            ).reshape(k, b, t, 4 * units)
            w_hh = w_hh.transpose(1, 2)
            h = c = None
            outs = []
            for step in range(t):
                g = gates_in[:, :, step] + b_hh
                if h is not None:
                    g = torch.baddbmm(g, h, w_hh)
                s = torch.sigmoid(g)
                i, f, o = s[..., :units], s[..., units : 2 * units], s[..., 3 * units :]
                cand = torch.tanh(g[..., 2 * units : 3 * units])
                c = i * cand if c is None else f * c + i * cand
                h = o * torch.tanh(c)
                outs.append(h)
            if layer < self.layers - 1:
                h_seq = torch.stack(outs, 2)
                if slots is not None:
                    m = self._masks((b, t, units), "between", slots)
                    if m is not None:
                        h_seq = h_seq * m
        return self.head(h)

    def write_back(self, models: Sequence[Any]) -> None:
        with torch.no_grad():
            for k, m in enumerate(models):
                for layer, ids in enumerate(self.tensors):
                    for name, i in zip(("weight_ih", "weight_hh", "bias_ih", "bias_hh"), ids):
                        t = self.stack.of_model(i, k)
                        getattr(m.lstm, f"{name}_l{layer}").copy_(t[0] if name[0] == "b" else t)
        self.head.write_back([m.head for m in models])


def shape_key(model) -> tuple:
    """What models must share to be fitted together: kind, input and output shapes and
    the network's layer sizes (dropout, its placement and ``residual`` may differ)."""
    if model.kind == "lstm":
        arch: tuple = (model.lstm.num_layers, model.lstm.hidden_size, len(model.head))
        arch += tuple(tuple(m.weight.shape) for m in _linears(model.head))
    elif hasattr(model, "net"):
        arch = tuple(tuple(m.weight.shape) for m in _linears(model.net))
    else:
        raise RseInputError(f"{model.kind!r} models cannot be fitted stacked (no stacked form)")
    return (model.kind, model.input_shape, model.out_dim, arch)


def stackable(model) -> bool:
    """Whether :func:`fit_stacked` can fit ``model``'s kind (an MLP or an LSTM)."""
    return model.kind == "lstm" or (hasattr(model, "net") and isinstance(model.net, nn.Sequential))


def _load_checkpoints(paths: Sequence[Path | None], fit: list[list[float]]):
    """The K checkpoints of a stacked fit, if every model has one of this fit at the same
    epoch; otherwise ``None`` (a missing, unreadable or mismatched one: the fit starts
    over, with a warning for the damaged ones)."""
    if any(p is None or not p.is_file() for p in paths):
        return None
    saved = []
    for p, f in zip(paths, fit):
        try:
            s = torch.load(p, map_location="cpu", weights_only=True)
        except Exception as e:  # a damaged file: refit, never block the store
            print(f"warning: {p}: unreadable checkpoint ({type(e).__name__}); the fit starts over")
            return None
        if not isinstance(s, dict) or s.get("fit") != f or s.get("fitter") != FITTER:
            print(f"warning: {p}: a checkpoint of another fit; the fit starts over")
            return None
        saved.append(s)
    if len({len(s["losses"]) for s in saved}) != 1:
        return None
    return saved


def fit_stacked(
    models: Sequence[Any],
    data: Sequence[tuple[np.ndarray, np.ndarray]],
    seeds: Sequence[int],
    epochs: int,
    batch_size: int,
    learning_rate: float,
    progress: bool = True,
    checkpoints: Sequence[str | os.PathLike | None] | None = None,
) -> list[list[float]]:
    """Fit K built models (their initial weights drawn) on their own ``(x, y)`` at once,
    minimizing each one's mean squared error in environment units with Adam, as
    :meth:`StateModel.fit_arrays` does for one.

    :param models: K models of one :func:`shape_key`.
    :param data: per model its inputs ``(N, *input_shape)`` and targets ``(N, out_dim)``
        (the same ``N`` for all).
    :param seeds: per model the seed of its minibatch order and dropout masks.
    :param checkpoints: per model a file that holds its part of the fit after every epoch
        and that the same fit resumes from, bitwise (all K, or the fit starts over).
    :return: per model the mean training loss of every epoch.
    """
    k = len(models)
    if not (k == len(data) == len(seeds)) or k == 0:
        raise ValueError("one (x, y) and one seed per model")
    keys = {shape_key(m) for m in models}
    if len(keys) != 1:
        raise RseInputError(
            f"models of different kinds or shapes cannot be fitted together: {keys}"
        )
    n = {len(x) for x, _ in data}
    if len(n) != 1:
        raise RseInputError(
            f"models fitted together need the same number of pairs, got {sorted(n)}"
        )
    (n,) = n
    slots = [_Slot(m, x, y, s) for m, (x, y), s in zip(models, data, seeds)]
    lstm = models[0].kind == "lstm"
    stack = _Stack()
    net = _StackedLSTM(models, stack) if lstm else _StackedMLP([m.net for m in models], stack)
    opt = torch.optim.Adam(stack.leaves, lr=learning_rate, fused=True)
    z = torch.stack([s.z for s in slots])
    y = torch.stack([s.y for s in slots])
    has_base = any(s.base is not None for s in slots)
    base = torch.stack([s.base if s.base is not None else torch.zeros_like(s.y) for s in slots])
    out_mean = torch.stack([m.out_mean[None] for m in models])
    out_std = torch.stack([m.out_std[None] for m in models])
    rows = torch.arange(k)[:, None]
    paths = [None if c is None else Path(c) for c in (checkpoints or [None] * k)]
    fit = [
        [float(batch_size), float(learning_rate), float(s), *map(float, x.shape)]
        for (x, _), s in zip(data, seeds)
    ]
    losses: list[list[float]] = [[] for _ in range(k)]
    start, earlier = time.time(), 0.0
    saved = _load_checkpoints(paths, fit) if checkpoints else None
    if saved is not None:
        with torch.no_grad():
            for t_i, t in enumerate(stack.leaves):
                t.copy_(torch.stack([s["params"][t_i] for s in saved]))
        state = opt.state_dict()
        for t_i in range(len(stack.leaves)):
            state["state"][t_i] = {
                "step": saved[0]["adam_step"].clone(),
                "exp_avg": torch.stack([s["exp_avg"][t_i] for s in saved]),
                "exp_avg_sq": torch.stack([s["exp_avg_sq"][t_i] for s in saved]),
            }
        opt.load_state_dict(state)
        for slot, s in zip(slots, saved):
            slot.order.set_state(s["order"])
            slot.noise.set_state(s["noise"])
        losses = [list(s["losses"]) for s in saved]
        earlier = float(saved[0].get("wall_time_s", 0.0))
    bar = tqdm(
        range(len(losses[0]), epochs),
        desc=f"fit {k} × {models[0].kind}",
        disable=not progress,
        leave=False,
    )
    for _ in bar:
        perm = torch.stack([torch.randperm(n, generator=s.order) for s in slots])
        total = torch.zeros(k, dtype=torch.float64)
        for i in range(0, n, batch_size):
            idx = perm[:, i : i + batch_size]
            zb, yb = z[rows, idx], y[rows, idx]
            h = net(zb, slots) if lstm else net(zb)
            out = out_mean + out_std * h
            if has_base:
                out = base[rows, idx] + out
            loss = ((out - yb) ** 2).sum(-1).mean(-1)
            opt.zero_grad()
            loss.sum().backward()
            opt.step()
            total += loss.detach().double() * idx.shape[1]
        for j in range(k):
            losses[j].append(float(total[j]) / n)
        bar.set_postfix(loss=f"{min(m[-1] for m in losses):.3g}")
        if checkpoints:
            state = opt.state_dict()["state"]
            for j, (p, slot) in enumerate(zip(paths, slots)):
                if p is None:
                    continue
                part = {
                    "fitter": FITTER,
                    "fit": fit[j],
                    "params": [t.detach()[j].clone() for t in stack.leaves],
                    "exp_avg": [
                        state[t_i]["exp_avg"][j].clone() for t_i in range(len(stack.leaves))
                    ],
                    "exp_avg_sq": [
                        state[t_i]["exp_avg_sq"][j].clone() for t_i in range(len(stack.leaves))
                    ],
                    "adam_step": state[0]["step"].clone(),
                    "order": slot.order.get_state(),
                    "noise": slot.noise.get_state(),
                    "losses": losses[j],
                    "wall_time_s": earlier + time.time() - start,
                }
                p.parent.mkdir(parents=True, exist_ok=True)
                save_torch(part, p)
    net.write_back(models if lstm else [m.net for m in models])
    for m in models:
        m.earlier_fit_s = earlier
        m.eval()
    return losses
