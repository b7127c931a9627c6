"""The site's proficiency standard on its active reference, one per feature, by the method the
site chose (``FORCESKILL_PROFICIENCY_STANDARD``): contrasting groups (the reference's students
against its surgeons) or a tolerance interval of the surgeons' trials
(:mod:`forceskill.analysis.standard`). With fewer trials per group than the method needs, a
feature's standard cannot be set and says why; pages then show distances only.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from sqlalchemy.orm import Session

from forceskill.analysis import standard
from forceskill.analysis.features import FEATURE_NAMES
from forceskill.analysis.pipeline import SURGEON_ROLE
from forceskill.services.assessment import fitting, stored
from forceskill.settings import Settings
from forceskill.storage.models import ReferenceModel

NOVICE_ROLE = "student"
Method = Literal["contrasting_groups", "tolerance_interval"]


@dataclass(frozen=True)
class StandardMethod:
    """How a site sets its standard: the method and, for a tolerance interval, its coverage
    and confidence."""

    method: Method = "contrasting_groups"
    coverage: float = 0.9
    confidence: float = 0.95

    @classmethod
    def of(cls, settings: Settings) -> StandardMethod:
        """The site's method from its settings."""
        return cls(
            settings.proficiency_standard, settings.standard_coverage, settings.standard_confidence
        )


def _feature_standard(
    method: StandardMethod, novice: np.ndarray, expert: np.ndarray
) -> dict[str, Any]:
    """One feature's standard, or why it cannot be set (``set`` false, ``reason``)."""
    try:
        if method.method == "contrasting_groups":
            cut = standard.contrasting_groups(novice, expert)
            return {
                "set": True,
                "cut": cut.cut,
                "low": cut.low,
                "high": cut.high,
                "expert_side": cut.expert_side,
                "reason": None,
            }
        interval = standard.tolerance_interval(
            expert, coverage=method.coverage, confidence=method.confidence
        )
        return {"set": True, "low": interval.low, "high": interval.high, "reason": None}
    except standard.StandardError as exc:
        return {"set": False, "reason": str(exc)}


METHOD_WORDS = {
    "contrasting_groups": "contrasting groups of the reference's students and surgeons",
    "tolerance_interval": "a tolerance interval of the reference's surgeon trials",
}


def _statement(result: dict[str, Any]) -> str:
    """The standard in one sentence, or why it cannot be set and what is shown instead."""
    words = METHOD_WORDS[result["method"]]
    unset = [e["reason"] for e in result["features"].values() if not e["set"]]
    if len(unset) == len(result["features"]):
        return (
            f"The proficiency standard ({words}) cannot be set yet: {unset[0].split(': ', 1)[-1]}. "
            "Only distances from the surgeons' mean are shown."
        )
    if result["method"] == "contrasting_groups":
        what = (
            f"per feature the cut where the {result['n_novice']} students' and "
            f"{result['n_expert']} surgeons' trials' distributions cross, with its 95 % "
            "bootstrap interval"
        )
    else:
        what = (
            f"per feature the range holding {100 * result['coverage']:.0f} % of surgeons' trials "
            f"with {100 * result['confidence']:.0f} % confidence, from {result['n_expert']} of them"
        )
    return f"Proficiency standard ({words}): {what}."


def proficiency_standard(
    session: Session, method: StandardMethod, reference: ReferenceModel | None = None
) -> dict[str, Any]:
    """The proficiency standard of every feature on the active reference (or ``reference``).

    Returns a dict:

    - ``method``: ``"contrasting_groups"`` or ``"tolerance_interval"``; ``coverage`` and
      ``confidence`` (the tolerance interval's; None for contrasting groups);
    - ``reference``: ``{"id", "version", "name"}`` of the reference it is computed on;
    - ``n_expert``, ``n_novice``: the reference's surgeons' and students' trials used;
      ``min_group``: the trials each group needs (:data:`forceskill.analysis.standard.MIN_GROUP`);
    - ``expert_means``: feature -> the surgeons' mean (what distances are measured from);
    - ``statement``: the standard in one sentence, or why it cannot be set yet;
    - ``features``: feature -> either ``{"set": True, "low", "high", "reason": None}`` (a
      tolerance interval: proficient inside ``low``-``high``) or, for contrasting groups,
      ``{"set": True, "cut", "low", "high", "expert_side", "reason": None}`` (proficient at or
      beyond ``cut`` on ``expert_side`` ``"above"``/``"below"``; ``low``-``high`` the cut's
      bootstrap 95 % interval), or ``{"set": False, "reason": str}`` (the standard cannot be
      set yet, and why).

    Use :func:`meets` to judge a feature value against one feature's entry. Only reads (the
    active reference must exist: 409 ``fit_needed`` otherwise).
    """
    row = reference if reference is not None else stored.stored_reference(session)
    model = fitting.reference_of(row)
    reference_of = {"id": row.id, "version": row.version, "name": row.name}
    return standard_of(method, np.asarray(model.features, dtype=float), model.roles) | {
        "reference": reference_of
    }


def standard_of(
    method: StandardMethod, features: np.ndarray, roles: Sequence[str]
) -> dict[str, Any]:
    """:func:`proficiency_standard` of reference trials' features (n, 6) and roles (n,),
    without the ``reference`` entry."""
    role = np.asarray(roles)
    expert, novice = features[role == SURGEON_ROLE], features[role == NOVICE_ROLE]
    tolerance = method.method == "tolerance_interval"
    result = {
        "method": method.method,
        "coverage": method.coverage if tolerance else None,
        "confidence": method.confidence if tolerance else None,
        "n_expert": len(expert),
        "n_novice": len(novice),
        "min_group": standard.MIN_GROUP,
        "expert_means": {
            name: float(expert[:, j].mean()) if len(expert) else None
            for j, name in enumerate(FEATURE_NAMES)
        },
        "features": {
            name: _feature_standard(method, novice[:, j], expert[:, j])
            for j, name in enumerate(FEATURE_NAMES)
        },
    }
    return result | {"statement": _statement(result)}


def meets(entry: dict[str, Any], value: float) -> bool | None:
    """Whether a feature value meets one feature's standard; None where it cannot be set."""
    if not entry["set"]:
        return None
    if "cut" in entry:
        return value >= entry["cut"] if entry["expert_side"] == "above" else value <= entry["cut"]
    return bool(entry["low"] <= value <= entry["high"])


def judged(standard_: dict[str, Any], features: dict[str, float]) -> list[dict[str, Any]]:
    """A trial's features against the standard: per feature its value, whether it meets the
    standard (None where it cannot be set) and its distance from the surgeons' mean."""
    means = standard_["expert_means"]
    return [
        {
            "name": name,
            "value": features[name],
            "meets": meets(entry, features[name]),
            "distance": None if means[name] is None else features[name] - means[name],
        }
        for name, entry in standard_["features"].items()
    ]
