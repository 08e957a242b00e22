"""The reward check's rule, one for the experiments' stored checks
(:mod:`rse.pipeline.reward_check`), the report's verdicts on them and ``rse imitate``'s
check (:func:`rse.imitate_reward.reward_check`): a policy's cell (its mean estimated
reward per step over episodes, with a 95% bootstrap interval), whether the held-out
expert comes first, whether a reward passes, and in words what fails; and the stored
check typed (:class:`RewardCheck`, its rows :class:`RewardCheckRow` and cells
:class:`CheckCell`), what the report and the pipeline read."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

from rse.rewards import PSI, PSI_WORST
from rse.stats import bootstrap_interval

#: the least lead of the held-out expert's mean reward per step over both random play's
#: and standing still's for a reward to pass its check, as a share of ψ's range (tanh,
#: the Gaussians: 1; eq. 28's relu: ζ; eq. 27's unbounded linear ψ: from its best, 1, to
#: random play's mean). Committed with the rule that first used it (the random reacher's
#: LSTM readings, ``benchmarks/lstm_readings.py``) before any check it judges ran.
CHECK_MARGIN = 0.01

#: the policies the held-out expert is checked against, as a verdict names them
#: (standing still left out of ``rse imitate``'s check where the zero action is not in
#: the action space)
CHECKED = {"random": "random play's", "still": "standing still's"}


def check_cell(values: np.ndarray, *, count: bool = True) -> dict[str, Any]:
    """One policy's cell of a reward check, from the estimated reward per step of each
    of its episodes: the mean over episodes, its 95% bootstrap interval
    (:func:`rse.stats.bootstrap_interval`), with ``count`` how many episodes (the
    pipeline's stored checks record it; ``rse imitate``'s ``result.json`` does not),
    and the per-episode values.

    :param values: ``(n_episodes,)``, each episode's mean reward per step.
    :param count: whether the cell holds ``"episodes"``.
    :returns: ``{"mean", "low", "high"[, "episodes"], "per_episode"}``.
    """
    values = np.asarray(values, dtype=np.float64)
    low, high = bootstrap_interval(values)
    cell: dict[str, Any] = {"mean": float(values.mean()), "low": low, "high": high}
    if count:
        cell["episodes"] = len(values)
    cell["per_episode"] = values.tolist()
    return cell


def expert_first(cells: Mapping[str, Any]) -> bool:
    """Whether the held-out expert earns more than each policy of :data:`CHECKED` the
    check has, by 95% intervals that do not overlap (a test across episodes)."""
    expert = cells["expert"]
    return bool(all(expert["low"] > cells[k]["high"] for k in CHECKED if k in cells))


def psi_range(psi: str, offset: float, random_mean: float) -> float:
    """The width of what ψ pays: from its best, ψ at zero error (``ψ(offset)``), to its
    least (:data:`rse.rewards.PSI_WORST`), or to ``random_mean`` where ψ is unbounded
    below."""
    best = float(PSI[psi][0](np.float64(offset)))
    worst = PSI_WORST[psi]
    return best - (random_mean if worst is None else worst)


def _lead(cells: Mapping[str, Any], psi: str, offset: float) -> tuple[str, float, float]:
    """The policy of :data:`CHECKED` with the highest mean, the expert's lead over it,
    and the lead the rule needs (:data:`CHECK_MARGIN` of :func:`psi_range`)."""
    others = {k: cells[k]["mean"] for k in CHECKED if k in cells}
    top = max(others, key=lambda k: others[k])
    need = CHECK_MARGIN * psi_range(psi, offset, cells["random"]["mean"])
    return top, cells["expert"]["mean"] - others[top], need


def check_passes(cells: Mapping[str, Any], psi: str, offset: float = 0.0) -> bool:
    """Whether a reward passes its check (``cells``: one reward's row of
    :func:`rse.pipeline.ensure_reward_check`, or ``rse imitate``'s check): the held-out
    expert's 95% interval lies above random play's and standing still's
    (``expert_first``, :func:`expert_first`), and its mean leads both by at least
    :data:`CHECK_MARGIN` of :func:`psi_range` (standing still where the check has it:
    ``rse imitate`` leaves it out where the zero action is not in the action space)."""
    _, lead, need = _lead(cells, psi, offset)
    return bool(cells["expert_first"]) and lead >= need


def check_failures(
    check: Mapping[str, Any], psi: str | None = None, offset: float = 0.0
) -> list[str]:
    """What fails in a reward check, one clause each, by the rule of
    :func:`check_passes`: the held-out expert's 95% interval not above random play's or
    standing still's, and, for a ψ reward, its mean not leading the higher of theirs by
    :data:`CHECK_MARGIN` of ψ's range. Empty where it passes.

    :param check: the check's cells (``"expert"``, ``"random"``, maybe ``"still"``).
    :param psi: the reward's ψ (``None``: a reward without one, GAIfO's discriminator,
        judged on the intervals alone).
    :param offset: ψ's offset (:class:`rse.rewards.EstimatedReward`'s).
    """
    expert = check["expert"]
    others = {k: check[k] for k in CHECKED if k in check}
    below = [CHECKED[k] for k, c in others.items() if not expert["low"] > c["high"]]
    failures = []
    if below:
        failures.append(
            "the held-out expert's 95% interval is "
            + (
                f"not above {below[0]}"
                if len(below) == 1
                else f"above neither {' nor '.join(below)}"
            )
        )
    if psi is not None:
        top, lead, need = _lead(check, psi, offset)
        if lead < need:
            failures.append(
                f"its mean is {-lead:.3g} below {CHECKED[top]}"
                if lead < 0
                else f"its mean leads {CHECKED[top]} by {lead:.3g}, less than "
                f"{CHECK_MARGIN:.0%} of ψ's range ({need:.3g})"
            )
    return failures


@dataclasses.dataclass(frozen=True)
class CheckCell:
    """One policy's cell of a stored reward check (:func:`check_cell`'s dict, typed).

    :param mean: the mean over episodes of each episode's estimated reward per step.
    :param low: the lower end of its 95% bootstrap interval.
    :param high: the upper end.
    :param per_episode: each episode's mean reward per step.
    :param episodes: how many episodes (``None`` where the cell does not count them:
        ``rse imitate``'s check).
    :raises ValueError: on an interval whose ends are out of order, or a count that is
        not the episodes'.
    """

    mean: float
    low: float
    high: float
    per_episode: tuple[float, ...]
    episodes: int | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "per_episode", tuple(self.per_episode))
        if self.low > self.high:
            raise ValueError(f"a check cell's interval [{self.low}, {self.high}] is empty")
        if self.episodes is not None and self.episodes != len(self.per_episode):
            raise ValueError(
                f"a check cell counts {self.episodes} episodes and holds {len(self.per_episode)}"
            )

    def to_json(self) -> dict[str, Any]:
        """The cell as :func:`check_cell` gives it (the same keys, in its order)."""
        out: dict[str, Any] = {"mean": self.mean, "low": self.low, "high": self.high}
        if self.episodes is not None:
            out["episodes"] = self.episodes
        out["per_episode"] = list(self.per_episode)
        return out

    @classmethod
    def from_json(cls, cell: Mapping[str, Any]) -> CheckCell:
        """The record of a stored cell (:meth:`to_json`'s dict).

        :raises ValueError: on a key missing or unknown.
        """
        _keys(cell, {"mean", "low", "high", "per_episode"}, {"episodes"}, "a check cell")
        return cls(**cell)


@dataclasses.dataclass(frozen=True)
class RewardCheckRow:
    """One estimated reward's row of a stored reward check
    (:func:`rse.pipeline.ensure_reward_check`): its cell on each policy, and whether the
    held-out expert comes first (:func:`expert_first`, stored when the check ran).

    :param expert: the held-out expert's episodes.
    :param random: a uniformly random policy's.
    :param still: standing still's (``None`` where the check has no such policy).
    :param expert_moving: the expert's moving phase alone (``None`` where not stored).
    :param expert_first: whether the expert's interval lies above the others'.
    """

    expert: CheckCell
    random: CheckCell
    still: CheckCell | None
    expert_moving: CheckCell | None
    expert_first: bool

    def __post_init__(self) -> None:
        if not isinstance(self.expert_first, bool):
            raise ValueError(f"expert_first={self.expert_first!r}, not a bool")

    def to_json(self) -> dict[str, Any]:
        """The row as the check stores it: a cell per policy (expert, its moving phase,
        random, still, those it has), then ``expert_first``."""
        out: dict[str, Any] = {"expert": self.expert.to_json()}
        for k in ("expert_moving", "random", "still"):
            if getattr(self, k) is not None:
                out[k] = getattr(self, k).to_json()
        out["expert_first"] = self.expert_first
        return out

    @classmethod
    def from_json(cls, row: Mapping[str, Any]) -> RewardCheckRow:
        """The record of a stored row (:meth:`to_json`'s dict).

        :raises ValueError: on a key missing or unknown, or a cell :class:`CheckCell`
            refuses.
        """
        _keys(row, {"expert", "random", "expert_first"}, {"still", "expert_moving"}, "a row")
        cells = {
            k: None if k not in row else CheckCell.from_json(row[k])
            for k in ("expert", "random", "still", "expert_moving")
        }
        return cls(**cells, expert_first=row["expert_first"])

    def passes(self, psi: str, offset: float = 0.0) -> bool:
        """Whether the reward passes its check, by the one rule (:func:`check_passes`).

        :param psi: the reward's ψ. :param offset: ψ's offset.
        """
        return check_passes(self.to_json(), psi, offset)


@dataclasses.dataclass(frozen=True)
class RewardCheck:
    """The stored reward check (``checks/rewards``, :func:`rse.pipeline.ensure_reward_check`),
    typed: read it as ``RewardCheck.from_json(store.result(REWARD_CHECK))``; the stored
    JSON is its :meth:`to_json`.

    :param seeds: each policy's reset seeds (``"expert"``, ``"random"``, ``"still"``;
        a video expert's: the runner's seeds of its held-out games).
    :param still_below: the max-norm change below which a transition counts as still
        (the moving phase's bound); ``None`` where not stored.
    :param rewards: each estimated reward's row, by variant name, in the config's order.
    """

    seeds: Mapping[str, tuple[int, ...]]
    still_below: float | None
    rewards: Mapping[str, RewardCheckRow]

    def __post_init__(self) -> None:
        object.__setattr__(self, "seeds", {k: tuple(v) for k, v in self.seeds.items()})

    def to_json(self) -> dict[str, Any]:
        """The check as it is stored."""
        out: dict[str, Any] = {"seeds": {k: list(v) for k, v in self.seeds.items()}}
        if self.still_below is not None:
            out["still_below"] = self.still_below
        out["rewards"] = {k: r.to_json() for k, r in self.rewards.items()}
        return out

    @classmethod
    def from_json(cls, check: Mapping[str, Any]) -> RewardCheck:
        """The record of a stored check (:meth:`to_json`'s dict).

        :raises ValueError: on a key missing or unknown, or a row that
            :class:`RewardCheckRow` refuses.
        """
        _keys(check, {"seeds", "rewards"}, {"still_below"}, "a reward check")
        rows = {k: RewardCheckRow.from_json(r) for k, r in check["rewards"].items()}
        return cls(check["seeds"], check.get("still_below"), rows)


def _keys(row: Mapping[str, Any], needed: set[str], optional: set[str], what: str) -> None:
    """Raise :class:`ValueError` where ``row`` lacks a key of ``needed`` or has one in
    neither ``needed`` nor ``optional``."""
    missing, extra = needed - set(row), set(row) - needed - optional
    if missing or extra:
        raise ValueError(f"{what} lacks {sorted(missing)} or has unknown keys {sorted(extra)}")
