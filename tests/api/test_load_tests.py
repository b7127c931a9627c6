"""Load-test endpoints: plan, simulated readings, fit and store, figure; bad input refused."""

from __future__ import annotations

import pytest
from sqlalchemy import func, select

from forceskill.storage.models import AuditEntry, Calibration

MASSES = [0.1, 0.2, 0.3, 0.4]


def rows(session) -> tuple[int, int]:  # type: ignore[no-untyped-def]
    """Calibrations and audit entries stored so far."""
    count = select(func.count())
    return (
        session.scalar(count.select_from(Calibration)),
        session.scalar(count.select_from(AuditEntry)),
    )


@pytest.fixture
def scalpel(as_instructor) -> dict:  # type: ignore[type-arg]
    created = as_instructor.post("/api/v1/instruments", json={"serial": "SC-9", "name": "Nine"})
    assert created.status_code == 201, created.text
    return created.json()


def simulated(client, **params) -> dict:  # type: ignore[no-untyped-def, type-arg]
    query = {"masses_kg": MASSES, "readings_per_step": 4, **params}
    response = client.get("/api/v1/instruments/load-test/simulated", params=query)
    assert response.status_code == 200, response.text
    return response.json()


def body_of(sim: dict, **overrides) -> dict:  # type: ignore[no-untyped-def, type-arg]
    return {
        "masses_kg": sim["masses_kg"],
        "readings_per_step": sim["readings_per_step"],
        "steps": sim["readings"],
        "source": "simulated",
        **overrides,
    }


def test_default_plan_is_the_thesis_load_test(as_trainee):
    plan = as_trainee.get("/api/v1/instruments/load-test/plan").json()
    assert len(plan["steps"]) == 19
    assert plan["steps"][0] == {
        "number": 1, "mass_kg": 0.1, "load_n": pytest.approx(0.980665), "direction": "loading",
        "readings_needed": 10,
    }  # fmt: skip
    assert plan["steps"][9]["mass_kg"] == 1.0
    assert plan["steps"][-1] == {**plan["steps"][0], "number": 19, "direction": "unloading"}


def test_bad_plan_gets_error_body(as_instructor):
    response = as_instructor.get(
        "/api/v1/instruments/load-test/plan", params={"masses_kg": [0.2, 0.2]}
    )
    assert response.status_code == 422
    assert "2 distinct masses" in response.json()["error"]["message"]


def test_simulated_load_test_is_fitted_stored_and_plotted(as_instructor, scalpel):
    sim = simulated(as_instructor, seed=5)
    assert sim["simulated"] is True
    assert [len(s["readings"]) for s in sim["readings"]] == [4] * 7
    response = as_instructor.post(
        f"/api/v1/instruments/{scalpel['id']}/load-tests", json=body_of(sim)
    )
    assert response.status_code == 201, response.text
    fitted = response.json()
    assert fitted["source"] == "simulated"
    assert fitted["sensitivity_counts_per_n"] == pytest.approx(3752, rel=0.02)
    assert fitted["report"]["n_readings"] == 28
    assert fitted["hysteresis_pct_fs"] == fitted["report"]["hysteresis_pct_fs"]
    listed = as_instructor.get(f"/api/v1/instruments/{scalpel['id']}").json()
    assert [c["id"] for c in listed["calibrations"]] == [fitted["id"]]
    assert listed["calibrations"][0]["source"] == "simulated"
    base = f"/api/v1/instruments/{scalpel['id']}/calibrations/{fitted['id']}"
    again = as_instructor.get(f"{base}/load-test").json()
    assert {**again, "created_at": None} == {**fitted, "created_at": None}
    figure = fitted["figure"]
    names = [t["name"] for t in figure["data"]]
    assert names[0] == "Readings" and "Loading (mean)" in names and "Unloading (mean)" in names
    assert len(figure["data"][0]["x"]) == 28
    axes = {k: v for k, v in figure["layout"].items() if k.startswith(("xaxis", "yaxis"))}
    titles = {k: v["title"]["text"] for k, v in axes.items() if "title" in v}
    assert titles == {
        "xaxis2": "Load (N)",
        "yaxis": "Reading (counts)",
        "yaxis2": "Residual (counts)",
    }
    assert figure["layout"]["title"]["text"].startswith("Simulated load test")


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda b: b["steps"].pop(), "incomplete"),
        (lambda b: b["steps"][0]["readings"].pop(), "needs 4 readings"),
        (lambda b: b["steps"][1].update(mass_kg=0.3), "should be 0.2 kg loading"),
        (lambda b: b["steps"][0]["readings"].__setitem__(0, "x"), "invalid request"),
        (lambda b: b.update(readings_per_step=1), "invalid request"),
        (lambda b: [s.update(readings=[7.0, 7.5, 7.0, 7.5]) for s in b["steps"]], "sensitivity"),
        (lambda b: b.update(extra=1), "invalid request"),
    ],
)
def test_bad_load_test_gets_error_body_and_changes_nothing(
    as_instructor, session, scalpel, change, message
):
    body = body_of(simulated(as_instructor))
    change(body)
    before = rows(session)
    response = as_instructor.post(f"/api/v1/instruments/{scalpel['id']}/load-tests", json=body)
    assert response.status_code == 422, response.text
    assert message in response.json()["error"]["message"]
    assert rows(session) == before
    assert as_instructor.get(f"/api/v1/instruments/{scalpel['id']}").json()["calibrations"] == []


def test_trainee_cannot_run_a_load_test(as_trainee, as_instructor, scalpel):
    body = body_of(simulated(as_trainee))
    response = as_trainee.post(f"/api/v1/instruments/{scalpel['id']}/load-tests", json=body)
    assert response.status_code == 403
    assert response.json()["error"]["code"] == "forbidden"


def test_unknown_instrument_and_calibration_are_404(as_instructor, scalpel):
    body = body_of(simulated(as_instructor))
    assert as_instructor.post("/api/v1/instruments/99999/load-tests", json=body).status_code == 404
    manual = as_instructor.post(
        f"/api/v1/instruments/{scalpel['id']}/calibrations",
        json={"sensitivity_counts_per_n": 3000},
    ).json()
    assert manual["source"] == "manual"
    response = as_instructor.get(
        f"/api/v1/instruments/{scalpel['id']}/calibrations/{manual['id']}/load-test"
    )
    assert response.status_code == 409  # the calibration exists; it has no load test
    assert "without a load test" in response.json()["error"]["message"]
