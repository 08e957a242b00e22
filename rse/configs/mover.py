"""The point mover avoiding an obstacle (§4.2, Fig. 4-5): its config and profiles."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rse.agents import DDPGSettings
from rse.configs.base import (
    Claim,
    DDPGExperimentConfig,
    RewardVariant,
    StateModelSpec,
    lstm_hyper,
    param,
)

_Q_MOVER = (
    "The LSTM based prediction method learns to reach the target faster than the dense "
    "reward, while LSTM (s') has the best overall performance by learning with human-guided "
    "demonstration data."
)


@dataclass(frozen=True)
class MoverConfig(DDPGExperimentConfig):
    """The point mover avoiding an obstacle, paper §4.2, Fig. 4 and 5."""

    env_id: str = param("rse/MoverObstacle-v0", "§4.2")
    episode_steps: int = param(500, "§4.2: 500 steps per episode")
    demo_episodes: int = param(800, "§4.2: 800 human-guided demonstrations (here: scripted)")
    ddpg: DDPGSettings = param(
        DDPGSettings(net_arch=(64, 64), buffer_size=500_000), "§6.3: 64-64, replay 500k"
    )
    lstm_history: int = param(5, "not in the paper: n of the history s_{t-n..t}")
    lstm_units: int = param(256, "§4.2: two LSTM layers of 256 units")
    lstm_layers: int = param(2, "§4.2")
    lstm_dropout: float = param(0.0, "not in the paper")
    model_batch_size: int = param(16, "not in the paper: as the reacher's GM")
    model_epochs: int = param(50, "not in the paper: as the reacher's GM")
    model_learning_rate: float = param(1e-3, "not in the paper")
    sigma1: float = param(0.005, "§4.2: σ1 of eq. 19 (footnote 8: tried 0.002, 0.005)")
    sigma2: float = param(0.002, "§4.2: σ2 of eq. 20 (footnote 8)")
    selected_state: tuple[int, ...] = param(
        (2, 3), "§4.2 leaves s' open: we predict the velocity ṗ, the part an action sets"
    )
    predictor_residual: bool = param(
        False, "§4.2: the LSTMs predict s_{t+1} (s'_{t+1}); True: s_t plus a change (ablation)"
    )
    guide_pause_rate: float = param(
        0.0,
        "§4.2: the demonstrations guide the mover to the target; 0.01: the guide pauses "
        "5-20 steps at that rate per step (our earlier default, an ablation)",
    )
    demos_end_at_target: bool = param(
        True,
        "§4.2: a demonstration ends when the mover reaches the target (distance < 0.05); "
        "False: it rests there until step 500 (our earlier default, an ablation)",
    )

    experiment = "mover"
    section = "4.2"
    paper_figure = "Fig. 5"
    title = "mover avoiding an obstacle"
    expert_kind = "scripted"
    control = "dense_target"  # eq. 18 is flat behind the target (rse.envs.mover)
    expert_description = "scripted guide (rse.scripted_experts.MoverGuide)"
    variants = (
        RewardVariant("dense", "Dense (18)", env_reward="dense"),
        RewardVariant("lstm", "LSTM (19)", model="lstm", psi="gaussian", scale="lstm_scale"),
        RewardVariant(
            "lstm_selected",
            "LSTM (s') (20)",
            model="lstm_selected",
            psi="gaussian",
            scale="lstm_selected_scale",
        ),
        RewardVariant(
            "lstm_unsquared",
            "LSTM (19), ‖e‖ unsquared as printed",
            model="lstm",
            psi="gaussian_unsquared",
            scale="lstm_scale",
            ablation=True,
        ),
        RewardVariant(
            "dense_target",
            "Dense (18) without the obstacle term",
            env_reward="target",
            ablation=True,
        ),
        RewardVariant(
            "lstm_control",
            "Constant: LSTM (19)'s mean on the expert",
            control_of="lstm",
            ablation=True,
        ),
        RewardVariant(
            "lstm_selected_control",
            "Constant: LSTM (s') (20)'s mean on the expert",
            control_of="lstm_selected",
            ablation=True,
        ),
        # the state-only methods after the paper (rse.lfo), not in Fig. 5
        RewardVariant("gaifo", "GAIfO", lfo="gaifo", ablation=True),
        RewardVariant("bco", "BCO(α)", lfo="bco", ablation=True),
    )
    later_against = "lstm_selected"  # §4.2: "LSTM (s') has the best overall performance"
    state_models = (StateModelSpec("lstm", "lstm"), StateModelSpec("lstm_selected", "lstm"))
    claims = (
        Claim(
            "LSTM (19) reaches the target faster than dense (18)",
            "lstm",
            "dense",
            "above",
            "early",
            quote=_Q_MOVER,
            source="§4.2",
        ),
        Claim(
            "LSTM (s') (20) is above LSTM (19)",
            "lstm_selected",
            "lstm",
            "above",
            "final",
            quote=_Q_MOVER,
            source="§4.2",
        ),
        Claim(
            "LSTM (s') (20) is above dense (18)",
            "lstm_selected",
            "dense",
            "above",
            "final",
            quote=_Q_MOVER,
            source="§4.2",
        ),
    )

    def scripted_expert(self, seed: int) -> Any:
        from rse.scripted_experts import MoverGuide

        return MoverGuide(seed=seed, pause_rate=self.guide_pause_rate)

    def env_kwargs(self, variant: RewardVariant | None = None) -> dict[str, Any]:
        return {"reward": "dense" if variant is None else variant.env_reward}

    def demo_ends(self, info: dict[str, Any]) -> bool:
        return self.demos_end_at_target and bool(info["reached"])

    @property
    def lstm_scale(self) -> float:
        """1/(2σ1²) of eq. 19."""
        return 1.0 / (2 * self.sigma1**2)

    @property
    def lstm_selected_scale(self) -> float:
        """1/(2σ2²) of eq. 20."""
        return 1.0 / (2 * self.sigma2**2)

    def model_hyper(self, spec: StateModelSpec) -> dict[str, Any]:
        target = list(self.selected_state) if spec.name == "lstm_selected" else None
        return {
            **lstm_hyper(self, dense=0, target=target),  # §4.2 names no extra layer
            "residual": self.predictor_residual,
            "batch_size": self.model_batch_size,
            "epochs": self.model_epochs,
            "learning_rate": self.model_learning_rate,
        }


PROFILES: dict[str, dict[str, dict[str, Any]]] = {}
PROFILES["mover"] = {
    "smoke": {
        "episode_steps": 100,
        "demo_episodes": 20,
        "model_batch_size": 256,
        "model_epochs": 2,
        "lstm_units": 32,
        "agent_episodes": 4,
        "eval_every_episodes": 2,
        "eval_episodes": 2,
        "final_evaluations": 1,
        "ddpg": {"buffer_size": 20_000, "learning_starts": 100},
    },
    # dense reached 0.47 of the guide in 50 episodes, still rising: 200; the LSTMs at
    # batch 16 for 50 epochs (as the reacher's GM)
    "default": {
        "agent_episodes": 200,
        "eval_every_episodes": 4,
        "eval_episodes": 5,
    },
    "paper": {},
}
#: the experiments this module defines (collected by ``rse.configs``)
CONFIGS = {"mover": MoverConfig}
