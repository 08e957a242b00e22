"""The paper's claims tested on the store: curves, final scores, paired differences,
and the verdict of each by the written rule (the book's rerun page, ``book/rerunning.md``)."""

from __future__ import annotations

import dataclasses
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from rse.configs import Claim, ExperimentConfig
from rse.errors import RseInputError
from rse.report.records import FAILS_CHECK, VERDICTS, ClaimResult  # noqa: F401 (read from here)
from rse.reward_check_rule import CHECK_MARGIN, RewardCheck, psi_range
from rse.stats import mean_interval, probability_of_improvement, seed_interval
from rse.store import ResultsStore
from rse.store_layout import EXPERT, ScoreReferences, run_key

#: Two normalized scores within this of each other count as "near" where no experiment's
#: margin is given (:func:`verdict`'s default): ``ExperimentConfig.near_margin``'s default,
#: the one definition (each experiment may set its own, which the claims, the findings,
#: the plan and the pages read).
NEAR = ExperimentConfig.near_margin
#: "stays": the share of late episodes at the start the claim needs to exceed
MOST = 0.5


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


def paper_reference(
    config: ExperimentConfig, path: Path = PAPER_REFERENCE
) -> tuple[str, dict[str, PaperSays]]:
    """The paper's figure for ``config`` and what its text says of each curve
    (``rse/report/paper_reference.toml``; no value there is read off a plot): ``(figure,
    variant name → PaperSays)``. Raises :class:`RseInputError` naming the file for an
    experiment it lacks, a curve the config does not have, or a malformed entry."""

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

    mean, half = mean_interval((np.asarray(a) - np.asarray(b))[:, None])
    return float(mean[0]), float(half[0])


#: what a claim row shows that the store cannot test at all (its ``Claim.why``)
UNTESTED = "not tested"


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
    - "stays" (the interval is of A's share of late episodes at the start, minus
      :data:`MOST`): **reproduced** if ``low > 0`` (most stay), **contradicted** if
      ``high < 0``, otherwise inconclusive.

    "not testable" is decided before, on the agents' own scores (:func:`untestable`).
    """
    if low > high:
        raise ValueError(f"interval [{low}, {high}] is empty")
    if test in ("above", "stays"):
        if low > 0:
            return "reproduced"
        if high < 0:
            return "contradicted"
        if test == "above" and high <= margin and low >= -margin:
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
    raise ValueError(f"unknown claim test {test!r}; known: above, near, at least, stays")


def untestable(
    config: ExperimentConfig,
    claim: Claim,
    window: dict[str, np.ndarray],
) -> str | None:
    """Why the agents of this budget cannot test ``claim``, or ``None`` where they can
    (the rule on the book's rerun page): a comparison needs agents that learned
    something.

    - "above": not testable only where A and B are both shown at a random policy's
      level: each one's ``window`` scores' 95% t-interval over seeds within
      ``config.near_margin`` of 0 (rule of 2026-12-25; before, wherever neither interval
      was above 0).
    - "near", "at least": the reference B reached its learned level in the claim's
      window: its ``window`` scores' interval at or above ``config.learned_level``
      (where that level is a normalized score; otherwise above a random policy's).
    - "stays": its own rule, in :func:`check_claims` (a control that would stay).

    ``window``: variant → ``(n_seeds,)`` scores in the claim's window.
    """
    margin = config.near_margin
    if claim.test == "above":
        bounds = {x: seed_interval(window[x]) for x in (claim.a, claim.b)}
        if all(-margin <= lo and hi <= margin for lo, hi in bounds.values()):
            (la, ha), (lb, hb) = bounds[claim.a], bounds[claim.b]
            return (
                f"A and B are both at a random policy's level in the {claim.window} scores "
                f"(intervals [{la:+.2f}, {ha:+.2f}] and [{lb:+.2f}, {hb:+.2f}], within "
                f"±{margin:g} of 0): no agent learned to compare"
            )
    elif claim.test in ("near", "at least"):
        level = config.learned_level if config.learned_on == "score" else 0.0
        low = seed_interval(window[claim.b])[0]
        if low < level:
            return (
                f"B's {claim.window} score does not clearly reach its learned level {level:g} "
                f"(interval lower end {low:.2f}): nothing to be near"
            )
    return None


#: final normalized scores below this, on both sides of a claim, are a floor: two
#: agents that learned little of the task (a caveat, not a verdict)
FLOOR = 0.2


def caveats(
    config: ExperimentConfig,
    claim: Claim,
    final: dict[str, np.ndarray],
    measure_final: dict[str, np.ndarray] | None = None,
) -> list[str]:
    """What decides how to read a tested claim's verdict, a few words each (the
    scoreboard's caveat column); ``final``: variant → ``(n_seeds,)`` final scores.

    - **expert below the baseline**: the baseline's final mean is above 1 (our expert's
      level), on a claim that involves the baseline: a reward that imitates the expert
      is capped below it.
    - **baseline not learned**: the baseline's final t-interval is below its learned
      level (on the normalized score, or on ``measure_final``, variant → ``(n_seeds,)``
      final values of the measure, where the level is in its units), on an "above"
      claim (a "near" or "at least" claim is then not testable, :func:`untestable`).
    - **floor**: A's and B's final means both below :data:`FLOOR`.
    """
    out = []
    base = final.get(config.baseline)
    involves = config.baseline in (claim.a, claim.b)
    if base is not None and config.learned_on == "score":
        if involves and base.mean() > 1:
            out.append(f"expert below the baseline ({config.baseline} at {base.mean():.2f})")
        base_level = base
    else:  # the level is in the measure's units (Flappy Bird's pipes)
        base_level = (measure_final or {}).get(config.baseline)
    if base_level is not None and claim.test == "above":
        low = seed_interval(base_level)[0]
        if low < config.learned_level:
            out.append(
                f"baseline not learned (final {config.learned_on}: the interval's lower end "
                f"{low:.2f} < {config.learned_level:g}, mean {base_level.mean():.2f})"
            )
    sides = [final[x].mean() for x in (claim.a, claim.b) if x in final]
    if claim.test != "stays" and len(sides) == 2 and max(sides) < FLOOR:
        out.append(f"floor: A and B below {FLOOR:g}")
    return out


def failing_rewards(config: ExperimentConfig, store: ResultsStore) -> dict[str, str]:
    """The estimated rewards of ``config.variants`` that fail their stored check
    (:func:`rse.reward_check_rule.check_passes`: the held-out expert's 95% interval
    above random play's and standing still's, and its mean ahead of both by
    :data:`~rse.reward_check_rule.CHECK_MARGIN` of ψ's range), each with the numbers
    that fail it: variant → a few words. A reward the check has not seen is left out."""
    from rse.store_layout import REWARD_CHECK, model_key

    if not store.is_done(REWARD_CHECK):
        return {}
    check = RewardCheck.from_json(store.result(REWARD_CHECK)).rewards
    out = {}
    for v in config.variants:
        if v.model is None or v.name not in check:
            continue
        row = check[v.name]
        offset = config.reward_offset(v, store.result(model_key(v.model)))
        if not row.passes(v.psi, offset):
            e, r, s = row.expert.mean, row.random.mean, row.still.mean
            need = CHECK_MARGIN * psi_range(v.psi, offset, r)
            out[v.name] = (
                f"{v.label}'s reward fails its check (per step: expert {e:.4g}, random "
                f"{r:.4g}, still {s:.4g}; the expert must lead both by {need:.2g}, with "
                "intervals apart)"
            )
    return out


def check_claims(
    config: ExperimentConfig,
    curves: dict[str, tuple[np.ndarray, np.ndarray]],
    stays: dict[str, np.ndarray] | None = None,
    claims: Sequence[Claim] | None = None,
    failing: dict[str, str] | None = None,
    measure_final: dict[str, np.ndarray] | None = None,
) -> list[ClaimResult]:
    """The paper's findings (``config.claims``, or ``claims``: tests of an ablation the
    scoreboard leaves out), each tested on normalized scores by :func:`verdict` on the
    95% t-interval of the paired (by seed) difference A − B, with
    ``config.near_margin``; "not testable" where :func:`untestable` gives a ``reason``.

    "final": the mean of each seed's last ``config.final_evaluations`` evaluations;
    "early": the mean of each seed's evaluations over the first third of training;
    "stays" claims read ``stays`` (variant → ``(n_seeds,)`` share of each seed's late
    training episodes at the start: :func:`late_stuck_shares`). Claims whose runs are
    missing, and "untested" ones, are left out. ``holds`` is ``verdict == "reproduced"``.

    ``failing`` (:func:`failing_rewards`): a row whose A or B is an estimated reward
    that fails its check gets no verdict but :data:`FAILS_CHECK`, its numbers as the
    reason, unless the claim is that this reward fails (``Claim.fails``): an agent that
    fails on such a reward fails on the reward, not as an agent.
    """
    failing = failing or {}
    final = final_scores(curves, config.final_evaluations)
    early = {k: y[:, : max(1, y.shape[1] // 3)].mean(1) for k, (_, y) in curves.items()}
    out = []
    for c in config.claims if claims is None else claims:
        if c.test == "untested":
            continue
        if c.test == "stays":
            if stays is None or c.a not in stays or (c.floor and c.floor not in stays):
                continue
            m, h = difference(stays[c.a], np.full_like(stays[c.a], MOST))
            reason, improvement, n = None, None, len(stays[c.a])
            empty = [x for x in (c.a, c.floor) if x and not np.isfinite(stays[x]).all()]
            if empty:  # a seed whose last third of training holds no whole episode
                reason = (
                    f"a seed of {' and '.join(empty)} has no training episode in the last "
                    "third of its budget: no share to read"
                )
            elif c.floor:  # a control that would stay: if even it does not, no floor to read
                fm, fh = difference(stays[c.floor], np.full_like(stays[c.floor], MOST))
                if fm - fh <= 0:
                    reason = (
                        f"not even the {c.floor} reward's agents stay (their share of late "
                        f"episodes at the start {stays[c.floor].mean():.2f}, interval of the "
                        f"share − {MOST:g}: [{fm - fh:+.2f}, {fm + fh:+.2f}]): an agent that "
                        "leaves the start says nothing of this reward"
                    )
        else:
            values = final if c.window == "final" else early
            if c.a not in values or c.b not in values:
                continue
            m, h = difference(values[c.a], values[c.b])
            reason = untestable(config, c, values)
            improvement = probability_of_improvement(values[c.a], values[c.b])
            n = len(values[c.a])
        v = "not testable" if reason else verdict(c.test, m - h, m + h, config.near_margin)
        broken = [failing[x] for x in (c.a, c.b) if x in failing and x not in c.fails]
        if broken:
            v, reason = FAILS_CHECK, "; ".join(broken)
        out.append(
            ClaimResult(
                claim=c.text,
                a=c.a,
                b=c.b,
                test=c.test,
                window=c.window,
                difference=m,
                interval=h,
                p_improvement=improvement,
                seeds=n,
                caveats=tuple(caveats(config, c, final, measure_final)),
                verdict=v,
                reason=reason,
                holds=v == "reproduced",
            )
        )
    return out


def late_episodes(
    config: ExperimentConfig, result: dict[str, Any], variant: str
) -> tuple[np.ndarray, np.ndarray]:
    """A run's training episodes in the last third of its budget (runs whose curves are
    their training episodes): ``(measures (n,), lengths (n,))``."""
    late = np.asarray(result["episode_timesteps"]) > config.agent_steps_of(variant) * 2 / 3
    return np.asarray(result["episode_values"])[late], np.asarray(result["episode_lengths"])[late]


def late_stuck_shares(
    config: ExperimentConfig, store: ResultsStore, seeds: Sequence[int]
) -> dict[str, np.ndarray]:
    """variant → ``(n_seeds,)``: each seed's share of late training episodes
    (:func:`late_episodes`) whose measure stayed at most ``config.stuck_below``, for the
    variants of "stays" claims and their floors (``Claim.floor``) whose runs are all done."""
    out = {}
    stays = [c for c in config.claims if c.test == "stays"]
    for name in {c.a for c in stays} | {c.floor for c in stays if c.floor}:
        names = [run_key(name, s) for s in seeds]
        if all(map(store.is_done, names)):
            values = [late_episodes(config, store.result(n), name)[0] for n in names]
            out[name] = np.array([np.mean(v <= config.stuck_below) for v in values])
    return out


def claims_on_store(
    config: ExperimentConfig,
    store: ResultsStore,
    seeds: Sequence[int],
    curves: dict[str, tuple[np.ndarray, np.ndarray]] | None = None,
) -> list[ClaimResult]:
    """:func:`check_claims` on the store's runs of ``seeds`` (``curves``: their score
    curves, where already loaded)."""
    if curves is None:
        curves = load_curves(config, store, seeds)
    stays = late_stuck_shares(config, store, seeds)
    measure = None
    if config.learned_on != "score":
        m = load_curves(config, store, seeds, config.learned_on)
        measure = final_scores(m, config.final_evaluations)
    return check_claims(
        config, curves, stays, failing=failing_rewards(config, store), measure_final=measure
    )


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


def _runs_done(claim: Claim, store: ResultsStore, seeds: Sequence[int]) -> str:
    """How many of the runs a claim compares (both rewards, every seed) are stored."""
    names = [run_key(v, s) for v in (claim.a, claim.b) if v for s in seeds]
    return f"{sum(map(store.is_done, names))} of {len(names)} runs done"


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
        **ScoreReferences.of(expert, m).as_result(),
        "final_score": {
            k: {"mean": float(v.mean()), "per_seed": v.tolist()} for k, v in final.items()
        },
        f"final_{m}": {k: float(v.mean()) for k, v in measure.items()},
        "claims": [c.to_json() for c in claims_on_store(config, store, seeds, curves)],
    }
