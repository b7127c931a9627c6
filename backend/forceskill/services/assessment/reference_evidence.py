"""The evidence kept with each reference version, computed by a job when the version is stored.

The job runs :func:`forceskill.analysis.evidence.assess` on the version's own trials (the
pre-specified predictor on leave-subject-out folds, :data:`PERMUTATIONS` seeded shuffles of the
whole procedure, Holm across the targets, CV+ intervals beside the constant's) and the raters'
yardstick, and stores the result in ``reference_model.evidence`` with how it was obtained. It
reads in one transaction, computes outside any, and writes in another; a version whose evidence
is stored keeps it (the same inputs, settings and seed give the same numbers). Until then
:func:`evidence_state` says it is being computed, and pages headline no predicted score.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from forceskill import __version__
from forceskill.analysis import evidence, pipeline
from forceskill.services.accounts import audit
from forceskill.services.accounts.access import Principal
from forceskill.services.errors import InvalidInput
from forceskill.services.jobs import Progress, job_handler, submit_job
from forceskill.storage.base import utcnow
from forceskill.storage.engine import read_transaction, transaction
from forceskill.storage.models import ReferenceModel, UserRole
from forceskill.storage.models_jobs import Job, JobState

EVIDENCE_JOB = "reference.evidence"
PERMUTATIONS = evidence.DEFAULT_PERMUTATIONS
"""Shuffles of the scores per version (10,000: about 1 s for the shipped cohort's 18 trials)."""
SEED = evidence.DEFAULT_SEED
UNIT = evidence.DEFAULT_UNIT
"""Leave-subject-out: every trial of a subject is held out together."""

READY, COMPUTING, FAILED, NOT_REQUESTED = "ready", "computing", "failed", "not_requested"


def evidence_key(row: ReferenceModel) -> str:
    """The evidence job's idempotency key: one per version, unit, shuffles and seed."""
    return f"{EVIDENCE_JOB}:{row.id}:{row.version}:{UNIT}:{PERMUTATIONS}:{SEED}"


def request_evidence(session: Session, row: ReferenceModel, principal: Principal | None) -> Job:
    """The job computing `row`'s evidence (the existing one when already asked; a failed one
    is queued again). Called when a version is stored and when one is activated without it."""
    params = {"reference_id": row.id, "unit": UNIT, "permutations": PERMUTATIONS, "seed": SEED}
    return submit_job(
        session,
        kind=EVIDENCE_JOB,
        key=evidence_key(row),
        params=params,
        principal=principal,
        retry=True,
    )


def recompute(session: Session, principal: Principal, row: ReferenceModel) -> Job:
    """An admin's request for a version's evidence (versions stored before it was kept)."""
    principal.require_role(UserRole.ADMIN)
    job = request_evidence(session, row, principal)
    audit.record(session, principal.user, "request", "reference_evidence", row.id, job=job.id)
    return job


def evidence_state(session: Session, row: ReferenceModel) -> dict[str, Any]:
    """Whether a version's evidence is ``ready`` (with it), ``computing``, ``failed`` (why) or
    ``not_requested`` (a version stored before evidence was kept); only reads."""
    if row.evidence is not None:
        return {"state": READY, "message": None, "job_id": None, "evidence": row.evidence}
    job = session.scalar(select(Job).where(Job.key == evidence_key(row)))
    if job is None:
        message = "this version's evidence has not been computed: an admin can compute it"
        return {"state": NOT_REQUESTED, "message": message, "job_id": None, "evidence": None}
    if job.state is JobState.FAILED:
        message = f"this version's evidence could not be computed: {job.error}"
        return {"state": FAILED, "message": message, "job_id": job.id, "evidence": None}
    message = f"the evidence of this version is being computed ({100 * job.progress:.0f} %)"
    return {"state": COMPUTING, "message": message, "job_id": job.id, "evidence": None}


def evidence_states(session: Session, rows: list[ReferenceModel]) -> dict[int, str]:
    """Each version's evidence state (as :func:`evidence_state` names it) in two queries,
    without loading any stored evidence: what a list of versions shows."""
    ids = [r.id for r in rows]
    ready = set(
        session.scalars(
            select(ReferenceModel.id).where(
                ReferenceModel.id.in_(ids), ReferenceModel.evidence.is_not(None)
            )
        )
    )
    keys = {evidence_key(r): r.id for r in rows if r.id not in ready}
    found = session.execute(select(Job.key, Job.state).where(Job.key.in_(list(keys))))
    jobs = {key: state for key, state in found}
    states = {i: READY for i in ready}
    for key, ident in keys.items():
        job = jobs.get(key)
        states[ident] = (
            NOT_REQUESTED if job is None else FAILED if job is JobState.FAILED else COMPUTING
        )
    return states


def without_trials(state: dict[str, Any]) -> dict[str, Any]:
    """An evidence state without its per-trial part (each reference trial's fold and held-out
    answers): what any reader of the active reference may see; admins read it whole."""
    stored = state["evidence"]
    if stored is None:
        return state
    return state | {"evidence": {k: v for k, v in stored.items() if k != "trials"}}


def compute(model: pipeline.ReferenceModel, progress: Progress) -> dict[str, Any]:
    """The evidence of a reference model as stored: the targets' verdicts, each trial's held-out
    answers, the settings and the yardstick (pure computation, no database)."""
    try:
        found = evidence.assess(
            model.labels,
            np.array(model.parameters),
            model.scores,
            model.subjects,
            unit=UNIT,
            permutations=PERMUTATIONS,
            seed=SEED,
            progress=lambda done, total: progress(
                0.05 + 0.85 * done / total, f"refitting the axes without each fold ({done}/{total})"
            ),
        )
    except evidence.EvidenceError as exc:
        raise InvalidInput(str(exc)) from None
    return found.to_dict() | {
        "yardstick": evidence.yardstick(model.scores),
        "code_version": __version__,
        "computed_at": utcnow().isoformat(),
    }


@job_handler(EVIDENCE_JOB)
def run_evidence(
    session_factory: sessionmaker[Session], params: dict[str, Any], progress: Progress
) -> dict[str, Any]:
    """The evidence job: read the version, compute outside any transaction, store once."""
    reference_id = int(params["reference_id"])
    with read_transaction(session_factory) as session:
        row = session.get_one(ReferenceModel, reference_id)
        done, data = row.evidence is not None, row.data
    result = {"reference_id": reference_id, "result_url": f"/api/v1/references/{reference_id}"}
    if done:
        return result
    progress(0.0, "leave-subject-out folds")
    record = compute(pipeline.ReferenceModel.from_dict(data), progress)
    progress(0.95, "storing the evidence")
    with transaction(session_factory) as session:
        row = session.get_one(ReferenceModel, reference_id, with_for_update=True)
        if row.evidence is None:
            row.evidence = record
            reliable = [t for t, r in record["targets"].items() if r["reliable"]]
            audit.record(
                session, None, "evidence", "reference_model", row.id,
                version=row.version, unit=record["unit"], permutations=record["permutations"],
                reliable=reliable,
            )  # fmt: skip
    return result


def evidence_summary(session: Session, row: ReferenceModel) -> dict[str, Any]:
    """What the cohort page shows of a version's evidence: per target the model's held-out
    error beside the constant's and the raters' (the yardstick), the Holm-corrected p and the
    verdict, and how it was obtained; only the state and message while there is none."""
    state = evidence_state(session, row)
    stored = state["evidence"]
    summary = {"state": state["state"], "message": state["message"], "reference_name": row.name}
    if stored is None:
        return summary | {"targets": {}, "yardstick": None}
    keys = ("held_out_mae", "baseline_mae", "permutation_p", "permutation_p_holm", "reliable")
    targets = {
        target: {k: record[k] for k in keys}
        | {
            "statement": record["statement"],
            "n_rated": record["n_rated"],
            "mean_width": record["interval"]["mean_width"],
            "constant_mean_width": record["interval"]["constant_mean_width"],
            "interval_method": record["interval"]["method"],
            "level": record["interval"]["level"],
        }
        for target, record in stored["targets"].items()
    }
    settings = {k: stored[k] for k in ("unit", "folds", "prespecified", "permutations", "alpha")}
    return summary | settings | {"targets": targets, "yardstick": stored["yardstick"]}
