"""A store that heals: a damaged or missing artefact of a finished step, a non-finite
number, or a step made from an input redone since, is corrupt, and redone."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
import torch

from rse import pipeline
from rse.configs import make_config
from rse.store import ResultsStore
from rse.store_layout import DEMOS, EXPERT, REWARD_CHECK, model_key


def _finished(store: ResultsStore, name: str, result: dict, files: dict | None = None) -> None:
    with store.writing(name) as tmp:
        for file, save in (files or {}).items():
            save(tmp / file)
        store.finish(tmp, result)


def _torch_file(path) -> None:
    torch.save({"w": torch.arange(1000.0)}, path)


def _state(store: ResultsStore, name: str) -> tuple[str, str | None]:
    (row,) = store.status([name])
    return row.state, row.problem


def test_a_nan_score_is_corrupt_and_no_nan_is_stored(tmp_path):
    store = ResultsStore(tmp_path, "exp", "smoke", "abcd1234")
    _finished(store, "dense/seed-0", {"score": [0.1, 0.2]})
    path = store.path("dense/seed-0") / "result.json"
    path.write_text('{"score": [NaN, 0.2]}')
    problem = "result.json holds a non-finite number (NaN)"
    assert _state(store, "dense/seed-0") == ("corrupt", problem)
    path.write_text('{"score": [0.1], "stats": {"low": -Infinity}}')  # anywhere in it
    assert "non-finite" in _state(store, "dense/seed-0")[1]
    with pytest.raises(ValueError, match="NaN or an infinity is not stored"):
        _finished(store, "dense/seed-1", {"score": [float("nan")]})
    assert not store.path("dense/seed-1").exists()


@pytest.mark.parametrize("damage", ["missing", "empty", "truncated", "flipped"])
@pytest.mark.parametrize(
    "name, file, result",
    [("models/gm", "model.pt", {"losses": [1.0]}), (EXPERT, "actor.pt", {"learner": "batched"})],
)
def test_a_missing_or_damaged_artefact_is_corrupt(tmp_path, damage, name, file, result):
    store = ResultsStore(tmp_path, "exp", "smoke", "abcd1234")
    _finished(store, name, result, {file: _torch_file})
    assert _state(store, name) == ("done", None)
    path = store.path(name) / file
    data = path.read_bytes()
    if damage == "missing":
        path.unlink()
    elif damage == "empty":
        path.write_bytes(b"")
    elif damage == "truncated":
        path.write_bytes(data[: len(data) // 2])
    else:  # one byte of a tensor's data changed: the member's CRC fails
        i = data.index(np.arange(1000.0, dtype=np.float32)[500:501].tobytes())
        path.write_bytes(data[:i] + bytes([data[i] ^ 1]) + data[i + 1 :])
    state, problem = _state(store, name)
    assert state == "corrupt" and file in problem
    assert not store.is_done(name)


def test_a_scripted_expert_needs_no_actor_and_missing_demos_are_not_corrupt(tmp_path):
    store = ResultsStore(tmp_path, "exp", "smoke", "abcd1234")
    _finished(store, EXPERT, {"kind": "scripted"})
    _finished(store, DEMOS, {"checksum": "x"})  # regenerated from the expert when read
    assert store.is_done(EXPERT) and store.is_done(DEMOS)


def test_a_step_made_from_an_input_redone_since_is_corrupt(tmp_path):
    inputs = {"models/gm": (DEMOS,), "gm": ("models/gm",), REWARD_CHECK: ("models/gm",)}
    store = ResultsStore(tmp_path, "exp", "smoke", "abcd1234", inputs)
    _finished(store, DEMOS, {"checksum": "x"})
    _finished(store, "models/gm", {"losses": [1.0]}, {"model.pt": _torch_file})
    _finished(store, REWARD_CHECK, {"rewards": {}})
    _finished(store, "gm/seed-0", {"score": [0.5]})
    _finished(store, "dense/seed-0", {"score": [0.5]})
    names = ["models/gm", REWARD_CHECK, "gm/seed-0", "dense/seed-0"]
    assert {r.state for r in store.status(names)} == {"done"}
    (store.path("models/gm") / "model.pt").unlink()  # the model lost: all it made too
    rows = {r.name: r for r in store.status(names)}
    assert {rows[n].state for n in ("models/gm", "gm/seed-0", REWARD_CHECK)} == {"corrupt"}
    assert rows["gm/seed-0"].problem.startswith("its input models/gm is corrupt (no model.pt")
    assert rows["dense/seed-0"].state == "done"  # not made from the model
    time.sleep(1.1)  # finished times have a second's resolution
    _finished(store, "models/gm", {"losses": [2.0]}, {"model.pt": _torch_file})  # redone
    rows = {r.name: r for r in store.status(names)}
    assert rows["models/gm"].state == "done"
    assert rows["gm/seed-0"].state == "corrupt"
    assert rows["gm/seed-0"].problem.startswith("made from an earlier models/gm (redone at")
    _finished(store, "gm/seed-0", {"score": [0.6]})
    assert store.is_done("gm/seed-0")


def test_step_inputs_of_a_config():
    config = make_config("reacher_random", "smoke")
    inputs = pipeline.step_inputs(config)
    assert inputs[DEMOS] == (EXPERT,)
    assert inputs[model_key("lstm")] == (DEMOS,)
    assert inputs["lstm"] == (model_key("lstm"),)
    assert inputs["bc"] == (DEMOS,) and inputs["gaifo"] == (DEMOS,)
    assert "dense" not in inputs and REWARD_CHECK not in inputs  # judged cell by cell


def test_the_committed_stores_have_no_step_older_than_its_inputs():
    """The rule holds for what is committed: nothing there is made from an input that
    was redone after it (else the store would retrain it)."""
    for store_dir in sorted(pipeline.DEFAULT_RESULTS.glob("*/default-*")):
        config = make_config(store_dir.parent.name, "default")
        store = pipeline.store_for(config, "default", pipeline.DEFAULT_RESULTS)
        assert store.dir == store_dir
        rows = store.status(pipeline.step_names(config, range(5)))
        bad = [(r.name, r.problem) for r in rows if r.state == "corrupt"]
        assert not bad, bad


def test_a_damaged_demonstrations_file_is_regenerated_and_checked(tmp_path):
    config = make_config("mover", "smoke")
    store = pipeline.store_for(config, "smoke", tmp_path)
    expert = pipeline.ensure_expert(config, store, progress=False).policy
    demos = pipeline.ensure_demos(config, store, expert, progress=False)
    before = json.loads((store.path(DEMOS) / "provenance.json").read_text())
    data = store.demos_path.read_bytes()
    store.demos_path.write_bytes(data[: len(data) // 3])
    assert store.is_done(DEMOS) is False
    again = pipeline.ensure_demos(config, store, expert, progress=False)
    assert again.checksum() == demos.checksum() == store.result(DEMOS)["checksum"]
    assert store.demos_path.read_bytes() == data
    # the step itself was not redone: what was made from it stays done
    assert json.loads((store.path(DEMOS) / "provenance.json").read_text()) == before


@pytest.mark.parametrize("experiment", ["mover", "flappy"])
def test_a_scripted_experts_demonstrations_come_out_the_same_every_time(tmp_path, experiment):
    """The planner draws from its own generator: demonstrations made twice from the
    expert that ``ensure_expert`` returned were different before (the second call went
    on drawing), so a regenerated file could never match its checksum."""
    config = make_config(experiment, "smoke")
    store = pipeline.store_for(config, "smoke", tmp_path)
    expert = pipeline.ensure_expert(config, store, progress=False).policy
    first = pipeline.generate_demos(config, expert, progress=False)
    assert pipeline.generate_demos(config, expert, progress=False).checksum() == first.checksum()


def test_identical_stores_have_identical_models(tmp_path):
    """A model keeps its demonstrations' path relative to its store, so two stores made
    alike hold the same bytes (the absolute path made them differ)."""
    config = make_config("mover", "smoke")
    files = []
    for root in ("a", "b"):
        store = pipeline.store_for(config, "smoke", tmp_path / root)
        expert = pipeline.ensure_expert(config, store, progress=False).policy
        demos = pipeline.ensure_demos(config, store, expert, progress=False)
        spec = config.state_models[0]
        model = pipeline.ensure_state_model(config, store, spec, demos, progress=False)
        assert model.hyper["demos"].startswith("demos/demos.npz")
        files.append((store.path(model_key(spec.name)) / "model.pt").read_bytes())
    assert files[0] == files[1]


def test_a_model_redone_gets_its_reward_checked_again_and_the_others_kept(tmp_path):
    """The reward check is judged cell by cell: after a state model is lost and redone,
    the next check recomputes the rewards made of it and keeps every other cell as it
    was (a whole new check would recompute them all)."""
    config = make_config("mover", "smoke")
    store = pipeline.store_for(config, "smoke", tmp_path)
    pipeline.prepare(config, store)
    spec = config.state_models[-1]
    made_of = {v.name for v in config.variants if v.model == spec.name}
    # a mark in every cell's expert mean: kept cells keep it, recomputed ones lose it
    path = store.path(REWARD_CHECK) / "result.json"
    check = json.loads(path.read_text())
    for cells in check["rewards"].values():
        cells["expert"]["mean"] = 123.0
    path.write_text(json.dumps(check))
    before = store.result(REWARD_CHECK)["rewards"]
    (store.path(model_key(spec.name)) / "model.pt").unlink()
    assert not store.is_done(model_key(spec.name))
    time.sleep(1.1)  # finished times have a second's resolution
    pipeline.prepare(config, store)  # the model refitted, then the check
    after = store.result(REWARD_CHECK)["rewards"]
    assert made_of and set(after) == set(before) and len(made_of) < len(after)
    for reward, cells in before.items():
        if reward in made_of:
            assert after[reward]["expert"]["mean"] != 123.0, reward  # checked again
        else:
            assert after[reward] == cells, reward  # kept, not recomputed
    fin = lambda n: json.loads((store.path(n) / "provenance.json").read_text())["finished_utc"]  # noqa: E731
    assert fin(REWARD_CHECK) >= fin(model_key(spec.name))
