"""Every step of a figure (:func:`run_experiment`): the steps before the agents in
this process, under the store's lock, then the agents' tasks in local processes (this
module's backend) or on a Ray cluster (:mod:`rse.cluster`)."""

from __future__ import annotations

import contextlib
import functools
import os
import tempfile
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from rse.configs import ExperimentConfig
from rse.errors import RseInputError
from rse.pipeline.context import DEFAULT_RESULTS, run_name, store_for
from rse.pipeline.demonstrations import ensure_demos
from rse.pipeline.expert_policy import ensure_expert
from rse.pipeline.planning import plan_tasks, task_memory_bytes
from rse.pipeline.reward_check import ensure_reward_check
from rse.pipeline.state_models import ensure_state_model
from rse.pipeline.training import train_task
from rse.store import ResultsStore

BACKENDS = ("local", "ray")


def prepare(config: ExperimentConfig, store: ResultsStore, progress: bool = True) -> dict:
    """Every step before the agents, each skipped when stored: the expert, the
    demonstrations, the state models and the reward check. Returns the check."""
    expert = ensure_expert(config, store, progress).policy
    demos = ensure_demos(config, store, expert, progress)
    for spec in config.state_models:
        ensure_state_model(config, store, spec, demos, progress)
    return ensure_reward_check(config, store, expert, progress)


def run_experiment(
    config: ExperimentConfig,
    profile: str,
    seeds: Sequence[int],
    results: str | os.PathLike = DEFAULT_RESULTS,
    jobs: int = 1,
    progress: bool = True,
    log: Callable[[str], None] = print,
    backend: str = "local",
    address: str | None = None,
    rewards: Sequence[str] | None = None,
) -> ResultsStore:
    """Every step of the figure; finished steps are skipped, interrupted ones redone.

    The expert, demonstrations, models and reward check are made in this process; the
    agent runs then train in ``jobs`` local processes or as tasks of a Ray cluster
    (:mod:`rse.cluster`). DDPG runs train in batches of :class:`rse.batched.BatchedDDPG`
    agents when the config's ``learner`` is ``"batched"`` (:func:`batches`, as many
    batches as processes or cluster CPUs allow); every other run alone.

    Args:
        seeds: the seeds of the curves (e.g. ``range(5)``).
        jobs: local backend: runs or batches trained in parallel processes (one torch
            thread each).
        backend: ``"local"`` or ``"ray"``.
        address: Ray backend: the cluster to join (``"auto"``: the one this machine
            belongs to; ``None``: start a local one).
        rewards: train only the curves of these variants (names); ``None``: all. The
            steps before the agents are made in any case.
    """
    if backend not in BACKENDS:
        raise RseInputError(f"unknown backend {backend!r}; one of {', '.join(BACKENDS)}")
    known = [v.name for v in config.variants]
    unknown = sorted(set(rewards or ()) - set(known))
    if unknown:
        raise RseInputError(
            f"unknown reward(s) {', '.join(unknown)} for {config.experiment}; known: "
            f"{', '.join(known)}"
        )
    chosen = [v for v in config.variants if rewards is None or v.name in rewards]
    store = store_for(config, profile, results)
    check_writable(store.root)
    log(f"store {store.dir}")
    started = False
    if backend == "ray":
        from rse import cluster

        started = cluster.connect(address)
    try:
        with store.lock(log):
            prepare(config, store, progress)
            # seed by seed, so that a profile cut short has every curve of its first seeds
            todo = [(v, s) for s in seeds for v in chosen if not store.is_done(run_name(v, s))]
            log(f"{store.dir}: {len(todo)} of {len(chosen) * len(seeds)} runs to train")
            workers = cluster.cluster_cpus() if backend == "ray" else jobs
            tasks = plan_tasks(config, todo, workers, log)
            if backend == "ray":
                memory = [task_memory_bytes(config, runs) for runs, _ in tasks]
                cluster.run_tasks(config, store, tasks, memory, log, progress)
            elif jobs <= 1:
                for runs, batched in tasks:
                    log(f"done {', '.join(train_task(config, store, runs, batched, progress))}")
            else:
                args = [(config, store, runs, b) for runs, b in tasks]
                _pool_run(_job, args, jobs, lambda names: log(f"done {', '.join(names)}"))
    finally:
        if started:
            cluster.shutdown()
    return store


def check_writable(root: str | os.PathLike, option: str = "--results") -> None:
    """That something can be written at the folder ``root``: an existing, writable
    folder, or a path whose nearest existing parent is one (an input error naming
    ``option`` and the path, before any work)."""
    root = Path(root)
    probe = root
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise RseInputError(
            f"{option} {root}: is a file, not a folder"
            if probe == root
            else f"{option} {root}: {probe} is a file, so nothing can be written under it"
        )
    try:  # writing a file is the one test that holds for root and read-only mounts too
        with tempfile.TemporaryFile(dir=probe):
            pass
    except OSError as e:
        raise RseInputError(f"{option} {root}: {probe} is not writable ({e.strerror})") from e


#: how often a pool worker checks that the process that started it still lives (s)
WATCH_PARENT_S = 1.0


#: how long a worker told to stop may clean up before it exits regardless (s)
STOP_GRACE_S = 10.0


def _worker_init(parent: int) -> None:
    """In each local pool worker: ignore SIGINT (the parent handles Ctrl-C and stops the
    workers), leave on SIGTERM after cleaning up (an unfinished run's temporary folder is
    removed as the exception unwinds it, then :func:`_stoppable` exits; the process is
    gone within :data:`STOP_GRACE_S` whatever the pool does), and stop the same way when
    the parent dies (``kill -9``, an out-of-memory kill): the kernel's parent-death
    signal on Linux, and a thread that polls the parent's pid everywhere."""
    import signal
    import sys
    import threading
    import time

    def stop(signum: int, frame: Any) -> None:
        # a backstop for a pool that does not let the worker end; a daemon, so that a
        # worker that ends at once (stopped in its start-up) does not wait for it
        timer = threading.Timer(STOP_GRACE_S, os._exit, (128 + signum,))
        timer.daemon = True
        timer.start()
        sys.exit(128 + signum)

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, stop)
    with contextlib.suppress(OSError, AttributeError):
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(WATCH_PARENT_S)
        os.kill(os.getpid(), signal.SIGTERM)

    if os.getppid() != parent:  # the parent died before the watch began
        os.kill(os.getpid(), signal.SIGTERM)
    threading.Thread(target=watch, daemon=True, name="rse-watch-parent").start()


def _stoppable(fn: Callable[[Any], Any], arg: Any) -> Any:
    """``fn(arg)`` in a pool worker that leaves as soon as a stop (SIGTERM, its parent's
    death: :func:`_worker_init`) has unwound the task, instead of returning to the pool
    for the next one."""
    try:
        return fn(arg)
    except SystemExit as e:
        os._exit(e.code if isinstance(e.code, int) else 1)


def _pool_run(fn: Callable[[Any], Any], args: list, jobs: int, done: Callable[[Any], None]) -> None:
    """``fn`` over ``args`` in ``jobs`` spawned processes, ``done`` called with each
    result in order. On any exception or signal in the parent (Ctrl-C, or SIGTERM, which
    :func:`rse.cli.main` turns into one), the tasks not started are cancelled and the
    workers stopped at once: each removes its unfinished run's temporary folder, and
    the parent does not wait for them to finish their runs."""
    pool = ProcessPoolExecutor(
        jobs, mp_context=get_context("spawn"), initializer=_worker_init, initargs=(os.getpid(),)
    )
    try:
        for result in pool.map(functools.partial(_stoppable, fn), args):
            done(result)
    except BaseException:
        workers = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for w in workers:
            with contextlib.suppress(OSError, ValueError):
                w.terminate()
        deadline = time.monotonic() + STOP_GRACE_S + 5
        for w in workers:
            w.join(max(0.0, deadline - time.monotonic()))
            if w.is_alive():  # past its grace: no cleanup is coming
                w.kill()
        raise
    pool.shutdown(wait=True)


def _job(args: tuple) -> list[str]:
    """A local pool's task (:func:`rse.pipeline.training.train_task`)."""
    config, store, runs, batched = args
    return train_task(config, store, runs, batched, progress=False)
