"""Re-analysing old trials against a reference version: an explicit, audited batch (a job).

Activating a version changes only what new fits are projected on; trials fitted earlier keep
their fits on the version they were projected on until an admin runs this batch. The batch fits
every trial that has a fit on another version and none on the target, one transaction per
trial (computed outside it), keeps the earlier fits, and records how many trials it re-analysed
and how many failed (with the first reasons).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session, selectinload, sessionmaker

from forceskill.services.accounts import audit
from forceskill.services.accounts.access import Principal, missing
from forceskill.services.assessment import fitting
from forceskill.services.errors import Conflict, InvalidInput
from forceskill.services.jobs import Progress, job_handler, submit_job
from forceskill.storage.base import utcnow
from forceskill.storage.engine import transaction
from forceskill.storage.models import (
    ModelFit,
    ReanalysisState,
    ReferenceModel,
    ReferenceReanalysis,
    Trial,
    TrialFeatures,
    User,
    UserRole,
)
from forceskill.storage.models_jobs import Job, JobState

REANALYSIS_JOB = "reference.reanalyse"
MAX_FAILURES_KEPT = 20
"""Failed trials named in a batch (the count is always complete)."""
MAX_LISTED_BATCHES = 50


def pending_trial_ids(
    session: Session, reference_id: int, among: Sequence[int] | None = None
) -> list[int]:
    """Trials fitted on some other version and not yet on `reference_id`, oldest first
    (only those `among` the given ids, when given)."""
    fitted_on = select(ModelFit.trial_id).join(
        TrialFeatures, TrialFeatures.model_fit_id == ModelFit.id
    )
    elsewhere = fitted_on.where(TrialFeatures.reference_model_id != reference_id)
    here = fitted_on.where(TrialFeatures.reference_model_id == reference_id)
    stmt = select(Trial.id).where(Trial.id.in_(elsewhere), Trial.id.not_in(here))
    if among is not None:
        stmt = stmt.where(Trial.id.in_(among))
    return list(session.scalars(stmt.order_by(Trial.id)))


def _running_batch(session: Session, reference_id: int) -> int | None:
    """The batch against `reference_id` whose job is still queued or running, if any; batches
    whose job ended without finishing them (a worker killed) are marked failed."""
    batches = session.execute(
        select(ReferenceReanalysis, Job.state)
        .outerjoin(Job, Job.id == ReferenceReanalysis.job_id)
        .where(
            ReferenceReanalysis.reference_model_id == reference_id,
            ReferenceReanalysis.state == ReanalysisState.RUNNING,
        )
    )
    running = None
    for batch, job_state in batches:
        if job_state in (JobState.QUEUED, JobState.RUNNING):
            running = batch.id
        else:
            batch.state = ReanalysisState.FAILED
            batch.finished_at = utcnow()
    return running


def request_reanalysis(
    session: Session, principal: Principal, reference_id: int
) -> ReferenceReanalysis:
    """Start a batch re-analysing old trials against the active version `reference_id`.

    Refused (409, nothing changed) when that version is not the active one or a batch for it
    is still running.
    """
    principal.require_role(UserRole.ADMIN)
    target = session.get(ReferenceModel, reference_id)
    if target is None:
        raise missing("reference version", reference_id)
    if not target.is_active:
        raise Conflict(
            f"reference {target.name or target.version} is not active; activate it first"
        )
    running = _running_batch(session, target.id)
    if running is not None:
        raise Conflict(f"re-analysis batch {running} against this version is still running")
    batch = ReferenceReanalysis(
        reference_model_id=target.id,
        requested_by_id=principal.user.id,
        state=ReanalysisState.RUNNING,
        n_trials=len(pending_trial_ids(session, target.id)),
        n_reanalysed=0,
        n_failed=0,
        failures={},
    )
    session.add(batch)
    session.flush()
    job = submit_job(
        session,
        kind=REANALYSIS_JOB,
        key=f"{REANALYSIS_JOB}:{batch.id}",
        params={"batch_id": batch.id},
        principal=principal,
        max_attempts=1,
    )
    batch.job_id = job.id
    session.flush()
    audit.record(
        session, principal.user, "reanalyse", "reference_model", target.id,
        batch=batch.id, version=target.version, trials=batch.n_trials,
    )  # fmt: skip
    return batch


def _reanalyse_one(
    session_factory: sessionmaker[Session], trial_id: int, target_id: int, actor_id: int | None
) -> None:
    """Fit one trial on the target version: read, compute outside a transaction, store."""
    with session_factory() as session:
        trial = session.scalars(
            select(Trial).where(Trial.id == trial_id).options(selectinload(Trial.incisions))
        ).one()
        reference = fitting.reference_of(session.get_one(ReferenceModel, target_id))
    analysis = fitting.analyse_trial(trial, reference)
    with transaction(session_factory) as session:
        trial = session.get_one(Trial, trial_id, with_for_update=True)
        if trial_id not in pending_trial_ids(session, target_id, [trial_id]):
            return  # fitted on the target meanwhile (a trial fit job): one fit is enough
        actor = session.get(User, actor_id) if actor_id is not None else None
        fitting.store_fit(
            session, trial, session.get_one(ReferenceModel, target_id), analysis, actor
        )


@dataclass
class BatchCounts:
    """What a running batch has done: trials re-analysed, failed, and the first reasons."""

    done: int = 0
    failed: int = 0
    failures: dict[str, str] = field(default_factory=dict)

    def fail(self, label: str, reason: str) -> None:
        self.failed += 1
        if len(self.failures) < MAX_FAILURES_KEPT:
            self.failures[label] = reason


def _finish(
    session_factory: sessionmaker[Session],
    batch_id: int,
    state: ReanalysisState,
    counts: BatchCounts,
) -> None:
    """Record the batch's outcome and counts, audited, in its own transaction."""
    with transaction(session_factory) as session:
        batch = session.get_one(ReferenceReanalysis, batch_id)
        batch.state = state
        batch.n_reanalysed = counts.done
        batch.n_failed = counts.failed
        batch.failures = dict(counts.failures)
        batch.finished_at = utcnow()
        actor = session.get(User, batch.requested_by_id) if batch.requested_by_id else None
        audit.record(
            session, actor, "reanalysed", "reference_model", batch.reference_model_id,
            batch=batch.id, state=state.value, reanalysed=counts.done, failed=counts.failed,
        )  # fmt: skip


@job_handler(REANALYSIS_JOB)
def run_reanalysis(
    session_factory: sessionmaker[Session], params: dict[str, Any], progress: Progress
) -> dict[str, Any]:
    """The batch job: fit each pending trial on the target version, counting failures."""
    batch_id = int(params["batch_id"])
    with transaction(session_factory) as session:
        batch = session.get_one(ReferenceReanalysis, batch_id)
        target_id, actor_id = batch.reference_model_id, batch.requested_by_id
        trial_ids = pending_trial_ids(session, target_id)
        named = select(Trial.id, Trial.label).where(Trial.id.in_(trial_ids))
        labels = {trial_id: label for trial_id, label in session.execute(named)}
        batch.n_trials = len(trial_ids)
    counts = BatchCounts()
    try:
        for number, trial_id in enumerate(trial_ids, start=1):
            try:
                _reanalyse_one(session_factory, trial_id, target_id, actor_id)
                counts.done += 1
            except InvalidInput as exc:
                counts.fail(labels[trial_id], exc.message)
            progress(number / len(trial_ids), f"re-analysed {number} of {len(trial_ids)} trials")
    except BaseException:
        _finish(session_factory, batch_id, ReanalysisState.FAILED, counts)
        raise
    _finish(session_factory, batch_id, ReanalysisState.COMPLETE, counts)
    return {
        "batch_id": batch_id,
        "reference_id": target_id,
        "n_trials": len(trial_ids),
        "n_reanalysed": counts.done,
        "n_failed": counts.failed,
        "result_url": f"/api/v1/references/reanalyses/{batch_id}",
    }


def list_batches(session: Session, principal: Principal) -> list[ReferenceReanalysis]:
    """The newest re-analysis batches (admins)."""
    principal.require_role(UserRole.ADMIN)
    stmt = select(ReferenceReanalysis).order_by(ReferenceReanalysis.id.desc())
    return list(session.scalars(stmt.limit(MAX_LISTED_BATCHES)))


def get_batch(session: Session, principal: Principal, batch_id: int) -> ReferenceReanalysis:
    """One re-analysis batch (admins)."""
    principal.require_role(UserRole.ADMIN)
    batch = session.get(ReferenceReanalysis, batch_id)
    if batch is None:
        raise missing("re-analysis batch", batch_id)
    return batch
