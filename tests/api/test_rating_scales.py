"""Ratings stored as given (issue 22, row 6): the demo instructor rates at once as an expert of
their own; a score on a 0-5 scale is stored with its raw score and scale and its 0-3 value in
proportion, unrounded (4 / 5 as 2.4), and every analysis, figure, export and import reads 2.4;
the shipped cohort keeps the 0-3 points Table A.1 prints."""

from __future__ import annotations

import pytest
from sqlalchemy import select
from starlette.testclient import TestClient

from forceskill import reference_data
from forceskill.services.assessment.analytics import _complete_table
from forceskill.services.assessment.fitting import fit_unfitted
from forceskill.services.assessment.ratings import on_analysis_scale
from forceskill.services.demo import DEMO_EXPERT, ensure_demo
from forceskill.storage.models import AuditEntry, Expert, ExpertLink, Rating, Trial, User

INSTRUCTOR = "instructor@forceskill.local"


@pytest.fixture
def demo(session):  # type: ignore[no-untyped-def]
    """A fresh demo site, its reference trials fitted (the cohort analytics read stored fits)."""
    setup = ensure_demo(session, reference_force_n=10.0)
    fit_unfitted(session)
    session.commit()
    return setup


def _login(app, email: str, password: str) -> TestClient:  # type: ignore[no-untyped-def]
    client = TestClient(app, raise_server_exceptions=False)
    response = client.post("/api/v1/auth/login", json={"email": email, "password": password})
    assert response.status_code == 200, response.text
    client.headers["X-CSRF-Token"] = response.json()["csrf_token"]
    return client


def _trial(session, label: str) -> Trial:  # type: ignore[no-untyped-def]
    return session.scalar(select(Trial).where(Trial.label == label))


def test_the_demo_instructor_rates_at_once_as_a_new_expert_on_0_to_5(app, demo, session):
    instructor = _login(app, INSTRUCTOR, demo.new_passwords[INSTRUCTOR])
    t = _trial(session, "T")  # the unlabelled trial nobody rated
    mine = instructor.get(f"/api/v1/trials/{t.id}/my-rating").json()
    code, name, scale_max = DEMO_EXPERT
    assert (mine["expert"]["code"], mine["expert"]["name"]) == (code, name)
    assert mine["expert"]["scale_max"] == scale_max == 5

    rated = instructor.put(f"/api/v1/trials/{t.id}/my-rating", json={"score": 4})
    assert rated.status_code == 201, rated.text
    body = rated.json()
    assert body["native_score"] == 4
    assert body["rating"]["raw_score"] == 4 and body["rating"]["raw_scale_max"] == 5
    assert body["rating"]["score"] == 2.4  # 4 * 3 / 5, not rounded to 2
    assert (body["rating"]["scale_min"], body["rating"]["scale_max"]) == (0, 3)
    session.expire_all()
    stored = session.get_one(Rating, body["rating"]["id"])
    assert (stored.raw_score, stored.raw_scale_max, stored.score) == (4.0, 5.0, 2.4)
    listed = instructor.get("/api/v1/ratings", params={"trial_id": t.id}).json()
    assert [(r["raw_score"], r["raw_scale_max"], r["score"]) for r in listed] == [(4, 5, 2.4)]


def test_the_demo_expert_is_created_and_linked_by_the_demo_admin_with_audit_rows(demo, session):
    code = DEMO_EXPERT[0]
    expert = session.scalar(select(Expert).where(Expert.code == code))
    link = session.get_one(ExpertLink, expert.id)
    admin = session.scalar(select(User).where(User.email == "admin@forceskill.local"))
    assert link.user.email == INSTRUCTOR
    actions = session.execute(
        select(AuditEntry.action, AuditEntry.user_id)
        .where(AuditEntry.entity == "expert", AuditEntry.entity_id == expert.id)
        .order_by(AuditEntry.id)
    ).all()
    assert actions == [("create", admin.id), ("link", admin.id)]
    # none of the shipped cohort's experts rates through an account: Table A.1 stays as printed
    assert session.scalars(select(ExpertLink.expert_id)).all() == [expert.id]


def test_the_demo_setup_again_keeps_the_links_an_admin_chose(app, demo, session):
    instructor = session.scalar(select(User).where(User.email == INSTRUCTOR))
    a = session.scalar(select(Expert).where(Expert.code == "A"))
    demo_expert = session.scalar(select(Expert).where(Expert.code == DEMO_EXPERT[0]))
    admin = _login(app, "admin@forceskill.local", demo.new_passwords["admin@forceskill.local"])
    assert admin.delete(f"/api/v1/experts/{demo_expert.id}/link").status_code == 204
    linked = admin.put(f"/api/v1/experts/{a.id}/link", json={"user_id": instructor.id})
    assert linked.status_code == 200, linked.text
    again = ensure_demo(session, reference_force_n=10.0)
    session.commit()
    assert again.new_passwords == {}
    session.expire_all()
    links = session.execute(select(ExpertLink.expert_id, ExpertLink.user_id)).all()
    assert links == [(a.id, instructor.id)]  # not linked back to the demo expert, nor twice


def test_the_shipped_cohort_keeps_the_points_table_a1_prints(demo, session):
    """Expert B's raw 0-5 scores are stored beside the 0-3 points the thesis printed (it
    rounded: raw 2 -> 1, raw 3 -> 2); only ratings entered here are converted in proportion."""
    b = session.scalar(select(Expert).where(Expert.code == "B"))
    stored = {
        (t.label, r.raw_score, r.score)
        for t, r in session.execute(
            select(Trial, Rating).join(Rating).where(Rating.expert_id == b.id)
        )
    }
    printed = {(t.label, t.expert_b_raw, t.scores["B"]) for t in reference_data.load_trials()
               if t.scores["B"] is not None}  # fmt: skip
    assert stored == printed
    assert {(raw, score) for _, raw, score in stored if raw is not None} == {(2, 1), (3, 2)}
    assert (on_analysis_scale(2, 5), on_analysis_scale(3, 5), on_analysis_scale(4, 5)) == (
        1.2, 1.8, 2.4,
    )  # fmt: skip


def test_a_score_between_whole_points_is_read_by_every_analysis(app, demo, session):
    """2.4 on 0-3 reaches the cohort analytics, figures, the export and its import unrounded,
    and the demo expert's one rating leaves the agreement of A-D on their 15 trials (before,
    the table of trials every expert rated shrank to that one trial: no ICC at all)."""
    admin = _login(app, "admin@forceskill.local", demo.new_passwords["admin@forceskill.local"])
    instructor = _login(app, INSTRUCTOR, demo.new_passwords[INSTRUCTOR])
    g = _trial(session, "G")
    assert instructor.put(
        f"/api/v1/trials/{g.id}/my-rating", json={"score": 4}
    ).status_code == 201  # fmt: skip
    cohort_id = g.subject.cohort_id
    analytics = instructor.get(f"/api/v1/analytics/cohort?cohort_id={cohort_id}")
    assert analytics.status_code == 200, analytics.text
    body = analytics.json()
    assert (body["agreement"]["experts"], body["agreement"]["n_trials"]) == (
        ["A", "B", "C", "D"], 15,
    )  # fmt: skip
    point = next(p for p in body["points"] if p["label"] == "G")
    assert point["scores"]["DEMO"] == 2.4
    figures = instructor.get(f"/api/v1/figures/cohort?cohort_id={cohort_id}")
    assert figures.status_code == 200, figures.text
    assert figures.json()["agreement"]["n_trials"] == 15

    exported = admin.get(f"/api/v1/cohorts/{cohort_id}/export").json()
    (g_doc,) = [t for t in exported["trials"] if t["label"] == "G"]
    (demo_rating,) = [r for r in g_doc["ratings"] if r["expert"] == "DEMO"]
    assert (demo_rating["score"], demo_rating["raw_score"], demo_rating["raw_scale_max"]) == (
        2.4, 4, 5,
    )  # fmt: skip
    exported["cohort"]["name"] = "Round trip"
    for subject in exported["subjects"]:
        subject["code"] = f"RT-{subject['code']}"
    for trial in exported["trials"]:
        trial["subject"] = f"RT-{trial['subject']}"
    imported = admin.post("/api/v1/import", json=exported)
    assert imported.status_code in (200, 201), imported.text
    session.expire_all()
    copy = session.scalar(
        select(Rating).join(Trial).join(Expert)
        .where(Trial.label == "G", Trial.id != g.id, Expert.code == "DEMO")
    )  # fmt: skip
    assert (copy.score, copy.raw_score, copy.raw_scale_max) == (2.4, 4.0, 5.0)


def test_a_data_entry_score_between_whole_points_is_kept_as_given(as_admin, world, session):
    created = as_admin.post(
        "/api/v1/ratings",
        json={"expert_id": world.expert.id, "trial_id": world.trial.id, "score": 1.75},
    )
    assert created.status_code == 201, created.text
    changed = as_admin.patch(f"/api/v1/ratings/{created.json()['id']}", json={"score": 2.25})
    assert changed.status_code == 200, changed.text
    session.expire_all()
    assert session.get_one(Rating, created.json()["id"]).score == 2.25


def test_agreement_keeps_a_new_rater_once_the_table_with_them_holds_more_ratings():
    """The complete table holding the most ratings: a rater of 2 of 6 trials is left out (3 x 6
    ratings beat 4 x 2), one of all 6 is kept (4 x 6), ties keep more raters."""
    base = [{"A": s, "B": (s + 1) % 4, "C": s % 2} for s in (0, 1, 2, 3, 1.5, 2.4)]
    few = [s | ({"N": 1.0} if i < 2 else {}) for i, s in enumerate(base)]
    every = [s | {"N": float(i % 3)} for i, s in enumerate(base)]
    assert _complete_table(few)[0] == ["A", "B", "C"] and len(_complete_table(few)[1]) == 6
    assert _complete_table(every)[0] == ["A", "B", "C", "N"]
    assert _complete_table(every)[1][5] == [2.4, base[5]["B"], base[5]["C"], 2.0]  # as stored
