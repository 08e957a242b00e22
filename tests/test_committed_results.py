"""The committed `default` results: complete, produced by committed code, and found by
the current config (a changed hyperparameter changes the store folder, and this fails);
no store of an older config is shipped beside them."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

from rse import pipeline
from rse.configs import CONFIGS, make_config
from rse.report.plan import MAX_SEEDS
from rse.store_layout import RESULT_FILE

#: Experiments whose `default` runs are committed (the book shows them), and their seeds.
COMMITTED = {
    "reacher_fixed": range(5),
    "reacher_random": range(5),
    "mover": range(5),
    "flappy": range(5),
    "mario": range(5),
}
#: Experiments whose `default` results are being regenerated, and why: their store may
#: hold some finished runs (checked as the others), or none yet.
REGENERATING: dict[str, str] = {}
#: Profiles being trained to replace an experiment's `default` (as the paper's expert,
#: demonstrations and state models once replaced the smaller ones): their stores are
#: checked as a regenerating one's (finished steps from committed code, checkpoints of
#: unfinished steps only, demonstrations that replay).
PENDING: dict[str, str] = {}
#: Variants added after an experiment's committed `default` store (and the state models
#: only they use): trained in its PENDING store, which replaces it complete, or, without
#: one, into the committed store itself, whose finished runs of them are checked as a
#: regenerating store's (as the fixed reacher's GM at learning rate 1e-4 and the random
#: reacher's GAIfO were, until they were complete).
ADDED_SINCE_DEFAULT: dict[str, set[str]] = {}
#: every committed or pending store: (experiment, profile)
STORES = [(e, "default") for e in sorted(CONFIGS)] + sorted(PENDING.items())


def test_committed_and_regenerating_are_experiments():
    assert set(COMMITTED) | set(REGENERATING) <= set(CONFIGS)
    assert set(ADDED_SINCE_DEFAULT) <= set(PENDING) | set(COMMITTED)
    assert not set(COMMITTED) & set(REGENERATING)


def test_every_experiment_with_committed_results_is_listed():
    """A `default` store committed for an experiment in neither COMMITTED nor
    REGENERATING is an error (its completeness would go unchecked); an experiment with
    none (a new one) is fine."""
    committed = [
        e
        for e in sorted(CONFIGS)
        if pipeline.store_for(
            make_config(e, "default"), "default", pipeline.DEFAULT_RESULTS
        ).dir.exists()
    ]
    assert committed  # the check sees the committed stores
    unlisted = [e for e in committed if e not in COMMITTED and e not in REGENERATING]
    assert not unlisted, f"default results committed for {unlisted}: list them in COMMITTED"


def _names(config, seeds):
    return [
        "expert",
        "demos",
        *(f"models/{m.name}" for m in config.state_models),
        "checks/rewards",
        *pipeline.run_names(config, seeds),
    ]


def _check_finished(experiment, store, names):
    for name in names:
        if not store.is_done(name):
            continue
        prov = json.loads((store.path(name) / "provenance.json").read_text())
        assert len(prov["git_commit"]) == 40, f"{experiment} {name} was run from uncommitted code"


@pytest.mark.parametrize("experiment", sorted(CONFIGS))
def test_only_the_current_store_is_committed(experiment):
    profiles = ["default", *([PENDING[experiment]] if experiment in PENDING else [])]
    current = {
        pipeline.store_for(make_config(experiment, p), p, pipeline.DEFAULT_RESULTS).dir.name
        for p in profiles
    }
    found = [p.name for p in (pipeline.DEFAULT_RESULTS / experiment).glob("*") if p.is_dir()]
    assert set(found) <= current, f"{experiment}: stale stores {sorted(set(found) - current)}"


@pytest.mark.parametrize("experiment", sorted(COMMITTED))
def test_default_results_are_complete(experiment):
    config = make_config(experiment, "default")
    store = pipeline.store_for(config, "default", pipeline.DEFAULT_RESULTS)
    seeds = COMMITTED[experiment]
    new = [config.variant(v) for v in ADDED_SINCE_DEFAULT.get(experiment, ())]
    older_models = {v.model for v in config.variants if v not in new}
    added = {pipeline.run_name(v, s) for v in new for s in seeds} | {
        f"models/{v.model}" for v in new if v.model and v.model not in older_models
    }
    names = [n for n in _names(config, seeds) if n not in added]
    missing = [n for n in names if not store.is_done(n)]
    assert not missing, f"{store.dir}: not finished: {missing}"
    _check_finished(experiment, store, names + sorted(added))  # the added: those in
    for v in config.variants:
        if v.name in ADDED_SINCE_DEFAULT.get(experiment, ()):
            continue
        for s in seeds:
            result = store.result(pipeline.run_name(v, s))
            assert len(result["score"]) == len(result["episode"]) >= 2
            assert result["timesteps"][-1] == config.agent_steps_of(v.name)


@pytest.mark.parametrize(("experiment", "profile"), STORES)
def test_every_committed_step_is_a_finished_step_of_committed_code(experiment, profile):
    """Every step a committed store holds (a complete one's seeds beyond the book's, a
    seed plan's included; a regenerating or pending one's so far) is one of its config's
    steps, finished (valid), and made by committed code."""
    config = make_config(experiment, profile)
    store = pipeline.store_for(config, profile, pipeline.DEFAULT_RESULTS)
    if not store.dir.exists():
        pytest.skip(f"{experiment}: no committed {profile} results")
    found = sorted(
        p.parent.relative_to(store.dir).as_posix()
        for p in store.dir.rglob(RESULT_FILE)
        if p.relative_to(store.dir).parts[0] != "checkpoints"
        and not any(part.startswith(".tmp-") for part in p.parts)
    )
    known = set(pipeline.step_names(config, range(MAX_SEEDS)))  # a seed plan's at most
    stray = [n for n in found if n not in known]
    assert not stray, f"{store.dir}: steps of no variant or seed of the config: {stray}"
    broken = [n for n in found if not store.is_done(n)]
    assert not broken, f"{store.dir}: not valid: {broken}"
    _check_finished(experiment, store, found)


@pytest.mark.parametrize(("experiment", "profile"), STORES)
def test_committed_checkpoints_are_of_unfinished_runs(experiment, profile):
    """A checkpoint is committed only so that another session resumes its run
    (:mod:`rse.resume`) or its state model's fit: one of a finished run or model, or of
    none of the config's, is stale."""
    from rse.store_layout import model_key

    config = make_config(experiment, profile)
    store = pipeline.store_for(config, profile, pipeline.DEFAULT_RESULTS)
    root = store.dir / "checkpoints"
    for state in root.glob("**/state.json"):
        name = state.parent.relative_to(root).as_posix()
        assert name in pipeline.run_names(config, range(10)), f"{state.parent}: no such run"
        assert not store.is_done(name), f"{state.parent}: its run is finished"
        assert json.loads(state.read_text())["num_timesteps"] > 0
    for fit in root.glob("**/fit.pt"):  # a state model's fit in progress
        name = fit.parent.relative_to(root).as_posix()
        names = [model_key(m.name) for m in config.state_models]
        assert name in names, f"{fit.parent}: no such state model"
        assert not store.is_done(name), f"{fit.parent}: its model is stored"


@pytest.mark.parametrize(("experiment", "profile"), STORES)
def test_the_committed_demonstrations_are_recorded_or_documented(experiment, profile):
    """Every store commits its demonstrations: the file has the recorded sha256, or is a
    re-recording with its note (and then not the recording's sha256). Those with actions
    replay: from ``reset(seed)``, the recorded actions give the recorded states (to
    float32 rounding: another processor's kernels may differ in the last bits)."""
    from rse.demos import Demos
    from rse.store_layout import DEMOS, RE_RECORDED_FILE

    config = make_config(experiment, profile)
    store = pipeline.store_for(config, profile, pipeline.DEFAULT_RESULTS)
    if not store.is_done(DEMOS):
        pytest.skip(f"{experiment}: no committed demonstrations")
    assert store.demos_path.is_file(), f"{store.demos_path}: not committed"
    demos = Demos.load(store.demos_path, state_shape=pipeline.state_shape(config))
    recorded = store.result(DEMOS)
    assert demos.checksum() in pipeline.accepted_demo_checksums(store)
    re_recorded = (store.path(DEMOS) / RE_RECORDED_FILE).is_file()
    assert re_recorded == (demos.checksum() != recorded["checksum"])
    assert (demos.n_episodes, demos.n_transitions) == (
        recorded["n_episodes"],
        recorded["n_transitions"],
    )
    if demos.actions is None:  # Mario's, read from videos
        return
    env = pipeline.make_env(config)
    discrete = isinstance(env.action_space, gym.spaces.Discrete)
    for i in range(0, demos.n_episodes, max(1, demos.n_episodes // 3)):
        obs, _ = env.reset(seed=demos.seeds[i])
        np.testing.assert_array_equal(demos.states[i][0], obs)
        for t, action in enumerate(demos.actions[i]):
            obs = env.step(int(action[0]) if discrete else action)[0]
            np.testing.assert_allclose(
                demos.states[i][t + 1], obs, rtol=1e-5, atol=1e-5, err_msg=f"{i} {t}"
            )
    env.close()


@pytest.mark.slow
@pytest.mark.parametrize("experiment", sorted(CONFIGS))
def test_the_committed_reward_check_is_what_the_committed_models_give(experiment, tmp_path):
    """What each page says of its rewards (the reward check's table: which policy each
    estimated reward pays most, and whether the held-out expert comes first) is
    recomputed here from the committed expert and models, in a fresh store: the same
    per-episode rewards (to a processor's floating point), so the same intervals and
    the same verdicts."""
    import shutil

    from rse.store_layout import EXPERT, REWARD_CHECK, model_key

    config = make_config(experiment, "default")
    store = pipeline.store_for(config, "default", pipeline.DEFAULT_RESULTS)
    if not store.is_done(REWARD_CHECK):
        pytest.skip(f"{experiment}: no committed reward check")
    models = [model_key(m.name) for m in config.state_models]
    assert all(store.is_done(m) for m in models), f"{store.dir}: a state model is missing"
    fresh = pipeline.store_for(config, "default", tmp_path)
    for name in (EXPERT, *models):
        shutil.copytree(store.path(name), fresh.path(name))
    expert = pipeline.ensure_expert(config, fresh, progress=False).policy
    again = pipeline.ensure_reward_check(config, fresh, expert, progress=False)
    stored = store.result(REWARD_CHECK)
    assert again["seeds"] == stored["seeds"]
    assert set(again["rewards"]) == set(stored["rewards"])
    for reward, cells in stored["rewards"].items():
        assert again["rewards"][reward]["expert_first"] == cells["expert_first"], reward
        for policy in ("expert", "expert_moving", "random", "still"):
            np.testing.assert_allclose(
                again["rewards"][reward][policy]["per_episode"],
                cells[policy]["per_episode"],
                # another processor's float32 kernels, which closed-loop rollouts amplify
                # (measured on AVX2: 2e-5 on the mover's LSTM, 3.4e-3 on two of the random
                # reacher's 20 FM episodes); a changed model or code moves them far more
                rtol=1e-2,
                atol=1e-7,
                err_msg=f"{experiment} {reward} {policy}",
            )


def test_a_reward_check_lacking_a_reward_gets_it_and_keeps_the_others(tmp_path):
    """A variant added after the check was stored (as the fixed reacher's GM (9) at
    r_env's printed weight was) is checked before any agent trains on it: the stored
    check gets its cells, the same as a whole new check gives them; the other rewards'
    cells are kept as they were."""
    import json
    import shutil

    from rse.store_layout import EXPERT, PROVENANCE_FILE, RESULT_FILE, REWARD_CHECK, model_key

    config = make_config("mover", "default")
    store = pipeline.store_for(config, "default", pipeline.DEFAULT_RESULTS)
    fresh = pipeline.store_for(config, "default", tmp_path)
    for name in (EXPERT, REWARD_CHECK, *(model_key(m.name) for m in config.state_models)):
        shutil.copytree(store.path(name), fresh.path(name))
    stored = store.result(REWARD_CHECK)
    lacking = json.loads(json.dumps(stored))
    del lacking["rewards"]["lstm_selected"]
    (fresh.path(REWARD_CHECK) / RESULT_FILE).write_text(json.dumps(lacking))
    provenance = (fresh.path(REWARD_CHECK) / PROVENANCE_FILE).read_text()
    expert = pipeline.ensure_expert(config, fresh, progress=False).policy
    again = pipeline.ensure_reward_check(config, fresh, expert, progress=False)
    assert list(again["rewards"]) == [v.name for v in config.variants if v.model is not None]
    assert again["rewards"]["lstm"] == stored["rewards"]["lstm"]  # kept, not recomputed
    assert (fresh.path(REWARD_CHECK) / PROVENANCE_FILE).read_text() != provenance
    for policy in ("expert", "expert_moving", "random", "still"):
        np.testing.assert_allclose(
            again["rewards"]["lstm_selected"][policy]["per_episode"],
            stored["rewards"]["lstm_selected"][policy]["per_episode"],
            rtol=1e-2,
            atol=1e-7,
        )
    # a complete check is left alone
    before = (fresh.path(REWARD_CHECK) / PROVENANCE_FILE).read_text()
    pipeline.ensure_reward_check(config, fresh, expert, progress=False)
    assert (fresh.path(REWARD_CHECK) / PROVENANCE_FILE).read_text() == before


#: the committed models whose eval mode predicts worse than their train mode, each with
#: what shows it (the reward reads eval mode, so these rewards are not the
#: network their fit trained); a model listed here that no longer fails is an error
EVAL_MODE_WORSE = {
    ("reacher_random", "lstm"): "footnote 5's dropout between the layers at 20 epochs: "
    "eval 0.156 against train 0.0047 (benchmarks/eval_train.md, lstm_readings-*.md)",
}


def _vector_models():
    for experiment in sorted(COMMITTED):
        for spec in make_config(experiment, "default").state_models:
            if spec.kind in ("gm", "ns", "fm", "lstm"):
                yield experiment, spec.name


@pytest.mark.parametrize(("experiment", "model"), list(_vector_models()))
def test_a_committed_predictor_is_no_worse_in_eval_mode_than_in_train_mode(experiment, model):
    """A network trained with dropout should predict at least as well without it (its
    reward reads eval mode): the median error on 5,000 of its demonstrations' transitions
    in eval mode is at most that in train mode (dropout on), plus float32 noise; equal
    where it has no dropout. The known failures are listed in :data:`EVAL_MODE_WORSE`."""
    import torch

    from rse.demos import Demos
    from rse.models import load_state_model
    from rse.store_layout import model_key

    config = make_config(experiment, "default")
    store = pipeline.store_for(config, "default", pipeline.DEFAULT_RESULTS)
    m = load_state_model(store.path(model_key(model)) / "model.pt")
    demos = Demos.load(store.demos_path)
    w, nxt, a = demos.transitions(history=max(m.history_length, 1))
    idx = np.random.default_rng(0).permutation(len(nxt))[:5000]
    x, y = m.inputs_and_targets(w[idx], None if a is None else a[idx], nxt[idx])
    eval_error = np.median(np.linalg.norm(y - m.predict(x), axis=1))
    torch.manual_seed(0)
    m.train()
    with torch.no_grad():
        train_error = np.median(np.linalg.norm(y - m(torch.from_numpy(x)).numpy(), axis=1))
    worse = eval_error > train_error * (1 + 1e-5)
    assert worse == ((experiment, model) in EVAL_MODE_WORSE), (eval_error, train_error)


def _lstm_readings():
    import importlib.util

    from rse.pipeline.context import REPO_ROOT

    path = REPO_ROOT / "benchmarks" / "lstm_readings.py"
    spec = importlib.util.spec_from_file_location("lstm_readings", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_random_reachers_lstm_16_is_the_reading_its_committed_rule_picked():
    """LSTM (16) is the reading ``benchmarks/lstm_readings.py``'s rule picks from the
    committed measurements (its fit settings those of the reading, at the paper's 50
    epochs); the committed table is the one those measurements give; and the store's
    model is that reading's fit, weight for weight, once it is stored."""
    import torch

    from rse.models import load_state_model
    from rse.pipeline.state_models import model_hyper
    from rse.store_layout import model_key

    readings = _lstm_readings()
    rows = readings.recorded()
    chosen, why = readings.pick(rows)
    assert chosen is not None, why
    assert (readings.OUT.with_suffix(".md")).read_text() == readings.table()
    config = make_config("reacher_random", "default")
    (lstm,) = [v for v in config.variants if v.label == "LSTM (16)"]
    spec = next(s for s in config.state_models if s.name == lstm.model)
    hyper = model_hyper(config, spec)
    assert {k: hyper[k] for k in ("dropout_at", "residual")} == readings.READINGS[chosen][1]
    assert hyper["epochs"] == 50
    store = pipeline.store_for(config, "default", pipeline.DEFAULT_RESULTS)
    if not store.is_done(model_key(spec.name)):
        pytest.skip(f"{spec.name} is not stored yet")
    stored = load_state_model(store.path(model_key(spec.name)) / "model.pt")
    fit = torch.load(
        readings.HERE / "lstm_readings-work" / f"reading-{chosen}.pt", weights_only=True
    )
    assert len(fit["losses"]) == 50
    assert stored.hyper["losses"] == fit["losses"]
    for k, v in fit["model"].items():
        assert torch.equal(stored.state_dict()[k], v), k
