"""``python rse/watchdog.py PID START``: when process ``PID`` (started at ``START``, clock
ticks since boot) dies, however it dies (``kill -9`` included), kill what it had started.

A local Ray cluster started by a run's driver (``rse run --backend ray``) lives in
processes of its own (the GCS server, the raylet, its agents and idle workers) that
outlive a driver killed by SIGKILL. :func:`rse.cluster.connect` starts this watchdog in
a session of its own beside such a cluster and waits for its first look (the line
``watching`` on its standard output), so that a watchdog slow to start cannot miss the
cluster. Every second it notes the descendants of ``PID`` (pid and start time, so that a
reused pid is never taken for one); it learns of the driver's death at once (a pidfd,
where the kernel has them). Then it stops (SIGSTOP) the processes it noted that still
run and every descendant of theirs, those born since its last look included, until no
new one appears; kills them all (SIGKILL); removes the Ray workers' scratch folders
left behind (:func:`rse.cluster.remove_stale_scratch`, in a process of its own) and
exits. A driver that ends normally stops its watchdog first
(:func:`rse.cluster.shutdown`).

This module imports only the standard library (it is run as a script, so that it starts
in milliseconds rather than after the package's imports); :mod:`rse.store` takes its
process checks from here.
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

#: how often the watchdog looks (s)
EVERY_S = 1.0
#: the line the watchdog prints once it has looked at the driver's processes
READY = "watching"


def start_time(pid: int) -> str | None:
    """When process ``pid`` started (clock ticks since boot, ``/proc/<pid>/stat``'s field
    22), or ``None`` where it is not running: no such process, a zombie (dead, not yet
    reaped: a killed process whose new parent, PID 1 of a container say, never waits
    for it), or no ``/proc``."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat.rsplit(")", 1)[1].split()
    return None if fields[0] in ("Z", "X") else fields[19]


def descendants(*pids: int) -> dict[int, str]:
    """The live descendants of ``pids`` with their start times (``/proc``)."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    out: dict[int, str] = {}
    todo = [c for p in pids for c in children.get(p, [])]
    while todo:
        p = todo.pop()
        started = start_time(p)
        if started is not None and p not in out:
            out[p] = started
            todo += children.get(p, [])
    return out


def _signal(pid: int, sig: int) -> bool:
    try:
        os.kill(pid, sig)
        return True
    except (ProcessLookupError, PermissionError):
        return False


def kill_trees(seen: dict[int, str]) -> list[int]:
    """Kill the processes of ``seen`` (pid → start time) that still run, and every
    descendant of theirs: all are stopped first, and their descendants looked up again
    until none is new, so that none forks past the kill. Returns the pids killed."""
    me = os.getpid()
    targets = {p: t for p, t in seen.items() if p != me and start_time(p) == t}
    stopped: set[int] = set()
    while True:
        for p in targets.keys() - stopped:
            _signal(p, signal.SIGSTOP)
            stopped.add(p)
        grown = {**targets, **descendants(*targets)}
        grown.pop(me, None)
        if grown.keys() <= targets.keys():
            break
        targets = grown
    return [p for p, t in targets.items() if start_time(p) == t and _signal(p, signal.SIGKILL)]


def _pidfd(pid: int) -> int | None:
    """A file descriptor that becomes readable when ``pid`` exits, where the platform
    has them (Linux ≥ 5.3)."""
    try:
        return os.pidfd_open(pid)
    except (AttributeError, OSError):
        return None


def watch(
    pid: int,
    started: str | None = None,
    every: float = EVERY_S,
    on_ready: Callable[[], None] | None = None,
) -> list[int]:
    """Note ``pid``'s descendants every ``every`` s until it dies (``started``: its
    start time, read now where not given), then kill them and theirs
    (:func:`kill_trees`); returns the pids killed. ``on_ready`` is called after the
    first look."""
    fd = _pidfd(pid)
    started = started or start_time(pid)
    seen: dict[int, str] = {}
    try:
        while started is not None and start_time(pid) == started:
            seen.update(descendants(pid))
            if on_ready is not None:
                on_ready()
                on_ready = None
            if fd is None:
                time.sleep(every)
            else:
                select.select([fd], [], [], every)
    finally:
        if fd is not None:
            os.close(fd)
    if on_ready is not None:  # dead before the first look: nothing to wait for
        on_ready()
    return kill_trees(seen)


def _say_ready() -> None:
    try:
        print(READY, flush=True)
    except OSError:  # the driver stopped waiting (or is gone): nothing to tell
        pass


def main(argv: list[str]) -> int:
    watch(int(argv[0]), argv[1] if len(argv) > 1 else None, on_ready=_say_ready)
    time.sleep(EVERY_S)  # the killed workers' pids are gone before their folders go
    # in a process of its own, so that this script imports nothing of the package
    subprocess.run(
        [sys.executable, "-c", "from rse.cluster import remove_stale_scratch as r; r()"],
        cwd=Path(__file__).resolve().parents[1],
        check=False,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
