"""What the Ray backend costs against the local pool: starting a local Ray, one task's
round trip, and the agent runs of the fixed reacher's `smoke` profile (one seed) trained
both ways from the same prepared store. Writes ``benchmarks/results-ray.md``.

    python benchmarks/ray_overhead.py
"""

from __future__ import annotations

import os
import platform
import shutil
import tempfile
import time
from pathlib import Path

import ray
import torch

from rse import cluster, pipeline
from rse.configs import make_config


def _prepared(root: Path):
    config = make_config("reacher_fixed", "smoke")
    pipeline.prepare(config, pipeline.store_for(config, "smoke", root), progress=False)
    return config


def _timed_runs(config, source: Path, target: Path, **kwargs) -> float:
    shutil.copytree(source, target)
    start = time.perf_counter()
    pipeline.run_experiment(
        config, "smoke", [0], target, progress=False, log=lambda _: None, **kwargs
    )
    return time.perf_counter() - start


def main() -> None:
    torch.set_num_threads(1)
    work = Path(tempfile.mkdtemp(prefix="rse-ray-bench-"))
    try:
        config = _prepared(work / "prepared")
        n_runs = len(config.variants)
        local = _timed_runs(config, work / "prepared", work / "local", jobs=2)

        os.environ.setdefault("RAY_worker_niceness", "0")
        start = time.perf_counter()
        cluster.connect(None)
        startup = time.perf_counter() - start

        @ray.remote(num_cpus=1)
        def nothing() -> None:
            return None

        start = time.perf_counter()
        ray.get([nothing.remote() for _ in range(2)])
        first = (time.perf_counter() - start) / 2
        start = time.perf_counter()
        ray.get([nothing.remote() for _ in range(200)])
        warm = (time.perf_counter() - start) / 200
        on_ray = _timed_runs(config, work / "prepared", work / "ray", backend="ray")
        start = time.perf_counter()
        ray.shutdown()
        stop = time.perf_counter() - start
    finally:
        shutil.rmtree(work, ignore_errors=True)
    load = os.getloadavg()[0]
    rows = [
        ("start a local Ray (2 CPUs)", f"{startup:.1f} s"),
        ("first task on a fresh worker (worker start, imports)", f"{first:.2f} s"),
        ("one more task, round trip", f"{warm * 1e3:.1f} ms"),
        ("stop the local Ray", f"{stop:.1f} s"),
        (f"`smoke` agent runs ({n_runs}), local pool, 2 processes", f"{local:.1f} s"),
        ("the same on Ray, 2 CPUs (cluster already up)", f"{on_ray:.1f} s"),
    ]
    text = "\n".join(
        [
            f"Measured {time.strftime('%Y-%m-%d')} on {platform.machine()}, "
            f"{os.cpu_count()} cores, load average {load:.2f} at the end; Ray "
            f"{ray.__version__}.",
            "",
            "| what | time |",
            "|---|---|",
            *[f"| {a} | {b} |" for a, b in rows],
            "",
            f"Ray's overhead on the smoke runs: {on_ray - local:+.1f} s "
            f"({on_ray / local:.2f}× the local pool's wall time).",
        ]
    )
    print(text)
    Path(__file__).with_name("results-ray.md").write_text(text + "\n")


if __name__ == "__main__":
    main()
