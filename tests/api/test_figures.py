"""The report figure endpoints on the reference cohort: data in every figure, units on every
axis, and who may see what."""

from __future__ import annotations

from datetime import date

import pytest
from sqlalchemy import select

from forceskill import reference_data
from forceskill.services.assessment import fitting, reference_evidence
from forceskill.services.assessment.fitting import fit_unfitted
from forceskill.services.assessment.reference_cohort import import_reference
from forceskill.services.jobs.registry import handler_for
from forceskill.storage.models import CohortInstructor, Trial
from forceskill.storage.models_jobs import Job


@pytest.fixture
def reference(session, session_factory, world):  # type: ignore[no-untyped-def]
    """The shipped cohort fitted, its reference's evidence computed (as its job would)."""
    summary = import_reference(session, None, reference_force_n=10.0)
    session.add(CohortInstructor(cohort_id=summary.cohort_id, user_id=world.instructor.id))
    fit_unfitted(session)  # GETs read stored fits, they never fit
    session.commit()
    row = fitting.active_reference(session)
    job = session.scalars(select(Job).where(Job.key == reference_evidence.evidence_key(row))).one()
    handler_for(job.kind)(session_factory, dict(job.params), lambda f, m: None)
    session.expire_all()
    return {t.label: t for t in session.scalars(select(Trial))}


@pytest.fixture
def active_reference(session, world):  # type: ignore[no-untyped-def]
    """The shipped reference, active (reports read it; only a write path builds it)."""
    fitting.build_reference_model(session, None)
    session.commit()


def _points(figure: dict) -> int:
    """Plotted values that are not null (x of scatters and histograms, box quartiles, cells)."""
    values = [t.get("x") or t.get("q1") or t.get("z") or [] for t in figure["data"]]
    return sum(1 for trace in values for v in trace if v is not None)


def _trial_labels(figure: dict) -> set[str]:
    return {label for t in figure["data"] if t.get("meta") == "trials" for label in t["customdata"]}


def _axis_titles(figure: dict) -> list[str]:
    layout = figure["layout"]
    return [
        layout[key]["title"]["text"]
        for key in layout
        if key.startswith(("xaxis", "yaxis")) and layout[key].get("title", {}).get("text")
    ]


def test_reference_trial_report_has_every_figure_but_newtons(as_instructor, reference):
    response = as_instructor.get(f"/api/v1/figures/trials/{reference['B'].id}")
    assert response.status_code == 200, response.text
    body = response.json()
    assert body["calibrated"] is False and body["unit"] == "normalised"
    expected = {
        "force_normalised",
        "virtual_motion",
        "model",
        "synthetic",
        "features",
        "predictions",
    }
    assert set(body["figures"]) == expected
    for name, figure in body["figures"].items():
        assert _points(figure) > 0, name
        assert _axis_titles(figure), name
    assert "% of the time" in body["reading"][0]
    assert {m["unit"] for m in body["metrics"]} >= {"F_ref", "F_ref/s", "1"}


def test_calibrated_trial_report_shows_newtons(as_trainee, world, session, active_reference):
    profiles = [[10.0 * f for f in p] for p in reference_data.load_trials()[1].profiles]
    trial = as_trainee.post("/api/v1/trials", json={"subject_id": world.subject.id}).json()
    upload = as_trainee.put(
        f"/api/v1/trials/{trial['id']}/incisions",
        json={"unit": "newton", "sample_rate_hz": 30.0, "profiles": profiles},
    )
    assert upload.status_code == 200, upload.text
    unfitted = as_trainee.get(f"/api/v1/figures/trials/{trial['id']}")
    assert unfitted.status_code == 409, unfitted.text  # a GET reads stored fits, never fits
    assert unfitted.json()["error"]["code"] == "fit_needed"
    fitting.fit_trial(session, session.get_one(Trial, trial["id"]))
    session.commit()
    body = as_trainee.get(f"/api/v1/figures/trials/{trial['id']}").json()
    assert body["calibrated"] is True
    newtons = body["figures"]["force_newton"]
    assert newtons["layout"]["yaxis"]["title"]["text"] == "force (N)"
    assert _points(newtons) > 0
    synthetic = body["figures"]["synthetic"]
    assert synthetic["layout"]["yaxis"]["title"]["text"] == "force (N)"
    assert " N)" in body["reading"][0]
    assert {m["unit"] for m in body["metrics"]} >= {"N", "N/s", "N s"}


def test_trainee_cannot_get_another_subjects_figures(as_trainee, world):
    trial = as_trainee.get(f"/api/v1/figures/trials/{world.other_trial.id}")
    assert trial.status_code == 404
    subject = as_trainee.get(f"/api/v1/figures/subjects/{world.other_subject.id}")
    assert subject.status_code == 404
    assert "S02" not in subject.json()["error"]["message"]


def test_missing_trial_is_404(as_instructor, world):
    assert as_instructor.get("/api/v1/figures/trials/999999").status_code == 404


def test_subject_report_follows_the_trials(as_instructor, reference):
    subject_id = reference["A1"].subject_id
    response = as_instructor.get(f"/api/v1/figures/subjects/{subject_id}")
    assert response.status_code == 200, response.text
    body = response.json()
    assert [t["label"] for t in body["trials"]] == ["A1", "A2"]
    curve = body["figures"]["feature_curve"]
    assert _trial_labels(curve) == {"A1", "A2"}
    assert len([t for t in curve["data"] if t.get("meta") == "trials"]) == 6
    assert set(body["figures"]) == {
        "feature_curve",
        "score_curve",
        "first_latest_profiles",
        "first_latest_features",
    }
    abruptness = body["feature_benchmarks"]["abruptness"]
    assert abruptness["low"] < abruptness["high"] and abruptness["n"] == 2
    for figure in body["figures"].values():
        assert _axis_titles(figure)


def test_every_page_states_one_surgeons_range_for_the_same_trial(as_instructor, reference):
    """Issue 22 (4): D2's abruptness (0.48) lies beyond both surgeon trials (-2.16, -0.68), yet
    the subject page counted it inside their mean +- 2 SD. One function now makes the range
    every page's data carries: trial report (table, figure, reading), subject page
    (proficiency, curves) and the reference itself agree on low, high, n and definition."""
    trial = reference["D2"]
    report = as_instructor.get(f"/api/v1/figures/trials/{trial.id}").json()
    subject = as_instructor.get(f"/api/v1/figures/subjects/{trial.subject_id}").json()
    expected = {
        name: span.to_dict() for name, span in fitting.shipped_reference().surgeon_ranges().items()
    }
    assert report["surgeon_ranges"] == expected
    assert subject["feature_benchmarks"] == expected
    at = [t["label"] for t in subject["trials"]].index("D2")
    bars = {
        t["y"][0].lower(): t["x"]
        for t in report["figures"]["features"]["data"]
        if t["name"].startswith("surgeons' range")
    }
    bands = [(s["y0"], s["y1"]) for s in subject["figures"]["feature_curve"]["layout"]["shapes"]]
    for position in report["positions"]:
        name, span = position["name"], expected[position["name"]]
        stated = (position["surgeon_min"], position["surgeon_max"], position["n_surgeon_trials"])
        assert stated == (span["low"], span["high"], span["n"])
        assert bars[name] == [span["low"], span["high"]]
        assert (span["low"], span["high"]) in bands
        level = subject["proficiency"][name]
        assert level["range"] == span
        assert level["inside"][at] is position["within_surgeon_range"], name
        # two surgeons set no standard: no verdict, only the range described
        assert level["standard_set"] is False and level["proficient"] is False, name
        assert level["sentence"].startswith(f"Proficiency on {name.capitalize()} cannot be judged")
    # proficiency by score is the cohort's criterion (progression), not this list
    assert set(subject["proficiency"]) == set(expected)
    abruptness = next(p for p in report["positions"] if p["name"] == "abruptness")
    assert abruptness["toward_surgeons"] is False and abruptness["within_surgeon_range"] is False
    assert expected["abruptness"]["n"] == 2 and "thin yardstick" in expected["abruptness"]["caveat"]
    assert expected["abruptness"]["statement"].startswith(
        "Surgeons' range: the lowest to the highest value of the 2 surgeon trials in the reference."
    )


def test_the_consensus_is_the_headline_only_where_the_evidence_holds(as_instructor, reference):
    """Issue 23 (2): the consensus (Holm-corrected p below 0.05 on the shipped reference) heads
    the predictions with its CV+ interval beside the average's; expert A, whose p is not, gets
    the plain-words sentence with its p and no number anywhere on the report."""
    a1 = as_instructor.get(f"/api/v1/figures/trials/{reference['A1'].id}").json()
    consensus = a1["predictions"]["targets"]["consensus"]
    headline = a1["prediction_headline"]
    assert headline["shown"] is True and consensus["reliable"] and consensus["held_out"]
    assert (headline["score"], headline["low"], headline["high"]) == (
        consensus["score"],
        consensus["low"],
        consensus["high"],
    )
    assert f"CV+ interval {consensus['low']:.1f} to {consensus['high']:.1f}" in headline["sentence"]
    assert f"always guessing the average: {consensus['constant_low']:.1f}" in headline["sentence"]
    assert f"p = {consensus['permutation_p_holm']:.3f} after Holm's correction" in headline["basis"]
    expert_a = a1["predictions"]["targets"]["A"]
    assert expert_a["reliable"] is False and expert_a["score"] is None
    assert (
        "Force does not predict expert A's scores better than their average yet (p = "
        f"{expert_a['permutation_p_holm']:.3f}"
    ) in a1["expert_answers_note"]
    figure = a1["figures"]["predictions"]
    drawn = {text for trace in figure["data"] for text in (c[0] for c in trace["customdata"])}
    assert drawn == {"consensus"}


def test_subject_without_analysable_trials_says_why(as_trainee, world, active_reference):
    as_trainee.post("/api/v1/trials", json={"subject_id": world.subject.id})
    body = as_trainee.get(f"/api/v1/figures/subjects/{world.subject.id}").json()
    assert body["trials"] == [] and body["figures"] == {}
    assert len(body["skipped"]) == 2
    assert "analysis window" in body["skipped"][0]
    assert "no incisions" in body["skipped"][1]


DATED = ("A1", "B", "C1", "D1", "E", "F", "SA")


def test_cohort_figures_cover_the_chosen_trials(as_instructor, session, reference):
    for label in DATED:
        reference[label].performed_on = date(2021, 5, 4)
    session.commit()
    cohort_id = reference["A1"].subject.cohort_id
    response = as_instructor.get(
        f"/api/v1/figures/cohort?cohort_id={cohort_id}&date_from=2021-05-01&date_to=2021-05-31"
    )
    assert response.status_code == 200, response.text
    body = response.json()
    assert body["n_trials"] == len(DATED)
    assert body["experts"] == ["A", "B", "C", "D"]
    figures = body["figures"]
    for name in ("velocity_plane", "pc12_plane", "pc13_plane"):
        assert _trial_labels(figures[name]) == set(DATED), name
        contours = [t for t in figures[name]["data"] if t["type"] == "contour"]
        assert [t["meta"]["expert"] for t in contours] == ["A", "B", "C", "D"]
        assert [t["visible"] for t in contours] == [True, False, False, False]
        assert any(v is not None for row in contours[0]["z"] for v in row)
    boxes = [t for t in figures["force_by_score"]["data"] if t["meta"]["expert"] == "A"]
    assert sum(t["meta"]["n_trials"] for t in boxes) == len(DATED) - 1  # surgeons are unrated
    assert body["agreement"]["n_trials"] == len(DATED) - 1
    assert "welch_p" in body["group_tests"]["A"]
    experts = figures["correlations"]["data"][0]["x"]
    assert experts == ["expert A", "expert B", "expert C", "expert D"]
    for figure in figures.values():
        assert _axis_titles(figure)


def test_cohort_view_is_for_instructors(as_trainee, world):
    response = as_trainee.get("/api/v1/figures/cohort")
    assert response.status_code == 403


def test_cohort_dates_must_be_ordered(as_instructor, world):
    response = as_instructor.get("/api/v1/figures/cohort?date_from=2026-02-01&date_to=2026-01-01")
    assert response.status_code == 422
    assert "after" in response.json()["error"]["message"]


def test_cohort_leaves_out_trials_that_cannot_be_fitted(as_admin, world, active_reference):
    body = as_admin.get(f"/api/v1/figures/cohort?cohort_id={world.cohort.id}").json()
    assert body["n_trials"] == 0 and body["figures"] == {}
    assert body["skipped"] == [
        "S01-1: trial S01-1 cannot be fitted: profiles have 40 samples but the analysis window "
        "is 120; pass a shorter window"
    ]
