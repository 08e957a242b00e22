import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from rse.store import ResultsStore, config_hash


def _store(root):
    return ResultsStore(root, "exp", "smoke", "abcd1234")


def test_finished_run_is_stored_with_provenance(tmp_path):
    store = _store(tmp_path)
    with store.writing("dense/seed-0") as tmp:
        store.finish(tmp, {"score": [0.1, 0.5]})
    assert store.is_done("dense/seed-0")
    assert store.result("dense/seed-0") == {"score": [0.1, 0.5]}
    prov = (store.path("dense/seed-0") / "provenance.json").read_text()
    for key in ("git_commit", "environment_lock_sha256", "versions", "wall_time_s"):
        assert key in prov
    assert [s.state for s in store.status(["dense/seed-0", "dense/seed-1"])] == ["done", "pending"]


def test_exception_leaves_nothing(tmp_path):
    store = _store(tmp_path)
    with pytest.raises(KeyboardInterrupt):
        with store.writing("dense/seed-0") as tmp:
            (tmp / "half.json").write_text("{")
            raise KeyboardInterrupt
    assert not store.is_done("dense/seed-0")
    assert list(store.path("dense").iterdir()) == []


def test_body_must_write_a_result(tmp_path):
    store = _store(tmp_path)
    with pytest.raises(RuntimeError, match="without writing result.json"):
        with store.writing("x"):
            pass
    assert not store.is_done("x")


@pytest.mark.integration
def test_killed_run_is_redone(tmp_path):
    """kill -9 in the middle of a run: nothing looks finished, status says interrupted,
    and the next invocation redoes the run and removes the leftover."""
    code = textwrap.dedent(
        f"""
        import time
        from rse.store import ResultsStore
        store = ResultsStore({str(tmp_path)!r}, "exp", "smoke", "abcd1234")
        with store.writing("dense/seed-0") as tmp:
            (tmp / "curve.partial").write_text("1,2,3")
            print("writing", flush=True)
            time.sleep(60)
            store.finish(tmp, {{"score": [1.0]}})
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "writing"
    store = _store(tmp_path)
    assert store.status(["dense/seed-0"])[0].state == "running"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    time.sleep(0.1)
    assert not store.is_done("dense/seed-0")
    assert store.status(["dense/seed-0"])[0].state == "interrupted"
    with store.writing("dense/seed-0") as tmp:
        store.finish(tmp, {"score": [2.0]})
    assert store.result("dense/seed-0") == {"score": [2.0]}
    assert sorted(p.name for p in store.path("dense").iterdir()) == ["seed-0"]


def test_config_hash_is_stable_and_sensitive():
    assert config_hash({"a": 1, "b": 2}) == config_hash({"b": 2, "a": 1})
    assert config_hash({"a": 1}) != config_hash({"a": 2})


def test_demos_are_regenerated_and_checked(tmp_path, monkeypatch):
    """A missing demonstrations file is rolled out again from the expert and must match
    the recorded checksum."""
    from rse import pipeline
    from rse.configs import make_config

    config = make_config("reacher_fixed", "smoke", demo_episodes=3, demo_subset_episodes=2)
    store = pipeline.store_for(config, "smoke", tmp_path)

    def policy(obs):
        return np.tanh(obs[..., 7:9] * -10.0)

    first = pipeline.ensure_demos(config, store, policy, progress=False)
    (store.path("demos") / "demos.npz").unlink()
    again = pipeline.ensure_demos(config, store, policy, progress=False)
    assert again.checksum() == first.checksum()
    (store.path("demos") / "demos.npz").unlink()
    with pytest.raises(RuntimeError, match="differ from the recorded"):
        pipeline.ensure_demos(config, store, lambda obs: policy(obs) * 0.5, progress=False)
    assert not (store.path("demos") / "demos.npz").exists()  # a mismatch is not kept
    Demos = type(first)
    Demos.from_trajectories([s * 2 for s in first.states]).save(store.path("demos") / "demos.npz")
    with pytest.raises(RuntimeError, match="differ from the recorded"):  # nor a replaced file
        pipeline.ensure_demos(config, store, policy, progress=False)
    monkeypatch.setenv("RSE_ACCEPT_DEMOS", "1")
    (store.path("demos") / "demos.npz").unlink()
    with pytest.warns(UserWarning, match="using them"):
        pipeline.ensure_demos(config, store, lambda obs: policy(obs) * 0.5, progress=False)


def test_a_re_recording_is_accepted_only_as_documented(tmp_path):
    """Where the recording cannot be made again bitwise, :func:`re_record_demos` keeps
    the regeneration beside a note; the recorded result is untouched, the note's
    checksum is accepted from then on (and nothing else is), and a page says so."""
    from rse import pipeline
    from rse.configs import make_config
    from rse.errors import RseInputError

    config = make_config("reacher_fixed", "smoke", demo_episodes=3, demo_subset_episodes=2)
    store = pipeline.store_for(config, "smoke", tmp_path)

    def policy(obs):
        return np.tanh(obs[..., 7:9] * -10.0)

    def other(obs):  # the same expert on other floating point, as far as the test goes
        return policy(obs) * (1 - 1e-6)

    recorded = pipeline.ensure_demos(config, store, policy, progress=False)
    result = store.result("demos")
    assert pipeline.demos_note(store) == ""
    pipeline.re_record_demos(
        store, pipeline.generate_demos(config, policy, progress=False), why="x"
    )
    assert pipeline.demos_note(store) == ""  # the recording itself: kept, no note
    short = make_config("reacher_fixed", "smoke", demo_episodes=2, demo_subset_episodes=2)
    with pytest.raises(RseInputError, match="not the same demonstrations"):
        pipeline.re_record_demos(
            store, pipeline.generate_demos(short, other, progress=False), why="x"
        )
    assert store.demos_path.is_file() and pipeline.demos_note(store) == ""

    again = pipeline.generate_demos(config, other, progress=False)
    pipeline.re_record_demos(store, again, why="the test says so")
    assert again.checksum() != recorded.checksum()
    assert store.result("demos") == result  # the recording's record stays
    assert (
        pipeline.ensure_demos(config, store, policy, progress=False).checksum() == again.checksum()
    )
    note = pipeline.demos_note(store)
    assert "re-recording" in note and "the test says so" in note
    assert recorded.checksum()[:12] in note and again.checksum()[:12] in note
    store.demos_path.unlink()  # regenerated as the re-recording: accepted
    assert (
        pipeline.ensure_demos(config, store, other, progress=False).checksum() == again.checksum()
    )
    store.demos_path.unlink()  # the original expert: accepted (the recorded checksum)
    pipeline.ensure_demos(config, store, policy, progress=False)
    store.demos_path.unlink()  # anything else: refused
    with pytest.raises(RuntimeError, match="differ from the recorded"):
        pipeline.ensure_demos(config, store, lambda obs: policy(obs) * 0.5, progress=False)


def test_a_batch_that_fails_leaves_no_finished_run(tmp_path, monkeypatch):
    """The runs of a batch are stored together at its end: an exception mid-way (as a
    kill would) leaves none finished and no temporary folder, and the next call trains
    them all."""
    import rse.batched
    from rse import pipeline
    from rse.configs import make_config

    config = make_config("reacher_fixed", "smoke", expert_episodes=2, agent_episodes=2)
    store = pipeline.store_for(config, "smoke", tmp_path)
    pipeline.ensure_expert(config, store, progress=False)
    runs = [(v, 0) for v in config.variants if v.model is None and not v.behaviour_cloning]
    real = rse.batched.run_agents

    def dies(agent, envs, seeds, total, *args, **kwargs):
        real(agent, envs, seeds, total // 2, *args, **kwargs)
        raise KeyboardInterrupt

    monkeypatch.setattr(rse.batched, "run_agents", dies)
    with pytest.raises(KeyboardInterrupt):
        pipeline.train_batch(config, store, runs, progress=False)
    assert not any(store.is_done(pipeline.run_name(v, s)) for v, s in runs)
    assert not list(store.dir.rglob(".tmp-*"))
    monkeypatch.setattr(rse.batched, "run_agents", real)
    names = pipeline.train_batch(config, store, runs, progress=False)
    assert names == [pipeline.run_name(v, s) for v, s in runs]
    for v, s in runs:
        result = store.result(pipeline.run_name(v, s))
        assert result["batch"] == len(runs) and result["learner"] == rse.batched.LEARNER
        assert result["timesteps"][-1] == config.agent_steps_of(v.name)


def test_a_batch_shares_one_budget(tmp_path, monkeypatch):
    """Where a config gives some rewards a budget of their own, the DDPG runs are
    batched only with runs of the same budget, and a batch that mixes budgets is refused
    before anything is written."""
    from rse import pipeline
    from rse.configs import make_config
    from rse.configs.reacher import ReacherConfig

    config = make_config("reacher_fixed", "smoke")
    monkeypatch.setattr(
        ReacherConfig, "agent_steps_of", lambda self, v: 200 if v in ("gm", "dense") else 400
    )
    todo = [(v, s) for s in range(3) for v in config.variants if not v.behaviour_cloning]
    tasks = pipeline.plan_tasks(config, todo, 2, lambda _: None)
    batched = [runs for runs, b in tasks if b]
    names = sorted(pipeline.run_name(v, s) for runs in batched for v, s in runs)
    assert names == sorted(
        pipeline.run_name(v, s) for v, s in todo if pipeline.uses_batched_learner(config, v)
    )
    for runs in batched:
        assert len({config.agent_steps_of(v.name) for v, _ in runs}) == 1
    store = pipeline.store_for(config, "smoke", tmp_path)
    by = {v.name: v for v in config.variants}
    with pytest.raises(ValueError, match="must share a budget"):
        pipeline.train_batch(config, store, [(by["gm"], 0), (by["sparse"], 0)], progress=False)
    assert not store.dir.exists() or not list(store.dir.rglob("*"))


def test_pages_show_the_stores_path_relative_to_the_repository(tmp_path):
    from rse.store import REPO_ROOT, shown_path

    assert shown_path(REPO_ROOT / "data" / "results" / "mover") == "data/results/mover"
    assert shown_path(tmp_path) == str(tmp_path)  # outside the repository: as given
