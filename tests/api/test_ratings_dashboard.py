"""Ratings in the dashboard over REST (issue 12 item 6): an admin links an instructor to an
expert, the instructor rates visible trials as that expert on its scale, edits are audited with
old and new values, refusals change nothing, and agreement (ICC) follows the ratings at once."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sqlalchemy import func, select

from forceskill import reference_data
from forceskill.analysis.experts import intraclass_correlations
from forceskill.services.assessment.fitting import fit_unfitted
from forceskill.services.assessment.ratings import on_analysis_scale
from forceskill.services.assessment.reference_cohort import import_reference
from forceskill.storage.models import AuditEntry, CohortInstructor, Expert, Rating, Trial

EXPERTS = reference_data.EXPERTS


@pytest.fixture
def reference(session, world):  # type: ignore[no-untyped-def]
    """The shipped cohort, fitted (the cohort analytics read stored fits), taught by the
    world's instructor; trials by label, experts by code, and the cohort id."""
    summary = import_reference(session, None, reference_force_n=10.0)
    session.add(CohortInstructor(cohort_id=summary.cohort_id, user_id=world.instructor.id))
    fit_unfitted(session)
    session.commit()
    return {
        "trials": {t.label: t for t in session.scalars(select(Trial))},
        "experts": {e.code: e for e in session.scalars(select(Expert))},
        "cohort_id": summary.cohort_id,
    }


@pytest.fixture
def linked_to_a(as_admin, world, reference):  # type: ignore[no-untyped-def]
    """The world's instructor rates as expert A."""
    expert = reference["experts"]["A"]
    response = as_admin.put(
        f"/api/v1/experts/{expert.id}/link", json={"user_id": world.instructor.id}
    )
    assert response.status_code == 200, response.text
    return expert


def _table(changes: dict[tuple[str, str], float] | None = None, drop=frozenset()):  # type: ignore[no-untyped-def]
    """Table A.1 from the shipped CSV (not the database): trials every expert rated, with
    `changes` applied and the (expert, subject) pairs in `drop` left out."""
    changes = changes or {}
    rows = []
    for trial in reference_data.load_trials():
        scores = {e: changes.get((e, trial.label), trial.scores[e]) for e in EXPERTS}
        scores = {e: s for e, s in scores.items() if (e, trial.subject) not in drop}
        if all(scores.get(e) is not None for e in EXPERTS):
            rows.append([scores[e] for e in EXPERTS])
    return np.array(rows, dtype=float)


def _icc2(body: dict) -> float:  # type: ignore[type-arg]
    return next(f["icc"] for f in body["agreement"]["icc"] if f["form"] == "ICC2")


def _audit(session, entity_id: int) -> list[AuditEntry]:  # type: ignore[no-untyped-def]
    session.expire_all()
    return list(
        session.scalars(
            select(AuditEntry)
            .where(AuditEntry.entity == "rating", AuditEntry.entity_id == entity_id)
            .order_by(AuditEntry.id)
        )
    )


def test_an_admin_links_an_instructor_who_then_rates_as_that_expert(
    as_admin, as_instructor, world, reference, linked_to_a, session
):
    links = as_admin.get("/api/v1/expert-links").json()
    assert [(k["expert_code"], k["user_email"]) for k in links] == [("A", world.instructor.email)]
    g = reference["trials"]["G"]
    mine = as_instructor.get(f"/api/v1/trials/{g.id}/my-rating").json()
    assert mine["expert"]["code"] == "A" and mine["expert"]["scale_max"] == 3
    assert mine["rating"]["score"] == 3 and mine["native_score"] == 3  # Table A.1: A rated G 3

    changed = as_instructor.put(
        f"/api/v1/trials/{g.id}/my-rating", json={"score": 0, "comment": "Digging, not cutting."}
    )
    assert changed.status_code == 200, changed.text  # an edit of the imported rating
    assert changed.json()["rating"]["score"] == 0
    (entry,) = [e for e in _audit(session, changed.json()["rating"]["id"]) if e.action == "update"]
    assert entry.user_id == world.instructor.id
    shipped = next(
        c.comment for c in reference_data.load_comments() if (c.expert, c.trial) == ("A", "G")
    )
    assert entry.details["old"] == {"score": 3.0, "raw_score": None, "comment": shipped}
    assert entry.details["new"] == {"score": 0.0, "raw_score": None,
                                    "comment": "Digging, not cutting."}  # fmt: skip


def test_a_first_rating_is_created_then_edited_with_old_and_new_in_the_audit(
    as_instructor, reference, linked_to_a, session
):
    t = reference["trials"]["T"]  # the unlabelled trial nobody rated
    first = as_instructor.put(f"/api/v1/trials/{t.id}/my-rating", json={"score": 2})
    assert first.status_code == 201, first.text
    second = as_instructor.put(
        f"/api/v1/trials/{t.id}/my-rating", json={"score": 1, "comment": "second look"}
    )
    assert second.status_code == 200
    rating_id = first.json()["rating"]["id"]
    assert second.json()["rating"]["id"] == rating_id  # one rating per (expert, trial)
    create, update = _audit(session, rating_id)
    assert (create.action, create.details["new"]["score"]) == ("create", 2.0)
    assert update.action == "update"
    assert update.details["old"] == {"score": 2.0, "raw_score": None, "comment": ""}
    assert update.details["new"] == {"score": 1.0, "raw_score": None, "comment": "second look"}


def test_expert_b_rates_on_the_raw_0_to_5_scale(as_admin, as_instructor, world, reference):
    b = reference["experts"]["B"]
    assert b.scale_max == 5
    assert as_admin.put(
        f"/api/v1/experts/{b.id}/link", json={"user_id": world.instructor.id}
    ).status_code == 200  # fmt: skip
    t = reference["trials"]["T"]
    rated = as_instructor.put(f"/api/v1/trials/{t.id}/my-rating", json={"score": 4})
    assert rated.status_code == 201, rated.text
    body = rated.json()
    assert body["native_score"] == 4
    assert (body["rating"]["raw_score"], body["rating"]["raw_scale_max"]) == (4, 5)
    assert body["rating"]["score"] == on_analysis_scale(4, 5) == 2.4  # 4 * 3/5, unrounded
    assert as_instructor.put(
        f"/api/v1/trials/{t.id}/my-rating", json={"score": 6}
    ).status_code == 422  # fmt: skip
    a1 = as_instructor.get(f"/api/v1/trials/{reference['trials']['A1'].id}/my-rating").json()
    assert a1["rating"]["score"] == 1 and a1["native_score"] is None  # no raw score published


def test_the_0_to_3_value_of_a_score_is_its_proportion_unrounded():
    pairs = {(t.expert_b_raw, t.scores["B"]) for t in reference_data.load_trials()
             if t.expert_b_raw is not None}  # fmt: skip
    assert pairs == {(2, 1), (3, 2)}  # the thesis rounded; the shipped cohort keeps its points
    assert [on_analysis_scale(r, 5) for r in range(6)] == [0, 0.6, 1.2, 1.8, 2.4, 3]
    assert [on_analysis_scale(r, 3) for r in range(4)] == [0, 1, 2, 3]


REFUSED = [
    ("above the scale", b'{"score": 4}'),
    ("below the scale", b'{"score": -1}'),
    ("not a whole point", b'{"score": 1.5}'),
    ("NaN", b'{"score": NaN}'),
    ("infinite", b'{"score": Infinity}'),
    ("huge", b'{"score": 1e308}'),
    ("not a number", b'{"score": "three"}'),
    ("missing score", b'{"comment": "no score"}'),
    ("comment over the bound", b'{"score": 1, "comment": "' + b"x" * 10_001 + b'"}'),
    ("unknown field", b'{"score": 1, "scale_max": 10}'),
]  # fmt: skip


@pytest.mark.parametrize(("name", "body"), REFUSED, ids=[r[0] for r in REFUSED])
def test_refused_ratings_leave_everything_unchanged(
    name, body, as_instructor, reference, linked_to_a, session
):
    g = reference["trials"]["G"]

    def state():  # type: ignore[no-untyped-def]
        session.expire_all()
        ratings = session.execute(
            select(Rating.expert_id, Rating.score, Rating.comment).where(Rating.trial_id == g.id)
        ).all()
        return sorted(ratings), session.scalar(select(func.count()).select_from(AuditEntry))

    before = state()
    response = as_instructor.put(
        f"/api/v1/trials/{g.id}/my-rating",
        content=body,
        headers={"Content-Type": "application/json"},
    )
    assert response.status_code == 422, response.text
    error = response.json()["error"]
    assert error["code"] and error["message"]
    assert state() == before


def test_who_may_rate_what(as_admin, as_instructor, as_trainee, world, reference, session):
    a, b = reference["experts"]["A"], reference["experts"]["B"]
    g = reference["trials"]["G"]
    unlinked = as_instructor.put(f"/api/v1/trials/{g.id}/my-rating", json={"score": 1})
    assert unlinked.status_code == 403
    assert "not linked to an expert" in unlinked.json()["error"]["message"]
    assert as_instructor.get(f"/api/v1/trials/{g.id}/my-rating").json() == {
        "expert": None, "rating": None, "native_score": None,
    }  # fmt: skip
    # only admins link, only instructor or admin accounts, one expert per account
    assert as_instructor.put(
        f"/api/v1/experts/{a.id}/link", json={"user_id": world.instructor.id}
    ).status_code == 403  # fmt: skip
    trainee = as_admin.put(f"/api/v1/experts/{a.id}/link", json={"user_id": world.trainee.id})
    assert trainee.status_code == 422
    assert as_admin.put(
        f"/api/v1/experts/{a.id}/link", json={"user_id": world.instructor.id}
    ).status_code == 200  # fmt: skip
    twice = as_admin.put(f"/api/v1/experts/{b.id}/link", json={"user_id": world.instructor.id})
    assert twice.status_code == 409
    # trainees never rate; instructors only visible trials, only as their expert
    assert as_trainee.put(
        f"/api/v1/trials/{world.trial.id}/my-rating", json={"score": 1}
    ).status_code == 403  # fmt: skip
    hidden = as_instructor.put(f"/api/v1/trials/{world.other_trial.id}/my-rating",
                               json={"score": 1})  # fmt: skip
    assert hidden.status_code == 404
    assert hidden.json()["error"]["message"] == f"no trial with id {world.other_trial.id}"
    as_b = as_instructor.post(
        "/api/v1/ratings", json={"expert_id": b.id, "trial_id": world.trial.id, "score": 1}
    )
    assert as_b.status_code == 403
    b_rating = session.scalar(select(Rating).where(Rating.expert_id == b.id))
    assert as_instructor.patch(
        f"/api/v1/ratings/{b_rating.id}", json={"score": 0}
    ).status_code == 403  # fmt: skip
    assert as_instructor.put(
        f"/api/v1/trials/{g.id}/my-rating", json={"score": 1}
    ).status_code == 200  # fmt: skip
    # unlinked again: the ratings stay, rating stops
    assert as_admin.delete(f"/api/v1/experts/{a.id}/link").status_code == 204
    assert as_admin.delete(f"/api/v1/experts/{a.id}/link").status_code == 409  # nothing linked
    assert as_instructor.put(
        f"/api/v1/trials/{g.id}/my-rating", json={"score": 2}
    ).status_code == 403  # fmt: skip
    session.expire_all()
    kept = session.scalar(select(Rating).where(Rating.expert_id == a.id, Rating.trial_id == g.id))
    assert kept.score == 1
    actions = session.scalars(
        select(AuditEntry.action).where(AuditEntry.entity == "expert", AuditEntry.entity_id == a.id)
    ).all()
    assert actions == ["link", "unlink"]


def test_agreement_follows_a_rating_at_once(as_instructor, reference, linked_to_a):
    cohort = reference["cohort_id"]
    before = as_instructor.get(f"/api/v1/analytics/cohort?cohort_id={cohort}").json()
    (expected_before,) = [f.icc for f in intraclass_correlations(_table()) if f.form == "ICC2"]
    assert math.isclose(_icc2(before), expected_before)
    assert round(_icc2(before), 3) == 0.437  # Table A.1 as printed (docs/reproduction.md)

    g = reference["trials"]["G"]
    assert as_instructor.put(
        f"/api/v1/trials/{g.id}/my-rating", json={"score": 0}
    ).status_code == 200  # fmt: skip
    after = as_instructor.get(f"/api/v1/analytics/cohort?cohort_id={cohort}").json()
    changed = _table({("A", "G"): 0})
    (expected_after,) = [f.icc for f in intraclass_correlations(changed) if f.form == "ICC2"]
    assert math.isclose(_icc2(after), expected_after)
    assert _icc2(after) != _icc2(before)
    figures = as_instructor.get(f"/api/v1/figures/cohort?cohort_id={cohort}").json()
    assert math.isclose(_icc2(figures), expected_after)
    point = next(p for p in after["points"] if p["label"] == "G")
    assert point["scores"]["A"] == 0  # the score planes and correlations read it too


def test_the_thesis_fig_5_13_exclusion_is_an_option(as_instructor, reference):
    cohort = reference["cohort_id"]
    whole = as_instructor.get(f"/api/v1/analytics/cohort?cohort_id={cohort}").json()
    url = f"/api/v1/analytics/cohort?cohort_id={cohort}&exclude=thesis_fig_5_13"
    excluded = as_instructor.get(url).json()
    drop = {(e, s) for e in "AC" for s in "GI"}
    (expected,) = [f.icc for f in intraclass_correlations(_table(drop=drop)) if f.form == "ICC2"]
    print(f"ICC(2,1): {_icc2(whole):.3f} on 15 trials, {_icc2(excluded):.3f} without G and I")
    assert (whole["agreement"]["n_trials"], excluded["agreement"]["n_trials"]) == (15, 13)
    assert math.isclose(_icc2(excluded), expected) and _icc2(excluded) != _icc2(whole)
    assert excluded["agreement"]["excluded"] == sorted([e, s] for e, s in drop)
    assert whole["agreement"]["excluded"] == []
    n_rated = {e: {r["n"] for r in rows} for e, rows in excluded["correlations"].items()}
    assert n_rated == {"A": {13}, "B": {15}, "C": {13}, "D": {15}}
    g = next(p for p in excluded["points"] if p["label"] == "G")
    assert set(g["scores"]) == {"B", "D"}
    figures = as_instructor.get(
        f"/api/v1/figures/cohort?cohort_id={cohort}&exclude=thesis_fig_5_13"
    ).json()
    assert math.isclose(_icc2(figures), expected)
    unknown = as_instructor.get(f"/api/v1/analytics/cohort?cohort_id={cohort}&exclude=G")
    assert unknown.status_code == 422 and unknown.json()["error"]["message"]


def test_a_new_0_to_3_score_drops_the_raw_score_it_came_from(as_admin, reference, session):
    e, b = reference["trials"]["E"], reference["experts"]["B"]
    rating = session.scalar(select(Rating).where(Rating.trial_id == e.id, Rating.expert_id == b.id))
    assert (rating.score, rating.raw_score) == (2, 3)  # Table A.1: 2 (3)
    changed = as_admin.patch(f"/api/v1/ratings/{rating.id}", json={"score": 1})
    assert changed.status_code == 200, changed.text
    assert (changed.json()["raw_score"], changed.json()["raw_scale_max"]) == (None, None)
    (entry,) = [x for x in _audit(session, rating.id) if x.action == "update"]
    assert (entry.details["old"]["raw_score"], entry.details["new"]["raw_score"]) == (3.0, None)
    comment_only = as_admin.patch(f"/api/v1/ratings/{rating.id}", json={"comment": "noted"})
    assert comment_only.json()["score"] == 1


def test_an_export_carries_each_experts_scale_and_an_import_checks_it(as_admin, reference):
    exported = as_admin.get(f"/api/v1/cohorts/{reference['cohort_id']}/export").json()
    assert {e["code"]: e["scale_max"] for e in exported["experts"]} == {
        "A": 3, "B": 5, "C": 3, "D": 3,
    }  # fmt: skip
    exported["experts"][0]["scale_max"] = 11
    refused = as_admin.post("/api/v1/import", json=exported)
    assert refused.status_code == 422 and "scale_max" in refused.text, refused.text


@pytest.mark.parametrize(
    "extra",
    [
        {"scale_max": 10.0},  # read as 0-3 by every analysis: refused
        {"scale_min": 1.0},
        {"raw_score": 4.0},  # a raw score needs its scale
        {"raw_score": 6.0, "raw_scale_max": 5.0},
    ],
    ids=["other-scale", "other-minimum", "raw-without-scale", "raw-off-its-scale"],
)
def test_a_data_entry_rating_off_the_analysis_scale_is_refused(extra, as_admin, reference, session):
    a, g = reference["experts"]["A"], reference["trials"]["G"]
    mine = session.scalar(select(Rating).where(Rating.expert_id == a.id, Rating.trial_id == g.id))
    session.delete(mine)
    session.commit()
    before = session.scalar(select(func.count()).select_from(Rating))
    body = {"expert_id": a.id, "trial_id": g.id, "score": 2} | extra
    refused = as_admin.post("/api/v1/ratings", json=body)
    assert refused.status_code == 422, refused.text
    assert refused.json()["error"]["message"]
    session.expire_all()
    assert session.scalar(select(func.count()).select_from(Rating)) == before
    accepted = as_admin.post(
        "/api/v1/ratings", json={"expert_id": a.id, "trial_id": g.id, "score": 2}
    )
    assert accepted.status_code == 201, accepted.text
