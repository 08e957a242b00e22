"""The steps of Algorithm 1 that make a figure, for any experiment config, one module a
step:

- :mod:`~rse.pipeline.context`: an experiment's store, step names, env, the task's measure
- :mod:`~rse.pipeline.expert_policy`: the expert of each ``expert_kind`` (:data:`EXPERTS`)
- :mod:`~rse.pipeline.demonstrations`: τ^2k, recorded once and checked
- :mod:`~rse.pipeline.state_models`: the fitted state models and their estimated rewards
- :mod:`~rse.pipeline.reward_check`: every estimated reward checked before agents train
- :mod:`~rse.pipeline.training`: agents on a variant's reward (one run, or a DDPG batch)
- :mod:`~rse.pipeline.planning`: pending runs as tasks (batches, memory)
- :mod:`~rse.pipeline.run`: :func:`run_experiment`, with its local-process backend (the
  Ray backend is :mod:`rse.cluster`, which imports the training module only)

expert → demonstrations → state models → reward check → agents on each reward →
results store. The names below are the package's public ones (``from rse import
pipeline``); reading the store back (claims, tables, figures) is :mod:`rse.report`'s.
"""

from rse.pipeline.context import (
    DEFAULT_RESULTS,
    make_env,
    policy_measure,
    random_measure,
    rollout,
    run_name,
    run_names,
    score_of,
    score_references,
    state_shape,
    step_inputs,
    step_names,
    store_for,
)
from rse.pipeline.demonstrations import (
    accepted_demo_checksums,
    demos_note,
    ensure_demos,
    generate_demos,
    re_record_demos,
)
from rse.pipeline.expert_policy import (
    EXPERTS,
    Expert,
    ExpertHandle,
    ScriptedExpert,
    TrainedExpert,
    VideoExpert,
    ensure_expert,
    expert_for,
    held_out_games,
    record_runner,
)
from rse.pipeline.planning import batches, plan_tasks, task_memory_bytes
from rse.pipeline.reward_check import (
    check_policies,
    discriminator_check,
    ensure_reward_check,
    episode_errors,
    per_episode_reward,
)
from rse.pipeline.run import BACKENDS, check_writable, prepare, run_experiment
from rse.pipeline.state_models import (
    demo_subset,
    ensure_state_model,
    estimated_reward,
    final_losses,
)
from rse.pipeline.training import (
    learner_name,
    run_result,
    train_batch,
    train_ddpg_agents,
    train_task,
    train_variant,
    uses_batched_learner,
)

__all__ = [
    "BACKENDS",
    "DEFAULT_RESULTS",
    "EXPERTS",
    "Expert",
    "ScriptedExpert",
    "TrainedExpert",
    "VideoExpert",
    "accepted_demo_checksums",
    "batches",
    "check_policies",
    "check_writable",
    "demo_subset",
    "demos_note",
    "ensure_demos",
    "ensure_expert",
    "ExpertHandle",
    "discriminator_check",
    "ensure_reward_check",
    "ensure_state_model",
    "final_losses",
    "estimated_reward",
    "expert_for",
    "generate_demos",
    "held_out_games",
    "learner_name",
    "make_env",
    "episode_errors",
    "per_episode_reward",
    "plan_tasks",
    "policy_measure",
    "prepare",
    "random_measure",
    "re_record_demos",
    "record_runner",
    "rollout",
    "run_experiment",
    "run_name",
    "run_names",
    "run_result",
    "score_of",
    "score_references",
    "state_shape",
    "step_names",
    "step_inputs",
    "store_for",
    "task_memory_bytes",
    "train_batch",
    "train_ddpg_agents",
    "train_task",
    "train_variant",
    "uses_batched_learner",
]
