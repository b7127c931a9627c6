"""Progression criteria set by a cohort's instructors (issue 24 item 1).

A trial succeeds when its predicted consensus score (or that prediction's interval's lower
bound) reaches a threshold, or chosen features meet the site's proficiency standard, or a
chosen campaign's consensus rating reaches a threshold, or all (``all``) or any (``any``) of the
parts set; proficiency is ``streak`` successes in a row. Setting a criterion adds a version and
never edits one: the standard of each feature and the campaign's name, form and ratings needed
are copied in when it is set, and the CUSUM and LC-CUSUM limits are given or chosen then
(``analysis.cusum``), so a version judges every trial alike for ever.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from forceskill.analysis import cusum
from forceskill.analysis.assessment import CONSENSUS
from forceskill.analysis.experts import SCORE_RANGE
from forceskill.analysis.features import FEATURE_NAMES
from forceskill.services.accounts import audit
from forceskill.services.accounts.access import (
    Principal,
    can_see_cohort,
    ensure_can_manage_cohort,
    missing,
)
from forceskill.services.assessment import reference_evidence
from forceskill.services.assessment.proficiency_standard import StandardMethod
from forceskill.services.assessment.stored import FitNeeded, stored_reference
from forceskill.services.campaigns.campaigns import is_manager, list_campaigns, managed_campaign
from forceskill.services.errors import Conflict, InvalidInput
from forceskill.services.progression import site_standard
from forceskill.storage.models import Cohort, Subject, UserRole
from forceskill.storage.models_criteria import ProgressionCriterion

MAX_HORIZON = 200
"""Longest horizon a limit is chosen for here (trials): the exact choice takes 0.25 s at 200."""
HISTORY_LIMIT = 50
"""Versions a read lists, newest first."""
GAUSSIAN_SIMULATIONS = 20_000
"""Seeded simulations that choose the Gaussian chart's limit."""


@dataclass(frozen=True)
class ScorePart:
    """Success needs the predicted consensus score (or its lower bound) at least ``threshold``."""

    threshold: float
    lower_bound: bool


@dataclass(frozen=True)
class FeaturePart:
    """Success needs each named feature to meet the site's standard by ``method``."""

    names: tuple[str, ...]
    method: site_standard.Method


@dataclass(frozen=True)
class CampaignPart:
    """Success needs the trial's consensus rating in campaign ``campaign_id`` (0-3) at least
    ``threshold``."""

    campaign_id: int
    threshold: float


@dataclass(frozen=True)
class GaussianPart:
    """The Gaussian CUSUM of the predicted score: a drop of ``shift`` SDs below ``target``."""

    target: float
    sd: float
    shift: float


@dataclass(frozen=True)
class CriterionInput:
    """What an instructor sets; a limit is either given or chosen by alpha and horizon."""

    score: ScorePart | None
    features: FeaturePart | None
    combine: Literal["all", "any"]
    streak: int
    acceptable: float
    unacceptable: float
    limit: float | None
    alpha: float | None
    horizon: int | None
    gaussian: GaussianPart | None
    gaussian_limit: float | None
    stuck_window: int
    campaign: CampaignPart | None = None


def current(session: Session, cohort_id: int) -> ProgressionCriterion | None:
    """The cohort's criterion in force: its newest version, or None."""
    return session.scalar(
        select(ProgressionCriterion)
        .where(ProgressionCriterion.cohort_id == cohort_id)
        .order_by(ProgressionCriterion.version.desc())
        .limit(1)
    )


def criterion_read(row: ProgressionCriterion) -> dict[str, Any]:
    """A stored version as plain data."""
    return {
        "id": row.id,
        "cohort_id": row.cohort_id,
        "version": row.version,
        "rule": row.rule,
        "streak": row.streak,
        "acceptable": row.acceptable,
        "unacceptable": row.unacceptable,
        "limits": row.limits,
        "gaussian": row.gaussian,
        "stuck_window": row.stuck_window,
        "created_by_id": row.created_by_id,
        "created_at": row.created_at,
    }


def _cohort(session: Session, principal: Principal, cohort_id: int) -> None:
    if session.get(Cohort, cohort_id) is None or not can_see_cohort(session, principal, cohort_id):
        raise missing("cohort", cohort_id)


def cohort_criterion(
    session: Session, principal: Principal, cohort_id: int, site: StandardMethod
) -> dict[str, Any]:
    """The criterion in force (or None), its earlier versions, and whether features can be used
    (``site``: how the site sets its proficiency standard)."""
    _cohort(session, principal, cohort_id)
    rows = session.scalars(
        select(ProgressionCriterion)
        .where(ProgressionCriterion.cohort_id == cohort_id)
        .order_by(ProgressionCriterion.version.desc())
        .limit(HISTORY_LIMIT)
    ).all()
    return {
        "cohort_id": cohort_id,
        "current": criterion_read(rows[0]) if rows else None,
        "history": [criterion_read(r) for r in rows],
        "features": site_standard.availability(session, site),
        "campaigns": _campaign_choices(session, principal),
    }


def _campaign_choices(session: Session, principal: Principal) -> list[dict[str, Any]]:
    """The campaigns the caller manages, whose consensus a criterion they set may read."""
    if principal.role not in (UserRole.ADMIN, UserRole.INSTRUCTOR):
        return []
    return [
        {
            "id": c.id,
            "name": c.name,
            "state": c.state.value,
            "ratings_per_trial": c.ratings_per_trial,
            "n_items": len(c.items),
        }
        for c in list_campaigns(session, principal)
        if is_manager(principal, c)
    ]


def _check(body: CriterionInput) -> None:
    """Refuse a criterion that judges nothing or whose settings a chart cannot use."""
    if body.score is None and body.features is None and body.campaign is None:
        raise InvalidInput(
            "a criterion needs a score threshold, features or a campaign's consensus"
        )
    if body.campaign is not None:
        low, high = SCORE_RANGE
        if not (math.isfinite(body.campaign.threshold) and low <= body.campaign.threshold <= high):
            raise InvalidInput(f"the consensus threshold must be between {low:g} and {high:g}")
    if body.score is not None:
        low, high = SCORE_RANGE
        if not (math.isfinite(body.score.threshold) and low <= body.score.threshold <= high):
            raise InvalidInput(f"the score threshold must be between {low:g} and {high:g}")
    if body.features is not None:
        names = body.features.names
        unknown = [n for n in names if n not in FEATURE_NAMES]
        if not names or unknown or len(set(names)) != len(names):
            raise InvalidInput(
                f"features must be distinct names among {', '.join(FEATURE_NAMES)}, got {names}"
            )
        if body.features.method not in site_standard.METHODS:
            raise InvalidInput(f"the method must be one of {', '.join(site_standard.METHODS)}")
    choosing = (body.alpha, body.horizon)
    if (body.limit is None) != all(v is not None for v in choosing) or (
        body.limit is not None and any(v is not None for v in choosing)
    ):
        raise InvalidInput("give either a limit, or alpha and a horizon to choose it")
    if body.horizon is not None and not 1 <= body.horizon <= MAX_HORIZON:
        raise InvalidInput(f"the horizon must be 1 to {MAX_HORIZON} trials")
    if body.gaussian is not None and body.limit is not None and body.gaussian_limit is None:
        raise InvalidInput("with a given limit, the Gaussian chart needs its own limit too")


def _check_score_reliable(session: Session) -> None:
    """Refuse (409) a score part when the active reference's stored evidence says force does not
    predict the consensus better than its average: a criterion never judges by a score the
    product itself calls unreliable. Without a reference or its evidence yet, nothing is known
    against it and the part is taken."""
    try:
        row = stored_reference(session)
    except FitNeeded:
        return
    state = reference_evidence.evidence_state(session, row)
    if state["state"] != reference_evidence.READY:
        return
    record = state["evidence"]["targets"].get(CONSENSUS)
    if record is None:
        raise Conflict("the predicted score cannot be part of a criterion: no consensus scores")
    if not record["reliable"]:
        raise Conflict(
            "the predicted score cannot be part of a criterion: force does not predict the "
            "experts' consensus better than its average yet (Holm-corrected permutation p = "
            f"{record['permutation_p_holm']:.3f})"
        )


def _standards(session: Session, part: FeaturePart, site: StandardMethod) -> list[dict[str, Any]]:
    """Each feature's standard copied in; refused (422) naming why one cannot be set."""
    copied = []
    for name in part.names:
        try:
            copied.append(
                {"name": name} | site_standard.feature_standard(session, name, part.method, site)
            )
        except site_standard.StandardNotSet as exc:
            raise InvalidInput(f"feature {name} cannot be part of a criterion: {exc}") from None
    return copied


def _limits(body: CriterionInput) -> dict[str, Any]:
    """The CUSUM's and LC-CUSUM's limits (and the Gaussian chart's): given, or chosen exactly."""
    try:
        if body.limit is not None:
            cusum.bernoulli_weights(body.acceptable, body.unacceptable)
            given = {"limit": body.limit, "method": "given"}
            return {"cusum": given, "lc_cusum": given} | (
                {"gaussian": {"limit": body.gaussian_limit, "method": "given"}}
                if body.gaussian is not None
                else {}
            )
        assert body.alpha is not None and body.horizon is not None
        chosen = {
            "cusum": cusum.bernoulli_limit(
                body.acceptable, body.unacceptable, body.alpha, body.horizon
            ),
            "lc_cusum": cusum.bernoulli_limit(
                body.acceptable, body.unacceptable, body.alpha, body.horizon, learning=True
            ),
        }
        if body.gaussian is not None:
            chosen["gaussian"] = cusum.gaussian_limit(
                body.gaussian.shift, body.alpha, body.horizon, simulations=GAUSSIAN_SIMULATIONS
            )
    except cusum.CusumError as exc:
        raise InvalidInput(str(exc)) from None
    return {
        name: {
            "limit": c.limit,
            "method": c.method,
            "alpha": c.alpha,
            "horizon": c.horizon,
            "false_signal_probability": c.false_signal_probability,
        }
        for name, c in chosen.items()
    }


def _campaign_part(session: Session, principal: Principal, part: CampaignPart) -> dict[str, Any]:
    """The campaign part as stored: the campaign (one the setter manages: 404/403 otherwise)
    with its name, form and ratings needed copied in, and the threshold."""
    campaign = managed_campaign(session, principal, part.campaign_id)
    return {
        "campaign_id": campaign.id,
        "name": campaign.name,
        "form": {"key": campaign.form_key, "version": campaign.form_version},
        "ratings_per_trial": campaign.ratings_per_trial,
        "threshold": part.threshold,
    }


def set_criterion(
    session: Session,
    principal: Principal,
    cohort_id: int,
    body: CriterionInput,
    site: StandardMethod,
) -> dict[str, Any]:
    """Add a new version of the cohort's criterion (its instructors and admins); audited.

    Outcomes already stored keep the version they were judged by, and events already stored
    stay; the trainees whose stored outcomes meet the new version's settings get its events
    now (``events.record``, cause ``criterion``), so the events under the version in force agree
    with what the reports compute from the stored outcomes.
    """
    if session.get(Cohort, cohort_id) is None:
        raise missing("cohort", cohort_id)
    ensure_can_manage_cohort(session, principal, cohort_id)
    _check(body)
    if body.score is not None:
        _check_score_reliable(session)
    rule = {
        "score": None
        if body.score is None
        else {"threshold": body.score.threshold, "lower_bound": body.score.lower_bound},
        "features": None
        if body.features is None
        else {
            "method": body.features.method,
            "standards": _standards(session, body.features, site),
        },
        "campaign": None
        if body.campaign is None
        else _campaign_part(session, principal, body.campaign),
        "combine": body.combine,
    }
    limits = _limits(body)
    version = (
        session.scalar(
            select(func.max(ProgressionCriterion.version)).where(
                ProgressionCriterion.cohort_id == cohort_id
            )
        )
        or 0
    ) + 1
    row = ProgressionCriterion(
        cohort_id=cohort_id,
        version=version,
        rule=rule,
        streak=body.streak,
        acceptable=body.acceptable,
        unacceptable=body.unacceptable,
        limits=limits,
        gaussian=None
        if body.gaussian is None
        else {"target": body.gaussian.target, "sd": body.gaussian.sd, "shift": body.gaussian.shift},
        stuck_window=body.stuck_window,
        created_by_id=principal.user.id,
    )
    session.add(row)
    session.flush()
    # events read outcomes through the progress module, which reads this one: imported here
    from forceskill.services.progression import events

    subjects = session.scalars(select(Subject.id).where(Subject.cohort_id == cohort_id)).all()
    events.record(session, subjects, row, "criterion")
    audit.record(
        session,
        principal.user,
        "set_progression_criterion",
        "cohort",
        cohort_id,
        criterion_id=row.id,
        version=version,
    )
    return criterion_read(row)
