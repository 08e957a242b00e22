"""The reacher to a random point (§4.1.2, Fig. 2b): its config and profiles, sized from
the fixed reacher's (:mod:`rse.configs.reacher_fixed`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rse.configs.base import Claim, RewardVariant, StateModelSpec, lstm_hyper, param
from rse.configs.reacher import ReacherConfig
from rse.configs.reacher_fixed import PROFILES as FIXED_PROFILES

#: the fixed reacher's profiles, which this one's are sized from
_FIXED = FIXED_PROFILES["reacher_fixed"]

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
# The random-target reacher is sized as the fixed one, episodes of 400 steps, but its
# expert needs longer: a probe (seed 0) stayed at a mean distance of 0.16-0.20 for 80
# episodes, then reached 0.06-0.09 from episode 130 to 200.
PROFILES["reacher_random"] = {
    "smoke": {k: v for k, v in _FIXED["smoke"].items() if not k.startswith("map_")},
    # the expert learns between episodes 80 and 130: agents get 300 episodes (the dense
    # reward learns in them); the paper's expert (1k episodes), demonstrations and state
    # models, as the fixed reacher's `default`, but the LSTM at 20 of its 50 epochs (an
    # epoch took about 3.5 min of a core: 50 would cost about 3 h)
    "default": {
        **_FIXED["default"],
        "agent_episodes": 300,
        "eval_every_episodes": 5,
        "lstm_epochs": 20,
    },
    "paper": {},
}

#: the experiment this module defines (collected by ``rse.configs``)
CONFIGS = {"reacher_random": ReacherRandomConfig}
