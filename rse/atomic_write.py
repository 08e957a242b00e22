"""Writing files and folders so that a reader never sees half of one: a file through a
temporary file renamed into place (:func:`write_atomically`, and on it
:func:`write_json` and :func:`save_torch`), a folder built under a hidden temporary name
and put in place in one step (:func:`building`, a ``renameat2`` exchange where one is
already there), and the temporary names that say which process writes them
(:func:`writer_alive`: pid *and* start time, so a reused pid does not make a dead writer
look alive). Nothing here knows the results store's layout (:mod:`rse.store` builds on
it)."""

from __future__ import annotations

import contextlib
import ctypes
import errno
import json
import os
import secrets
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from rse.watchdog import start_time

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
            step with one would be corrupt, :func:`rse.store_checks.json_object`).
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


def tmp_writer_alive(tmp: Path) -> bool:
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


def tmp_prefix(final: Path) -> str:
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
    for stale in final.parent.glob(tmp_prefix(final) + "*"):
        if not tmp_writer_alive(stale):
            shutil.rmtree(stale, ignore_errors=True)
    tmp = final.parent / f"{tmp_prefix(final)}{_writer_tag()}"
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
