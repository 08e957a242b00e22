"""The committed `default` results: complete, produced by committed code, and found by
the current config (a changed hyperparameter changes the store folder, and this fails)."""

from __future__ import annotations

import json

import pytest

from rse import experiments as ex

#: Experiments whose `default` runs are committed (the book shows them).
COMMITTED = ["reacher_fixed", "mover", "reacher_random", "flappy", "mario"]
SEEDS = range(3)
#: Provenance known to name no clean commit, and why (the book says so too).
KNOWN = {
    ("reacher_fixed", "demos"): "written before provenance took the commit at import: it "
    "took the one at the end of the step, while rse/ had uncommitted edits",
}


@pytest.mark.parametrize("experiment", COMMITTED)
def test_default_results_are_complete(experiment):
    config = ex.make_config(experiment, "default")
    store = ex.store_for(config, "default", ex.DEFAULT_RESULTS)
    names = [
        "expert",
        "demos",
        *(f"models/{m.name}" for m in config.state_models),
        *ex.run_names(config, SEEDS),
    ]
    missing = [n for n in names if not store.is_done(n)]
    assert not missing, f"{store.dir}: not finished: {missing}"
    for name in names:
        prov = json.loads((store.path(name) / "provenance.json").read_text())
        if (experiment, name) not in KNOWN:
            assert len(prov["git_commit"]) == 40, f"{name} was run from uncommitted code"
    for name in ex.run_names(config, SEEDS):
        result = store.result(name)
        assert len(result["score"]) == len(result["episode"]) >= 2
        assert result["timesteps"][-1] == config.agent_steps_total
