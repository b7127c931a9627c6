"""Finding 16: what the caller may not see answers exactly like what does not exist (404, no
names); a visible resource the caller's role may not change is 403, also without names."""

from __future__ import annotations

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
