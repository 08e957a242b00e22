"""The results store's layout: the names of its steps and of the files a step's folder
holds (their one spelling), and the entries of an expert's result that give the
normalized score's 0 and 1.

A store is ``<root>/<experiment>/<profile>-<config hash>/<name>/``, where ``name`` is a
run (:func:`run_key`: ``<reward variant>/seed-<k>``) or a shared step (:data:`EXPERT`,
:data:`DEMOS`, :func:`model_key`: ``models/gm_2k``, ...). Its contract (what makes a
folder finished, how it is replaced, who writes) is :mod:`rse.store`'s.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

#: a step's result (every finished step has one)
RESULT_FILE = "result.json"
#: where, when and by what code a step was made (:func:`rse.provenance.provenance`)
PROVENANCE_FILE = "provenance.json"

#: the expert (its policy or videos, and the score references)
EXPERT = "expert"
#: the demonstrations (the ``.npz``, committed, and its checksum)
DEMOS = "demos"
DEMOS_FILE = "demos.npz"
#: a run checkpoint's counters, episodes and env logs (``rse.resume``)
CHECKPOINT_STATE_FILE = "state.json"
#: beside a re-recorded ``.npz``: why it is not the recording the store was made from
#: (``rse.pipeline.re_record_demos``)
RE_RECORDED_FILE = "re_recorded.json"
#: the reward check of every estimated reward (``rse.pipeline.ensure_reward_check``)
REWARD_CHECK = "checks/rewards"


@dataclass(frozen=True)
class ScoreReferences:
    """The normalized score's 0 and 1 (Fig. 2's normalization): the task's measure of a
    uniformly random policy and of the expert, which an expert's result stores as
    ``random_<measure>`` and ``expert_<measure>`` (their one spelling)."""

    measure: str
    random: float
    expert: float

    def as_result(self) -> dict[str, float]:
        """The two entries of an expert's ``result.json``."""
        return {f"random_{self.measure}": self.random, f"expert_{self.measure}": self.expert}

    @classmethod
    def of(cls, result: dict[str, Any], measure: str) -> ScoreReferences:
        """The references an expert's stored result holds for ``measure``."""
        return cls(measure, float(result[f"random_{measure}"]), float(result[f"expert_{measure}"]))

    @classmethod
    def stored_in(cls, result: dict[str, Any], measure: str) -> bool:
        """Whether an expert's result holds references for ``measure``."""
        return f"random_{measure}" in result and f"expert_{measure}" in result


def model_key(name: str) -> str:
    """A fitted state model: ``models/<name>``."""
    return f"models/{name}"


def run_key(variant: str, seed: int) -> str:
    """One curve: ``<reward variant>/seed-<seed>``."""
    return f"{variant}/seed-{seed}"


#: a state model step's weights (``models/<name>``)
MODEL_FILE = "model.pt"
#: a trained expert's actor (an ``expert`` step whose result names its ``learner``)
ACTOR_FILE = "actor.pt"
#: a store's lock file (:meth:`rse.store.ResultsStore.lock`), in its folder
LOCK_FILE = ".lock"
