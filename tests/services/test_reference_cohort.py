"""The shipped reference cohort imports completely and idempotently."""

from __future__ import annotations

from sqlalchemy import func, select
from tests import factories

from forceskill.services.assessment.reference_cohort import import_reference
from forceskill.storage.models import (
    Cohort,
    Expert,
    Incision,
    Rating,
    Subject,
    SubjectRole,
    Trial,
)


def count(session, model) -> int:  # type: ignore[no-untyped-def]
    return session.scalar(select(func.count()).select_from(model))


def test_reference_import_is_complete_and_idempotent(session):
    first = import_reference(session, None, reference_force_n=10.0)
    assert (first.trials_added, first.ratings_added) == (18, 60)
    assert count(session, Trial) == 18
    assert count(session, Incision) == 207
    assert count(session, Expert) == 4
    assert count(session, Subject) == 15
    second = import_reference(session, None, reference_force_n=10.0)
    assert (second.trials_added, second.ratings_added) == (0, 0)
    assert count(session, Rating) == 60


def test_reference_import_keeps_scores_comments_and_roles(session):
    import_reference(session, None, reference_force_n=10.0)
    f = session.scalar(select(Trial).where(Trial.label == "F"))
    assert {r.expert.code: r.score for r in f.ratings} == {"A": 0, "B": 0, "C": 0, "D": 0}
    e = session.scalar(select(Trial).where(Trial.label == "E"))
    b = next(r for r in e.ratings if r.expert.code == "B")
    assert (b.score, b.raw_score, b.raw_scale_max) == (2, 3, 5)
    a1 = session.scalar(select(Trial).where(Trial.label == "A1"))
    comment = next(r for r in a1.ratings if r.expert.code == "A").comment
    assert comment.startswith("Good even pressure")
    assert session.scalar(select(Subject).where(Subject.code == "SA")).role.value == "surgeon"
    assert session.scalar(select(Subject).where(Subject.code == "T")).role.value == "other"
    assert len(a1.incisions) == 11
    assert (
        max(max(i.force_normalised) for t in session.scalars(select(Trial)) for i in t.incisions)
        == 1.0
    )


def test_a_site_trial_labelled_like_a_reference_trial_keeps_its_identity(session):
    """Was: the import looked reference trial "F" up by label alone, so a site trial labelled
    "F" of another subject was taken for it (given its ratings, the reference trial never
    added)."""
    cohort = Cohort(name="Site cohort")
    session.add(cohort)
    session.flush()
    subject = Subject(code="S01", cohort_id=cohort.id, role=SubjectRole.STUDENT)
    session.add(subject)
    session.flush()
    site = factories.trial(session, subject, 1)
    site.label = "F"
    session.flush()
    summary = import_reference(session, None, reference_force_n=10.0)
    assert (summary.trials_added, summary.ratings_added) == (18, 60)
    assert site.ratings == [] and site.subject_id == subject.id
    reference_f = session.scalars(select(Trial).where(Trial.label == "F", Trial.id != site.id))
    assert [t.subject.code for t in reference_f] == ["F"]
