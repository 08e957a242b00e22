"""The results store: one folder per finished run, written atomically.

Layout::

    <root>/<experiment>/<profile>-<config hash>/<name>/

where ``name`` is a run (``<reward variant>/seed-<k>``) or a shared artifact
(``expert``, ``models/gm_2k``, ...). A folder is built under a hidden temporary name and
renamed into place only when complete, so a killed run leaves nothing that looks
finished; the next invocation removes the leftover and redoes the run.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import platform
import shutil
import subprocess
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

RESULT_FILE = "result.json"

# -- the names of the pipeline's steps in a store (their one spelling) ------------------

#: the expert (its policy or videos, and the score references)
EXPERT = "expert"
#: the demonstrations (the ``.npz``, committed, and its checksum)
DEMOS = "demos"
DEMOS_FILE = "demos.npz"
#: a run checkpoint's counters, episodes and env logs (``rse.resume``)
CHECKPOINT_STATE_FILE = "state.json"
#: beside a re-recorded ``.npz``: why it is not the recording the store was made from
#: (``rse.experiments.re_record_demos``)
RE_RECORDED_FILE = "re_recorded.json"
#: the reward check of every estimated reward (``rse.experiments.ensure_reward_check``)
REWARD_CHECK = "checks/rewards"


def model_key(name: str) -> str:
    """A fitted state model: ``models/<name>``."""
    return f"models/{name}"


def run_key(variant: str, seed: int) -> str:
    """One curve: ``<reward variant>/seed-<seed>``."""
    return f"{variant}/seed-{seed}"


PROVENANCE_FILE = "provenance.json"
REPO_ROOT = Path(__file__).resolve().parent.parent


def git_commit() -> str:
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=REPO_ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "--", "rse"],
            cwd=REPO_ROOT,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        return commit + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


#: The commit of the code this process imported (provenance records the code that ran,
#: not the working tree at the end of the run).
COMMIT_AT_IMPORT = git_commit()


def code_version() -> str:
    """What decides whether two processes run the same code: the git tree of ``rse/``
    (``-dirty`` with uncommitted changes there) and the hashes of the lock files. Two
    commits that differ only in the book, tests or benchmarks give the same version."""
    try:
        tree = subprocess.run(
            ["git", "rev-parse", "HEAD:rse"],
            cwd=REPO_ROOT,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        tree = "unknown"
    dirty = "-dirty" if COMMIT_AT_IMPORT.endswith("-dirty") else ""
    locks = ",".join(_lock_hash(name) for name in LOCKS)
    return f"rse tree {tree[:12]}{dirty}, locks {locks}"


#: the lock files ``make venv`` installs from, hashed into every run's provenance
LOCKS = ("environment.lock", "environment-mario.lock", "environment-ray.lock")


def _lock_hash(name: str = "environment.lock") -> str:
    lock = REPO_ROOT / name
    if not lock.is_file():
        return "unknown"
    return hashlib.sha256(lock.read_bytes()).hexdigest()[:16]


#: :func:`code_version` of the code this process imported
CODE_AT_IMPORT = code_version()


def provenance(wall_time_s: float) -> dict[str, Any]:
    """Commit, lock hashes, versions and wall time of a run."""
    import gymnasium
    import numpy
    import stable_baselines3
    import torch

    return {
        "git_commit": COMMIT_AT_IMPORT,
        "environment_lock_sha256": _lock_hash(),
        "lock_sha256": {name: _lock_hash(name) for name in LOCKS},
        "python": platform.python_version(),
        "versions": {
            "torch": torch.__version__,
            "numpy": numpy.__version__,
            "gymnasium": gymnasium.__version__,
            "stable_baselines3": stable_baselines3.__version__,
        },
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "cpu": cpu_description(),
        "node": platform.node(),
        "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "wall_time_s": round(wall_time_s, 2),
    }


def cpu_description() -> str:
    """The processor's model and the SIMD levels numpy dispatches to on it (e.g.
    ``"AMD EPYC; numpy X86_V3"``): floating-point results of numpy and torch kernels
    differ between levels, so a rollout recorded on one may not repeat bitwise on another."""
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        from numpy._core._multiarray_umath import __cpu_features__ as features

        levels = [f for f in ("X86_V2", "X86_V3", "X86_V4") if features.get(f)]
        simd = f"; numpy {levels[-1]}" if levels else ""
    except ImportError:  # a numpy without the table
        simd = ""
    return model + simd


def write_json(path: Path, obj: Any) -> None:
    """Write JSON atomically (a temporary file of its own, then rename)."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(json.dumps(obj, indent=1, sort_keys=True) + "\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _pid_alive(tmp: Path) -> bool:
    """Whether the process that owns a temporary run folder (``...-<pid>``) still lives."""
    try:
        pid = int(tmp.name.rsplit("-", 1)[1])
        os.kill(pid, 0)
    except (ValueError, IndexError, ProcessLookupError):
        return False
    except PermissionError:
        return True
    return True


@dataclass(frozen=True)
class RunStatus:
    """A step's state, with a finished run's wall time (its provenance's: for a run
    trained in a batch, the batch's) and how many runs shared that time."""

    name: str
    state: str  # "done", "running", "interrupted" (redone on the next run) or "pending"
    wall_time_s: float | None = None
    batch: int = 1
    #: an unfinished run's checkpoint: the steps the next run resumes from
    checkpoint_steps: int | None = None

    @property
    def wall_share_s(self) -> float:
        """This run's share of the wall time it was trained in: its own, or its batch's
        over the runs in the batch (0 if not finished)."""
        return (self.wall_time_s or 0.0) / self.batch


class ResultsStore:
    """One experiment's folder of one profile and config (see the module docstring)."""

    def __init__(self, root: str | os.PathLike, experiment: str, profile: str, config_hash: str):
        self.root = Path(root)
        self.dir = self.root / experiment / f"{profile}-{config_hash}"

    def path(self, name: str) -> Path:
        return self.dir / name

    @property
    def demos_path(self) -> Path:
        """The demonstrations file of the :data:`DEMOS` step."""
        return self.path(DEMOS) / DEMOS_FILE

    def is_done(self, name: str) -> bool:
        return (self.path(name) / RESULT_FILE).is_file()

    def result(self, name: str) -> dict[str, Any]:
        return json.loads((self.path(name) / RESULT_FILE).read_text())

    def checkpoint_path(self, name: str) -> Path:
        """Where a run in progress keeps its checkpoint (:mod:`rse.resume`; committed
        while the run is unfinished, so that another session resumes it)."""
        return self.dir / "checkpoints" / name

    def provenance(self, name: str) -> dict[str, Any]:
        """Where and when a finished step was made (:func:`provenance`)."""
        return json.loads((self.path(name) / PROVENANCE_FILE).read_text())

    def _tmp_prefix(self, name: str) -> str:
        return f".tmp-{Path(name).name}-"

    @contextlib.contextmanager
    def writing(self, name: str) -> Iterator[Path]:
        """Yield an empty temporary folder; on success it becomes ``path(name)``.

        The body must write ``result.json`` (via :meth:`finish`); on any exception or
        signal the temporary folder is removed, and after a ``kill -9`` it is left with a
        ``.tmp-`` name that :meth:`is_done` ignores and the next call removes. The
        provenance's wall time is the body's, plus a result's ``earlier_wall_time_s``
        (a run resumed from a checkpoint: :mod:`rse.resume`).
        """
        start = time.time()
        with self._building(name) as tmp:
            yield tmp
            if not (tmp / RESULT_FILE).is_file():
                raise RuntimeError(f"run {name} finished without writing {RESULT_FILE}")
            earlier = json.loads((tmp / RESULT_FILE).read_text()).get("earlier_wall_time_s", 0)
            write_json(tmp / PROVENANCE_FILE, provenance(time.time() - start + earlier))

    def adopt(self, name: str, files: dict[str, bytes]) -> None:
        """Store a folder finished elsewhere (a worker of another machine,
        :mod:`rse.cluster`) as ``path(name)``, with the same atomic write as
        :meth:`writing`: ``files`` maps paths inside the folder to their bytes and must
        hold its ``result.json`` and the ``provenance.json`` of the process that made it
        (kept as it is)."""
        for required in (RESULT_FILE, PROVENANCE_FILE):
            if required not in files:
                raise ValueError(f"run {name}: no {required} among the files to store")
        with self._building(name) as tmp:
            for rel, data in files.items():
                target = (tmp / rel).resolve()
                if tmp.resolve() not in target.parents:
                    raise ValueError(f"run {name}: file path {rel!r} leaves its folder")
                target.parent.mkdir(parents=True, exist_ok=True)
                target.write_bytes(data)

    @contextlib.contextmanager
    def _building(self, name: str) -> Iterator[Path]:
        """A temporary folder that becomes ``path(name)`` when the body returns and is
        removed when it raises; stale ones of dead processes are removed first."""
        final = self.path(name)
        final.parent.mkdir(parents=True, exist_ok=True)
        for stale in final.parent.glob(self._tmp_prefix(name) + "*"):
            if not _pid_alive(stale):
                shutil.rmtree(stale, ignore_errors=True)
        tmp = final.parent / f"{self._tmp_prefix(name)}{os.getpid()}"
        tmp.mkdir()
        try:
            yield tmp
            if final.exists():
                shutil.rmtree(final)
            os.rename(tmp, final)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise

    def commits(self, names: list[str]) -> list[str]:
        """The git commits that produced the finished ``names`` (from their provenance)."""
        found = {
            json.loads((self.path(n) / PROVENANCE_FILE).read_text())["git_commit"]
            for n in names
            if self.is_done(n)
        }
        return sorted(found)

    @staticmethod
    def finish(tmp: Path, result: dict[str, Any]) -> None:
        write_json(tmp / RESULT_FILE, result)

    def status(self, names: list[str]) -> list[RunStatus]:
        out = []
        for name in names:
            p = self.path(name)
            if self.is_done(name):
                prov = json.loads((p / PROVENANCE_FILE).read_text())
                batch = int(self.result(name).get("batch", 1))
                out.append(RunStatus(name, "done", prov.get("wall_time_s"), batch))
            else:
                tmps = list(p.parent.glob(self._tmp_prefix(name) + "*"))
                running = any(_pid_alive(t) for t in tmps)
                state = "running" if running else "interrupted" if tmps else "pending"
                checkpoint = self.checkpoint_path(name) / CHECKPOINT_STATE_FILE
                steps = (
                    json.loads(checkpoint.read_text())["num_timesteps"]
                    if checkpoint.is_file()
                    else None
                )
                out.append(RunStatus(name, state, checkpoint_steps=steps))
        return out


def config_hash(config: dict[str, Any]) -> str:
    """Eight hex digits of the sha256 of a config's canonical JSON."""
    blob = json.dumps(config, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:8]
