"""The Ray backend of :func:`rse.pipeline.run.run_experiment` (``--backend ray``).

Each pending task (one agent run, or one batch of DDPG runs) becomes a Ray task with
``num_cpus=1`` and the memory it needs (:func:`rse.pipeline.planning.task_memory_bytes`). No
filesystem is shared: the driver sends every finished artifact of the store that a run
reads (the expert, the demonstrations, the state models: everything but the runs) to
the object store once; a worker rebuilds them in a scratch store of its own, trains, and
returns the finished run folders' files; the driver writes each with
:meth:`rse.store.ResultsStore.adopt`, the same atomic write as a local run. So the store
on the driver stays the one source of truth: a worker that dies (a node lost, a SIGKILL)
leaves nothing in it, and Ray runs its task again (``max_retries``); a driver killed and
restarted skips what finished.

Every node must run the driver's code: a task refuses to run (and the driver stops with
one error line) when its node's package or locks differ from the driver's
(:func:`rse.store.code_version`: the git tree of ``rse/`` and the lock hashes, so a
commit that changes only the book does not count). Ray is imported only
here, and only when the backend is used.
"""

from __future__ import annotations

import os
import select
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from rse.errors import RseInputError

#: how often Ray reruns a task whose worker died (system failures, not exceptions)
MAX_RETRIES = 3
#: the prefix of a worker's scratch folder under its temporary directory:
#: ``rse-task-<config hash>-<pid>-…``
SCRATCH_PREFIX = "rse-task-"
#: environment variables a worker gets from the driver (headless pygame, hashing)
WORKER_ENV = ("SDL_VIDEODRIVER", "PYTHONHASHSEED")


def _import_ray():
    try:
        import ray
    except ImportError:
        raise RseInputError(
            "--backend ray needs Ray: `make venv` installs it (environment-ray.lock)"
        ) from None
    return ray


def _check_reachable(address: str) -> None:
    """A ``host:port`` address must accept a connection (Ray itself would retry for
    minutes before failing)."""
    if address in ("auto", "local") or address.startswith("ray://"):
        return  # Ray's own names: this machine's cluster, a new local one, Ray Client
    host, _, port = address.rpartition(":")
    try:
        with socket.create_connection((host or "127.0.0.1", int(port)), timeout=5):
            pass
    except (OSError, ValueError) as e:
        raise RseInputError(f"no Ray cluster at --address {address!r} ({e})") from None


def connect(address: str | None) -> bool:
    """Join the cluster at ``address`` (``"auto"``: the one this machine belongs to),
    start a local one (``None``), or use the one this process already joined. Returns
    whether this call started the connection (and so should end it)."""
    ray = _import_ray()
    if ray.is_initialized():
        return False
    env = {k: os.environ[k] for k in WORKER_ENV if k in os.environ}
    kwargs: dict[str, Any] = {
        "include_dashboard": False,
        "log_to_driver": False,
        "runtime_env": {"env_vars": env},
    }
    if address is not None:
        _check_reachable(address)
        kwargs["address"] = address
    else:
        # Ray runs its workers at nice 15, below every other process: on a machine of
        # its own that is harmless, but on this one a local run would wait behind
        # anything else running. A local cluster's workers run at the driver's priority,
        # as the local pool's processes do (unless RAY_worker_niceness says otherwise).
        os.environ.setdefault("RAY_worker_niceness", "0")
    try:
        ray.init(**kwargs)
    except (ConnectionError, RuntimeError, ValueError) as e:
        where = address or "a local cluster"
        raise RseInputError(f"cannot start or join Ray at {where}: {e}") from None
    if address is None:  # a cluster of our own: it must not outlive a killed driver
        _start_watchdog()
    return True


def _start_watchdog(wait_s: float = 60.0) -> None:
    """Start :mod:`rse.watchdog` over this process and wait (up to ``wait_s``) until it
    has noted the cluster's processes."""
    global _WATCHDOG
    from rse import watchdog

    _WATCHDOG = subprocess.Popen(
        [
            sys.executable,
            watchdog.__file__,
            str(os.getpid()),
            str(watchdog.start_time(os.getpid())),
        ],
        start_new_session=True,  # a kill of the driver's group leaves it to clean up
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    ready, _, _ = select.select([_WATCHDOG.stdout], [], [], wait_s)
    said = _WATCHDOG.stdout.readline().strip() if ready else ""
    _WATCHDOG.stdout.close()
    if said != watchdog.READY:
        warnings.warn(
            f"the Ray cluster's watchdog did not start within {wait_s:.0f} s: a kill -9 of"
            " this driver may leave the cluster's processes running",
            stacklevel=3,
        )


#: the :mod:`rse.watchdog` of the local cluster :func:`connect` started, if any
_WATCHDOG: subprocess.Popen | None = None


def pack(store, skip: Sequence[str]) -> dict[str, bytes]:
    """Every file of the store's finished folders, by path inside the store, except the
    folders under the top-level names ``skip`` (the runs) and temporary ones."""
    files: dict[str, bytes] = {}
    for path in sorted(store.dir.rglob("*")):
        rel = path.relative_to(store.dir)
        if (
            not path.is_file()
            or rel.parts[0] in skip
            or any(p.startswith(".tmp-") for p in rel.parts)
        ):
            continue
        files[rel.as_posix()] = path.read_bytes()
    return files


def _unpack(root: Path, files: dict[str, bytes]) -> None:
    for rel, data in files.items():
        target = root / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)


def _folder(path: Path) -> dict[str, bytes]:
    return {p.relative_to(path).as_posix(): p.read_bytes() for p in path.rglob("*") if p.is_file()}


class CommitMismatch(RuntimeError):
    """A worker's node runs other code than the driver."""


def train_remote(
    config, store, artifacts: dict[str, bytes], runs: list, batched: bool, code: str
) -> dict[str, dict[str, bytes]]:
    """The body of one Ray task: rebuild the driver's ``store``'s artifacts in a scratch
    folder, train ``runs`` (``(variant, seed)``) there
    (:func:`rse.pipeline.training.train_task`), and return each finished run's files by
    its store name. The scratch folder is removed, whatever happens; one left
    by a killed worker is removed by the next task on its node
    (:func:`remove_stale_scratch`)."""
    import platform

    from rse.pipeline.training import train_task
    from rse.store import process_code_version, process_commit

    if process_code_version() != code:
        raise CommitMismatch(
            f"node {platform.node()} runs other code ({process_code_version()}, commit "
            f"{process_commit()[:12]}) than the driver ({code}): check out the driver's "
            "commit on every node"
        )
    remove_stale_scratch()
    scratch = Path(tempfile.mkdtemp(prefix=f"{SCRATCH_PREFIX}{config.hash()}-{os.getpid()}-"))
    try:
        store = store.under(scratch)
        _unpack(store.dir, artifacts)
        names = train_task(config, store, runs, batched, progress=False)
        return {n: _folder(store.path(n)) for n in names}
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def remove_stale_scratch(root: str | os.PathLike | None = None) -> list[Path]:
    """Remove the scratch folders (``rse-task-<hash>-<pid>-…`` under ``root``, the
    temporary directory by default) whose worker process is gone; returns them."""
    from rse.atomic_write import writer_alive

    removed = []
    for folder in Path(root or tempfile.gettempdir()).glob(f"{SCRATCH_PREFIX}*"):
        parts = folder.name[len(SCRATCH_PREFIX) :].split("-")  # hash, pid, mkdtemp's
        if len(parts) >= 3 and not writer_alive(parts[1]):
            shutil.rmtree(folder, ignore_errors=True)
            removed.append(folder)
    return removed


def cluster_cpus() -> int:
    """The cluster's CPUs (to size the DDPG batches)."""
    ray = _import_ray()
    return max(1, int(ray.cluster_resources().get("CPU", 1)))


def run_tasks(
    config,
    store,
    tasks: Sequence[tuple[list, bool]],
    memory: Sequence[int],
    log: Callable[[str], None] = print,
    progress: bool = True,
) -> None:
    """Run ``tasks`` (``(runs, batched)`` as :func:`rse.pipeline.planning.plan_tasks`
    builds them) as Ray tasks needing ``memory[i]`` bytes each, and store every run as
    its task returns. Raises :class:`rse.errors.RseInputError` when a task needs more
    memory than any node has, or a node runs other code; ``RuntimeError`` naming the
    runs whose tasks failed (the others are stored)."""
    from tqdm.auto import tqdm

    from rse.store import process_code_version
    from rse.store_layout import run_key

    ray = _import_ray()
    nodes = [n for n in ray.nodes() if n.get("Alive")]
    largest = max((n["Resources"].get("memory", 0) for n in nodes), default=0)
    for (runs, _), need in zip(tasks, memory):
        if need > largest:
            names = ", ".join(run_key(v.name, s) for v, s in runs)
            raise RseInputError(
                f"{names} needs {need / 2**30:.1f} GiB of memory; the largest node of the "
                f"cluster has {largest / 2**30:.1f} GiB for tasks"
            )
    remote = ray.remote(train_remote)
    variants = sorted({v.name.split("/")[0] for v in config.variants})
    artifacts = ray.put(pack(store, skip=variants))
    pending = {}
    for (runs, batched), need in zip(tasks, memory):
        ref = remote.options(num_cpus=1, memory=need, max_retries=MAX_RETRIES).remote(
            config, store, artifacts, runs, batched, process_code_version()
        )
        pending[ref] = [run_key(v.name, s) for v, s in runs]
    total = sum(len(n) for n in pending.values())
    failed: list[str] = []
    bar = tqdm(total=total, desc=f"{config.experiment} on Ray", disable=not progress)
    start = time.time()
    try:
        while pending:
            bar.set_postfix(running=len(pending), failed=len(failed))
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            names = pending.pop(ref)
            try:
                folders = ray.get(ref)
            except ray.exceptions.RayTaskError as e:
                if isinstance(e.cause, CommitMismatch):
                    raise RseInputError(str(e.cause)) from None
                failed += names
                log(f"failed {', '.join(names)}: {type(e.cause).__name__}: {e.cause}")
                continue
            except ray.exceptions.RayError as e:  # the worker died more than MAX_RETRIES
                failed += names
                log(f"failed {', '.join(names)}: {type(e).__name__}")
                continue
            for name, files in folders.items():
                store.adopt(name, files)
            bar.update(len(names))
            log(f"done {', '.join(names)}")
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
        bar.close()
    log(f"{total - len(failed)} runs in {time.time() - start:.0f} s on Ray")
    if failed:
        raise RuntimeError(f"{len(failed)} runs failed on Ray: {', '.join(failed)}")


def shutdown() -> None:
    """Leave the cluster (a local one stops) and stop its watchdog."""
    global _WATCHDOG
    _import_ray().shutdown()
    if _WATCHDOG is not None:
        _WATCHDOG.terminate()
        _WATCHDOG.wait(timeout=10)
        _WATCHDOG = None
