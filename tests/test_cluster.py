"""The Ray backend (``--backend ray``) on a local Ray started by the test: the same runs
and curves as the local backend, a worker killed mid-run, a driver killed and
restarted, and bad input as one error line."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import pytest
import ray

from rse import cluster, pipeline
from rse.cli import main
from rse.configs import make_config
from rse.errors import RseInputError
from rse.store_layout import PROVENANCE_FILE

#: one Ray cluster at a time under ``pytest -n 2 --dist loadgroup`` (make test)
pytestmark = pytest.mark.xdist_group("ray")

OVERRIDES = {"expert_episodes": 2, "agent_episodes": 12}
SEEDS = [0]
DRIVER = textwrap.dedent(
    """
    import sys
    from rse import pipeline
    from rse.configs import make_config
    config = make_config("reacher_fixed", "smoke", **{overrides!r})
    pipeline.run_experiment(config, "smoke", {seeds!r}, sys.argv[1], progress=False,
                      backend="ray")
    """
)


def _config():
    return make_config("reacher_fixed", "smoke", **OVERRIDES)


@pytest.fixture(scope="module")
def prepared(tmp_path_factory):
    """A store with the expert, demonstrations, models and reward check (no run), and a
    copy of it trained by the local backend in two processes (the reference: its DDPG
    batches are those of a 2-CPU Ray, so its curves must be the same to the bit)."""
    root = tmp_path_factory.mktemp("prepared")
    config = _config()
    pipeline.prepare(config, pipeline.store_for(config, "smoke", root), progress=False)
    local = tmp_path_factory.mktemp("local")
    shutil.copytree(root, local, dirs_exist_ok=True)
    pipeline.run_experiment(
        config, "smoke", SEEDS, local, jobs=2, progress=False, log=lambda _: None
    )
    return root, local


def _copy(prepared_root: Path, tmp_path: Path) -> Path:
    root = tmp_path / "results"
    shutil.copytree(prepared_root, root)
    return root


def _runs(root: Path) -> dict[str, dict]:
    config = _config()
    store = pipeline.store_for(config, "smoke", root)
    return {n: store.result(n) for n in pipeline.run_names(config, SEEDS) if store.is_done(n)}


def _curves(results: dict[str, dict]) -> dict[str, tuple]:
    return {n: (r["timesteps"], r["score"]) for n, r in results.items()}


def _assert_complete_and_clean(root: Path, reference: Path | None) -> None:
    """Every run finished, no temporary folder left, and (``reference``) the curves of
    the reference store."""
    runs = _runs(root)
    assert set(runs) == set(pipeline.run_names(_config(), SEEDS))
    assert not list(root.rglob(".tmp-*"))
    if reference is not None:
        assert _curves(runs) == _curves(_runs(reference))


@pytest.fixture
def local_ray(monkeypatch):
    monkeypatch.setenv("RAY_worker_niceness", "0")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


@pytest.mark.slow
def test_ray_backend_stores_the_local_backends_runs_and_curves(prepared, tmp_path, local_ray):
    """Same finished runs, same curves to the bit: every run is seeded and
    single-threaded, and its batch is the same (a run's curve depends on its batch-mates
    only through floating-point rounding, but that is enough to change it)."""
    root = _copy(prepared[0], tmp_path)
    pipeline.run_experiment(_config(), "smoke", SEEDS, root, progress=False, backend="ray")
    _assert_complete_and_clean(root, prepared[1])
    prov = json.loads((root / "reacher_fixed").rglob(PROVENANCE_FILE).__next__().read_text())
    assert prov["node"] and prov["git_commit"]


def _driver(root: Path) -> subprocess.Popen:
    code = DRIVER.format(overrides=OVERRIDES, seeds=SEEDS)
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "RAY_worker_niceness": "0"}
    return subprocess.Popen(
        [sys.executable, "-c", code, str(root)],
        env=env,
        start_new_session=True,  # its process group holds the Ray it starts
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def _kill_group(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(timeout=60)


def _wait_for(condition, timeout: float = 240.0) -> None:
    end = time.time() + timeout
    while not condition():
        if time.time() > end:
            raise AssertionError("timed out")
        time.sleep(0.1)


@pytest.mark.slow
def test_a_worker_killed_mid_run_is_redone(prepared, tmp_path):
    """SIGKILL to the worker of a batch while it trains: Ray runs the task again, the
    store ends complete with the reference curves and no partial folder, and the killed
    worker's scratch folder is gone (:func:`rse.cluster.remove_stale_scratch`)."""
    root = _copy(prepared[0], tmp_path)
    prefix = f"{cluster.SCRATCH_PREFIX}{_config().hash()}-"
    before = set(Path(tempfile.gettempdir()).glob(prefix + "*"))
    proc = _driver(root)
    try:

        def a_batch_trains() -> list[Path]:  # scratch stores with a DDPG run being written
            new = set(Path(tempfile.gettempdir()).glob(prefix + "*")) - before
            return [
                p
                for p in new
                if any(q.parent.name != "bc" for q in p.glob("reacher_fixed/*/*/.tmp-seed-*"))
            ]

        _wait_for(lambda: a_batch_trains() or proc.poll() is not None)
        scratch = a_batch_trains()[0]
        time.sleep(1.0)
        os.kill(int(scratch.name[len(prefix) :].split("-")[0]), signal.SIGKILL)
        out, _ = proc.communicate(timeout=300)
        assert proc.returncode == 0, out
        # the killed worker left it; the task's retry on this node removed it
        assert not scratch.exists()
    finally:
        if proc.poll() is None:
            _kill_group(proc)
        for p in set(Path(tempfile.gettempdir()).glob(prefix + "*")) - before:
            shutil.rmtree(p, ignore_errors=True)
    _assert_complete_and_clean(root, prepared[1])


@pytest.mark.slow
def test_a_driver_killed_and_restarted_skips_what_finished(prepared, tmp_path):
    """The driver (and the local Ray it started) killed once a run is stored: nothing
    half-written; a second driver trains the rest and keeps the finished runs as they
    were. (The rest are batched anew, so their curves are not the reference's.)"""
    root = _copy(prepared[0], tmp_path)
    proc = _driver(root)
    try:
        _wait_for(lambda: _runs(root) or proc.poll() is not None)
    finally:
        _kill_group(proc)
    first = _runs(root)
    assert 0 < len(first) < len(pipeline.run_names(_config(), SEEDS))
    store = pipeline.store_for(_config(), "smoke", root)
    stamps = {n: (store.path(n) / PROVENANCE_FILE).read_text() for n in first}
    proc = _driver(root)
    out, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0, out
    _assert_complete_and_clean(root, None)
    assert {n: (store.path(n) / PROVENANCE_FILE).read_text() for n in first} == stamps


@pytest.mark.slow
def test_a_cluster_without_the_memory_of_a_run_is_refused(prepared, tmp_path, monkeypatch):
    monkeypatch.setenv("RAY_worker_niceness", "0")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, _memory=200 * 2**20)
    try:
        with pytest.raises(RseInputError, match=r"needs .* GiB of memory; the largest node"):
            pipeline.run_experiment(
                _config(),
                "smoke",
                SEEDS,
                _copy(prepared[0], tmp_path),
                progress=False,
                backend="ray",
            )
    finally:
        ray.shutdown()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


RUN = ["run", "reacher_fixed", "--profile", "smoke", "--seeds", "1"]


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    return err[0]


@pytest.mark.parametrize(
    "args, message",
    [
        (["--backend", "ray", "--address", f"127.0.0.1:{_free_port()}"], "no Ray cluster at"),
        (["--address", "auto"], "--address is for --backend ray"),
    ],
)
def test_bad_cluster_input_is_one_error_line(args, message, tmp_path, capsys):
    assert main([*RUN, "--results", str(tmp_path), *args]) == 2
    assert message in _one_error_line(capsys)
    assert not list(tmp_path.iterdir())  # nothing was started


def test_without_ray_installed_the_backend_is_one_error_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    assert main([*RUN, "--results", str(tmp_path), "--backend", "ray"]) == 2
    assert "needs Ray: `make venv` installs it" in _one_error_line(capsys)


def test_a_task_on_other_code_refuses_to_run(tmp_path):
    """The check a worker makes before training (here in this process): another
    package version than the driver's is refused, naming both."""
    with pytest.raises(cluster.CommitMismatch, match="runs other code .* than the driver"):
        cluster.train_remote(_config(), "smoke", {}, [("dense", 0)], True, "rse tree 0000")
