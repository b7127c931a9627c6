"""Issue 11: an empty recording trial can be discarded, and an abandoned one keeps no attempt."""

from __future__ import annotations

import uuid

from sqlalchemy import select
from sqlalchemy.orm import Session

from forceskill.services.catalog.trials import side_of
from forceskill.storage.models import Incision, Trial
from forceskill.storage.models_ingest import IngestSource, IngestState, IngestStream


def _new_trial(client, subject_id: int) -> dict:  # type: ignore[no-untyped-def]
    response = client.post("/api/v1/trials", json={"subject_id": subject_id})
    assert response.status_code == 201, response.text
    return response.json()


def _stream(session: Session, trial_id: int, state: IngestState) -> None:
    """An ingest session row as the ingest service leaves it (e.g. failed on a silent port)."""
    session.add(
        IngestStream(
            stream_id=uuid.uuid4().hex,
            trial_id=trial_id,
            source=IngestSource.SERIAL,
            state=state,
            port="/dev/ttyS0",
            sensitivity_counts_per_n=1000.0,
            offset_counts=0.0,
            nominal_calibration=True,
        )
    )
    session.commit()


def test_the_trainee_discards_an_empty_recording_trial_and_it_is_audited(
    as_trainee, as_admin, world
):
    trial = _new_trial(as_trainee, world.subject.id)
    assert trial["attempt"] == 2
    assert as_trainee.post(f"/api/v1/trials/{trial['id']}/discard").status_code == 204
    assert as_trainee.get(f"/api/v1/trials/{trial['id']}").status_code == 404
    entries = as_admin.get("/api/v1/audit", params={"entity": "trial", "action": "discard"})
    [entry] = entries.json()["items"]
    assert entry["entity_id"] == trial["id"]
    assert entry["details"]["reason"] == "discarded"
    assert _new_trial(as_trainee, world.subject.id)["attempt"] == 2  # the number is free again


def test_an_instructor_discards_a_trial_of_their_cohort(as_trainee, as_instructor, world):
    trial = _new_trial(as_trainee, world.subject.id)
    assert as_instructor.post(f"/api/v1/trials/{trial['id']}/discard").status_code == 204


def test_a_trial_with_incisions_or_a_running_session_is_not_discarded(as_trainee, world, session):
    assert as_trainee.post(f"/api/v1/trials/{world.trial.id}/discard").status_code == 409
    recording = _new_trial(as_trainee, world.subject.id)
    _stream(session, recording["id"], IngestState.RUNNING)
    response = as_trainee.post(f"/api/v1/trials/{recording['id']}/discard")
    assert response.status_code == 409
    assert "stop it first" in response.json()["error"]["message"]
    row = session.get(Trial, recording["id"])
    assert row is not None
    row.incisions.append(
        Incision(
            index=1,
            excision_number=1,
            side=side_of(1),
            sample_rate_hz=30.0,
            force_n=[0.0, 1.0],
            force_normalised=[0.0, 0.1],
        )
    )
    session.query(IngestStream).filter_by(trial_id=row.id).update({"state": IngestState.STOPPED})
    session.commit()
    response = as_trainee.post(f"/api/v1/trials/{recording['id']}/discard")
    assert response.status_code == 409
    assert "incisions" in response.json()["error"]["message"]


def test_another_trainee_cannot_discard_my_trial(app, as_trainee, world):
    from tests.conftest import login_client

    trial = _new_trial(as_trainee, world.subject.id)
    other = login_client(app, world.other_trainee.email)
    assert other.post(f"/api/v1/trials/{trial['id']}/discard").status_code == 404
    assert as_trainee.get(f"/api/v1/trials/{trial['id']}").status_code == 200


def test_an_abandoned_trial_does_not_consume_an_attempt_number(
    as_trainee, as_admin, world, session
):
    silent = _new_trial(as_trainee, world.subject.id)
    assert silent["attempt"] == 2
    _stream(session, silent["id"], IngestState.FAILED)  # the watchdog stopped a silent port
    again = _new_trial(as_trainee, world.subject.id)
    assert again["attempt"] == 2
    entries = as_admin.get("/api/v1/audit", params={"entity": "trial", "action": "discard"})
    [entry] = entries.json()["items"]
    assert (entry["entity_id"], entry["details"]["reason"]) == (silent["id"], "abandoned")
    # A recording trial that never had a session (waiting for an upload) keeps its number.
    assert _new_trial(as_trainee, world.subject.id)["attempt"] == 3
    session.expire_all()
    attempts = session.scalars(select(Trial.attempt).where(Trial.subject_id == world.subject.id))
    assert sorted(attempts) == [1, 2, 3]
