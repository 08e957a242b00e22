"""The reward check's rule, one for the experiments' stored checks
(:mod:`rse.pipeline.reward_check`), the report's verdicts on them and ``rse imitate``'s
check (:func:`rse.imitate_reward.reward_check`): a policy's cell (its mean estimated
reward per step over episodes, with a 95% bootstrap interval), whether the held-out
expert comes first, whether a reward passes, and in words what fails."""

from __future__ import annotations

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
