"""Create, read, update and list the REST resources, with pagination and filters."""

from __future__ import annotations


def test_subject_create_update_and_list(as_instructor, world):
    created = as_instructor.post(
        "/api/v1/subjects", json={"code": "S10", "cohort_id": world.cohort.id, "role": "surgeon"}
    )
    assert created.status_code == 201, created.text
    subject = created.json()
    updated = as_instructor.patch(f"/api/v1/subjects/{subject['id']}", json={"role": "other"})
    assert updated.json()["role"] == "other"
    listing = as_instructor.get(f"/api/v1/subjects?cohort_id={world.cohort.id}").json()
    assert {s["code"] for s in listing["items"]} == {"S01", "S10"}


def test_instructor_cannot_add_subjects_to_foreign_cohort(as_instructor, world):
    response = as_instructor.post(
        "/api/v1/subjects", json={"code": "S11", "cohort_id": world.other_cohort.id}
    )
    assert response.status_code == 404


def test_trainee_records_own_trial_and_uploads_json(as_trainee, world):
    created = as_trainee.post("/api/v1/trials", json={"subject_id": world.subject.id})
    assert created.status_code == 201, created.text
    trial = created.json()
    assert trial["status"] == "recording"
    assert trial["attempt"] == 2
    body = {"unit": "newton", "profiles": [[0.0, 1.0, 2.0], [0.0, 2.0, 4.0]]}
    uploaded = as_trainee.put(f"/api/v1/trials/{trial['id']}/incisions", json=body)
    assert uploaded.status_code == 200, uploaded.text
    assert uploaded.json()["status"] == "complete"
    incisions = as_trainee.get(f"/api/v1/trials/{trial['id']}/incisions").json()
    assert [i["side"] for i in incisions] == ["upper", "lower"]
    assert incisions[1]["force_n"] == [0.0, 2.0, 4.0]
    assert incisions[1]["force_normalised"] == [0.0, 0.2, 0.4]


def test_trainee_cannot_create_trial_for_another_subject(as_trainee, world):
    response = as_trainee.post("/api/v1/trials", json={"subject_id": world.other_subject.id})
    assert response.status_code == 404


def test_upload_csv_profiles(as_instructor, world):
    csv = "incision,sample,force\n1,0,0.5\n1,1,1.5\n2,1,3.0\n2,0,2.0\n"
    response = as_instructor.put(
        f"/api/v1/trials/{world.trial.id}/incisions?unit=newton",
        content=csv,
        headers={"Content-Type": "text/csv"},
    )
    assert response.status_code == 200, response.text
    incisions = as_instructor.get(f"/api/v1/trials/{world.trial.id}/incisions").json()
    assert [i["force_n"] for i in incisions] == [[0.5, 1.5], [2.0, 3.0]]


def test_pagination_and_filters(as_admin, world):
    first = as_admin.get("/api/v1/trials?page=1&page_size=1").json()
    second = as_admin.get("/api/v1/trials?page=2&page_size=1").json()
    assert first["total"] == second["total"] == 2
    assert first["items"][0]["id"] != second["items"][0]["id"]
    by_cohort = as_admin.get(f"/api/v1/trials?cohort_id={world.other_cohort.id}").json()
    assert [t["label"] for t in by_cohort["items"]] == [world.other_trial.label]
    dated = as_admin.get("/api/v1/trials?date_from=2026-02-01").json()
    assert dated["items"] == []


def test_experts_and_ratings(as_instructor, as_admin, world):
    expert = as_instructor.post("/api/v1/experts", json={"code": "Y", "name": "Expert Y"})
    assert expert.status_code == 201
    linked = as_admin.put(  # instructors rate only as the expert an admin linked them to
        f"/api/v1/experts/{expert.json()['id']}/link", json={"user_id": world.instructor.id}
    )
    assert linked.status_code == 200, linked.text
    rating = as_instructor.post(
        "/api/v1/ratings",
        json={"expert_id": expert.json()["id"], "trial_id": world.trial.id, "score": 2},
    )
    assert rating.status_code == 201, rating.text
    changed = as_instructor.patch(f"/api/v1/ratings/{rating.json()['id']}", json={"score": 3})
    assert changed.json()["score"] == 3
    listed = as_instructor.get(f"/api/v1/ratings?trial_id={world.trial.id}").json()
    assert [r["score"] for r in listed] == [3]


def test_instruments_and_calibrations(as_instructor):
    created = as_instructor.post(
        "/api/v1/instruments", json={"serial": "FS-001", "name": "Scalpel"}
    )
    assert created.status_code == 201
    instrument_id = created.json()["id"]
    calibration = as_instructor.post(
        f"/api/v1/instruments/{instrument_id}/calibrations",
        json={"sensitivity_counts_per_n": 3752.0, "offset_counts": 120.0},
    )
    assert calibration.status_code == 201
    read = as_instructor.get(f"/api/v1/instruments/{instrument_id}").json()
    assert read["calibrations"][0]["sensitivity_counts_per_n"] == 3752.0


def test_trial_records_latest_calibration(as_instructor, world):
    instrument = as_instructor.post(
        "/api/v1/instruments", json={"serial": "FS-002", "name": "Scalpel"}
    ).json()
    calibration = as_instructor.post(
        f"/api/v1/instruments/{instrument['id']}/calibrations",
        json={"sensitivity_counts_per_n": 3700.0},
    ).json()
    trial = as_instructor.post(
        "/api/v1/trials", json={"subject_id": world.subject.id, "instrument_id": instrument["id"]}
    ).json()
    assert trial["calibration_id"] == calibration["id"]
