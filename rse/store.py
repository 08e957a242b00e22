"""The results store: one folder per finished run, written atomically
(:mod:`rse.atomic_write`) and checked when read (:mod:`rse.store_checks`).

Layout: ``<root>/<experiment>/<profile>-<config hash>/<name>/``, where ``name`` is a run
(``<reward variant>/seed-<k>``) or a shared artifact (``expert``, ``models/gm_2k``, ...):
the names of the steps and of their files are :mod:`rse.store_layout`'s. A folder is
built under a hidden temporary name and renamed into place only when complete, so a
killed run leaves nothing that looks finished; the next invocation removes the leftover
and redoes the run.

The contract, for readers and writers of a store:

- **Finished** means the folder exists under its own name with a ``result.json`` and a
  ``provenance.json`` that parse as JSON objects (a run's with numeric ``score`` and
  ``timesteps`` of one length). Anything else under that name (truncated, empty,
  missing a file) is *corrupt*: :meth:`ResultsStore.status` says so and the pipeline
  redoes it.
- **Replacing** a finished folder is one atomic exchange (``renameat2``'s
  ``RENAME_EXCHANGE`` on Linux): a reader sees the old folder or the new, never neither,
  and two writers of one name both succeed (the last one's folder stays).
- **One writer at a time**: :meth:`ResultsStore.lock` is an exclusive ``flock`` on the
  store's ``.lock`` file, held by ``rse run`` for its whole run; a second one waits,
  saying which process holds it. The kernel drops the lock when its process dies, so
  there is no stale lock, pid reuse or not.
- A temporary folder names its writer by pid *and* process start time, so a reused pid
  does not make a dead writer look alive.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import platform
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rse.atomic_write import building, tmp_prefix, tmp_writer_alive, write_json
from rse.errors import RseInputError

# where and by what a step was made (re-exported: the store's API)
from rse.provenance import REPO_ROOT as REPO_ROOT
from rse.provenance import code_version as code_version
from rse.provenance import cpu_description as cpu_description
from rse.provenance import git_commit as git_commit
from rse.provenance import process_code_version as process_code_version
from rse.provenance import process_commit as process_commit
from rse.provenance import provenance as provenance
from rse.provenance import shown_path as shown_path
from rse.store_checks import artefact_problem, json_object, result_problem
from rse.store_layout import (
    CHECKPOINT_STATE_FILE,
    DEMOS,
    DEMOS_FILE,
    LOCK_FILE,
    PROVENANCE_FILE,
    RESULT_FILE,
)

#: the stores whose lock this process holds, so that a nested ``lock()`` of the same
#: store (a notebook calling the pipeline) does not wait on itself
_HELD: set[Path] = set()


@dataclass(frozen=True)
class RunStatus:
    """A step's state, with a finished run's wall time (its provenance's: for a run
    trained in a batch, the batch's) and how many runs shared that time."""

    name: str
    #: "done", "running", "interrupted" or "corrupt" (both redone by the next run), or
    #: "pending"
    state: str
    wall_time_s: float | None = None
    batch: int = 1
    #: an unfinished run's checkpoint: the steps the next run resumes from
    checkpoint_steps: int | None = None
    #: a corrupt step's problem (e.g. "result.json is not valid JSON")
    problem: str | None = None

    @property
    def wall_share_s(self) -> float:
        """This run's share of the wall time it was trained in: its own, or its batch's
        over the runs in the batch (0 if not finished)."""
        return (self.wall_time_s or 0.0) / self.batch


class ResultsStore:
    """One experiment's folder of one profile and config (see the module docstring).

    ``inputs`` maps a step's name to the steps it was made from (a run's state model, a
    model's demonstrations: :func:`rse.pipeline.step_inputs`; a run ``<variant>/seed-<k>``
    has the inputs of ``<variant>``); a finished step whose input is corrupt, or was
    finished after it (redone since), is corrupt: it was made from something that is no
    longer there, and is redone with it. An input never made (a step made by hand, from
    the API) is no judgement."""

    def __init__(
        self,
        root: str | os.PathLike,
        experiment: str,
        profile: str,
        config_hash: str,
        inputs: dict[str, tuple[str, ...]] | None = None,
    ):
        self.root = Path(root)
        self.experiment, self.profile, self.config_hash = experiment, profile, config_hash
        self.dir = self.root / experiment / f"{profile}-{config_hash}"
        self.inputs = dict(inputs or {})

    def under(self, root: str | os.PathLike) -> ResultsStore:
        """The same experiment, profile and config in another root (a worker's scratch)."""
        return ResultsStore(root, self.experiment, self.profile, self.config_hash, self.inputs)

    def path(self, name: str) -> Path:
        return self.dir / name

    @property
    def demos_path(self) -> Path:
        """The demonstrations file of the :data:`DEMOS` step."""
        return self.path(DEMOS) / DEMOS_FILE

    def _check(self, name: str) -> tuple[dict[str, Any] | None, dict[str, Any] | None, str | None]:
        """``(result, provenance, None)`` of a finished step, or ``(…, why not)``."""
        folder = self.path(name)
        if not folder.is_dir():
            return None, None, "not finished"
        result, why = json_object(folder / RESULT_FILE)
        if result is None:
            return None, None, why
        prov, why = json_object(folder / PROVENANCE_FILE)
        why = why or result_problem(name, result) or artefact_problem(name, folder, result)
        if why is None:
            why = self._input_problem(name, prov)
        return result, prov, why

    def _input_problem(self, name: str, prov: dict[str, Any]) -> str | None:
        """Why a finished step's inputs (:attr:`inputs`) no longer stand behind it."""
        sources = self.inputs.get(name)
        if sources is None and Path(name).name.startswith("seed-"):
            sources = self.inputs.get(str(Path(name).parent))
        for source in sources or ():
            _, source_prov, why = self._check(source)
            if why is not None:  # corrupt: redone, and this with it; never made: no judgement
                if self.path(source).is_dir():
                    return f"its input {source} is corrupt ({why})"
                continue
            mine, theirs = prov.get("finished_utc"), source_prov.get("finished_utc")
            if isinstance(mine, str) and isinstance(theirs, str) and theirs > mine:
                return f"made from an earlier {source} (redone at {theirs})"
        return None

    def problem(self, name: str) -> str | None:
        """Why ``path(name)`` is not a finished step (``"not finished"`` when there is
        no folder; see the module's contract), or ``None`` when it is one."""
        return self._check(name)[2]

    def is_done(self, name: str) -> bool:
        """Whether ``name`` is a finished, valid step (a corrupt one is not: it is redone)."""
        return self.problem(name) is None

    def result(self, name: str) -> dict[str, Any]:
        """A finished step's result; for anything else an input error naming its folder."""
        result, _, why = self._check(name)
        if why is not None:
            raise RseInputError(f"{self.path(name)}: {why}")
        return result

    def checkpoint_path(self, name: str) -> Path:
        """Where a run in progress keeps its checkpoint (:mod:`rse.resume`; committed
        while the run is unfinished, so that another session resumes it)."""
        return self.dir / "checkpoints" / name

    def provenance(self, name: str) -> dict[str, Any]:
        """Where and when a finished step was made (:func:`provenance`)."""
        _, prov, why = self._check(name)
        if why is not None:
            raise RseInputError(f"{self.path(name)}: {why}")
        return prov

    @contextlib.contextmanager
    def lock(self, log: Any = print) -> Iterator[None]:
        """Hold the store's writer lock for the body (an exclusive ``flock`` on its
        :data:`LOCK_FILE`, which records the holder: pid, host, start, command). When
        another process holds it, ``log`` says which, and the call waits for it. The
        kernel releases the lock when the holder dies, however it dies. Re-entrant
        within one process."""
        key = self.dir.resolve()
        if key in _HELD:
            yield
            return
        self.dir.mkdir(parents=True, exist_ok=True)
        f = open(self.dir / LOCK_FILE, "a+")
        try:
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                f.seek(0)
                holder = f.read().strip() or "another process"
                log(f"{self.dir}: waiting for the store's lock, held by {holder}")
                fcntl.flock(f, fcntl.LOCK_EX)
            f.seek(0)
            f.truncate()
            command = " ".join(sys.argv)[:200]
            f.write(
                f"pid {os.getpid()} on {platform.node()} since "
                f"{time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())} ({command})\n"
            )
            f.flush()
            _HELD.add(key)
            try:
                yield
            finally:
                _HELD.discard(key)
                f.seek(0)
                f.truncate()
                f.flush()
        finally:
            f.close()  # releases the flock

    def locked_by_other(self) -> bool:
        """Whether another process holds :meth:`lock` now."""
        if self.dir.resolve() in _HELD or not (self.dir / LOCK_FILE).is_file():
            return False
        with open(self.dir / LOCK_FILE) as f:
            try:
                fcntl.flock(f, fcntl.LOCK_SH | fcntl.LOCK_NB)
            except BlockingIOError:
                return True
            fcntl.flock(f, fcntl.LOCK_UN)
        return False

    def _tmp_prefix(self, name: str) -> str:
        return tmp_prefix(self.path(name))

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
        process_commit()  # the code that runs this step: read as it starts, not as it ends
        with building(self.path(name)) as tmp:
            yield tmp
            if not (tmp / RESULT_FILE).is_file():
                raise RuntimeError(f"run {name} finished without writing {RESULT_FILE}")
            result, why = json_object(tmp / RESULT_FILE)
            if result is None or result_problem(name, result):
                raise RuntimeError(f"run {name}: {why or result_problem(name, result)}")
            earlier = result.get("earlier_wall_time_s", 0)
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
        with building(self.path(name)) as tmp:
            for rel, data in files.items():
                target = (tmp / rel).resolve()
                if tmp.resolve() not in target.parents:
                    raise ValueError(f"run {name}: file path {rel!r} leaves its folder")
                target.parent.mkdir(parents=True, exist_ok=True)
                target.write_bytes(data)

    def commits(self, names: list[str]) -> list[str]:
        """The git commits that produced the finished ``names`` (from their provenance)."""
        found = {self.provenance(n)["git_commit"] for n in names if self.is_done(n)}
        return sorted(found)

    @staticmethod
    def finish(tmp: Path, result: dict[str, Any]) -> None:
        write_json(tmp / RESULT_FILE, result)

    def status(self, names: list[str]) -> list[RunStatus]:
        """The state of each step (:class:`RunStatus`); a corrupt one is reported, not
        raised."""
        out = []
        for name in names:
            p = self.path(name)
            result, prov, why = self._check(name)
            if why is None:
                batch = result.get("batch", 1)
                batch = batch if isinstance(batch, int) and batch > 0 else 1
                out.append(RunStatus(name, "done", prov.get("wall_time_s"), batch))
                continue
            tmps = list(p.parent.glob(self._tmp_prefix(name) + "*"))
            running = any(tmp_writer_alive(t) for t in tmps)
            if running:
                state = "running"
            elif p.exists():
                state = "corrupt"
            else:
                state = "interrupted" if tmps else "pending"
            checkpoint, _ = json_object(self.checkpoint_path(name) / CHECKPOINT_STATE_FILE)
            steps = None if checkpoint is None else checkpoint.get("num_timesteps")
            problem = why if state == "corrupt" else None
            out.append(RunStatus(name, state, checkpoint_steps=steps, problem=problem))
        return out


def config_hash(config: dict[str, Any]) -> str:
    """Eight hex digits of the sha256 of a config's canonical JSON."""
    blob = json.dumps(config, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:8]
