"""Video sync (issue 25 item 2): the server clock the live page times, the stored offset and
its error (audited, bounded, the trial's writers only), and the force over trial time with its
events (incision start, peak, end, regime switches) that the report links to the video."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from sqlalchemy import func, select, update
from tests import tus_client as tus
from tests.conftest import login_client
from tests.media_clips import make_webm

from forceskill.analysis.force_model import ForceModelFit, regime_switches
from forceskill.services.assessment.fitting import fit_trial, trial_profiles
from forceskill.services.assessment.reference_cohort import import_reference
from forceskill.services.assessment.stored import stored_fit
from forceskill.settings import Settings
from forceskill.storage.models import AuditEntry, CohortInstructor, Incision, Trial

SYNC = "/api/v1/media/trials/{}/sync"
TIMELINE = "/api/v1/media/trials/{}/timeline"


@pytest.fixture
def settings(database_url: str, tmp_path: Path) -> Settings:
    return Settings(
        database_url=database_url,
        secret_key="test-secret-key-" + "x" * 32,
        login_attempts_per_minute=5,
        media_dir=tmp_path / "media",
    )


@pytest.fixture
def with_video(as_trainee, world, tmp_path):  # type: ignore[no-untyped-def]
    url = f"/api/v1/subjects/{world.subject.id}/consent"
    assert as_trainee.put(url, json={"video": True, "research": False}).status_code == 200
    clip = make_webm(tmp_path / "clip.webm", seconds=1.0).read_bytes()
    response = tus.upload(as_trainee, clip, trial_id=world.trial.id, filetype="video/webm")
    assert response.status_code == 204
    return as_trainee


def test_the_clock_is_the_servers_wall_clock_uncached(as_trainee):
    before = time.time()
    response = as_trainee.get("/api/v1/media/clock")
    assert response.status_code == 200
    assert before <= response.json()["server_time_s"] <= time.time()
    assert response.headers["Cache-Control"] == "no-store"


def test_the_sync_is_stored_audited_and_shown_with_the_trial(with_video, world, session):
    response = with_video.put(
        SYNC.format(world.trial.id), json={"offset_s": 2.5, "sync_error_s": 0.04}
    )
    assert response.status_code == 200, response.text
    video = with_video.get(f"/api/v1/trials/{world.trial.id}").json()["video"]
    assert (video["offset_s"], video["sync_error_s"]) == (2.5, 0.04)
    audits = select(func.count()).where(AuditEntry.action == "set_video_sync")
    assert session.scalar(audits) == 1


@pytest.mark.parametrize(
    "body",
    [
        {"offset_s": "1", "sync_error_s": None},
        {"offset_s": 1e9, "sync_error_s": None},
        {"offset_s": 1.0, "sync_error_s": -0.1},
        {"offset_s": 1.0},
    ],
)
def test_a_bad_sync_is_refused(with_video, world, session, body):
    assert with_video.put(SYNC.format(world.trial.id), json=body).status_code == 422
    assert session.scalar(select(func.count()).where(AuditEntry.action == "set_video_sync")) == 0


def test_only_the_trials_writers_set_its_sync(app, with_video, world):
    other = login_client(app, world.other_trainee.email)
    body = {"offset_s": 1.0, "sync_error_s": None}
    assert other.put(SYNC.format(world.trial.id), json=body).status_code == 404
    assert with_video.put(SYNC.format(world.other_trial.id), json=body).status_code == 404


def test_the_timeline_places_live_incisions_by_their_first_sample(as_trainee, world, session):
    rows = session.scalars(select(Incision).where(Incision.trial_id == world.trial.id)).all()
    for k, row in enumerate(rows):  # 40 samples at 30 Hz, 60 samples apart
        session.execute(update(Incision).where(Incision.id == row.id).values(first_seq=60 * k))
    session.commit()
    body = as_trainee.get(TIMELINE.format(world.trial.id)).json()
    assert (body["placed"], body["unplaced"]) == (3, 0)
    starts = [e["t_s"] for e in body["events"] if e["kind"] == "start"]
    ends = [e["t_s"] for e in body["events"] if e["kind"] == "end"]
    assert starts == pytest.approx([0.0, 2.0, 4.0])
    assert ends == pytest.approx([39 / 30, 2 + 39 / 30, 4 + 39 / 30])
    peak = next(e for e in body["events"] if e["kind"] == "peak" and e["incision"] == 2)
    assert peak["t_s"] == pytest.approx(2.0 + 6 / 30)  # force 0.2 * (k % 7): first peak k = 6
    events_trace = body["figure"]["data"][-1]
    assert events_trace["customdata"] == [e["t_s"] for e in body["events"]]
    assert body["figure"]["layout"]["xaxis"]["title"]["text"] == "trial time (s)"


def test_uploaded_profiles_have_no_place_in_time(as_trainee, world, app):
    body = as_trainee.get(TIMELINE.format(world.trial.id)).json()
    assert (body["placed"], body["unplaced"], body["events"]) == (0, 3, [])
    other = login_client(app, world.other_trainee.email)
    assert other.get(TIMELINE.format(world.trial.id)).status_code == 404


def test_a_fitted_trials_regime_switches_are_events_at_their_force_samples(
    as_instructor, world, session
):
    summary = import_reference(session, None, reference_force_n=10.0)
    session.add(CohortInstructor(cohort_id=summary.cohort_id, user_id=world.instructor.id))
    trial = session.scalars(select(Trial).where(Trial.label == "B")).one()
    fit_trial(session, trial)
    for k, row in enumerate(trial.incisions):  # placed 300 samples apart, forces in newtons
        force = [10.0 * f for f in row.force_normalised]
        session.execute(
            update(Incision).where(Incision.id == row.id).values(first_seq=300 * k, force_n=force)
        )
    session.commit()
    body = as_instructor.get(TIMELINE.format(trial.id)).json()
    assert body["fitted"] is True
    profiles, scale = trial_profiles(trial)
    fit = ForceModelFit.from_dict(stored_fit(session, trial).fit.parameters)
    expected = [
        (trial.incisions[s.incision_row].index, (300 * s.incision_row + s.sample) / 30, s.regime)
        for s in regime_switches(fit, profiles / scale)
    ]
    assert len(expected) > 12  # the reference trial's cuts switch regime
    switches = [
        (e["incision"], e["t_s"], e["regime"]) for e in body["events"] if e["kind"] == "switch"
    ]
    assert sorted(switches) == pytest.approx(sorted(expected))
    assert {r for _, _, r in switches} == {"L", "U"}
    trace = body["figure"]["data"][-1]
    assert trace["customdata"] == [e["t_s"] for e in body["events"]]
    assert sum("enters regime" in text for text in trace["text"]) == len(expected)


def test_an_unfitted_trial_has_no_regime_switches_and_says_so(as_trainee, world, session):
    rows = session.scalars(select(Incision).where(Incision.trial_id == world.trial.id)).all()
    for k, row in enumerate(rows):
        session.execute(update(Incision).where(Incision.id == row.id).values(first_seq=60 * k))
    session.commit()
    body = as_trainee.get(TIMELINE.format(world.trial.id)).json()
    assert body["fitted"] is False
    assert {e["kind"] for e in body["events"]} == {"start", "peak", "end"}
