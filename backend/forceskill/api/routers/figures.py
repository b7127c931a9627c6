"""Report figures over REST: a trial's, a subject's and the cohort's plotly figure JSON."""

from __future__ import annotations

from datetime import date
from typing import Annotated

from fastapi import APIRouter, Path, Query, Request, Response
from sqlalchemy.orm import Session

from forceskill.api.deps import CurrentPrincipal, DbSession, SiteSettings, require_scope
from forceskill.api.error_responses import declare
from forceskill.api.heavy import heavy_read
from forceskill.api.schemas.common import IsoDate
from forceskill.api.schemas.figures import (
    CohortFiguresRead,
    CohortTrialSummary,
    MetricRead,
    SubjectFiguresRead,
    SubjectTrialSummary,
    TrialFiguresRead,
)
from forceskill.api.schemas.ratings import ExcludeRatings
from forceskill.services.accounts.access import Principal
from forceskill.services.assessment import reports, score_exclusions
from forceskill.services.assessment.proficiency_standard import StandardMethod
from forceskill.services.assessment.score_exclusions import ExclusionName
from forceskill.views import cohort as cohort_views
from forceskill.views import reading
from forceskill.views import subject as subject_views
from forceskill.views import trial as trial_views

router = APIRouter(prefix="/figures", tags=["figures"])

MAX_ID = 2**63 - 1  # database ids are signed 64-bit integers
RowId = Annotated[int, Path(ge=1, le=MAX_ID, description="database id")]


@router.get(
    "/trials/{trial_id}", response_model=TrialFiguresRead, dependencies=[require_scope("read")]
)
def trial_figures(
    trial_id: RowId, principal: CurrentPrincipal, session: DbSession, settings: SiteSettings
) -> TrialFiguresRead:
    """The trial report: force, virtual motion, model, synthetic envelope, features, scores
    (one trial's work, 0.1-0.2 s: computed in the request, not as a heavy read)."""
    report = reports.trial_report(session, principal, trial_id, StandardMethod.of(settings))
    analysis = report.analysis
    damping = float(report.fit["settings"]["damping"])
    sentences = reading.model_reading(
        report.fit,
        damping=damping,
        force_scale=report.force_scale,
        unit=report.unit,
        positions=analysis["positions"],
        surgeon_drop_every_s=report.surgeon_drop_every_s,
        unstable_incisions=report.unstable_incisions,
    )
    return TrialFiguresRead(
        trial_id=report.trial_id,
        label=report.label,
        subject_id=report.subject_id,
        subject_code=report.subject_code,
        calibrated=report.calibrated,
        unit=report.unit,
        reference_version=analysis["reference_version"],
        reference_name=analysis.get("reference_name", analysis["reference_version"]),
        reading=[*sentences, reading.coverage_reading(analysis["predictive_check"])],
        metrics=[MetricRead(**m) for m in reading.metric_rows(analysis["metrics"], report.unit)],
        positions=analysis["positions"],
        surgeon_ranges={k: r.to_dict() for k, r in report.surgeon_ranges.items()},
        proficiency_standard=report.standard,
        predictions=report.evidence,
        prediction_headline=reading.prediction_headline(report.evidence),
        expert_answers_note=reading.expert_answers_note(report.evidence),
        messages=analysis["messages"],
        figures=trial_views.trial_figures(report),
    )


@router.get(
    "/subjects/{subject_id}",
    response_model=SubjectFiguresRead,
    dependencies=[require_scope("read")],
)
def subject_figures(
    subject_id: RowId, principal: CurrentPrincipal, session: DbSession, settings: SiteSettings
) -> SubjectFiguresRead:
    """The subject report: learning curves against the surgeons, first against latest trial
    (one subject's work: computed in the request, not as a heavy read)."""
    report = reports.subject_report(session, principal, subject_id, StandardMethod.of(settings))
    return SubjectFiguresRead(
        subject_id=report.subject_id,
        code=report.code,
        role=report.role,
        reference_version=report.reference_version,
        reference_name=report.reference_name,
        trials=[
            SubjectTrialSummary(
                trial_id=t.trial_id,
                label=t.label,
                attempt=t.attempt,
                performed_on=t.performed_on,
                created_at=t.created_at,
                calibrated=t.calibrated,
                features=t.features,
            )
            for t in report.trials
        ],
        skipped=report.skipped,
        feature_benchmarks={k: b.to_dict() for k, b in report.feature_benchmarks.items()},
        score_predictors=report.score_predictors,
        score_benchmarks={k: b.to_dict() for k, b in report.score_benchmarks.items()},
        score_evidence=report.score_evidence,
        proficiency=report.proficiency,
        figures=subject_views.subject_figures(report),
    )


@router.get(
    "/cohort",
    response_model=CohortFiguresRead,
    dependencies=[require_scope("read")],
    responses=declare(503),
)
def cohort_figures(
    request: Request,
    principal: CurrentPrincipal,
    session: DbSession,
    settings: SiteSettings,
    cohort_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None,
    date_from: IsoDate | None = None,
    date_to: IsoDate | None = None,
    exclude: ExcludeRatings = None,
) -> Response:
    """The cohort view (instructors and admins): planes with score contours, force by score,
    agreement, correlations and group tests of the visible trials; `exclude` leaves named
    ratings out of all of them."""
    return heavy_read(
        request,
        session,
        principal,
        compute_cohort_figures,
        cohort_id=cohort_id,
        date_from=date_from,
        date_to=date_to,
        exclude=exclude,
        standard_method=StandardMethod.of(settings),
    )


def compute_cohort_figures(
    session: Session,
    principal: Principal,
    *,
    cohort_id: int | None,
    date_from: date | None,
    date_to: date | None,
    exclude: ExclusionName | None,
    standard_method: StandardMethod,
) -> CohortFiguresRead:
    """The cohort view's figures and statistics (a heavy read: `api.heavy` runs it)."""
    analytics = reports.cohort_report(
        session,
        principal,
        cohort_id=cohort_id,
        date_from=date_from,
        date_to=date_to,
        method=standard_method,
        excluded=score_exclusions.exclusion(exclude),
    )
    points = analytics["points"]
    return CohortFiguresRead(
        reference_version=analytics["reference_version"],
        n_trials=len(points),
        trials=[
            CohortTrialSummary(**{k: p[k] for k in CohortTrialSummary.model_fields}) for p in points
        ],
        experts=sorted({e for p in points for e, s in p["scores"].items() if s is not None}),
        agreement=analytics["agreement"],
        correlations=analytics["correlations"],
        group_tests={e: v["tests"] for e, v in analytics["force_by_score"].items()},
        evidence=analytics["evidence"],
        proficiency_standard=analytics["proficiency_standard"],
        skipped=analytics["skipped"],
        figures=cohort_views.cohort_figures(analytics),
    )
