"""The site's proficiency standard of a feature, for the criteria (issue 24 item 1).

This is the one place criteria ask for a standard: it calls ``analysis/standard.py`` directly on
the site's trials (surgeons' trials are the experts', students' the novices', each trial's newest
fit on the active reference). Issue 23 adds the site standard's own service; at merge this
function is the one to point at it.
"""

from __future__ import annotations

from typing import Any, Literal

from sqlalchemy import select
from sqlalchemy.orm import Session

from forceskill.analysis import standard
from forceskill.services.assessment.stored import FitNeeded, stored_coordinates, stored_reference
from forceskill.storage.models import Subject, SubjectRole, Trial

Method = Literal["contrasting_groups", "tolerance_interval"]
METHODS: tuple[Method, ...] = ("contrasting_groups", "tolerance_interval")


class StandardNotSet(Exception):
    """The standard cannot be set from the site's trials; the message says why."""


def _values(session: Session, role: SubjectRole, feature: str) -> list[float]:
    """The feature's value in each trial of the site's subjects of ``role`` (newest fits)."""
    ids = select(Trial.id).join(Subject, Subject.id == Trial.subject_id).where(Subject.role == role)
    coordinates, _ = stored_coordinates(session, ids, stored_reference(session))
    return [float(c["features"][feature]) for c in coordinates.values()]


def feature_standard(session: Session, feature: str, method: Method) -> dict[str, Any]:
    """The standard of ``feature`` by ``method`` as plain data (copied into a criterion).

    Contrasting groups: ``{"method", "cut", "low", "high", "expert_side", "n_expert",
    "n_novice"}``, met on the experts' side of the cut; tolerance interval: ``{"method", "low",
    "high", "coverage", "confidence", "n_expert"}``, met inside it. StandardNotSet (with
    analysis/standard's reason) when the site has too few trials.
    """
    experts = _values(session, SubjectRole.SURGEON, feature)
    try:
        if method == "tolerance_interval":
            tolerance = standard.tolerance_interval(experts)
            return {
                "method": method,
                "low": tolerance.low,
                "high": tolerance.high,
                "coverage": tolerance.coverage,
                "confidence": tolerance.confidence,
                "n_expert": tolerance.n_expert,
            }
        groups = standard.contrasting_groups(
            _values(session, SubjectRole.STUDENT, feature), experts
        )
    except standard.StandardError as exc:
        raise StandardNotSet(str(exc)) from None
    return {
        "method": method,
        "cut": groups.cut,
        "low": groups.low,
        "high": groups.high,
        "expert_side": groups.expert_side,
        "n_expert": groups.n_expert,
        "n_novice": groups.n_novice,
    }


def meets(snapshot: dict[str, Any], value: float) -> bool:
    """Whether a feature's value meets a standard copied by :func:`feature_standard`."""
    if snapshot["method"] == "tolerance_interval":
        return bool(snapshot["low"] <= value <= snapshot["high"])
    if snapshot["expert_side"] == "above":
        return bool(value >= snapshot["cut"])
    return bool(value <= snapshot["cut"])


def availability(session: Session) -> dict[str, Any]:
    """Whether features can be used at all: the site's expert and novice trial counts, and the
    sentence the page shows when there are too few (``analysis.standard.MIN_GROUP`` each)."""
    ids = select(Trial.id).join(Subject, Subject.id == Trial.subject_id)
    counts = dict.fromkeys((SubjectRole.SURGEON, SubjectRole.STUDENT), 0)
    try:
        reference = stored_reference(session)
    except FitNeeded:
        reference = None  # nothing analysed yet: no trials of either group
    for role in counts if reference is not None else ():
        coordinates, _ = stored_coordinates(session, ids.where(Subject.role == role), reference)
        counts[role] = len(coordinates)
    n_expert, n_novice = counts[SubjectRole.SURGEON], counts[SubjectRole.STUDENT]
    usable = n_expert >= standard.MIN_GROUP
    reason = None
    if not usable:
        reason = (
            f"Features cannot be part of a criterion here: setting the site's proficiency "
            f"standard needs at least {standard.MIN_GROUP} experts' (surgeons') analysed trials, "
            f"and this site has {n_expert}."
        )
    return {
        "usable": usable,
        "contrasting_groups": usable and n_novice >= standard.MIN_GROUP,
        "n_expert": n_expert,
        "n_novice": n_novice,
        "min_group": standard.MIN_GROUP,
        "reason": reason,
    }
