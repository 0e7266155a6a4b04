"""Claims and their verdicts, one record for every experiment.

An experiment (the paper's, :mod:`robosmc.experiments.paper_report`; the hardware study,
:mod:`robosmc.experiments.hardware`) judges some claims of the paper against its numbers:
one small function per claim, each returning a :class:`Claim` with its verdict, its text and
its evidence. Both reports and both JSON files take their claims from here.

Examples
--------
>>> c = Claim("ranking", "the proposed law tracks best", verdict_of(True), "It does.")
>>> c.holds, VERDICT_WORDS[c.verdict]
(True, 'agrees')
>>> judge([lambda x: Claim("big", "x is big", verdict_of(x > 1), f"x = {x}")], 0.5)[0].verdict
'does not hold'
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal, TypeVar

Verdict = Literal["holds", "does not hold", "not assessed"]
VERDICT_WORDS: dict[str, str] = {  # a verdict as the paper's report words it
    "holds": "agrees",
    "does not hold": "disagrees",
    "not assessed": "not assessed",
}

T = TypeVar("T")


@dataclass(frozen=True)
class Claim:
    """One claim of the paper and what our numbers say about it.

    Attributes
    ----------
    id : str
        A stable identifier, e.g. ``"ranking"``.
    claim : str
        The claim, in the paper's words as far as possible.
    verdict : {"holds", "does not hold", "not assessed"}
        Whether our runs agree with it.
    text : str
        The verdict in a few sentences, with its key numbers.
    evidence : tuple of str
        The supporting numbers, one line each.
    facts : mapping
        Claim-specific findings (booleans, numbers) for the experiment's JSON file.
    """

    id: str
    claim: str
    verdict: Verdict
    text: str
    evidence: tuple[str, ...] = ()
    facts: Mapping[str, Any] = field(default_factory=dict)

    @property
    def holds(self) -> bool | None:
        """True, False, or None when not assessed."""
        return None if self.verdict == "not assessed" else self.verdict == "holds"

    def to_dict(self) -> dict[str, Any]:
        """The claim as plain JSON data."""
        return {
            "id": self.id,
            "claim": self.claim,
            "verdict": self.verdict,
            "holds": self.holds,
            "text": self.text,
            "evidence": list(self.evidence),
            **self.facts,
        }


def verdict_of(holds: bool) -> Verdict:
    """``"holds"`` or ``"does not hold"``.

    Parameters
    ----------
    holds : bool
        Whether the numbers bear the claim out.

    Returns
    -------
    {"holds", "does not hold"}
        The verdict.
    """
    return "holds" if holds else "does not hold"


def judge(checks: Iterable[Callable[[T], Claim]], results: T) -> list[Claim]:
    """Every check applied to one experiment's results, in order.

    Parameters
    ----------
    checks : iterable of callable
        One function per claim, taking ``results`` and returning its :class:`Claim`.
    results : object
        What the checks read (the paper's runs, the runs at one point of a study).

    Returns
    -------
    list of Claim
        The verdicts, in the order of ``checks``.
    """
    return [check(results) for check in checks]


def claims_json(claims: Iterable[Claim]) -> list[dict[str, Any]]:
    """Claims as plain JSON data (:meth:`Claim.to_dict` each), in order.

    Parameters
    ----------
    claims : iterable of Claim
        The verdicts.

    Returns
    -------
    list of dict
        One mapping per claim.
    """
    return [c.to_dict() for c in claims]
