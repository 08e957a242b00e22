"""The findings of a page in prose: what the budget shows, each claim's difference
and its trend, computed from the store (no number typed by hand)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rse.configs import ExperimentConfig, make_config
from rse.report.claims import (
    UNTESTED,
    _runs_done,
    difference,
    final_scores,
    load_curves,
    seeds_to_decide,
)
from rse.report.records import ClaimResult
from rse.report.tables import claim_numbers, typeset
from rse.reward_check_rule import RewardCheck
from rse.stats import mean_interval, seed_interval
from rse.store import ResultsStore
from rse.store_layout import EXPERT, ScoreReferences


def budget_text(config: ExperimentConfig) -> str:
    """The agent steps per curve against the paper's, per group of rewards that share a
    budget (:meth:`rse.configs.ExperimentConfig.agent_steps_of`), e.g. "40,000 agent
    steps per curve, 1.3% of the paper's 3,000,000"."""

    paper = make_config(config.experiment, "paper")
    owner, guess = (
        ("the paper's", "")
        if paper.paper_gives_budget
        else ("the `paper` profile's", " (our guess: the paper's text does not give it)")
    )
    labels = {v.name: v.label for v in config.variants}
    groups: dict[tuple[int, int], list[str]] = {}
    for name, steps in config.budgets.items():
        groups.setdefault((steps, paper.agent_steps_of(name)), []).append(labels[name])
    parts = [
        f"{steps:,} agent steps per curve, {steps / theirs:.1%} of {owner} {theirs:,}{guess}"
        + (f" ({', '.join(names)})" if len(groups) > 1 else "")
        for (steps, theirs), names in sorted(groups.items(), reverse=True)
    ]
    return "; ".join(parts)


def findings(
    config: ExperimentConfig,
    store: ResultsStore,
    seeds: Sequence[int],
    claims: Sequence[ClaimResult],
    check: RewardCheck | None,
    planned: Sequence[ClaimResult] = (),
) -> str:
    """Markdown, every number from the store: the budget against the paper's, whether
    the hand-designed baseline learned the task at it (``config.learned_level``), where
    it did not and the config has a control (``config.control``) whether the control did,
    and each claim's verdict with its difference, with a warning where a reward in it failed
    its reward check (then a failure is the reward's, not the agent's). ``planned``: the
    claims as a committed seed plan takes them (:func:`rse.report.plan.claims_as_planned`):
    a claim it extends says at how many seeds, and the verdict there, or how many of its
    planned runs are in."""
    as_planned = {c.claim: c for c in planned}

    lines = [
        f"- **Budget**: {budget_text(config)}; {len(seeds)} seeds.",
        margin_line(config, store),
    ]
    labels = {v.name: v.label for v in config.variants}
    key = config.learned_on
    unit = "normalized score" if key == "score" else key
    curves = load_curves(config, store, seeds, key)

    def level(name: str) -> tuple[str, bool] | None:
        """``name``'s final value with its interval, and whether it clears the level."""
        if name not in curves:
            return None
        values = final_scores({name: curves[name]}, config.final_evaluations)[name]
        low, high = seed_interval(values)
        text = (
            f"{labels[name]} ends at {values.mean():.2f} [{low:.2f}, {high:.2f}] ({unit}, "
            "95% t-interval over seeds)"
        )
        return text, bool(low >= config.learned_level)

    base = level(config.baseline)
    if base is None:
        lines.append(f"- **Baseline**: {labels[config.baseline]} has no finished curve yet.")
    else:
        text, learned = base
        control = None if learned or config.control is None else level(config.control)
        if learned:
            verdict = f"at or above {config.learned_level:g}: {config.learned_means}."
        elif control is None:
            verdict = (
                f"not clearly at or above {config.learned_level:g}: the task is not learned "
                "at this budget, so a claim against it tests less than the paper's."
            )
        else:
            verdict = f"not clearly at or above {config.learned_level:g}."
        if not learned:
            x, y = curves[config.baseline]
            verdict += " " + _budget_sentence(config, x, y)
        lines.append(f"- **Baseline**: {text}: {verdict}")
        if control is not None:
            text, control_learned = control
            lines.append(
                f"- **Control** (an ablation: the same agent and budget on a reward maximal "
                f"at the goal only): {text}: "
                + (
                    f"at or above {config.learned_level:g}, so the budget learns the task "
                    "and the baseline's shortfall is its reward's, not the budget's."
                    if control_learned
                    else f"not clearly at or above {config.learned_level:g} either: the "
                    "budget is too short for the task, so a claim against the baseline "
                    "tests less than the paper's."
                )
            )
    scores = curves if key == "score" else load_curves(config, store, seeds, "score")
    lines += constant_control_lines(config, scores, check)
    failed = set()
    if check is not None:
        failed = {name for name, row in check.rewards.items() if not row.expert_first}
    for c in claims:
        note = ""
        bad = [typeset(labels[x]) for x in (c.a, c.b) if x in failed]
        if bad:
            note = (
                f" The reward check found {', '.join(bad)} not clearly paying the held-out "
                f"expert more than random play and {config.still_label} (their intervals "
                "overlap or are above it): this is the reward's result, not the agent's."
            )
        if c.reason:
            note += f" Not testable at this budget: {c.reason}."
        if c.verdict == "inconclusive":
            if c.window == "final" and c.b is not None:
                note += _difference_trend_sentence(scores, c.a, c.b)
            decided = seeds_to_decide(
                c.test, c.difference, c.interval, len(seeds), config.near_margin
            )
            if len(seeds) < 2 or c.interval <= 0:
                note += " Without a spread over seeds, the seeds that would decide it are unknown."
            elif decided is None:
                note += (
                    " The mean difference sits at the claim's boundary: more seeds at this "
                    "spread would not decide it."
                )
            else:
                note += (
                    f" At the spread of these seeds, about {decided[0]} seeds would decide it "
                    f"(as {decided[1]}), were the mean difference to stay where it is."
                )
        later = as_planned.get(c.claim)
        if later is not None and later.planned is not None:
            note += (
                f" The committed seed plan (`data/plans/{config.experiment}.json`) took it to "
                f"{later.planned} seeds: A − B = {later.difference:+.2f} ± "
                f"{later.interval:.2f}, **{later.verdict}**, the verdict the "
                "scoreboard shows."
            )
        elif later is not None and later.planned_pending is not None:
            note += f" The committed seed plan extends it ({later.planned_pending})."
        if c.test == "stays":
            numbers = claim_numbers(c)
        else:
            numbers = f"{c.window} scores, A − B = {c.difference:+.2f} ± {c.interval:.2f}"
        lines.append(f"- {typeset(c.claim)}: **{c.verdict}** ({numbers}).{note}")
    tested = {c.claim for c in claims}
    for claim in config.claims:
        if claim.test == "untested":
            lines.append(f"- {typeset(claim.text)}: **{UNTESTED}**: {claim.why}.")
        elif claim.text not in tested:
            lines.append(f"- {typeset(claim.text)}: pending ({_runs_done(claim, store, seeds)}).")
    return "\n".join(lines) + "\n"


def constant_control_lines(
    config: ExperimentConfig,
    scores: dict[str, tuple[np.ndarray, np.ndarray]],
    check: RewardCheck | None,
) -> list[str]:
    """A line per constant control (``control_of``) whose runs and estimated reward's
    are in: how far the estimated reward's final score is above its control's (paired by
    seed, 95% t-interval), and the constant it pays."""
    labels = {v.name: v.label for v in config.variants}
    lines = []
    for v in config.variants:
        if v.control_of is None or v.name not in scores or v.control_of not in scores:
            continue
        final = final_scores(
            {k: scores[k] for k in (v.control_of, v.name)}, config.final_evaluations
        )
        m, h = difference(final[v.control_of], final[v.name])
        paid = ""
        if check is not None and v.control_of in check.rewards:
            paid = f", {check.rewards[v.control_of].expert.mean:.3g} per step"
        lines.append(
            f"- **Constant control** of {labels[v.control_of]} ({labels[v.name]}{paid}): "
            f"the estimated reward's final score is {m:+.2f} ({m - h:+.2f}, {m + h:+.2f}) "
            "above its control's (paired by seed, 95% t-interval): "
            + (
                "its shape, not only its paying every step, teaches the task."
                if m - h > 0
                else "not clearly more than a reward that pays every step alike."
            )
        )
    return lines


def margin_line(config: ExperimentConfig, store: ResultsStore) -> str:
    """The findings' line on the claims' margin (``config.near_margin``), in normalized
    score and in the measure's units (from the expert's stored score references)."""
    m = config.near_margin
    text = f'- **Margin** of "near" and of "not reproduced": ±{m:g} of the normalized score'
    if store.is_done(EXPERT):
        refs = ScoreReferences.of(store.result(EXPERT), config.measure)
        text += f", {m * abs(refs.expert - refs.random):.3g} in {config.measure_label}"
    return text + f": {config.near_margin_means}."


def _x_unit(config: ExperimentConfig) -> str:
    return "episodes" if config.curve_x == "episode" else "agent steps"


#: how the late trends' "±" figures were computed, as the findings say it
_LATE_HOW = "its change over that half: each seed's least-squares line, 95% interval over seeds"


def _budget_sentence(config: ExperimentConfig, x: np.ndarray, y: np.ndarray) -> str:
    """What a longer budget would do to the baseline, from its late trend."""
    slope, half = late_trend(x, y)
    moved = f"{slope * x[-1] / 2:+.2f} ± {half * x[-1] / 2:.2f}"
    trend, reach = budget_to_level(x, y, config.learned_level)
    if trend == "rising" and reach <= x[-1]:
        return (
            f"It still rises over the second half of its budget ({moved}, {_LATE_HOW}), and the "
            f"seeds' mean line already ends at "
            f"or above {config.learned_level:g}: what falls short is the lower end of the "
            "interval, the spread of the seeds' final scores, which a longer budget (the "
            "curve still rising) or more seeds could narrow."
        )
    if trend == "rising":
        return (
            f"It still rises over the second half of its budget ({moved}, {_LATE_HOW}); at that "
            f"rate it would reach "
            f"{config.learned_level:g} at about {reach:,.0f} {_x_unit(config)} "
            f"({reach / x[-1]:.1f}× this budget)."
        )
    if trend == "falling":
        return (
            f"It falls over the second half of its budget ({moved}, {_LATE_HOW}): a longer "
            "budget alone would not lift it."
        )
    return (
        f"It does not clearly rise over the second half of its budget ({moved}, {_LATE_HOW}): "
        "these curves do not show that a longer budget would lift it."
    )


def _difference_trend_sentence(
    scores: dict[str, tuple[np.ndarray, np.ndarray]], a: str, b: str
) -> str:
    """Whether a longer budget could move an undecided final difference A − B."""
    (xa, ya), (xb, yb) = scores[a], scores[b]
    if ya.shape != yb.shape or not np.array_equal(xa, xb):
        return ""
    slope, half = late_trend(xa, ya - yb)
    moved = f"{slope * xa[-1] / 2:+.2f} ± {half * xa[-1] / 2:.2f}"
    if abs(slope) > half:
        return (
            f" Over the second half of the budget A − B still moved ({moved}, {_LATE_HOW}): a "
            "longer budget could decide it."
        )
    return (
        f" Over the second half of the budget A − B did not clearly move ({moved}, {_LATE_HOW}): "
        "these curves do not show that a longer budget would decide it."
    )


def _late_fits(x: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Each seed's least-squares line over the second half of the budget (``x`` at or
    past half its last value; the last three evaluations if fewer): ``(2, n_seeds)``,
    slopes then values at ``x[-1]``."""
    x, values = np.asarray(x, dtype=np.float64), np.asarray(values, dtype=np.float64)
    late = x >= x[-1] / 2
    if late.sum() < 3:
        late = np.arange(len(x)) >= len(x) - 3
    slope, intercept = np.polyfit(x[late], values[:, late].T, 1)
    return np.stack([slope, intercept + slope * x[-1]])


def late_trend(x: np.ndarray, values: np.ndarray) -> tuple[float, float]:
    """How a curve still moves at the end of its budget: the mean over seeds of each
    seed's least-squares slope over the second half of the budget, and its 95% t
    half-width.

    Args:
        x: ``(n_points,)`` episodes or timesteps. values: ``(n_seeds, n_points)``.

    Returns:
        ``(slope, half_width)`` per unit of ``x``.
    """

    mean, half = mean_interval(_late_fits(x, values)[0][:, None])
    return float(mean[0]), float(half[0])


def budget_to_level(x: np.ndarray, values: np.ndarray, level: float) -> tuple[str, float | None]:
    """Whether a curve below ``level`` would reach it with a longer budget, from its
    :func:`late_trend`: ``("rising", x_at_level)`` (where the seeds' mean late line,
    extended, reaches ``level``), ``("flat", None)`` when the slope's 95% interval holds
    0, or ``("falling", None)``."""
    slope, half = late_trend(x, values)
    if slope - half > 0:
        end = float(_late_fits(x, values)[1].mean())
        return "rising", float(x[-1] + max(level - end, 0.0) / slope)
    return ("flat" if slope + half >= 0 else "falling"), None
