"""Every scoreboard claim's verdict under the rules of each commit given, from the same
committed stores (the book's rerun page includes the table).

Each commit's code is checked out into a scratch worktree and asked for its verdicts
(``claims_as_planned`` on every experiment's `default` store, the book's seeds and its
committed seed plan), so "before" is the code that made the book before a rule change,
not a re-implementation of it. The rule changes of 2026-12-25 (verdicts only on rewards
that pass their check):

1. ``0fb79f0``: a claim row whose A or B is an estimated reward that fails its reward
   check gets the verdict "reward fails its check" (``rse.report.failing_rewards``),
   unless the claim says that reward fails (``Claim.fails``);
2. ``e93b5ad``: "above" not testable only where A and B are both at random play's level;
   "near" judged on B's level in the claim's window; "stays" needs a floor that stays;
   "GM fails" and "FM performs poorly" as rows of their own; the Flappy Bird caveat.

    python benchmarks/rule_change.py cbb0644 0fb79f0 e93b5ad   # writes rule_change.md
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from collections import Counter
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

_DRIVER = """
import json
from rse import pipeline
from rse.configs import CONFIGS, make_config
from rse.report.plan import claims_as_planned, plan_for
out = {}
for name in CONFIGS:
    config = make_config(name, "default")
    store = pipeline.store_for(config, "default", pipeline.DEFAULT_RESULTS)
    seeds = range(config.book_seeds)
    rows = claims_as_planned(config, store, seeds, plan_for(config, store, seeds))
    out[name] = {c.claim: c.verdict for c in rows}
print(json.dumps(out))
"""


def verdicts_at(commit: str, scratch: Path) -> dict[str, dict[str, str]]:
    """experiment → claim → verdict, by ``commit``'s code on its committed stores."""
    path = scratch / commit
    subprocess.run(
        ["git", "worktree", "add", "--detach", str(path), commit],
        cwd=REPO,
        check=True,
        capture_output=True,
    )
    try:
        proc = subprocess.run(
            [sys.executable, "-c", _DRIVER],
            cwd=path,
            env={"PYTHONPATH": str(path), "PATH": "/usr/bin:/bin", "MPLBACKEND": "Agg"},
            capture_output=True,
            text=True,
            check=True,
        )
    finally:
        subprocess.run(
            ["git", "worktree", "remove", "--force", str(path)], cwd=REPO, capture_output=True
        )
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("commits", nargs="+", help="oldest first")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        by_commit = {c: verdicts_at(c, Path(scratch)) for c in args.commits}
    lines = [
        "| experiment | claim | " + " | ".join(f"at `{c}`" for c in args.commits) + " |",
        "|---|---|" + "---|" * len(args.commits),
    ]
    tallies = {c: Counter() for c in args.commits}
    last = by_commit[args.commits[-1]]
    for name in last:
        claims = list(dict.fromkeys(k for c in args.commits for k in by_commit[c].get(name, {})))
        for claim in claims:
            cells = [by_commit[c].get(name, {}).get(claim, "—") for c in args.commits]
            for c, v in zip(args.commits, cells):
                if v != "—":
                    tallies[c][v] += 1
            mark = "" if len(set(cells)) == 1 else " **(changed)**"
            lines.append(f"| {name} | {claim} | " + " | ".join(cells) + f"{mark} |")
    lines.append("")
    for c in args.commits:
        counts = ", ".join(f"{v} {n}" for v, n in sorted(tallies[c].items()))
        lines.append(f"At `{c}`: {sum(tallies[c].values())} tested claims: {counts}.")
        lines.append("")
    text = "\n".join(lines)
    print(text)
    Path(__file__).with_name("rule_change.md").write_text(text)


if __name__ == "__main__":
    main()
