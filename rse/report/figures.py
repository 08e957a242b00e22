"""The figures of a page: normalized-score curves with intervals, the forest plot of
final scores, the state models' losses."""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from typing import Any

import matplotlib.pyplot as plt
import matplotlib.transforms as mtransforms
import numpy as np
from matplotlib.ticker import FuncFormatter, MaxNLocator

from rse.configs import ExperimentConfig
from rse.plots import plot_curves, provenance_caption
from rse.report.claims import final_scores, paper_reference
from rse.stats import seed_interval
from rse.store import ResultsStore
from rse.store_layout import EXPERT, ScoreReferences, model_key, run_key


def loss_figure(config: ExperimentConfig, store: ResultsStore) -> tuple[Any, list[str]]:
    """Training loss per epoch of every stored state model (one not fitted yet is left
    out), each named by the curves whose reward it gives (their legend labels; its kind
    where no curve reads it), the legend beside the axes. Returns the figure and the
    store names of the models drawn (for its caption)."""
    fig, ax = plt.subplots(figsize=(5, 3))
    drawn = []
    for spec in config.state_models:
        if not store.is_done(model_key(spec.name)):
            continue
        drawn.append(model_key(spec.name))
        label = config.model_label(spec.name)  # its rewards' labels, each once
        losses = store.result(model_key(spec.name))["losses"]
        ax.plot(range(1, len(losses) + 1), losses, label=label)
    ax.set(xlabel="epoch", ylabel="training loss (squared error)", yscale="log")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    low, high = ax.get_ylim()
    if drawn and high < 10 * low:  # within a decade: plain ticks, not 2.8 × 10⁰
        plain = FuncFormatter(lambda v, _: f"{v:.2g}")
        ax.yaxis.set_major_formatter(plain)
        ax.yaxis.set_minor_formatter(plain)
    # beside the axes, not over the curves
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0)
    return fig, drawn


def _steps(value: float) -> str:
    """A step count as an axis reads it: 50k, 1.5M."""
    if abs(value) >= 1e6:
        return f"{value / 1e6:g}M"
    return f"{value / 1e3:g}k" if abs(value) >= 1e3 else f"{value:g}"


def reference_levels(
    config: ExperimentConfig, store: ResultsStore, key: str
) -> list[tuple[float, str]]:
    """The levels a figure of ``key`` is read against: a random policy's and the
    expert's (0 and 1 of the normalized score, or their measure from the stored expert)."""
    if key == "score":
        return [(0.0, "random policy"), (1.0, "expert")]
    expert = store.result(EXPERT) if store.is_done(EXPERT) else {}
    if not ScoreReferences.stored_in(expert, key):
        return []
    refs = ScoreReferences.of(expert, key)
    return [(refs.random, "random policy"), (refs.expert, "expert")]


#: after matplotlib's default cycle: colours unlike any of its ten
_EXTRA_COLOURS = ("black", "gold", "navy", "lime", "magenta")


def variant_colours(config: ExperimentConfig) -> dict[str, str]:
    """One colour per curve of the config, the same on every figure of a page."""

    # matplotlib's ten, then distinct ones: a page's curves (up to 15) never share one
    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"] + list(_EXTRA_COLOURS)
    return {v.name: cycle[i % len(cycle)] for i, v in enumerate(config.variants)}


def _draw_levels(ax, levels: list[tuple[float, str]], top: float | None = None) -> None:
    """Dotted lines at the reference levels; a level more than twice above ``top`` (the
    curves' highest value) is named at the panel's top edge instead, so that it does not
    squash every curve into the bottom of the axis (Mario's expert at x ≈ 3,161)."""
    across = mtransforms.blended_transform_factory(ax.transAxes, ax.transData)
    off = []
    for value, label in levels:
        if top is not None and top > 0 and value > 2 * top:
            off.append(f"{label} at {value:,.0f} ↑")
            continue
        ax.axhline(value, color="0.5", lw=0.8, ls=":", zorder=0)
        ax.text(0.01, value, label, transform=across, fontsize=7, color="0.4", va="bottom")
    if off:
        ax.text(
            0.99,
            0.98,
            ", ".join(off),
            transform=ax.transAxes,
            fontsize=7,
            color="0.4",
            ha="right",
            va="top",
        )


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
    each seed thin, the mean, a 95% t-band over seeds; dotted lines at the
    random policy's and the expert's level; where the paper's text gives a number for a
    curve (``rse/report/paper_reference.toml``) it is drawn as a grey bar at its step count
    (at the axis' right end where the text gives none), and said in the caption instead
    where that count is beyond the axis.
    Ablations are left out."""

    labels = {v.name: v.label for v in config.variants}
    shown = [k for k in curves if not config.variant(k).ablation]
    estimated = [k for k in shown if config.variant(k).model is not None]
    behind = [k for k in shown if k not in estimated]
    panels = estimated or [None]
    cols = 2 if len(panels) == 4 else min(3, len(panels))
    rows = -(-len(panels) // cols)
    fig, axes = plt.subplots(
        rows,
        cols,
        # one panel alone (Flappy Bird's) as wide as the page's text, not a third of it
        figsize=(3.5 * cols + 0.4 if cols > 1 else 6.0, (2.7 if cols > 1 else 3.4) * rows + 0.9),
        sharex=True,
        sharey=True,
        squeeze=False,
    )
    colours = {labels[k]: c for k, c in variant_colours(config).items()}
    _, says = paper_reference(config)
    levels = reference_levels(config, store, key)
    edge = max((curves[k][0][-1] for k in shown), default=0)  # the shared x-axis' end
    beyond: dict[str, str] = {}
    for ax, main in zip(axes.flat, panels):
        drawn = behind + ([main] if main else [])
        plot_curves(
            ax,
            {labels[k]: curves[k] for k in drawn},
            styles={labels[k]: "--" for k in behind},
            colors=colours,
            seed_lines=[labels[main]] if main else None,
        )
        top = max(float(np.max(curves[k][1])) for k in drawn) if key != "score" else None
        _draw_levels(ax, levels, top)
        for name in drawn:
            s = says.get(name)
            if s is not None and s.value_low is not None and s.unit == key:
                at = s.at_steps if config.curve_x == "timesteps" else None  # else episodes
                if at is not None and at > edge:  # said of a longer run: in words, not drawn
                    beyond[name] = (
                        f"the paper's {labels[name]} after {_steps(at)} steps, "
                        f"{s.value_low:g}-{s.value_high:g}, is beyond this axis"
                    )
                    continue
                x = edge if at is None else at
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
    if config.curve_x == "timesteps":  # 50k, 100k: labels that do not run together
        axes.flat[0].xaxis.set_major_formatter(FuncFormatter(lambda v, _: _steps(v)))
        axes.flat[0].xaxis.set_major_locator(MaxNLocator(4))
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
    if beyond:
        said = "; ".join(beyond.values())
        fig.rse_caption += f" {said[0].upper()}{said[1:]}."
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
    mean and its 95% t-interval over seeds, dotted lines at the random policy's
    and the expert's level, and at the right what the paper's text says of the curve
    (``rse/report/paper_reference.toml``), grey."""

    names = sorted(curves, key=lambda k: config.variant(k).ablation)
    final = final_scores({k: curves[k] for k in names}, config.final_evaluations)
    figure, says = paper_reference(config)
    colours = variant_colours(config)
    fig, ax = plt.subplots(figsize=(9, 0.5 * max(len(names), 1) + 1.4))
    fig.subplots_adjust(left=0.25, right=0.66)  # the paper's words sit right of the axes
    for i, name in enumerate(names):
        values = final[name]
        low, high = seed_interval(values)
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
            else (
                "later method (not in the paper)"
                if config.variant(name).lfo
                else "ablation (not in the paper)"
                if config.variant(name).ablation
                else ""
            )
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
        "dots: seeds, bar: 95% t-interval, tick: mean)",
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
        "source in `rse/report/paper_reference.toml`; our copy of the paper has no figure "
        "images, so these are words, not values read off its plots."
    )
    return fig
