"""One frozen config per experiment, a field per hyperparameter with the paper section it
comes from, and its profiles (``smoke``, ``default``, ``paper``) as named presets."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, ClassVar

from rse.errors import RseInputError
from rse.store import config_hash
from rse.training import A2CSettings, DDPGSettings, DQNSettings, make_a2c, make_ddpg, make_dqn

#: The version of the recorder of expert rollouts (``rse.experts.record_episodes``), in
#: the config hash of every experiment whose demonstrations it records. Version 1 (the
#: results before 2026-12-15) kept each episode's first state as a view of a reused
#: buffer, so s_0 held the episode's last state: its demonstrations, the models fit to
#: them and the agents trained on those are stale, and a new hash keeps the store from
#: reusing them. Mario's demonstrations are read from video, not recorded this way.
RECORDER_VERSION = 2


@dataclass(frozen=True)
class RewardVariant:
    """One curve of a figure: which reward trains the agent.

    Attributes:
        name: the run's folder name. label: the legend entry (the paper's, with its eq.).
        env_reward: the env's own reward when no model replaces it (``"dense"``,
            ``"sparse"``).
        model: the state model's name in ``state_models``, or ``None`` for a
            hand-designed reward.
        env_term: whether r_env (the action cost) is added to the estimated reward.
        behaviour_cloning: the BC baseline (no RL).
        action_cost_weight: overrides the config's r_env weight for this variant.
        ablation: not a curve of the paper's figure (drawn apart).
        psi: ψ of the estimated reward (a key of ``rse.rewards.PSI``).
        scale: the config field or property holding the reward's scale (β, γ, 1/(2σ²)).
        offset: the config field or property holding the reward's offset (1 of eq. 27,
            ζ of eq. 28), or ``None`` for none (see ``ExperimentConfig.reward_offset``).
        curiosity: the curiosity baseline (eq. 26): ICM's reward, trained online.
    """

    name: str
    label: str
    env_reward: str = "dense"
    model: str | None = None
    env_term: bool = False
    behaviour_cloning: bool = False
    action_cost_weight: float | None = None
    ablation: bool = False
    psi: str = "tanh"
    scale: str = "beta"
    offset: str | None = None
    curiosity: bool = False


@dataclass(frozen=True)
class StateModelSpec:
    """A state model to fit: its kind, which demonstrations, and kind-specific options."""

    name: str
    kind: str
    demos: str = "all"  # "all" (τ^2k) or "subset" (τ^1k)
    use_action: bool = False


def param(default: Any, source: str, affects_runs: bool = True) -> Any:
    """A config field that says where its value comes from (shown in the book).

    ``affects_runs=False`` marks fields that only change how results are drawn: they are
    left out of the config hash, so changing them reuses the stored runs.
    """
    meta = {"source": source, "affects_runs": affects_runs}
    if isinstance(default, DDPGSettings | DQNSettings | A2CSettings | tuple):
        return field(default_factory=lambda: default, metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class ExperimentConfig:
    """What every experiment shares: an expert's state-only demonstrations, state models
    fit to them, agents trained on each reward and evaluated on the task's measure.
    Subclasses add their fields and set the class attributes below."""

    env_id: str = param("", "the experiment's environment")
    episode_steps: int = param(500, "the paper's episode length")
    demo_episodes: int = param(2000, "the paper's number of demonstrations")
    demo_seed: int = param(1_000_000, "not in the paper: reset seeds of the demo episodes")
    eval_episodes: int = param(10, "not in the paper: start states of each evaluation")
    eval_seed: int = param(10_000, "not in the paper")
    final_evaluations: int = param(
        3, "not in the paper: evaluations averaged for the final score", affects_runs=False
    )

    experiment: ClassVar[str]
    #: "ddpg": an agent trained on the dense reward; "guide": :class:`rse.experts.MoverGuide`;
    #: "planner": :class:`rse.experts.FlappyPlanner`
    expert_kind: ClassVar[str] = "ddpg"
    variants: ClassVar[tuple[RewardVariant, ...]]
    state_models: ClassVar[tuple[StateModelSpec, ...]]
    #: (claim, variant A, variant B, "above", "near" or "at least", "final" or "early"),
    #: tested by :func:`rse.experiments.check_claims`
    claims: ClassVar[tuple[tuple[str, str, str, str, str], ...]]
    #: the task's measure: an ``info`` key, reduced per episode by its "mean" or its
    #: "last" value (:func:`rse.training.evaluate`); the normalized score maps a random
    #: policy's measure to 0 and the expert's to 1
    measure: ClassVar[str] = "distance"
    measure_reduce: ClassVar[str] = "mean"
    measure_label: ClassVar[str] = "mean distance to the target"
    #: an ``info`` key holding the part s' of the state a model predicts when it is not
    #: in the observation (eq. 22); recorded with the demonstrations
    position_key: ClassVar[str | None] = None
    #: the x-axis of the curves: "episode" or "timesteps"
    curve_x: ClassVar[str] = "episode"
    #: where the curves' values come from: "evaluation" (deterministic policy on
    #: ``eval_seeds``) or "training" (the training episodes themselves, as A3C curves)
    curve_source: ClassVar[str] = "evaluation"
    #: environments each agent steps together (one VecEnv)
    n_envs: ClassVar[int] = 1
    #: episodes of each policy in :func:`rse.experiments.ensure_reward_check`
    reward_check_episodes: ClassVar[int] = 20
    #: a transition whose state changes by at most this (max-norm) is "standing still"
    #: in the reward check's moving phase (:func:`rse.experiments.per_episode_reward`)
    still_below: ClassVar[float] = 1e-3

    def model_hyper(self, spec: StateModelSpec) -> dict[str, Any]:  # pragma: no cover
        """Hyperparameters of ``rse.fit_state_model`` for one of :attr:`state_models`."""
        raise NotImplementedError

    def env_kwargs(self, variant: RewardVariant | None = None) -> dict[str, Any]:
        """Keyword arguments of ``gym.make`` for a variant's training env (or, with
        ``None``, the evaluation env)."""
        return {}

    def make_agent(self, env: Any, seed: int) -> Any:  # pragma: no cover
        """The stable-baselines3 agent that learns each reward."""
        raise NotImplementedError

    @property
    def agent_steps_total(self) -> int:  # pragma: no cover
        """Environment steps of one training run."""
        raise NotImplementedError

    @property
    def eval_every(self) -> dict[str, int | None]:  # pragma: no cover
        """``every_episodes`` and ``every_steps`` of :class:`rse.training.EvalCurveCallback`."""
        raise NotImplementedError

    def reward_offset(self, variant: RewardVariant, model_result: dict[str, Any]) -> float:
        """The offset of a variant's estimated reward, given its model's stored result."""
        return 0.0 if variant.offset is None else float(getattr(self, variant.offset))

    def model_extras(self, spec: StateModelSpec, model: Any) -> dict[str, Any]:
        """What to store with a fitted model beyond its losses (Mario: the ζ of eq. 28)."""
        return {}

    def demo_ends(self, info: dict[str, Any]) -> bool:
        """Whether a recorded episode ends at a step with this ``info`` before the env
        ends it (the mover's demonstrations end at the target)."""
        return False

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def hash(self) -> str:
        """Hash of the fields that determine the runs (the store folder's suffix), and of
        the demonstrations recorder's version where the expert's rollouts are recorded
        (:data:`RECORDER_VERSION`)."""
        d = self.to_dict()
        for f in dataclasses.fields(self):
            if not f.metadata.get("affects_runs", True):
                d.pop(f.name)
        if self.expert_kind != "video":
            d["demos_recorder"] = RECORDER_VERSION
        return config_hash(d)

    @property
    def eval_seeds(self) -> list[int]:
        return list(range(self.eval_seed, self.eval_seed + self.eval_episodes))


@dataclass(frozen=True)
class DDPGExperimentConfig(ExperimentConfig):
    """Experiments with a continuous action, learnt by DDPG (§4.1, §4.2), counted in
    episodes."""

    ddpg: DDPGSettings = param(DDPGSettings(), "§6.1 (see DDPGSettings)")
    learner: str = param(
        "batched",
        "not in the paper: 'batched' trains the agents of a profile together, K per "
        "process (rse.batched, SB3's DDPG update, tested equal); 'sb3': one "
        "stable-baselines3 DDPG per run",
    )
    batch_agents: int = param(
        8, "not in the paper: at most this many agents per batch", affects_runs=False
    )
    agent_episodes: int = param(1000, "not in the paper: training episodes per curve")
    eval_every_episodes: int = param(10, "not in the paper")

    def make_agent(self, env: Any, seed: int) -> Any:
        return make_ddpg(env, self.ddpg, seed=seed)

    @property
    def agent_steps_total(self) -> int:
        return self.agent_episodes * self.episode_steps

    @property
    def eval_every(self) -> dict[str, int | None]:
        return {"every_episodes": self.eval_every_episodes, "every_steps": None}


@dataclass(frozen=True)
class ReacherConfig(DDPGExperimentConfig):
    """The reacher experiments (§4.1): a DDPG expert, GM-family models, r_env, BC."""

    measure_label = "mean end-effector distance to the target"

    env_id: str = param("rse/ReacherFixed-v0", "§4.1.1")
    episode_steps: int = param(500, "§4.1.1: 500 steps per episode")
    action_cost_weight: float = param(
        0.05, "§4.1.1 writes r_env = −‖a‖ (w = 1); with it DDPG learns nothing (deviation 1)"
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
    variants = (
        RewardVariant("dense", "Dense (6)", env_reward="dense"),
        RewardVariant("sparse", "Sparse (7)", env_reward="sparse"),
        RewardVariant("gm", "GM (8)", model="gm_2k"),
        RewardVariant("gm_env", "GM with $r^{env}$ (9)", model="gm_2k", env_term=True),
        RewardVariant("gm_1k", "GM 1000 episodes (10)", model="gm_1k", env_term=True),
        RewardVariant("gm_action", "GM [state, action] (11)", model="gm_2k_action", env_term=True),
        RewardVariant("bc", "Behaviour cloning", behaviour_cloning=True),
        RewardVariant(
            "dense_paper_cost",
            "Dense (6), r_env = −‖a‖ as written",
            action_cost_weight=1.0,
            ablation=True,
        ),
    )
    state_models = (
        StateModelSpec("gm_2k", "gm", "all"),
        StateModelSpec("gm_1k", "gm", "subset"),
        StateModelSpec("gm_2k_action", "gm", "all", use_action=True),
    )
    claims = (
        (
            "GM with r_env (9) reaches a score near the dense reward (6)",
            "gm_env",
            "dense",
            "near",
            "final",
        ),
        (
            "GM with r_env (9) is far above the sparse reward (7)",
            "gm_env",
            "sparse",
            "above",
            "final",
        ),
        ("GM on τ^2k (9) is above GM on τ^1k (10)", "gm_env", "gm_1k", "above", "final"),
        (
            "GM with r_env (9) is above GM [state, action] (11)",
            "gm_env",
            "gm_action",
            "above",
            "final",
        ),
        (
            "GM with r_env (9) learns faster than GM without it (8)",
            "gm_env",
            "gm",
            "above",
            "early",
        ),
        (
            "Behaviour cloning does at least as well as the dense reward",
            "bc",
            "dense",
            "at least",
            "final",
        ),
    )


def _lstm_hyper(config: Any, dense: int, target: list[int] | None = None) -> dict[str, Any]:
    """The LSTM's shape from a config's ``lstm_*`` fields."""
    return {
        "history": config.lstm_history,
        "units": config.lstm_units,
        "layers": config.lstm_layers,
        "dropout": config.lstm_dropout,
        "dense": dense,
        "target": target,
    }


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
    predictor_residual: bool = param(
        False,
        "§3.2.2: NS, LSTM and FM predict s_{t+1}; True: s_t plus a learned change (ablation)",
    )

    experiment = "reacher_random"
    variants = (
        RewardVariant("dense", "Dense (12)", env_reward="dense"),
        RewardVariant("sparse", "Sparse (13)", env_reward="sparse"),
        RewardVariant("gm", "GM (14)", model="gm", env_term=True, scale="beta"),
        RewardVariant("ns", "NS (15)", model="ns", env_term=True, scale="gamma"),
        RewardVariant("lstm", "LSTM (16)", model="lstm", env_term=True, scale="gamma"),
        RewardVariant("fm", "FM (17)", model="fm", env_term=True, scale="gamma"),
        RewardVariant("bc", "Behaviour cloning", behaviour_cloning=True),
    )
    state_models = (
        StateModelSpec("gm", "gm"),
        StateModelSpec("ns", "ns"),
        StateModelSpec("lstm", "lstm"),
        StateModelSpec("fm", "fm"),
    )
    claims = (
        ("LSTM (16) reaches a score near the dense reward (12)", "lstm", "dense", "near", "final"),
        ("LSTM (16) is above the sparse reward (13)", "lstm", "sparse", "above", "final"),
        ("LSTM (16) is above GM (14), which fails", "lstm", "gm", "above", "final"),
        ("NS (15) is comparable to LSTM (16) in the first episodes", "ns", "lstm", "near", "early"),
        ("LSTM (16) is above FM (17), which performs poorly", "lstm", "fm", "above", "final"),
        (
            "Behaviour cloning does at least as well as the dense reward",
            "bc",
            "dense",
            "at least",
            "final",
        ),
    )

    def model_hyper(self, spec: StateModelSpec) -> dict[str, Any]:
        hyper = super().model_hyper(spec)
        if spec.kind == "lstm":
            hyper |= _lstm_hyper(self, dense=self.lstm_dense)
        if spec.kind != "gm":
            hyper["residual"] = self.predictor_residual
        return hyper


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
    expert_kind = "guide"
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
    )
    state_models = (StateModelSpec("lstm", "lstm"), StateModelSpec("lstm_selected", "lstm"))
    claims = (
        ("LSTM (19) reaches the target faster than dense (18)", "lstm", "dense", "above", "early"),
        ("LSTM (s') (20) is above LSTM (19)", "lstm_selected", "lstm", "above", "final"),
        ("LSTM (s') (20) is above dense (18)", "lstm_selected", "dense", "above", "final"),
    )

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
            **_lstm_hyper(self, dense=0, target=target),  # §4.2 names no extra layer
            "residual": self.predictor_residual,
            "batch_size": self.model_batch_size,
            "epochs": self.model_epochs,
            "learning_rate": self.model_learning_rate,
        }


class StepBudget:
    """For configs counted in agent steps (``agent_steps``, ``eval_every_steps``), not
    episodes."""

    agent_steps: int
    eval_every_steps: int

    @property
    def agent_steps_total(self) -> int:
        return self.agent_steps

    @property
    def eval_every(self) -> dict[str, int | None]:
        return {"every_episodes": None, "every_steps": self.eval_every_steps}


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
    expert_kind = "planner"
    measure = "pipes"
    measure_reduce = "last"
    measure_label = "pipes passed per episode"
    position_key = "bird_position"
    curve_x = "timesteps"
    variants = (
        RewardVariant("dense", "Dense (21)", env_reward="dense"),
        RewardVariant("lstm", "LSTM (22)", model="lstm", psi="gaussian", scale="lstm_scale"),
        RewardVariant("bc", "Behaviour cloning", behaviour_cloning=True),
    )
    state_models = (StateModelSpec("lstm", "cnn_lstm"),)
    claims = (
        ("LSTM (22) is above the dense reward (21)", "lstm", "dense", "above", "final"),
        ("LSTM (22) is above behaviour cloning", "lstm", "bc", "above", "final"),
    )

    @property
    def lstm_scale(self) -> float:
        """1/(2σ²) of eq. 22."""
        return 1.0 / (2 * self.sigma**2)

    def model_hyper(self, spec: StateModelSpec) -> dict[str, Any]:
        return {
            "filters": list(self.model_filters),
            "features": self.model_features,
            "units": self.model_units,
            "epochs": self.model_epochs,
            "batch_size": self.model_batch_size,
            "learning_rate": self.model_learning_rate,
        }

    def make_agent(self, env: Any, seed: int) -> Any:
        return make_dqn(env, self.dqn, seed=seed)


@dataclass(frozen=True)
class MarioConfig(StepBudget, ExperimentConfig):
    """Super Mario Bros 1-1 from gameplay video, paper §4.4, Fig. 7: a 3D-CNN predicts the
    next frame; A2C (the synchronous A3C) learns each of six rewards."""

    env_id: str = param("rse/Mario-1-1-v0", "§4.4: stage 1-1, always from the start")
    episode_steps: int = param(
        1000, "not in the paper: agent steps per episode at most (100 s of game time)"
    )
    demo_episodes: int = param(
        15, "§4.4: 15 videos of cleared games (here: the rule-based runner's, recorded)"
    )
    demo_seed: int = param(
        0, "not in the paper: the runner's first seed; games that do not clear are skipped"
    )
    video_frame_skip: int = param(36, "§4.4: the model's input frames are 36 apart")
    model_filters: int = param(32, "§4.4, footnote 13: 32 filters per 3D convolution")
    model_epochs: int = param(50, "§4.4: 50 epochs")
    model_batch_size: int = param(8, "§4.4: batch 8")
    model_learning_rate: float = param(1e-3, "not in the paper: Adam's default")
    zeta: float | None = param(
        None,
        "§4.4: ζ = 0.025, 'the reward value of staying fixed at the initial position'; "
        "None: calibrated that way on our model (deviation)",
    )
    zeta_steps: int = param(100, "not in the paper: agent steps standing still that calibrate ζ")
    a2c: A2CSettings = param(A2CSettings(), "§4.4 (A3C) and Pathak et al. 2017 (see A2CSettings)")
    agent_steps: int = param(3_000_000, "footnote 14: 3.0M steps")
    eval_every_steps: int = param(20_000, "not in the paper: a curve point per this many steps")
    eval_episodes: int = param(5, "not in the paper: random-policy episodes of the score's 0")
    subprocess_envs: bool = param(
        True,
        "not in the paper: the envs step in subprocesses, as A3C's workers (SubprocVecEnv)",
        affects_runs=False,
    )

    experiment = "mario"
    expert_kind = "video"
    reward_check_episodes = 3  # the game has no randomness: standing still is one episode
    measure = "x_pos"
    measure_reduce = "max"
    measure_label = "distance travelled (Mario's farthest x)"
    stuck_below = 100  # Mario starts at x = 40: an episode never past 100 stayed put
    curve_x = "timesteps"
    curve_source = "training"
    variants = (
        RewardVariant("zero", "Zero (23)", env_reward="zero"),
        RewardVariant("distance", "Distance (24)", env_reward="distance"),
        RewardVariant("score", "Score (25)", env_reward="score"),
        RewardVariant("curiosity", "Curiosity (26)", env_reward="zero", curiosity=True),
        RewardVariant(
            "cnn3d_naive",
            "3D-CNN naïve (27)",
            env_reward="zero",
            model="cnn3d",
            psi="linear",
            scale="error_scale",
            offset="naive_offset",
        ),
        RewardVariant(
            "cnn3d",
            "3D-CNN (28)",
            env_reward="zero",
            model="cnn3d",
            psi="relu",
            scale="error_scale",
            offset="zeta",
        ),
    )
    state_models = (StateModelSpec("cnn3d", "cnn3d"),)
    claims = (
        ("3D-CNN (28) learns faster than curiosity (26)", "cnn3d", "curiosity", "above", "early"),
        ("3D-CNN (28) is above curiosity (26)", "cnn3d", "curiosity", "above", "final"),
        (
            "3D-CNN (28) is above 3D-CNN naïve (27), which stays at the start",
            "cnn3d",
            "cnn3d_naive",
            "above",
            "final",
        ),
    )

    @property
    def n_envs(self) -> int:  # type: ignore[override]
        return self.a2c.n_envs

    @property
    def error_scale(self) -> float:
        """‖e‖ of eq. 27-28 as the per-pixel RMS error, ‖e‖₂ / √(42·42): on that scale
        standing still costs about the paper's ζ = 0.025 (deviation)."""
        from rse.envs.mario import FRAME_SIZE

        return 1.0 / FRAME_SIZE

    @property
    def naive_offset(self) -> float:
        """The 1 of eq. 27."""
        return 1.0

    def reward_offset(self, variant: RewardVariant, model_result: dict[str, Any]) -> float:
        if variant.offset == "zeta" and self.zeta is None:
            return float(model_result["zeta"])
        return super().reward_offset(variant, model_result)

    def model_extras(self, spec: StateModelSpec, model: Any) -> dict[str, Any]:
        """ζ calibrated as §4.4 says: the mean error (on the scale of eq. 28) of standing
        still at the start for ``zeta_steps`` steps."""
        from rse.envs.mario import standing_still

        frames = standing_still(self.zeta_steps)
        error = model.prediction_error(frames[:-1, None], None, frames[1:])
        return {"zeta": float(self.error_scale * error.mean())}

    def model_hyper(self, spec: StateModelSpec) -> dict[str, Any]:
        return {
            "filters": self.model_filters,
            "epochs": self.model_epochs,
            "batch_size": self.model_batch_size,
            "learning_rate": self.model_learning_rate,
        }

    def env_kwargs(self, variant: RewardVariant | None = None) -> dict[str, Any]:
        return {"reward": "distance" if variant is None else variant.env_reward}

    def make_agent(self, env: Any, seed: int) -> Any:
        return make_a2c(env, self.a2c, seed=seed)


PROFILES: dict[str, dict[str, dict[str, Any]]] = {
    "reacher_fixed": {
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
        # what the book shows: 5 seeds; the dense reward's agents reach ~0.85 of the
        # expert in 50 episodes (it needs no longer to test the claims)
        "default": {
            "expert_episodes": 80,
            "gm_batch_size": 256,
            "gm_epochs": 5,
            "agent_episodes": 50,
            "eval_every_episodes": 2,
            "eval_episodes": 5,
            "bc_epochs": 3,
        },
        # the paper's scale where it states one (§4.1.1, §6.1)
        "paper": {},
    },
}
# The random-target reacher is sized as the fixed one, episodes of 400 steps, but its
# expert needs longer: a probe (seed 0) stayed at a mean distance of 0.16-0.20 for 80
# episodes, then reached 0.06-0.09 from episode 130 to 200.
PROFILES["reacher_random"] = {
    "smoke": {
        k: v for k, v in PROFILES["reacher_fixed"]["smoke"].items() if not k.startswith("map_")
    },
    # the expert learns between episodes 80 and 130: agents get 300 episodes (issue 13)
    "default": {
        **PROFILES["reacher_fixed"]["default"],
        "expert_episodes": 200,
        "agent_episodes": 300,
        "eval_every_episodes": 5,
    },
    "paper": {},
}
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
    # dense reached 0.47 of the guide in 50 episodes, still rising: 200
    "default": {
        "model_batch_size": 256,
        "model_epochs": 2,
        "agent_episodes": 200,
        "eval_every_episodes": 4,
        "eval_episodes": 5,
    },
    "paper": {},
}

# DQN on frames runs at about 95 steps/s on an idle core here, 65 with both cores
# training (benchmarks/results.md): the default profile trains each curve for 100k
# frames (20-30 minutes), batch 32 every 4 frames (the paper's batch 256, or a step every
# frame: about 12 and 17 steps/s with both cores busy)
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

# Mario: A2C with 20 envs runs about 120 agent steps/s in one process on an idle core
# (benchmarks/results.md), less with the 3D-CNN's reward or the ICM; the default profile
# trains each curve for 40k steps, 18 curves in about 80 minutes of both cores.
PROFILES["mario"] = {
    "smoke": {
        "demo_episodes": 2,
        "model_epochs": 1,
        "zeta_steps": 10,
        "episode_steps": 100,
        "agent_steps": 480,
        "eval_every_steps": 240,
        "eval_episodes": 1,
        "final_evaluations": 1,
        "subprocess_envs": False,
        "a2c": {"n_envs": 4},
    },
    # frames 6 apart, the agent's own spacing (the paper's 36 ranks random play above
    # the expert's when the reward reads the agent's frames: benchmarks/mario_frame_skip.py);
    # 8 epochs of the 3,858 transitions that gives are as many samples as 50 of 636
    "default": {
        "video_frame_skip": 6,
        "model_epochs": 8,
        "agent_steps": 40_000,
        "eval_every_steps": 2_000,
    },
    "paper": {},
}

CONFIGS: dict[str, type[ExperimentConfig]] = {
    "reacher_fixed": ReacherFixedConfig,
    "reacher_random": ReacherRandomConfig,
    "mover": MoverConfig,
    "flappy": FlappyConfig,
    "mario": MarioConfig,
}
#: config fields holding agent settings, overridable with a dict of their fields
SETTINGS_FIELDS = ("ddpg", "dqn", "a2c")


def make_config(experiment: str, profile: str, **overrides: Any) -> ExperimentConfig:
    """The frozen config of ``experiment`` at ``profile``, with single fields overridden
    (``ddpg`` and ``dqn`` accept a dict of :class:`DDPGSettings` or :class:`DQNSettings`
    fields, applied over the experiment's own settings)."""
    if experiment not in CONFIGS:
        raise RseInputError(f"unknown experiment {experiment!r}; known: {', '.join(CONFIGS)}")
    if profile not in PROFILES[experiment]:
        raise RseInputError(
            f"unknown profile {profile!r}; known: {', '.join(PROFILES[experiment])}"
        )
    cls = CONFIGS[experiment]
    fields = {f.name: f for f in dataclasses.fields(cls)}
    values = {**PROFILES[experiment][profile]}
    for k, v in overrides.items():
        if k not in fields:
            raise RseInputError(f"unknown config field {k!r} for {experiment}")
        if k in SETTINGS_FIELDS and isinstance(v, dict):
            v = {**values.get(k, {}), **v}
        values[k] = v
    for k in SETTINGS_FIELDS:
        if isinstance(values.get(k), dict):
            try:
                values[k] = dataclasses.replace(fields[k].default_factory(), **values[k])
            except TypeError as e:
                raise RseInputError(f"bad {k} settings: {e}") from e
    for k, v in values.items():
        if isinstance(v, list):  # from JSON or papermill
            values[k] = tuple(v)
    return cls(**values)
