"""What a user's mistakes, signals and a second process do to a store: the faults of an
adversarial pass, each kept as a test. Nothing half-written is left, nothing corrupt is
taken as finished, bad input gets one ``error:`` line and exit 2."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from rse.demos import Demos
from rse.errors import RseInputError
from rse.models import fit_state_model
from rse.rewards import EstimatedReward, EstimatedRewardWrapper
from rse.store import ResultsStore
from rse.store_layout import LOCK_FILE
from rse.watchdog import start_time
from tests.test_cli import _one_error_line, run_cli

# -- workers of a --jobs 2 run: stopped with their parent ------------------------------

# A parent that trains two slow "runs" in a local pool exactly as `rse run --jobs 2`
# does (rse.pipeline.run._pool_run, its worker setup and the CLI's SIGTERM handling),
# each worker holding a run's temporary folder open in the store.
POOL_PARENT = """
import os, signal, sys, time
from rse import cli
from rse.pipeline import run
from rse.store import ResultsStore

ROOT = {root!r}

def slow(seed):
    store = ResultsStore(ROOT, "exp", "smoke", "abcd1234")
    with store.writing(f"dense/seed-{{seed}}") as tmp:
        os.write(1, f"worker {{seed}} started\\n".encode())  # one write: lines never interleave
        time.sleep(120)
        store.finish(tmp, {{"score": [1.0]}})
    return seed

if __name__ == "__main__":
    signal.signal(signal.SIGTERM, cli._terminate)
    # as an interactive shell starts a command (a background job, as `make test &` runs
    # this, inherits SIGINT ignored, and Python then keeps it ignored)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        run._pool_run(slow, [0, 1], 2, print)
    except KeyboardInterrupt:
        print("interrupted", flush=True)
        sys.exit(130)
"""


def _group(pgid: int) -> list[int]:
    """The live (not zombie) processes of a process group."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            out.append(int(stat.parent.name))
    return out


def _start_pool_parent(tmp_path: Path) -> subprocess.Popen:
    script = tmp_path / "parent.py"
    script.write_text(textwrap.dedent(POOL_PARENT.format(root=str(tmp_path / "store"))))
    proc = subprocess.Popen(
        [sys.executable, str(script)],
        stdout=subprocess.PIPE,
        text=True,
        start_new_session=True,
        cwd=tmp_path,
    )
    started = {proc.stdout.readline().strip() for _ in range(2)}
    assert started == {"worker 0 started", "worker 1 started"}
    assert len(_group(proc.pid)) >= 3  # the parent and its two workers
    return proc


def _wait_empty(pgid: int, seconds: float) -> list[int]:
    deadline = time.time() + seconds
    while time.time() < deadline and _group(pgid):
        time.sleep(0.2)
    return _group(pgid)


def _leftovers(tmp_path: Path) -> list[str]:
    return sorted(p.name for p in (tmp_path / "store").rglob(".tmp-*"))


@pytest.mark.integration
@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads process groups from /proc")
def test_kill_9_of_the_parent_stops_its_workers(tmp_path):
    proc = _start_pool_parent(tmp_path)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    left = _wait_empty(proc.pid, 15)
    if left:  # do not leave them running for the rest of the suite
        os.killpg(proc.pid, signal.SIGKILL)
    assert left == [], "workers outlived their parent"
    assert _leftovers(tmp_path) == []  # each removed its run's temporary folder


@pytest.mark.integration
@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads process groups from /proc")
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_to_the_parent_alone_stops_the_run_now(tmp_path, sig):
    """SIGTERM (timeout, SLURM) or SIGINT to the parent's pid only: the parent stops
    its workers and says "interrupted" at once, without waiting for their runs."""
    proc = _start_pool_parent(tmp_path)
    start = time.time()
    os.kill(proc.pid, sig)
    try:
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert "interrupted" in out and proc.returncode == 130
    assert time.time() - start < 30
    assert _wait_empty(proc.pid, 10) == []
    assert _leftovers(tmp_path) == []


# -- one writer at a time; a finished run never vanishes -------------------------------

WRITER = """
import sys
from rse.store import ResultsStore
store = ResultsStore({root!r}, "exp", "smoke", "abcd1234")
for i in range({n}):
    with store.writing("dense/seed-0") as tmp:
        store.finish(tmp, {{"score": [float(i)], "writer": sys.argv[1]}})
"""


@pytest.mark.integration
def test_two_writers_of_one_run_both_succeed_and_a_reader_always_sees_it(tmp_path):
    store = ResultsStore(tmp_path, "exp", "smoke", "abcd1234")
    with store.writing("dense/seed-0") as tmp:
        store.finish(tmp, {"score": [0.0]})
    script = tmp_path / "writer.py"
    script.write_text(WRITER.format(root=str(tmp_path), n=150))
    writers = [
        subprocess.Popen([sys.executable, str(script), w], stderr=subprocess.PIPE, text=True)
        for w in "ab"
    ]
    missing = 0
    while any(w.poll() is None for w in writers):
        missing += not store.is_done("dense/seed-0")
    errors = [w.communicate()[1] for w in writers]
    assert [w.returncode for w in writers] == [0, 0], errors
    assert missing == 0, "a finished run vanished while it was replaced"
    assert store.result("dense/seed-0")["writer"] in ("a", "b")
    assert sorted(p.name for p in store.path("dense").iterdir()) == ["seed-0"]


def test_two_savers_of_one_model_file_both_succeed(tmp_path, expert_demos):
    model = fit_state_model("gm", expert_demos.subset(2, 0), epochs=1, progress=False)
    path = tmp_path / "gm.pt"
    failures: list[BaseException] = []

    def save() -> None:
        for _ in range(50):
            try:
                model.save(path)
            except BaseException as e:  # noqa: BLE001 - collected for the assertion
                failures.append(e)

    threads = [threading.Thread(target=save) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert failures == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gm.pt"]


LOCKER = """
import sys, time
from rse.store import ResultsStore
store = ResultsStore({root!r}, "exp", "smoke", "abcd1234")
with store.lock(log=lambda m: print(m, flush=True)):
    print("holding", flush=True)
    time.sleep(float(sys.argv[1]))
"""


@pytest.mark.integration
def test_the_store_lock_names_its_holder_and_dies_with_it(tmp_path):
    script = tmp_path / "locker.py"
    script.write_text(LOCKER.format(root=str(tmp_path)))
    store = ResultsStore(tmp_path, "exp", "smoke", "abcd1234")
    holder = subprocess.Popen(
        [sys.executable, str(script), "60"], stdout=subprocess.PIPE, text=True
    )
    assert holder.stdout.readline().strip() == "holding"
    assert store.locked_by_other()
    assert f"pid {holder.pid}" in (store.dir / LOCK_FILE).read_text()
    waiter = subprocess.Popen([sys.executable, str(script), "0"], stdout=subprocess.PIPE, text=True)
    line = waiter.stdout.readline()
    assert "waiting for the store's lock" in line and f"pid {holder.pid}" in line
    holder.kill()  # no cleanup runs: the kernel drops the lock, no stale lock is left
    holder.wait()
    assert waiter.stdout.readline().strip() == "holding"
    assert waiter.wait(timeout=30) == 0
    assert not store.locked_by_other()


def test_a_stale_folder_of_a_reused_pid_is_not_running(tmp_path):
    """A temporary folder records its writer's pid and start time: a live process with
    the same pid that started at another time is not its writer."""
    store = ResultsStore(tmp_path, "exp", "smoke", "abcd1234")
    stale = store.path("dense") / f".tmp-seed-0-{os.getpid()}.1.deadbeef"
    stale.mkdir(parents=True)
    assert store.status(["dense/seed-0"])[0].state == "interrupted"
    with store.writing("dense/seed-0") as tmp:
        assert store.status(["dense/seed-0"])[0].state == "running"
        store.finish(tmp, {"score": [1.0]})
    assert not stale.exists() and store.is_done("dense/seed-0")


@pytest.mark.slow
def test_two_concurrent_runs_on_one_store_store_every_run_once(tmp_path):
    """Two `rse run`s of one experiment on one store: the second waits for the first's
    lock, then finds everything done; both exit 0 and every run is stored once, valid.
    (The second imports the CLI beside the first, then starts when the first holds the
    lock: its own start-up would otherwise outlast the first's short run.)"""
    from rse import pipeline
    from rse.configs import make_config

    args = ["run", "mover", "--profile", "smoke", "--seeds", "1,", "--rewards", "dense"]
    args += ["--results", str(tmp_path)]
    second = (
        "import sys; from rse.cli import main; sys.stdin.readline(); sys.exit(main(sys.argv[1:]))"
    )
    pipes = {"stdout": subprocess.PIPE, "stderr": subprocess.PIPE}
    procs = [
        subprocess.Popen([sys.executable, "-m", "rse", *args], **pipes),
        subprocess.Popen([sys.executable, "-c", second, *args], stdin=subprocess.PIPE, **pipes),
    ]
    store = pipeline.store_for(make_config("mover", "smoke"), "smoke", tmp_path)
    deadline = time.time() + 300
    while not store.locked_by_other() and procs[0].poll() is None and time.time() < deadline:
        time.sleep(0.05)
    if not store.locked_by_other():
        for p in procs:
            p.kill()
        raise AssertionError(f"the first run never took the store's lock: {procs[0].communicate()}")
    procs[1].stdin.write(b"go\n")
    procs[1].stdin.flush()
    outs = [p.communicate(timeout=900) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [o[1][-2000:] for o in outs]
    assert outs[0][0].decode().splitlines()[0].startswith("store ")
    assert "waiting for the store's lock" in outs[1][0].decode()
    assert "0 of 1 runs to train" in outs[1][0].decode()
    names = pipeline.step_names(make_config("mover", "smoke"), [1])
    assert {r.state for r in store.status(names)} <= {"done", "pending"}
    assert store.is_done("dense/seed-1")
    assert not list(store.dir.rglob(".tmp-*"))


# -- corrupt results are reported and redone -------------------------------------------


@pytest.mark.parametrize(
    "damage, problem",
    [
        (lambda p: (p / "result.json").write_text('{"score": [0.1,'), "not valid JSON"),
        (lambda p: (p / "result.json").write_text(""), "not valid JSON"),
        (lambda p: (p / "result.json").write_text("[1, 2]"), "not a JSON object"),
        (lambda p: (p / "provenance.json").unlink(), "no provenance.json"),
        (lambda p: (p / "result.json").write_text('{"score": "0.1"}'), "not a list of numbers"),
        (
            lambda p: (p / "result.json").write_text('{"score": [1.0], "episode": [0, 1]}'),
            "differ in length",
        ),
    ],
)
def test_a_corrupt_run_is_reported_and_redone(tmp_path, damage, problem):
    store = ResultsStore(tmp_path, "exp", "smoke", "abcd1234")
    with store.writing("dense/seed-0") as tmp:
        store.finish(tmp, {"score": [0.5], "episode": [0]})
    damage(store.path("dense/seed-0"))
    assert not store.is_done("dense/seed-0")
    (row,) = store.status(["dense/seed-0"])
    assert row.state == "corrupt" and problem in row.problem
    with pytest.raises(RseInputError, match=problem):
        store.result("dense/seed-0")
    with store.writing("dense/seed-0") as tmp:  # what the pipeline does with it
        store.finish(tmp, {"score": [0.7], "episode": [0]})
    assert store.result("dense/seed-0")["score"] == [0.7]


@pytest.mark.integration
def test_status_reports_a_corrupt_step_of_a_real_store(tmp_path):
    """`rse status` on a store with a truncated result: one "corrupt" row saying why,
    the other rows as they are, exit 0."""
    from rse import pipeline
    from rse.configs import make_config

    config = make_config("mover", "smoke")
    store = pipeline.store_for(config, "smoke", tmp_path)
    with store.writing("expert") as tmp:
        store.finish(tmp, {"kind": "scripted"})
    (store.path("expert") / "result.json").write_text('{"kind": "scr')
    proc = run_cli(
        "status", "mover", "--profile", "smoke", "--seeds", "1", "--results", str(tmp_path)
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines()[0] == f"store {store.dir}"
    (row,) = [line for line in proc.stdout.splitlines() if line.split()[1:2] == ["expert"]]
    assert row.split()[0] == "corrupt" and "not valid JSON" in row


def test_a_truncated_expert_actor_is_one_error_line(tmp_path):
    from rse.configs import make_config
    from rse.pipeline.expert_policy import _load_actor

    path = tmp_path / "actor.pt"
    torch.save({"w": torch.zeros(3)}, path)
    path.write_bytes(path.read_bytes()[:40])
    with pytest.raises(RseInputError, match="unreadable expert actor"):
        _load_actor(make_config("reacher_fixed", "smoke"), path)


# -- degenerate models are refused, nothing written ------------------------------------


def _npz(tmp_path: Path, name: str, **arrays) -> Path:
    path = tmp_path / name
    np.savez(path, **arrays)
    return path


def _sane(folder: Path) -> Path:
    """Demonstrations a fit would take: two episodes of unit vectors."""
    return _npz(folder, "ok.npz", states=np.eye(9), lengths=np.array([5, 4]))


@pytest.mark.parametrize(
    "make, extra, message",
    [
        (
            lambda d: _npz(d, "huge.npz", states=np.full((9, 9), 1e30), lengths=np.array([5, 4])),
            ["--epochs", "1"],
            "fit diverged",
        ),
        (
            lambda d: _npz(d, "wide.npz", states=np.full((9, 9), 1e39), lengths=np.array([5, 4])),
            [],
            "NaN or inf (as float32)",
        ),
        (
            _sane,
            ["--batch-size", "-1"],
            "batch_size",
        ),
        (
            _sane,
            ["--batch-size", "0"],
            "batch_size",
        ),
        (
            _sane,
            ["--epochs", "0"],
            "epochs",
        ),
        (
            _sane,
            ["--seed", "-3"],
            "--seed",
        ),
        (
            lambda d: _npz(d, "floats.npz", states=np.eye(9), lengths=np.array([5.0, 4.0])),
            [],
            "lengths must be integers",
        ),
        (
            lambda d: _npz(d, "scalar.npz", states=np.array(3.0), lengths=np.array([1])),
            [],
            "states have shape ()",
        ),
    ],
)
@pytest.mark.integration
def test_fit_refuses_degenerate_input_and_writes_nothing(tmp_path, make, extra, message):
    demos = make(tmp_path)
    out = tmp_path / "out" / "m.pt"
    line = _one_error_line(run_cli("fit", "gm", "--demos", str(demos), "--out", str(out), *extra))
    assert message in line
    assert not (tmp_path / "out").exists() or list((tmp_path / "out").iterdir()) == []


@pytest.mark.integration
def test_a_npy_renamed_npz_is_named(tmp_path):
    np.save(tmp_path / "a.npy", np.zeros((5, 9)))
    (tmp_path / "a.npy").rename(tmp_path / "a.npz")
    line = _one_error_line(
        run_cli("fit", "gm", "--demos", str(tmp_path / "a.npz"), "--out", str(tmp_path / "m.pt"))
    )
    assert "a.npz" in line and "not an .npz archive" in line


@pytest.mark.integration
def test_fit_out_a_directory_is_refused_before_fitting(tmp_path, expert_demos):
    expert_demos.save(tmp_path / "d.npz")
    (tmp_path / "models").mkdir()
    line = _one_error_line(
        run_cli("fit", "gm", "--demos", str(tmp_path / "d.npz"), "--out", str(tmp_path / "models"))
    )
    assert "is a directory" in line
    assert list((tmp_path / "models").iterdir()) == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.npz", "models"]


@pytest.fixture
def tiny_disk(tmp_path):
    """A 200 KB file system (tmpfs; needs root, as CI and the dev machines have)."""
    mount = tmp_path / "disk"
    mount.mkdir()
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=200k", "tmpfs", str(mount)], capture_output=True
    )
    if done.returncode != 0:
        pytest.skip("cannot mount a tmpfs here")
    yield mount
    subprocess.run(["umount", str(mount)], check=False)


@pytest.mark.integration
def test_a_full_disk_is_one_line_naming_the_file(tiny_disk, tmp_path, expert_demos):
    expert_demos.save(tmp_path / "d.npz")
    out = tiny_disk / "gm.pt"  # a 400-300-400 GM is ~1 MB
    line = _one_error_line(
        run_cli("fit", "gm", "--demos", str(tmp_path / "d.npz"), "--out", str(out), "--epochs", "1")
    )
    assert str(out) in line and "No space left on device" in line
    assert list(tiny_disk.iterdir()) == []


@pytest.mark.slow
def test_a_full_disk_under_a_run_is_one_line_naming_the_file(tiny_disk):
    """The mover's smoke store (~1 MB) does not fit: one line naming the file that did
    not fit; every step that looks finished is complete, no temporary folder is left."""
    proc = run_cli(
        "run", "mover", "--profile", "smoke", "--seeds", "1", "--results", str(tiny_disk)
    )
    line = _one_error_line(proc)
    assert "No space left on device" in line and str(tiny_disk) in line
    (store_dir,) = tiny_disk.glob("mover/smoke-*")
    store = ResultsStore(tiny_disk, "mover", *store_dir.name.split("-"))
    finished = [str(r.parent.relative_to(store_dir)) for r in store_dir.rglob("result.json")]
    assert finished and all(store.is_done(n) for n in finished)
    assert not list(tiny_disk.rglob(".tmp-*"))


@pytest.fixture
def read_only_dir(tmp_path):
    """A folder nobody, root included, can write in (``chattr +i``)."""
    folder = tmp_path / "ro"
    folder.mkdir()
    if subprocess.run(["chattr", "+i", str(folder)], capture_output=True).returncode != 0:
        pytest.skip("chattr +i is not available here")
    yield folder
    subprocess.run(["chattr", "-i", str(folder)], check=False)


@pytest.mark.integration
def test_fit_out_in_a_read_only_folder_is_refused_before_fitting(read_only_dir, tmp_path):
    Demos.from_trajectories([np.eye(9)]).save(tmp_path / "d.npz")
    out = read_only_dir / "m.pt"
    line = _one_error_line(
        run_cli("fit", "gm", "--demos", str(tmp_path / "d.npz"), "--out", str(out))
    )
    assert "--out" in line and "not writable" in line


@pytest.mark.integration
@pytest.mark.parametrize("where", ["file", "under_file", "read_only"])
def test_a_bad_results_folder_is_refused_before_any_work(tmp_path, where, request):
    if where == "read_only":
        results = request.getfixturevalue("read_only_dir") / "results"
    else:
        (tmp_path / "a_file").write_text("x")
        results = tmp_path / "a_file" / ("results" if where == "under_file" else "")
    line = _one_error_line(
        run_cli("run", "mover", "--profile", "smoke", "--seeds", "1", "--results", str(results))
    )
    assert "--results" in line and str(results).rstrip("/") in line


@pytest.mark.integration
def test_a_seed_numpy_cannot_take_is_refused_before_any_work(tmp_path):
    line = _one_error_line(
        run_cli(
            "run", "mover", "--profile", "smoke", "--seeds", f"{2**32},", "--results", str(tmp_path)
        )
    )
    assert "2**32" in line
    assert list(tmp_path.iterdir()) == []


# -- the API: the package's input error, not TypeError or ValueError -------------------


def test_api_bad_input_raises_the_input_error(expert_demos, tmp_path):
    expert_demos.save(tmp_path / "d.npz")
    model = fit_state_model("gm", expert_demos.subset(2, 0), epochs=1, progress=False)
    for bad in (
        lambda: Demos.from_trajectories(None),
        lambda: Demos.from_trajectories(np.zeros((5, 9))),
        lambda: Demos.load(tmp_path / "d.npz", state_shape="nine"),
        lambda: EstimatedReward(model, psi="bogus"),
        lambda: EstimatedReward(model, scale=float("nan")),
        lambda: EstimatedReward(model, offset=float("inf")),
        lambda: fit_state_model("gm", expert_demos, learning_rate=float("nan")),
        lambda: fit_state_model("gm", expert_demos, epochs=0),
        lambda: fit_state_model("gm", expert_demos, epochs=2.5),
    ):
        with pytest.raises(RseInputError):
            bad()
    assert Demos.load(tmp_path / "d.npz", state_shape=9).state_shape == (9,)


def test_a_reward_for_another_env_fails_at_wrapping():
    import gymnasium as gym

    demos = Demos.from_trajectories([np.random.default_rng(0).normal(size=(30, 4))])
    model = fit_state_model("gm", demos, epochs=1, progress=False)  # 4-d states
    with pytest.raises(RseInputError, match="states of size 4"):
        EstimatedRewardWrapper(gym.make("rse/ReacherFixed-v0"), EstimatedReward(model))


def test_a_missing_mario_rom_is_one_error_line(monkeypatch, tmp_path):
    pytest.importorskip("gym_super_mario_bros")
    from gym_super_mario_bros import smb_env

    from rse.envs import mario

    monkeypatch.setattr(smb_env, "smb1_rom_path", lambda: str(tmp_path / "missing.nes"))
    with pytest.raises(RseInputError, match="ROM is missing") as e:
        mario.MarioEnv()
    assert "missing.nes" in str(e.value) and "\n" not in str(e.value)


@pytest.mark.integration
def test_the_demos_command_says_its_store_first(tmp_path):
    proc = run_cli("demos", "mover", "--profile", "smoke", "--results", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    first = proc.stdout.splitlines()[0]
    assert first.startswith("store ") and str(tmp_path) in first
    assert not list(tmp_path.rglob(".tmp-*"))


def test_kept_files_are_readable_by_others(tmp_path, expert_demos):
    """Atomic writes go through a temporary file of their own (mkstemp's is 0600): the
    file kept has the mode a plain open() gives."""
    umask = os.umask(0)
    os.umask(umask)
    expert_demos.save(tmp_path / "d.npz")
    fit_state_model("gm", expert_demos.subset(2, 0), epochs=1, progress=False).save(
        tmp_path / "m.pt"
    )
    with open(tmp_path / "plain", "w"):
        pass
    for name in ("d.npz", "m.pt", "plain"):
        assert (tmp_path / name).stat().st_mode & 0o777 == 0o666 & ~umask


def test_a_killed_ray_workers_scratch_folder_is_removed_by_the_next_task(tmp_path):
    from rse import cluster

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f"{cluster.SCRATCH_PREFIX}abcd1234-{dead.pid}-x1y2"
    live = tmp_path / f"{cluster.SCRATCH_PREFIX}abcd1234-{os.getpid()}-z3w4"
    for folder in (stale, live):
        (folder / "store").mkdir(parents=True)
    assert cluster.remove_stale_scratch(tmp_path) == [stale]
    assert live.exists() and not stale.exists()


RAY_DRIVER = """
import time
from rse import cluster
cluster.connect(None)
print("ready", flush=True)
time.sleep(120)
"""


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads process states from /proc")
def test_a_zombie_is_not_alive():
    """A killed process not yet reaped by its parent (a zombie, as killed Ray processes
    become under a PID 1 that never waits) is dead to the watchdog and to the store's
    stale-writer check."""
    from rse.atomic_write import writer_alive

    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        started = start_time(child.pid)
        assert started is not None and writer_alive(f"{child.pid}.{started}.0")
        os.kill(child.pid, signal.SIGKILL)
        deadline = time.time() + 10
        while time.time() < deadline and "Z" not in Path(f"/proc/{child.pid}/stat").read_text():
            time.sleep(0.05)
        assert start_time(child.pid) is None
        assert not writer_alive(f"{child.pid}.{started}.0")
    finally:
        child.kill()
        child.wait()


WATCHED_TREE = """
import subprocess, sys, time
grandchild = "import time; time.sleep(60)"
child = (
    "import subprocess, sys, time; time.sleep(1);"
    f"g = subprocess.Popen([sys.executable, '-c', {grandchild!r}]);"
    "print('grandchild', g.pid, flush=True); time.sleep(60)"
)
c = subprocess.Popen([sys.executable, "-c", child])
print("child", c.pid, flush=True)
time.sleep(3)
"""


@pytest.mark.skipif(not hasattr(os, "pidfd_open"), reason="learns of a death by a pidfd")
def test_the_watchdog_kills_what_was_born_after_its_last_look():
    """A process started between the watchdog's looks (as a raylet on a loaded machine
    starts its idle workers seconds late) dies with the rest: the watchdog learns of the
    death at once, not at its next look, and stops and searches the noted processes'
    trees before it kills."""
    from rse.watchdog import watch

    parent = subprocess.Popen(
        [sys.executable, "-c", WATCHED_TREE], stdout=subprocess.PIPE, text=True
    )
    pids: dict[str, int] = {}
    try:
        name, pid = parent.stdout.readline().split()
        pids[name] = int(pid)
        killed: list[int] = []
        looked = threading.Event()
        watcher = threading.Thread(
            target=lambda: killed.extend(watch(parent.pid, every=60, on_ready=looked.set))
        )
        watcher.start()
        assert looked.wait(10)
        name, pid = parent.stdout.readline().split()  # born after the watchdog's first look
        pids[name] = int(pid)
        watcher.join(30)
        assert not watcher.is_alive(), "the watchdog waited for its next look"
        assert sorted(killed) == sorted(pids.values())
        deadline = time.time() + 10
        while time.time() < deadline and any(start_time(p) for p in pids.values()):
            time.sleep(0.1)
        assert not any(start_time(p) for p in pids.values())
    finally:
        for p in pids.values():
            with contextlib.suppress(ProcessLookupError):
                os.kill(p, signal.SIGKILL)
        parent.kill()
        parent.wait()


@pytest.mark.integration
@pytest.mark.xdist_group("ray")
@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads process trees from /proc")
def test_kill_9_of_a_ray_driver_takes_its_local_cluster_with_it(tmp_path):
    """A driver that started a local Ray cluster, killed by SIGKILL: the cluster's
    processes (GCS, raylet, its agents and workers) are gone a few seconds later."""
    pytest.importorskip("ray")
    from rse.watchdog import descendants

    script = tmp_path / "driver.py"
    script.write_text(RAY_DRIVER)
    proc = subprocess.Popen(
        [sys.executable, str(script)], stdout=subprocess.PIPE, text=True, start_new_session=True
    )
    try:
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(3)  # the raylet starts its agents
        ray_processes = descendants(proc.pid)
        assert len(ray_processes) >= 3
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        deadline = time.time() + 30
        alive = ray_processes
        while time.time() < deadline and alive:
            time.sleep(0.5)
            alive = {p: t for p, t in ray_processes.items() if start_time(p) == t}
        assert alive == {}, "Ray processes outlived their driver"
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


@pytest.mark.slow
def test_a_truncated_result_is_redone_by_the_next_run(tmp_path):
    """`rse run`, a run's result.json truncated afterwards, `rse run` again: the
    damaged run is trained again and stored valid; the others are kept as they were."""
    from rse import pipeline
    from rse.configs import make_config

    args = ["run", "mover", "--profile", "smoke", "--seeds", "1", "--rewards", "dense,lstm"]
    args += ["--results", str(tmp_path)]
    assert run_cli(*args).returncode == 0
    store = pipeline.store_for(make_config("mover", "smoke"), "smoke", tmp_path)
    kept = (store.path("lstm/seed-0") / "provenance.json").read_text()
    damaged = store.path("dense/seed-0") / "result.json"
    damaged.write_text(damaged.read_text()[:40])
    assert store.status(["dense/seed-0"])[0].state == "corrupt"
    proc = run_cli(*args)
    assert proc.returncode == 0, proc.stderr
    assert "1 of 2 runs to train" in proc.stdout
    assert store.is_done("dense/seed-0") and store.result("dense/seed-0")["score"]
    assert (store.path("lstm/seed-0") / "provenance.json").read_text() == kept


# -- values that would train or write nonsense: one error line, before any work ---------


@pytest.mark.parametrize(
    "args, words",
    [
        (["run", "mover", "--profile", "smoke", "--rewards", ","], "names no reward"),
        (["run", "mover", "--profile", "smoke", "--seeds", "99999999999999999999"], "a count"),
        (["status", "mover", "--profile", "smoke", "--seeds", "10001"], "a count is 1"),
        (["plan", "mover", "--profile", "smoke", "--budget", "inf"], "finite core-hours"),
        (["plan", "mover", "--profile", "smoke", "--budget", "nan"], "finite core-hours"),
        (
            ["imitate", "Pendulum-v1", "--demos", "DEMOS", "--scale", "0"],
            "scale must be a finite number > 0",
        ),
        (
            ["imitate", "Pendulum-v1", "--demos", "DEMOS", "--scale", "-1"],
            "scale must be a finite number > 0",
        ),
        (
            ["imitate", "Pendulum-v1", "--demos", "DEMOS", "--steps", "200"]
            + ["--evaluations", "999"],
            "at most steps + 1",
        ),
        (
            ["run", "mover", "--profile", "smoke", "--backend", "ray", "--address", "localhost:1"],
            "no Ray cluster at --address 'localhost:1'",
        ),
    ],
)
@pytest.mark.integration
def test_a_value_that_would_train_nonsense_is_one_error_line(tmp_path, args, words):
    demos = Path(__file__).parents[1] / "data" / "imitate" / "demos" / "Pendulum-v1.npz"
    args = [str(demos) if a == "DEMOS" else a for a in args]
    if args[0] == "imitate":
        args += ["--results", str(tmp_path / "out")]
    else:
        args += ["--results", str(tmp_path / "results")]
    start = time.time()
    line = _one_error_line(run_cli(*args))
    assert words in line, line
    assert time.time() - start < 60  # refused, not tried (a bad Ray address retried 150 s)
    assert not (tmp_path / "out").exists() and not list(tmp_path.glob("results/*/*/*"))


@pytest.mark.integration
def test_status_of_a_results_path_that_is_a_file_is_one_error_line(tmp_path):
    (tmp_path / "f").write_text("x")
    line = _one_error_line(run_cli("status", "mover", "--results", str(tmp_path / "f")))
    assert "is a file" in line


@pytest.mark.integration
def test_a_model_of_another_env_and_complex_states_are_one_error_line(tmp_path):
    """``imitate --model-file`` with a model fitted on 9-d states on Pendulum's 3-d ones,
    and ``fit`` on complex-valued states (their imaginary parts were dropped with a
    warning): one error line each, naming the file and what does not fit."""
    from rse.demos import Demos

    rng = np.random.default_rng(0)
    nine = Demos.from_trajectories([rng.normal(size=(20, 9)).astype(np.float32)] * 3)
    fit_state_model("gm", nine, epochs=1, hidden=[8, 8, 8], progress=False).save(
        tmp_path / "gm9.pt"
    )
    demos = Path(__file__).parents[1] / "data" / "imitate" / "demos" / "Pendulum-v1.npz"
    line = _one_error_line(
        run_cli(
            "imitate",
            "Pendulum-v1",
            "--demos",
            str(demos),
            "--model-file",
            str(tmp_path / "gm9.pt"),
            "--results",
            str(tmp_path / "out"),
        )
    )
    assert "gm9.pt" in line and "states of size 9" in line and "(3,)" in line
    np.savez(tmp_path / "c.npz", states=np.ones((6, 3), np.complex64), lengths=np.array([3, 3]))
    line = _one_error_line(
        run_cli("fit", "gm", "--demos", str(tmp_path / "c.npz"), "--out", str(tmp_path / "m.pt"))
    )
    assert "complex dtype complex64" in line and not (tmp_path / "m.pt").exists()


@pytest.mark.integration
def test_a_worker_stopped_in_its_start_up_leaves_at_once_not_after_the_grace_timer():
    """A pool worker whose parent died before its initializer ran stops itself there
    (``SystemExit`` from :func:`rse.pipeline.run._worker_init`); the backstop timer that
    stop arms must not hold the interpreter open for ``STOP_GRACE_S`` (it did: a
    non-daemon timer kept such workers about 20 s past a ``kill -9`` of the parent)."""
    from rse.pipeline.run import STOP_GRACE_S

    code = textwrap.dedent(
        """
        import sys, time
        from rse.pipeline.run import _worker_init
        print(time.monotonic(), flush=True)
        _worker_init(-1)  # not this process's parent: as if it had died
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    started = float(proc.stdout.readline())
    proc.wait(timeout=60)
    gone = time.monotonic()
    assert proc.returncode == 128 + signal.SIGTERM
    assert gone - started < STOP_GRACE_S / 2, f"{gone - started:.1f} s after the stop"
