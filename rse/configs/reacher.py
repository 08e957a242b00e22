"""The reacher experiments (§4.1): to a fixed point (Fig. 2a, 3, 8) and to a random
point (Fig. 2b); their configs and profiles."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rse.configs.base import (
    Claim,
    DDPGExperimentConfig,
    RewardVariant,
    StateModelSpec,
    lstm_hyper,
    param,
)

_Q_NEAR_DENSE = (
    'The proposed method, especially "GM with r_t^{env} ", manages to achieve a score nearing '
    "that of the dense reward, with the performance being much better as compared to the "
    "sparse reward setting."
)
_Q_FASTER = (
    "Moreover, the learning curves based on the rewards estimated with the generative model "
    "show a faster convergence rate."
)
_Q_ENV = (
    "However, the result without environment specific reward, i.e. with the additional "
    "action regularization term, takes a longer time to converge."
)
_Q_GM_FAILS = (
    "As expected, the GM based reward estimation fails to work well in this relatively "
    "complex experimental setting."
)
_Q_FM_POOR = "The FM based reward function also performs poorly in this experiment."
_Q_BEST = (
    "The LSTM based prediction method gives the best results, reaching close to the "
    "performance obtained with dense hand engineered reward function."
)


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


@dataclass(frozen=True)
class ReacherFixedConfig(ReacherConfig):
    """Reacher to a fixed point, paper §4.1.1, Fig. 2a, 3 and 8."""

    map_grid: int = param(45, "Fig. 3: grid points per axis", affects_runs=False)
    map_states: int = param(
        1000, "Fig. 3: states averaged per end-effector position", affects_runs=False
    )

    experiment = "reacher_fixed"
    section = "4.1.1"
    paper_figure = "Fig. 2a"
    title = "reacher to a fixed point"
    variants = (
        RewardVariant("dense", "Dense (6)", env_reward="dense"),
        RewardVariant("sparse", "Sparse (7)", env_reward="sparse"),
        RewardVariant("gm", "GM (8)", model="gm_2k", scale="beta"),
        RewardVariant(
            "gm_env", "GM with $r^{env}$ (9)", model="gm_2k", env_term=True, scale="beta"
        ),
        RewardVariant("gm_1k", "GM 1000 episodes (10)", model="gm_1k", env_term=True, scale="beta"),
        RewardVariant(
            "gm_action",
            "GM [state, action] (11)",
            model="gm_2k_action",
            env_term=True,
            scale="beta",
        ),
        RewardVariant("bc", "Behaviour cloning", behaviour_cloning=True),
        RewardVariant(
            "dense_paper_cost",
            "Dense (6), $r^{env}$ = −‖a‖ as written",
            action_cost_weight=1.0,
            ablation=True,
        ),
        RewardVariant(
            "gm_env_paper_cost",
            "GM with $r^{env}$ (9), $r^{env}$ = −‖a‖ as written",
            model="gm_2k",
            env_term=True,
            scale="beta",
            action_cost_weight=1.0,
            ablation=True,
        ),
        RewardVariant(
            "gm_env_low_lr",
            "GM with $r^{env}$ (9), its GM at learning rate 10⁻⁴",
            model="gm_2k_low_lr",
            env_term=True,
            scale="beta",
            ablation=True,
        ),
    )
    state_models = (
        StateModelSpec("gm_2k", "gm", "all"),
        StateModelSpec("gm_1k", "gm", "subset"),
        StateModelSpec("gm_2k_action", "gm", "all", use_action=True),
        # the paper gives no learning rate: at `gm_learning_rate` the τ^2k GM ends on an
        # iterate 2.7x above its last epoch's mean loss (the page's table); a tenth of it
        StateModelSpec("gm_2k_low_lr", "gm", "all", overrides=(("learning_rate", 1e-4),)),
    )
    claims = (
        Claim(
            "GM with $r^{env}$ (9) reaches a score near the dense reward (6)",
            "gm_env",
            "dense",
            "near",
            "final",
            quote=_Q_NEAR_DENSE,
            source="§4.1.1",
        ),
        Claim(
            "GM with $r^{env}$ (9) is far above the sparse reward (7)",
            "gm_env",
            "sparse",
            "above",
            "final",
            quote=_Q_NEAR_DENSE,
            source="§4.1.1",
        ),
        Claim(
            "GM with $r^{env}$ (9) converges faster than the dense reward (6): above it early",
            "gm_env",
            "dense",
            "above",
            "early",
            quote=_Q_FASTER,
            source="§4.1.1",
        ),
        Claim(
            "GM with $r^{env}$ (9) converges faster than the sparse reward (7): above it early",
            "gm_env",
            "sparse",
            "above",
            "early",
            quote=_Q_FASTER,
            source="§4.1.1",
        ),
        Claim(
            "GM with $r^{env}$ (9) learns faster than GM without it (8)",
            "gm_env",
            "gm",
            "above",
            "early",
            quote=_Q_ENV,
            source="§4.1.1",
        ),
        Claim(
            "GM with $r^{env}$ = −‖a‖ as written (9) learns faster than GM without it (8)",
            "gm_env_paper_cost",
            "gm",
            "above",
            "early",
            quote=_Q_ENV,
            source="§4.1.1",
        ),
        Claim(
            "GM on τ^2k (9) is above GM on τ^1k (10)",
            "gm_env",
            "gm_1k",
            "above",
            "final",
            quote="The GM reward based on τ^{1k} underperforms as compared with GM reward "
            "based on τ^{2k} because of the lack of demonstration data.",
            source="§4.1.1",
        ),
        Claim(
            "GM on τ^2k has the better reward map (Fig. 3)",
            "gm_env",
            None,
            "untested",
            "final",
            quote="GM estimated reward using τ^{2k} has better reward map as compared to GM "
            "estimated reward using τ^{1k} .",
            source="§4.1.1",
            why="the page draws both maps (Fig. 3) but the paper gives no measure of a "
            "map's quality to test",
        ),
        Claim(
            "Behaviour cloning achieves good performance (read: at least near dense (6))",
            "bc",
            "dense",
            "at least",
            "final",
            quote="If the demonstrations contain the action information in addition to state "
            "information, behavior cloning achieves good performance.",
            source="§4.1.1",
        ),
        Claim(
            "GM with $r^{env}$ (9) is above GM [state, action] (11)",
            "gm_env",
            "gm_action",
            "above",
            "final",
            quote="Surprisingly, however, when using both state and action information in the "
            'generative model, "GM [state, action]", the performance of the agent is '
            "comparatively poor.",
            source="§4.1.1",
        ),
    )
    ablation_claims = (
        Claim(
            "GM with $r^{env}$ (9), its GM at learning rate 10⁻⁴, reaches a score near the "
            "dense reward (6)",
            "gm_env_low_lr",
            "dense",
            "near",
            "final",
            quote=_Q_NEAR_DENSE,
            source="§4.1.1",
        ),
    )


@dataclass(frozen=True)
class ReacherRandomConfig(ReacherConfig):
    """Reacher to a random point, paper §4.1.2, Fig. 2b."""

    env_id: str = param("rse/ReacherRandom-v0", "§4.1.2")
    episode_steps: int = param(400, "§4.1.2: 400 steps per episode")
    expert_episodes: int = param(1000, "§4.1.2 as §4.1.1: DDPG on the dense reward")
    demo_episodes: int = param(2000, "§4.1.2: states of 2000 expert episodes")
    beta: float = param(1.0, "§4.1.2: β = 1 (eq. 14)")
    gamma: float = param(10.0, "§4.1.2: γ = 10 (eq. 15-17)")
    lstm_history: int = param(5, "not in the paper: n of the history s_{t-n..t}")
    lstm_units: int = param(128, "§4.1.2, footnote 5: two LSTM layers of 128 units")
    lstm_layers: int = param(2, "§4.1.2, footnote 5")
    lstm_dropout: float = param(0.3, "§4.1.2, footnote 5: 30% dropout")
    lstm_dense: int = param(40, "§4.1.2: then a 40-unit ReLU layer")
    lstm_epochs: int | None = param(
        None,
        "§4.1.2, footnotes 4 and 6: as the GM (§4.1.1); None: gm_epochs",
        hashed_when_none=False,
    )
    predictor_residual: bool = param(
        False,
        "§3.2.2: NS, LSTM and FM predict s_{t+1}; True: s_t plus a learned change (ablation)",
    )

    experiment = "reacher_random"
    # §4.1.2: "The LSTM based prediction method gives the best results"
    later_against = "lstm_residual"
    section = "4.1.2"
    paper_figure = "Fig. 2b"
    title = "reacher to a random point"
    variants = (
        RewardVariant("dense", "Dense (12)", env_reward="dense"),
        RewardVariant("sparse", "Sparse (13)", env_reward="sparse"),
        RewardVariant("gm", "GM (14)", model="gm", env_term=True, scale="beta"),
        RewardVariant("ns", "NS (15)", model="ns", env_term=True, scale="gamma"),
        # LSTM (16) as benchmarks/lstm_readings.py's committed rule picked it from the
        # reward check alone: reading 3 of footnote 5 (dropout between the layers, the
        # change s_{t+1} − s_t predicted), the paper's 50 epochs
        RewardVariant(
            "lstm_residual", "LSTM (16)", model="lstm_residual", env_term=True, scale="gamma"
        ),
        RewardVariant("fm", "FM (17)", model="fm", env_term=True, scale="gamma"),
        RewardVariant("bc", "Behaviour cloning", behaviour_cloning=True),
        # the state-only methods after the paper (rse.lfo), not in Fig. 2b
        RewardVariant("gaifo", "GAIfO", lfo="gaifo", ablation=True),
        RewardVariant("bco", "BCO(α)", lfo="bco", ablation=True),
        # the first reading (s_{t+1} outright, 20 epochs): its reward fails its check
        RewardVariant(
            "lstm",
            "LSTM as first read",
            model="lstm",
            env_term=True,
            scale="gamma",
            ablation=True,
        ),
        RewardVariant(
            "lstm_no_dropout",
            "LSTM as first read, no dropout",
            model="lstm_no_dropout",
            env_term=True,
            scale="gamma",
            ablation=True,
        ),
    )
    state_models = (
        StateModelSpec("gm", "gm"),
        StateModelSpec("ns", "ns"),
        StateModelSpec("lstm", "lstm"),
        StateModelSpec("fm", "fm"),
        # footnote 5's 30% dropout: at batch 16 the LSTM's eval-mode predictions drift
        # away from its training-mode ones as the fit goes on (the page measures it); the
        # same fit without it, an ablation
        StateModelSpec("lstm_no_dropout", "lstm", overrides=(("dropout", 0.0),)),
        # the reading benchmarks/lstm_readings.py picked (its fit, resumed to the paper's
        # 50 epochs, seeds this model's checkpoint: the same bits)
        StateModelSpec(
            "lstm_residual",
            "lstm",
            overrides=(("dropout_at", "between"), ("residual", True), ("epochs", 50)),
        ),
    )
    claims = (
        *(
            Claim(
                f"{label} is above the sparse reward (13)",
                name,
                "sparse",
                "above",
                "final",
                quote="In all cases using estimated rewards performances significantly better "
                "than the sparse reward case.",
                source="§4.1.2",
            )
            for name, label in (
                ("gm", "GM (14)"),
                ("ns", "NS (15)"),
                ("lstm_residual", "LSTM (16)"),
                ("fm", "FM (17)"),
            )
        ),
        Claim(
            "LSTM (16) reaches a score near the dense reward (12)",
            "lstm_residual",
            "dense",
            "near",
            "final",
            quote=_Q_BEST,
            source="§4.1.2",
        ),
        Claim(
            "LSTM (16) is above NS (15): the best of the estimated rewards",
            "lstm_residual",
            "ns",
            "above",
            "final",
            quote=_Q_BEST,
            source="§4.1.2",
        ),
        Claim(
            "LSTM (16) is above GM (14), which fails",
            "lstm_residual",
            "gm",
            "above",
            "final",
            quote=_Q_GM_FAILS,
            source="§4.1.2",
            fails=("gm",),
        ),
        Claim(
            "NS (15) is comparable to LSTM (16) in the first episodes",
            "ns",
            "lstm_residual",
            "near",
            "early",
            quote="The NS model estimated reward, which predicts next state given only the "
            "current state information, has comparable performance with LSTM based "
            "prediction model during the initial episodes.",
            source="§4.1.2",
        ),
        Claim(
            "LSTM (16) is above FM (17), which performs poorly",
            "lstm_residual",
            "fm",
            "above",
            "final",
            quote=_Q_FM_POOR,
            source="§4.1.2",
            fails=("fm",),
        ),
        # the failures as worded (rule of 2026-12-25): each reward against dense
        Claim(
            "GM (14) fails to work well: the dense reward (12) is above it",
            "dense",
            "gm",
            "above",
            "final",
            quote=_Q_GM_FAILS,
            source="§4.1.2",
            fails=("gm",),
        ),
        Claim(
            "FM (17) performs poorly: the dense reward (12) is above it",
            "dense",
            "fm",
            "above",
            "final",
            quote=_Q_FM_POOR,
            source="§4.1.2",
            fails=("fm",),
        ),
        Claim(
            "Behaviour cloning is above LSTM (16), the paper's best estimated reward",
            "bc",
            "lstm_residual",
            "above",
            "final",
            quote="Comparatively, the direct BC works relatively well. This indicates that it "
            "is better to use behavior cloning than reward prediction when both state and "
            "action information are available from demonstration data.",
            source="§4.1.2",
        ),
    )
    ablation_claims = (
        Claim(
            "The LSTM as first read, without dropout, reaches a score near the dense reward (12)",
            "lstm_no_dropout",
            "dense",
            "near",
            "final",
            quote=_Q_BEST,
            source="§4.1.2",
        ),
        Claim(
            "The LSTM as first read, without dropout, is above NS (15): "
            "the best of the estimated rewards",
            "lstm_no_dropout",
            "ns",
            "above",
            "final",
            quote=_Q_BEST,
            source="§4.1.2",
        ),
    )

    def model_hyper(self, spec: StateModelSpec) -> dict[str, Any]:
        hyper = super().model_hyper(spec)
        if spec.kind == "lstm":
            hyper |= lstm_hyper(self, dense=self.lstm_dense)
            if self.lstm_epochs is not None:
                hyper["epochs"] = self.lstm_epochs
        if spec.kind != "gm":
            hyper["residual"] = self.predictor_residual
        return hyper


PROFILES: dict[str, dict[str, dict[str, Any]]] = {}
PROFILES["reacher_fixed"] = {
    # the whole notebook in well under 3 minutes on 2 cores: checks the plumbing only
    "smoke": {
        "episode_steps": 100,
        "expert_episodes": 10,
        "demo_episodes": 20,
        "demo_subset_episodes": 10,
        "gm_batch_size": 256,
        "gm_epochs": 3,
        "agent_episodes": 4,
        "eval_every_episodes": 2,
        "eval_episodes": 2,
        "bc_epochs": 2,
        "final_evaluations": 1,
        "map_grid": 15,
        "map_states": 20,
        "ddpg": {"buffer_size": 20_000, "learning_starts": 100},
    },
    # what the book shows: 5 seeds; the paper's expert (1k episodes), demonstrations and
    # GMs (batch 16, 50 epochs); the dense reward's agents end near the
    # expert's level in 50 episodes (it needs no longer to test the claims)
    "default": {
        "agent_episodes": 50,
        "eval_every_episodes": 2,
        "eval_episodes": 5,
        "bc_epochs": 3,
    },
    # the paper's scale where it states one (§4.1.1, §6.1)
    "paper": {},
}
# The random-target reacher is sized as the fixed one, episodes of 400 steps, but its
# expert needs longer: a probe (seed 0) stayed at a mean distance of 0.16-0.20 for 80
# episodes, then reached 0.06-0.09 from episode 130 to 200.
PROFILES["reacher_random"] = {
    "smoke": {
        k: v for k, v in PROFILES["reacher_fixed"]["smoke"].items() if not k.startswith("map_")
    },
    # the expert learns between episodes 80 and 130: agents get 300 episodes (the dense
    # reward learns in them); the paper's expert (1k episodes), demonstrations and state
    # models, as the fixed reacher's `default`, but the LSTM at 20 of its 50 epochs (an
    # epoch took about 3.5 min of a core: 50 would cost about 3 h)
    "default": {
        **PROFILES["reacher_fixed"]["default"],
        "agent_episodes": 300,
        "eval_every_episodes": 5,
        "lstm_epochs": 20,
    },
    "paper": {},
}

#: the experiments this module defines (collected by ``rse.configs``)
CONFIGS = {"reacher_fixed": ReacherFixedConfig, "reacher_random": ReacherRandomConfig}
