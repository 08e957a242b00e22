"""The random reacher's LSTM (16): which reading of footnote 5 passes its reward check.

Footnote 5 gives "two LSTM layers of 128 units with 30% dropout"; where the dropout acts
and whether the LSTM predicts ``s_{t+1}`` or a change are not in the paper. The four
readings, in the order of their fidelity to the paper's text and its likely 2017 code:

1. ``between/direct``: dropout between the two layers (PyTorch's ``nn.LSTM(dropout=)``),
   ``s_{t+1}`` predicted outright (§3.2.2): what the store's LSTM (16) is;
2. ``inputs/direct``: dropout on every layer's inputs, a mask per step (Chainer's
   ``NStepLSTM``; Keras's ``LSTM(dropout=)`` drops the inputs too), ``s_{t+1}`` outright;
3. ``between/residual``: as 1, the LSTM predicting ``s_{t+1} − s_t``;
4. ``inputs/residual``: as 2, predicting the change.

THE RULE (committed before any of these fits ran; it reads the checks below alone, never
an agent):

- Screen: each reading is fitted with seed 0 on the store's demonstrations (τ^2k,
  800,000 transitions) at the paper's batch of 16 and the config's learning rate for
  ``SCREEN_EPOCHS`` epochs. After every epoch it is measured on the reward check's
  episodes (20 held-out expert episodes, 20 of random play, 20 standing still;
  :func:`rse.pipeline.reward_check.check_policies`):
  (a) the median held-out expert error ``‖s_{t+1} − prediction‖`` in eval mode (what the
  reward reads) and in train mode (dropout on, masks from ``torch.manual_seed(0)``);
  (b) the reward check of LSTM (16)'s reward (γ = 10, tanh ψ, no r_env).
  A reading *passes at an epoch* when (a) its eval-mode error is no more than its
  train-mode error and (b) its check passes
  (:func:`rse.pipeline.reward_check.check_passes`: the expert's 95% interval above
  random play's and standing still's, and its mean ahead of both by at least 1% of ψ's
  range). A reading *passes the screen* when it passes at the last screened epoch and at
  every epoch after its first pass.
- Pick: the first reading in the order above that passes the screen is fitted on to the
  paper's 50 epochs (resuming the screen's fit) and measured again. If it passes at 50
  epochs it becomes LSTM (16); if not, the next reading that passed the screen is fitted
  on to 50, and so on. If none passes at 50 epochs, LSTM (16) "fails its check" and no
  verdict rests on it; the tables below are the evidence.

Results go to ``benchmarks/lstm_readings-reacher_random.json`` (every epoch's
measurements, written as they come) and ``.md`` (the table).

    python benchmarks/lstm_readings.py --readings 1,3 &   # one process per core
    python benchmarks/lstm_readings.py --readings 2,4 &
    python benchmarks/lstm_readings.py --epochs 50 --readings N   # the pick, on to 50
    python benchmarks/lstm_readings.py --table
"""

from __future__ import annotations

import argparse
import fcntl
import json
import os
import tempfile
from pathlib import Path

import numpy as np
import torch

from rse import pipeline
from rse.configs import make_config
from rse.demos import Demos
from rse.models import fit_state_model
from rse.pages import LSTM_READINGS_EVERY_EPOCH
from rse.pipeline.expert_policy import ensure_expert, expert_for
from rse.pipeline.reward_check import (
    check_passes,
    check_policies,
    episode_errors,
    per_episode_reward,
)
from rse.pipeline.state_models import model_hyper
from rse.rewards import EstimatedReward
from rse.stats import bootstrap_interval

READINGS = {
    1: ("between/direct", {"dropout_at": "between", "residual": False}),
    2: ("inputs/direct", {"dropout_at": "inputs", "residual": False}),
    3: ("between/residual", {"dropout_at": "between", "residual": True}),
    4: ("inputs/residual", {"dropout_at": "inputs", "residual": True}),
}
SCREEN_EPOCHS = 5
HERE = Path(__file__).parent
OUT = HERE / "lstm_readings-reacher_random"
POLICIES = ("expert", "random", "still")


def held_out(config, store, scratch: Path) -> dict[str, Demos]:
    """The reward check's episodes, rolled out once and kept in ``scratch``."""
    paths = {k: scratch / f"check-{k}.npz" for k in POLICIES}
    if not all(p.exists() for p in paths.values()):
        expert = ensure_expert(config, store, progress=False).policy
        for k, (policy, seeds) in check_policies(config, expert).items():
            demos = (
                expert_for(config).held_out(config, store, policy, seeds, scratch)[0]
                if k == "expert"
                else pipeline.rollout(config, policy, seeds, progress=False)
            )
            demos.save(paths[k])
    return {k: Demos.load(p) for k, p in paths.items()}


def train_mode_errors(model, demos: Demos) -> np.ndarray:
    """``‖s_{t+1} − prediction‖`` with dropout on (one mask per transition)."""
    w, nxt, _ = demos.transitions(history=model.history_length)
    x, y = model.inputs_and_targets(w, None, nxt)
    torch.manual_seed(0)
    model.train()
    with torch.no_grad():
        pred = model(torch.from_numpy(x)).numpy()
    model.eval()
    return np.linalg.norm(y - pred, axis=1)


def measure(config, variant, model, rollouts: dict[str, Demos]) -> dict:
    reward = EstimatedReward(model, variant.psi, config.reward_scale(variant), 0.0)
    cells = {}
    for k, demos in rollouts.items():
        errors = episode_errors(config, model, demos)
        every, _ = per_episode_reward(config, reward, demos, errors)
        low, high = bootstrap_interval(every)
        cells[k] = {"mean": float(every.mean()), "low": low, "high": high}
    e = cells["expert"]
    cells["expert_first"] = bool(
        e["low"] > cells["random"]["high"] and e["low"] > cells["still"]["high"]
    )
    errs = np.concatenate([e for e, _ in episode_errors(config, model, rollouts["expert"])])
    return {
        "eval_error": float(np.median(errs)),
        "train_error": float(np.median(train_mode_errors(model, rollouts["expert"]))),
        "check": cells,
        "check_passes": check_passes(cells, variant.psi),
        "loss": model.hyper["losses"][-1],
    }


def passes(row: dict) -> bool:
    return row["eval_error"] <= row["train_error"] and row["check_passes"]


def screen_passed(rows: list[dict]) -> bool:
    """Passes at the last screened epoch and at every epoch after its first pass."""
    marks = [passes(r) for r in rows if r["epoch"] <= SCREEN_EPOCHS]
    if len(marks) < SCREEN_EPOCHS or not marks[-1]:
        return False
    first = marks.index(True)
    return all(marks[first:])


def pick(rows: list[dict], epochs: int = 50) -> tuple[int | None, list[str]]:
    """THE RULE's outcome from the measurements: the reading that becomes LSTM (16)
    (``None``: none passes) and, per reading in the rule's order, what decided it."""
    why = []
    for n, (name, _) in READINGS.items():
        mine = [r for r in rows if r["reading"] == n]
        if not screen_passed(mine):
            why.append(f"{n}. {name}: failed the screen")
            continue
        last = [r for r in mine if r["epoch"] == epochs]
        if not last:
            why.append(f"{n}. {name}: passed the screen; not yet fitted to {epochs} epochs")
            return None, why
        if passes(last[0]):
            why.append(f"{n}. {name}: passed the screen and passes at {epochs} epochs: the pick")
            return n, why
        why.append(f"{n}. {name}: passed the screen, fails at {epochs} epochs")
    return None, why


def summary(rows: list[dict], epochs: int = 50) -> str:
    """Markdown: one row per reading at its last fitted epoch, then the rule's outcome
    (a reading after the pick: screened only, the rule stops at the first that passes)."""
    lines = [
        "| reading | epochs fitted | error: eval / train (ratio; its worst epoch's) "
        "| reward per step: expert / random / still | passes (epochs it passed) |",
        "|---|---:|---|---|---|",
    ]
    for n, (name, _) in READINGS.items():
        mine = [r for r in rows if r["reading"] == n]
        if not mine:
            continue
        r = mine[-1]
        ratio = r["eval_error"] / r["train_error"]
        worst = max(x["eval_error"] / x["train_error"] for x in mine)
        cells = " / ".join(f"{r['check'][k]['mean']:.3f}" for k in POLICIES)
        lines.append(
            f"| {n}. {name} | {r['epoch']} "
            f"| {r['eval_error']:.3g} / {r['train_error']:.3g} ({ratio:.2f}; {worst:.2f}) "
            f"| {cells} | {'yes' if passes(r) else 'no'} "
            f"({sum(map(passes, mine))} of {len(mine)}) |"
        )
    chosen, why = pick(rows, epochs)
    if chosen:
        why += [
            f"{n}. {name}: screened only (the rule stops at the first reading that passes)"
            for n, (name, _) in READINGS.items()
            if n > chosen and any(r["reading"] == n for r in rows)
        ]
    outcome = (
        f"**The pick: reading {chosen}, {READINGS[chosen][0]}.**"
        if chosen
        else "**No reading passes yet.**"
    )
    return "\n".join([*lines, "", *(f"- {w}" for w in why), "", outcome]) + "\n"


def recorded() -> list[dict]:
    path = OUT.with_suffix(".json")
    return json.loads(path.read_text()) if path.exists() else []


def record(row: dict) -> None:
    path = OUT.with_suffix(".json")
    with open(Path(tempfile.gettempdir()) / "rse-lstm-readings.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        rows = json.loads(path.read_text()) if path.exists() else []
        rows = [r for r in rows if (r["reading"], r["epoch"]) != (row["reading"], row["epoch"])]
        rows.append(row)
        rows.sort(key=lambda r: (r["reading"], r["epoch"]))
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(rows, indent=1) + "\n")
        os.replace(tmp, path)


def table() -> str:
    rows = json.loads(OUT.with_suffix(".json").read_text())
    lines = [
        "| reading | epoch | loss | error: eval / train "
        "| reward per step: expert / random / still (95% intervals) | check passes | passes |",
        "|---|---:|---:|---|---|---|---|",
    ]
    for r in rows:
        cells = " / ".join(
            f"{c['mean']:.3g} [{c['low']:.3g}, {c['high']:.3g}]"
            for k, c in ((k, r["check"][k]) for k in POLICIES)
        )
        lines.append(
            f"| {r['reading']}. {READINGS[r['reading']][0]} | {r['epoch']} | {r['loss']:.3g} "
            f"| {r['eval_error']:.3g} / {r['train_error']:.3g} | {cells} "
            f"| {'yes' if r['check_passes'] else 'no'} | {'yes' if passes(r) else 'no'} |"
        )
    verdicts = []
    for n, (name, _) in READINGS.items():
        mine = [r for r in rows if r["reading"] == n]
        if len(mine) >= SCREEN_EPOCHS:
            verdicts.append(
                f"- {n}. {name}: screen {'passed' if screen_passed(mine) else 'failed'}"
            )
    return (
        "\n".join(
            [summary(rows), f"{LSTM_READINGS_EVERY_EPOCH} (the screen's first, then on to 50):", ""]
            + [*lines, "", *verdicts]
        )
        + "\n"
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--readings", default="1,2,3,4")
    p.add_argument("--epochs", type=int, default=SCREEN_EPOCHS)
    p.add_argument(
        "--scratch",
        type=Path,
        default=HERE / "lstm_readings-work",
        help="the fits' checkpoints (committed between sessions) and the check's episodes",
    )
    p.add_argument("--table", action="store_true", help="write the table only")
    args = p.parse_args()
    if args.table:
        OUT.with_suffix(".md").write_text(table())
        print(table())
        return
    torch.set_num_threads(1)
    config = make_config("reacher_random", "default")
    store = pipeline.store_for(config, "default", pipeline.DEFAULT_RESULTS)
    args.scratch.mkdir(parents=True, exist_ok=True)
    rollouts = held_out(config, store, args.scratch)
    demos = Demos.load(store.demos_path)
    spec = next(s for s in config.state_models if s.name == "lstm")
    variant = next(v for v in config.variants if v.name == "lstm")
    base = model_hyper(config, spec)
    for n in (int(r) for r in args.readings.split(",")):
        name, reading = READINGS[n]
        checkpoint = args.scratch / f"reading-{n}.pt"
        done = {r["epoch"] for r in recorded() if r["reading"] == n}
        for epoch in range(1, args.epochs + 1):
            if epoch in done:  # measured; the fit resumes past it
                continue
            model = fit_state_model(
                "lstm",
                demos,
                seed=0,
                progress=False,
                checkpoint=checkpoint,
                **{**base, **reading, "epochs": epoch},
            )
            if len(model.hyper["losses"]) != epoch:  # a checkpoint past this epoch
                raise RuntimeError(f"{checkpoint}: holds {len(model.hyper['losses'])} epochs")
            row = {"reading": n, "epoch": epoch, **measure(config, variant, model, rollouts)}
            record(row)
            print(
                name,
                epoch,
                {k: row[k] for k in ("loss", "eval_error", "train_error")},
                "passes",
                passes(row),
                flush=True,
            )
            model.save(args.scratch / f"reading-{n}-epoch{epoch}.pt")


if __name__ == "__main__":
    main()
