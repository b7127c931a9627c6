"""Site reference versions over REST (admins): list, build (a job), activate, re-analyse."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path
from fastapi.responses import JSONResponse
from sqlalchemy.orm import Session

from forceskill.api.deps import CurrentPrincipal, DbSession, require_scope
from forceskill.api.routers.jobs import accepted
from forceskill.api.schemas.jobs import JobRead
from forceskill.api.schemas.references import (
    MAX_ID,
    ReanalysisCreate,
    ReanalysisRead,
    ReferenceBuildCreate,
    ReferenceVersionDetail,
    ReferenceVersionRead,
)
from forceskill.services.assessment import reanalysis, reference_evidence, reference_versions
from forceskill.storage.models import ReferenceModel

router = APIRouter(prefix="/references", tags=["references"])
FIELDS = tuple(f for f in ReferenceVersionRead.model_fields if f != "evidence_state")
ReferenceId = Annotated[int, Path(ge=1, le=MAX_ID, description="reference version id")]
BatchId = Annotated[int, Path(ge=1, le=MAX_ID, description="re-analysis batch id")]
ADMIN = [require_scope("admin")]


@router.get("", response_model=list[ReferenceVersionRead], dependencies=ADMIN)
def list_versions(principal: CurrentPrincipal, session: DbSession) -> list[ReferenceVersionRead]:
    """Every stored version, newest first, with its evidence's state; one is active."""
    rows = reference_versions.list_versions(session, principal)
    return _reads(session, rows)


def _reads(session: Session, rows: list[ReferenceModel]) -> list[ReferenceVersionRead]:
    """Versions as read, each with its evidence's state."""
    states = reference_evidence.evidence_states(session, rows)
    return [
        ReferenceVersionRead.model_validate(
            {k: getattr(r, k) for k in FIELDS} | {"evidence_state": states[r.id]}
        )
        for r in rows
    ]


@router.post(
    "/builds",
    status_code=202,
    response_model=JobRead,
    responses={202: {"description": "the build job (its result links the version)"}},
    dependencies=ADMIN,
)
def build_version(
    body: ReferenceBuildCreate, principal: CurrentPrincipal, session: DbSession
) -> JSONResponse:
    """Queue a build from the chosen cohorts; too few rated or surgeons' trials is a 422."""
    job = reference_versions.request_build(
        session,
        principal,
        name=body.name,
        cohort_ids=body.cohort_ids,
        include_unrated=body.include_unrated,
    )
    return accepted(job)


@router.get("/reanalyses", response_model=list[ReanalysisRead], dependencies=ADMIN)
def list_reanalyses(principal: CurrentPrincipal, session: DbSession) -> list[ReanalysisRead]:
    """The newest re-analysis batches."""
    return [ReanalysisRead.model_validate(b) for b in reanalysis.list_batches(session, principal)]


@router.post("/reanalyses", status_code=202, response_model=ReanalysisRead, dependencies=ADMIN)
def start_reanalysis(
    body: ReanalysisCreate, principal: CurrentPrincipal, session: DbSession
) -> ReanalysisRead:
    """Re-analyse every trial fitted on another version against the active one (a job)."""
    batch = reanalysis.request_reanalysis(session, principal, body.reference_id)
    return ReanalysisRead.model_validate(batch)


@router.get("/reanalyses/{batch_id}", response_model=ReanalysisRead, dependencies=ADMIN)
def read_reanalysis(
    batch_id: BatchId, principal: CurrentPrincipal, session: DbSession
) -> ReanalysisRead:
    return ReanalysisRead.model_validate(reanalysis.get_batch(session, principal, batch_id))


@router.get("/{reference_id}", response_model=ReferenceVersionDetail, dependencies=ADMIN)
def read_version(
    reference_id: ReferenceId, principal: CurrentPrincipal, session: DbSession
) -> ReferenceVersionDetail:
    """A version with its trials, its per-expert leave-one-out record and its evidence (the
    pre-specified predictor, Holm-corrected permutation p per target, CV+ widths beside the
    constant's, the resampling unit, the raters' yardstick) or why it has none yet."""
    row = reference_versions.get_version(session, principal, reference_id)
    return ReferenceVersionDetail.model_validate(
        {
            **_reads(session, [row])[0].model_dump(),
            **reference_versions.describe(row),
            "evidence": reference_evidence.evidence_state(session, row),
        }
    )


@router.post(
    "/{reference_id}/evidence",
    status_code=202,
    response_model=JobRead,
    responses={202: {"description": "the evidence job (its result links the version)"}},
    dependencies=ADMIN,
)
def compute_evidence(
    reference_id: ReferenceId, principal: CurrentPrincipal, session: DbSession
) -> JSONResponse:
    """Queue a version's evidence job (versions stored before evidence was kept get theirs;
    asked again it is the same job, and a stored evidence is never recomputed)."""
    row = reference_versions.get_version(session, principal, reference_id)
    return accepted(reference_evidence.recompute(session, principal, row))


@router.post("/{reference_id}/activate", response_model=ReferenceVersionRead, dependencies=ADMIN)
def activate_version(
    reference_id: ReferenceId, principal: CurrentPrincipal, session: DbSession
) -> ReferenceVersionRead:
    """Make this version the one new fits are projected on (audited; old fits stay)."""
    row = reference_versions.activate_version(session, principal, reference_id)
    return _reads(session, [row])[0]
