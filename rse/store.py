"""The results store: one folder per finished run, written atomically.

Layout::

    <root>/<experiment>/<profile>-<config hash>/<name>/

where ``name`` is a run (``<reward variant>/seed-<k>``) or a shared artifact
(``expert``, ``models/gm_2k``, ...). A folder is built under a hidden temporary name and
renamed into place only when complete, so a killed run leaves nothing that looks
finished; the next invocation removes the leftover and redoes the run.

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
import ctypes
import errno
import fcntl
import hashlib
import json
import math
import os
import platform
import secrets
import shutil
import sys
import tempfile
import time
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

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
from rse.watchdog import start_time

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
#: (``rse.pipeline.re_record_demos``)
RE_RECORDED_FILE = "re_recorded.json"
#: the reward check of every estimated reward (``rse.pipeline.ensure_reward_check``)
REWARD_CHECK = "checks/rewards"


@dataclass(frozen=True)
class ScoreReferences:
    """The normalized score's 0 and 1 (Fig. 2's normalization): the task's measure of a
    uniformly random policy and of the expert, which an expert's result stores as
    ``random_<measure>`` and ``expert_<measure>`` (their one spelling)."""

    measure: str
    random: float
    expert: float

    def as_result(self) -> dict[str, float]:
        """The two entries of an expert's ``result.json``."""
        return {f"random_{self.measure}": self.random, f"expert_{self.measure}": self.expert}

    @classmethod
    def of(cls, result: dict[str, Any], measure: str) -> ScoreReferences:
        """The references an expert's stored result holds for ``measure``."""
        return cls(measure, float(result[f"random_{measure}"]), float(result[f"expert_{measure}"]))

    @classmethod
    def stored_in(cls, result: dict[str, Any], measure: str) -> bool:
        """Whether an expert's result holds references for ``measure``."""
        return f"random_{measure}" in result and f"expert_{measure}" in result


def model_key(name: str) -> str:
    """A fitted state model: ``models/<name>``."""
    return f"models/{name}"


def run_key(variant: str, seed: int) -> str:
    """One curve: ``<reward variant>/seed-<seed>``."""
    return f"{variant}/seed-{seed}"


PROVENANCE_FILE = "provenance.json"

_UMASK = os.umask(0)
os.umask(_UMASK)


def write_atomically(path: Path, data: bytes | memoryview) -> None:
    """``data`` to ``path`` through a temporary file of its own in the same folder (two
    writers of one path do not collide), renamed into place; the temporary file is
    removed on any failure, so a reader sees the old file or the new one."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~_UMASK)  # as open() would make it (mkstemp's is 0600)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except OSError as e:  # a full disk: say which file
        Path(tmp).unlink(missing_ok=True)
        raise OSError(e.errno, e.strerror, str(path)) from e
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def save_torch(obj: Any, path: Path) -> None:
    """``torch.save`` (tensors and plain data, read back with ``weights_only=True``)
    through :func:`write_atomically`: serialized in memory first, so a full disk is an
    ``OSError`` naming ``path`` (torch's own writer reports it as "unexpected pos")."""
    import io

    import torch

    buffer = io.BytesIO()
    torch.save(obj, buffer)
    write_atomically(path, buffer.getbuffer())


def write_json(path: Path, obj: Any) -> None:
    """Write JSON atomically (:func:`write_atomically`).

    Raises:
        ValueError: ``obj`` holds a NaN or an infinity (strict JSON has none; a stored
            step with one would be corrupt, :func:`_json_object`).
    """
    try:
        text = json.dumps(obj, indent=1, sort_keys=True, allow_nan=False)
    except ValueError as e:
        raise ValueError(f"{path}: {e}: a NaN or an infinity is not stored") from None
    write_atomically(path, (text + "\n").encode())


def _writer_tag() -> str:
    """``<pid>.<start time>.<random>``: the suffix of a temporary folder, unique to this
    writer and this call (two writers of one name in one process do not collide)."""
    start = start_time(os.getpid()) or "0"
    return f"{os.getpid()}.{start}.{secrets.token_hex(4)}"


def writer_alive(tag: str) -> bool:
    """Whether the writer a tag names still lives (``<pid>.<start>.<random>`` of
    :func:`_writer_tag`, or a bare ``<pid>``): its pid exists and, where the tag records
    one, started at the recorded time (a reused pid is a different process); a zombie
    is dead."""
    try:
        parts = tag.split(".")
        pid = int(parts[0])
        os.kill(pid, 0)
    except (ValueError, IndexError, ProcessLookupError):
        return False
    except PermissionError:
        pass
    if len(parts) >= 2 and parts[1] != "0":
        started = start_time(pid)
        if started is None:  # gone or a zombie; alive as far as we know without /proc
            return not Path(f"/proc/{pid}").exists()
        return started == parts[1]
    return start_time(pid) is not None or not Path(f"/proc/{pid}").exists()


def _pid_alive(tmp: Path) -> bool:
    """Whether the writer of a temporary folder (``...-<tag>``, :func:`writer_alive`)
    still lives."""
    return writer_alive(tmp.name.rsplit("-", 1)[-1])


_RENAME_EXCHANGE = 2  # linux/fs.h
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one step (``renameat2(RENAME_EXCHANGE)``); ``False`` where the
    system or file system has no such call."""
    try:
        renameat2 = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    r = renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE)
    if r == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def _replace_dir(tmp: Path, final: Path) -> None:
    """Put the folder ``tmp`` in place of ``final`` so that ``final`` is never missing
    once it exists; the old ``final`` (if any) is removed."""
    try:
        os.rename(tmp, final)  # no folder there yet (or an empty one)
        return
    except OSError as e:
        if e.errno not in (errno.ENOTEMPTY, errno.EEXIST):
            raise
    if _exchange(tmp, final):
        shutil.rmtree(tmp, ignore_errors=True)  # tmp now holds the old folder
        return
    # no atomic exchange here: the old folder moves aside first (``final`` is missing
    # between the two renames)
    old = final.parent / f".tmp-{final.name}-{_writer_tag()}"
    os.rename(final, old)
    os.rename(tmp, final)
    shutil.rmtree(old, ignore_errors=True)


def _tmp_prefix(final: Path) -> str:
    return f".tmp-{final.name}-"


@contextlib.contextmanager
def building(final: Path) -> Iterator[Path]:
    """A temporary folder beside ``final`` that becomes ``final`` when the body returns
    (replacing one there in one step, :func:`_replace_dir`) and is removed when it
    raises, a ``kill -9`` leaving it under a ``.tmp-`` name; stale ones of dead
    writers are removed first. A full disk's ``OSError`` names the file as it would
    have been stored."""
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    for stale in final.parent.glob(_tmp_prefix(final) + "*"):
        if not _pid_alive(stale):
            shutil.rmtree(stale, ignore_errors=True)
    tmp = final.parent / f"{_tmp_prefix(final)}{_writer_tag()}"
    tmp.mkdir()
    try:
        yield tmp
        _replace_dir(tmp, final)
    except OSError as e:
        shutil.rmtree(tmp, ignore_errors=True)
        if isinstance(e.filename, str) and e.filename.startswith(str(tmp)):
            where = str(final) + e.filename[len(str(tmp)) :]
            raise OSError(e.errno, e.strerror, where) from e
        raise
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


class _NonFinite(Exception):
    pass


def _non_finite(constant: str) -> None:
    raise _NonFinite(constant)


def _json_object(path: Path) -> tuple[dict[str, Any] | None, str | None]:
    """``(object, None)`` for a file holding a JSON object; ``(None, why not)`` else."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        return None, f"no {path.name}"
    except (OSError, UnicodeDecodeError) as e:
        return None, f"{path.name} unreadable ({e.__class__.__name__})"
    try:
        obj = json.loads(text, parse_constant=_non_finite)
    except _NonFinite as e:
        return None, f"{path.name} holds a non-finite number ({e})"
    except ValueError:
        return None, f"{path.name} is not valid JSON (truncated or empty?)"
    if not isinstance(obj, dict):
        return None, f"{path.name} is not a JSON object"
    return obj, None


def _real_numbers(values: Any) -> bool:
    return isinstance(values, list) and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in values
    )


def result_problem(name: str, result: dict[str, Any]) -> str | None:
    """What is wrong with a run's result (``<variant>/seed-<k>``: ``score`` a list of
    numbers, and ``episode`` and ``timesteps``, where present, numbers of the same
    length), or ``None``. Other steps' results are free-form."""
    if not Path(name).name.startswith("seed-"):
        return None
    if not _real_numbers(result.get("score")):
        return f"{RESULT_FILE}: 'score' is not a list of numbers"
    for key in ("episode", "timesteps"):
        if key not in result:
            continue
        if not _real_numbers(result[key]) or not all(map(math.isfinite, result[key])):
            return f"{RESULT_FILE}: {key!r} is not a list of finite numbers"
        if len(result[key]) != len(result["score"]):
            return f"{RESULT_FILE}: {key!r} and 'score' differ in length"
    return None


#: a store's lock file (:meth:`ResultsStore.lock`), in its folder
LOCK_FILE = ".lock"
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


#: a state model step's weights (``models/<name>``)
MODEL_FILE = "model.pt"
#: a trained expert's actor (an ``expert`` step whose result names its ``learner``)
ACTOR_FILE = "actor.pt"
#: the integrity of archives already read: (path, size, mtime, inode) → problem or None
_ARCHIVES: dict[tuple[str, int, int, int], str | None] = {}


def archive_problem(path: Path) -> str | None:
    """Why ``path``, a zip archive (``torch.save``'s format and ``.npz``), is damaged —
    missing, empty, truncated or failing a member's CRC — or ``None``. Cached per file
    version, so a store's status reads each archive once."""
    try:
        st = path.stat()
    except FileNotFoundError:
        return f"no {path.name}"
    key = (str(path), st.st_size, st.st_mtime_ns, st.st_ino)
    if key not in _ARCHIVES:
        try:
            with zipfile.ZipFile(path) as z:
                bad = z.testzip()
            _ARCHIVES[key] = None if bad is None else f"{path.name}: member {bad} damaged"
        except (zipfile.BadZipFile, OSError, EOFError) as e:
            _ARCHIVES[key] = f"{path.name} damaged ({e.__class__.__name__})"
    return _ARCHIVES[key]


def artefact_problem(name: str, folder: Path, result: dict[str, Any]) -> str | None:
    """What is wrong with the file a finished step keeps beside its result: a state
    model's weights, a trained expert's actor, the demonstrations (which may be absent:
    :func:`rse.pipeline.ensure_demos` regenerates them from the expert and checks their
    checksum), or ``None``."""
    if name.startswith("models/"):
        return archive_problem(folder / MODEL_FILE)
    if name == EXPERT and "learner" in result:
        return archive_problem(folder / ACTOR_FILE)
    if name == DEMOS and (folder / DEMOS_FILE).exists():
        return archive_problem(folder / DEMOS_FILE)
    return None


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
        result, why = _json_object(folder / RESULT_FILE)
        if result is None:
            return None, None, why
        prov, why = _json_object(folder / PROVENANCE_FILE)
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
        return _tmp_prefix(self.path(name))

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
            result, why = _json_object(tmp / RESULT_FILE)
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
            running = any(_pid_alive(t) for t in tmps)
            if running:
                state = "running"
            elif p.exists():
                state = "corrupt"
            else:
                state = "interrupted" if tmps else "pending"
            checkpoint, _ = _json_object(self.checkpoint_path(name) / CHECKPOINT_STATE_FILE)
            steps = None if checkpoint is None else checkpoint.get("num_timesteps")
            problem = why if state == "corrupt" else None
            out.append(RunStatus(name, state, checkpoint_steps=steps, problem=problem))
        return out


def config_hash(config: dict[str, Any]) -> str:
    """Eight hex digits of the sha256 of a config's canonical JSON."""
    blob = json.dumps(config, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:8]
