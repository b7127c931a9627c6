"""Fit jobs: a trial's fit on one reference, exactly once per set of incisions, and a
subject's pooled fit.

A trial fit reads the trial in one short transaction, computes outside any transaction, and
writes in another that first re-checks (under a lock on the trial row) that no fit of the trial
on that reference exists, so a redone job (a worker died) never stores a second fit, and that
the incisions are still those it fitted (an upload replacing them drops the trial's fits).
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session, selectinload, sessionmaker

from forceskill.services.accounts.access import Principal
from forceskill.services.assessment import analytics, fitting
from forceskill.services.catalog.subjects import get_subject
from forceskill.services.errors import InvalidInput
from forceskill.services.jobs.principals import principal_from, principal_params
from forceskill.services.jobs.registry import Progress, job_handler
from forceskill.services.jobs.submit import submit_job
from forceskill.storage.engine import read_transaction, transaction
from forceskill.storage.models import ModelFit, ReferenceModel, Trial, TrialFeatures, User
from forceskill.storage.models_jobs import Job

TRIAL_FIT = "fit.trial"
SUBJECT_FIT = "fit.subject"


def trial_fit_key(trial_id: int, reference_id: int, digest: str) -> str:
    """The idempotency key of the one fit of a trial's incisions (``digest``) on a reference."""
    return f"fit:trial:{trial_id}:ref:{reference_id}:data:{digest}"


def submit_trial_fit(session: Session, trial: Trial, principal: Principal | None) -> Job:
    """The job fitting `trial` on the active reference (the existing one if already asked for
    the same incisions); a trial without incisions is refused at once."""
    digest = fitting.profiles_digest(trial)
    reference = fitting.active_reference(session)
    return submit_job(
        session,
        kind=TRIAL_FIT,
        key=trial_fit_key(trial.id, reference.id, digest),
        params={
            "trial_id": trial.id,
            "reference_id": reference.id,
            "profiles_digest": digest,
            "actor_id": principal.user.id if principal is not None else None,
        },
        principal=principal,
        subject_id=trial.subject_id,
        retry=True,
    )


def submit_subject_fit(
    session: Session, principal: Principal, subject_id: int, trial_ids: list[int]
) -> Job:
    """The job of one model pooled over the chosen trials of a subject, on the active reference
    (a subject the caller cannot see is 404, trials not of the subject are refused at once)."""
    subject = get_subject(session, principal, subject_id)
    chosen = sorted(set(trial_ids))
    strangers = sorted(set(chosen) - {t.id for t in subject.trials})
    if strangers or not chosen:
        raise InvalidInput(f"trials {strangers} are not trials of subject {subject.code}")
    reference = fitting.active_reference(session)
    return submit_job(
        session,
        kind=SUBJECT_FIT,
        key=f"fit:subject:{subject_id}:ref:{reference.id}:trials:{','.join(map(str, chosen))}",
        params={
            "subject_id": subject_id,
            "trial_ids": chosen,
            "principal": principal_params(principal),
        },
        principal=principal,
        subject_id=subject_id,
        retry=True,
    )


def _stored_fit_id(session: Session, trial_id: int, reference_id: int) -> int | None:
    return session.scalar(
        select(ModelFit.id)
        .join(TrialFeatures, TrialFeatures.model_fit_id == ModelFit.id)
        .where(ModelFit.trial_id == trial_id, TrialFeatures.reference_model_id == reference_id)
        .order_by(ModelFit.id)
        .limit(1)
    )


def _fit_result(trial_id: int, model_fit_id: int) -> dict[str, Any]:
    return {
        "trial_id": trial_id,
        "model_fit_id": model_fit_id,
        "result_url": f"/api/v1/trials/{trial_id}/fit",
    }


@job_handler(TRIAL_FIT)
def fit_trial_once(
    session_factory: sessionmaker[Session], params: dict[str, Any], progress: Progress
) -> dict[str, Any]:
    """Fit one trial on one reference unless a fit of that pair is already stored."""
    trial_id, reference_id = int(params["trial_id"]), int(params["reference_id"])
    with transaction(session_factory) as session:
        if (stored := _stored_fit_id(session, trial_id, reference_id)) is not None:
            return _fit_result(trial_id, stored)
        loaded = select(Trial).options(selectinload(Trial.incisions)).where(Trial.id == trial_id)
        trial = session.scalars(loaded).one()
        reference_row = session.get_one(ReferenceModel, reference_id)
    progress(0.1, f"fitting trial {trial.label}")
    analysis = fitting.analyse_trial(trial, fitting.reference_of(reference_row))
    progress(0.9, "storing the fit")
    with transaction(session_factory) as session:
        trial = session.get_one(Trial, trial_id, with_for_update=True, populate_existing=True)
        if (stored := _stored_fit_id(session, trial_id, reference_id)) is not None:
            return _fit_result(trial_id, stored)
        if fitting.profiles_digest(trial) != params.get("profiles_digest", ""):
            raise InvalidInput(
                f"trial {trial.label}'s incisions were replaced while it was fitted; fit it again"
            )
        actor = session.get(User, params["actor_id"]) if params.get("actor_id") else None
        reference_row = session.get_one(ReferenceModel, reference_id)
        outcome = fitting.store_fit(session, trial, reference_row, analysis, actor)
        return _fit_result(trial_id, outcome.fit.id)


@job_handler(SUBJECT_FIT)
def fit_subject_pooled(
    session_factory: sessionmaker[Session], params: dict[str, Any], progress: Progress
) -> dict[str, Any]:
    """One model fitted to the pooled incisions of the chosen trials of a subject."""
    progress(0.1, "fitting the pooled incisions")
    with read_transaction(session_factory) as session:
        principal = principal_from(session, params["principal"])
        return analytics.pooled_subject_fit(
            session, principal, int(params["subject_id"]), list(params["trial_ids"])
        )
