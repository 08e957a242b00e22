"""Flappy Bird from pixels (§4.3, Fig. 6): its config and profiles."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rse.agents import DQNSettings
from rse.configs.base import (
    Claim,
    ExperimentConfig,
    RewardVariant,
    StateModelSpec,
    StepBudget,
    param,
)


@dataclass(frozen=True)
class FlappyConfig(StepBudget, ExperimentConfig):
    """Flappy Bird from pixels, paper §4.3, Fig. 6: a position-predicting reward, DQN."""

    env_id: str = param("rse/FlappyBird-v0", "§4.3: Lau (2017)'s game")
    episode_steps: int = param(
        2000, "not in the paper: frames per episode at most (2000: about 50 pipes)"
    )
    demo_episodes: int = param(10, "§4.3: 10 episodes of a trained agent (here: a planner)")
    planner_horizon: int = param(40, "not in the paper: frames the scripted expert looks ahead")
    dqn: DQNSettings = param(DQNSettings(), "§6.4 and Lau (2017) (see DQNSettings)")
    agent_steps: int = param(1_000_000, "not in the paper: frames per curve")
    eval_every_steps: int = param(10_000, "not in the paper")
    eval_episodes: int = param(5, "not in the paper: episodes of each evaluation")
    sigma: float = param(0.02, "§4.3: σ of eq. 22, on positions as fractions of the screen")
    model_filters: tuple[int, ...] = param((16, 32), "not in the paper: the CNN of the LSTM")
    model_features: int = param(128, "not in the paper")
    model_units: int = param(64, "not in the paper: the paper's model is an LSTM")
    model_epochs: int = param(10, "not in the paper")
    model_batch_size: int = param(32, "not in the paper")
    model_learning_rate: float = param(1e-3, "not in the paper")
    bc_epochs: int = param(10, "not in the paper")
    bc_batch_size: int = param(32, "not in the paper")
    bc_learning_rate: float = param(1e-4, "not in the paper")

    experiment = "flappy"
    still_label = "never flapping"
    section = "4.3"
    paper_figure = "Fig. 6"
    title = "Flappy Bird from pixels"
    expert_kind = "scripted"
    expert_description = "look-ahead planner (rse.scripted_experts.FlappyPlanner)"
    measure = "pipes"
    learned_level = 20.0  # of the 26 pipes of an episode
    learned_on = "pipes"
    measure_reduce = "last"
    measure_label = "pipes passed per episode"
    position_key = "bird_position"
    curve_x = "timesteps"
    variants = (
        RewardVariant("dense", "Dense (21)", env_reward="dense"),
        RewardVariant("lstm", "LSTM (22)", model="lstm", psi="gaussian", scale="lstm_scale"),
        RewardVariant("bc", "Behaviour cloning", behaviour_cloning=True),
        RewardVariant(
            "lstm_control",
            "Constant: LSTM (22)'s mean on the expert",
            control_of="lstm",
            ablation=True,
        ),
    )
    state_models = (StateModelSpec("lstm", "cnn_lstm"),)
    claims = (
        Claim(
            "LSTM (22) is above the dense reward (21)",
            "lstm",
            "dense",
            "above",
            "final",
            quote='Figure 6 shows the result of LSTM reward is better than normal "hand-crafted" '
            "reward.",
            source="§4.3",
        ),
        Claim(
            "LSTM (22) is above behaviour cloning",
            "lstm",
            "bc",
            "above",
            "final",
            quote="Also, LSTM has better convergence than BC result; the reason is the number "
            "of demonstrations is not enough for behavior cloning method.",
            source="§4.3",
        ),
    )

    @property
    def lstm_scale(self) -> float:
        """1/(2σ²) of eq. 22."""
        return 1.0 / (2 * self.sigma**2)

    def scripted_expert(self, seed: int) -> Any:
        """The look-ahead planner (deterministic: ``seed`` is not used)."""
        from rse.scripted_experts import FlappyPlanner

        return FlappyPlanner(horizon=self.planner_horizon)

    @property
    def agent_settings(self) -> DQNSettings:
        return self.dqn

    def model_hyper(self, spec: StateModelSpec) -> dict[str, Any]:
        return {
            "filters": list(self.model_filters),
            "features": self.model_features,
            "units": self.model_units,
            "epochs": self.model_epochs,
            "batch_size": self.model_batch_size,
            "learning_rate": self.model_learning_rate,
        }


# DQN on frames runs at about 95 steps/s on an idle core here, 65 with both cores
# training (benchmarks/results.md): the default profile trains each curve for 100k
# frames (20-30 minutes), batch 32 every 4 frames (the paper's batch 256, or a step every
# frame: about 12 and 17 steps/s with both cores busy)
PROFILES: dict[str, dict[str, dict[str, Any]]] = {}
PROFILES["flappy"] = {
    "smoke": {
        "episode_steps": 200,
        "demo_episodes": 2,
        "agent_steps": 600,
        "eval_every_steps": 300,
        "eval_episodes": 1,
        "model_epochs": 1,
        "bc_epochs": 1,
        "final_evaluations": 1,
        "dqn": {"buffer_size": 2_000, "batch_size": 32, "learning_starts": 200, "train_freq": 4},
    },
    "default": {
        "episode_steps": 1000,
        "agent_steps": 100_000,
        "eval_every_steps": 5_000,
        "model_epochs": 5,
        "bc_epochs": 5,
        "dqn": {
            "buffer_size": 50_000,
            "batch_size": 32,
            "learning_rate": 1e-4,
            "learning_starts": 5_000,
            "train_freq": 4,
        },
    },
    "paper": {},
}

#: the experiments this module defines (collected by ``rse.configs``)
CONFIGS = {"flappy": FlappyConfig}
