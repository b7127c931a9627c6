"""The force model over REST: a trial's fit, features, predictions and synthetic profiles,
pooled subject fits, cohort analytics and the active reference."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Query, Request, Response
from fastapi.responses import JSONResponse
from sqlalchemy.orm import Session

from forceskill.api.deps import CurrentPrincipal, DbSession, require_scope
from forceskill.api.error_responses import declare
from forceskill.api.heavy import heavy_read
from forceskill.api.job_results import result_reader
from forceskill.api.routers.jobs import accepted
from forceskill.api.schemas.analysis import (
    CohortAnalyticsRead,
    FeaturesRead,
    FitStateRead,
    IncisionFeedbackRead,
    PredictionsRead,
    ReferenceRead,
    SubjectFitCreate,
    SubjectFitRead,
    SyntheticRead,
    TrialFitRead,
)
from forceskill.api.schemas.common import IsoDate
from forceskill.api.schemas.jobs import JobRead
from forceskill.api.schemas.ratings import ExcludeRatings
from forceskill.services.accounts.access import Principal
from forceskill.services.assessment import (
    analytics,
    evidence_answers,
    feedback,
    fitting,
    reference_evidence,
    score_exclusions,
    stored,
)
from forceskill.services.assessment.fitting import FitOutcome
from forceskill.services.assessment.score_exclusions import ExclusionName
from forceskill.services.catalog import trials
from forceskill.services.jobs import fit_jobs

router = APIRouter(tags=["analysis"])


def _fit_read(trial_id: int, outcome: FitOutcome) -> TrialFitRead:
    fit, analysis = outcome.fit, outcome.analysis
    return TrialFitRead(
        trial_id=trial_id,
        model_fit_id=fit.id,
        code_version=fit.code_version,
        log_likelihood=fit.log_likelihood,
        n_starts=fit.n_starts,
        n_best=fit.n_best,
        converged=fit.converged,
        degenerate=fit.degenerate,
        settings=fit.settings,
        **{k: analysis[k] for k in TrialFitRead.model_fields if k in analysis and k != "trial_id"},
    )


@router.get(
    "/trials/{trial_id}/fit", response_model=TrialFitRead, dependencies=[require_scope("read")]
)
def read_fit(trial_id: int, principal: CurrentPrincipal, session: DbSession) -> TrialFitRead:
    """The trial's stored fit on the active reference; 409 ``fit_needed`` while it has none."""
    trial = trials.get_trial(session, principal, trial_id)
    return _fit_read(trial.id, stored.stored_fit(session, trial))


@router.get(
    "/trials/{trial_id}/fit-state",
    response_model=FitStateRead,
    dependencies=[require_scope("read")],
)
def read_fit_state(trial_id: int, principal: CurrentPrincipal, session: DbSession) -> FitStateRead:
    """Whether the trial is fitted on the active reference, only on an earlier version, or not."""
    trial = trials.get_trial(session, principal, trial_id)
    return FitStateRead.model_validate(stored.fit_state(session, trial))


@router.post(
    "/trials/{trial_id}/fit",
    response_model=JobRead,
    status_code=202,
    dependencies=[require_scope("write")],
)
def fit_trial(trial_id: int, principal: CurrentPrincipal, session: DbSession) -> JSONResponse:
    """A job fitting the trial on the active reference, once: asked again, it is the same job
    (and a trial already fitted on that reference keeps its one fit)."""
    trial = trials.get_trial(session, principal, trial_id)
    return accepted(fit_jobs.submit_trial_fit(session, trial, principal))


@router.get(
    "/trials/{trial_id}/features", response_model=FeaturesRead, dependencies=[require_scope("read")]
)
def read_features(trial_id: int, principal: CurrentPrincipal, session: DbSession) -> FeaturesRead:
    """The trial's features and principal components from its stored fit (409 without one)."""
    trial = trials.get_trial(session, principal, trial_id)
    analysis = stored.stored_fit(session, trial).analysis
    return FeaturesRead(
        trial_id=trial.id,
        reference_version=analysis["reference_version"],
        features=analysis["features"],
        principal_components=analysis["principal_components"],
        positions=analysis["positions"],
    )


@router.get(
    "/trials/{trial_id}/predictions",
    response_model=PredictionsRead,
    dependencies=[require_scope("read")],
)
def read_predictions(
    trial_id: int, principal: CurrentPrincipal, session: DbSession
) -> PredictionsRead:
    """Predicted expert scores as the reference's evidence allows them (``evidence``: a score
    only where its Holm-corrected permutation p is below 0.05), and the first-round answers."""
    trial = trials.get_trial(session, principal, trial_id)
    reference_row = stored.stored_reference(session)
    outcome = stored.stored_fit(session, trial, reference_row)
    return PredictionsRead(
        trial_id=trial.id,
        reference_version=outcome.analysis["reference_version"],
        predictions=outcome.analysis["predictions"],
        evidence=evidence_answers.trial_answers(
            session, reference_row, outcome.analysis["parameters"]
        ),
    )


@router.get(
    "/trials/{trial_id}/incisions/feedback",
    response_model=list[IncisionFeedbackRead],
    dependencies=[require_scope("read")],
)
def read_incision_feedback(
    trial_id: int, principal: CurrentPrincipal, session: DbSession
) -> list[IncisionFeedbackRead]:
    """Per incision: peak and mean force and steadiness against the reference incisions."""
    rows = feedback.trial_feedback(session, principal, trial_id)
    return [IncisionFeedbackRead(**row) for row in rows]


@router.get(
    "/trials/{trial_id}/synthetic",
    response_model=SyntheticRead,
    dependencies=[require_scope("read")],
)
def read_synthetic(
    trial_id: int,
    principal: CurrentPrincipal,
    session: DbSession,
    n: int = Query(20, ge=1, le=500),
    seed: int = Query(0, ge=0, le=2**31 - 1),
) -> SyntheticRead:
    """`n` synthetic profiles drawn from the trial's stored fit with `seed` (409 without one)."""
    trial = trials.get_trial(session, principal, trial_id)
    parameters = stored.stored_fit(session, trial).fit.parameters
    return SyntheticRead(**analytics.synthetic_profiles(trial, parameters, n, seed))


@router.post(
    "/subjects/{subject_id}/fit",
    response_model=JobRead,
    status_code=202,
    dependencies=[require_scope("read")],
)
def fit_subject(
    subject_id: int, body: SubjectFitCreate, principal: CurrentPrincipal, session: DbSession
) -> JSONResponse:
    """A job fitting one model to the pooled incisions of the chosen trials of a subject; its
    result (SubjectFitRead) is not stored elsewhere."""
    return accepted(fit_jobs.submit_subject_fit(session, principal, subject_id, body.trial_ids))


@result_reader(fit_jobs.SUBJECT_FIT)
def subject_fit_result(
    _session: Session, _principal: Principal, result: dict[str, Any]
) -> SubjectFitRead:
    """A pooled fit's result: one model fitted to the chosen trials' incisions."""
    return SubjectFitRead(**{k: result[k] for k in SubjectFitRead.model_fields})


@router.get(
    "/analytics/cohort",
    response_model=CohortAnalyticsRead,
    dependencies=[require_scope("read")],
    responses=declare(503),
)
def cohort_analytics(
    request: Request,
    principal: CurrentPrincipal,
    session: DbSession,
    cohort_id: int | None = None,
    date_from: IsoDate | None = None,
    date_to: IsoDate | None = None,
    exclude: ExcludeRatings = None,
) -> Response:
    """PCA coordinates of every visible trial, rater agreement, correlations, group tests,
    from the stored fits (a constant number of queries); `exclude` leaves named ratings out."""
    return heavy_read(
        request,
        session,
        principal,
        compute_cohort_analytics,
        cohort_id=cohort_id,
        date_from=date_from,
        date_to=date_to,
        exclude=exclude,
    )


def compute_cohort_analytics(
    session: Session,
    principal: Principal,
    *,
    cohort_id: int | None,
    date_from: IsoDate | None,
    date_to: IsoDate | None,
    exclude: ExclusionName | None,
) -> CohortAnalyticsRead:
    """The cohort analytics (a heavy read: `api.heavy` runs it)."""
    result = analytics.cohort_analytics(
        session,
        principal,
        cohort_id=cohort_id,
        date_from=date_from,
        date_to=date_to,
        excluded=score_exclusions.exclusion(exclude),
    )
    return CohortAnalyticsRead(**result)


@router.get(
    "/reference",
    response_model=ReferenceRead,
    dependencies=[require_scope("read")],
    responses=declare(409),
)
def read_reference(session: DbSession) -> ReferenceRead:
    """The active reference: which version (id, name, shipped or site-built), its trials and
    score predictors with their LOO errors, and its evidence without the per-trial answers
    (admins read those at ``GET /references/{id}``)."""
    row = stored.stored_reference(session)
    model = fitting.reference_of(row)
    return ReferenceRead(
        id=row.id,
        name=row.name,
        is_shipped=row.provenance.get("source") == "shipped",
        version=row.version,
        code_version=row.code_version,
        labels=list(model.labels),
        roles=list(model.roles),
        fit_settings=model.fit_settings,
        predictors=[p.to_dict() for ps in model.predictors.values() for p in ps],
        evidence=reference_evidence.without_trials(reference_evidence.evidence_state(session, row)),
    )
