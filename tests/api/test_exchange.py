"""Trial and cohort exports: CSV, and JSON that imports back unchanged."""

from __future__ import annotations

import csv
import io

from forceskill.services.assessment.reference_cohort import import_reference


def test_cohort_json_export_imports_back_unchanged(as_admin, session, world):
    summary = import_reference(session, None, reference_force_n=10.0)
    session.commit()
    exported = as_admin.get(f"/api/v1/cohorts/{summary.cohort_id}/export").json()
    assert len(exported["trials"]) == 18
    assert sum(len(t["ratings"]) for t in exported["trials"]) == 60
    # Renaming is the only way to import into the same database; the content must survive.
    renamed = _rename(exported, "copy-")
    imported = as_admin.post("/api/v1/import", json=renamed)
    assert imported.status_code == 201, imported.text
    cohort_id = _cohort_id(as_admin, renamed["cohort"]["name"])
    again = as_admin.get(f"/api/v1/cohorts/{cohort_id}/export").json()
    assert again == renamed


def test_import_of_existing_labels_conflicts_and_changes_nothing(as_admin, world):
    exported = as_admin.get(f"/api/v1/trials/{world.trial.id}/export").json()
    response = as_admin.post("/api/v1/import", json=exported)
    assert response.status_code == 409
    assert len(as_admin.get("/api/v1/trials").json()["items"]) == 2


def test_issue_21_an_export_imports_under_new_subject_codes_with_its_labels(as_admin, world):
    """Was 409 "a trial labelled 'S01-1' already exists": labels are unique per subject only,
    so a copy needs new subject codes (site-wide) but keeps its trial labels."""
    exported = as_admin.get(f"/api/v1/trials/{world.trial.id}/export").json()
    copy = {
        **_rename(exported, "copy-"),
        "trials": [{**t, "subject": "copy-S01"} for t in exported["trials"]],
    }
    imported = as_admin.post("/api/v1/import", json=copy)
    assert imported.status_code == 201, imported.text
    assert [(t["subject_code"], t["label"]) for t in imported.json()["trials"]] == [
        ("copy-S01", "S01-1")
    ]
    again = as_admin.get(f"/api/v1/trials/{imported.json()['trials'][0]['id']}/export").json()
    assert again["trials"] == copy["trials"]


def test_import_refuses_unknown_format(as_admin, world):
    exported = as_admin.get(f"/api/v1/trials/{world.trial.id}/export").json()
    exported["format"] = "something/2"
    assert as_admin.post("/api/v1/import", json=exported).status_code == 422


def test_trial_csv_export(as_trainee, world):
    response = as_trainee.get(f"/api/v1/trials/{world.trial.id}/export?format=csv")
    assert response.status_code == 200
    assert response.headers["content-type"].startswith("text/csv")
    rows = list(csv.DictReader(io.StringIO(response.text)))
    assert len(rows) == sum(len(i.force_normalised) for i in world.trial.incisions)
    assert rows[1]["time_s"] == f"{1 / 30:.6f}"
    assert float(rows[1]["force_n"]) == world.trial.incisions[0].force_n[1]


def _rename(doc: dict, prefix: str) -> dict:
    codes = {s["code"]: prefix + s["code"] for s in doc["subjects"]}
    return {
        **doc,
        "cohort": {**doc["cohort"], "name": prefix + doc["cohort"]["name"]},
        "subjects": [{**s, "code": codes[s["code"]]} for s in doc["subjects"]],
        "trials": [
            {**t, "label": prefix + t["label"], "subject": codes[t["subject"]]}
            for t in doc["trials"]
        ],
    }


def _cohort_id(client, name: str) -> int:
    return next(c["id"] for c in client.get("/api/v1/cohorts").json() if c["name"] == name)
