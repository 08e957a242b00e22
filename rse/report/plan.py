"""The seed plan: which inconclusive claims get more seeds, decided from the pilot
(the store's first seeds) and committed before any of those seeds trains.

For every inconclusive claim the pilot's spread gives the seeds that would decide it
either way (:func:`rse.report.seeds_to_decide`), were the mean difference to stay as
measured; its cost is the core-hours of the runs it adds, at each variant's measured
rate (the mean core-seconds of its pilot runs, a batch's shared among its runs). The
plan takes the claims decided within :data:`MAX_SEEDS` seeds, cheapest per claim first
(a variant already extended for another claim costs nothing again), while the total
stays within the budget. The final verdict is taken at the planned seed count, whatever
it shows: a plan is written once (:func:`write_plan` refuses to replace one).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from rse.atomic_write import write_json
from rse.configs import ExperimentConfig, seeds_text
from rse.errors import RseInputError
from rse.report.claims import claims_on_store, seeds_to_decide
from rse.report.records import ClaimResult
from rse.store import ResultsStore
from rse.store_layout import run_key

#: the most seeds a plan gives any variant of one experiment
MAX_SEEDS = 20
#: where the committed plans live, one per experiment
PLANS = Path(__file__).resolve().parents[2] / "data" / "plans"


def variant_rates(
    config: ExperimentConfig, store: ResultsStore, seeds: Sequence[int]
) -> dict[str, float]:
    """variant → the mean core-seconds of one of its stored runs of ``seeds``."""
    out = {}
    for v in config.variants:
        status = [r for r in store.status([run_key(v.name, s) for s in seeds]) if r.state == "done"]
        if status:
            out[v.name] = float(np.mean([r.wall_share_s for r in status]))
    return out


def half_width_at(half: float, n: int, k: int) -> float:
    """The 95% t half-width over ``k`` seeds at the spread that gave ``half`` over ``n``."""
    sd = half * np.sqrt(n) / stats.t.ppf(0.975, n - 1)
    return float(stats.t.ppf(0.975, k - 1) * sd / np.sqrt(k))


def seed_plan(
    config: ExperimentConfig,
    store: ResultsStore,
    pilot: Sequence[int],
    budget_core_h: float,
    max_seeds: int = MAX_SEEDS,
) -> dict[str, Any]:
    """The plan for one experiment from its ``pilot`` seeds (see the module docstring).

    Returns:
        ``claims``: per inconclusive claim its pilot numbers, the seeds that would decide
        it and as what, the planned seed count (``None``: not extended, and why), the
        half-width expected there and the core-hours it adds; ``variants``: the seeds
        planned per variant; ``cost_core_h``; the pilot, budget and store.
    """
    n = len(pilot)
    rates = variant_rates(config, store, pilot)
    rows = []
    for c in claims_on_store(config, store, pilot):
        if c.verdict != "inconclusive":
            continue
        decided = seeds_to_decide(c.test, c.difference, c.interval, n, config.near_margin)
        rows.append(
            {
                "claim": c.claim,
                "a": c.a,
                "b": c.b,
                "test": c.test,
                "pilot": {
                    "seeds": n,
                    "difference": c.difference,
                    "low": c.difference - c.interval,
                    "high": c.difference + c.interval,
                },
                "seeds_to_decide": None if decided is None else decided[0],
                "would_be": None if decided is None else decided[1],
            }
        )
    planned: dict[str, int] = {}

    def added_cost(row: dict[str, Any]) -> float:
        k = row["seeds_to_decide"]
        return sum(
            max(0, k - max(planned.get(v, n), n)) * rates[v] / 3600
            for v in (row["a"], row["b"])
            if v
        )

    total = 0.0
    todo = [
        r for r in rows if r["seeds_to_decide"] is not None and r["seeds_to_decide"] <= max_seeds
    ]
    for r in rows:
        r["planned_seeds"], r["cost_core_h"] = None, 0.0
        if r["seeds_to_decide"] is None:
            r["why_not"] = "more seeds at this spread would not decide it"
        elif r["seeds_to_decide"] > max_seeds:
            r["why_not"] = f"it needs {r['seeds_to_decide']} seeds, over {max_seeds}"
        elif any(v not in rates for v in (r["a"], r["b"]) if v):
            r["why_not"] = "a variant has no stored pilot run to price it"
            todo.remove(r)
    while todo:
        best = min(todo, key=added_cost)
        todo.remove(best)
        cost = added_cost(best)
        if total + cost > budget_core_h:
            best["why_not"] = f"over the budget: it adds {cost:.2f} core-h"
            continue
        total += cost
        k = best["seeds_to_decide"]
        for v in (best["a"], best["b"]):
            if v:
                planned[v] = max(planned.get(v, n), k)
        best["planned_seeds"], best["cost_core_h"] = k, cost
    for r in rows:
        if r["planned_seeds"] is not None:
            r["expected_half_width"] = half_width_at(
                (r["pilot"]["high"] - r["pilot"]["low"]) / 2, n, r["planned_seeds"]
            )
    return {
        "experiment": config.experiment,
        "store": store.dir.name,
        "pilot_seeds": list(pilot),
        "max_seeds": max_seeds,
        "budget_core_h": budget_core_h,
        "rates_core_s": rates,
        "claims": rows,
        "variants": planned,
        "cost_core_h": total,
        "commands": [
            f"python -m rse run {config.experiment} --rewards {v} --seeds "
            + seeds_text(range(n, k))
            for v, k in sorted(planned.items())
        ],
    }


def write_plan(plan: dict[str, Any], folder: str | os.PathLike = PLANS) -> Path:
    """Write ``<folder>/<experiment>.json`` (atomically); a plan already there is never
    replaced: the verdicts are taken at the seeds it planned."""
    path = Path(folder) / f"{plan['experiment']}.json"
    if path.exists():
        raise RseInputError(f"{path}: a plan is written once; its seeds decide the verdicts")
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json(path, plan)
    return path


def load_plan(experiment: str, folder: str | os.PathLike = PLANS) -> dict[str, Any] | None:
    """The committed plan of ``experiment``, or ``None``."""
    path = Path(folder) / f"{experiment}.json"
    return json.loads(path.read_text()) if path.is_file() else None


def plan_for(
    config: ExperimentConfig, store: ResultsStore, seeds: Sequence[int]
) -> dict[str, Any] | None:
    """The committed plan that applies to ``store`` at ``seeds``: the experiment's, made
    on this store's config with ``seeds`` as its pilot; ``None`` otherwise (another
    profile, other seeds, no plan)."""
    plan = load_plan(config.experiment)
    if plan is None or plan["store"].rsplit("-", 1)[-1] != store.config_hash:
        return None
    return plan if list(seeds) == plan["pilot_seeds"] else None


def claims_as_planned(
    config: ExperimentConfig,
    store: ResultsStore,
    seeds: Sequence[int],
    plan: dict[str, Any] | None,
) -> list[ClaimResult]:
    """:func:`claims_on_store` at ``seeds`` (the pilot), each claim that ``plan`` extends
    taken at its planned seeds instead once all their runs are stored
    (:attr:`~rse.report.records.ClaimResult.planned`: the count), or, until then, the
    pilot's with :attr:`~rse.report.records.ClaimResult.planned_pending` saying how many
    of its planned runs are in. A plan of another config's store is an error."""
    out = claims_on_store(config, store, seeds)
    if plan is None:
        return out
    if plan["store"].rsplit("-", 1)[-1] != store.config_hash:
        raise RseInputError(
            f"the plan of {config.experiment} is for store {plan['store']}, not {store.dir.name}"
        )
    planned = {_compares(r): r for r in plan["claims"] if r["planned_seeds"]}
    for i, c in enumerate(out):
        r = planned.get(_compares(c))
        if r is None:
            continue
        k = r["planned_seeds"]
        at_k = {x.claim: x for x in claims_on_store(config, store, range(k))}
        if c.claim in at_k:
            out[i] = at_k[c.claim].at_planned(k)
        else:
            names = [run_key(v, s) for v in (r["a"], r["b"]) if v for s in range(k)]
            done = sum(map(store.is_done, names))
            out[i] = c.pending(f"planned {k} seeds: {done} of {len(names)} runs in")
    return out


def planned_runs(plan: dict[str, Any]) -> list[str]:
    """The run names ``plan`` adds beyond its pilot: each planned variant's seeds from the
    pilot's count to its planned count."""
    n = len(plan["pilot_seeds"])
    return [run_key(v, s) for v, k in sorted(plan["variants"].items()) for s in range(n, k)]


def spent_core_h(store: ResultsStore, names: Sequence[str]) -> float:
    """The core-hours the stored runs ``names`` took (a batch's wall time shared among
    its runs); runs not done count nothing."""
    return sum(r.wall_share_s for r in store.status(list(names)) if r.state == "done") / 3600


def plan_outcomes(
    config: ExperimentConfig, store: ResultsStore, plan: dict[str, Any]
) -> list[dict[str, Any]]:
    """Each claim of ``plan`` (the pilot's inconclusive ones) as it stands: the plan's row
    (its pilot numbers, the seeds that would decide it, the planned count or why not),
    with ``now``, the claim as the scoreboard takes it (a
    :class:`~rse.report.records.ClaimResult` of :func:`claims_as_planned`: at
    the planned seeds once their runs are in), and ``spent_core_h``, the core-hours of
    the runs it adds that are stored (a run shared by two claims counts in each);
    ``now`` is ``None`` for a claim that compares other variants since the plan."""
    now = {_compares(c): c for c in claims_as_planned(config, store, plan["pilot_seeds"], plan)}
    n = len(plan["pilot_seeds"])
    out = []
    for r in plan["claims"]:
        k = r["planned_seeds"]
        names = [run_key(v, s) for v in (r["a"], r["b"]) if v for s in range(n, k or n)]
        out.append(r | {"now": now.get(_compares(r)), "spent_core_h": spent_core_h(store, names)})
    return out


def _compares(row: dict[str, Any] | ClaimResult) -> tuple[str, str, str | None]:
    """A claim as a plan knows it: its sentence and the two variants it compares (of a
    plan's row or a claim's result). A claim re-pointed to another variant since the plan
    (the random reacher's LSTM (16), picked by the reward check) is a claim the plan did
    not price: its seeds are not extended."""
    if isinstance(row, ClaimResult):
        return row.claim, row.a, row.b
    return row["claim"], row["a"], row["b"]
