"""Configs: profiles merge over the defaults, the hash sees exactly the fields that
change runs, and the committed stores' hashes stay what they were."""

from __future__ import annotations

import dataclasses

import pytest

from rse.configs import CONFIGS, PROFILES, Claim, make_config, seed_list
from rse.errors import RseInputError

#: the hashes of the `default` stores (a changed hash orphans committed results: change
#: this table only together with regenerated results)
DEFAULT_HASHES = {
    "reacher_fixed": "1d462172",
    "reacher_random": "1fa073cf",
    "mover": "e46d0688",
    "flappy": "83697cb4",
    "mario": "dfbf01a9",
}


def test_every_experiment_has_the_three_profiles():
    for name, cls in CONFIGS.items():
        assert cls.experiment == name
        assert {"smoke", "default", "paper"} <= set(PROFILES[name])


@pytest.mark.parametrize("experiment", sorted(DEFAULT_HASHES))
def test_default_hash_is_pinned(experiment):
    assert make_config(experiment, "default").hash() == DEFAULT_HASHES[experiment]


def test_every_experiment_with_committed_results_is_pinned():
    from tests.test_committed_results import COMMITTED, REGENERATING

    assert set(COMMITTED) | set(REGENERATING) <= set(DEFAULT_HASHES)


def test_settings_merge_field_by_field():
    config = make_config("reacher_fixed", "smoke", ddpg={"batch_size": 32})
    assert config.ddpg.batch_size == 32
    assert config.ddpg.buffer_size == 20_000  # from the smoke profile, kept
    assert config.ddpg.net_arch == (400, 300)  # from the defaults
    with pytest.raises(RseInputError, match="ddpg"):
        make_config("reacher_fixed", "smoke", ddpg={"no_such": 1})
    with pytest.raises(RseInputError, match="no_such"):
        make_config("reacher_fixed", "smoke", no_such=1)


def test_hash_ignores_drawing_fields_and_sees_the_rest():
    base = make_config("reacher_fixed", "default")
    drawing = [f.name for f in dataclasses.fields(base) if not f.metadata["affects_runs"]]
    assert {"final_evaluations", "map_grid", "batch_agents"} <= set(drawing)
    for name in drawing:
        value = getattr(base, name)
        changed = dataclasses.replace(base, **{name: value + 1})
        assert changed.hash() == base.hash(), name
    for name in ("alpha", "agent_episodes", "learner"):
        value = getattr(base, name)
        other = "sb3" if name == "learner" else value + 1
        assert dataclasses.replace(base, **{name: other}).hash() != base.hash(), name


def test_claims_and_scales_are_values():
    for cls in CONFIGS.values():
        config = make_config(cls.experiment, "smoke")
        names = {v.name for v in cls.variants}
        for c in cls.claims + cls.ablation_claims:
            assert isinstance(c, Claim) and {c.a, c.b} - {None} <= names
        ablations = {v.name for v in cls.variants if v.ablation}
        for c in cls.ablation_claims:  # the page's ablation section, not the scoreboard
            assert c.a in ablations and c not in cls.claims, c.text
        for v in cls.variants:
            if v.model is not None:
                assert config.reward_scale(v) > 0
    mario = make_config("mario", "smoke")
    by = {v.name: v for v in mario.variants}
    assert mario.reward_offset(by["cnn3d_naive"], {}) == 1.0
    assert mario.reward_offset(by["cnn3d"], {"zeta": 0.02}) == 0.02
    assert dataclasses.replace(mario, zeta=0.03).reward_offset(by["cnn3d"], {"zeta": 0.02}) == 0.03


@pytest.mark.parametrize("experiment", sorted(CONFIGS))
def test_each_reward_has_a_budget_and_only_mario_gives_its_claims_more(experiment):
    """Mario's `default` trains the rewards its claims compare for `claim_agent_steps`
    and the others for `agent_steps`; every other experiment gives every reward
    `agent_steps_total`. The `paper` profile gives every reward the paper's budget."""
    for profile in ("smoke", "default", "paper"):
        config = make_config(experiment, profile)
        budgets = config.budgets
        assert set(budgets) == {v.name for v in config.variants}
        if experiment != "mario":
            assert set(budgets.values()) == {config.agent_steps_total}, profile
    mario = make_config("mario", "default")
    claimed = mario.compared
    assert claimed == {"cnn3d", "cnn3d_naive", "curiosity"}
    budgets = mario.budgets
    assert {budgets[v] for v in claimed} == {mario.claim_agent_steps} == {300_000}
    assert {b for v, b in budgets.items() if v not in claimed} == {mario.agent_steps}
    assert set(make_config("mario", "paper").budgets.values()) == {3_000_000}


def test_seeds_are_a_count_or_a_list():
    assert seed_list(3) == [0, 1, 2] and seed_list("3,4,5") == [3, 4, 5]
    assert seed_list([7]) == [7] and seed_list("2") == [0, 1]
    assert seed_list("3,") == [3]  # one seed: "3" alone is the count
    for bad in (0, "x", [1, 1], [-1], ",", "3,,", "0"):
        with pytest.raises(RseInputError, match="--seeds"):
            seed_list(bad)


def test_only_marios_budget_is_the_papers():
    """The paper gives a budget only for Mario (footnote 14: 3.0M steps); the other
    experiments' `paper` budgets are ours, and the pages must say so."""
    from rse.configs import CONFIGS

    gives = {name: make_config(name, "paper").paper_gives_budget for name in CONFIGS}
    assert gives == {name: name == "mario" for name in CONFIGS}


def test_a_field_added_at_none_leaves_older_stores_their_folder():
    """``lstm_epochs`` came after the random reacher's first `default` store (82a411e6,
    since replaced): at ``None`` (the GM's epochs, what that store did) it is not
    hashed, so that store's config still finds its folder; set, it is hashed."""
    settings = {"expert_episodes": 200, "gm_batch_size": 256, "gm_epochs": 5}
    former = make_config("reacher_random", "default", **settings, lstm_epochs=None)
    assert former.hash() == "82a411e6"
    lstm = next(s for s in former.state_models if s.kind == "lstm")
    assert former.model_hyper(lstm)["epochs"] == former.gm_epochs
    same = make_config("reacher_random", "default", **settings, lstm_epochs=former.gm_epochs)
    assert same.hash() != former.hash()
    assert same.model_hyper(lstm)["epochs"] == former.gm_epochs
    config = make_config("reacher_random", "default")
    assert (config.lstm_epochs, config.model_hyper(lstm)["epochs"]) == (20, 20)


def test_a_models_own_learning_rate_replaces_the_configs_for_it_alone():
    """The fixed reacher's τ^2k GM at a tenth of ``gm_learning_rate`` (an ablation): its
    fit reads 1e-4, the other GMs the config's; the random reacher's LSTM without dropout
    reads 0 and nothing else changes; neither is hashed (variants and models are the
    config's class, not its fields)."""
    from rse.pipeline.state_models import model_hyper

    config = make_config("reacher_fixed", "default")
    rates = {s.name: model_hyper(config, s)["learning_rate"] for s in config.state_models}
    assert rates.pop("gm_2k_low_lr") == 1e-4
    assert set(rates.values()) == {config.gm_learning_rate}
    assert config.hash() == DEFAULT_HASHES["reacher_fixed"]
    config = make_config("reacher_random", "default")
    specs = {s.name: s for s in config.state_models}
    plain, ablated = (model_hyper(config, specs[n]) for n in ("lstm", "lstm_no_dropout"))
    assert (plain["dropout"], ablated["dropout"]) == (config.lstm_dropout, 0.0)
    assert {k: v for k, v in ablated.items() if k != "dropout"} == {
        k: v for k, v in plain.items() if k != "dropout"
    }
    assert config.hash() == DEFAULT_HASHES["reacher_random"]
