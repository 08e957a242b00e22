"""Where, when and by what code a step was made: the provenance every stored step
keeps (``provenance.json``), and the processor's description."""

from __future__ import annotations

import functools
import hashlib
import os
import platform
import subprocess
import time
from pathlib import Path
from typing import Any

REPO_ROOT = Path(__file__).resolve().parent.parent


def shown_path(path: str | os.PathLike) -> str:
    """A path as pages and logs show it: relative to the repository when inside it (a
    page never shows the folders of the machine that built it), else as given."""
    path = Path(path)
    try:
        return str(path.resolve().relative_to(REPO_ROOT))
    except ValueError:
        return str(path)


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


@functools.cache
def process_commit() -> str:
    """:func:`git_commit` of the code this process runs, read once, on first use (so
    that ``import rse`` starts no subprocess). A step reads it as it starts
    (:meth:`rse.store.ResultsStore.writing`), so its provenance records the code that
    ran, not the working tree at the end of the run."""
    return git_commit()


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
    dirty = "-dirty" if process_commit().endswith("-dirty") else ""
    locks = ",".join(_lock_hash(name) for name in LOCKS)
    return f"rse tree {tree[:12]}{dirty}, locks {locks}"


#: the lock files ``make venv`` installs from, hashed into every run's provenance
LOCKS = (
    "environment.lock",
    "environment-mario.lock",
    "environment-ray.lock",
    "environment-extras.lock",
)


def _lock_hash(name: str = "environment.lock") -> str:
    lock = REPO_ROOT / name
    if not lock.is_file():
        return "unknown"
    return hashlib.sha256(lock.read_bytes()).hexdigest()[:16]


@functools.cache
def process_code_version() -> str:
    """:func:`code_version` of the code this process runs, read once, on first use (as
    :func:`process_commit`)."""
    return code_version()


def provenance(wall_time_s: float) -> dict[str, Any]:
    """Commit, lock hashes, versions and wall time of a run."""
    import gymnasium
    import numpy
    import stable_baselines3
    import torch

    return {
        "git_commit": process_commit(),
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
