"""The package's defaults on tasks nobody here tuned: gymnasium's classic control.

For each task, 50 state-only episodes of a scripted expert (``rse.experts``), then
``python -m rse imitate`` at its defaults (the NS model, ψ = tanh, ψ's scale calibrated
from the held-out demonstrations) against the same agent at the same steps on the env's
own reward (``--model env``) and on zero reward (``--model zero``), 5 seeds each. Every
run is exactly the command the page prints; a finished run (its ``result.json``) is kept,
so the script resumes. Writes ``data/imitate/<task>/<model>-seed<k>/`` and
``benchmarks/classic_control.md``.

    python benchmarks/classic_control.py [--tasks Pendulum-v1 CartPole-v1 ...]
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
from rse.experts import acrobot_swing, cartpole_balance, mountain_car_pump, pendulum_swing_up
from rse.imitation_methods import flat_away
from rse.stats import seed_interval

ROOT = Path(__file__).resolve().parents[1]
OUT = Path("data/imitate")  # relative to the repository: the commands as printed
SEEDS = list(range(5))
MODELS = ("ns", "env", "zero")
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
    args = ["imitate", env_id, "--demos", str(demos), "--model", model, *TASKS[env_id]["args"]]
    if model == "ns":  # a termination's treatment is the estimated reward's
        args += TASKS[env_id].get("reward_args", [])
    return args + ["--seed", str(seed), "--results", str(results)]


def table(env_id: str, levels: dict) -> list[str]:
    finals: dict[str, np.ndarray] = {}
    for model in MODELS:
        values = []
        for seed in SEEDS:
            path = OUT / env_id / f"{model}-seed{seed}" / "result.json"
            if path.exists():
                values.append(json.loads(path.read_text())["env_return"][-1])
        if len(values) == len(SEEDS):
            finals[model] = np.array(values)
    demos = OUT / "demos" / f"{env_id}.npz"
    done = sum(
        (OUT / env_id / f"{m}-seed{s}" / "result.json").exists() for m in MODELS for s in SEEDS
    )
    if len(finals) < len(MODELS):
        total = len(MODELS) * len(SEEDS)
        return [
            f"### {env_id}",
            "",
            f"{done} of {total} runs done; its table follows when all are.",
            "",
        ]
    lines = [
        f"### {env_id}",
        "",
        f"Expert {levels['expert']:.1f}, random policy {levels['random']:.1f} (mean return "
        f"on imitate's evaluation seeds at seed 0). Commands (seed {SEEDS[0]}; seeds "
        f"{', '.join(map(str, SEEDS))} ran):",
        "",
        "```",
        *(f"python -m rse {shlex.join(command(env_id, m, 0, demos))}" for m in MODELS),
        "```",
        "",
        "| trained on | final return per seed | mean [95% t-interval] |",
        "|---|---|---|",
    ]
    names = {"ns": "NS, estimated (defaults)", "env": "the env's own reward", "zero": "zero"}
    for model, v in finals.items():
        low, high = seed_interval(v)
        per = ", ".join(f"{x:.0f}" for x in v)
        lines.append(f"| {names[model]} | {per} | {v.mean():.1f} [{low:.1f}, {high:.1f}] |")
    if {"ns", "env", "zero"} <= set(finals):
        diff = finals["ns"] - finals["zero"]
        low, high = seed_interval(diff)
        gap = finals["env"].mean() - finals["zero"].mean()
        share = (finals["ns"].mean() - finals["zero"].mean()) / gap if gap else float("nan")
        verdict = "above zero reward" if low > 0 else "below" if high < 0 else "not separated"
        lines += [
            "",
            f"NS minus zero reward, paired by seed: {diff.mean():.1f} [{low:.1f}, {high:.1f}] "
            f"(**{verdict}**); NS closes {share:.0%} of the gap from zero reward to the env's "
            "own reward.",
        ]
        fits = [
            json.loads((OUT / env_id / f"ns-seed{s}" / "result.json").read_text()) for s in SEEDS
        ]
        checks = [r["reward_check"] for r in fits]
        first = sum(c["expert_first"] for c in checks)
        flat = sum(bool(flat_away(r["reward_check"], r["psi"])) for r in fits)
        paid = ", ".join(
            f"{k} {np.mean([c[k]['mean'] for c in checks]):.3f}"
            for k in checks[0]
            if k != "expert_first"
        )
        lines.append(
            f"Reward check: the held-out expert ranks first (intervals apart) in {first} of "
            f"{len(SEEDS)} seeds' fits; per step (mean over the fits) it pays {paid}, and is "
            f"flat away from the demonstrations (`rse.imitation_methods.flat_away`) in {flat} "
            f"of {len(SEEDS)}."
        )
    return lines + [""]


def figure(tasks: list[str]) -> str:
    """Each task's env return over the agent's steps, per reward: every seed thin, the
    mean and its 95% t-band over seeds (``rse.plots.plot_curves``); saved beside the
    tables. Returns the caption: the seeds and the commits the runs were made at."""
    from matplotlib.figure import Figure

    from rse.plots import plot_curves
    from rse.store import git_commit

    def complete(env_id: str, model: str) -> bool:
        return all((OUT / env_id / f"{model}-seed{s}" / "result.json").exists() for s in SEEDS)

    shown = [t for t in tasks if any(complete(t, m) for m in MODELS)]
    if not shown:
        return ""
    fig = Figure(figsize=(3.4 * len(shown), 3.2), layout="constrained")
    commits: set[str] = set()
    labels = {"ns": "NS (estimated)", "env": "env's reward", "zero": "zero reward"}
    colors = {"ns": "tab:blue", "env": "black", "zero": "tab:grey"}
    for ax, env_id in zip(np.atleast_1d(fig.subplots(1, len(shown))), shown):
        curves, styles, palette = {}, {}, {}
        for model in MODELS:
            if not complete(env_id, model):
                continue
            folders = [OUT / env_id / f"{model}-seed{s}" for s in SEEDS]
            runs = [json.loads((f / "result.json").read_text()) for f in folders]
            commits |= {
                json.loads((f / "provenance.json").read_text())["git_commit"] for f in folders
            }
            x = np.array(runs[0]["steps"])
            curves[labels[model]] = (x, np.array([r["env_return"] for r in runs]))
            styles[labels[model]] = "-" if model == "ns" else "--"
            palette[labels[model]] = colors[model]
        plot_curves(ax, curves, styles, palette, seed_lines=[labels["ns"]])
        ax.set_title(env_id, fontsize=10)
        ax.xaxis.set_major_formatter(lambda x, _: f"{x / 1000:g}k")  # labels apart
        ax.set_xlabel("agent steps")
        ax.set_ylabel("the env's return")
        ax.legend(fontsize=7)
    fig.savefig(ROOT / "benchmarks" / "classic_control.png", dpi=110)
    made = ", ".join(sorted(c[:12] for c in commits))
    return (
        f"Each task's env return at each evaluation, {len(SEEDS)} seeds per reward: the NS "
        "reward's seeds thin, every reward's mean and 95% t-band over seeds; runs made at "
        f"commit {made}, drawn at commit {git_commit()[:12]}."
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    parser.add_argument("--report-only", action="store_true", help="write the table alone")
    args = parser.parse_args()
    os.chdir(ROOT)
    start = time.time()
    levels = {}
    for env_id in args.tasks:
        demos, levels[env_id] = record(env_id, TASKS[env_id]["expert"])
        for seed in SEEDS:
            for model in MODELS:
                cmd = command(env_id, model, seed, demos)
                if args.report_only or (Path(cmd[-1]) / "result.json").exists():
                    continue
                print("python -m rse", shlex.join(cmd), flush=True)
                if rse_main(cmd) != 0:
                    raise SystemExit(f"failed: python -m rse {shlex.join(cmd)}")
    lines = [
        f"Gymnasium's classic control with scripted experts (`rse.experts`): {DEMO_EPISODES} "
        "state-only "
        f"demonstration episodes each, `python -m rse imitate` at its defaults (NS model, "
        "ψ = tanh, ψ's scale calibrated from the held-out demonstrations) against the same "
        f"agent at the same steps on the env's own reward and on zero reward, {len(SEEDS)} "
        f"seeds; the final return is the last evaluation's ({EVAL_EPISODES} episodes, "
        "deterministic policy). Written "
        "by `benchmarks/classic_control.py` from `data/imitate/`.",
        "",
    ]
    caption = figure(args.tasks)
    if caption:
        lines += ["![classic control curves](classic_control.png)", "", caption, ""]
    for env_id in args.tasks:
        lines += table(env_id, levels[env_id])
    load = os.getloadavg()[0]
    lines.append(f"Written {time.strftime('%Y-%m-%d')}, load average {load:.2f} at the end.")
    (ROOT / "benchmarks" / "classic_control.md").write_text("\n".join(lines) + "\n")
    print(f"done in {time.time() - start:.0f} s")


if __name__ == "__main__":
    main()
