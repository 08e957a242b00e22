"""Reading the results store back into what a page shows: curves, final scores, the
paper's claims checked, tables and figures. Pure functions of a config and a store
(nothing here trains or records); ``rse.pages.Page`` calls them for a notebook."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rse.configs import ExperimentConfig, RewardVariant
from rse.store import DEMOS, EXPERT, ResultsStore, model_key, run_key

#: Two normalized scores within this of each other count as "near" in the claim checks.
NEAR = 0.1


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


def findings(
    config: ExperimentConfig,
    store: ResultsStore,
    seeds: Sequence[int],
    claims: Sequence[dict[str, Any]],
    check: dict[str, Any] | None,
) -> str:
    """Markdown, every number from the store: the budget against the paper's, whether
    the hand-designed baseline learned the task at it (``config.learned_level``), and
    each claim's verdict with its difference, with a warning where a reward in it failed
    its reward check (then a failure is the reward's, not the agent's)."""
    from rse.configs import make_config
    from rse.experiments import bootstrap_interval

    paper = make_config(config.experiment, "paper")
    share = config.agent_steps_total / paper.agent_steps_total
    lines = [
        f"- **Budget**: {config.agent_steps_total:,} agent steps per curve, "
        f"{share:.1%} of the paper's {paper.agent_steps_total:,}; {len(seeds)} seeds."
    ]
    labels = {v.name: v.label for v in config.variants}
    key = config.learned_on
    base = load_curves(config, store, seeds, key).get(config.baseline)
    if base is None:
        lines.append(f"- **Baseline**: {labels[config.baseline]} has no finished curve yet.")
        learned = None
    else:
        values = final_scores({config.baseline: base}, config.final_evaluations)[config.baseline]
        low, high = bootstrap_interval(values)
        learned = low >= config.learned_level
        unit = "normalized score" if key == "score" else key
        lines.append(
            f"- **Baseline**: {labels[config.baseline]} ends at {values.mean():.2f} "
            f"[{low:.2f}, {high:.2f}] ({unit}, 95% bootstrap interval over seeds): "
            + (
                f"at or above {config.learned_level:g}, the task is learned at this budget."
                if learned
                else f"not clearly at or above {config.learned_level:g}: the task is not "
                "learned at this budget, so a claim against it tests less than the paper's."
            )
        )
    failed = set()
    if check is not None:
        failed = {name for name, cells in check["rewards"].items() if not cells["expert_first"]}
    for c in claims:
        note = ""
        bad = [labels[x] for x in (c["a"], c["b"]) if x in failed]
        if bad:
            note = (
                f" The reward check found {', '.join(bad)} paying another policy at least "
                "as much as the held-out expert: this is the reward's result, not the agent's."
            )
        lines.append(
            f"- {c['claim']}: **{c['verdict']}** ({c['window']} scores, A − B = "
            f"{c['difference']:+.2f} ± {c['interval']:.2f}).{note}"
        )
    return "\n".join(lines) + "\n"


SCOREBOARD_HEADER = (
    "| § | the paper's claim | figure | ours: A − B (95% interval) | seeds "
    "| budget (of the paper's) | verdict |\n|---|---|---|---|---|---|---|"
)


def scoreboard_rows(config: ExperimentConfig, store: ResultsStore, seeds: Sequence[int]) -> str:
    """Markdown rows of the scoreboard for one experiment: each claim of
    ``config.claims``, tested on the store's runs of ``seeds`` (:func:`check_claims`), or
    how many of its runs are still missing."""
    from rse.configs import make_config

    share = config.agent_steps_total / make_config(config.experiment, "paper").agent_steps_total
    tested = {c["claim"]: c for c in check_claims(config, load_curves(config, store, seeds))}
    rows = []
    for claim in config.claims:
        c = tested.get(claim.text)
        if c is None:
            names = [run_key(v, s) for v in (claim.a, claim.b) for s in seeds]
            done = sum(store.is_done(n) for n in names)
            ours, verdict = f"pending: {done} of {len(names)} runs", "—"
        else:
            low, high = c["difference"] - c["interval"], c["difference"] + c["interval"]
            ours = f"{c['difference']:+.2f} ({low:+.2f}, {high:+.2f}), {c['window']}"
            verdict = f"**{c['verdict']}**"
        rows.append(
            f"| {config.section} | {claim.text} | {config.paper_figure} | {ours} | "
            f"{len(seeds)} | {share:.1%} | {verdict} |"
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
    rows = ["| claim of the paper | scores | A − B | verdict |", "|---|---|---|---|"]
    for c in claims:
        v = c["verdict"] if c["verdict"] == "reproduced" else f"**{c['verdict']}**"
        rows.append(
            f"| {c['claim']} | {c['window']} | {c['difference']:+.3f} ± {c['interval']:.3f} | {v} |"
        )
    return "\n".join(rows)


def wall_time_table(config: ExperimentConfig, store: ResultsStore, seeds: Sequence[int]) -> str:
    """Markdown: wall time of each step of the pipeline, read from the runs' provenance."""
    groups = {
        "expert": [EXPERT],
        "demonstrations": [DEMOS],
        "state models": [model_key(m.name) for m in config.state_models],
        **{f"agents: {v.name}": [run_key(v.name, s) for s in seeds] for v in config.variants},
    }
    rows = ["| step | runs done | wall time (s, one core each) |", "|---|---|---|"]
    total = 0.0
    for title, names in groups.items():
        status = store.status(names)
        t = sum(r.wall_time_s or 0.0 for r in status)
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


def score_figure(
    config: ExperimentConfig,
    store: ResultsStore,
    curves: dict[str, tuple[np.ndarray, np.ndarray]],
    profile: str,
    seeds: Sequence[int],
    commit: str,
    title: str,
    ylabel: str = "normalized score",
):
    """The paper's score figure: ``curves`` (normalized scores, or the raw measure)
    against training episodes or frames, mean and 95% interval over seeds;
    hand-designed rewards and BC dashed, ablations left out."""
    import matplotlib.pyplot as plt

    from rse.plots import plot_curves, provenance_caption

    labels = {v.name: v.label for v in config.variants}
    dashed = {labels[v.name] for v in config.variants if v.model is None}
    fig, ax = plt.subplots(figsize=(7, 4.2))
    plot_curves(
        ax,
        {labels[k]: v for k, v in curves.items() if not _variant(config, k).ablation},
        styles={label: "--" for label in dashed},
    )
    xlabel = "training episode" if config.curve_x == "episode" else "training frames"
    ax.set(xlabel=xlabel, ylabel=ylabel, title=title)
    ax.legend(fontsize=8, loc="lower right")
    provenance_caption(
        fig,
        profile,
        len(seeds),
        store.commits([run_key(v.name, s) for v in config.variants for s in seeds]),
        commit,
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
        f"random policy ({n['random']}) | standing still ({n['still']}) | expert first? |",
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
        if not all(store.is_done(n) for n in names):
            continue
        values, lengths = [], []
        for r in map(store.result, names):
            late = np.asarray(r["episode_timesteps"]) > config.agent_steps_total * 2 / 3
            values += list(np.asarray(r["episode_values"])[late])
            lengths += list(np.asarray(r["episode_lengths"])[late])
        values = np.array(values)
        rows.append(
            f"| {v.label} | {len(values)} | {values.mean():.0f} | "
            f"{np.mean(values <= config.stuck_below):.0%} | {np.mean(lengths):.0f} |"
        )
    return "\n".join(rows)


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


def measured_rate(store) -> tuple[float, int] | None:
    """Agent steps per core-second of a store's finished agent runs, from their
    provenance (a batch's wall time is shared by its runs), and how many runs it rests
    on; ``None`` without any. Behaviour cloning has no agent steps and is left out."""
    import json

    from rse.store import PROVENANCE_FILE

    steps = seconds = 0.0
    runs = 0
    for result_file in store.dir.glob("*/seed-*/result.json"):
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
    committed ``default`` runs (:func:`measured_rate`), the hours on 32 cores (the
    core-hours over the cores the runs can use: one run per core, at most one per run),
    and one task's memory
    (:func:`rse.experiments.task_memory_bytes`, the largest batch of the local pool
    of two processes). The expert's and the models' training is not counted."""
    from rse import experiments as ex
    from rse.configs import CONFIGS, make_config

    rows = [
        "| experiment | profile | RL runs | agent steps | at (steps/s per core, runs measured) "
        "| core-hours | hours on 32 cores | memory of a task |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name in sorted(CONFIGS, key=lambda n: CONFIGS[n].section):
        measured = measured_rate(ex.store_for(make_config(name, "default"), "default", results))
        for profile in profiles:
            config = make_config(name, profile)
            rl = [v for v in config.variants if not v.behaviour_cloning]
            steps = len(rl) * config.book_seeds * config.agent_steps_total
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
                core_hours = steps / measured[0] / 3600
                hours = f"{core_hours:.1f}"
                wall = f"{core_hours / min(32, len(runs)):.1f}"  # one run or batch per core
            rows.append(
                f"| {name} | {profile} | {len(runs)} | {steps:,} | {rate} | {hours} | {wall} "
                f"| {memory} |"
            )
    return "\n".join(rows) + "\n"
