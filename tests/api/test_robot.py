"""Robot lab REST API: access ('robot' scope, instructors and admins), studies over ask / tell,
simulated runs, the expert sweep, DMP demonstrations and rollouts, the medium experiment."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select
from tests.services.jobs_support import finish_job

from forceskill.services.robot.dmp import write_numerical_example_csv
from forceskill.storage.models_jobs import Job

STUDIES = "/api/v1/robot/studies"
DEMOS = "/api/v1/robot/demonstrations"


def robot_study(client: TestClient, **overrides: object) -> dict:
    body = {"name": "smooth", "mode": "robot", "objective": "feature", "target": "smoothness"}
    response = client.post(STUDIES, json=body | overrides)
    assert response.status_code == 201, response.text
    return response.json()


def assert_error(response, status: int, code: str, fragment: str) -> None:  # type: ignore[no-untyped-def]
    assert response.status_code == status, response.text
    error = response.json()["error"]
    assert error["code"] == code
    assert fragment in error["message"]


@pytest.mark.parametrize(
    ("method", "path"),
    [
        ("get", STUDIES),
        ("post", STUDIES),
        ("get", DEMOS),
        ("post", f"{DEMOS}/example"),
        ("post", "/api/v1/robot/medium/experiments"),
        ("get", "/api/v1/robot/sawing/trajectories"),
    ],
)
def test_trainees_get_403(as_trainee, method, path):
    body = {"name": "x", "objective": "feature", "target": "smoothness"} if path == STUDIES else {}
    response = getattr(as_trainee, method)(path, **({"json": body} if method == "post" else {}))
    assert_error(response, 403, "forbidden", "robot")


def test_token_without_robot_scope_is_refused(as_instructor, app):
    created = as_instructor.post("/api/v1/tokens", json={"name": "reader", "scopes": ["read"]})
    assert created.status_code == 201, created.text
    bearer = TestClient(app, raise_server_exceptions=False)
    bearer.headers["Authorization"] = f"Bearer {created.json()['token']}"
    assert_error(bearer.get(STUDIES), 403, "forbidden", "'robot' scope")
    robot = as_instructor.post("/api/v1/tokens", json={"name": "robot", "scopes": ["robot"]})
    bearer.headers["Authorization"] = f"Bearer {robot.json()['token']}"
    assert bearer.get(STUDIES).status_code == 200


def test_ask_is_idempotent_until_told_and_tell_advances(as_instructor):
    study = robot_study(as_instructor, seed=3)
    first = as_instructor.post(f"{STUDIES}/{study['id']}/ask").json()
    again = as_instructor.post(f"{STUDIES}/{study['id']}/ask").json()
    assert first == again
    assert first["iteration"] == 1 and 1 <= first["rho"] <= 10
    told = as_instructor.post(f"{STUDIES}/{study['id']}/tell", json={"value": 0.5})
    assert told.status_code == 201, told.text
    assert told.json()["rho"] == first["rho"] and told.json()["source"] == "value"
    read = as_instructor.get(f"{STUDIES}/{study['id']}").json()
    assert read["iteration"] == 1 and read["pending_rho"] is None
    assert read["best_rho"] == first["rho"] and read["simulated"] is False
    second = as_instructor.post(f"{STUDIES}/{study['id']}/ask").json()
    assert second["iteration"] == 2
    listed = as_instructor.get(STUDIES).json()
    assert [s["id"] for s in listed["items"]] == [study["id"]]


@pytest.mark.parametrize(
    ("overrides", "fragment"),
    [
        ({"objective": "speed"}, "unknown objective"),
        ({"target": "sharpness"}, "unknown feature"),
        ({"objective": "expert", "target": "Z"}, "unknown expert"),
        ({"objective": "similarity", "target": None}, "subject_id"),
        ({"mode": "dream"}, "unknown mode"),
    ],
)
def test_bad_study_settings_get_the_error_body(as_instructor, overrides, fragment):
    body = {"name": "s", "mode": "robot", "objective": "feature", "target": "smoothness"}
    response = as_instructor.post(STUDIES, json=body | overrides)
    assert_error(response, 422, "invalid_input", fragment)


def test_bad_tells_change_nothing(as_instructor):
    study = robot_study(as_instructor)
    tell = f"{STUDIES}/{study['id']}/tell"
    assert_error(as_instructor.post(tell, json={"value": 1.0}), 409, "conflict", "ask")
    assert_error(
        as_instructor.post(tell, json={"rho": 11.0, "value": 1.0}), 422, "invalid_input", "rho"
    )
    assert_error(as_instructor.post(tell, json={"rho": 2.0}), 422, "invalid_input", "either")
    assert_error(
        as_instructor.post(
            tell, json={"rho": 2.0, "profiles": [[1.0, 2.0]] * 12, "unit": "newton"}
        ),
        422,
        "invalid_input",
        "reference_force_n",
    )
    assert_error(
        as_instructor.post(tell, json={"rho": 2.0, "profiles": [[0.1, 0.2, 0.3]] * 12}),
        422,
        "invalid_input",
        "cannot be fitted",
    )
    assert as_instructor.get(f"{STUDIES}/{study['id']}").json()["iteration"] == 0
    assert_error(
        as_instructor.post(f"{STUDIES}/{study['id']}/run", json={}), 409, "conflict", "robot study"
    )
    assert_error(as_instructor.get(f"{STUDIES}/999999"), 404, "not_found", "999999")


def job_result(client: TestClient, app, response) -> dict:  # type: ignore[no-untyped-def]
    """The result of the job a 202 answer started, once it ran (and succeeded)."""
    job = finish_job(app, response)
    assert job["state"] == "succeeded", job
    result = client.get(job["result_url"])
    assert result.status_code == 200, result.text
    return result.json()


def test_simulated_study_runs_and_draws_its_figures(as_instructor, app):
    study = robot_study(as_instructor, mode="simulated", phantom_seeds=1, max_iterations=4)
    run = as_instructor.post(f"{STUDIES}/{study['id']}/run", json={"iterations": 5})
    body = job_result(as_instructor, app, run)
    assert len(body["observations"]) == 4
    assert body["study"]["status"] == "complete"
    assert all(o["simulated"] and o["source"] == "simulated" for o in body["observations"])
    assert body["study"]["simulated_label"].startswith("SIMULATED")
    history = as_instructor.get(f"{STUDIES}/{study['id']}/history").json()
    assert [p["iteration"] for p in history["iterations"]] == [1, 2, 3, 4]
    last = history["iterations"][-1]
    assert all(
        lo <= m <= hi for lo, m, hi in zip(last["lower"], last["mean"], last["upper"], strict=True)
    )
    figures = as_instructor.get(f"{STUDIES}/{study['id']}/figures", params={"iteration": 2}).json()
    assert figures["iteration"] == 2
    assert "SIMULATED" in figures["posterior"]["layout"]["title"]["text"]
    assert figures["features"] is not None
    detail = as_instructor.get(f"{STUDIES}/{study['id']}/observations/1").json()
    assert np.array(detail["profiles"]).shape == (1, 12, 120)
    assert_error(as_instructor.post(f"{STUDIES}/{study['id']}/ask"), 409, "conflict", "complete")


def test_profiles_told_in_newtons_give_the_simulated_value(as_instructor, app):
    simulated = robot_study(as_instructor, mode="simulated", phantom_seeds=1, max_iterations=1)
    observed = as_instructor.post(f"{STUDIES}/{simulated['id']}/run", json={"iterations": 1})
    first = job_result(as_instructor, app, observed)["observations"][0]
    profiles = as_instructor.get(f"{STUDIES}/{simulated['id']}/observations/1").json()["profiles"]
    study = robot_study(as_instructor)
    told = as_instructor.post(
        f"{STUDIES}/{study['id']}/tell",
        json={
            "rho": first["rho"],
            "profiles": profiles[0],
            "unit": "newton",
            "reference_force_n": 1.0,
        },
    )
    assert told.status_code == 201, told.text
    assert told.json()["value"] == pytest.approx(first["value"], rel=1e-12)


def test_expert_sweep_reports_an_optimal_rho_per_expert(as_admin, app):
    response = as_admin.post(f"{STUDIES}/expert-sweep", json={"iterations": 3, "phantom_seeds": 1})
    items = job_result(as_admin, app, response)["items"]
    assert [i["expert"] for i in items] == ["A", "B", "C", "D"]
    assert all(1 <= i["best_rho"] <= 10 and 0 <= i["best_value"] <= 3 for i in items)


def test_numerical_example_rollouts_meet_the_acceptance(as_instructor, app):
    demo = as_instructor.post(f"{DEMOS}/example")
    assert demo.status_code == 201, demo.text
    assert demo.json()["n_samples"] == 1001
    path = f"{DEMOS}/{demo.json()['id']}/rollouts"
    response = as_instructor.post(path, json={"kinds": ["regular", "optimised"]})
    assert response.status_code == 202, response.text  # a job, like the other simulations
    assert response.json()["kind"] == "robot.dmp-rollouts"
    again = as_instructor.post(path, json={"kinds": ["regular", "optimised"]})
    assert again.json()["id"] == response.json()["id"]  # asked again before it ran: one job
    body = job_result(as_instructor, app, response)
    summaries = {s["kind"]: s for s in body["summaries"]}
    assert summaries["optimised"]["position_rmse_m"] <= 0.002
    assert summaries["optimised"]["max_residual_m_per_s"] <= 1e-9
    assert summaries["regular"]["max_residual_m_per_s"] > 0.1
    assert body["demonstration_max_residual_m_per_s"] > 0.1
    assert set(body["figures"]) == {"path_3d", "traces", "residual"}
    assert body["figures"]["residual"]["layout"]["yaxis"]["type"] == "log"
    trajectory = body["trajectories"][1]
    assert np.allclose(np.linalg.norm(trajectory["quaternions"], axis=1), 1.0)


def csv_text(tmp_path, dt: float = 0.01) -> str:
    return write_numerical_example_csv(tmp_path / "demo.csv", dt).read_text()


def test_csv_demonstration_rolls_out_with_new_goal_and_tau(as_instructor, app, tmp_path):
    response = as_instructor.post(
        DEMOS,
        params={"name": "coarse"},
        content=csv_text(tmp_path),
        headers={"Content-Type": "text/csv"},
    )
    assert response.status_code == 201, response.text
    demo_id = response.json()["id"]
    detail = as_instructor.get(f"{DEMOS}/{demo_id}").json()
    assert detail["name"] == "coarse" and len(detail["t"]) == 101
    started = as_instructor.post(
        f"{DEMOS}/{demo_id}/rollouts",
        json={"kinds": ["optimised"], "goal": [1.0, 1.2, 0.1], "tau": 2.0, "figures": False},
    )
    rollout = job_result(as_instructor, app, started)
    end = rollout["trajectories"][0]
    assert end["t"][-1] == pytest.approx(2.0)
    assert np.allclose(end["positions"][-1], [1.0, 1.2, 0.1], atol=0.01)
    assert rollout["figures"] is None


def broken_csv(tmp_path, breaker) -> str:  # type: ignore[no-untyped-def]
    lines = csv_text(tmp_path).splitlines()
    rows = [line.split(",") for line in lines[1:]]
    breaker(rows)
    return "\n".join([lines[0], *(",".join(r) for r in rows)])


def set_cell(row: int, column: int, value: str):  # type: ignore[no-untyped-def]
    def breaker(rows: list[list[str]]) -> None:
        rows[row][column] = value

    return breaker


@pytest.mark.parametrize(
    ("breaker", "fragment"),
    [
        (set_cell(5, 1, "nan"), "NaN"),
        (set_cell(5, 0, "0.001"), "strictly increasing"),
        (set_cell(5, 7, "2.0"), "unit norm"),
        (set_cell(5, 2, "abc"), "line 7"),
        (lambda rows: rows.__delitem__(slice(3, None)), "at least"),
    ],
)
def test_malformed_csv_demonstrations_get_the_error_body(
    as_instructor, tmp_path, breaker, fragment
):
    response = as_instructor.post(
        DEMOS, content=broken_csv(tmp_path, breaker), headers={"Content-Type": "text/csv"}
    )
    assert_error(response, 422, "invalid_input", fragment)
    assert as_instructor.get(DEMOS).json()["total"] == 0


def test_json_demonstration_and_bad_rollout_settings(as_instructor, session):
    t = np.linspace(0.0, 1.0, 50)
    positions = np.column_stack([t, t**2, np.zeros_like(t)])
    quaternions = np.tile([0.0, 0.0, math.sin(0.1), math.cos(0.1)], (50, 1))
    body = {
        "name": "line",
        "t": t.tolist(),
        "positions": positions.tolist(),
        "quaternions": quaternions.tolist(),
    }
    created = as_instructor.post(DEMOS, json=body)
    assert created.status_code == 201, created.text
    rollouts = f"{DEMOS}/{created.json()['id']}/rollouts"
    assert_error(
        as_instructor.post(rollouts, json={"goal": [1.0, 2.0]}), 422, "invalid_input", "goal"
    )  # checked at once: no job is queued for settings that cannot run
    assert_error(as_instructor.post(rollouts, json={"tau": 0.001}), 422, "invalid_input", "tau")
    assert as_instructor.post(rollouts, json={"kinds": ["sideways"]}).status_code == 422
    assert session.scalar(select(func.count()).select_from(Job)) == 0
    missing = body | {"positions": positions[:, :2].tolist()}
    assert_error(as_instructor.post(DEMOS, json=missing), 422, "invalid_input", "positions")
    assert_error(
        as_instructor.post(DEMOS, content=b"t,x\n0,1\n", headers={"Content-Type": "text/csv"}),
        422,
        "invalid_input",
        "qw",
    )


def test_medium_experiment_reports_rates_with_intervals(as_instructor, app):
    response = as_instructor.post(
        "/api/v1/robot/medium/experiments",
        json={"seed": 1, "n_boundaries": 40, "n_training_traces": 60},
    )
    body = job_result(as_instructor, app, response)
    assert body["simulated"] and body["n_boundaries"] == 40
    for rate, (low, high) in (
        (body["open_loop_rate"], body["open_loop_ci"]),
        (body["closed_loop_rate"], body["closed_loop_ci"]),
    ):
        assert 0 <= low <= rate <= high <= 1
    assert "SIMULATED" in body["figure"]["layout"]["title"]["text"]
    too_few = as_instructor.post("/api/v1/robot/medium/experiments", json={"n_boundaries": 5})
    assert too_few.status_code == 422


def test_sawing_trajectories_figure(as_instructor):
    response = as_instructor.get(
        "/api/v1/robot/sawing/trajectories", params=[("rho", 1), ("rho", 10)]
    )
    assert response.status_code == 200, response.text
    names = {trace.get("name") for trace in response.json()["figure"]["data"]}
    assert {"rho = 1", "rho = 10"} <= names
    bad = as_instructor.get("/api/v1/robot/sawing/trajectories", params={"rho": 12})
    assert_error(bad, 422, "invalid_input", "rho")


def test_csv_upload_too_large_is_413(as_instructor, app):
    app.state.settings.max_upload_bytes = 100
    response = as_instructor.post(
        DEMOS, content=io.BytesIO(b"x" * 200).read(), headers={"Content-Type": "text/csv"}
    )
    assert response.status_code == 413
