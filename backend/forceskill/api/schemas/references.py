"""Schemas of the site reference versions and their re-analysis batches (admins)."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any

from pydantic import Field, StringConstraints

from forceskill.api.schemas.analysis import EvidenceState, EvidenceStateRead
from forceskill.api.schemas.common import Boolean, ORMModel, StrictInput
from forceskill.services.assessment.reference_versions import MAX_COHORTS
from forceskill.storage.models import ReanalysisState

MAX_ID = 2**63 - 1
RowId = Annotated[int, Field(strict=True, ge=1, le=MAX_ID)]
VersionName = Annotated[str, StringConstraints(strip_whitespace=True, min_length=1, max_length=120)]


class ReferenceBuildCreate(StrictInput):
    """Build a version from the rated and surgeons' trials of the chosen cohorts."""

    name: VersionName
    cohort_ids: list[RowId] = Field(min_length=1, max_length=MAX_COHORTS)
    include_unrated: Boolean = Field(
        False, description="also the other complete trials (feature axes only, no predictor)"
    )


class ReanalysisCreate(StrictInput):
    """Re-analyse old trials against this version, which must be the active one."""

    reference_id: RowId


class ReferenceVersionRead(ORMModel):
    """A stored version: its name, hash, whether it is active, and what it was built from."""

    id: int
    version: str
    name: str
    is_active: bool
    code_version: str
    built_by_id: int | None
    provenance: dict[str, Any]
    created_at: datetime
    evidence_state: EvidenceState = Field(
        description="its evidence: ready, computing, failed or not_requested"
    )


class ReferenceVersionDetail(ReferenceVersionRead):
    """A version with its trials, per expert its nested leave-one-out record (first round,
    exploratory), and the evidence kept with it."""

    labels: list[str]
    roles: list[str]
    assessment: dict[str, dict[str, Any]]
    evidence: EvidenceStateRead


class ReanalysisRead(ORMModel):
    """A re-analysis batch: its target version, job, state and counts."""

    id: int
    reference_model_id: int
    requested_by_id: int | None
    job_id: int | None
    state: ReanalysisState
    n_trials: int
    n_reanalysed: int
    n_failed: int
    failures: dict[str, str]
    created_at: datetime
    finished_at: datetime | None
