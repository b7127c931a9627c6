"""Site reference versions: build one from chosen cohorts (a job), keep all, activate one.

A site's reference is learnt from its cohorts' rated trials and its surgeons' trials, exactly as
the shipped one is learnt from the published cohort (:func:`pipeline.build_reference`), so the
shipped cohort built this way gives the shipped numbers. A version is identified by the hash of
what it learnt from: the same trials, ratings and settings give the same version, which is
returned, never stored twice or overwritten. Activating a version is audited; fits on earlier
versions stay (see :mod:`forceskill.services.assessment.reanalysis`).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from sqlalchemy import Select, func, or_, select, update
from sqlalchemy.orm import Session, defer, selectinload, sessionmaker

from forceskill import __version__
from forceskill.analysis import pipeline
from forceskill.analysis.experts import SCORE_RANGE
from forceskill.services.accounts import audit
from forceskill.services.accounts.access import Principal, missing
from forceskill.services.assessment import fitting, reference_evidence
from forceskill.services.errors import InvalidInput
from forceskill.services.jobs import Progress, job_handler, submit_job
from forceskill.storage.engine import transaction
from forceskill.storage.models import (
    Cohort,
    Rating,
    ReferenceModel,
    Subject,
    SubjectRole,
    Trial,
    TrialStatus,
    User,
    UserRole,
)
from forceskill.storage.models_jobs import Job

BUILD_JOB = "reference.build"
MIN_RATED_TRIALS = 8
"""Rated trials a site reference needs: every outer leave-one-out fold then trains on at least
seven, two more than the inner loop's minimum (``assessment.MIN_RATED`` + 1 held out)."""
MIN_SURGEON_TRIALS = 2
"""Surgeons' trials it needs: the fewest that give the surgeons' range a width (the shipped
cohort has two, which the reports mark as indicative)."""
MAX_COHORTS = 20
MAX_BUILD_TRIALS = 500
"""Trials one build learns from at most: the nested leave-one-out refits every predictor in
each outer fold, so its cost grows with the square of the number of trials."""
MAX_LISTED = 50
"""Left-out trials named in a plan's provenance (the count is always complete)."""


@dataclass(frozen=True)
class BuildPlan:
    """What a build from chosen cohorts learns from, and what it leaves out and why."""

    cohorts: dict[int, str]
    trials: tuple[pipeline.CohortTrial, ...]
    rated: int
    surgeons: int
    include_unrated: bool
    left_out: dict[str, str] = field(default_factory=dict)
    n_left_out: int = 0

    def provenance(self) -> dict[str, Any]:
        """The JSON a stored version keeps about its making."""
        return {
            "source": "site",
            "cohorts": [{"id": i, "name": n} for i, n in sorted(self.cohorts.items())],
            "n_trials": len(self.trials),
            "n_rated": self.rated,
            "n_surgeon": self.surgeons,
            "include_unrated": self.include_unrated,
            "n_left_out": self.n_left_out,
            "left_out": dict(self.left_out),
        }

    def fingerprint(self) -> str:
        """A hash of the inputs (labels, roles, scores, profiles): the build job's key."""
        digest = hashlib.sha256()
        for trial in self.trials:
            head = [trial.label, trial.role, sorted(trial.scores.items())]
            digest.update(json.dumps(head).encode())
            digest.update(np.ascontiguousarray(trial.profiles, dtype=float).tobytes())
        return digest.hexdigest()[:32]


def _reference_scores(ratings: Sequence[Rating]) -> tuple[dict[str, float | None], list[str]]:
    """Each expert's score on the reference's 0-3 scale, as stored (2.4 stays 2.4; a whole
    point as an int, as the fingerprint always had it); other scales' ratings with a reason."""
    low, high = SCORE_RANGE
    scores: dict[str, float | None] = {}
    skipped = []
    for rating in ratings:
        if rating.score is None:
            continue
        if (rating.scale_min, rating.scale_max) != (low, high):
            skipped.append(
                f"expert {rating.expert.code}'s {rating.score:g} on "
                f"{rating.scale_min:g}-{rating.scale_max:g} is not a score on {low:g}-{high:g}"
            )
            continue
        score = rating.score
        scores[rating.expert.code] = int(score) if score.is_integer() else score
    return scores, skipped


def cohort_trial(trial: Trial, label: str, scores: dict[str, float | None]) -> pipeline.CohortTrial:
    """A stored trial as the pipeline learns from it: normalised profiles, like its fits, and
    its subject's code (the evidence's leave-subject-out unit)."""
    profiles, scale = fitting.trial_profiles(trial)
    return pipeline.CohortTrial(
        label, trial.subject.role.value, profiles / scale, scores, trial.subject.code
    )


def _candidates(ids: Sequence[int], include_unrated: bool) -> Select[tuple[Trial]]:
    """The chosen cohorts' complete trials a build may learn from (rated or a surgeon's,
    unless `include_unrated`)."""
    stmt = (
        select(Trial)
        .join(Subject)
        .where(
            Subject.cohort_id.in_(ids),
            Trial.status.in_((TrialStatus.COMPLETE, TrialStatus.FITTED)),
        )
    )
    if include_unrated:
        return stmt
    rated = Trial.ratings.any(Rating.score.is_not(None))
    return stmt.where(or_(rated, Subject.role == SubjectRole.SURGEON))


def reference_label(label: str, subject_code: str, shared: set[str]) -> str:
    """A trial's name in the reference, which keys its trials by name: its label, or
    ``subject/label`` when trials of other subjects hold the label too (unique per subject)."""
    return f"{subject_code}/{label}" if label in shared else label


def _count(session: Session, stmt: Select[tuple[Trial]]) -> int:
    return session.scalar(select(func.count()).select_from(stmt.subquery())) or 0


def plan_build(session: Session, cohort_ids: Sequence[int], include_unrated: bool) -> BuildPlan:
    """The trials a build from `cohort_ids` would learn from; refused (422) when too few.

    Included: complete trials with at least two incisions that are rated on the 0-3 scale or
    performed by a surgeon, and with `include_unrated` every other complete trial (they shape
    the feature axes but train no predictor, as the shipped cohort's unlabelled trial does).
    At most :data:`MAX_BUILD_TRIALS` candidates are loaded.
    """
    ids = sorted(set(cohort_ids))
    if not 1 <= len(ids) <= MAX_COHORTS:
        raise InvalidInput(f"choose 1 to {MAX_COHORTS} cohorts")
    cohorts = {c.id: c.name for c in session.scalars(select(Cohort).where(Cohort.id.in_(ids)))}
    absent = [i for i in ids if i not in cohorts]
    if absent:
        raise missing("cohort", absent[0])
    candidates = _candidates(ids, include_unrated)
    if (n := _count(session, candidates)) > MAX_BUILD_TRIALS:
        raise InvalidInput(
            f"the chosen cohorts give {n} trials to learn from; a build takes at most "
            f"{MAX_BUILD_TRIALS}: choose fewer cohorts"
        )
    labels = _candidates(ids, True).with_only_columns(Trial.label)
    shared = set(session.scalars(labels.group_by(Trial.label).having(func.count() > 1)))
    unrated = (
        []
        if include_unrated
        else session.execute(
            _candidates(ids, True)
            .where(Trial.id.not_in(candidates.with_only_columns(Trial.id)))
            .with_only_columns(Trial.label, Subject.code)
            .order_by(Trial.label)
        ).all()
    )
    left_out = {
        reference_label(label, code, shared): "neither rated nor a surgeon's"
        for label, code in unrated
    }
    rows = session.scalars(
        candidates.options(
            selectinload(Trial.subject),
            selectinload(Trial.incisions),
            selectinload(Trial.ratings).selectinload(Rating.expert),
        ).order_by(Trial.label)
    )
    trials, rated, surgeons = [], 0, 0
    for trial in rows:
        scores, skipped = _reference_scores(trial.ratings)
        surgeon = trial.subject.role is SubjectRole.SURGEON
        label = reference_label(trial.label, trial.subject.code, shared)
        if len(trial.incisions) < 2:
            left_out[label] = "fewer than 2 incisions"
        elif not (scores or surgeon or include_unrated):
            left_out[label] = "; ".join(skipped)
        else:
            trials.append(cohort_trial(trial, label, scores))
            rated += bool(scores)
            surgeons += surgeon
    if rated < MIN_RATED_TRIALS or surgeons < MIN_SURGEON_TRIALS:
        names = ", ".join(cohorts[i] for i in ids)
        raise InvalidInput(
            f"a reference needs at least {MIN_RATED_TRIALS} rated trials and "
            f"{MIN_SURGEON_TRIALS} surgeons' trials; {names} give {rated} rated and "
            f"{surgeons} surgeons' trials",
            details={"n_rated": rated, "n_surgeon": surgeons, "n_left_out": len(left_out)},
        )
    listed = dict(sorted(left_out.items())[:MAX_LISTED])
    return BuildPlan(
        cohorts, tuple(trials), rated, surgeons, include_unrated, listed, len(left_out)
    )


def request_build(
    session: Session,
    principal: Principal,
    *,
    name: str,
    cohort_ids: Sequence[int],
    include_unrated: bool = False,
) -> Job:
    """Check the chosen cohorts now (a refusal changes nothing) and queue the build job.

    The same inputs give the same job (idempotent on their fingerprint); a failed one is
    queued again.
    """
    principal.require_role(UserRole.ADMIN)
    plan = plan_build(session, cohort_ids, include_unrated)
    params = {
        "name": name,
        "cohort_ids": sorted(plan.cohorts),
        "include_unrated": include_unrated,
        "requested_by": principal.user.id,
    }
    key = f"{BUILD_JOB}:{plan.fingerprint()}"
    job = submit_job(
        session, kind=BUILD_JOB, key=key, params=params, principal=principal, retry=True
    )
    audit.record(
        session, principal.user, "request", "reference_model", None,
        job=job.id, cohorts=params["cohort_ids"], trials=len(plan.trials),
    )  # fmt: skip
    return job


def store_version(
    session: Session,
    model: pipeline.ReferenceModel,
    *,
    name: str,
    provenance: dict[str, Any],
    actor: User | None,
) -> tuple[ReferenceModel, bool]:
    """Store a built reference as a new, inactive version and queue its evidence job; an
    identical one is returned as is."""
    row = session.scalar(select(ReferenceModel).where(ReferenceModel.version == model.version))
    if row is not None:
        return row, False
    row = ReferenceModel(
        version=model.version,
        is_active=False,
        settings=dict(model.fit_settings),
        data=model.to_dict(),
        code_version=__version__,
        name=name,
        provenance=provenance,
        built_by_id=actor.id if actor else None,
    )
    session.add(row)
    session.flush()
    audit.record(
        session, actor, "build", "reference_model", row.id,
        version=row.version, name=name, trials=provenance.get("n_trials"),
    )  # fmt: skip
    reference_evidence.request_evidence(session, row, None)
    return row, True


def _fractions(total_steps: int, progress: Progress) -> Callable[[str], None]:
    """Turn the pipeline's step messages into job progress (fits, then folds, up to 95 %)."""
    done = [0]

    def step(message: str) -> None:
        done[0] += 1
        progress(min(0.95, 0.95 * done[0] / total_steps), message)

    return step


@job_handler(BUILD_JOB)
def run_build(
    session_factory: sessionmaker[Session], params: dict[str, Any], progress: Progress
) -> dict[str, Any]:
    """The build job: read the chosen trials, learn the reference outside any transaction,
    store it as a new version."""
    with transaction(session_factory) as session:
        plan = plan_build(session, params["cohort_ids"], bool(params["include_unrated"]))
    progress(0.0, f"fitting {len(plan.trials)} trials")
    steps = _fractions(2 * len(plan.trials), progress)
    model = pipeline.build_reference(plan.trials, progress=steps)
    with transaction(session_factory) as session:
        actor = session.get(User, params["requested_by"])
        row, created = store_version(
            session, model, name=params["name"], provenance=plan.provenance(), actor=actor
        )
        result = {"reference_id": row.id, "version": row.version, "name": row.name}
    return result | {
        "created": created,
        "result_url": f"/api/v1/references/{result['reference_id']}",
    }


def list_versions(session: Session, principal: Principal) -> list[ReferenceModel]:
    """Every stored version, newest first (admins)."""
    principal.require_role(UserRole.ADMIN)
    stmt = select(ReferenceModel).options(
        defer(ReferenceModel.data), defer(ReferenceModel.evidence)
    )
    return list(session.scalars(stmt.order_by(ReferenceModel.id.desc())))


def get_version(session: Session, principal: Principal, reference_id: int) -> ReferenceModel:
    """One stored version (admins)."""
    principal.require_role(UserRole.ADMIN)
    row = session.get(ReferenceModel, reference_id)
    if row is None:
        raise missing("reference version", reference_id)
    return row


def activate_version(session: Session, principal: Principal, reference_id: int) -> ReferenceModel:
    """Make a stored version the one new fits are projected on (audited; old fits stay); one
    without its evidence gets it queued."""
    row = get_version(session, principal, reference_id)
    if row.evidence is None:
        reference_evidence.request_evidence(session, row, principal)
    if row.is_active:
        return row
    previous = session.scalar(select(ReferenceModel).where(ReferenceModel.is_active.is_(True)))
    session.execute(update(ReferenceModel).values(is_active=False))
    row.is_active = True
    session.flush()
    audit.record(
        session, principal.user, "activate", "reference_model", row.id,
        version=row.version, previous=previous.version if previous else None,
    )  # fmt: skip
    return row


def describe(row: ReferenceModel) -> dict[str, Any]:
    """A version's trials and roles and, per expert and the consensus, its headline
    predictor with its nested leave-one-out error beside the constant baseline's."""
    model = fitting.reference_of(row)
    return {
        "labels": list(model.labels),
        "roles": list(model.roles),
        "assessment": model.assessment.report()["experts"],
    }
