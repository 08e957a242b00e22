"""The reacher task of §4.1, what its two experiments share: :class:`ReacherConfig`, a
DDPG expert trained on the dense reward, its demonstrations, GM-family state models
trained as the GM, and the env's reward settings. The experiments are
:mod:`rse.configs.reacher_fixed` (§4.1.1) and :mod:`rse.configs.reacher_random`
(§4.1.2); this module defines none (``rse.configs`` skips it)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rse.configs.base import DDPGExperimentConfig, RewardVariant, StateModelSpec, param


@dataclass(frozen=True)
class ReacherConfig(DDPGExperimentConfig):
    """The reacher experiments (§4.1): a DDPG expert, GM-family models, r_env, BC."""

    measure_label = "mean end-effector distance to the target"

    env_id: str = param("rse/ReacherFixed-v0", "§4.1.1")
    episode_steps: int = param(500, "§4.1.1: 500 steps per episode")
    action_cost_weight: float = param(
        0.05, "§4.1.1 writes $r^{env}$ = −‖a‖ (w = 1); with it DDPG learns far less (deviation 1)"
    )
    expert_episodes: int = param(
        1000, "§4.1.1: expert trained with the dense reward for 1k episodes"
    )
    expert_seed: int = param(0, "not in the paper")
    demo_episodes: int = param(2000, "§4.1.1: τ^2k, states of 2000 expert episodes")
    demo_subset_episodes: int = param(1000, "§4.1.1: τ^1k, 1000 episodes of τ^2k at random")
    gm_hidden: tuple[int, ...] = param((400, 300, 400), "§4.1.1: 400-300-400, ReLU")
    gm_batch_size: int = param(16, "§4.1.1")
    gm_epochs: int = param(50, "§4.1.1")
    gm_learning_rate: float = param(1e-3, "not in the paper: Adam's default")
    alpha: float = param(100.0, "§4.1.1: α of the sparse reward, eq. 7")
    beta: float = param(100.0, "§4.1.1: β of the GM rewards, eq. 8-11")
    bc_epochs: int = param(10, "not in the paper")
    bc_batch_size: int = param(256, "not in the paper")
    bc_learning_rate: float = param(1e-3, "not in the paper")

    def model_hyper(self, spec: StateModelSpec) -> dict[str, Any]:
        """Every model trains as the GM and has its hidden layers (§4.1.2, footnotes 4, 6)."""
        hyper = {
            "batch_size": self.gm_batch_size,
            "epochs": self.gm_epochs,
            "learning_rate": self.gm_learning_rate,
        }
        if spec.kind != "lstm":
            hyper["hidden"] = list(self.gm_hidden)
        if spec.kind == "gm":
            hyper["use_action"] = spec.use_action
        return hyper

    def env_kwargs(self, variant: RewardVariant | None = None) -> dict[str, Any]:
        weight = self.action_cost_weight
        if variant is not None and variant.action_cost_weight is not None:
            weight = variant.action_cost_weight
        reward = "dense" if variant is None else variant.env_reward
        return {"reward": reward, "action_cost_weight": weight, "sparse_alpha": self.alpha}
