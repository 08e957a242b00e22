"""``python -m rse.watchdog PID``: when process ``PID`` dies, however it dies (``kill -9``
included), kill what it had started.

A local Ray cluster started by a run's driver (``rse run --backend ray``) lives in
processes of its own (the GCS server, the raylet and its agents) that outlive a driver
killed by SIGKILL. :func:`rse.cluster.connect` starts this watchdog in a session of its
own beside such a cluster: every second it notes the descendants of ``PID`` (pid and
start time, so that a reused pid is never taken for one), and once ``PID`` is gone it
kills those still running, removes the Ray workers' scratch folders left behind
(:func:`rse.cluster.remove_stale_scratch`) and exits. A driver that ends normally stops
its watchdog first (:func:`rse.cluster.shutdown`).
"""

from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path

from rse.store import _start_time

#: how often the watchdog looks (s)
EVERY_S = 1.0


def descendants(pid: int) -> dict[int, str]:
    """The live descendants of ``pid`` with their start times (``/proc``)."""
    parent: dict[int, int] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parent[int(stat.parent.name)] = int(fields[1])
    children: dict[int, list[int]] = {}
    for child, par in parent.items():
        children.setdefault(par, []).append(child)
    out: dict[int, str] = {}
    todo = list(children.get(pid, []))
    while todo:
        p = todo.pop()
        started = _start_time(p)
        if started is not None:
            out[p] = started
        todo += children.get(p, [])
    return out


def watch(pid: int, every: float = EVERY_S) -> list[int]:
    """Note ``pid``'s descendants until it dies, then kill the ones still running;
    returns the pids killed."""
    started = _start_time(pid)
    seen: dict[int, str] = {}
    while started is not None and _start_time(pid) == started:
        seen.update(descendants(pid))
        seen.pop(os.getpid(), None)
        time.sleep(every)
    killed = []
    for p, when in seen.items():
        if _start_time(p) == when:
            try:
                os.kill(p, signal.SIGKILL)
                killed.append(p)
            except ProcessLookupError:
                pass
    return killed


def main(argv: list[str]) -> int:
    watch(int(argv[0]))
    from rse.cluster import remove_stale_scratch

    time.sleep(EVERY_S)  # the killed workers' pids are gone before their folders go
    remove_stale_scratch()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
