"""The typed records (issue 49): a claim's result, the stored reward check, the expert
handle. Their JSON forms are the dicts the stores and pages held before them, and a
value no producer can give raises."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from rse import pipeline
from rse.configs import make_config
from rse.report import check_claims, claims_on_store
from rse.report.plan import claims_as_planned, plan_for
from rse.report.records import CLAIM_KEYS, ClaimResult
from rse.reward_check_rule import CheckCell, RewardCheck, RewardCheckRow, check_passes
from rse.store_layout import EXPERT, REWARD_CHECK, model_key

#: the experiments whose committed stores the tests read (a trained expert, a scripted
#: one, a store with a committed seed plan)
COMMITTED = ("reacher_random", "mover")


def _committed(name: str):
    config = make_config(name, "default")
    store = pipeline.store_for(config, "default", pipeline.DEFAULT_RESULTS)
    return config, store, range(config.book_seeds)


def _old_row(c: ClaimResult) -> dict:
    """The row as ``check_claims`` built it before the record (its 13 keys, in order)."""
    return {
        "claim": c.claim,
        "a": c.a,
        "b": c.b,
        "test": c.test,
        "window": c.window,
        "difference": c.difference,
        "interval": c.interval,
        "p_improvement": c.p_improvement,
        "seeds": c.seeds,
        "caveats": list(c.caveats),
        "verdict": c.verdict,
        "reason": c.reason,
        "holds": c.verdict == "reproduced",
    }


@pytest.mark.parametrize("name", COMMITTED)
def test_a_committed_stores_claims_round_trip_through_their_json(name):
    """Every claim of a committed store: ``to_json`` is the old 13-key dict, key order
    included (the bytes ``headline.json`` writes), and ``from_json`` of it, also after a
    trip through JSON text, is the same record; a planned claim adds ``planned`` last."""
    config, store, seeds = _committed(name)
    claims = claims_on_store(config, store, seeds)
    assert claims
    for c in claims:
        row = c.to_json()
        assert tuple(row) == CLAIM_KEYS
        assert json.dumps(row) == json.dumps(_old_row(c))
        assert ClaimResult.from_json(row) == c
        assert ClaimResult.from_json(json.loads(json.dumps(row))) == c
        assert c.holds == (c.verdict == "reproduced")
    planned = claims_as_planned(config, store, seeds, plan_for(config, store, seeds))
    assert name != "mover" or any(c.planned is not None for c in planned)  # its plan's claim
    for c in planned:
        row = c.to_json()
        if c.planned is not None:
            assert list(row) == [*CLAIM_KEYS, "planned"]
            assert json.dumps(row) == json.dumps(_old_row(c) | {"planned": c.planned})
        assert ClaimResult.from_json(row) == c


def _claim(**change) -> dict:
    row = {
        "claim": "A is above B",
        "a": "a",
        "b": "b",
        "test": "above",
        "window": "final",
        "difference": 0.2,
        "interval": 0.1,
        "p_improvement": 0.9,
        "seeds": 5,
        "caveats": [],
        "verdict": "reproduced",
        "reason": None,
        "holds": True,
    }
    return row | change


@pytest.mark.parametrize(
    "change, match",
    [
        ({"verdict": "mostly reproduced", "holds": False}, "unknown verdict"),
        ({"holds": False}, "disagrees with verdict"),
        ({"verdict": "inconclusive"}, "disagrees with verdict"),
        ({"holds": 1}, "disagrees with verdict"),
        ({"test": "beyond"}, "unknown test"),
        ({"seeds": -1}, "not a count"),
        ({"difference": float("nan")}, "not finite"),
        ({"interval": float("inf")}, "not finite"),
        ({"interval": -0.1}, "negative half-width"),
        ({"p_improvement": 1.5}, "outside"),
        ({"planned": 0}, "planned=0"),
        ({"planned": 9, "planned_pending": "x"}, "planned and pending"),
    ],
)
def test_a_claim_result_no_rule_could_give_raises(change, match):
    with pytest.raises(ValueError, match=match):
        ClaimResult.from_json(_claim(**change))


def test_a_claim_it_cannot_test_may_carry_no_number():
    row = _claim(verdict="not testable", holds=False, difference=float("nan"), reason="why")
    assert math.isnan(ClaimResult.from_json(row).difference)


def test_a_stays_claim_with_an_empty_late_window_is_not_testable():
    """A seed whose last third of training holds no whole episode has no share
    (:func:`late_stuck_shares` gives NaN): the claim is "not testable", saying so, and
    its row is a valid record (the smoke profile's Mario runs are that short)."""
    config = make_config("mario", "smoke")
    claim = next(c for c in config.claims if c.test == "stays")
    stays = {claim.a: np.array([1.0, np.nan])}
    if claim.floor:
        stays[claim.floor] = np.array([1.0, 1.0])
    (row,) = check_claims(config, {}, stays, claims=[claim])
    assert row.verdict == "not testable" and "no training episode" in row.reason


def test_a_claim_results_json_needs_its_keys_and_no_others():
    ClaimResult.from_json(_claim())
    row = _claim()
    del row["holds"]
    with pytest.raises(ValueError, match="lacks"):
        ClaimResult.from_json(row)
    with pytest.raises(ValueError, match="unknown keys"):
        ClaimResult.from_json(_claim(verdcit="reproduced"))


def test_a_claim_result_is_frozen_and_a_plan_changes_a_copy():
    c = ClaimResult.from_json(_claim(caveats=["floor: A and B below 0.2"]))
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.verdict = "contradicted"  # type: ignore[misc]
    assert c.caveats == ("floor: A and B below 0.2",)
    assert (c.low, c.high) == pytest.approx((0.1, 0.3))
    pending = c.pending("planned 9 seeds: 3 of 18 runs in")
    assert list(pending.to_json())[-1] == "planned_pending" and c.planned_pending is None
    assert pending.at_planned(9).to_json()["planned"] == 9
    assert "planned_pending" not in pending.at_planned(9).to_json()


@pytest.mark.parametrize("name", COMMITTED)
def test_a_committed_reward_check_reads_as_stored(name):
    """The typed check of a committed store: its JSON is the stored file's, each cell
    its stored numbers, and it passes where the one rule says so on the raw dicts."""
    config, store, _ = _committed(name)
    raw = store.result(REWARD_CHECK)
    check = RewardCheck.from_json(raw)
    assert check.to_json() == raw
    assert json.dumps(check.to_json(), sort_keys=True) == json.dumps(raw, sort_keys=True)
    assert list(check.rewards) == list(raw["rewards"])
    for v in config.variants:
        if v.name not in check.rewards:
            continue
        row, cells = check.rewards[v.name], raw["rewards"][v.name]
        assert row.expert.mean == cells["expert"]["mean"]
        assert (row.random.low, row.still.high) == (cells["random"]["low"], cells["still"]["high"])
        assert row.expert.episodes == len(row.expert.per_episode) == len(check.seeds["expert"])
        assert row.expert_first == cells["expert_first"]
        offset = config.reward_offset(v, store.result(model_key(v.model)))
        assert row.passes(v.psi, offset) == check_passes(cells, v.psi, offset)


def test_a_bad_reward_check_raises():
    cell = {"mean": 0.5, "low": 0.4, "high": 0.6, "episodes": 2, "per_episode": [0.4, 0.6]}
    assert CheckCell.from_json(cell).to_json() == cell
    with pytest.raises(ValueError, match="empty"):
        CheckCell.from_json(cell | {"low": 0.7})
    with pytest.raises(ValueError, match="counts 3 episodes"):
        CheckCell.from_json(cell | {"episodes": 3})
    with pytest.raises(ValueError, match="unknown keys"):
        CheckCell.from_json(cell | {"median": 0.5})
    row = {"expert": cell, "random": cell, "still": cell, "expert_first": False}
    assert RewardCheckRow.from_json(row).to_json() == row
    with pytest.raises(ValueError, match="not a bool"):
        RewardCheckRow.from_json(row | {"expert_first": "no"})
    with pytest.raises(ValueError, match="lacks"):
        RewardCheck.from_json({"seeds": {}})


def test_ensure_expert_gives_a_named_handle():
    """The mover's scripted expert from its committed store: the handle names the policy
    and the stored result, and is frozen."""
    config, store, _ = _committed("mover")
    handle = pipeline.ensure_expert(config, store, progress=False)
    assert isinstance(handle, pipeline.ExpertHandle)
    assert handle.result == store.result(EXPERT)
    assert callable(handle.policy)
    with pytest.raises(dataclasses.FrozenInstanceError):
        handle.result = {}  # type: ignore[misc]
