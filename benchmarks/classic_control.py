"""The package's defaults on tasks nobody here tuned: gymnasium's classic control.

For each task, 50 state-only episodes of a scripted expert (``rse.scripted_experts``), then
``python -m rse imitate`` with the NS model and ψ = tanh, ψ's scale calibrated from the
held-out demonstrations (``--scale-rule expert``, imitate's default when these ran),
against the same agent at the same steps on the env's own reward (``--model env``) and
on zero reward (``--model zero``), 5 seeds each; and NS with ψ's scale calibrated on a
random policy's transitions (``--scale-rule random``, added after the expert rule left
Pendulum's reward flat; by the rule below, :data:`SCALE_RULE_MIN_TASKS`, imitate's
default since). Every run is exactly the
command the page prints; a finished run (its ``result.json``) is kept,
so the script resumes. Writes ``data/imitate/<task>/<model>-seed<k>/`` and
``benchmarks/classic_control.md``.

    python benchmarks/classic_control.py [--tasks Pendulum-v1 CartPole-v1 ...] [--models ns ...]
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import shlex
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import rse
from rse.cli import main as rse_main
from rse.configs.base import ExperimentConfig
from rse.own_task_methods import flat_away
from rse.scripted_experts import (
    acrobot_swing,
    cartpole_balance,
    mountain_car_pump,
    pendulum_swing_up,
)
from rse.stats import seed_interval

ROOT = Path(__file__).resolve().parents[1]
#: the book's rule for a baseline that learned: the lower end of the 95% t-interval of
#: its agents' final returns, normalized (0 the random policy, 1 the expert), at or
#: above the experiments' default ``learned_level``
LEARNED_LEVEL = ExperimentConfig.learned_level
OUT = Path("data/imitate")  # relative to the repository: the commands as printed
SEEDS = list(range(5))
MODELS = ("ns", "env", "zero")
#: each row's options of imitate (the others: ``--model ROW``)
HOW = {
    "ns": ["--model", "ns", "--scale-rule", "expert"],
    "ns_random": ["--model", "ns", "--scale-rule", "random"],
}
#: runs beside the first rows, each shown once all its seeds are in
EXTRA = ("ns_random",)
DEMO_EPISODES = 50
#: imitate's evaluation episodes at its default (what every run here uses)
EVAL_EPISODES = inspect.signature(rse.imitate).parameters["eval_episodes"].default
#: per task: the scripted expert, the agent and its steps, and imitate's other options
TASKS: dict[str, dict] = {
    "Pendulum-v1": {
        "expert": pendulum_swing_up,
        "args": ["--agent", "td3", "--net-arch", "64", "64", "--steps", "20000"],
    },
    "CartPole-v1": {  # the expert never falls: falling is the worst, for ever after
        "expert": cartpole_balance,
        "args": ["--agent", "ppo", "--steps", "50000"],
        "reward_args": ["--absorbing", "worst"],
    },
    "Acrobot-v1": {  # the expert's episodes end at the goal: tanh's ≤ 0 pays ending
        "expert": acrobot_swing,
        "args": ["--agent", "ppo", "--steps", "50000"],
    },
    "MountainCarContinuous-v0": {  # the same: its episodes end at the flag
        "expert": mountain_car_pump,
        "args": ["--agent", "td3", "--net-arch", "64", "64", "--steps", "20000"],
    },
}


def record(env_id: str, expert) -> tuple[Path, dict]:
    """The expert's demonstrations (reset seeds 0…49; their states only are used) and
    its return and a random policy's on the evaluation seeds imitate uses for seed 0."""
    path = OUT / "demos" / f"{env_id}.npz"
    env = gym.make(env_id)
    if not path.exists():
        states, seeds = [], list(range(DEMO_EPISODES))
        for seed in seeds:
            obs, _ = env.reset(seed=seed)
            episode, done = [np.array(obs, np.float32)], False
            while not done:
                obs, _, terminated, truncated, _ = env.step(expert(obs))
                episode.append(np.array(obs, np.float32))
                done = terminated or truncated
            states.append(np.stack(episode))
        rse.Demos.from_trajectories(states, source=f"{env_id} scripted", seeds=seeds).save(path)

    def returns(policy) -> list[float]:
        out = []
        for seed in range(1_000, 1_000 + EVAL_EPISODES):  # imitate's evaluation seeds at 0
            obs, _ = env.reset(seed=seed)
            total, done = 0.0, False
            while not done:
                obs, r, terminated, truncated, _ = env.step(policy(obs))
                total += float(r)
                done = terminated or truncated
            out.append(total)
        return out

    env.action_space.seed(0)
    levels = {
        "expert": float(np.mean(returns(expert))),
        "random": float(np.mean(returns(lambda _: env.action_space.sample()))),
    }
    return path, levels


def command(env_id: str, model: str, seed: int, demos: Path) -> list[str]:
    results = OUT / env_id / f"{model}-seed{seed}"
    how = HOW.get(model, ["--model", model])
    args = ["imitate", env_id, "--demos", str(demos), *how, *TASKS[env_id]["args"]]
    if how[1] == "ns":  # a termination's treatment is the estimated reward's
        args += TASKS[env_id].get("reward_args", [])
    return args + ["--seed", str(seed), "--results", str(results)]


def _finals(env_id: str, model: str) -> np.ndarray | None:
    """The final return of every seed's run of ``model``; ``None`` until all are in."""
    paths = [OUT / env_id / f"{model}-seed{s}" / "result.json" for s in SEEDS]
    if not all(p.exists() for p in paths):
        return None
    return np.array([json.loads(p.read_text())["env_return"][-1] for p in paths])


def number(x: float, digits: int = 1) -> str:
    """``x`` to ``digits`` decimals, a value that rounds to zero printed as 0, not -0."""
    text = f"{x:.{digits}f}"
    return text.lstrip("-") if float(text) == 0 else text


def gap_share(mean: float, zero: float, gap: float) -> str:
    """One sentence: how much of the gap from zero reward's mean to the env's own
    reward's (``gap``, their difference) a reward's mean ``mean`` closes, a share between
    0 and 100%; beyond either end, that it ends past the env's reward, or below zero
    reward, and by how much of the gap."""
    if not gap > 0:
        return (
            "The env's own reward ends no higher than zero reward here, so there is no gap "
            "for it to close."
        )
    share = (mean - zero) / gap
    if share > 1:
        return (
            f"Its mean ends past the env's own reward's, by {share - 1:.0%} of the gap from "
            "zero reward to the env's own reward (it closes all of the gap)."
        )
    if share < 0:
        return (
            f"Its mean ends below zero reward's, by {-share:.0%} of the gap from zero reward "
            "to the env's own reward (it closes none of the gap)."
        )
    return f"It closes {share:.0%} of the gap from zero reward to the env's own reward."


def _estimated_lines(env_id: str, model: str, name: str, finals: dict) -> list[str]:
    """An estimated reward's paired difference from zero reward, the share of the gap
    to the env's reward it closes, and its reward checks."""
    diff = finals[model] - finals["zero"]
    low, high = seed_interval(diff)
    gap = finals["env"].mean() - finals["zero"].mean()
    verdict = "above zero reward" if low > 0 else "below" if high < 0 else "not separated"
    fits = [
        json.loads((OUT / env_id / f"{model}-seed{s}" / "result.json").read_text()) for s in SEEDS
    ]
    checks = [r["reward_check"] for r in fits]
    first = sum(c["expert_first"] for c in checks)
    flat = sum(bool(flat_away(r["reward_check"], r["psi"])) for r in fits)
    paid = ", ".join(
        f"{k} {np.mean([c[k]['mean'] for c in checks]):.3f}"
        for k in checks[0]
        if k != "expert_first"
    )
    return [
        "",
        f"{name} minus zero reward, paired by seed: {number(diff.mean())} "
        f"[{number(low)}, {number(high)}] "
        f"(**{verdict}**). {gap_share(finals[model].mean(), finals['zero'].mean(), gap)} "
        "Its reward check: the held-out expert ranks first (intervals apart) in "
        f"{first} of {len(SEEDS)} seeds' fits; per step (mean over the fits) it pays {paid} "
        f"(scale {np.mean([r['scale'] for r in fits]):.4g} on average), and is nearly flat "
        f"away from the demonstrations (`rse.own_task_methods.flat_away`) in {flat} of "
        f"{len(SEEDS)}.",
    ]


#: the rows' names
NAMES = {
    "ns": "NS, scale from the held-out expert (`--scale-rule expert`)",
    "ns_random": "NS, scale from a random policy (`--scale-rule random`, the default now)",
    "env": "the env's own reward",
    "zero": "zero",
}


#: Whether ``--scale-rule random`` becomes imitate's default: the rule, committed (at
#: 08:39 UTC on 2026-12-22) after Pendulum's and CartPole's first four seeds of
#: ``ns_random`` were seen, before CartPole's fifth, Acrobot's and MountainCarContinuous'
#: were in. It becomes the default if (a) on no task its paired difference from NS at the
#: defaults (by seed) has a 95% t-interval entirely below 0, and (b) its mean final
#: return is at least the defaults' on at least 3 of the 4 tasks.
#: (As committed; "the defaults" then meant ``--scale-rule expert``.)
SCALE_RULE_MIN_TASKS = 3


def scale_rule_decision(tasks: list[str]) -> list[str]:
    """The section that states the rule above and, once every task's two NS rows are
    in, applies it."""
    lines = [
        "## Which scale rule is the default",
        "",
        "The rule, committed before CartPole's fifth seed, Acrobot's and "
        "MountainCarContinuous' runs of `--scale-rule random` were in (after Pendulum's and "
        "CartPole's first four were seen): `random` becomes imitate's default, in place of "
        "`expert`, if on no task its paired difference from `expert` is below 0 (95% "
        "t-interval), and its mean is at least `expert`'s on at least "
        f"{SCALE_RULE_MIN_TASKS} of {len(tasks)} tasks.",
        "",
    ]
    finals = {t: (_finals(t, "ns"), _finals(t, "ns_random")) for t in tasks}
    if any(a is None or b is None for a, b in finals.values()):
        return lines + ["It is applied once every task's two NS rows are in.", ""]
    lines += [
        "| task | random − expert, paired by seed | mean at least `expert`'s |",
        "|---|---|---|",
    ]
    below, at_least = 0, 0
    for t, (ns, ns_random) in finals.items():
        diff = ns_random - ns
        low, high = seed_interval(diff)
        not_worse = bool(ns_random.mean() >= ns.mean())
        below += high < 0
        at_least += not_worse
        lines.append(
            f"| {t} | {diff.mean():.1f} [{low:.1f}, {high:.1f}] | {'yes' if not_worse else 'no'} |"
        )
    chosen = below == 0 and at_least >= SCALE_RULE_MIN_TASKS
    verdict = (
        "becomes `random`." if chosen else "stays `expert`; `random` is the option measured here."
    )
    return lines + [
        "",
        f"Below on {below} task(s), at least `expert`'s on {at_least}: the default " + verdict,
        "",
    ]


def baseline_sentence(env: np.ndarray, levels: dict) -> str:
    """How far the env's own reward gets its agents from the random policy to the expert
    (their final returns normalized: 0 the random policy, 1 the expert), and whether it
    learned by the book's rule (:data:`LEARNED_LEVEL`: the lower end of the normalized
    returns' 95% t-interval); only where it did not, that the shares of the gap it
    leaves to an estimated reward mean little."""
    normalized = (env - levels["random"]) / (levels["expert"] - levels["random"])
    low = seed_interval(normalized)[0]
    said = (
        f"The env's own reward gets its agents {normalized.mean():.0%} of the way from the "
        f"random policy to the expert (the lower end of its 95% t-interval over seeds: "
        f"{low:.0%})"
    )
    if low >= LEARNED_LEVEL:
        return f"{said}: it learned the task, by the book's rule ({LEARNED_LEVEL:.0%})."
    return (
        f"{said}: below the {LEARNED_LEVEL:.0%} the book counts as learned, so this baseline "
        "did not learn the task at this budget, and the share of the gap from zero reward "
        "to it that an estimated reward closes means little here."
    )


def table(env_id: str, levels: dict) -> list[str]:
    finals = {m: v for m in (*MODELS, *EXTRA) if (v := _finals(env_id, m)) is not None}
    demos = OUT / "demos" / f"{env_id}.npz"
    if any(m not in finals for m in MODELS):
        done = sum(
            (OUT / env_id / f"{m}-seed{s}" / "result.json").exists() for m in MODELS for s in SEEDS
        )
        total = len(MODELS) * len(SEEDS)
        return [
            f"## {env_id}",
            "",
            f"{done} of {total} runs done; its table follows when all are.",
            "",
        ]
    shown = [m for m in (*MODELS, *EXTRA) if m in finals]
    lines = [
        f"## {env_id}",
        "",
        f"Expert {number(levels['expert'])}, random policy {number(levels['random'])} (mean return "
        f"on imitate's evaluation seeds at seed 0). Commands (seed {SEEDS[0]}; seeds "
        f"{', '.join(map(str, SEEDS))} ran):",
        "",
        "```",
        *(f"python -m rse {shlex.join(command(env_id, m, 0, demos))}" for m in shown),
        "```",
        "",
        "| trained on | final return per seed | mean [95% t-interval] |",
        "|---|---|---|",
    ]
    for model in shown:
        v = finals[model]
        low, high = seed_interval(v)
        per = ", ".join(number(x, 0) for x in v)
        lines.append(
            f"| {NAMES[model]} | {per} | {number(v.mean())} [{number(low)}, {number(high)}] |"
        )
    lines += ["", baseline_sentence(finals["env"], levels)]
    lines += _estimated_lines(env_id, "ns", NAMES["ns"], finals)
    for model in EXTRA:
        if model in finals:
            lines += _estimated_lines(env_id, model, NAMES[model], finals)
        else:
            done = sum((OUT / env_id / f"{model}-seed{s}" / "result.json").exists() for s in SEEDS)
            lines += ["", f"{NAMES[model]}: {done} of {len(SEEDS)} runs done."]
    return lines + [""]


def figure(tasks: list[str]) -> str:
    """Each task's env return over the agent's steps, per reward: every seed thin, the
    mean and its 95% t-band over seeds (``rse.plots.plot_curves``); saved beside the
    tables. Returns the caption: the seeds and the commits the runs were made at."""
    from matplotlib.figure import Figure

    from rse.plots import plot_curves, smallest_font_pt
    from rse.store import git_commit

    shown = [t for t in tasks if any(_finals(t, m) is not None for m in (*MODELS, *EXTRA))]
    if not shown:
        return ""
    cols = min(2, len(shown))  # two panels a row: readable at the book's width
    rows = -(-len(shown) // cols)
    fig = Figure(figsize=(3.6 * cols, 3.0 * rows), layout="constrained")
    commits: set[str] = set()
    labels = {
        "ns": "NS, expert scale",
        "ns_random": "NS, random-policy scale",
        "env": "env's reward",
        "zero": "zero reward",
    }
    colors = {"ns": "tab:blue", "ns_random": "tab:orange", "env": "black", "zero": "tab:grey"}
    panels = np.atleast_1d(fig.subplots(rows, cols)).ravel()
    for ax in panels[len(shown) :]:
        ax.set_visible(False)
    for ax, env_id in zip(panels, shown):
        curves, styles, palette = {}, {}, {}
        for model in (*MODELS, *EXTRA):
            if _finals(env_id, model) is None:
                continue
            folders = [OUT / env_id / f"{model}-seed{s}" for s in SEEDS]
            runs = [json.loads((f / "result.json").read_text()) for f in folders]
            commits |= {
                json.loads((f / "provenance.json").read_text())["git_commit"] for f in folders
            }
            x = np.array(runs[0]["steps"])
            curves[labels[model]] = (x, np.array([r["env_return"] for r in runs]))
            styles[labels[model]] = "-" if model.startswith("ns") else "--"
            palette[labels[model]] = colors[model]
        plot_curves(ax, curves, styles, palette, seed_lines=[labels["ns"]])
        ax.set_title(env_id, fontsize=10)
        ax.xaxis.set_major_formatter(lambda x, _: f"{x / 1000:g}k")  # labels apart
        ax.set_xlabel("agent steps")
        ax.set_ylabel("the env's return")
        ax.legend(fontsize=7)
    dpi = 110
    metadata = {"dpi": str(dpi)}  # with the smallest font: what the book check reads
    if (smallest := smallest_font_pt(fig)) is not None:
        metadata["min_font_pt"] = f"{smallest:g}"
    fig.savefig(ROOT / "benchmarks" / "classic_control.png", dpi=dpi, metadata=metadata)
    made = ", ".join(sorted(c[:12] for c in commits))
    return (
        f"Each task's env return at each evaluation, {len(SEEDS)} seeds per reward: the "
        "expert-scale NS reward's seeds thin, every reward's mean and 95% t-band over "
        f"seeds; runs made at commit {made}, drawn at commit {git_commit()[:12]}."
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    parser.add_argument("--models", nargs="+", default=[*MODELS, *EXTRA], choices=[*MODELS, *EXTRA])
    parser.add_argument("--report-only", action="store_true", help="write the table alone")
    args = parser.parse_args()
    os.chdir(ROOT)
    start = time.time()
    levels = {}
    demos = {}
    for env_id in args.tasks:
        demos[env_id], levels[env_id] = record(env_id, TASKS[env_id]["expert"])
    # the defaults and their controls on every task first, then the extra runs
    base = [m for m in args.models if m in MODELS]
    extra = [m for m in args.models if m in EXTRA]
    for models in (base, extra):
        for env_id in args.tasks:
            for seed in SEEDS:
                for model in models:
                    cmd = command(env_id, model, seed, demos[env_id])
                    if args.report_only or (Path(cmd[-1]) / "result.json").exists():
                        continue
                    print("python -m rse", shlex.join(cmd), flush=True)
                    if rse_main(cmd) != 0:
                        raise SystemExit(f"failed: python -m rse {shlex.join(cmd)}")
    lines = [
        "Gymnasium's classic control with scripted experts (`rse.scripted_experts`): "
        f"{DEMO_EPISODES} state-only demonstration episodes each, `python -m rse imitate` "
        "with the NS model and ψ = tanh, ψ's scale calibrated from the held-out "
        "demonstrations (`--scale-rule expert`, imitate's default when these ran), against "
        "the same agent at the same steps on the env's own reward and on zero reward, "
        f"{len(SEEDS)} seeds; the final return is the last evaluation's "
        f"({EVAL_EPISODES} episodes, deterministic policy). Beside them, "
        "once all its seeds are in: NS with ψ's scale calibrated on a random policy's "
        "transitions instead (`--scale-rule random`), added after the expert rule's "
        "Pendulum runs, whose reward was nearly flat away from the demonstrations; the "
        "last section decides, by a rule committed before most of its runs, which rule is "
        "imitate's default. Written by `benchmarks/classic_control.py` from `data/imitate/`.",
        "",
    ]
    caption = figure(args.tasks)
    if caption:
        lines += ["![classic control curves](classic_control.png)", "", caption, ""]
    for env_id in args.tasks:
        lines += table(env_id, levels[env_id])
    lines += scale_rule_decision(args.tasks)
    load = os.getloadavg()[0]
    lines.append(f"Written {time.strftime('%Y-%m-%d')}, load average {load:.2f} at the end.")
    (ROOT / "benchmarks" / "classic_control.md").write_text("\n".join(lines) + "\n")
    print(f"done in {time.time() - start:.0f} s")


if __name__ == "__main__":
    main()
