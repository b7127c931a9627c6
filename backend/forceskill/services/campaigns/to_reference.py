"""From a closed campaign to a site reference version: its trials, each rater's final score and
their consensus learnt by the same build as a cohort's (:func:`pipeline.build_reference`),
stored as a new, inactive version that the admins activate on the reference versions' path.

Each rater is a target of the build (``R<account id>``), so every rater's scores are kept in the
version, and the consensus target is their mean, as for the shipped cohort's experts. A score is
the rater's total put on the reference's 0-3 scale in proportion to the form's total range.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session, selectinload, sessionmaker

from forceskill.analysis import pipeline
from forceskill.reference_data import SCORE_SCALE
from forceskill.services.accounts import audit
from forceskill.services.accounts.access import Principal
from forceskill.services.assessment.reference_versions import (
    MIN_RATED_TRIALS,
    MIN_SURGEON_TRIALS,
    BuildPlan,
    cohort_trial,
    reference_label,
    store_version,
)
from forceskill.services.campaigns.campaigns import campaign_form, get_campaign, is_open
from forceskill.services.errors import Conflict, InvalidInput
from forceskill.services.jobs import Progress, job_handler, submit_job
from forceskill.storage.engine import transaction
from forceskill.storage.models import SubjectRole, Trial, User, UserRole
from forceskill.storage.models_campaigns import Campaign, CampaignItem, CampaignRating
from forceskill.storage.models_jobs import Job

CAMPAIGN_BUILD_JOB = "campaign.reference"


def rater_target(rater_id: int) -> str:
    """A rater's name among the version's targets."""
    return f"R{rater_id}"


def campaign_plan(session: Session, campaign: Campaign) -> BuildPlan:
    """What a reference from the campaign learns: its trials with two or more incisions, each
    with every rater's final score on 0-3; refused (422) below a cohort build's minimum."""
    form = campaign_form(session, campaign)
    low, high = form.total_range
    top = SCORE_SCALE[1]
    finals: dict[int, dict[str, float]] = {}
    for rating in session.scalars(
        select(CampaignRating).where(
            CampaignRating.campaign_id == campaign.id, CampaignRating.final.is_(True)
        )
    ):
        total = sum(rating.scores[i.key] for i in form.items)
        on_scale = (total - low) * top / (high - low)
        finals.setdefault(rating.item_id, {})[rater_target(rating.rater_id)] = on_scale
    rows = session.execute(
        select(CampaignItem, Trial)
        .join(Trial, Trial.id == CampaignItem.trial_id)
        .where(CampaignItem.campaign_id == campaign.id)
        .options(selectinload(Trial.subject), selectinload(Trial.incisions))
    ).all()
    counts = func.count(Trial.id)
    shared = set(
        session.scalars(
            select(Trial.label)
            .where(Trial.id.in_([t.id for _, t in rows]))
            .group_by(Trial.label)
            .having(counts > 1)
        )
    )
    trials, left_out, rated, surgeons = [], {}, 0, 0
    for item, trial in sorted(rows, key=lambda r: r[1].label):
        label = reference_label(trial.label, trial.subject.code, shared)
        scores = finals.get(item.id, {})
        surgeon = trial.subject.role is SubjectRole.SURGEON
        if len(trial.incisions) < 2:
            left_out[label] = "fewer than 2 incisions"
        elif not (scores or surgeon):
            left_out[label] = "no final rating"
        else:
            trials.append(cohort_trial(trial, label, scores))
            rated += bool(scores)
            surgeons += surgeon
    if rated < MIN_RATED_TRIALS or surgeons < MIN_SURGEON_TRIALS:
        raise InvalidInput(
            f"a reference needs at least {MIN_RATED_TRIALS} rated trials and "
            f"{MIN_SURGEON_TRIALS} surgeons' trials; campaign {campaign.id} gives {rated} rated "
            f"and {surgeons} surgeons' trials",
            details={"n_rated": rated, "n_surgeon": surgeons},
        )
    return BuildPlan({}, tuple(trials), rated, surgeons, False, left_out, len(left_out))


def provenance(campaign: Campaign, plan: BuildPlan) -> dict[str, Any]:
    """What the version keeps about its making: the campaign, its form and the counts."""
    return {
        "source": "campaign",
        "campaign": {"id": campaign.id, "name": campaign.name},
        "form": {"key": campaign.form_key, "version": campaign.form_version},
        "n_trials": len(plan.trials),
        "n_rated": plan.rated,
        "n_surgeon": plan.surgeons,
        "n_left_out": plan.n_left_out,
        "left_out": dict(plan.left_out),
    }


def request_reference(
    session: Session, principal: Principal, campaign_id: int, *, name: str
) -> Job:
    """Queue the build of a reference version from a closed campaign (admins); checked now."""
    principal.require_role(UserRole.ADMIN)
    campaign = get_campaign(session, principal, campaign_id)
    if is_open(campaign):
        raise Conflict("close the campaign first: a reference learns from final ratings only")
    plan = campaign_plan(session, campaign)
    params = {"name": name, "campaign_id": campaign.id, "requested_by": principal.user.id}
    job = submit_job(
        session, kind=CAMPAIGN_BUILD_JOB, key=f"{CAMPAIGN_BUILD_JOB}:{plan.fingerprint()}",
        params=params, principal=principal, retry=True,
    )  # fmt: skip
    audit.record(session, principal.user, "request_reference", "campaign", campaign.id,
                 job=job.id, trials=len(plan.trials))  # fmt: skip
    return job


@job_handler(CAMPAIGN_BUILD_JOB)
def run_campaign_build(
    session_factory: sessionmaker[Session], params: dict[str, Any], progress: Progress
) -> dict[str, Any]:
    """The build job: read the campaign's final ratings, learn outside any transaction, store."""
    with transaction(session_factory) as session:
        campaign = session.get_one(Campaign, params["campaign_id"])
        plan = campaign_plan(session, campaign)
        made = provenance(campaign, plan)
    progress(0.0, f"fitting {len(plan.trials)} trials")
    model = pipeline.build_reference(plan.trials)
    with transaction(session_factory) as session:
        actor = session.get(User, params["requested_by"])
        row, created = store_version(
            session, model, name=params["name"], provenance=made, actor=actor
        )
        result = {"reference_id": row.id, "version": row.version, "name": row.name}
    return result | {
        "created": created,
        "result_url": f"/api/v1/references/{result['reference_id']}",
    }
