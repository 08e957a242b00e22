"""Every scoreboard claim's verdict under the rule before and after a rule change, from
the committed stores (the reproducibility page includes the table).

The change of 2026-12-25 (issue 45): a claim row whose A or B is an estimated reward
that fails its reward check gets the verdict "reward fails its check"
(:func:`rse.report.failing_rewards`), unless the claim says that reward fails
(``Claim.fails``). "Before" is the same code with no reward failing.

    python benchmarks/rule_change.py        # writes benchmarks/rule_change.md
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from unittest import mock

from rse import pipeline as ex
from rse.configs import CONFIGS, make_config
from rse.report import claims as claims_module
from rse.report.plan import claims_as_planned, plan_for

PROFILE = "default"


def verdicts(config, store, seeds, plan) -> dict[str, str]:
    return {c["claim"]: c["verdict"] for c in claims_as_planned(config, store, seeds, plan)}


def main() -> None:
    lines = [
        "| experiment | claim | before | after |",
        "|---|---|---|---|",
    ]
    before_all, after_all = Counter(), Counter()
    for name in CONFIGS:
        config = make_config(name, PROFILE)
        store = ex.store_for(config, PROFILE, ex.DEFAULT_RESULTS)
        seeds = range(config.book_seeds)
        plan = plan_for(config, store, seeds)
        after = verdicts(config, store, seeds, plan)
        with mock.patch.object(claims_module, "failing_rewards", lambda *_: {}):
            before = verdicts(config, store, seeds, plan)
        for claim, old in before.items():
            new = after[claim]
            before_all[old] += 1
            after_all[new] += 1
            mark = "" if old == new else " **(changed)**"
            lines.append(f"| {name} | {claim} | {old} | {new}{mark} |")
    tally = lambda c: ", ".join(f"{v} {n}" for v, n in sorted(c.items()))  # noqa: E731
    text = "\n".join(
        [
            *lines,
            "",
            f"Tested claims before: {tally(before_all)}.",
            f"After: {tally(after_all)}.",
            "",
        ]
    )
    print(text)
    Path(__file__).with_name("rule_change.md").write_text(text)


if __name__ == "__main__":
    main()
