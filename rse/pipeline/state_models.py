"""The state models of a config (fitted once, stored) and the estimated rewards made
of them (eq. 3, 5, 8-28 with the config's ψ, scale and offset)."""

from __future__ import annotations

import shutil
from typing import Any

import torch

from rse.configs import ExperimentConfig, RewardVariant, StateModelSpec
from rse.demos import Demos
from rse.models import StateModel, fit_state_model, load_state_model, training_loss
from rse.rewards import EstimatedReward
from rse.store import ResultsStore
from rse.store_layout import MODEL_FILE, model_key

#: forward passes with dropout on that :func:`final_losses` averages
DROPOUT_DRAWS = 20


def demo_subset(config: ExperimentConfig, demos: Demos) -> Demos:
    """τ^1k: ``demo_subset_episodes`` of τ^2k at random (seeded)."""
    return demos.subset(config.demo_subset_episodes, seed=config.demo_seed)


def model_hyper(config: ExperimentConfig, spec: StateModelSpec) -> dict[str, Any]:
    """The fit's settings of ``spec``: the config's (``config.model_hyper``), then the
    spec's own ``overrides``."""
    return config.model_hyper(spec) | dict(spec.overrides)


def ensure_state_model(
    config: ExperimentConfig,
    store: ResultsStore,
    spec: StateModelSpec,
    demos: Demos,
    progress: bool = True,
) -> StateModel:
    """Fit (or load) one of ``config.state_models``."""
    name = model_key(spec.name)
    if not store.is_done(name):
        torch.set_num_threads(1)
        data = demos if spec.demos == "all" else demo_subset(config, demos)
        checkpoint = store.checkpoint_path(name)
        with store.writing(name) as tmp:
            model = fit_state_model(
                spec.kind,
                data,
                seed=0,
                progress=progress,
                checkpoint=checkpoint / "fit.pt",  # a fit longer than a session resumes
                **model_hyper(config, spec),
            )
            # the demonstrations' path relative to the store: identical stores, identical bytes
            source = model.hyper["demos"]
            for prefix in {f"{store.dir}/", f"{store.dir.resolve()}/"}:
                if source.startswith(prefix):
                    model.hyper["demos"] = source[len(prefix) :]
            model.save(tmp / MODEL_FILE)
            store.finish(
                tmp,
                {
                    "losses": model.hyper["losses"],
                    "n_episodes": data.n_episodes,
                    **config.model_calibration(model),
                    # the provenance's wall time then counts the earlier sessions' too
                    "earlier_wall_time_s": model.earlier_fit_s,
                },
            )
        shutil.rmtree(checkpoint, ignore_errors=True)  # the model is stored
    return load_state_model(store.path(name) / MODEL_FILE)


def final_losses(
    config: ExperimentConfig, store: ResultsStore, demos: Demos
) -> dict[str, tuple[float, float, float | None]]:
    """Each stored state model of ``config``: its last epoch's mean training loss (over
    weights that changed during the epoch), the same loss at the weights it ended with,
    on a sample of the same transitions (:func:`rse.models.training_loss`), and for a
    model with dropout the loss of the mean of :data:`DROPOUT_DRAWS` predictions with
    dropout on (``None`` without). The second well above the first says the fit ended
    on a noisy iterate; well above the third, that the network relies on dropout's noise.
    Either way the model the reward uses is worse than its loss curve says."""
    out = {}
    for spec in config.state_models:
        name = model_key(spec.name)
        if not store.is_done(name):
            continue
        model = load_state_model(store.path(name) / MODEL_FILE)
        data = demos if spec.demos == "all" else demo_subset(config, demos)
        dropout = None
        if model.hyper.get("dropout"):
            dropout = training_loss(model, data, dropout_draws=DROPOUT_DRAWS)
        epoch = float(store.result(name)["losses"][-1])
        out[spec.name] = (epoch, training_loss(model, data), dropout)
    return out


def estimated_reward(
    config: ExperimentConfig,
    store: ResultsStore,
    variant: RewardVariant,
    model: StateModel | None = None,
) -> EstimatedReward:
    """A model variant's reward from its stored model (or ``model``, already loaded),
    its scale and offset from the config (a calibrated offset from the model's stored
    result)."""
    path = model_key(variant.model)
    return EstimatedReward(
        model if model is not None else load_state_model(store.path(path) / MODEL_FILE),
        psi=variant.psi,
        scale=config.reward_scale(variant),
        offset=config.reward_offset(variant, store.result(path)),
    )
