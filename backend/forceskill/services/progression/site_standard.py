"""The site's proficiency standard of a feature, for the criteria.

One standard for the whole site: the one `services/assessment/proficiency_standard.py` sets on
the active reference (its students against its surgeons, or a tolerance interval of the
surgeons' trials, at the site's coverage and confidence). A criterion names the method it judges
by; the standard is copied into the criterion version, so later reference changes never
rewrite how that version judges.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, Literal

from sqlalchemy.orm import Session

from forceskill.analysis import standard
from forceskill.services.assessment import proficiency_standard
from forceskill.services.assessment.proficiency_standard import StandardMethod
from forceskill.services.assessment.stored import FitNeeded

Method = Literal["contrasting_groups", "tolerance_interval"]
METHODS: tuple[Method, ...] = ("contrasting_groups", "tolerance_interval")


class StandardNotSet(Exception):
    """The standard cannot be set from the active reference; the message says why."""


def feature_standard(
    session: Session, feature: str, method: Method, site: StandardMethod
) -> dict[str, Any]:
    """The standard of ``feature`` by ``method`` as plain data (copied into a criterion).

    Contrasting groups: ``{"method", "cut", "low", "high", "expert_side", "n_expert",
    "n_novice"}``, met on the experts' side of the cut; tolerance interval: ``{"method", "low",
    "high", "coverage", "confidence", "n_expert", "n_novice"}``, met inside it. StandardNotSet
    (with the reason) when the reference has too few trials or none is active.
    """
    try:
        result = proficiency_standard.proficiency_standard(session, replace(site, method=method))
    except FitNeeded as exc:
        raise StandardNotSet(str(exc)) from None
    entry = result["features"][feature]
    if not entry["set"]:
        raise StandardNotSet(entry["reason"])
    copied = {k: v for k, v in entry.items() if k not in ("set", "reason")}
    counts = {"n_expert": result["n_expert"], "n_novice": result["n_novice"]}
    if method == "tolerance_interval":
        counts |= {"coverage": result["coverage"], "confidence": result["confidence"]}
    return {"method": method, **copied, **counts}


def meets(snapshot: dict[str, Any], value: float) -> bool:
    """Whether a feature's value meets a standard copied by :func:`feature_standard`."""
    if snapshot["method"] == "tolerance_interval":
        return bool(snapshot["low"] <= value <= snapshot["high"])
    if snapshot["expert_side"] == "above":
        return bool(value >= snapshot["cut"])
    return bool(value <= snapshot["cut"])


def availability(session: Session, site: StandardMethod) -> dict[str, Any]:
    """Whether features can be used at all: the active reference's expert and novice trial
    counts, and the sentence the page shows when there are too few (``MIN_GROUP`` each)."""
    try:
        result = proficiency_standard.proficiency_standard(session, site)
        n_expert, n_novice = result["n_expert"], result["n_novice"]
    except FitNeeded:
        n_expert = n_novice = 0  # nothing analysed yet: no trials of either group
    usable = n_expert >= standard.MIN_GROUP
    reason = None
    if not usable:
        reason = (
            f"Features cannot be part of a criterion here: setting the site's proficiency "
            f"standard needs at least {standard.MIN_GROUP} experts' (surgeons') trials in the "
            f"active reference, and it has {n_expert}."
        )
    return {
        "usable": usable,
        "contrasting_groups": usable and n_novice >= standard.MIN_GROUP,
        "n_expert": n_expert,
        "n_novice": n_novice,
        "min_group": standard.MIN_GROUP,
        "reason": reason,
    }
