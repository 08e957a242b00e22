"""The reacher to a fixed point (§4.1.1, Fig. 2a, 3, 8): its config and profiles."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rse.configs.base import Claim, RewardVariant, StateModelSpec, param
from rse.configs.reacher import ReacherConfig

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
    # §4.1.1: "The proposed method, especially 'GM with r_t^{env}', manages to achieve a
    # score nearing that of the dense reward"
    later_against = "gm_env"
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
        # the state-only methods after the paper (rse.lfo), not in Fig. 2a
        RewardVariant("gaifo", "GAIfO", lfo="gaifo", ablation=True),
        RewardVariant("bco", "BCO(α)", lfo="bco", ablation=True),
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

#: the experiment this module defines (collected by ``rse.configs``)
CONFIGS = {"reacher_fixed": ReacherFixedConfig}
