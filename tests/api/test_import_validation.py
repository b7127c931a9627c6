# ruff: noqa: E501 - the case table reads best one case per line
"""Finding 8 (issue 10): `/api/v1/import` goes through the upload validation, so a document the
upload routes would refuse is refused whole, with the error body, and nothing is stored."""

from __future__ import annotations

import copy
import json
from collections.abc import Callable
from typing import Any

import pytest
from tests.api.test_bad_input import assert_error, snapshot

from forceskill.services.catalog.exchange import validate_document
from forceskill.services.errors import InvalidInput


def _document() -> dict[str, Any]:
    """A valid export document: one subject, one expert, one rated trial of two incisions."""
    force = [0.0, 1.5, 3.0, 1.0]
    return {
        "format": "forceskill.export/1",
        "cohort": {"name": "Imported", "description": "", "is_reference": False},
        "subjects": [{"code": "IMP-01", "role": "student"}],
        "experts": [{"code": "IMPX", "name": "Imported expert"}],
        "trials": [
            {
                "label": "IMP-01-1",
                "subject": "IMP-01",
                "attempt": 1,
                "performed_on": "2026-01-05",
                "sample_rate_hz": 30.0,
                "reference_force_n": 10.0,
                "calibrated": True,
                "notes": "",
                "incisions": [
                    {
                        "index": index,
                        "excision_number": (index + 1) // 2,
                        "side": "upper" if index % 2 else "lower",
                        "sample_rate_hz": 30.0,
                        "force_n": force,
                        "force_normalised": [f / 10.0 for f in force],
                    }
                    for index in (1, 2)
                ],
                "ratings": [
                    {
                        "expert": "IMPX",
                        "score": 2.0,
                        "scale_min": 0.0,
                        "scale_max": 3.0,
                        "raw_score": None,
                        "raw_scale_max": None,
                        "comment": "",
                    }
                ],
            }
        ],
    }


def _trial(doc: dict[str, Any]) -> dict[str, Any]:
    return doc["trials"][0]


def _incision(doc: dict[str, Any]) -> dict[str, Any]:
    return _trial(doc)["incisions"][0]


def _set(path: Callable[[dict[str, Any]], dict[str, Any]], key: str, value: Any) -> Callable:
    def change(doc: dict[str, Any]) -> None:
        path(doc)[key] = value

    return change


def _duplicate(path: Callable[[dict[str, Any]], list[Any]]) -> Callable:
    def change(doc: dict[str, Any]) -> None:
        items = path(doc)
        items.append(copy.deepcopy(items[0]))

    return change


REFUSED = [
    ("mismatched profile lengths", _set(_incision, "force_n", [0.0, 1.5, 3.0]), 422),
    ("NaN in the normalised profile", _set(_incision, "force_normalised", [0.0, float("nan")]), 422),
    ("Infinity in the newton profile", _set(_incision, "force_n", [0.0, float("inf"), 1.0, 2.0]), 422),
    ("a force of 1e300", _set(_incision, "force_n", [0.0, 1e300, 1.0, 2.0]), 422),
    ("a one-sample profile", _set(_incision, "force_normalised", [0.1]), 422),
    ("subject code outside CODE_PATTERN", lambda d: (d["subjects"][0].update(code="has space"), _trial(d).update(subject="has space")), 422),
    ("expert code outside CODE_PATTERN", lambda d: (d["experts"][0].update(code="<b>x</b>"), _trial(d)["ratings"][0].update(expert="<b>x</b>")), 422),
    ("score 1e300 on a 0-3 scale", _set(lambda d: _trial(d)["ratings"][0], "score", 1e300), 422),
    ("score NaN", _set(lambda d: _trial(d)["ratings"][0], "score", float("nan")), 422),
    ("inverted scale", _set(lambda d: _trial(d)["ratings"][0], "scale_max", -1.0), 422),
    ("side that contradicts the index", _set(_incision, "side", "lower"), 422),
    ("sample rate 1e300", _set(_trial, "sample_rate_hz", 1e300), 422),
    ("duplicate trial label", _duplicate(lambda d: d["trials"]), 409),
    ("duplicate subject", _duplicate(lambda d: d["subjects"]), 409),
    ("duplicate expert", _duplicate(lambda d: d["experts"]), 409),
    ("duplicate incision index", _duplicate(lambda d: _trial(d)["incisions"]), 409),
    ("duplicate rating by one expert", _duplicate(lambda d: _trial(d)["ratings"]), 409),
    ("a trial label that is a list", _set(_trial, "label", ["IMP-01-1"]), 422),
    ("an incision index that is a list", _set(_incision, "index", [1]), 422),
    ("a rating's expert that is a list", _set(lambda d: _trial(d)["ratings"][0], "expert", ["IMPX"]), 422),
    ("a trial that is not an object", lambda d: d["trials"].append("IMP-01-2"), 422),
    ("a subject that is not an object", lambda d: d["subjects"].append(["IMP-02"]), 422),
    ("an incision that is not an object", lambda d: _trial(d)["incisions"].append(3), 422),
    ("duplicate attempt of one subject", lambda d: d["trials"].append({**copy.deepcopy(_trial(d)), "label": "IMP-01-other"}), 409),
]  # fmt: skip


def _post(client, doc: dict[str, Any]):  # type: ignore[no-untyped-def]
    """Send the document as the raw JSON a client would (NaN and Infinity as JSON extensions)."""
    return client.post(
        "/api/v1/import", content=json.dumps(doc), headers={"Content-Type": "application/json"}
    )


def test_finding_8_valid_document_imports(as_admin, session):
    response = _post(as_admin, _document())
    assert response.status_code == 201, response.text
    assert [t["label"] for t in response.json()["trials"]] == ["IMP-01-1"]


@pytest.mark.parametrize(("name", "change", "status"), REFUSED, ids=[c[0] for c in REFUSED])
def test_finding_8_import_refuses_what_upload_refuses(as_admin, session, name, change, status):
    doc = _document()
    change(doc)
    before = snapshot(session)
    error = assert_error(_post(as_admin, doc), status)
    assert "Internal" not in error["message"]
    assert snapshot(session) == before


def test_finding_8_import_refuses_an_attempt_the_subject_already_has(as_admin, session, world):
    doc = _document()
    doc["cohort"]["name"] = world.cohort.name
    doc["subjects"] = [{"code": world.subject.code, "role": "student"}]
    _trial(doc)["subject"] = world.subject.code
    _trial(doc)["attempt"] = world.trial.attempt
    before = snapshot(session)
    assert_error(_post(as_admin, doc), 409)
    assert snapshot(session) == before


def test_issue_21_two_subjects_of_one_document_may_share_a_trial_label(as_admin, session):
    """Was 409 "the document lists trial 'IMP-01-1' twice": labels are unique per subject."""
    doc = _document()
    doc["subjects"].append({"code": "IMP-02", "role": "student"})
    doc["trials"].append({**copy.deepcopy(_trial(doc)), "subject": "IMP-02"})
    response = _post(as_admin, doc)
    assert response.status_code == 201, response.text
    assert [(t["subject_code"], t["label"]) for t in response.json()["trials"]] == [
        ("IMP-01", "IMP-01-1"),
        ("IMP-02", "IMP-01-1"),
    ]


SHAPES = [c for c in REFUSED if "list" in c[0] or "not an object" in c[0]]


@pytest.mark.parametrize(("name", "change", "status"), SHAPES, ids=[c[0] for c in SHAPES])
def test_issue_21_the_import_service_refuses_a_malformed_shape_itself(name, change, status):
    """The service is the rule, not the route's schema: a list where text or an object belongs
    is a 422 from `validate_document`, never a TypeError or AttributeError (a 500)."""
    doc = _document()
    change(doc)
    with pytest.raises(InvalidInput):
        validate_document(doc)


def test_only_an_admin_imports_a_cohort_marked_as_the_reference(as_instructor, as_admin, session):
    """An instructor's document claiming ``is_reference`` was stored as a reference cohort: its
    trainees' xAPI statements were then never sent (reference cohorts are the shipped data).
    It is refused whole now; an admin may still import one (an export of the shipped cohort)."""
    doc = _document()
    doc["cohort"]["is_reference"] = True
    before = snapshot(session)
    error = assert_error(as_instructor.post("/api/v1/import", json=doc), 403, "forbidden")
    assert "reference" in error["message"]
    assert snapshot(session) == before
    doc["cohort"]["is_reference"] = False
    assert as_instructor.post("/api/v1/import", json=doc).status_code == 201
    doc = _document()
    doc["cohort"] |= {"name": "Imported reference", "is_reference": True}
    doc["subjects"][0]["code"] = "IMP-02"
    doc["trials"][0]["subject"] = "IMP-02"
    assert as_admin.post("/api/v1/import", json=doc).status_code == 201
