"""Import of the shipped reference cohort (18 trials, 4 experts, 60 ratings); idempotent."""

from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy import select
from sqlalchemy.orm import Session

from forceskill import reference_data
from forceskill.services.accounts import audit
from forceskill.services.catalog.trials import excision_of, side_of
from forceskill.storage.models import (
    Cohort,
    Expert,
    Incision,
    Rating,
    Subject,
    SubjectRole,
    Trial,
    TrialStatus,
    User,
)

REFERENCE_COHORT = "Reference cohort (Straizys 2022)"
ROLE_OF = {"student": SubjectRole.STUDENT, "surgeon": SubjectRole.SURGEON}
RAW_SCALE_MAX = {"B": 5}
"""Experts of the shipped cohort who scored on their own scale (B: 0-5, thesis Table A.3)."""


@dataclass(frozen=True)
class ImportSummary:
    trials_added: int
    ratings_added: int
    cohort_id: int


def import_reference(
    session: Session, actor: User | None, reference_force_n: float
) -> ImportSummary:
    """Add whatever part of the reference cohort is missing; a second run adds nothing."""
    cohort = session.scalar(select(Cohort).where(Cohort.name == REFERENCE_COHORT))
    if cohort is None:
        cohort = Cohort(
            name=REFERENCE_COHORT,
            description=(
                "Published elliptical-excision cohort: 12 medical students (A-L; A, C, D twice), "
                "two surgeons (SA, SB) and one unlabelled trial (T). Forces normalised to the "
                "dataset maximum; MIT licence, straizys/elliptical-excision-force-model."
            ),
            is_reference=True,
        )
        session.add(cohort)
        session.flush()
    experts = {}
    for code in reference_data.EXPERTS:
        expert = session.scalar(select(Expert).where(Expert.code == code))
        if expert is None:
            expert = Expert(code=code, name=f"Expert {code}", scale_max=RAW_SCALE_MAX.get(code, 3))
            session.add(expert)
        experts[code] = expert
    comments = {(c.expert, c.trial): c.comment for c in reference_data.load_comments()}

    trials_added = ratings_added = 0
    for ref in reference_data.load_trials():
        subject = session.scalar(select(Subject).where(Subject.code == ref.subject))
        if subject is None:
            subject = Subject(
                code=ref.subject,
                cohort_id=cohort.id,
                role=ROLE_OF.get(ref.role, SubjectRole.OTHER),
            )
            session.add(subject)
            session.flush()
        trial = session.scalar(
            select(Trial).where(Trial.subject_id == subject.id, Trial.label == ref.label)
        )
        if trial is None:
            trial = Trial(
                label=ref.label,
                subject_id=subject.id,
                attempt=ref.attempt,
                performed_on=None,
                status=TrialStatus.COMPLETE,
                sample_rate_hz=reference_data.SAMPLE_RATE_HZ,
                reference_force_n=reference_force_n,
                calibrated=False,
                notes="Reference cohort; forces normalised to the dataset maximum.",
            )
            for index, profile in zip(ref.incision_numbers, ref.profiles, strict=True):
                trial.incisions.append(
                    Incision(
                        index=index,
                        excision_number=excision_of(index),
                        side=side_of(index),
                        sample_rate_hz=reference_data.SAMPLE_RATE_HZ,
                        force_n=None,
                        force_normalised=[float(v) for v in profile],
                    )
                )
            session.add(trial)
            session.flush()
            trials_added += 1
        rated = {r.expert_id for r in trial.ratings}
        for code, score in ref.scores.items():
            if score is None or experts[code].id in rated:
                continue
            raw = ref.expert_b_raw if code == "B" else None
            trial.ratings.append(
                Rating(
                    expert_id=experts[code].id,
                    score=float(score),
                    scale_min=0.0,
                    scale_max=3.0,
                    raw_score=float(raw) if raw is not None else None,
                    raw_scale_max=float(RAW_SCALE_MAX["B"]) if code == "B" else None,
                    comment=comments.get((code, ref.label), ""),
                )
            )
            ratings_added += 1
    session.flush()
    if trials_added or ratings_added:
        audit.record(
            session, actor, "import", "cohort", cohort.id,
            trials=trials_added, ratings=ratings_added,
        )  # fmt: skip
    return ImportSummary(
        trials_added=trials_added, ratings_added=ratings_added, cohort_id=cohort.id
    )
