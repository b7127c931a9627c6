"""Issue 21 row 1 and the coercion items of row 10: every number stored is finite and in a
physical range. A trial at 1e-300 Hz is refused where it enters (REST, upload, import); a fit
holding a non-finite number is refused where fits are written; a cohort view that meets a fit
stored badly before (older databases) answers 200 and names the trial it skipped; a bool is
never a number and a number never a date."""

from __future__ import annotations

import copy
import dataclasses
import math
import types
import typing
from datetime import date
from typing import Any, Union

import pytest
from pydantic import BaseModel, TypeAdapter, ValidationError
from sqlalchemy import func, select
from tests import factories
from tests.services.jobs_support import finish_job

from forceskill import reference_data
from forceskill.api.app import api_routes
from forceskill.api.schemas.trials import ProfilesUpload
from forceskill.services.accounts.access import Principal
from forceskill.services.assessment import fitting
from forceskill.services.catalog import trials as trial_service
from forceskill.services.errors import InvalidInput
from forceskill.storage.models import (
    Incision,
    ModelFit,
    Rating,
    Trial,
    TrialFeatures,
    TrialStatus,
)

PROFILES = [list(p) for p in reference_data.load_trials()[0].profiles]  # a fittable trial


@pytest.fixture
def reference(session):  # type: ignore[no-untyped-def]
    """The shipped reference, active; no cohort trial is fitted (the views read stored fits)."""
    row = fitting.build_reference_model(session, None)
    session.commit()
    return row


def _uploaded_trial(client, subject_id: int, **create: object) -> int:  # type: ignore[no-untyped-def]
    trial = client.post("/api/v1/trials", json={"subject_id": subject_id, **create})
    assert trial.status_code == 201, trial.text
    upload = client.put(
        f"/api/v1/trials/{trial.json()['id']}/incisions?unit=normalised",
        json={"profiles": PROFILES},
    )
    assert upload.status_code == 200, upload.text
    return int(trial.json()["id"])


def _fit_rows(session, trial_id: int) -> int:  # type: ignore[no-untyped-def]
    return session.scalar(select(func.count()).where(ModelFit.trial_id == trial_id))


# -- where data enters ------------------------------------------------------------------------


@pytest.mark.parametrize("rate", [1e-300, 0.5, 0, -30, 100_001, True, "30"])
def test_a_sample_rate_outside_1_to_100000_hz_is_refused_on_create(as_trainee, world, rate):
    response = as_trainee.post(
        "/api/v1/trials", json={"subject_id": world.subject.id, "sample_rate_hz": rate}
    )
    assert response.status_code == 422, response.text
    assert response.json()["error"]["code"]


def test_the_edges_of_the_rate_range_are_accepted(as_trainee, world):
    for attempt, rate in ((5, 1), (6, 100_000)):
        response = as_trainee.post(
            "/api/v1/trials",
            json={"subject_id": world.subject.id, "attempt": attempt, "sample_rate_hz": rate},
        )
        assert response.status_code == 201, response.text
        assert response.json()["sample_rate_hz"] == rate


def test_an_upload_at_1e_300_hz_is_refused_and_changes_nothing(as_trainee, world):
    url = f"/api/v1/trials/{world.trial.id}/incisions?unit=normalised"
    body = {"profiles": PROFILES, "unit": "normalised", "sample_rate_hz": 1e-300}
    assert as_trainee.put(url, json=body).status_code == 422
    query = as_trainee.put(f"{url}&sample_rate_hz=1e-300", json={"profiles": PROFILES})
    assert query.status_code == 422, query.text
    incisions = as_trainee.get(f"/api/v1/trials/{world.trial.id}/incisions").json()
    assert {i["sample_rate_hz"] for i in incisions} == {30.0}


def test_the_service_refuses_a_rate_whatever_called_it(session, world):
    """The settings' default rate, the CLI, a script: the rule is in the service, too."""
    principal = Principal(user=world.admin, scopes=frozenset({"read", "write"}), via="session")
    with pytest.raises(InvalidInput, match="at least 1 Hz"):
        trial_service.create_trial(
            session, principal, subject_id=world.subject.id, reference_force_n=10.0,
            sample_rate_hz=1e-300,
        )  # fmt: skip
    with pytest.raises(InvalidInput, match="reference_force_n"):
        trial_service.create_trial(
            session, principal, subject_id=world.subject.id, reference_force_n=1e-300,
            sample_rate_hz=30.0,
        )  # fmt: skip


def _export(as_instructor, world) -> dict[str, Any]:  # type: ignore[no-untyped-def]
    doc = as_instructor.get(f"/api/v1/trials/{world.trial.id}/export").json()
    doc["cohort"]["name"] = "Imported"
    doc["subjects"][0]["code"] = doc["trials"][0]["subject"] = "IMP1"
    doc["trials"][0]["label"] = "IMP1-1"
    return doc


@pytest.mark.parametrize(
    ("where", "value"),
    [
        ("sample_rate_hz", 1e-300),
        ("sample_rate_hz", True),
        ("reference_force_n", 1e-300),
        ("performed_on", 0),
        ("incision_rate", 1e-300),
        ("score", False),
    ],
)
def test_the_import_refuses_what_the_routes_refuse(as_instructor, world, where, value):
    doc = _export(as_instructor, world)
    trial = doc["trials"][0]
    if where == "incision_rate":
        trial["incisions"][0]["sample_rate_hz"] = value
    elif where == "score":
        doc["experts"] = [{"code": "X", "name": "Expert X", "scale_max": 3}]
        trial["ratings"] = [{"expert": "X", "score": value}]
    else:
        trial[where] = value
    response = as_instructor.post("/api/v1/import", json=doc)
    assert response.status_code == 422, response.text
    assert (
        as_instructor.post("/api/v1/import", json=_export(as_instructor, world)).status_code == 201
    )


# -- where fits are written -------------------------------------------------------------------


def _incisions(rate: float) -> list[Incision]:
    """The fittable profiles as stored incisions (normalised), written straight to the table."""
    return [
        Incision(
            index=index, excision_number=trial_service.excision_of(index),
            side=trial_service.side_of(index), sample_rate_hz=rate, force_n=None,
            force_normalised=profile,
        )
        for index, profile in enumerate(PROFILES, start=1)
    ]  # fmt: skip


def _analysis(session, world):  # type: ignore[no-untyped-def]
    trial = Trial(
        label="S01-7", subject_id=world.subject.id, attempt=7, status=TrialStatus.COMPLETE,
        sample_rate_hz=30.0, reference_force_n=10.0, calibrated=False, incisions=_incisions(30.0),
    )  # fmt: skip
    session.add(trial)
    session.flush()
    reference_row = fitting.active_reference(session)
    return trial, reference_row, fitting.analyse_trial(trial, fitting.reference_of(reference_row))


@pytest.mark.parametrize(
    ("name", "value", "named"),
    [
        ("energy", math.inf, "features.energy"),
        ("pc2", math.nan, "principal_components.pc2"),
        ("v_L", -math.inf, "parameters.v_L"),
        ("confidence", 1e300, "features.confidence"),
    ],
)
def test_a_non_finite_fit_is_refused_at_the_write(session, world, reference, name, value, named):
    trial, reference_row, analysis = _analysis(session, world)
    bad = dataclasses.replace(analysis, coordinates=analysis.coordinates | {name: value})
    with pytest.raises(InvalidInput, match=named.replace(".", r"\.")):
        fitting.store_fit(session, trial, reference_row, bad)
    assert _fit_rows(session, trial.id) == 0
    assert trial.status is TrialStatus.COMPLETE
    stored = fitting.store_fit(session, trial, reference_row, analysis)  # the real one is fine
    assert stored.features.features["features"] == analysis.to_dict()["features"]


def test_a_1e_300_hz_trial_of_an_older_database_is_refused_a_fit_with_the_reason(
    app, session, as_trainee, world, reference
):
    trial = Trial(
        label="S01-old", subject_id=world.subject.id, attempt=9, status=TrialStatus.COMPLETE,
        sample_rate_hz=30.0, reference_force_n=10.0, calibrated=False,
        incisions=_incisions(30.0),
    )  # fmt: skip
    session.add(trial)
    session.commit()
    queued = as_trainee.post(f"/api/v1/trials/{trial.id}/fit")  # asked while the rate was good
    trial.sample_rate_hz = 1e-300  # the row as an older version let it be stored
    session.commit()
    job = finish_job(app, queued)
    assert job["state"] == "failed" and job["attempts"] == 1, job  # at once: never retried
    assert "sample_rate_hz must be at least 1 Hz, got 1e-300" in job["error"], job
    asked = as_trainee.post(f"/api/v1/trials/{trial.id}/fit")
    assert asked.status_code == 422, asked.text
    assert "at least 1 Hz" in asked.json()["error"]["message"]
    assert _fit_rows(session, trial.id) == 0


# -- reading what older versions stored -------------------------------------------------------


BAD_VALUES = {"infinity": math.inf, "null": None, "out_of_range": 1e300, "bool": True}


@pytest.mark.parametrize("kind", list(BAD_VALUES))
def test_a_cohort_view_skips_and_names_a_badly_stored_fit(
    app, session, as_trainee, as_instructor, world, reference, database_url, kind
):
    if kind == "infinity" and not database_url.startswith("sqlite"):
        pytest.skip("PostgreSQL's JSON never held an Infinity: its fit jobs failed instead")
    good = _uploaded_trial(as_trainee, world.subject.id, sample_rate_hz=30.0)
    assert finish_job(app, as_trainee.post(f"/api/v1/trials/{good}/fit"))["state"] == "succeeded"
    good_fit, stored = session.execute(
        select(ModelFit, TrialFeatures).join(TrialFeatures).where(ModelFit.trial_id == good)
    ).one()
    bad_trial = factories.trial(session, world.subject, 8)  # written as older versions wrote it
    features = copy.deepcopy(stored.features)
    features["features"]["energy"] = BAD_VALUES[kind]
    features["predictive_check"]["band_coverage"] = BAD_VALUES[kind]
    fit = ModelFit(
        trial_id=bad_trial.id, settings={}, parameters=good_fit.parameters,
        log_likelihood=0.0, n_starts=1, n_best=1, converged=True, code_version="old",
    )  # fmt: skip
    session.add(fit)
    session.flush()
    session.add(
        TrialFeatures(
            model_fit_id=fit.id, reference_model_id=reference.id, features=features,
            predictions=copy.deepcopy(stored.predictions),
        )
    )  # fmt: skip
    bad_trial.status = TrialStatus.FITTED
    session.add(Rating(expert_id=world.expert.id, trial_id=bad_trial.id, score=2.0))
    session.commit()

    for url in ("/api/v1/analytics/cohort", "/api/v1/figures/cohort"):
        response = as_instructor.get(url)
        assert response.status_code == 200, (url, response.text[:500])
        body = response.json()
        points = body["points"] if "points" in body else body["trials"]
        assert good in {p["trial_id"] for p in points}
        assert bad_trial.id not in {p["trial_id"] for p in points}
        skipped = body["skipped"]
        named = [s for s in skipped if "S01-8" in str(s)]
        reason = named[0]["reason"] if isinstance(named[0], dict) else named[0]
        assert "stored fit" in reason, (skipped, body.get("points", body.get("trials")))
        if kind != "infinity":
            assert "energy" in reason, reason
    subject = as_instructor.get(f"/api/v1/figures/subjects/{world.subject.id}")
    assert subject.status_code == 200, subject.text[:500]
    assert any(s.startswith("S01-8: its stored fit") for s in subject.json()["skipped"])
    own = as_instructor.get(f"/api/v1/trials/{bad_trial.id}/fit")
    assert own.status_code == 409, own.text[:500]
    assert own.json()["error"]["code"] == "fit_unusable"


# -- no coercion ------------------------------------------------------------------------------


def test_score_false_is_refused_not_stored_as_0(as_admin, world):
    for body in ({"score": False}, {"score": True}, {"score": "2"}):
        created = as_admin.post(
            "/api/v1/ratings", json={"expert_id": world.expert.id, "trial_id": world.trial.id}
            | body,
        )  # fmt: skip
        assert created.status_code == 422, created.text
    for field in ("scale_min", "scale_max", "raw_score", "raw_scale_max"):
        created = as_admin.post(
            "/api/v1/ratings",
            json={"expert_id": world.expert.id, "trial_id": world.trial.id, field: False},
        )
        assert created.status_code == 422, (field, created.text)
    assert as_admin.get(f"/api/v1/ratings?trial_id={world.trial.id}").json() == []
    rating = as_admin.post(
        "/api/v1/ratings", json={"expert_id": world.expert.id, "trial_id": world.trial.id}
    )
    assert rating.status_code == 201, rating.text
    patched = as_admin.patch(f"/api/v1/ratings/{rating.json()['id']}", json={"score": False})
    assert patched.status_code == 422, patched.text
    assert (
        as_admin.patch(f"/api/v1/ratings/{rating.json()['id']}", json={"score": 2}).json()["score"]
        == 2
    )


def test_performed_on_0_is_refused_not_1970(as_trainee, world):
    for value in (0, 86400, "0", "20260101", True):
        created = as_trainee.post(
            "/api/v1/trials", json={"subject_id": world.subject.id, "performed_on": value}
        )
        assert created.status_code == 422, (value, created.text)
        patched = as_trainee.patch(f"/api/v1/trials/{world.trial.id}", json={"performed_on": value})
        assert patched.status_code == 422, (value, patched.text)
    assert as_trainee.get(f"/api/v1/trials/{world.trial.id}").json()["performed_on"] == "2026-01-01"
    assert as_trainee.get("/api/v1/trials?date_from=0").status_code == 422
    assert as_trainee.get("/api/v1/trials?date_from=2026-01-01").status_code == 200
    dated = as_trainee.post(
        "/api/v1/trials", json={"subject_id": world.subject.id, "performed_on": "2026-03-04"}
    )
    assert dated.status_code == 201 and dated.json()["performed_on"] == "2026-03-04"


def _unwrap(annotation: Any) -> tuple[Any, list[Any]]:
    metadata: list[Any] = []
    while typing.get_origin(annotation) is typing.Annotated:
        metadata += list(annotation.__metadata__)
        annotation = annotation.__origin__
    return annotation, metadata


def _coercions(annotation: Any, where: str, field_metadata: list[Any]) -> list[str]:
    """Where a numeric leaf of `annotation` reads a bool as a number, or a date leaf reads a
    number as a date (each leaf checked with its own constraints)."""
    base, metadata = _unwrap(annotation)
    origin = typing.get_origin(base)
    if origin in (Union, types.UnionType):
        return [c for arm in typing.get_args(base) for c in _coercions(arm, where, field_metadata)]
    if origin in (list, tuple, set, frozenset, dict):
        args = typing.get_args(base)[-1:] if origin is dict else typing.get_args(base)
        return [c for arg in args if arg is not Ellipsis for c in _coercions(arg, where, [])]
    if isinstance(base, type) and issubclass(base, BaseModel):
        return _model_coercions(base)
    probe = {float: True, int: True, date: 0}.get(base) if base is not bool else None
    if probe is None:
        return []
    constraints = [*metadata, *field_metadata]
    adapter = TypeAdapter(typing.Annotated[base, *constraints] if constraints else base)
    try:
        adapter.validate_python(probe)
    except ValidationError:
        return []
    return [f"{where} ({base.__name__}) accepts {probe!r}"]


def _model_coercions(model: type[BaseModel]) -> list[str]:
    found = []
    for name, field in model.model_fields.items():
        scalar = _unwrap(field.annotation)[0] in (float, int, date)
        found += _coercions(
            field.annotation, f"{model.__name__}.{name}", field.metadata if scalar else []
        )
    return found


def test_no_request_body_coerces_a_bool_to_a_number_or_a_number_to_a_date(app):
    models = {ProfilesUpload}  # read by the upload route itself (JSON or CSV)
    for route in api_routes(app.routes):
        for param in route.dependant.body_params:
            models.add(param.field_info.annotation)
    assert len(models) > 20
    found = [
        c for model in sorted(models, key=lambda m: m.__name__) for c in _model_coercions(model)
    ]
    assert found == []
