"""Named sets of (expert, subject) ratings an analysis may leave out, e.g. the thesis' outliers.

Fig. 5.13 of the thesis "excluded subjects G and I as outliers from the analysis of experts A
and C"; ``exclude=thesis_fig_5_13`` on the cohort analytics applies that choice to agreement,
correlations, group tests and the score contours. Off by default: the shipped data is kept whole.
"""

from __future__ import annotations

from typing import Literal

ExclusionName = Literal["thesis_fig_5_13"]
Exclusion = frozenset[tuple[str, str]]
"""(expert code, subject code) pairs whose ratings are left out."""

EXCLUSIONS: dict[str, Exclusion] = {
    "thesis_fig_5_13": frozenset({("A", "G"), ("A", "I"), ("C", "G"), ("C", "I")}),
}
NONE: Exclusion = frozenset()


def exclusion(name: ExclusionName | None) -> Exclusion:
    """The pairs a named exclusion leaves out; none for None."""
    return EXCLUSIONS[name] if name else NONE


def without_excluded(
    scores: dict[int, dict[str, float | None]],
    subjects: dict[int, str],
    excluded: Exclusion,
) -> dict[int, dict[str, float | None]]:
    """Trial id -> expert code -> score, without the excluded (expert, subject) pairs.

    ``subjects`` maps trial id to its subject's code.
    """
    if not excluded:
        return scores
    return {
        trial_id: {
            e: s for e, s in by_expert.items() if (e, subjects.get(trial_id)) not in excluded
        }
        for trial_id, by_expert in scores.items()
    }
