"""What one GAIfO and one BCO run (:mod:`rse.lfo`) cost per experiment, before any is
planned: each trained through the pipeline's ``train_variant`` on the committed
`default` store's demonstrations, into a scratch store, for a short budget; the full
run's cost extrapolated from it.

- GAIfO: SB3's DDPG with the discriminator's relabelled replay, ``STEPS`` env steps
  (the warm-up and the discriminator's phases included); the full budget at that rate.
- BCO: the whole algorithm at a tenth of the budget. Its fits (10 + 1 at α = 0.1, the
  behaviour cloning on every demonstration) do not shrink with the budget; the inverse
  dynamics fits see a tenth of the data, so the full run costs somewhat more.

Writes ``benchmarks/lfo_cost.md``. Timings are core-seconds of one torch thread; the
table says how loaded the machine was (``os.getloadavg`` before and after).

    python benchmarks/lfo_cost.py [experiment ...]
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import torch

from rse import pipeline
from rse.configs import RewardVariant, make_config
from rse.store_layout import DEMOS, EXPERT

STEPS = 5_000
OUT = Path(__file__).with_suffix(".md")


def one_run(experiment: str, variant: RewardVariant, episodes: int) -> tuple[float, int]:
    """Seconds and env steps of one run of ``variant`` at ``episodes`` training episodes."""
    config = make_config(experiment, "default", agent_episodes=episodes)
    committed = pipeline.store_for(
        make_config(experiment, "default"), "default", pipeline.DEFAULT_RESULTS
    )
    with tempfile.TemporaryDirectory() as tmp:
        store = pipeline.store_for(config, "default", tmp)
        for name in (EXPERT, DEMOS):
            shutil.copytree(committed.path(name), store.path(name))
        t = time.perf_counter()
        pipeline.train_variant(config, store, variant, 0, progress=False)
        return time.perf_counter() - t, config.agent_steps_of(variant.name)


def main(experiments: list[str]) -> None:
    torch.set_num_threads(1)
    load = os.getloadavg()[0]
    rows = []
    for experiment in experiments:
        config = make_config(experiment, "default")
        full = config.agent_steps_of("dense")
        gaifo = RewardVariant("gaifo", "GAIfO", lfo="gaifo", ablation=True)
        s, n = one_run(experiment, gaifo, max(1, STEPS // config.episode_steps))
        rows.append((experiment, "GAIfO", n, s, s / n * full, full))
        bco = RewardVariant("bco", "BCO", lfo="bco", ablation=True)
        s, n = one_run(experiment, bco, max(1, config.agent_episodes // 10))
        rows.append((experiment, "BCO", n, s, s, full))
        print(rows[-2], rows[-1], flush=True)
    lines = [
        "# GAIfO and BCO: the cost of one run",
        "",
        f"`python benchmarks/lfo_cost.py` on {os.cpu_count()} cores, one torch thread; load "
        f"average {load:.1f} before, {os.getloadavg()[0]:.1f} after: above {os.cpu_count()}, "
        "processes share cores, and these timings are slower than idle by about the load "
        "over the cores.",
        "",
        "| experiment | method | steps timed | seconds | one run at `default` (s) "
        "| `default` steps | 5 seeds (core-h) |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for experiment, method, n, s, per_run, full in rows:
        lines.append(
            f"| {experiment} | {method} | {n:,} | {s:.0f} | {per_run:,.0f} | {full:,} "
            f"| {5 * per_run / 3600:.2f} |"
        )
    lines += [
        "",
        "GAIfO's full run is extrapolated at the timed rate; BCO's is the timed run at a "
        "tenth of the budget (its fits do not shrink with the budget; its inverse dynamics "
        "fits then see a tenth of the data: a lower bound).",
    ]
    OUT.write_text("\n".join(lines) + "\n")
    print(OUT.read_text())


if __name__ == "__main__":
    main(sys.argv[1:] or ["reacher_random", "mover", "reacher_fixed"])
