"""The contract every state model keeps: fit, predict, save, load."""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn
from tqdm.auto import tqdm

from rse.atomic_write import save_torch
from rse.errors import RseInputError

#: ``hyper["inference_dtype"]``: what :meth:`StateModel.predict` computes in (``None``:
#: float32; ``torch.bfloat16``: autocast, so GEMMs and convolutions take bfloat16 inputs
#: and accumulate in float32, the weights staying float32). Training is always float32.
INFERENCE_DTYPES: dict[str, torch.dtype | None] = {"float32": None, "bfloat16": torch.bfloat16}

#: the layers CPU autocast runs in bfloat16 that :func:`emulated_bfloat16` rounds
_AUTOCAST_LAYERS = (nn.Linear, nn.Conv1d, nn.Conv2d, nn.Conv3d)


def native_bfloat16() -> bool:
    """Whether this CPU has oneDNN's bfloat16 kernels (AVX-512 or AMX). Without them
    torch's bfloat16 convolutions fall back to reference code, far slower than
    float32 here (AVX2): :meth:`StateModel.predict` then emulates bfloat16 instead."""
    return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())


def _to_bfloat16(t: torch.Tensor) -> torch.Tensor:
    """Round to the nearest bfloat16 (ties to even, as autocast's cast), kept float32."""
    return t.to(torch.bfloat16).to(torch.float32)


@contextlib.contextmanager
def emulated_bfloat16(module: nn.Module) -> Iterator[None]:
    """Inside: CPU autocast to bfloat16 computed in float32 kernels. Each convolution
    and linear layer gets its input, weight and bias rounded to bfloat16 and its output
    rounded to bfloat16, accumulating in float32 between, as oneDNN's bfloat16 kernels
    do: the numbers of a native bfloat16 run up to the order of the sums (tested). The
    weights are restored on leaving.

    Raises:
        ValueError: the module holds a layer autocast also runs in bfloat16 but this does
            not emulate (a recurrent layer, attention).
    """
    layers = [m for m in module.modules() if isinstance(m, _AUTOCAST_LAYERS)]
    other = [m for m in module.modules() if isinstance(m, (nn.RNNBase, nn.MultiheadAttention))]
    if other:
        raise ValueError(f"cannot emulate bfloat16 autocast of {type(other[0]).__name__}")
    saved = [(m, m.weight.data, None if m.bias is None else m.bias.data) for m in layers]
    hooks = []
    try:
        for m, weight, bias in saved:
            m.weight.data = _to_bfloat16(weight)
            if bias is not None:
                m.bias.data = _to_bfloat16(bias)
            hooks.append(m.register_forward_pre_hook(lambda _, a: tuple(map(_to_bfloat16, a))))
            hooks.append(m.register_forward_hook(lambda _, a, out: _to_bfloat16(out)))
        yield
    finally:
        for h in hooks:
            h.remove()
        for m, weight, bias in saved:
            m.weight.data = weight
            if bias is not None:
                m.bias.data = bias


class StateModel(nn.Module):
    """A model of expert states whose error on an agent's transition gives the reward.

    Subclasses set :attr:`kind` and :attr:`history_length` and implement :meth:`network`
    (on normalized inputs) and :meth:`inputs_and_targets`. Inputs and outputs are in the
    environment's units; the normalization of the demonstrations lives in buffers and is
    saved with the weights.

    Attributes:
        kind: the name used by :func:`rse.fit_state_model`.
        history_length: how many past states the model reads (0: none, as the GM).
        uses_action: whether the action ``a_t`` is part of the input.
        earlier_fit_s: after a fit resumed from a checkpoint, the seconds the earlier
            sessions spent on it (:meth:`fit_arrays`); 0 otherwise.
    """

    kind: ClassVar[str]
    history_length: int = 0
    uses_action: bool = False
    earlier_fit_s: float = 0.0

    def __init__(self, state_dim: int, in_dim: int, out_dim: int, hyper: dict[str, Any]) -> None:
        super().__init__()
        self.state_dim, self.in_dim, self.out_dim = state_dim, in_dim, out_dim
        self.hyper = dict(hyper)
        if self.hyper.get("inference_dtype", "float32") not in INFERENCE_DTYPES:
            raise RseInputError(
                f"inference_dtype must be one of {', '.join(INFERENCE_DTYPES)}, "
                f"got {self.hyper['inference_dtype']!r}"
            )
        self.register_buffer("in_mean", torch.zeros(in_dim))
        self.register_buffer("in_std", torch.ones(in_dim))
        self.register_buffer("out_mean", torch.zeros(out_dim))
        self.register_buffer("out_std", torch.ones(out_dim))

    # -- what subclasses define ---------------------------------------------------
    def network(self, z: torch.Tensor) -> torch.Tensor:  # pragma: no cover - abstract
        raise NotImplementedError

    def inputs_and_targets(
        self, history: np.ndarray, action: np.ndarray | None, next_state: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - abstract
        """Model inputs ``(B, *in_shape)`` and the values they predict ``(B, out_dim)``
        for a batch of transitions: ``history`` ``(B, n, *state_shape)`` (``n`` ≥
        :attr:`history_length`), ``action`` ``(B, act_dim)``, ``next_state``
        ``(B, *state_shape)``."""
        raise NotImplementedError

    # -- shared -------------------------------------------------------------------
    @property
    def input_shape(self) -> tuple[int, ...]:
        return (self.in_dim,)

    def anchor(self, x: torch.Tensor) -> torch.Tensor | None:
        """What a residual predictor's output is relative to: ``None`` for a GM; for a
        next-state predictor the current state (its predicted part)."""
        return None

    @property
    def residual(self) -> bool:
        """Whether the network predicts the change ``s_{t+1} − s_t`` and the prediction is
        ``s_t`` plus it (hyperparameter ``residual``), or ``s_{t+1}`` outright, as the
        paper's predictors do (§3.2.2, §4.4). A model saved before the option existed
        was residual."""
        has_anchor = type(self).anchor is not StateModel.anchor
        return has_anchor and bool(self.hyper.get("residual", True))

    def _base(self, x: torch.Tensor) -> torch.Tensor | None:
        return self.anchor(x) if self.residual else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Prediction in environment units from raw inputs ``(B, *input_shape)``; keeps
        gradients."""
        z = (x - self.in_mean) / self.in_std
        out = self.out_mean + self.out_std * self.network(z)
        base = self._base(x)
        return out if base is None else base + out

    @torch.no_grad()
    def predict(self, x: np.ndarray) -> np.ndarray:
        """Eval-mode, no-grad prediction: ``(B, *input_shape)`` → ``(B, out_dim)``
        float32, computed in ``hyper["inference_dtype"]`` (:data:`INFERENCE_DTYPES`;
        bfloat16 by :func:`emulated_bfloat16` on a CPU without :func:`native_bfloat16`)."""
        x = np.asarray(x, dtype=np.float32)
        if x.shape[1:] != self.input_shape:
            raise ValueError(
                f"{self.kind} model expects inputs of shape (B, {self.input_shape}), got {x.shape}"
            )
        was_training = self.training
        self.eval()
        dtype = INFERENCE_DTYPES[self.hyper.get("inference_dtype", "float32")]
        emulate = dtype is torch.bfloat16 and not native_bfloat16()
        with (
            emulated_bfloat16(self) if emulate else contextlib.nullcontext(),
            torch.autocast("cpu", dtype=dtype, enabled=dtype is not None and not emulate),
        ):
            out = self(torch.from_numpy(x)).float().numpy()
        self.train(was_training)
        return out

    def prediction_error(
        self, history: np.ndarray, action: np.ndarray | None, next_state: np.ndarray
    ) -> np.ndarray:
        """``‖target − prediction‖₂`` per transition, ``(B,)`` (the norm of eq. 3/5)."""
        x, y = self.inputs_and_targets(history, action, next_state)
        return np.linalg.norm(y - self.predict(x), axis=-1)

    def set_normalization(self, x: torch.Tensor, y: torch.Tensor) -> None:
        """Standardize inputs per dimension by ``x`` ``(N, *input_shape)``; de-standardize
        the network's output by the mean and spread of what it predicts from ``y``
        ``(N, out_dim)``: ``s_{t+1}``, or the change ``s_{t+1} − s_t`` for a
        :attr:`residual` model."""
        flat = x.reshape(-1, self.in_dim)
        self.in_mean.copy_(flat.mean(0))
        self.in_std.copy_(flat.std(0).clamp_min(1e-6))
        base = self._base(x)
        rel = y if base is None else y - base
        self.out_mean.copy_(rel.mean(0))
        self.out_std.copy_(rel.std(0).clamp_min(1e-6))

    def fit_arrays(
        self,
        x: np.ndarray,
        y: np.ndarray,
        epochs: int,
        batch_size: int,
        learning_rate: float,
        seed: int,
        progress: bool = True,
        checkpoint: str | os.PathLike | None = None,
    ) -> list[float]:
        """Minimize the mean squared error in environment units (eq. 2 / eq. 4 with a
        Gaussian likelihood) with Adam (PyTorch's fused implementation). Sets the
        normalization from ``x`` and ``y``: inputs are standardized per dimension; the
        network's output is de-standardized by the mean and spread of what it predicts
        (``s_{t+1}``, or the change ``s_{t+1} − s_t`` for a :attr:`residual` model).

        ``checkpoint``: a file that holds the fit after every epoch (weights, Adam's
        state, the random states, the losses so far, the seconds spent) and that a fit of
        the same data and settings resumes from, to the same result bitwise (a fit longer
        than a session). After a resumed fit :attr:`earlier_fit_s` holds the seconds the
        earlier sessions spent on it (0 otherwise; a checkpoint from before this was
        recorded counts 0).

        Returns:
            The mean training loss of every epoch.
        """
        torch.manual_seed(seed)
        gen = torch.Generator().manual_seed(seed)
        xt = torch.as_tensor(x, dtype=torch.float32)
        yt = torch.as_tensor(y, dtype=torch.float32)
        self.set_normalization(xt, yt)
        # fused: Adam's update in one kernel per step (the per-step overhead dominates at
        # the paper's batch of 16)
        opt = torch.optim.Adam(self.parameters(), lr=learning_rate, fused=True)
        losses: list[float] = []
        fit = [float(batch_size), float(learning_rate), float(seed), *map(float, xt.shape)]
        start, self.earlier_fit_s = time.time(), 0.0
        saved = _read_checkpoint(checkpoint)
        if saved is not None:
            if saved["fit"] != fit:
                raise RseInputError(
                    f"{checkpoint}: a checkpoint of another fit (batch, learning rate, seed, "
                    f"data shape {saved['fit']}, not {fit}); remove it to start over"
                )
            self.load_state_dict(saved["model"])
            opt.load_state_dict(saved["optimizer"])
            gen.set_state(saved["generator"])
            torch.set_rng_state(saved["torch_rng"])
            losses = list(saved["losses"])
            self.earlier_fit_s = float(saved.get("wall_time_s", 0.0))
        self.train()
        bar = tqdm(
            range(len(losses), epochs), desc=f"fit {self.kind}", disable=not progress, leave=False
        )
        for _ in bar:
            perm = torch.randperm(len(xt), generator=gen)
            total = 0.0
            for i in range(0, len(xt), batch_size):
                idx = perm[i : i + batch_size]
                loss = ((self(xt[idx]) - yt[idx]) ** 2).sum(-1).mean()
                opt.zero_grad()
                loss.backward()
                opt.step()
                total += float(loss.detach()) * len(idx)
            losses.append(total / len(xt))
            bar.set_postfix(loss=f"{losses[-1]:.3g}")
            if checkpoint is not None:
                state = {
                    "fit": fit,
                    "model": self.state_dict(),
                    "optimizer": opt.state_dict(),
                    "generator": gen.get_state(),
                    "torch_rng": torch.get_rng_state(),
                    "losses": losses,
                    "wall_time_s": self.earlier_fit_s + time.time() - start,
                }
                Path(checkpoint).parent.mkdir(parents=True, exist_ok=True)
                save_torch(state, Path(checkpoint))
        self.eval()
        return losses

    def save(self, path: str | os.PathLike) -> None:
        """One file: the kind, the hyperparameters and the tensors (no pickled objects),
        written atomically (:func:`rse.atomic_write.save_torch`: nothing is left when writing
        fails, and the ``OSError`` names the file)."""
        path = Path(path)
        if path.is_dir():
            raise RseInputError(f"{path}: is a directory; give the model file's path")
        payload = {
            "kind": self.kind,
            "state_dim": self.state_dim,
            "hyper": self.hyper,
            "state_dict": self.state_dict(),
        }
        path.parent.mkdir(parents=True, exist_ok=True)
        save_torch(payload, path)


def _read_checkpoint(path: str | os.PathLike | None) -> dict[str, Any] | None:
    """A fit's checkpoint, or ``None`` where there is none or it cannot be read (a damaged
    file is removed with a warning: the fit starts over instead of failing for good)."""
    if path is None or not Path(path).is_file():
        return None
    try:
        saved = torch.load(path, map_location="cpu", weights_only=True)
        if not isinstance(saved, dict) or "fit" not in saved:
            raise ValueError("not a fit checkpoint")
    except Exception as e:  # torch raises several types for damaged files
        print(f"warning: {path}: unreadable fit checkpoint ({type(e).__name__}); starting over")
        Path(path).unlink(missing_ok=True)
        return None
    return saved


def load_payload(path: str | os.PathLike) -> dict[str, Any]:
    """Read a saved model with ``weights_only=True`` (tensors and plain data only)."""
    path = Path(path)
    if not path.is_file():
        raise RseInputError(f"{path}: model file not found")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises several types for corrupt files
        raise RseInputError(f"{path}: unreadable model file ({type(e).__name__})") from e
    if not isinstance(payload, dict) or "kind" not in payload:
        raise RseInputError(f"{path}: not an rse state-model file")
    return payload


def mlp(sizes: list[int]) -> nn.Sequential:
    """Fully connected layers with ReLU between them and a linear output."""
    layers: list[nn.Module] = []
    for a, b in zip(sizes[:-2], sizes[1:-1]):
        layers += [nn.Linear(a, b), nn.ReLU()]
    layers.append(nn.Linear(sizes[-2], sizes[-1]))
    return nn.Sequential(*layers)
