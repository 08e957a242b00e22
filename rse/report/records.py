"""The typed records of what travels far in the report: a claim's result
(:class:`ClaimResult`, what :func:`rse.report.check_claims` gives and the tables,
findings, plans, book and pages read), frozen and validated, each with its JSON form
(what ``headline.json`` and the plans hold), the same dict as before the record."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

#: the verdicts: from the claim holding to its opposite holding, then a claim the
#: agents of this budget cannot test (:func:`rse.report.claims.untestable`), then a row
#: whose estimated reward fails its check (:func:`rse.report.failing_rewards`)
VERDICTS = (
    "reproduced",
    "not reproduced",
    "inconclusive",
    "contradicted",
    "not testable",
    "reward fails its check",
)
#: the verdict of a row whose estimated reward fails its check
FAILS_CHECK = "reward fails its check"
#: the tests a claim row can have been taken by (:func:`rse.report.verdict`)
TESTS = ("above", "near", "at least", "stays")
#: the keys of a claim's JSON form, in its order (the optional ``planned`` and
#: ``planned_pending`` follow where set)
CLAIM_KEYS = (
    "claim",
    "a",
    "b",
    "test",
    "window",
    "difference",
    "interval",
    "p_improvement",
    "seeds",
    "caveats",
    "verdict",
    "reason",
    "holds",
)


@dataclasses.dataclass(frozen=True)
class ClaimResult:
    """One of the paper's claims tested on the store (:func:`rse.report.check_claims`).

    :param claim: the claim's text (``Claim.text``), its key in plans and tables.
    :param a: the variant A of A − B.
    :param b: the variant B (``None`` for a "stays" claim).
    :param test: how it was tested: "above", "near", "at least" or "stays".
    :param window: the scores compared: "final", "early" (or "late" for "stays").
    :param difference: the mean over seeds of the paired difference A − B (for "stays":
        A's share of late episodes at the start minus :data:`rse.report.MOST`).
    :param interval: the half-width of its 95% t-interval (0 for one seed).
    :param p_improvement: P(A > B) over seed pairs; ``None`` for "stays".
    :param seeds: how many seeds it was taken on.
    :param caveats: what decides how to read the verdict (:func:`rse.report.caveats`).
    :param verdict: one of :data:`VERDICTS`.
    :param reason: why it is not testable, or the failing check's numbers; else ``None``.
    :param holds: whether ``verdict`` is "reproduced" (stored for the JSON's readers).
    :param planned: the seed count a committed plan took it to
        (:func:`rse.report.plan.claims_as_planned`); ``None`` where no plan did.
    :param planned_pending: until a plan's runs are in, how many are (the row is then
        the pilot's); ``None`` otherwise.
    :raises ValueError: on a value no claim row can have (an unknown verdict or test,
        negative seeds, ``holds`` disagreeing with ``verdict``, a non-finite difference
        or interval on a row that is not "not testable", a negative interval, P(A > B)
        outside [0, 1], both ``planned`` and ``planned_pending``).
    """

    claim: str
    a: str
    b: str | None
    test: str
    window: str
    difference: float
    interval: float
    p_improvement: float | None
    seeds: int
    caveats: tuple[str, ...]
    verdict: str
    reason: str | None
    holds: bool
    planned: int | None = None
    planned_pending: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "caveats", tuple(self.caveats))
        where = f"claim {self.claim!r}"
        if self.verdict not in VERDICTS:
            raise ValueError(f"{where}: unknown verdict {self.verdict!r}; known: {VERDICTS}")
        if self.test not in TESTS:
            raise ValueError(f"{where}: unknown test {self.test!r}; known: {TESTS}")
        if not isinstance(self.holds, bool) or self.holds != (self.verdict == "reproduced"):
            raise ValueError(
                f"{where}: holds={self.holds!r} disagrees with verdict {self.verdict!r}"
            )
        if isinstance(self.seeds, bool) or not isinstance(self.seeds, int) or self.seeds < 0:
            raise ValueError(f"{where}: seeds={self.seeds!r}, not a count")
        for name in ("difference", "interval"):  # a row it cannot test may have none
            if self.verdict != "not testable" and not math.isfinite(getattr(self, name)):
                raise ValueError(f"{where}: {name}={getattr(self, name)!r} is not finite")
        if self.interval < 0:
            raise ValueError(f"{where}: a negative half-width {self.interval!r}")
        if self.p_improvement is not None and not 0 <= self.p_improvement <= 1:
            raise ValueError(f"{where}: P(A > B) = {self.p_improvement!r} outside [0, 1]")
        if self.planned is not None and self.planned_pending is not None:
            raise ValueError(f"{where}: planned and pending at once")
        if self.planned is not None and self.planned < 1:
            raise ValueError(f"{where}: planned={self.planned!r} seeds")

    @property
    def low(self) -> float:
        """The lower end of the difference's 95% interval."""
        return self.difference - self.interval

    @property
    def high(self) -> float:
        """The upper end of the difference's 95% interval."""
        return self.difference + self.interval

    def to_json(self) -> dict[str, Any]:
        """The claim as a dict: the keys of :data:`CLAIM_KEYS` in that order (``caveats``
        a list), then ``planned`` or ``planned_pending`` where set: the row
        ``headline.json`` writes."""
        out = {k: getattr(self, k) for k in CLAIM_KEYS}
        out["caveats"] = list(self.caveats)
        for k in ("planned", "planned_pending"):
            if getattr(self, k) is not None:
                out[k] = getattr(self, k)
        return out

    @classmethod
    def from_json(cls, row: Mapping[str, Any]) -> ClaimResult:
        """The record of a dict of :meth:`to_json` (a ``headline.json`` row).

        :raises ValueError: on a key missing or unknown, or a value :class:`ClaimResult`
            refuses.
        """
        known = set(CLAIM_KEYS) | {"planned", "planned_pending"}
        missing, extra = set(CLAIM_KEYS) - set(row), set(row) - known
        if missing or extra:
            raise ValueError(
                f"a claim row lacks {sorted(missing)} or has unknown keys {sorted(extra)}"
            )
        return cls(**row)

    def at_planned(self, seeds: int) -> ClaimResult:
        """This claim as a seed plan took it: at ``seeds`` seeds (this record is the row
        taken at them)."""
        return dataclasses.replace(self, planned=seeds, planned_pending=None)

    def pending(self, text: str) -> ClaimResult:
        """The pilot's row of a claim a plan extends, ``text`` saying how many of its
        planned runs are in."""
        return dataclasses.replace(self, planned=None, planned_pending=text)
