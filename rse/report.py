"""Reading the results store back into what a page shows: curves, final scores, the
paper's claims checked, tables and figures. Pure functions of a config and a store
(nothing here trains or records); ``rse.pages.Page`` calls them for a notebook."""

from __future__ import annotations

import dataclasses
import re
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rse.configs import Claim, ExperimentConfig, RewardVariant
from rse.store import DEMOS, EXPERT, ResultsStore, model_key, run_key

#: Two normalized scores within this of each other count as "near" in the claim checks.
NEAR = 0.1

#: what the paper's text says of each curve of its figures (:func:`paper_reference`)
PAPER_REFERENCE = Path(__file__).with_name("paper_reference.toml")


@dataclasses.dataclass(frozen=True)
class PaperSays:
    """What the paper's text says of one curve of its figure.

    Attributes:
        says: a few words, close to the paper's. source: where the paper says it.
        unit, value_low, value_high, at_steps: a value the text gives, in the figure's
            unit (a key of the curves), at that many agent steps; ``None`` where it
            gives none.
    """

    says: str
    source: str
    unit: str | None = None
    value_low: float | None = None
    value_high: float | None = None
    at_steps: int | None = None


def load_curves(
    config: ExperimentConfig, store: ResultsStore, seeds: Sequence[int], key: str = "score"
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """variant name → ``(episodes (n_points,), values (n_seeds, n_points))`` of every
    variant whose runs are all done."""
    out = {}
    for v in config.variants:
        names = [run_key(v.name, s) for s in seeds]
        if not all(store.is_done(n) for n in names):
            continue
        results = [store.result(n) for n in names]
        x = np.array(results[0][config.curve_x])
        out[v.name] = (x, np.array([r[key] for r in results]))
    return out


def final_scores(
    curves: dict[str, tuple[np.ndarray, np.ndarray]], last: int
) -> dict[str, np.ndarray]:
    """variant → ``(n_seeds,)`` mean of the last ``last`` evaluations of each seed."""
    return {k: y[:, -last:].mean(1) for k, (_, y) in curves.items()}


def difference(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Mean of ``a − b`` over seeds (paired by seed) and its 95% t-interval half-width."""
    from rse.plots import mean_interval

    mean, half = mean_interval((np.asarray(a) - np.asarray(b))[:, None])
    return float(mean[0]), float(half[0])


#: the four verdicts, from the claim holding to its opposite holding
VERDICTS = ("reproduced", "not reproduced", "inconclusive", "contradicted")


def verdict(test: str, low: float, high: float, margin: float = NEAR) -> str:
    """The verdict on a claim about A − B from the 95% interval ``[low, high]`` of the
    paired difference (normalized scores; ``margin`` is what counts as "near").

    - "above" (A − B > 0): **reproduced** if ``low > 0``; **contradicted** if
      ``high < 0`` (B significantly above A); **not reproduced** if the interval lies in
      ``[−margin, margin]`` without being below zero (A is not meaningfully above B, and
      not significantly below); otherwise **inconclusive** (the interval holds both the
      claim and its negation).
    - "near" (|A − B| ≤ margin): **reproduced** if the interval lies in
      ``[−margin, margin]``; **contradicted** if it lies wholly outside it; otherwise
      inconclusive.
    - "at least" (A − B ≥ −margin): **reproduced** if ``low ≥ −margin``;
      **contradicted** if ``high < −margin``; otherwise inconclusive.
    """
    if low > high:
        raise ValueError(f"interval [{low}, {high}] is empty")
    if test == "above":
        if low > 0:
            return "reproduced"
        if high < 0:
            return "contradicted"
        if high <= margin and low >= -margin:
            return "not reproduced"
        return "inconclusive"
    if test == "near":
        if -margin <= low and high <= margin:
            return "reproduced"
        if high < -margin or low > margin:
            return "contradicted"
        return "inconclusive"
    if test == "at least":
        if low >= -margin:
            return "reproduced"
        if high < -margin:
            return "contradicted"
        return "inconclusive"
    raise ValueError(f"unknown claim test {test!r}; known: above, near, at least")


def check_claims(
    config: ExperimentConfig, curves: dict[str, tuple[np.ndarray, np.ndarray]]
) -> list[dict[str, Any]]:
    """The paper's findings (``config.claims``), each tested on normalized scores by
    :func:`verdict` on the 95% t-interval of the paired (by seed) difference A − B.

    "final": the mean of each seed's last ``config.final_evaluations`` evaluations;
    "early": the mean of each seed's evaluations over the first third of training.
    ``holds`` is ``verdict == "reproduced"``.
    """
    final = final_scores(curves, config.final_evaluations)
    early = {k: y[:, : max(1, y.shape[1] // 3)].mean(1) for k, (_, y) in curves.items()}
    out = []
    for c in config.claims:
        values = final if c.window == "final" else early
        if c.a in values and c.b in values:
            m, h = difference(values[c.a], values[c.b])
            v = verdict(c.test, m - h, m + h)
            out.append(
                {
                    "claim": c.text,
                    "a": c.a,
                    "b": c.b,
                    "test": c.test,
                    "window": c.window,
                    "difference": m,
                    "interval": h,
                    "verdict": v,
                    "holds": v == "reproduced",
                }
            )
    return out


def budget_text(config: ExperimentConfig) -> str:
    """The agent steps per curve against the paper's, per group of rewards that share a
    budget (:meth:`rse.configs.ExperimentConfig.agent_steps_of`), e.g. "40,000 agent
    steps per curve, 1.3% of the paper's 3,000,000"."""
    from rse.configs import make_config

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
    claims: Sequence[dict[str, Any]],
    check: dict[str, Any] | None,
) -> str:
    """Markdown, every number from the store: the budget against the paper's, whether
    the hand-designed baseline learned the task at it (``config.learned_level``), where
    it did not and the config has a control (``config.control``) whether the control did,
    and each claim's verdict with its difference, with a warning where a reward in it failed
    its reward check (then a failure is the reward's, not the agent's)."""
    from rse.experiments import bootstrap_interval

    lines = [f"- **Budget**: {budget_text(config)}; {len(seeds)} seeds."]
    labels = {v.name: v.label for v in config.variants}
    key = config.learned_on
    unit = "normalized score" if key == "score" else key
    curves = load_curves(config, store, seeds, key)

    def level(name: str) -> tuple[str, bool] | None:
        """``name``'s final value with its interval, and whether it clears the level."""
        if name not in curves:
            return None
        values = final_scores({name: curves[name]}, config.final_evaluations)[name]
        low, high = bootstrap_interval(values)
        text = (
            f"{labels[name]} ends at {values.mean():.2f} [{low:.2f}, {high:.2f}] ({unit}, "
            "95% bootstrap interval over seeds)"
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
    failed = set()
    if check is not None:
        failed = {name for name, cells in check["rewards"].items() if not cells["expert_first"]}
    for c in claims:
        note = ""
        bad = [labels[x] for x in (c["a"], c["b"]) if x in failed]
        if bad:
            note = (
                f" The reward check found {', '.join(bad)} not clearly paying the held-out "
                f"expert more than random play and {config.still_label} (their intervals "
                "overlap or are above it): this is the reward's result, not the agent's."
            )
        if c["verdict"] == "inconclusive":
            if c["window"] == "final":
                note += _difference_trend_sentence(scores, c["a"], c["b"])
            decided = seeds_to_decide(c["test"], c["difference"], c["interval"], len(seeds))
            if len(seeds) < 2 or c["interval"] <= 0:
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
        lines.append(
            f"- {c['claim']}: **{c['verdict']}** ({c['window']} scores, A − B = "
            f"{c['difference']:+.2f} ± {c['interval']:.2f}).{note}"
        )
    tested = {c["claim"] for c in claims}
    for claim in config.claims:
        if claim.text not in tested:
            lines.append(f"- {claim.text}: pending ({_runs_done(claim, store, seeds)}).")
    return "\n".join(lines) + "\n"


def _runs_done(claim: Claim, store: ResultsStore, seeds: Sequence[int]) -> str:
    """How many of the runs a claim compares (both rewards, every seed) are stored."""
    names = [run_key(v, s) for v in (claim.a, claim.b) for s in seeds]
    return f"{sum(map(store.is_done, names))} of {len(names)} runs done"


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
    from rse.plots import mean_interval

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


def seeds_to_decide(
    test: str,
    difference: float,
    half_width: float,
    n: int,
    margin: float = NEAR,
    most: int = 200,
) -> tuple[int, str] | None:
    """The fewest seeds whose 95% t-interval of a paired difference would let
    :func:`verdict` decide the claim, and the verdict it would reach ("not reproduced"
    as well as "reproduced" or "contradicted"), were the mean ``difference`` and the
    seeds' spread (from the ``half_width`` of the interval over ``n`` seeds) to stay as
    measured; ``None`` beyond ``most`` seeds (a mean at a boundary of the claim) or with
    no spread to go on."""
    from scipy import stats

    verdict(test, difference, difference, margin)  # an unknown test fails here
    if n < 2 or half_width <= 0:
        return None
    sd = half_width * np.sqrt(n) / stats.t.ppf(0.975, n - 1)
    for k in range(max(n, 2), most + 1):
        half = stats.t.ppf(0.975, k - 1) * sd / np.sqrt(k)
        v = verdict(test, difference - half, difference + half, margin)
        if v != "inconclusive":
            return k, v
    return None


SCOREBOARD_HEADER = (
    "| the paper's claim (§, figure) | the paper's text on A and B | ours: A − B (95% interval) "
    "| seeds | budget (share of the `paper` profile's) | verdict |\n|---|---|---|---|---|---|"
)


def scoreboard_rows(config: ExperimentConfig, store: ResultsStore, seeds: Sequence[int]) -> str:
    """Markdown rows of the scoreboard for one experiment: each claim of
    ``config.claims``, tested on the store's runs of ``seeds`` (:func:`check_claims`), or
    how many of its runs are still missing."""
    from rse.configs import make_config

    paper_config = make_config(config.experiment, "paper")
    tested = {c["claim"]: c for c in check_claims(config, load_curves(config, store, seeds))}
    _, paper = paper_reference(config)
    rows = []
    for claim in config.claims:
        c = tested.get(claim.text)
        if c is None:
            ours, verdict = f"pending: {_runs_done(claim, store, seeds)}", "—"
        else:
            low, high = c["difference"] - c["interval"], c["difference"] + c["interval"]
            ours = f"{c['difference']:+.2f} ({low:+.2f}, {high:+.2f}), {c['window']}"
            verdict = f"**{c['verdict']}**"
        says = " · ".join(
            f"{x}: {paper[name].says if name in paper else '—'}"
            for x, name in (("A", claim.a), ("B", claim.b))
        )
        share = config.agent_steps_of(claim.a) / paper_config.agent_steps_of(claim.a)
        of_guess = "" if paper_config.paper_gives_budget else " of our guess"
        rows.append(
            f"| {claim.text} (§{config.section}, {config.paper_figure}) | {says} | {ours} | "
            f"{len(seeds)} | {share:.1%}{of_guess} | {verdict} |"
        )
    return "\n".join(rows)


def scoreboard(results: Path, profile: str = "default") -> str:
    """The book's scoreboard: :func:`scoreboard_rows` of every registered experiment
    at its book seeds, in the paper's order."""
    from rse import experiments as ex
    from rse.configs import CONFIGS, make_config

    rows = [SCOREBOARD_HEADER]
    for name in sorted(CONFIGS, key=lambda n: CONFIGS[n].section):
        config = make_config(name, profile)
        store = ex.store_for(config, profile, results)
        rows.append(scoreboard_rows(config, store, range(config.book_seeds)))
    return "\n".join(rows) + "\n"


# -- tables for the book ----------------------------------------------------------------


def config_table(config: ExperimentConfig) -> str:
    """A markdown table of every field, its value and its source."""
    rows = ["| field | value | source |", "|---|---|---|"]
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if dataclasses.is_dataclass(value):  # DDPGSettings, DQNSettings
            value = ", ".join(f"{k}={v}" for k, v in dataclasses.asdict(value).items())
        rows.append(f"| `{f.name}` | {value} | {f.metadata.get('source', '')} |")
    return "\n".join(rows)


def profile_difference_table(config: ExperimentConfig, profile: str, against: str = "paper") -> str:
    """Markdown: every field (and field of a nested settings dataclass) where the
    config of ``profile`` differs from that of ``against``, both values and the field's
    source; a page states its scale deviations with it, not with typed numbers."""
    from rse.configs import make_config

    def fmt(v: Any) -> str:
        return f"{v:,}" if isinstance(v, int | float) and not isinstance(v, bool) else str(v)

    other = make_config(config.experiment, against)
    rows = [
        f"| field | `{profile}` | `{against}` | source |",
        "|---|---|---|---|",
    ]
    for f in dataclasses.fields(config):
        mine, theirs = getattr(config, f.name), getattr(other, f.name)
        source = f.metadata.get("source", "")
        if dataclasses.is_dataclass(mine):
            for sub in dataclasses.fields(mine):
                a, b = getattr(mine, sub.name), getattr(theirs, sub.name)
                if a != b:
                    rows.append(f"| `{f.name}.{sub.name}` | {fmt(a)} | {fmt(b)} | {source} |")
        elif mine != theirs:
            rows.append(f"| `{f.name}` | {fmt(mine)} | {fmt(theirs)} | {source} |")
    if len(rows) == 2:
        return f"The `{profile}` profile has the `{against}` profile's values.\n"
    return "\n".join(rows) + "\n"


def score_table(
    final: dict[str, np.ndarray],
    measure: dict[str, np.ndarray],
    labels: dict[str, str],
    measure_name: str = "distance",
) -> str:
    """Markdown: variant, final score mean ± 95% interval, the final measure (distance,
    pipes, …), per-seed scores."""
    from rse.plots import mean_interval

    rows = [
        f"| reward | final score | final {measure_name} | per seed |",
        "|---|---|---|---|",
    ]
    for k, v in final.items():
        m, h = mean_interval(v[:, None])
        seeds = ", ".join(f"{x:.2f}" for x in v)
        rows.append(
            f"| {labels[k]} | {m[0]:.3f} ± {h[0]:.3f} | {measure[k].mean():.4g} | {seeds} |"
        )
    return "\n".join(rows)


def claims_table(claims: list[dict[str, Any]]) -> str:
    """Markdown: each claim, its window, A − B with its 95% interval, the verdict."""
    if not claims:
        return "*No claim has all its runs in the store yet (the scoreboard rows count them).*"
    rows = ["| claim of the paper | scores | A − B | verdict |", "|---|---|---|---|"]
    for c in claims:
        v = c["verdict"] if c["verdict"] == "reproduced" else f"**{c['verdict']}**"
        rows.append(
            f"| {c['claim']} | {c['window']} | {c['difference']:+.3f} ± {c['interval']:.3f} | {v} |"
        )
    return "\n".join(rows)


def wall_time_table(config: ExperimentConfig, store: ResultsStore, seeds: Sequence[int]) -> str:
    """Markdown: wall time of each step of the pipeline, from the runs' provenance: a
    run's own, or its share of its batch's (the batch's wall time over the runs trained
    in it), so the total counts each second of a batch once. (A run's process may use
    more than one core: Mario's environments step in subprocesses.)"""
    groups = {
        "expert": [EXPERT],
        "demonstrations": [DEMOS],
        "state models": [model_key(m.name) for m in config.state_models],
        **{f"agents: {v.name}": [run_key(v.name, s) for s in seeds] for v in config.variants},
    }
    rows = [
        "| step | runs done | wall time (s; a batch's shared among its runs) |",
        "|---|---|---|",
    ]
    total = 0.0
    for title, names in groups.items():
        status = store.status(names)
        t = sum(r.wall_share_s for r in status)
        total += t
        done = sum(r.state == "done" for r in status)
        rows.append(f"| {title} | {done}/{len(names)} | {t:,.0f} |")
    rows.append(f"| **total** | | **{total:,.0f}** |")
    return "\n".join(rows)


# -- the parts of a page every experiment shares ----------------------------------------


def loss_figure(config: ExperimentConfig, store: ResultsStore):
    """Training loss per epoch of every state model."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3))
    for spec in config.state_models:
        ax.plot(store.result(model_key(spec.name))["losses"], label=spec.name)
    ax.set(xlabel="epoch", ylabel="training loss (squared error)", yscale="log")
    ax.legend(fontsize=8)
    return fig


def paper_reference(
    config: ExperimentConfig, path: Path = PAPER_REFERENCE
) -> tuple[str, dict[str, PaperSays]]:
    """The paper's figure for ``config`` and what its text says of each curve
    (``rse/paper_reference.toml``; no value there is read off a plot): ``(figure,
    variant name → PaperSays)``. Raises :class:`RseInputError` naming the file for an
    experiment it lacks, a curve the config does not have, or a malformed entry."""
    import tomllib

    from rse.errors import RseInputError

    try:
        table = tomllib.loads(path.read_text())[config.experiment]
    except (OSError, tomllib.TOMLDecodeError, KeyError) as e:
        raise RseInputError(f"{path}: no entry for {config.experiment!r} ({e})") from None
    figure = table.pop("figure", None)
    if figure != config.paper_figure:
        raise RseInputError(
            f"{path}: [{config.experiment}] figure = {figure!r}, the config's is "
            f"{config.paper_figure!r}"
        )
    known = {v.name for v in config.variants}
    fields = {f.name for f in dataclasses.fields(PaperSays)}
    out = {}
    for name, entry in table.items():
        if name not in known:
            raise RseInputError(
                f"{path}: [{config.experiment}] names {name!r}, not a curve of the config "
                f"(curves: {', '.join(sorted(known))})"
            )
        if (
            not isinstance(entry, dict)
            or set(entry) - fields
            or not {"says", "source"} <= set(entry)
        ):
            raise RseInputError(
                f"{path}: [{config.experiment}.{name}] needs says and source, and only "
                f"{', '.join(sorted(fields))}"
            )
        out[name] = PaperSays(**entry)
    return figure, out


def reference_levels(
    config: ExperimentConfig, store: ResultsStore, key: str
) -> list[tuple[float, str]]:
    """The levels a figure of ``key`` is read against: a random policy's and the
    expert's (0 and 1 of the normalized score, or their measure from the stored expert)."""
    if key == "score":
        return [(0.0, "random policy"), (1.0, "expert")]
    expert = store.result(EXPERT) if store.is_done(EXPERT) else {}
    names = {f"random_{key}": "random policy", f"expert_{key}": "expert"}
    return [(float(expert[k]), label) for k, label in names.items() if k in expert]


def _colours(config: ExperimentConfig) -> dict[str, str]:
    """One colour per curve of the config, the same on every figure of a page."""
    import matplotlib.pyplot as plt

    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    return {v.name: cycle[i % len(cycle)] for i, v in enumerate(config.variants)}


def _draw_levels(ax, levels: list[tuple[float, str]]) -> None:
    import matplotlib.transforms as mtransforms

    across = mtransforms.blended_transform_factory(ax.transAxes, ax.transData)
    for value, label in levels:
        ax.axhline(value, color="0.5", lw=0.8, ls=":", zorder=0)
        ax.text(0.01, value, label, transform=across, fontsize=6, color="0.4", va="bottom")


def score_figure(
    config: ExperimentConfig,
    store: ResultsStore,
    curves: dict[str, tuple[np.ndarray, np.ndarray]],
    profile: str,
    seeds: Sequence[int],
    commit: str,
    title: str,
    ylabel: str = "normalized score",
    key: str = "score",
):
    """The paper's score figure as small multiples: one panel per estimated reward of
    ``curves`` (normalized scores, or the raw measure ``key``), every panel with the
    hand-designed rewards, BC and model-free baselines dashed behind it, sharing axes;
    each seed thin, the mean, a 95% bootstrap band over seeds; dotted lines at the
    random policy's and the expert's level; where the paper's text gives a number for a
    curve (``rse/paper_reference.toml``) it is drawn as a grey bar at its step count, or
    at the axis' right end when that is beyond it.
    Ablations are left out."""
    import matplotlib.pyplot as plt

    from rse.plots import plot_curves, provenance_caption

    labels = {v.name: v.label for v in config.variants}
    shown = [k for k in curves if not _variant(config, k).ablation]
    estimated = [k for k in shown if _variant(config, k).model is not None]
    behind = [k for k in shown if k not in estimated]
    panels = estimated or [None]
    cols = 2 if len(panels) == 4 else min(3, len(panels))
    rows = -(-len(panels) // cols)
    fig, axes = plt.subplots(
        rows,
        cols,
        figsize=(3.5 * cols + 0.4, 2.7 * rows + 0.9),
        sharex=True,
        sharey=True,
        squeeze=False,
    )
    colours = {labels[k]: c for k, c in _colours(config).items()}
    _, says = paper_reference(config)
    levels = reference_levels(config, store, key)
    edge = max((curves[k][0][-1] for k in shown), default=0)  # the shared x-axis' end
    for ax, main in zip(axes.flat, panels):
        drawn = behind + ([main] if main else [])
        plot_curves(
            ax,
            {labels[k]: curves[k] for k in drawn},
            styles={labels[k]: "--" for k in behind},
            colors=colours,
            seed_lines=[labels[main]] if main else None,
        )
        _draw_levels(ax, levels)
        for name in drawn:
            s = says.get(name)
            if s is not None and s.value_low is not None and s.unit == key:
                at = s.at_steps if config.curve_x == "timesteps" else None  # else episodes
                x = edge if at is None else min(edge, at)
                ax.errorbar(
                    [x],
                    [(s.value_low + s.value_high) / 2],
                    yerr=[[(s.value_high - s.value_low) / 2]],
                    fmt="s",
                    color="0.45",
                    ms=4,
                    capsize=3,
                    label=(
                        "paper"
                        + (f", {s.at_steps:,} steps" if s.at_steps is not None else "")
                        + (" (at the axis' end)" if x == edge and at != edge else "")
                    ),
                )
        ax.set_title(labels[main] if main else "no estimated reward finished yet", fontsize=9)
    xlabel = "training episode" if config.curve_x == "episode" else "agent steps"
    for i, ax in enumerate(axes.flat):
        if i >= len(panels):
            ax.axis("off")
        elif i + cols >= len(panels):  # nothing below it: it carries the x-axis
            ax.set_xlabel(xlabel)
            ax.xaxis.set_tick_params(labelbottom=True)
    for ax in axes[:, 0]:
        ax.set_ylabel(ylabel)
    handles = {}
    for ax in axes.flat:
        for h, label in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(label, h)
    fig.tight_layout()
    fig.legend(
        handles.values(),
        handles.keys(),
        fontsize=8,
        loc="lower center",
        ncol=4,
        bbox_to_anchor=(0.5, 1.0),
        frameon=False,
        title=title,
    )
    provenance_caption(
        fig,
        profile,
        len(seeds),
        store.commits([run_key(v.name, s) for v in config.variants for s in seeds]),
        commit,
    )
    return fig


def forest_figure(
    config: ExperimentConfig,
    store: ResultsStore,
    curves: dict[str, tuple[np.ndarray, np.ndarray]],
    profile: str,
    seeds: Sequence[int],
    commit: str,
    key: str = "score",
    xlabel: str = "final normalized score",
):
    """Final scores, one row per curve of ``curves`` (ablations last): each seed, the
    mean and its 95% bootstrap interval over seeds, dotted lines at the random policy's
    and the expert's level, and at the right what the paper's text says of the curve
    (``rse/paper_reference.toml``), grey."""
    import matplotlib.pyplot as plt
    import matplotlib.transforms as mtransforms

    from rse.experiments import bootstrap_interval
    from rse.plots import provenance_caption

    names = sorted(curves, key=lambda k: _variant(config, k).ablation)
    final = final_scores({k: curves[k] for k in names}, config.final_evaluations)
    figure, says = paper_reference(config)
    colours = _colours(config)
    fig, ax = plt.subplots(figsize=(9, 0.5 * max(len(names), 1) + 1.4))
    fig.subplots_adjust(left=0.25, right=0.66)  # the paper's words sit right of the axes
    for i, name in enumerate(names):
        values = final[name]
        low, high = bootstrap_interval(values)
        c = colours[name]
        ax.plot(values, np.full(len(values), i), "o", color=c, ms=3, alpha=0.45)
        ax.plot([low, high], [i, i], "-", color=c, lw=2.5, solid_capstyle="butt")
        ax.plot([values.mean()], [i], "|", color="k", ms=12, mew=2)
    for value, label in reference_levels(config, store, key):
        ax.axvline(value, color="0.5", lw=0.8, ls=":", zorder=0)
        ax.text(
            value,
            0.0,
            f" {label}",
            transform=mtransforms.blended_transform_factory(ax.transData, ax.transAxes),
            fontsize=7,
            color="0.4",
            va="bottom",
        )
    right = mtransforms.blended_transform_factory(ax.transAxes, ax.transData)
    for i, name in enumerate(names):
        s = says.get(name)
        text = (
            f"paper: {s.says}"
            if s
            else ("ablation (not in the paper)" if _variant(config, name).ablation else "")
        )
        ax.text(
            1.03,
            i,
            textwrap.fill(text, 38),
            transform=right,
            fontsize=8,
            color="0.35",
            va="center",
        )
    labels = {v.name: v.label for v in config.variants}
    ax.set_yticks(range(len(names)), [labels[k] for k in names], fontsize=8)
    ax.set_ylim(max(len(names), 1) - 0.5, -0.5)
    if not names:
        ax.text(0.5, 0.5, "no reward has all its runs yet", ha="center", transform=ax.transAxes)
    ax.set_xlabel(
        f"{xlabel} (mean of the last {config.final_evaluations} evaluations per seed; "
        "dots: seeds, bar: 95% bootstrap interval, tick: mean)",
        fontsize=8,
    )
    ax.set_title(f"Final scores and what the paper says of {figure}", fontsize=10)
    provenance_caption(
        fig,
        profile,
        len(seeds),
        store.commits([run_key(k, s) for k in names for s in seeds]),
        commit,
    )
    fig.rse_caption += (
        " Grey, right: what the paper's text says of each curve of its figure, with its "
        "source in `rse/paper_reference.toml`; our copy of the paper has no figure "
        "images, so these are words, not values read off its plots."
    )
    return fig


def _variant(config: ExperimentConfig, name: str) -> RewardVariant:
    return next(v for v in config.variants if v.name == name)


def headline(
    config: ExperimentConfig,
    store: ResultsStore,
    profile: str,
    seeds: Sequence[int],
    commit: str,
    curves: dict[str, tuple[np.ndarray, np.ndarray]],
) -> dict[str, Any]:
    """The page's headline numbers, for the JSON that tests read."""
    expert = store.result(EXPERT)
    final = final_scores(curves, config.final_evaluations)
    m = config.measure
    measure = final_scores(load_curves(config, store, seeds, m), config.final_evaluations)
    return {
        "experiment": config.experiment,
        "profile": profile,
        "seeds": len(seeds),
        "commit": commit,
        "run_commits": store.commits([run_key(v.name, s) for v in config.variants for s in seeds]),
        "config_hash": config.hash(),
        f"expert_{m}": expert[f"expert_{m}"],
        f"random_{m}": expert[f"random_{m}"],
        "final_score": {
            k: {"mean": float(v.mean()), "per_seed": v.tolist()} for k, v in final.items()
        },
        f"final_{m}": {k: float(v.mean()) for k, v in measure.items()},
        "claims": check_claims(config, curves),
    }


def stored_reward_check_table(config: ExperimentConfig, check: dict[str, Any]) -> str:
    """Markdown of the stored reward check (:func:`ensure_reward_check`): per estimated
    reward, the mean per-step reward [95% interval] on each policy's episodes, and
    whether the held-out expert comes first; where it does not, the row says that an
    agent's failure on that reward is the reward's."""
    seeds = check["seeds"]
    n = {k: len(v) for k, v in seeds.items()}
    rows = [
        f"| reward | held-out expert ({n['expert']} episodes) | its moving phase | "
        f"random policy ({n['random']}) | {config.still_label} ({n['still']}) | expert first? |",
        "|---|---|---|---|---|---|",
    ]
    for v in config.variants:
        cells = check["rewards"].get(v.name)
        if cells is None:
            continue

        def fmt(c: dict[str, Any]) -> str:
            return f"{c['mean']:.3g} [{c['low']:.3g}, {c['high']:.3g}]"

        first = "yes" if cells["expert_first"] else "**no**: a failure here is the reward's"
        row = [fmt(cells[k]) for k in ("expert", "expert_moving", "random", "still")]
        rows.append(f"| {v.label} | " + " | ".join(row) + f" | {first} |")
    return "\n".join(rows)


def episode_table(config: ExperimentConfig, store: ResultsStore, seeds: Sequence[int]) -> str:
    """Markdown, for runs whose curves are their training episodes: over the last third
    of each variant's training episodes (all seeds), the mean measure, the share of
    episodes whose measure stayed at most ``config.stuck_below`` (Mario: never past
    x = 100) and the mean episode length."""
    rows = [
        f"| reward | episodes | mean {config.measure} | share ≤ {config.stuck_below} "
        "| mean length (steps) |",
        "|---|---|---|---|---|",
    ]
    for v in config.variants:
        names = [run_key(v.name, s) for s in seeds]
        done = sum(map(store.is_done, names))
        if done < len(names):
            rows.append(f"| {v.label} | pending: {done} of {len(names)} runs done | | | |")
            continue
        values, lengths = [], []
        for r in map(store.result, names):
            late = np.asarray(r["episode_timesteps"]) > config.agent_steps_of(v.name) * 2 / 3
            values += list(np.asarray(r["episode_values"])[late])
            lengths += list(np.asarray(r["episode_lengths"])[late])
        values = np.array(values)
        rows.append(
            f"| {v.label} | {len(values)} | {values.mean():.0f} | "
            f"{np.mean(values <= config.stuck_below):.0%} | {np.mean(lengths):.0f} |"
        )
    return "\n".join(rows)


#: a count of what a profile sets (its budgets and training sizes), as prose states it
_BUDGET_NUMBER = (
    r"(?<![×\d,.])\b\d[\d,.]*\s*[kM]?\s+(?:agent\s+|training\s+|evaluation\s+)?"
    r"(?:epochs?|episodes?|steps|frames|seeds|transitions|games|core-hours)\b"
    r"|\bbatch(?:\s+size)?\s+(?:of\s+)?\d+"
)
#: words that say a clause reports the paper's (or a cited work's) number, not ours
_CITED = re.compile(r"paper|§|Lau|Pathak|footnote|eq\.|Fig\.|Lillicrap|Mnih|human", re.I)


def untied_numbers(markdown: str) -> list[str]:
    """The clauses of ``markdown`` (a page's prose) that state a budget or training size
    (``50 episodes``, ``batch 256``, ``3 seeds``) typed by hand: not in code (backticks),
    not a glued value, and not attributed to the paper or a cited work in the same
    clause. A page states its own such numbers from the config (the config and scale
    tables, ``page.findings()``), so prose and tables cannot disagree."""
    text = re.sub(r"`[^`]*`", "", markdown)
    text = re.sub(r"\{glue:[a-z]*\}", "", text)
    out = []
    for clause in re.split(r"[.;]\s|[()]", text.replace("\n", " ")):
        if re.search(_BUDGET_NUMBER, clause) and not _CITED.search(clause):
            out.append(clause.strip())
    return out


def page_notebooks(notebooks: Path) -> dict[Path, str]:
    """Every page ``notebooks/NN_*.py`` and the experiment it opens (its one
    ``Page.open("…")``); a page that opens none or several is an error."""
    import re

    out = {}
    for path in sorted(notebooks.glob("[0-9][0-9]_*.py")):
        opened = re.findall(r'Page\.open\(\s*"([a-z_0-9]+)"', path.read_text())
        if len(opened) != 1:
            raise ValueError(f"{path}: opens {opened}; a page opens one experiment")
        out[path] = opened[0]
    return out


def rerun_commands(
    experiment: str,
    profile: str = "paper",
    seeds: int | Sequence[int] | None = None,
    jobs: int = 2,
    notebooks: Path | None = None,
) -> str:
    """The shell commands, from the repository root, that train ``experiment``'s runs
    at ``profile`` (and ``seeds``: a count, a list, or ``None`` for the book's) and draw
    its page from them with papermill, into ``/tmp``: a page shows them as written.
    ``notebooks``: the pages' folder (default: the repository's ``notebooks/``, found
    from this package's location, whatever the working directory)."""
    notebooks = notebooks or Path(__file__).resolve().parent.parent / "notebooks"
    page = next(p for p, e in page_notebooks(notebooks).items() if e == experiment)
    if seeds is None:
        seed_arg, seed_param = "", ""
    else:
        text = str(seeds) if isinstance(seeds, int) else ",".join(map(str, seeds))
        if not isinstance(seeds, int) and len(seeds) == 1:
            text += ","  # "3" alone would be the count (rse.configs.seed_list)
        seed_arg, seed_param = f" --seeds {text}", f' -p seeds "{text}"'
    out = f"/tmp/{page.stem}-{profile}"
    return (
        "export SDL_VIDEODRIVER=dummy PYTHONHASHSEED=0   # headless; hashing as `make book`\n"
        f"python -m rse run {experiment} --profile {profile}{seed_arg} --jobs {jobs}\n"
        f"papermill -k python3 --cwd . notebooks/{page.stem}.ipynb {out}.ipynb \\\n"
        f"    -p profile {profile}{seed_param} -p figures_dir {out}-figures\n"
    )


#: the agent each settings type trains, as the book names it
AGENT_NAMES = {"DDPGSettings": "DDPG", "DQNSettings": "DQN", "A2CSettings": "A2C (the paper: A3C)"}


def experiments_table(notebooks: Path) -> str:
    """Markdown: one row per registered experiment (``rse.configs.CONFIGS``): its
    section, title, state models, agent and page (the notebook in ``notebooks`` that
    opens it), for the book's introduction."""
    from rse.configs import CONFIGS, make_config

    pages = {experiment: path.stem for path, experiment in page_notebooks(notebooks).items()}
    rows = ["| § | experiment | state models | agent | page |", "|---|---|---|---|---|"]
    for name, cls in sorted(CONFIGS.items(), key=lambda kv: kv[1].section):
        kinds = ", ".join(dict.fromkeys(m.kind.upper().replace("_", "-") for m in cls.state_models))
        agent = AGENT_NAMES[type(make_config(name, "smoke").agent_settings).__name__]
        page = f"{{doc}}`_executed/{pages[name]}`" if name in pages else "(no page)"
        rows.append(f"| {cls.section} | {cls.title} | {kinds} | {agent} | {page} |")
    return "\n".join(rows) + "\n"


def page_figures_missing(source: Path, executed: Path) -> str | None:
    """Whether an executed page shows at least one image per figure its source saves
    (``page.save(fig, "….png")``): ``None`` if it does, else the reason. ``make book``
    fails on a page that does not (a matplotlib backend without inline output, e.g.
    ``MPLBACKEND=Agg`` in the environment, used to build pages with no figure)."""
    import json
    import re

    saved = len(re.findall(r"page\.save\(", source.read_text()))
    cells = json.loads(executed.read_text())["cells"]
    shown = sum("image/png" in o.get("data", {}) for c in cells for o in c.get("outputs", []))
    if shown < saved:
        return f"{executed}: shows {shown} figures, its source {source.name} saves {saved}"
    return None


def hide_injected_parameters(executed: Path) -> None:
    """Collapse the parameters cell papermill injects into an executed page (tag
    ``hide-input``, one click opens it), as the page's own code cells are: the page's
    first output already says the profile, seeds, store and commit."""
    import json

    nb = json.loads(executed.read_text())
    for cell in nb["cells"]:
        tags = cell.get("metadata", {}).get("tags", [])
        if "injected-parameters" in tags and "hide-input" not in tags:
            cell["metadata"]["tags"] = [*tags, "hide-input"]
    executed.write_text(json.dumps(nb, indent=1, ensure_ascii=False) + "\n")


def measured_rate(store, variant: str = "*") -> tuple[float, int] | None:
    """Agent steps per core-second of a store's finished agent runs (of one reward, or
    of all: ``"*"``), from their provenance (a batch's wall time is shared by its runs),
    and how many runs it rests on; ``None`` without any. Behaviour cloning has no agent
    steps and is left out."""
    import json

    from rse.store import PROVENANCE_FILE

    steps = seconds = 0.0
    runs = 0
    for result_file in store.dir.glob(f"{variant}/seed-*/result.json"):
        result = json.loads(result_file.read_text())
        if not result.get("timesteps") or result["timesteps"][-1] == 0:
            continue
        if "behaviour cloning" in str(result.get("learner", "")):
            continue
        prov = json.loads((result_file.parent / PROVENANCE_FILE).read_text())
        steps += result["timesteps"][-1]
        seconds += prov["wall_time_s"] / result.get("batch", 1)
        runs += 1
    return (steps / seconds, runs) if runs else None


def profile_costs(results: Path, profiles: Sequence[str] = ("smoke", "default", "paper")) -> str:
    """Markdown: per experiment and profile, the agent steps of its figure (every RL
    curve at the book's seeds), the core-hours they take at the rate measured on the
    committed ``default`` runs (:func:`measured_rate`: each reward's where its runs
    are measured, else the store's over all rewards), the hours on 32 cores (the
    core-hours over the cores the runs can use: one run per core, at most one per run),
    one task's memory
    (:func:`rse.experiments.task_memory_bytes`, the largest batch of the local pool
    of two processes), and the disk its results store takes where one is in
    ``results`` (measured; "no store" otherwise). The expert's and the models' training
    is not counted in the hours."""
    from rse import experiments as ex
    from rse.configs import CONFIGS, make_config

    rows = [
        "| experiment | profile | RL runs | agent steps | at (steps/s per core, runs measured) "
        "| core-hours | hours on 32 cores | memory of a task | disk of its store |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name in sorted(CONFIGS, key=lambda n: CONFIGS[n].section):
        default_store = ex.store_for(make_config(name, "default"), "default", results)
        measured = measured_rate(default_store)
        for profile in profiles:
            config = make_config(name, profile)
            rl = [v for v in config.variants if not v.behaviour_cloning]
            steps = config.book_seeds * sum(config.agent_steps_of(v.name) for v in rl)
            runs = [(v, s) for s in range(config.book_seeds) for v in rl]
            planned = ex.plan_tasks(config, runs, 2, lambda _: None)
            batch = max((len(t) for t, _ in planned), default=1)
            try:
                memory = f"{ex.task_memory_bytes(config, runs[:batch]) / 2**30:.1f} GiB"
            except Exception as e:  # an env this machine cannot make (Mario without its ROM)
                memory = f"unknown ({type(e).__name__})"
            if measured is None:
                rate, hours, wall = "not measured", "—", "—"
            else:
                rate = f"{measured[0]:.0f} ({measured[1]})"
                core_seconds = 0.0
                for v in rl:
                    own = measured_rate(default_store, v.name) or measured
                    core_seconds += config.book_seeds * config.agent_steps_of(v.name) / own[0]
                core_hours = core_seconds / 3600
                hours = f"{core_hours:.1f}"
                wall = f"{core_hours / min(32, len(runs)):.1f}"  # one run or batch per core
            store = ex.store_for(config, profile, results).dir
            disk = (
                f"{sum(f.stat().st_size for f in store.rglob('*') if f.is_file()) / 2**20:.1f} MiB"
                if store.is_dir()
                else "no store"
            )
            rows.append(
                f"| {name} | {profile} | {len(runs)} | {steps:,} | {rate} | {hours} | {wall} "
                f"| {memory} | {disk} |"
            )
    return "\n".join(rows) + "\n"
