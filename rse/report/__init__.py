"""Reading the results store back into what a page shows, one module a job:

- :mod:`~rse.report.claims`: curves, final scores, the paper's claims and their verdicts
- :mod:`~rse.report.records`: the typed record of a claim's result (:class:`ClaimResult`)
- :mod:`~rse.report.findings`: the findings in prose, computed from the store
- :mod:`~rse.report.tables`: the markdown tables of a page and the scoreboard's rows
- :mod:`~rse.report.figures`: the curves, the forest plot, the losses

Pure functions of a config and a store (nothing here trains or records);
:class:`rse.pages.Page` calls them for a notebook. The book's tooling around the
notebooks (scoreboard file, cost table, checks of the executed pages) is :mod:`rse.book`.
"""

from rse.report.claims import (
    FAILS_CHECK,
    MOST,
    NEAR,
    PAPER_REFERENCE,
    UNTESTED,
    VERDICTS,
    PaperSays,
    caveats,
    check_claims,
    claims_on_store,
    difference,
    failing_rewards,
    final_scores,
    headline,
    load_curves,
    paper_reference,
    seeds_to_decide,
    verdict,
)
from rse.report.figures import forest_figure, loss_figure, reference_levels, score_figure
from rse.report.findings import budget_text, budget_to_level, findings, late_trend
from rse.report.records import ClaimResult
from rse.report.tables import (
    SCOREBOARD_HEADER,
    claims_table,
    config_table,
    episode_table,
    error_table,
    final_loss_table,
    iterate_comparison,
    profile_difference_table,
    score_table,
    scoreboard_rows,
    stored_reward_check_table,
    wall_time_table,
)

__all__ = [
    "FAILS_CHECK",
    "failing_rewards",
    "MOST",
    "NEAR",
    "PAPER_REFERENCE",
    "SCOREBOARD_HEADER",
    "UNTESTED",
    "VERDICTS",
    "ClaimResult",
    "PaperSays",
    "budget_text",
    "budget_to_level",
    "caveats",
    "check_claims",
    "claims_on_store",
    "claims_table",
    "config_table",
    "difference",
    "episode_table",
    "error_table",
    "final_scores",
    "findings",
    "forest_figure",
    "headline",
    "late_trend",
    "load_curves",
    "loss_figure",
    "paper_reference",
    "profile_difference_table",
    "reference_levels",
    "score_figure",
    "score_table",
    "scoreboard_rows",
    "seeds_to_decide",
    "final_loss_table",
    "iterate_comparison",
    "stored_reward_check_table",
    "verdict",
    "wall_time_table",
]
