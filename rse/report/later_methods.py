"""The paper's rewards against the state-only methods that came after it: GAIfO
and BCO (:mod:`rse.lfo`) beside the paper's best estimated reward, behaviour
cloning (which needs the actions) and the hand-designed baseline, on the same
demonstrations, seeds and budget. Drawn beside the paper's scoreboard, not in it: the
paper makes no claim about them."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from rse.configs import ExperimentConfig
from rse.report.claims import difference, final_scores, load_curves
from rse.stats import probability_of_improvement, seed_interval
from rse.store import ResultsStore
from rse.store_layout import run_key

HEADER = (
    "| experiment | method | final score (95% interval) | paper's reward − method "
    "(95% interval); P(paper's > method) | which is above |\n|---|---|---|---|---|"
)


def compared_methods(config: ExperimentConfig) -> list[str]:
    """The variants of the comparison: the paper's best estimated reward
    (``config.later_against``), GAIfO, BCO, behaviour cloning and the baseline (those
    the config has)."""
    later = [v.name for v in config.variants if v.lfo is not None]
    bc = [v.name for v in config.variants if v.behaviour_cloning]
    return [config.later_against, *later, *bc, config.baseline] if later else []


def methods_description(config: ExperimentConfig) -> str:
    """Markdown: how GAIfO and BCO run here, with the settings this config's runs use
    (:attr:`ExperimentConfig.lfo_settings`), so no page types them."""
    s = config.lfo_settings
    return (
        "**GAIfO** (Torabi et al. 2018): SB3's DDPG on a discriminator $D(s, s')$'s logit, "
        "$\\log D - \\log(1 - D)$, the discriminator "
        f"({'-'.join(map(str, s.disc_hidden))} units) trained every {s.disc_every:,} env "
        f"steps for {s.disc_updates} Adam steps of {s.disc_batch_size} transitions (half "
        f"the demonstrations', half the agent's replay), with a gradient penalty of "
        f"λ = {s.gradient_penalty:g}; the replay's rewards are relabelled at every "
        f"sample. **BCO(α)** (Torabi et al. 2018): {s.bco_pre_share:.0%} of the budget "
        "random exploration to fit an inverse dynamics model, the demonstrations' actions "
        f"inferred by it and cloned, then rounds of α = {s.bco_alpha:g} of that "
        f"exploration with the cloned policy (noise σ = {s.bco_noise:g}), both models "
        "refitted after each round.\n"
    )


def later_rows(config: ExperimentConfig, store: ResultsStore, seeds: Sequence[int]) -> list[dict]:
    """Per method of :func:`compared_methods`: its final normalized scores' mean and
    t-interval over ``seeds``, and, against the paper's reward, the paired difference
    (its t-interval), P(paper's > method) over seed pairs and which is above (an
    interval clear of 0), or the runs done where some are missing."""
    names = compared_methods(config)
    final = final_scores(load_curves(config, store, seeds), config.final_evaluations)
    ref = config.later_against
    rows = []
    for name in names:
        row: dict[str, Any] = {"method": name, "label": config.variant(name).label}
        if name not in final:
            done = sum(store.is_done(run_key(name, s)) for s in seeds)
            row["pending"] = f"{done} of {len(seeds)} runs done"
            rows.append(row)
            continue
        row["mean"] = float(final[name].mean())
        row["interval"] = seed_interval(final[name])
        if name != ref and ref in final:
            m, h = difference(final[ref], final[name])
            row["difference"], row["half"] = m, h
            row["p_improvement"] = probability_of_improvement(final[ref], final[name])
            above = ref if m - h > 0 else name if m + h < 0 else None
            row["above"] = config.variant(above).label if above else "neither"
        rows.append(row)
    return rows


def later_table(
    config: ExperimentConfig, store: ResultsStore, seeds: Sequence[int], header: bool = True
) -> str:
    """Markdown rows of :func:`later_rows` (with the header unless ``header`` is false)."""
    lines = [HEADER] if header else []
    for r in later_rows(config, store, seeds):
        if "pending" in r:
            lines.append(f"| {config.title} | {r['label']} | pending: {r['pending']} | | |")
            continue
        low, high = r["interval"]
        diff = above = ""
        if "difference" in r:
            m, h = r["difference"], r["half"]
            diff = f"{m:+.2f} ({m - h:+.2f}, {m + h:+.2f}); {r['p_improvement']:.2f}"
            above = r["above"]
        elif r["method"] == config.later_against:
            diff = "(the paper's reward)"
        lines.append(
            f"| {config.title} | {r['label']} | {r['mean']:.2f} ({low:.2f}, {high:.2f}) "
            f"| {diff} | {above} |"
        )
    return "\n".join(lines) + "\n"


def discriminator_table(config: ExperimentConfig, check: dict[str, Any]) -> str:
    """Markdown of :func:`rse.pipeline.discriminator_check`: per policy, the mean over
    seeds of GAIfO's reward per step at the end of training, and in how many seeds the
    held-out expert's is above both others'."""
    if not check["seeds"]:
        return "No GAIfO run is stored yet.\n"
    lines = [
        "| policy | GAIfO's reward per step at the end (mean over seeds; range of seeds) |",
        "|---|---|",
    ]
    for policy, label in (
        ("expert", "held-out expert"),
        ("random", "random"),
        ("still", config.still_label),
    ):
        per_seed = np.array(check[policy]).mean(1)
        lines.append(
            f"| {label} | {per_seed.mean():+.2f} ({per_seed.min():+.2f} … {per_seed.max():+.2f}) |"
        )
    first = sum(check["expert_first"])
    lines.append("")
    lines.append(
        f"The held-out expert is paid most in {first} of {len(check['seeds'])} seeds "
        f"({', '.join(map(str, check['seeds']))})."
    )
    return "\n".join(lines) + "\n"
