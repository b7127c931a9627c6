"""Trials: list with filters, read, create, update, upload incisions (JSON or CSV), export."""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Query, Request
from fastapi.responses import PlainTextResponse

from forceskill.api.deps import CurrentPrincipal, DbSession, require_scope
from forceskill.api.downloads import XLSX_RESPONSE, workbook_response
from forceskill.api.paging import PageParams, page_response
from forceskill.api.schemas.common import IsoDate, Page
from forceskill.api.schemas.trials import (
    ExportDocument,
    IncisionRead,
    ProfilesUpload,
    TrialCreate,
    TrialDetail,
    TrialListItem,
    TrialRead,
    TrialUpdate,
    trial_read,
)
from forceskill.api.uploads import json_or_csv_body, read_json_or_csv
from forceskill.services.catalog import exchange, profiles, trials
from forceskill.services.exports import workbook
from forceskill.services.media import videos
from forceskill.services.progression import schedules
from forceskill.services.validation import MAX_RATE_HZ, MIN_RATE_HZ
from forceskill.storage.models import Trial, TrialStatus

router = APIRouter(prefix="/trials", tags=["trials"])

UPLOAD_BODY = json_or_csv_body(ProfilesUpload, "incision,sample,force")


@router.get("", response_model=Page[TrialListItem], dependencies=[require_scope("read")])
def list_trials(
    principal: CurrentPrincipal,
    session: DbSession,
    paging: PageParams,
    subject_id: int | None = None,
    cohort_id: int | None = None,
    status: TrialStatus | None = None,
    date_from: IsoDate | None = None,
    date_to: IsoDate | None = None,
) -> Page[TrialListItem]:
    """Visible trials by date then id, each with its video's poster (if any); follow
    ``next_after`` (keyset) or number the pages."""
    result = trials.list_trials(
        session,
        principal,
        subject_id=subject_id,
        cohort_id=cohort_id,
        status=status,
        date_from=date_from,
        date_to=date_to,
        page=paging.page,
        page_size=paging.page_size,
        after=paging.after,
    )
    posters = videos.poster_urls(session, [trial.id for trial in result.items])

    def item(trial: Trial) -> TrialListItem:
        return TrialListItem(**trial_read(trial).model_dump(), poster_url=posters.get(trial.id))

    return page_response(result, item)


@router.post("", response_model=TrialRead, status_code=201, dependencies=[require_scope("write")])
def create_trial(
    body: TrialCreate, request: Request, principal: CurrentPrincipal, session: DbSession
) -> TrialRead:
    settings = request.app.state.settings
    fields = body.model_dump()
    fields["sample_rate_hz"] = fields["sample_rate_hz"] or settings.sample_rate_hz
    retention_test = fields.pop("retention_test")
    trial = trials.create_trial(
        session, principal, reference_force_n=settings.reference_force_n, **fields
    )
    schedules.stamp_trial(session, principal, trial, retention_test=retention_test)
    return trial_read(trial)


@router.get("/{trial_id}", response_model=TrialDetail, dependencies=[require_scope("read")])
def read_trial(trial_id: int, principal: CurrentPrincipal, session: DbSession) -> TrialDetail:
    """The trial with its video (``video`` null when it has none)."""
    trial = trials.get_trial(session, principal, trial_id)
    video = videos.video_view(videos.video_of(session, trial.id))
    return TrialDetail(**trial_read(trial).model_dump(), video=video)


@router.patch("/{trial_id}", response_model=TrialRead, dependencies=[require_scope("write")])
def update_trial(
    trial_id: int, body: TrialUpdate, principal: CurrentPrincipal, session: DbSession
) -> TrialRead:
    changes = body.model_dump(exclude_unset=True)
    return trial_read(trials.update_trial(session, principal, trial_id, changes=changes))


@router.post("/{trial_id}/discard", status_code=204, dependencies=[require_scope("write")])
def discard_trial(trial_id: int, principal: CurrentPrincipal, session: DbSession) -> None:
    """Remove an empty recording trial (no incisions, no running ingest session); audited."""
    trials.discard_trial(session, principal, trial_id)


@router.get(
    "/{trial_id}/incisions", response_model=list[IncisionRead], dependencies=[require_scope("read")]
)
def list_incisions(
    trial_id: int, principal: CurrentPrincipal, session: DbSession
) -> list[IncisionRead]:
    trial = trials.get_trial(session, principal, trial_id)
    return [IncisionRead.model_validate(i) for i in trial.incisions]


async def _read_upload(
    request: Request, unit: str, rate: float | None
) -> tuple[profiles.UploadedProfiles, float | None]:
    """The upload's profiles and sample rate, from a CSV or a ProfilesUpload JSON body."""
    body = await read_json_or_csv(request, ProfilesUpload)
    if isinstance(body, str):
        return profiles.parse_profiles_csv(body, unit), rate
    return profiles.validate_profiles(body.profiles, body.unit), body.sample_rate_hz or rate


@router.put(
    "/{trial_id}/incisions",
    response_model=TrialRead,
    openapi_extra=UPLOAD_BODY,
    dependencies=[require_scope("write")],
)
async def upload_incisions(
    trial_id: int,
    request: Request,
    principal: CurrentPrincipal,
    session: DbSession,
    unit: Literal["newton", "normalised"] = "newton",
    sample_rate_hz: float | None = Query(None, ge=MIN_RATE_HZ, le=MAX_RATE_HZ),
) -> TrialRead:
    """Replace the trial's incisions with an upload: JSON (ProfilesUpload) or CSV with the
    columns incision, sample, force (`unit` and `sample_rate_hz` as query parameters)."""
    upload, rate = await _read_upload(request, unit, sample_rate_hz)
    trial = trials.replace_incisions(session, principal, trial_id, upload, sample_rate_hz=rate)
    return trial_read(trial)


@router.get(
    "/{trial_id}/export",
    response_model=ExportDocument,
    responses=XLSX_RESPONSE,
    dependencies=[require_scope("read")],
)
def export_trial(
    trial_id: int,
    principal: CurrentPrincipal,
    session: DbSession,
    format: Literal["json", "csv", "xlsx"] = "json",
) -> object:
    """One trial as JSON (imports back unchanged through POST /import), as CSV, or as an Excel
    workbook (trials, incisions, features, predictions, ratings)."""
    trial = trials.get_trial(session, principal, trial_id)
    if format == "csv":
        return PlainTextResponse(exchange.export_csv([trial]), media_type="text/csv")
    if format == "xlsx":
        content = workbook.trials_workbook(session, [trial])
        return workbook_response(content, f"trial-{trial.subject.code}-{trial.label}")
    return exchange.export_document(trial.subject.cohort, [trial])
