"""State models: ``fit_state_model(kind, demos, **hyper)`` and ``load_state_model(path)``."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from rse.demos import Demos
from rse.errors import RseInputError
from rse.models.base import StateModel, load_payload
from rse.models.generative import GenerativeModel
from rse.models.image import FramePositionModel, FramePredictionModel
from rse.models.predictive import ForwardModel, LSTMModel, NextStateModel
from rse.models.stacked import FITTER, fit_stacked

#: kind → (class, default hyperparameters with the paper section they come from)
STATE_MODELS: dict[str, tuple[type[StateModel], dict[str, Any]]] = {
    "gm": (
        GenerativeModel,
        {
            "hidden": [400, 300, 400],  # §4.1.1
            "batch_size": 16,  # §4.1.1
            "epochs": 50,  # §4.1.1
            "learning_rate": 1e-3,  # not in the paper (Adam's default)
            "use_action": False,  # True: eq. 11, GM on [s, a]
        },
    ),
    "ns": (
        NextStateModel,
        {
            "hidden": [400, 300, 400],  # §4.1.2, footnote 4: as the GM
            "batch_size": 16,  # not in the paper: as the GM
            "epochs": 50,  # not in the paper: as the GM
            "learning_rate": 1e-3,  # not in the paper
            "residual": False,  # §3.2.2: h(s_t) predicts s_{t+1}; True: s_t + h(s_t)
        },
    ),
    "fm": (
        ForwardModel,
        {
            "hidden": [400, 300, 400],  # §4.1.2, footnote 6: as the GM
            "batch_size": 16,
            "epochs": 50,
            "learning_rate": 1e-3,
            "residual": False,  # eq. 17: f(s_t, a_t) predicts s_{t+1}
        },
    ),
    "lstm": (
        LSTMModel,
        {
            "history": 10,  # n of s_{t-n..t}: not in the paper
            "units": 128,  # §4.1.2, footnote 5 (§4.2: 256)
            "layers": 2,  # §4.1.2 footnote 5, §4.2
            "dropout": 0.3,  # §4.1.2, footnote 5
            "dense": 40,  # §4.1.2: a 40-unit ReLU layer (0: none)
            "target": None,  # indices of the predicted part s' of the state (eq. 20); None: all
            "batch_size": 16,
            "epochs": 50,
            "learning_rate": 1e-3,
            "residual": False,  # eq. 16, 19, 20: the LSTM predicts s_{t+1} (or s'_{t+1})
        },
    ),
    "cnn_lstm": (
        FramePositionModel,
        {
            "filters": [16, 32],  # not in the paper: a small CNN per frame
            "features": 128,  # not in the paper
            "units": 64,  # not in the paper ("LSTM", §4.3)
            "layers": 1,  # not in the paper
            "batch_size": 32,  # not in the paper
            "epochs": 10,  # not in the paper
            "learning_rate": 1e-3,  # not in the paper
        },
    ),
    "cnn3d": (
        FramePredictionModel,
        {
            "filters": 32,  # §4.4, footnote 13
            "batch_size": 8,  # §4.4
            "epochs": 50,  # §4.4
            "learning_rate": 1e-3,  # not in the paper
            # §4.4 has "a final layer to reconstruct the image"; ours predicts the last
            # frame plus a change, better by the reward check (benchmarks/predictor_form-mario.md)
            "residual": True,
            # not in the paper: "bfloat16" runs predict()'s convolutions in bfloat16 (3×
            # faster here; benchmarks/reward_precision-mario.md), training stays float32
            "inference_dtype": "float32",
        },
    ),
}


def _check_training(kind: str, h: dict[str, Any]) -> None:
    """Epochs and batch size positive integers, the learning rate a positive number: a
    fit that would take no step or diverge at once is refused before it starts."""
    for key in ("epochs", "batch_size"):
        v = h[key]
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise RseInputError(f"{kind!r}: {key} must be an integer ≥ 1, got {v!r}")
    lr = h["learning_rate"]
    if isinstance(lr, bool) or not isinstance(lr, (int, float)) or not 0 < lr < math.inf:
        raise RseInputError(f"{kind!r}: learning_rate must be a positive number, got {lr!r}")


def _build(kind: str, state_dim: int, hyper: dict[str, Any]) -> StateModel:
    cls, _ = STATE_MODELS[kind]
    return cls(state_dim, hyper)


def training_arrays(model: StateModel, demos: Demos) -> tuple[np.ndarray, np.ndarray]:
    """What :func:`fit_state_model` fits ``model``'s kind on: inputs ``(N, *input_shape)``
    and targets ``(N, out_dim)`` from ``demos`` (a GM of states: every demonstrated state,
    s_0 included, as both; a ``cnn_lstm``: the next position as the target)."""
    if model.history_length == 0 and not model.uses_action:
        states = demos.all_states()
        return states, states
    history, next_state, action = demos.transitions(history=max(model.history_length, 1))
    if model.kind == "cnn_lstm":  # the model predicts the next position, not the next frames
        next_state = demos.next_positions()
    return model.inputs_and_targets(history, action, next_state)


#: transitions :func:`training_loss` draws by default
TRAINING_LOSS_SAMPLE = 100_000


def training_loss(
    model: StateModel,
    demos: Demos,
    sample: int | None = TRAINING_LOSS_SAMPLE,
    batch: int = 65_536,
    dropout_draws: int = 0,
) -> float:
    """The fit's loss, the mean over :func:`training_arrays` of ‖target − prediction‖²,
    at ``model``'s weights (eval mode, :meth:`StateModel.predict`), on ``sample`` of them
    drawn without replacement (seed 0; ``None``: all). A fit's last-epoch loss
    (``hyper["losses"][-1]``) averages over weights that change during the epoch; this is
    the loss of the weights it ended with.

    ``dropout_draws`` > 0: the prediction is instead the mean of that many forward passes
    with dropout on (train mode; the masks from torch seeded 0 once, in a forked RNG, so
    the caller's torch random state is left as it was), as the fit saw the network; far
    below the eval-mode loss, it says the network relies on dropout's noise, and its
    eval-mode predictions (the reward's) are of inputs it never trained on."""
    x, y = training_arrays(model, demos)
    if sample is not None and sample < len(x):
        keep = np.sort(np.random.default_rng(0).choice(len(x), sample, replace=False))
        x, y = x[keep], y[keep]

    def predict(xb: np.ndarray) -> np.ndarray:
        if not dropout_draws:
            return model.predict(xb)
        was_training = model.training
        model.train()
        with torch.no_grad():
            xt = torch.as_tensor(xb, dtype=torch.float32)
            out = sum(model(xt) for _ in range(dropout_draws)) / dropout_draws
        model.train(was_training)
        return out.numpy()

    total = 0.0
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        for i in range(0, len(x), batch):
            error = y[i : i + batch].astype(np.float64) - predict(x[i : i + batch])
            total += float((error.reshape(len(error), -1) ** 2).sum())
    return total / len(x)


#: hyperparameters a kind takes besides its defaults' (absent: the behaviour before the
#: option existed, so the models saved before it keep their bytes)
OPTIONAL_HYPER: dict[str, dict[str, str]] = {
    "lstm": {"dropout_at": "where dropout acts in training (rse.models.predictive.DROPOUT_AT)"},
}

#: how a model is fitted (``fitter=``): one at a time (:meth:`StateModel.fit_arrays`), or
#: stacked with others of its kind and shape (:mod:`rse.models.stacked`)
FITTERS = ("single", "stacked")


@dataclass(frozen=True)
class FitJob:
    """One fit of :func:`fit_state_models`: a kind, its demonstrations, its seed and its
    hyperparameters (overrides of the kind's defaults), and the file to checkpoint it in."""

    kind: str
    demos: Demos
    seed: int = 0
    hyper: dict[str, Any] = field(default_factory=dict)
    checkpoint: str | os.PathLike | None = None


def _prepare(job: FitJob) -> tuple[StateModel, dict[str, Any], np.ndarray, np.ndarray]:
    """The validated settings of ``job``, its model with its initial weights (drawn after
    ``torch.manual_seed(seed)``) and its training arrays."""
    kind, demos, hyper = job.kind, job.demos, job.hyper
    if kind not in STATE_MODELS:
        raise RseInputError(f"unknown state model {kind!r}; known: {', '.join(STATE_MODELS)}")
    _, defaults = STATE_MODELS[kind]
    unknown = set(hyper) - set(defaults) - set(OPTIONAL_HYPER.get(kind, {}))
    if unknown:
        raise RseInputError(f"unknown hyperparameter(s) for {kind!r}: {', '.join(sorted(unknown))}")
    h = {**defaults, **hyper}
    _check_training(kind, h)
    cls, _ = STATE_MODELS[kind]
    image = getattr(cls, "image_input", False)
    if image:
        if len(demos.state_shape) != 3:
            raise RseInputError(
                f"{demos.source}: {kind!r} needs stacked frames (n, H, W), got {demos.state_shape}"
            )
        if cls.kind == "cnn_lstm" and demos.positions is None:
            raise RseInputError(f"{demos.source}: {kind!r} needs positions in the demonstrations")
        h["frame_shape"] = list(demos.state_shape)
        if cls.kind == "cnn_lstm":
            h["position_dim"] = int(demos.positions[0].shape[1])
    elif len(demos.state_shape) != 1:
        raise RseInputError(
            f"{demos.source}: {kind!r} needs vector states, got {demos.state_shape}"
        )
    if h.get("use_action") or cls.uses_action:
        if demos.actions is None:
            raise RseInputError(f"{demos.source}: {kind!r} with actions needs demo actions")
        h["action_dim"] = int(np.prod(demos.action_shape))
    torch.manual_seed(job.seed)  # the initial weights too
    model = _build(kind, int(np.prod(demos.state_shape)), h)
    x, y = training_arrays(model, demos)
    return model, h, x, y


def _finish(
    model: StateModel, job: FitJob, losses: list[float], fitter: str, batch: int = 1
) -> StateModel:
    bad = next((i for i, loss in enumerate(losses) if not math.isfinite(loss)), None)
    if bad is not None:
        raise RseInputError(
            f"{job.demos.source}: the {job.kind!r} fit diverged (loss {losses[bad]} in epoch "
            f"{bad + 1}); are the states' values in a sane range?"
        )
    model.hyper["losses"] = losses
    model.hyper["optimizer"] = "Adam, fused"  # earlier fits: Adam, foreach (rounds differently)
    model.hyper["seed"] = job.seed
    model.hyper["demos"] = job.demos.source
    if fitter != "single":  # a single fit's hyper as before the option existed
        model.hyper["fitter"] = fitter
        model.hyper["fit_batch"] = batch  # 1 or more: its bits (rse.models.stacked)
    return model


def fit_state_model(
    kind: str,
    demos: Demos,
    *,
    seed: int = 0,
    progress: bool = True,
    checkpoint: str | os.PathLike | None = None,
    fitter: str = "single",
    **hyper: Any,
) -> StateModel:
    """Fit a state model of ``kind`` to expert demonstrations.

    Args:
        kind: one of :data:`STATE_MODELS` (``"gm"``, ``"ns"``, ``"fm"``, ``"lstm"``,
            ``"cnn_lstm"``, ``"cnn3d"``; the last two on stacked frames, ``cnn_lstm`` with
            positions).
        demos: the expert's state trajectories (and actions, for ``use_action``).
        seed: seeds initialization and minibatch order.
        progress: show a progress bar.
        checkpoint: a file to keep the fit in after every epoch and to resume it from
            (:meth:`StateModel.fit_arrays`).
        fitter: ``"single"`` (:meth:`StateModel.fit_arrays`) or ``"stacked"`` (the fit of
            :func:`fit_state_models`, alone; in a batch of two or more a model's bits
            do not depend on its batch-mates, alone it agrees to the last bits).
        **hyper: overrides of the kind's defaults (see :data:`STATE_MODELS`).

    Returns:
        The fitted model, in eval mode; ``model.hyper["losses"]`` holds the loss per epoch.
    """
    job = FitJob(kind, demos, seed, hyper, checkpoint)
    if fitter == "stacked":
        return fit_state_models([job], progress=progress)[0]
    if fitter != "single":
        raise RseInputError(f"fitter must be one of {', '.join(FITTERS)}, got {fitter!r}")
    model, h, x, y = _prepare(job)
    losses = model.fit_arrays(
        x,
        y,
        h["epochs"],
        h["batch_size"],
        h["learning_rate"],
        seed=seed,
        progress=progress,
        checkpoint=checkpoint,
    )
    return _finish(model, job, losses, "single")


def fit_state_models(jobs: Sequence[FitJob], progress: bool = True) -> list[StateModel]:
    """Fit K state models of one kind and shape at once (:mod:`rse.models.stacked`):
    each as it would be fitted in any other batch of two or more, bitwise, and as
    :func:`fit_state_model` fits it alone to float32 rounding; at about the price of K
    single fits on the CPUs measured (``benchmarks/results-fits.md``). The jobs may
    differ in seed, demonstrations (of one size), dropout and its placement, and
    ``residual``; epochs, batch size and learning rate are shared.

    Returns:
        The fitted models in ``jobs``' order, in eval mode, each with its own losses.
    """
    prepared = [_prepare(job) for job in jobs]
    shared = {(h["epochs"], h["batch_size"], h["learning_rate"]) for _, h, _, _ in prepared}
    if len(shared) != 1:
        raise RseInputError(f"stacked fits share epochs, batch size and learning rate: {shared}")
    ((epochs, batch_size, learning_rate),) = shared
    models = [m for m, _, _, _ in prepared]
    losses = fit_stacked(
        models,
        [(x, y) for _, _, x, y in prepared],
        [job.seed for job in jobs],
        epochs,
        batch_size,
        learning_rate,
        progress=progress,
        checkpoints=[job.checkpoint for job in jobs],
    )
    return [_finish(m, job, ls, FITTER, len(jobs)) for m, job, ls in zip(models, jobs, losses)]


def load_state_model(path: str | os.PathLike) -> StateModel:
    """Load a model written by ``StateModel.save`` (``weights_only=True``)."""
    payload = load_payload(path)
    kind = payload["kind"]
    if kind not in STATE_MODELS:
        raise RseInputError(f"{path}: unknown state model kind {kind!r}")
    try:
        model = _build(kind, int(payload["state_dim"]), payload["hyper"])
        model.load_state_dict(payload["state_dict"])
    except (KeyError, RuntimeError) as e:
        raise RseInputError(f"{path}: model file does not match its kind {kind!r} ({e})") from e
    model.eval()
    return model


__all__ = [
    "FITTERS",
    "FitJob",
    "OPTIONAL_HYPER",
    "STATE_MODELS",
    "ForwardModel",
    "FramePositionModel",
    "FramePredictionModel",
    "GenerativeModel",
    "LSTMModel",
    "NextStateModel",
    "StateModel",
    "TRAINING_LOSS_SAMPLE",
    "fit_state_model",
    "fit_state_models",
    "load_state_model",
    "training_arrays",
    "training_loss",
]
