"""The markdown tables of a page: config and profiles, final scores, claims, wall
times, the stored reward check, episodes, and the scoreboard's rows."""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Sequence
from typing import Any

import numpy as np

from rse.configs import ExperimentConfig, make_config
from rse.models import TRAINING_LOSS_SAMPLE
from rse.report.claims import (
    MOST,
    UNTESTED,
    _runs_done,
    late_episodes,
    paper_reference,
)
from rse.report.plan import claims_as_planned
from rse.report.records import ClaimResult
from rse.reward_check_rule import CheckCell, RewardCheck
from rse.stats import mean_interval
from rse.store import ResultsStore
from rse.store_layout import DEMOS, EXPERT, model_key, run_key

SCOREBOARD_HEADER = (
    "| the paper's sentence, and our test of it | verdict | ours: A − B (95% interval) "
    "| caveats | the paper's text on A and B |\n|---|---|---|---|---|"
)


#: a verdict's mark, so that the badge reads without colour (grey print, colour-blind)
VERDICT_MARKS = {
    "reproduced": "✓",
    "not reproduced": "✗",
    "inconclusive": "?",
    "contradicted": "↯",
    "not testable": "∅",
    "reward fails its check": "⊘",
    "not tested": "–",
}


#: what a claim's text, a quote or the paper's words write in plain characters, typeset
_MATH = (
    (re.compile(r"τ\^\{?(\dk)\}?"), r"$\\tau^{\1}$"),  # τ^2k, the quotes' τ^{1k}
    (re.compile(r"\br_t\^\{env\}"), r"$r_t^{env}$"),  # the quotes' r_t^{env}
)
#: a quotation inside a quoted sentence: "GM with r_t^{env} "
_INNER_QUOTE = re.compile(r'"\s*([^"]*?)\s*"')
#: a reward's equation in our texts: (9)
_EQUATION = re.compile(r"\((\d{1,2})\)")


def typeset(text: str, equations: bool = True) -> str:
    """``text`` as the tables show it: ``τ^2k`` as math, and with ``equations`` (our
    texts; not the paper's quoted words) an equation ``(9)`` as ``(eq. 9)``. Only the
    display changes: a claim's text stays its key (plans, stores)."""
    for pattern, replacement in _MATH:
        text = pattern.sub(replacement, text)
    return _EQUATION.sub(r"(eq. \1)", text) if equations else text


def verdict_badge(verdict: str) -> str:
    """A verdict as the pages show it: a coloured badge (``book/_static/rse.css``) with
    its mark and word, the same on the scoreboard and on every page's claims table."""
    slug = verdict.replace(" ", "-")
    return f'<span class="verdict verdict-{slug}">{VERDICT_MARKS[verdict]} {verdict}</span>'


def scoreboard_rows(
    config: ExperimentConfig,
    store: ResultsStore,
    seeds: Sequence[int],
    plan: dict[str, Any] | None = None,
) -> str:
    """Markdown rows of the scoreboard for one experiment: a first row naming it (its
    section and figure), its seeds and its agents' budget as a share of the ``paper``
    profile's, then each claim of ``config.claims``, tested on the store's runs of
    ``seeds`` (:func:`claims_on_store`), or how many of its runs are still missing; a
    claim the seed ``plan`` extends at its planned seeds once they are in
    (:func:`rse.report.plan.claims_as_planned`)."""

    paper_config = make_config(config.experiment, "paper")
    tested = {c.claim: c for c in claims_as_planned(config, store, seeds, plan)}
    _, paper = paper_reference(config)
    shares = sorted(
        {
            config.agent_steps_of(c.a) / paper_config.agent_steps_of(c.a)
            for c in config.claims
            if c.test != "untested"
        }
    )
    source = (
        "the paper's own" if paper_config.paper_gives_budget else "our guess: the paper gives none"
    )
    budget = " or ".join(f"{s:.1%}" for s in shares)
    rows = [
        f"| **§{config.section} {config.title}** ({config.paper_figure}): {len(seeds)} seeds; "
        f"agents' budget {budget} of the `paper` profile's ({source}) | | | | |"
    ]
    for claim in config.claims:
        c = tested.get(claim.text)
        notes = "; ".join(c.caveats) if c is not None else ""
        if claim.test == "untested":
            ours, verdict = "—", f"{verdict_badge(UNTESTED)}: {claim.why}"
        elif c is None:
            ours, verdict = f"pending: {_runs_done(claim, store, seeds)}", "—"
        else:
            ours, verdict = claim_numbers(c), verdict_badge(c.verdict)
            if c.reason:
                verdict += f": {c.reason}"
            if c.planned_pending is not None:
                verdict += f" (the pilot's; {c.planned_pending})"
        says = " · ".join(
            f"{x}: {paper[name].says if name in paper else '—'}"
            for x, name in (("A", claim.a), ("B", claim.b))
            if name
        )
        # the paper's words; its own quotation marks as single curly ones, paired here
        # (Sphinx's smart quotes would turn a closing one after math into an opening one)
        quote = _INNER_QUOTE.sub(r"‘\1’", typeset(claim.quote, equations=False))
        sentence = f"“{quote}” ({claim.source}) *Tested as*: {typeset(claim.text)}"
        # the verdict beside the sentence: on a phone it is the first thing past it
        rows.append(f"| {sentence} | {verdict} | {ours} | {notes} | {typeset(says)} |")
    return "\n".join(rows)


def claim_numbers(c: ClaimResult) -> str:
    """A tested claim's numbers as the tables show them: A − B with its 95% interval and
    window and P(A > B) over seed pairs, or for "stays" A's share of late episodes at the
    start; then the seeds."""
    low, high = c.difference - c.interval, c.difference + c.interval
    if c.test == "stays":
        return (
            f"{c.difference + MOST:.2f} ({low + MOST:.2f}, {high + MOST:.2f}) of late "
            f"episodes at the start (the claim: above {MOST:g}); {c.seeds} seeds"
        )
    return (
        f"{c.difference:+.2f} ({low:+.2f}, {high:+.2f}), {c.window}; "
        f"P(A > B) {c.p_improvement:.2f}; {c.seeds} seeds"
    )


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
    """Markdown: variant, final normalized score mean ± 95% interval, the final measure
    (``measure_name``: the config's ``measure_label``), per-seed scores."""

    rows = [
        f"| reward | final normalized score | final {measure_name} | per seed (score) |",
        "|---|---|---|---|",
    ]
    for k, v in final.items():
        m, h = mean_interval(v[:, None])
        seeds = ", ".join(f"{x:.2f}" for x in v)
        rows.append(
            f"| {labels[k]} | {m[0]:.3f} ± {h[0]:.3f} | {measure[k].mean():.4g} | {seeds} |"
        )
    return "\n".join(rows)


def claims_table(claims: Sequence[ClaimResult]) -> str:
    """Markdown: each tested claim, its numbers (:func:`claim_numbers`), the verdict (and
    why a claim is not testable at this budget)."""
    if not claims:
        return "*No claim has all its runs in the store yet (the scoreboard rows count them).*"
    rows = ["| claim of the paper | ours | verdict |", "|---|---|---|"]
    for c in claims:
        v = verdict_badge(c.verdict) + (f": {c.reason}" if c.reason else "")
        rows.append(f"| {typeset(c.claim)} | {claim_numbers(c)} | {v} |")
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
        **{f"agents: {v.label}": [run_key(v.name, s) for s in seeds] for v in config.variants},
    }
    rows = [
        "| step | runs done | core-seconds (a process's wall time on its core; a batch's "
        "shared among its runs) |",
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


#: a model's eval-mode loss above this many times its loss with dropout on: the page
#: says the network relies on dropout's noise (:func:`final_loss_table`)
DROPOUT_GAP = 2.0

#: a model's loss at its final weights above this many times its last epoch's mean: the
#: page says the fit ended on a noisy iterate (:func:`final_loss_table`,
#: :func:`iterate_comparison`)
ITERATE_GAP = 5.0


def _shown(name: str, names: dict[str, str] | None, sentence: bool = False) -> str:
    """A state model as a table shows it: its label in ``names`` (a page's:
    :meth:`~rse.configs.ExperimentConfig.model_label`; in a ``sentence``, "the model of
    *label*"), else its name as code."""
    if not names or name not in names:
        return f"`{name}`"
    return f"the model of *{names[name]}*" if sentence else names[name]


def _capital(text: str) -> str:
    return text[:1].upper() + text[1:]


def final_loss_table(
    losses: dict[str, tuple[float, float, float | None]], names: dict[str, str] | None = None
) -> str:
    """Markdown: each state model's last-epoch mean training loss beside its loss at the
    weights it ended with and, for a model with dropout, the loss of the mean of its
    predictions with dropout on (:func:`rse.pipeline.state_models.final_losses`).
    ``names``: each model's label (:func:`_shown`)."""
    rows = [
        "| state model (by the rewards it gives) | last epoch's mean loss "
        f"| loss at its final weights (up to {TRAINING_LOSS_SAMPLE:,} transitions) | ratio "
        "| with dropout on (the mean of its draws; — without dropout) |",
        "|---|---|---|---|---|",
    ]
    notes = []
    for key, (epoch, final, dropout) in losses.items():
        name = _capital(_shown(key, names, sentence=True))
        on = "—" if dropout is None else f"{dropout:.3g}"
        rows.append(
            f"| {_shown(key, names)} | {epoch:.3g} | {final:.3g} | {final / epoch:.2f} | {on} |"
        )
        if final > ITERATE_GAP * epoch:
            notes.append(
                f"{name} ended at {final / epoch:.0f}× its last epoch's loss: its final "
                "weights are a worse iterate than the fit's level (Adam at a fixed rate, no "
                "decay, stopped on an excursion), so its reward is not the model its loss "
                "curve shows."
            )
        if dropout is not None and final > DROPOUT_GAP * dropout:
            notes.append(
                f"{name}'s loss in eval mode (the reward's) is {final / dropout:.0f}× its "
                "loss with dropout on: the network has come to rely on dropout's noise, and "
                "its eval-mode predictions are of inputs unlike any it trained on."
            )
        elif dropout is not None:
            notes.append(
                f"{name}'s loss in eval mode (the reward's) is within {DROPOUT_GAP:g}× its "
                "loss with dropout on."
            )
    return "\n".join(rows) + "".join("\n\n" + n for n in notes)


def iterate_comparison(
    losses: dict[str, tuple[float, float, float | None]],
    models: Sequence[str],
    names: dict[str, str] | None = None,
) -> str:
    """Markdown, one paragraph: for rewards compared on different fits of one model (an
    ablation), each fit's final-weights loss as a multiple of its last epoch's
    (:func:`final_loss_table`), and whether the comparison is then of the fits or of
    where Adam's last step fell (a ratio above :data:`ITERATE_GAP`). ``models``: the
    state models' names; one not in ``losses`` (not stored yet) is left out. ``names``:
    each model's label (:func:`_shown`)."""
    shown = [m for m in models if m in losses]
    if not shown:
        return ""
    ratios = {m: losses[m][1] / losses[m][0] for m in shown}
    listed = "; ".join(f"{_shown(m, names, sentence=True)} {r:.1f}×" for m, r in ratios.items())
    noisy = [m for m, r in ratios.items() if r > ITERATE_GAP]
    if noisy:
        verdict = (
            f"{_capital(' and '.join(_shown(m, names, sentence=True) for m in noisy))} ended "
            f"above {ITERATE_GAP:g}× its "
            "last epoch's loss, on a worse iterate than its fit: this comparison does not "
            "tell the fits' settings apart from where Adam's last step fell. Telling them "
            "apart needs fits whose final weights are at their epoch's level (a decayed "
            "rate for the last epochs, or averaged weights)."
        )
    else:
        verdict = (
            f"Each ended within {ITERATE_GAP:g}× its last epoch's loss: the comparison is "
            "of the fits."
        )
    return (
        "Loss at the final weights as a multiple of the last epoch's (the table of final "
        f"losses): {listed}. {verdict}"
    )


def stored_reward_check_table(config: ExperimentConfig, check: RewardCheck) -> str:
    """Markdown of the stored reward check (:func:`ensure_reward_check`): per estimated
    reward, the mean per-step reward [95% interval] on each policy's episodes, and
    whether the held-out expert comes first; where it does not, the row says that an
    agent's failure on that reward is the reward's."""
    n = {k: len(v) for k, v in check.seeds.items()}
    rows = [
        f"| reward | held-out expert ({n['expert']} episodes) | its moving phase | "
        f"random policy ({n['random']}) | {config.still_label} ({n['still']}) | expert first? |",
        "|---|---|---|---|---|---|",
    ]
    for v in config.variants:
        cells = check.rewards.get(v.name)
        if cells is None:
            continue

        def fmt(c: CheckCell) -> str:
            return f"{c.mean:.3g} [{c.low:.3g}, {c.high:.3g}]"

        first = "yes" if cells.expert_first else "**no**: a failure here is the reward's"
        row = [fmt(c) for c in (cells.expert, cells.expert_moving, cells.random, cells.still)]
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
        late = [late_episodes(config, r, v.name) for r in map(store.result, names)]
        values = np.concatenate([m for m, _ in late])
        lengths = np.concatenate([n for _, n in late])
        rows.append(
            f"| {v.label} | {len(values)} | {values.mean():.0f} | "
            f"{np.mean(values <= config.stuck_below):.0%} | {np.mean(lengths):.0f} |"
        )
    return "\n".join(rows)


def error_table(
    errors: dict[str, np.ndarray], scale: float = 1.0, zeta: float | None = None
) -> str:
    """Markdown: a state model's errors ``‖e‖`` on named sets of transitions (each
    ``(n,)``), times ``scale`` (Mario: the per-pixel RMS of eq. 27-28): mean, median,
    with ``zeta`` the share below it (what a thresholded reward pays), and the count."""
    head = "| transitions | mean ‖e‖ | median |" + (" share below ζ |" if zeta is not None else "")
    rows = [head + " n |", "|---" * (head.count("|") - 1) + "|---|"]
    for name, e in errors.items():
        e = np.asarray(e, dtype=np.float64) * scale
        below = f" {np.mean(e < zeta):.0%} |" if zeta is not None else ""
        rows.append(f"| {name} | {e.mean():.4f} | {np.median(e):.4f} |{below} {len(e)} |")
    return "\n".join(rows) + "\n"
