"""What every experiment's config shares: the frozen base config and its parts (reward
variants, state-model specs, claims, ``param``). Each experiment's module holds its
config class and its profiles together; ``rse.configs`` collects them."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

from rse.agents import A2CSettings, DDPGSettings, DQNSettings
from rse.errors import RseInputError
from rse.lfo import DEFAULT_LFO, LATER_METHODS, LfOSettings
from rse.store import config_hash

#: The version of the recorder of expert rollouts (``rse.scripted_experts.record_episodes``), in
#: the config hash of every experiment whose demonstrations it records. Version 1 (the
#: results before 2026-12-15) kept each episode's first state as a view of a reused
#: buffer, so s_0 held the episode's last state: its demonstrations, the models fit to
#: them and the agents trained on those are stale, and a new hash keeps the store from
#: reusing them. Mario's demonstrations are read from video, not recorded this way.
RECORDER_VERSION = 2

#: A reward's scale (β, γ, 1/(2σ²)): a number, or the name of the config's field or
#: property that holds it (``"beta"``), so that a variant is plain data and pickles.
Scale = float | str
#: A reward's offset (1 of eq. 27, ζ of eq. 28): a number, or the name of a config method
#: that takes the stored result of the variant's state model (``"zeta_of"``: ζ
#: calibrated at fit time).
Offset = float | str


@dataclass(frozen=True)
class RewardVariant:
    """One curve of a figure: which reward trains the agent.

    Attributes:
        name: the run's folder name. label: the legend entry (the paper's, with its eq.).
        env_reward: the env's own reward when no model replaces it (``"dense"``,
            ``"sparse"``, Mario's ``"zero"``, ``"distance"``, ``"score"``).
        model: the state model's name in ``state_models``, or ``None`` for a
            hand-designed reward.
        env_term: whether r_env (the action cost) is added to the estimated reward.
        behaviour_cloning: the BC baseline (no RL).
        action_cost_weight: overrides the config's r_env weight for this variant.
        ablation: not a curve of the paper's figure (drawn apart).
        psi: ψ of the estimated reward (a key of ``rse.rewards.PSI``).
        scale: the reward's scale (β, γ, 1/(2σ²)): a number or the name of the config
            attribute holding it (:data:`Scale`).
        offset: the reward's offset (1 of eq. 27, ζ of eq. 28): a number or the name of
            a config method of the model's stored result (:data:`Offset`).
        curiosity: the curiosity baseline (eq. 26): ICM's reward, trained online.
        control_of: a control (an ablation) for the estimated reward of that variant:
            a constant reward per step, the one it pays the held-out expert on average
            (the stored reward check; :class:`rse.rewards.ConstantReward`).
        lfo: a learning-from-observation method after the paper on the same
            demonstrations, by its key in :data:`rse.lfo.LATER_METHODS`: ``"gaifo"``
            (DDPG on a discriminator's reward) or ``"bco"`` (behavioural cloning from
            observation); DDPG experiments only.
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
    scale: Scale = 1.0
    offset: Offset = 0.0
    curiosity: bool = False
    control_of: str | None = None
    lfo: str | None = None

    def __post_init__(self) -> None:
        if self.lfo is not None and self.lfo not in LATER_METHODS:
            raise ValueError(
                f"variant {self.name!r}: lfo {self.lfo!r} is none of {', '.join(LATER_METHODS)}"
            )


#: a state model's kind as the book names it (the paper's names; ``kind.upper()``
#: for any other)
KIND_NAMES = {
    "gm": "GM",
    "ns": "NS",
    "fm": "FM",
    "lstm": "LSTM",
    "cnn_lstm": "CNN-LSTM",
    "cnn3d": "3D-CNN",
}


def kind_name(kind: str) -> str:
    """A state model's kind as the book names it (:data:`KIND_NAMES`)."""
    return KIND_NAMES.get(kind, kind.upper().replace("_", "-"))


@dataclass(frozen=True)
class StateModelSpec:
    """A state model to fit: its kind, which demonstrations, and kind-specific options;
    ``overrides``, ``(name, value)`` pairs of fit settings (``learning_rate``,
    ``dropout``, …), replace the config's for this model alone: an ablation."""

    name: str
    kind: str
    demos: Literal["all", "subset"] = "all"  # τ^2k or τ^1k
    use_action: bool = False
    overrides: tuple[tuple[str, Any], ...] = ()


@dataclass(frozen=True)
class Claim:
    """A statement of the paper about a result, quoted, and how the store tests it.

    Attributes:
        text: our test of it in a few words (A and B by their labels).
        a, b: the variants compared (A − B); ``b`` is ``None`` for "stays".
        test: "above" (A's interval lies above B's), "near" (A within the experiment's
            ``near_margin`` of B), "at least" (A above B − ``near_margin``), "stays" (most
            of A's late training episodes never leave the start: ``stuck_below``), or
            "untested" (the store cannot test it: ``why`` says why); see
            :func:`rse.report.verdict`.
        window: "final" (the last evaluations), "early" (the first third) or "late" (the
            last third of the training episodes, for "stays").
        quote: the paper's sentence, verbatim (a test checks it against the paper's text).
        source: where the paper says it ("§4.1.1").
        why: for "untested", why the store cannot test it.
        fails: the variants whose reward the claim says fails ("GM ..., which fails"):
            their failing reward check is the paper's finding, not held against the row
            (:func:`rse.report.check_claims`).
        floor: for "stays", a control whose agents would stay too (Mario's zero reward):
            where not even they stay, the claim is not testable.
    """

    text: str
    a: str
    b: str | None
    test: Literal["above", "near", "at least", "stays", "untested"]
    window: Literal["final", "early", "late"]
    quote: str = ""
    source: str = ""
    why: str = ""
    fails: tuple[str, ...] = ()
    floor: str | None = None

    def __post_init__(self) -> None:
        if not self.quote or not self.source:
            raise ValueError(f"claim {self.text!r}: quote the paper's sentence and its section")
        if (self.test == "untested") != bool(self.why):
            raise ValueError(f"claim {self.text!r}: an untested claim, and only it, says why")
        if (self.b is None) != (self.test in ("stays", "untested")):
            raise ValueError(f"claim {self.text!r}: B is None for stays and untested only")
        if self.floor is not None and self.test != "stays":
            raise ValueError(f"claim {self.text!r}: a floor is for a stays claim")
        if not set(self.fails) <= {self.a, self.b}:
            raise ValueError(f"claim {self.text!r}: fails names A or B only")


def param(
    default: Any, source: str, affects_runs: bool = True, hashed_when_none: bool = True
) -> Any:
    """A config field that says where its value comes from (shown in the book).

    ``affects_runs=False`` marks fields that only change how results are drawn: they are
    left out of the config hash, so changing them reuses the stored runs.
    ``hashed_when_none=False`` marks a field added after stores were made whose ``None``
    means what those stores did: at ``None`` it is left out of the hash, so they keep
    their folders.
    """
    meta = {"source": source, "affects_runs": affects_runs, "hashed_when_none": hashed_when_none}
    if isinstance(default, DDPGSettings | DQNSettings | A2CSettings | tuple):
        return field(default_factory=lambda: default, metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class ExperimentConfig:
    """What every experiment shares: an expert's state-only demonstrations, state models
    fit to them, agents trained on each reward and evaluated on the task's measure.

    Subclasses add their fields and set the class attributes below. Every attribute the
    pipeline (``rse.pipeline``) reads is declared here, with the value an experiment
    that does not use it has.
    """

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
    #: the paper's section and a few words for the book's table of experiments
    section: ClassVar[str] = ""
    #: the paper's figure whose curves the experiment redraws
    paper_figure: ClassVar[str] = ""
    title: ClassVar[str] = ""
    #: "ddpg": an agent trained on the dense reward; "scripted": the policy of
    #: :meth:`scripted_expert` (the mover's guide, Flappy's planner); "video": recorded
    #: gameplay videos (Mario)
    expert_kind: ClassVar[Literal["ddpg", "scripted", "video"]] = "ddpg"
    #: what the store records of a scripted expert
    expert_description: ClassVar[str] = ""
    variants: ClassVar[tuple[RewardVariant, ...]]
    state_models: ClassVar[tuple[StateModelSpec, ...]]
    claims: ClassVar[tuple[Claim, ...]]
    #: claims of the paper tested again on ablation variants of a setting it does not
    #: give (the page's ablation section; not scoreboard rows)
    ablation_claims: ClassVar[tuple[Claim, ...]] = ()
    #: the task's measure: an ``info`` key, reduced per episode by its "mean", "last" or
    #: "max" value (:func:`rse.evaluation.evaluate`); the normalized score maps a random
    #: policy's measure to 0 and the expert's to 1
    measure: ClassVar[str] = "distance"
    measure_reduce: ClassVar[Literal["mean", "last", "max"]] = "mean"
    measure_label: ClassVar[str] = "mean distance to the target"
    #: an ``info`` key holding the part s' of the state a model predicts when it is not
    #: in the observation (eq. 22); recorded with the demonstrations
    position_key: ClassVar[str | None] = None
    #: the x-axis of the curves
    curve_x: ClassVar[Literal["episode", "timesteps"]] = "episode"
    #: where the curves' values come from: "evaluation" (deterministic policy on
    #: ``eval_seeds``) or "training" (the training episodes themselves, as A3C curves)
    curve_source: ClassVar[Literal["evaluation", "training"]] = "evaluation"
    #: environments each agent steps together (one VecEnv), and whether in subprocesses
    n_envs: ClassVar[int] = 1
    subprocess_envs: ClassVar[bool] = False
    #: an on-policy run's checkpoint every this many steps (:mod:`rse.resume`; 0: none)
    checkpoint_every_steps: ClassVar[int] = 0
    #: ``"batched"``: DDPG runs train together (:mod:`rse.batched`); ``"sb3"``: alone
    learner: ClassVar[str] = "sb3"
    #: the seeds (0 … n−1) of the curves the book shows
    book_seeds: ClassVar[int] = 5
    #: the hand-designed reward whose curve shows whether a budget lets the task be
    #: learned at all, and the level its final value must clear: the 95%
    #: interval over seeds at or above ``learned_level`` on ``learned_on`` (``"score"``,
    #: normalized: 0 random policy, 1 expert; or the measure)
    baseline: ClassVar[str] = "dense"
    learned_level: ClassVar[float] = 0.7
    learned_on: ClassVar[str] = "score"
    #: what clearing ``learned_level`` means, as the findings say it
    learned_means: ClassVar[str] = "the task is learned at this budget"
    #: two normalized scores within this of each other count as "near" in the claims
    #: (:func:`rse.report.verdict`), in the experiment's own units, with the reason
    near_margin: ClassVar[float] = 0.1
    near_margin_means: ClassVar[str] = (
        "a tenth of the expert's lead over a random policy (the scores' unit)"
    )
    #: a hand-designed reward (an ablation variant) that is maximal at the goal only,
    #: trained at the baseline's budget, or ``None``: where the baseline misses
    #: ``learned_level``, it tells a budget too short from a baseline reward that does not
    #: hold the agent at the goal (the mover's eq. 18)
    control: ClassVar[str | None] = None
    #: the fields that set the agents' budget (:meth:`agent_steps_of`); whether the
    #: paper gives it is read from their sources (:attr:`paper_gives_budget`)
    budget_fields: ClassVar[tuple[str, ...]] = ()
    #: the paper's estimated reward the later methods (``RewardVariant.lfo``) are set
    #: against, its best by its own words (:mod:`rse.report.later_methods`)
    later_against: ClassVar[str | None] = None
    #: episodes of each policy in :func:`rse.pipeline.ensure_reward_check`
    reward_check_episodes: ClassVar[int] = 20
    #: what action 0, the reward check's "standing still" policy, does in this task
    still_label: ClassVar[str] = "standing still"
    #: a transition whose state changes by at most this (max-norm) is "standing still"
    #: in the reward check's moving phase (:func:`rse.pipeline.per_episode_reward`)
    still_below: ClassVar[float] = 1e-3
    #: an episode whose measure stays at most this never got going (the share of such
    #: episodes in :func:`rse.report.tables.episode_table`; Mario: never past x = 100)
    stuck_below: ClassVar[float] = 0.0
    #: a trained expert's settings (``expert_kind == "ddpg"``)
    expert_seed: ClassVar[int] = 0
    expert_episodes: ClassVar[int] = 0
    #: the spacing of the frames read from video (``expert_kind == "video"``)
    video_frame_skip: ClassVar[int] = 1
    #: τ^1k's size (``StateModelSpec.demos == "subset"``)
    demo_subset_episodes: ClassVar[int] = 0
    #: behaviour cloning (``RewardVariant.behaviour_cloning``)
    bc_epochs: ClassVar[int] = 0
    bc_batch_size: ClassVar[int] = 0
    bc_learning_rate: ClassVar[float] = 0.0

    def model_hyper(self, spec: StateModelSpec) -> dict[str, Any]:  # pragma: no cover
        """Hyperparameters of ``rse.fit_state_model`` for one of :attr:`state_models`."""
        raise NotImplementedError

    def env_kwargs(self, variant: RewardVariant | None = None) -> dict[str, Any]:
        """Keyword arguments of ``gym.make`` for a variant's training env (or, with
        ``None``, the evaluation env)."""
        return {}

    @property
    def agent_settings(self) -> DDPGSettings | DQNSettings | A2CSettings:  # pragma: no cover
        """The settings of the agent that learns each reward (its type picks the agent:
        :func:`rse.agents.make_agent`)."""
        raise NotImplementedError

    @property
    def agent_steps_total(self) -> int:  # pragma: no cover
        """Environment steps of one training run (of every reward, unless
        :meth:`agent_steps_of` gives some rewards a budget of their own)."""
        raise NotImplementedError

    def agent_steps_of(self, variant: str) -> int:
        """Environment steps of one training run on the reward ``variant`` (its name):
        :attr:`agent_steps_total`, in a config that gives every reward the same budget."""
        return self.agent_steps_total

    @property
    def paper_gives_budget(self) -> bool:
        """Whether the paper states the budget of its curves: no field of
        :attr:`budget_fields` has a source "not in the paper" (then the `paper`
        profile's budget is our guess, and a share of it is a share of that guess)."""
        sources = {f.name: f.metadata.get("source", "") for f in dataclasses.fields(self)}
        if not self.budget_fields or not set(self.budget_fields) <= set(sources):
            raise ValueError(
                f"{type(self).__name__}.budget_fields = {self.budget_fields!r}: name the "
                "config fields that set the agents' budget"
            )
        return not any(sources[name].startswith("not in the paper") for name in self.budget_fields)

    @property
    def budgets(self) -> dict[str, int]:
        """Each reward's (variant name's) agent steps per run, :meth:`agent_steps_of`."""
        return {v.name: self.agent_steps_of(v.name) for v in self.variants}

    @property
    def eval_every(self) -> dict[str, int | None]:  # pragma: no cover
        """``every_episodes`` and ``every_steps`` of :class:`rse.evaluation.EvalCurveCallback`."""
        raise NotImplementedError

    def model_label(self, name: str) -> str:
        """The state model of this name as the pages name it: by the legend labels of
        the paper's curves whose reward it gives (an ablation's where only ablations
        read it), else by its kind (:func:`kind_name`); never by its store name."""
        spec = next(m for m in self.state_models if m.name == name)
        users = [v for v in self.variants if v.model == name]
        labels = [v.label for v in users if not v.ablation] or [v.label for v in users]
        return ", ".join(dict.fromkeys(labels)) if labels else kind_name(spec.kind)

    def variant(self, name: str) -> RewardVariant:
        """The variant (curve) of this name."""
        for v in self.variants:
            if v.name == name:
                return v
        raise RseInputError(
            f"unknown reward {name!r} for {self.experiment}; known: "
            f"{', '.join(v.name for v in self.variants)}"
        )

    def reward_scale(self, variant: RewardVariant) -> float:
        """The scale of a variant's estimated reward."""
        s = variant.scale
        return float(getattr(self, s) if isinstance(s, str) else s)

    def reward_offset(self, variant: RewardVariant, model_result: dict[str, Any]) -> float:
        """The offset of a variant's estimated reward, given its model's stored result."""
        o = variant.offset
        return float(getattr(self, o)(model_result) if isinstance(o, str) else o)

    def model_calibration(self, model: Any) -> dict[str, Any]:
        """What to store with a freshly fitted state model beside its losses, read back
        by a variant's ``offset`` (Mario: ζ of eq. 28); none by default."""
        return {}

    def scripted_expert(self, seed: int) -> Any:  # pragma: no cover
        """A scripted expert's policy (``expert_kind == "scripted"``), drawing its
        imperfections from ``seed``: called on one observation ``obs_shape`` for one
        action (evaluation) and on a batch ``(n, *obs_shape)`` for ``n`` (recording; or,
        with ``uses_info``, on ``info`` dicts), and ``reset(n)`` at the start of ``n``
        episodes if it has that method."""
        raise NotImplementedError

    def demo_ends(self, info: dict[str, Any]) -> bool:
        """Whether a recorded episode ends at a step with this ``info`` before the env
        ends it (the mover's demonstrations end at the target)."""
        return False

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @property
    def compared(self) -> set[str]:
        """The variants the claims test (those of "untested" claims left out)."""
        return {x for c in self.claims if c.test != "untested" for x in (c.a, c.b) if x}

    def hash(self) -> str:
        """Hash of the fields that determine the runs (the store folder's suffix), and of
        the demonstrations recorder's version where the expert's rollouts are recorded
        (:data:`RECORDER_VERSION`)."""
        d = self.to_dict()
        for f in dataclasses.fields(self):
            if not f.metadata.get("affects_runs", True) or (
                d[f.name] is None and not f.metadata.get("hashed_when_none", True)
            ):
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

    budget_fields = ("agent_episodes",)

    ddpg: DDPGSettings = param(DDPGSettings(), "§6.1 (see DDPGSettings)")
    learner: str = param(  # type: ignore[misc]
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
    lfo: LfOSettings | None = param(
        None,
        "GAIfO's and BCO's settings (rse.lfo.LfOSettings, the later methods of "
        "RewardVariant.lfo); None: rse.lfo.DEFAULT_LFO, unhashed (a test pins it)",
        hashed_when_none=False,
    )

    @property
    def lfo_settings(self) -> LfOSettings:
        return DEFAULT_LFO if self.lfo is None else self.lfo

    @property
    def agent_settings(self) -> DDPGSettings:
        return self.ddpg

    @property
    def agent_steps_total(self) -> int:
        return self.agent_episodes * self.episode_steps

    @property
    def eval_every(self) -> dict[str, int | None]:
        return {"every_episodes": self.eval_every_episodes, "every_steps": None}


class StepBudget:
    """For configs counted in agent steps (``agent_steps``, ``eval_every_steps``), not
    episodes."""

    agent_steps: int
    eval_every_steps: int
    budget_fields: ClassVar[tuple[str, ...]] = ("agent_steps",)

    @property
    def agent_steps_total(self) -> int:
        return self.agent_steps

    @property
    def eval_every(self) -> dict[str, int | None]:
        return {"every_episodes": None, "every_steps": self.eval_every_steps}


def lstm_hyper(config: Any, dense: int, target: list[int] | None = None) -> dict[str, Any]:
    """The LSTM's shape from a config's ``lstm_*`` fields."""
    return {
        "history": config.lstm_history,
        "units": config.lstm_units,
        "layers": config.lstm_layers,
        "dropout": config.lstm_dropout,
        "dense": dense,
        "target": target,
    }
