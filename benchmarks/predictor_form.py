"""The paper's direct predictors against our residual ones, by the reward check.

For an experiment with next-state predictors (``reacher_random``, ``mover``), run the
pipeline's steps up to the reward check (expert, demonstrations, models, check; no
agent) for the profile's config as it is (into the results store) and with
``predictor_residual`` flipped (into ``--scratch``), and
print both checks side by side: the mean per-step estimated reward (95% bootstrap
interval over episodes) on held-out expert episodes, on their moving phase, on a
random policy and on standing still. Writes ``benchmarks/predictor_form-<experiment>.md``.

    python benchmarks/predictor_form.py mover --profile default
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import torch

from rse import pipeline
from rse.configs import make_config

COLUMNS = ("expert", "expert_moving", "random", "still")


def check(config, profile: str, results: Path) -> dict:
    store = pipeline.store_for(config, profile, results)
    return pipeline.prepare(config, store), store


def share_expert_and_demos(source, target) -> None:
    """Copy the finished expert and demonstrations of store ``source`` into store
    ``target`` (a config that differs only in its predictors has the same ones)."""
    import shutil

    from rse.store_layout import DEMOS, EXPERT

    for name in (EXPERT, DEMOS):
        if source.is_done(name) and not target.is_done(name):
            shutil.copytree(source.path(name), target.path(name))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("experiment")
    p.add_argument("--profile", default="default")
    p.add_argument("--results", type=Path, default=pipeline.DEFAULT_RESULTS)
    p.add_argument(
        "--scratch",
        type=Path,
        default=Path("/tmp/rse-predictor-form"),
        help="results root of the other form (its store is not the profile's)",
    )
    args = p.parse_args()
    torch.set_num_threads(1)
    config = make_config(args.experiment, args.profile)
    forms = {config.predictor_residual: config}
    forms[not config.predictor_residual] = dataclasses.replace(
        config, predictor_residual=not config.predictor_residual
    )
    stores: list[str] = []
    lines = [
        f"`{args.experiment}` at `{args.profile}`: mean estimated reward per step (ψ of the "
        "model's error, no r_env), 95% bootstrap interval over episodes; 'expert first' = "
        "the held-out expert's interval lies above random play's and standing still's.",
        "",
        "| reward | predictor | " + " | ".join(COLUMNS) + " | expert first | final loss |",
        "|---|---|" + "---|" * (len(COLUMNS) + 2),
    ]
    for residual in (False, True):
        cfg = forms[residual]
        root = args.results if cfg is config else args.scratch
        if cfg is not config:  # the expert and demonstrations do not depend on the form
            source = pipeline.store_for(config, args.profile, args.results)
            share_expert_and_demos(source, pipeline.store_for(cfg, args.profile, root))
        result, store = check(cfg, args.profile, root)
        for variant, cells in result["rewards"].items():
            model = next(v.model for v in cfg.variants if v.name == variant)
            loss = store.result(f"models/{model}")["losses"][-1]
            row = [
                f"{cells[c]['mean']:.3g} [{cells[c]['low']:.3g}, {cells[c]['high']:.3g}]"
                for c in COLUMNS
            ]
            form = "residual s_t + h(·)" if residual else "direct h(·) (paper)"
            lines.append(
                f"| {variant} | {form} | " + " | ".join(row) + f" | {cells['expert_first']} "
                f"| {loss:.3g} |"
            )
        where = store.dir.relative_to(root)
        stores.append(
            f"{'residual' if residual else 'direct'}: store `{where}` under `{root.name}`"
        )
    # one table for both forms, then where each form's store is
    text = "\n".join([*lines, "", *(f"{w}\n" for w in stores)]) + "\n"
    print(text)
    Path(__file__).with_name(f"predictor_form-{args.experiment}.md").write_text(text)


if __name__ == "__main__":
    main()
