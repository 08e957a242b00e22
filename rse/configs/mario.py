"""Super Mario Bros 1-1 from gameplay video (§4.4, Fig. 7): its config and profiles."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rse.agents import A2CSettings
from rse.configs.base import (
    Claim,
    ExperimentConfig,
    RewardVariant,
    StateModelSpec,
    StepBudget,
    param,
)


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
    agent_steps: int = param(
        3_000_000, "footnote 14: 3.0M steps (here: the curves of rewards no claim compares)"
    )
    claim_agent_steps: int = param(
        3_000_000, "footnote 14: 3.0M steps (here: the curves of the claims' rewards)"
    )
    model_inference_dtype: str = param(
        "bfloat16",
        "not in the paper: the 3D-CNN's reward computed with bfloat16 convolutions, 3-4× "
        "faster, paying the same held-out transitions (benchmarks/reward_precision-mario.md)",
    )
    eval_every_steps: int = param(20_000, "not in the paper: a curve point per this many steps")
    eval_episodes: int = param(5, "not in the paper: random-policy episodes of the score's 0")
    checkpoint_every_steps: int = param(
        20_000,
        "not in the paper: a run's checkpoint every this many steps, so that a run longer "
        "than a session resumes (rse.resume; 0: none)",
        affects_runs=False,
    )
    subprocess_envs: bool = param(
        True,
        "not in the paper: the envs step in subprocesses, as A3C's workers (SubprocVecEnv)",
        affects_runs=False,
    )

    experiment = "mario"
    budget_fields = ("agent_steps", "claim_agent_steps")
    section = "4.4"
    paper_figure = "Fig. 7"
    title = "Super Mario Bros 1-1 from gameplay video"
    expert_kind = "video"
    reward_check_episodes = 3  # the game has no randomness: standing still is one episode
    measure = "x_pos"
    baseline = "distance"
    learned_level = 0.0  # clearly past a random policy's farthest x (normalized score 0)
    learned_means = (
        "the agents clearly get farther than a random policy at this budget (the level "
        "asked of Mario here; the flag is at 1)"
    )
    measure_reduce = "max"
    measure_label = "distance travelled (Mario's farthest x)"
    stuck_below = 100  # Mario starts at x = 40: an episode never past 100 stayed put
    near_margin = 0.02
    near_margin_means = (
        "a fiftieth of the way from a random policy's farthest x to the flag, a few of the "
        "game's 16-px blocks (a tenth would be wider than the paper's whole range for the "
        "distance reward)"
    )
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
            offset=1.0,  # the 1 of eq. 27
        ),
        RewardVariant(
            "cnn3d",
            "3D-CNN (28)",
            env_reward="zero",
            model="cnn3d",
            psi="relu",
            scale="error_scale",
            offset="zeta_of",
        ),
    )
    state_models = (StateModelSpec("cnn3d", "cnn3d"),)
    claims = (
        Claim(
            "3D-CNN (28) learns faster than curiosity (26)",
            "cnn3d",
            "curiosity",
            "above",
            "early",
            quote="As observed from the average curves of Figure 7, the proposed 3D-CNN method "
            "learns relatively faster as compared to the curiosity-based agent (Pathak et al. "
            "(2017)).",
            source="§4.4",
        ),
        Claim(
            f"3D-CNN naïve (27) stays at the start: most late episodes never pass "
            f"x = {stuck_below}",
            "cnn3d_naive",
            None,
            "stays",
            "late",
            quote="As expected the 3D-CNN (naïve) method converged to a solution of remaining "
            "fixed at the initial state.",
            source="§4.4",
            fails=("cnn3d_naive",),
            floor="zero",
        ),
        Claim(
            "The distance reward (24) does not reach large distances",
            "distance",
            None,
            "untested",
            "final",
            quote="As observed, the agent was unable to reach large distances even while using "
            '"hand-crafted" dense rewards and did not converge to the goal every time',
            source="§4.4",
            why="the paper's runs are 3.0M steps (footnote 14: around 600-700 on average); "
            "ours are a small share of that (the budget row) and say nothing of them (the "
            "page's Baseline line gives ours)",
        ),
    )

    def agent_steps_of(self, variant: str) -> int:
        """The claims' rewards (3D-CNN, naïve 3D-CNN, curiosity) train for
        ``claim_agent_steps``, the others (distance, score, zero) for ``agent_steps``."""
        return self.claim_agent_steps if variant in self.compared else self.agent_steps

    @property
    def n_envs(self) -> int:  # type: ignore[override]
        return self.a2c.n_envs

    @property
    def error_scale(self) -> float:
        """‖e‖ of eq. 27-28 as the per-pixel RMS error, ‖e‖₂ / √(42·42): on that scale
        standing still costs about the paper's ζ = 0.025 (deviation)."""
        from rse.envs.mario import FRAME_SIZE

        return 1.0 / FRAME_SIZE

    def model_calibration(self, model: Any) -> dict[str, Any]:
        """ζ of eq. 28 calibrated as §4.4 says: the mean error (on the scale of eq. 28)
        of Mario standing still at the start for ``zeta_steps`` steps."""
        from rse.envs.mario import standing_still

        frames = standing_still(self.zeta_steps)
        error = model.prediction_error(frames[:-1, None], None, frames[1:])
        return {"zeta": float(self.error_scale * error.mean())}

    def zeta_of(self, model_result: dict[str, Any]) -> float:
        """ζ of eq. 28: the config's, or (``zeta=None``) the one the pipeline calibrated
        on the fitted model and stored with it (:meth:`model_calibration`)."""
        return float(model_result["zeta"] if self.zeta is None else self.zeta)

    @property
    def agent_settings(self) -> A2CSettings:
        return self.a2c

    def model_hyper(self, spec: StateModelSpec) -> dict[str, Any]:
        return {
            "filters": self.model_filters,
            "epochs": self.model_epochs,
            "batch_size": self.model_batch_size,
            "learning_rate": self.model_learning_rate,
            "inference_dtype": self.model_inference_dtype,
        }

    def env_kwargs(self, variant: RewardVariant | None = None) -> dict[str, Any]:
        return {"reward": "distance" if variant is None else variant.env_reward}


# Mario's default: the rewards of the two claims (3D-CNN against curiosity, the naïve
# 3D-CNN collapsing) at 300k steps per curve, a tenth of the paper's (the least at which
# those claims are tested), the others at 40k; measured costs are on the book's rerun page.
PROFILES: dict[str, dict[str, dict[str, Any]]] = {}
PROFILES["mario"] = {
    "smoke": {
        "demo_episodes": 2,
        "model_epochs": 1,
        "zeta_steps": 10,
        "episode_steps": 100,
        "agent_steps": 480,
        "claim_agent_steps": 720,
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
        "claim_agent_steps": 300_000,
        "eval_every_steps": 2_000,
    },
    "paper": {},
}

#: the experiments this module defines (collected by ``rse.configs``)
CONFIGS = {"mario": MarioConfig}
