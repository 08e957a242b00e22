"""``rse verify``: retrain a stored run exactly as it was trained and compare its
``result.json`` byte for byte.

A run is reproduced bitwise only as it was trained: in the same batch of agents (a
batched DDPG learner's GEMMs round differently with other batch-mates), in the same
order, by the same code, on a processor of the same SIMD level (float kernels round
their last bits differently on another). The run's result records its batch
(``batch_runs``, in order) and its provenance the commit and the processor. Verifying
copies the store's inputs of the run (the expert, the demonstrations, the state models,
the reward check) into a scratch store, checks the recorded commit out into a scratch
worktree (or uses the code in this checkout, ``code="current"``), trains the batch there
and compares every run of it with the stored one.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from rse.configs import ExperimentConfig
from rse.errors import RseInputError
from rse.store import REPO_ROOT, ResultsStore, cpu_description
from rse.store_layout import DEMOS, EXPERT, RESULT_FILE, REWARD_CHECK, model_key

#: the code a run is retrained with: the commit its provenance records, or this checkout
CODE = ("recorded", "current")


@dataclasses.dataclass(frozen=True)
class Verification:
    """The outcome for one stored run: ``same`` when the retrained ``result.json`` has
    the stored one's bytes; otherwise ``difference`` names the first differing value."""

    name: str
    same: bool
    difference: str | None
    commit: str
    recorded_cpu: str
    cpu: str


def batch_of(store: ResultsStore, name: str) -> list[str]:
    """The runs ``name`` was trained with, in their order (``batch_runs``; a run trained
    alone: itself)."""
    result = store.result(name)
    runs = result.get("batch_runs") or [name]
    if name not in runs:
        raise RseInputError(f"{store.path(name)}: its batch_runs do not name it")
    return list(runs)


def batches(store: ResultsStore, names: list[str]) -> list[list[str]]:
    """The distinct batches of ``names`` (each once, in first-seen order)."""
    out: list[list[str]] = []
    for name in names:
        batch = batch_of(store, name)
        if batch not in out:
            out.append(batch)
    return out


def cost_s(store: ResultsStore, batch: list[str]) -> float:
    """The batch's recorded wall time (its provenance: the batch's, shared by its runs)."""
    return float(store.provenance(batch[0]).get("wall_time_s") or 0.0)


def first_difference(a: Any, b: Any, where: str = "") -> str | None:
    """The first place where two JSON values differ, as ``path: a ≠ b``, or ``None``."""
    if type(a) is not type(b):
        return f"{where or '.'}: {a!r} ≠ {b!r}"
    if isinstance(a, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                return f"{where}.{k}: present in one only"
            d = first_difference(a[k], b[k], f"{where}.{k}")
            if d:
                return d
        return None
    if isinstance(a, list):
        if len(a) != len(b):
            return f"{where}: {len(a)} ≠ {len(b)} items"
        for i, (x, y) in enumerate(zip(a, b)):
            d = first_difference(x, y, f"{where}[{i}]")
            if d:
                return d
        return None
    return None if a == b else f"{where or '.'}: {a!r} ≠ {b!r}"


@dataclasses.dataclass
class _Worktree:
    path: Path

    def remove(self) -> None:
        subprocess.run(
            ["git", "worktree", "remove", "--force", str(self.path)],
            cwd=REPO_ROOT,
            capture_output=True,
        )


def _code(commit: str, code: str, scratch: Path) -> tuple[Path, _Worktree | None]:
    if code == "current":
        return REPO_ROOT, None
    if commit.endswith("-dirty") or commit == "unknown":
        raise RseInputError(
            f"the run was trained by uncommitted code ({commit}): verify it with --code current"
        )
    path = scratch / f"code-{commit[:12]}"
    if not path.exists():
        proc = subprocess.run(
            ["git", "worktree", "add", "--detach", str(path), commit],
            cwd=REPO_ROOT,
            capture_output=True,
            text=True,
        )
        if proc.returncode:
            raise RseInputError(f"cannot check out commit {commit}: {proc.stderr.strip()}")
    return path, _Worktree(path)


_DRIVER = """
import json, shutil, sys
from pathlib import Path
from rse import pipeline
from rse.configs import PROFILES, make_config
from rse.pipeline.training import train_task
experiment, profile, root, store_dir, batched, runs, source, inputs = json.loads(sys.argv[1])
config_hash = store_dir.rsplit("-", 1)[-1]
# the profile whose config has the store's hash (a profile renamed since keeps its hash)
names = [profile] + [p for p in PROFILES[experiment] if p != profile]
found = [p for p in names if make_config(experiment, p).hash() == config_hash]
if not found:
    sys.exit(f"no profile of this code's {experiment} makes the store's config {config_hash}")
config = make_config(experiment, found[0])
store = pipeline.store_for(config, found[0], root)
for name in inputs:  # the run's inputs, as stored
    if (Path(source) / name).is_dir():
        shutil.copytree(Path(source) / name, store.path(name))
by = {v.name: v for v in config.variants}
train_task(config, store, [(by[v], s) for v, s in runs], batched, False)
print(store.dir)
"""


def verify_batch(
    config: ExperimentConfig,
    profile: str,
    store: ResultsStore,
    batch: list[str],
    scratch: Path,
    code: str = "recorded",
) -> list[Verification]:
    """Retrain ``batch`` (:func:`batch_of`) into a store under ``scratch`` with the
    recorded commit's code (``code="recorded"``) or this checkout's, and compare each
    run's ``result.json`` with the stored one, byte for byte."""
    if code not in CODE:
        raise RseInputError(f"--code must be one of {', '.join(CODE)}, got {code!r}")
    prov = store.provenance(batch[0])
    commit = str(prov.get("git_commit", "unknown"))
    root = scratch / "results"
    shutil.rmtree(root, ignore_errors=True)  # a fresh scratch store each time
    inputs = [EXPERT, DEMOS, REWARD_CHECK, *(model_key(m.name) for m in config.state_models)]
    source, worktree = _code(commit, code, scratch)
    try:
        runs = [(Path(n).parent.as_posix(), int(Path(n).name.split("-")[1])) for n in batch]
        batched = "batch_runs" in store.result(batch[0])
        args = [config.experiment, profile, str(root), store.dir.name, batched, runs]
        args += [str(store.dir.resolve()), inputs]
        env = {**os.environ, "PYTHONPATH": str(source)}
        proc = subprocess.run(
            [sys.executable, "-c", _DRIVER, json.dumps(args)],
            cwd=source,
            env=env,
            capture_output=True,
            text=True,
        )
        if proc.returncode:
            tail = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
            raise RseInputError(f"retraining {batch[0]}'s batch failed: {tail}")
    finally:
        if worktree is not None:
            worktree.remove()
    made = Path(proc.stdout.strip().splitlines()[-1])  # the store it trained into
    out = []
    for name in batch:
        mine = (made / name / RESULT_FILE).read_bytes()
        stored = (store.path(name) / RESULT_FILE).read_bytes()
        diff = None
        if mine != stored:
            diff = first_difference(json.loads(stored), json.loads(mine)) or "bytes differ"
        out.append(
            Verification(
                name,
                mine == stored,
                diff,
                commit if code == "recorded" else f"this checkout (recorded {commit})",
                str(prov.get("cpu", "unrecorded")),
                cpu_description(),
            )
        )
    return out


def report_lines(results: list[Verification]) -> Iterator[str]:
    for r in results:
        if r.same:
            yield f"  bitwise   {r.name}"
        else:
            yield f"  DIFFERS   {r.name}: {r.difference}"
    if results and not all(r.same for r in results):
        r = results[0]
        yield (
            f"  (code: {r.commit}; trained on {r.recorded_cpu}, retrained on {r.cpu}: "
            "another SIMD level rounds float kernels' last bits differently)"
        )
