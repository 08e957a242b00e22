"""Does the batched learner learn as stable-baselines3's DDPG does, on our own task?

Trains the dense-reward curves of an experiment's profile with SB3's DDPG
(``learner = "sb3"``, one process per run, into ``--scratch``: resumable, finished runs
are kept) and compares their final normalized scores with the batched learner's curves
of the same seeds in the results store (same config otherwise; both normalized by the
same expert, copied from the store). Welch's t-test on the seeds' final scores, and the
mean of each. Writes ``benchmarks/learner_crosscheck-<experiment>.md``.

    python benchmarks/learner_crosscheck.py reacher_fixed --seeds 5
"""

from __future__ import annotations

import argparse
import dataclasses
import shutil
from pathlib import Path

import numpy as np
from scipy import stats

from rse import pipeline, report
from rse.configs import make_config, seed_list
from rse.store_layout import EXPERT


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("experiment")
    p.add_argument("--profile", default="default")
    p.add_argument("--seeds", default="5")
    p.add_argument("--variant", default="dense")
    p.add_argument("--results", type=Path, default=pipeline.DEFAULT_RESULTS)
    p.add_argument("--scratch", type=Path, default=Path("data/crosscheck"))
    args = p.parse_args()
    seeds = seed_list(args.seeds)
    batched = make_config(args.experiment, args.profile)
    sb3 = dataclasses.replace(batched, learner="sb3")
    source = pipeline.store_for(batched, args.profile, args.results)
    target = pipeline.store_for(sb3, args.profile, args.scratch)
    if not target.is_done(EXPERT):
        shutil.copytree(source.path(EXPERT), target.path(EXPERT))
    variant = next(v for v in sb3.variants if v.name == args.variant)
    for seed in seeds:
        pipeline.train_variant(sb3, target, variant, seed)
    finals = {}
    for name, config, store in (("batched", batched, source), ("sb3", sb3, target)):
        curves = report.load_curves(config, store, seeds)
        finals[name] = report.final_scores(curves, config.final_evaluations)[args.variant]
    welch = stats.ttest_ind(finals["batched"], finals["sb3"], equal_var=False)
    learners = {n: pipeline.learner_name(c) for n, c in (("batched", batched), ("sb3", sb3))}
    lines = [
        f"`{args.experiment}` at `{args.profile}`, reward `{args.variant}`, seeds {seeds}: "
        "final normalized score (mean of each seed's last "
        f"{batched.final_evaluations} evaluations).",
        "",
        "| learner | per seed | mean |",
        "|---|---|---|",
        *(
            f"| {learners[n]} | {', '.join(f'{x:.2f}' for x in v)} | {v.mean():.3f} |"
            for n, v in finals.items()
        ),
        "",
        f"Welch's t-test: t = {welch.statistic:.2f}, p = {welch.pvalue:.3f} "
        f"({'no significant difference' if welch.pvalue > 0.05 else 'they differ'} at 0.05).",
        "",
        f"SB3 runs: store `{target.dir.relative_to(args.scratch)}` under `{args.scratch}`.",
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    Path(__file__).with_name(f"learner_crosscheck-{args.experiment}.md").write_text(text)
    assert np.isfinite(welch.pvalue)


if __name__ == "__main__":
    main()
