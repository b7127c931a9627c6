"""Finding 16: what the caller may not see answers exactly like what does not exist (404, no
names); a visible resource the caller's role may not change is 403, also without names. Issue 21
row 6: conflicts, imports, bridge streams and account links name no row the caller may not see."""

from __future__ import annotations

import pytest
from starlette.websockets import WebSocketDisconnect
from tests import factories

from forceskill.storage.models_ingest import IngestSource, IngestState, IngestStream

MISSING = 999_999


def _same_as_missing(client, url: str, real_id: int, method: str = "get", **kwargs) -> None:  # type: ignore[no-untyped-def]
    seen = client.request(method, url.format(real_id), **kwargs)
    absent = client.request(method, url.format(MISSING), **kwargs)
    assert seen.status_code == absent.status_code == 404, (url, seen.text)
    message = seen.json()["error"]["message"]
    assert message.replace(str(real_id), "N") == absent.json()["error"]["message"].replace(
        str(MISSING), "N"
    )
    for name in ("S02", "Cohort two"):
        assert name not in message


def test_finding_16_invisible_rows_are_404_like_missing_ones(as_trainee, as_instructor, world):
    other_trial, other_subject = world.other_trial.id, world.other_subject.id
    _same_as_missing(as_trainee, "/api/v1/trials/{}", other_trial)
    _same_as_missing(as_trainee, "/api/v1/trials/{}/incisions", other_trial)
    _same_as_missing(as_trainee, "/api/v1/trials/{}/export", other_trial)
    _same_as_missing(as_trainee, "/api/v1/subjects/{}", other_subject)
    _same_as_missing(as_trainee, "/api/v1/figures/subjects/{}", other_subject)
    _same_as_missing(as_trainee, "/api/v1/cohorts/{}", world.other_cohort.id)
    _same_as_missing(as_instructor, "/api/v1/cohorts/{}", world.other_cohort.id)
    _same_as_missing(as_trainee, "/api/v1/trials/{}/discard", other_trial, method="post")
    create = as_trainee.post("/api/v1/trials", json={"subject_id": other_subject})
    assert create.status_code == 404
    assert "S02" not in create.json()["error"]["message"]
    foreign = as_instructor.post(
        "/api/v1/subjects", json={"code": "S11", "cohort_id": world.other_cohort.id}
    )
    assert foreign.status_code == 404
    assert "Cohort two" not in foreign.json()["error"]["message"]


def test_finding_16_a_visible_row_the_role_may_not_change_is_403_without_names(as_trainee, world):
    assert as_trainee.get(f"/api/v1/cohorts/{world.cohort.id}").status_code == 200
    response = as_trainee.patch(f"/api/v1/subjects/{world.subject.id}", json={"code": "S99"})
    assert response.status_code == 403
    message = response.json()["error"]["message"]
    assert "S01" not in message and "Cohort one" not in message


# -- issue 21 row 6: answers that named or counted rows the caller may not see ---------------


def _answer(response) -> tuple[int, str, str]:  # type: ignore[no-untyped-def]
    error = response.json()["error"]
    return response.status_code, error["code"], error["message"]


def _document(client, trial_id: int, **changes: object) -> dict:  # type: ignore[no-untyped-def]
    """The caller's export of one of its trials, relabelled "new-1", with `changes` applied:
    cohort (a name), subject (a code) and attempt."""
    doc = client.get(f"/api/v1/trials/{trial_id}/export").json()
    (trial,) = doc["trials"]
    code = str(changes.get("subject", trial["subject"]))
    doc["cohort"]["name"] = changes.get("cohort", doc["cohort"]["name"])
    doc["subjects"] = [{"code": code, "role": "student"}]
    doc["trials"] = [
        {**trial, "label": "new-1", "subject": code, "attempt": changes.get("attempt", 1)}
    ]
    return doc


def test_issue_21_importing_into_a_hidden_cohort_answers_like_creating_it(as_instructor, world):
    """Was 404 "no cohort with id N": the id of a cohort the instructor does not teach."""
    doc = _document(as_instructor, world.trial.id, cohort="Cohort two", subject="S50")
    imported = as_instructor.post("/api/v1/import", json=doc)
    created = as_instructor.post("/api/v1/cohorts", json={"name": "Cohort two"})
    assert _answer(imported) == _answer(created)
    assert imported.status_code == 409
    assert str(world.other_cohort.id) not in _answer(imported)[2]


def test_issue_21_a_hidden_subject_code_answers_like_any_taken_code(as_instructor, world):
    """Was "subject S02 exists in another cohort", or "subject S02 already has attempt 1"
    (the attempts of a subject the instructor may not see)."""
    taken = as_instructor.post(
        "/api/v1/subjects", json={"code": "S02", "cohort_id": world.cohort.id}
    )
    assert taken.status_code == 409
    for attempt in (1, 7):
        doc = _document(as_instructor, world.trial.id, subject="S02", attempt=attempt)
        imported = as_instructor.post("/api/v1/import", json=doc)
        assert _answer(imported) == _answer(taken), attempt
        assert "cohort" not in _answer(imported)[2]


def test_issue_21_a_trial_label_is_taken_only_within_its_subject(as_trainee, world):
    """Was 409 "a trial labelled 'S02-1' already exists" for another trainee's label (an
    existence oracle): labels are unique per subject, so only the caller's own subject's
    trials can clash."""
    hidden = as_trainee.post(
        "/api/v1/trials", json={"subject_id": world.subject.id, "label": "S02-1"}
    )
    assert hidden.status_code == 201, hidden.text
    assert hidden.json()["label"] == "S02-1"
    own = as_trainee.post("/api/v1/trials", json={"subject_id": world.subject.id, "label": "S01-1"})
    status, code, message = _answer(own)
    assert (status, code) == (409, "conflict")
    assert message == "this subject already has a trial labelled 'S01-1'"


def test_issue_21_linking_a_user_the_instructor_may_not_see_answers_as_missing(
    as_instructor, world
):
    """Was "user N is already linked to another subject" (a trainee of a hidden cohort), or
    "only a trainee account can be linked" (an account's role): user accounts are the admins'
    to see; for an instructor, any account that is not a free trainee reads as a missing one."""

    def link(code: str, user_id: int):  # type: ignore[no-untyped-def]
        body = {"code": code, "cohort_id": world.cohort.id, "user_id": user_id}
        return as_instructor.post("/api/v1/subjects", json=body)

    absent = _answer(link("S60", MISSING))
    assert absent[0] == 404
    for user in (world.other_trainee, world.admin):
        seen = _answer(link("S61", user.id))
        assert seen[:2] == absent[:2], user.email
        assert seen[2].replace(str(user.id), "N") == absent[2].replace(str(MISSING), "N")


def _running_stream(stream_id: str, trial_id: int, user_id: int) -> IngestStream:
    """A running bridge stream row (nominal calibration) of `user_id` into `trial_id`."""
    return IngestStream(
        stream_id=stream_id,
        trial_id=trial_id,
        user_id=user_id,
        source=IngestSource.BRIDGE,
        state=IngestState.RUNNING,
        sensitivity_counts_per_n=1000.0,
        offset_counts=0.0,
        nominal_calibration=True,
    )


def test_issue_21_an_ingest_session_of_a_hidden_trial_answers_as_a_missing_session(
    as_trainee, session, world
):
    """Was 404 "no trial with id N", naming the trial the session records."""
    hidden = factories.recording_trial(session, world.other_subject.id, "S02-live")
    stream = _running_stream("bridge-hidden", hidden.id, world.other_trainee.id)
    session.add(stream)
    session.commit()
    _same_as_missing(as_trainee, "/api/v1/ingest/sessions/{}", stream.id)
    assert str(stream.trial_id) not in as_trainee.get(f"/api/v1/ingest/sessions/{stream.id}").text


def _bridge_answer(client, token: str, stream_id: str, trial_id: int) -> tuple:  # type: ignore[no-untyped-def]
    """The bridge's refusal of one batch: (close code, error code, message)."""
    samples = [[0, 0, 10_000_000, 5_000_000, 0]]
    batch = {"type": "batch", "stream_id": stream_id, "trial_id": trial_id, "first_seq": 0}
    headers = {"Authorization": f"Bearer {token}"}
    with client.websocket_connect("/api/v1/ingest/bridge", headers=headers) as socket:
        socket.send_json({**batch, "samples": samples})
        error = socket.receive_json()
        with pytest.raises(WebSocketDisconnect) as closed:
            socket.receive_json()
    assert error["type"] == "error", error
    return closed.value.code, error["code"], error["message"]


def test_issue_21_a_bridge_stream_of_a_hidden_trial_names_no_trial(as_trainee, session, world):
    """Was "stream ... records trial N, not M": a stream id told which trial it records. Now
    a stream of another trial reads alike whether the caller may see that trial or not, and
    one of a hidden trial sent with that trial's id reads like an unknown stream."""
    own = factories.recording_trial(session, world.subject.id, "S01-live", attempt=2)
    own_other = factories.recording_trial(session, world.subject.id, "S01-live-2", attempt=3)
    hidden = factories.recording_trial(session, world.other_subject.id, "S02-live")
    for stream_id, trial, user in (
        ("bridge-hidden", hidden, world.other_trainee),
        ("bridge-visible", own_other, world.trainee),
    ):
        session.add(_running_stream(stream_id, trial.id, user.id))
    session.commit()
    token = as_trainee.post("/api/v1/tokens", json={"name": "b", "scopes": ["ingest"]}).json()
    close, code, message = _bridge_answer(as_trainee, token["token"], "bridge-hidden", own.id)
    visible = _bridge_answer(as_trainee, token["token"], "bridge-visible", own.id)
    assert (close, code, message.replace("hidden", "visible")) == visible
    assert close == 4409 and str(hidden.id) not in message.replace("bridge-hidden", "")
    into_hidden = _bridge_answer(as_trainee, token["token"], "bridge-hidden", hidden.id)
    unknown = _bridge_answer(as_trainee, token["token"], "bridge-unknown", hidden.id)
    assert into_hidden == unknown


def test_issue_21_only_admins_and_its_own_account_rename_an_expert(as_admin, as_instructor, world):
    """Was: any instructor renamed any expert. Experts are site-wide; an instructor renames
    only the expert their account rates as (403 without names otherwise)."""
    url = f"/api/v1/experts/{world.expert.id}"
    refused = as_instructor.patch(url, json={"name": "renamed"})
    assert refused.status_code == 403
    assert "Expert X" not in refused.text
    assert as_admin.get(url).json()["name"] == "Expert X"
    link = as_admin.put(f"{url}/link", json={"user_id": world.instructor.id})
    assert link.status_code == 200, link.text
    assert as_instructor.patch(url, json={"name": "renamed"}).json()["name"] == "renamed"
    assert as_admin.patch(url, json={"name": "by admin"}).json()["name"] == "by admin"
