"""Rho studies: resume across a rebuilt app on the same SQLite file, objectives, access."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from tests import factories
from tests.conftest import login_client
from tests.databases import new_migrated_sqlite

from forceskill.api.app import create_app
from forceskill.robot.bayesopt import BayesianOptimiser, BayesOptSettings
from forceskill.services.accounts.access import ROLE_SCOPES, Principal
from forceskill.services.catalog.trials import excision_of, side_of
from forceskill.services.errors import Forbidden, InvalidInput, NotFound
from forceskill.services.robot import studies
from forceskill.services.robot.objectives import simulated_trial
from forceskill.settings import Settings
from forceskill.storage.engine import make_engine, make_session_factory
from forceskill.storage.models import Incision, Trial, TrialStatus, UserRole

EMAIL = "robotics@test.local"


def objective(rho: float) -> float:
    """A made-up measured objective with its maximum at rho = 4."""
    return -((rho - 4.0) ** 2) + 0.1 * np.sin(3 * rho)


def start_server(settings: Settings) -> tuple[object, TestClient]:
    app = create_app(settings)
    return app, login_client(app, EMAIL)


def test_study_resumes_after_a_restart_with_the_same_next_ask(tmp_path: Path):
    url = f"sqlite:///{tmp_path / 'robot.db'}"
    new_migrated_sqlite(url)
    engine = make_engine(url)
    with make_session_factory(engine)() as session:
        factories.user(session, EMAIL, UserRole.INSTRUCTOR)
        session.commit()
    engine.dispose()
    settings = Settings(database_url=url, secret_key="restart-secret-" + "y" * 32)
    body = {"name": "restart", "mode": "robot", "objective": "feature", "target": "energy"}
    twin = BayesianOptimiser(BayesOptSettings(), seed=7)

    app, client = start_server(settings)
    study = client.post("/api/v1/robot/studies", json=body | {"seed": 7}).json()
    ask = f"/api/v1/robot/studies/{study['id']}/ask"
    tell = f"/api/v1/robot/studies/{study['id']}/tell"
    for _ in range(2):
        rho = client.post(ask).json()["rho"]
        assert rho == twin.ask()
        client.post(tell, json={"value": objective(rho)})
        twin.tell(rho, objective(rho))
    pending = client.post(ask).json()
    client.close()
    app.state.engine.dispose()  # type: ignore[attr-defined]

    app, client = start_server(settings)
    assert client.post(ask).json() == pending
    assert pending["rho"] == twin.ask()
    for _ in range(3):
        rho = client.post(ask).json()["rho"]
        assert rho == twin.ask()
        client.post(tell, json={"value": objective(rho)})
        twin.tell(rho, objective(rho))
    read = client.get(f"/api/v1/robot/studies/{study['id']}").json()
    assert read["iteration"] == 5
    assert (read["best_rho"], read["best_value"]) == twin.best
    history = client.get(f"/api/v1/robot/studies/{study['id']}/history").json()
    assert [p["next_rho"] for p in history["iterations"]] == [p.next_rho for p in twin.history()]
    client.close()
    app.state.engine.dispose()  # type: ignore[attr-defined]


def principal_of(user) -> Principal:  # type: ignore[no-untyped-def]
    return Principal(user, ROLE_SCOPES[user.role], "session")


def test_studies_of_another_instructor_are_not_found(session, world):
    owner = principal_of(world.instructor)
    study = studies.create_study(
        session, owner, name="mine", mode="robot", objective="expert", target="c"
    )
    assert study.target == "C"
    other = principal_of(factories.user(session, "second@test.local", UserRole.INSTRUCTOR))
    with pytest.raises(NotFound, match=f"^no study with id {study.id}$"):
        studies.get_study(session, other, study.id)
    assert studies.list_studies(session, other).total == 0
    assert studies.get_study(session, principal_of(world.admin), study.id) is study
    with pytest.raises(Forbidden, match="robot"):
        studies.create_study(
            session,
            principal_of(world.trainee),
            name="x",
            mode="robot",
            objective="feature",
            target="energy",
        )


def simulated_subject_trial(session, subject, rho: float) -> Trial:  # type: ignore[no-untyped-def]
    """A trial whose incisions are the phantom's forces at rho (normalised by 1 N)."""
    forces = simulated_trial(rho, phantom_seed=4)
    trial = Trial(
        label=f"{subject.code}-sim",
        subject_id=subject.id,
        attempt=9,
        status=TrialStatus.COMPLETE,
        sample_rate_hz=30.0,
        reference_force_n=1.0,
    )
    for index, force in enumerate(forces.tolist(), start=1):
        trial.incisions.append(
            Incision(
                index=index,
                excision_number=excision_of(index),
                side=side_of(index),
                sample_rate_hz=30.0,
                force_n=force,
                force_normalised=force,
            )
        )
    session.add(trial)
    session.flush()
    return trial


def test_similarity_objective_is_highest_near_the_subjects_own_forces(session, world):
    subject = world.other_subject
    session.delete(world.other_trial)
    simulated_subject_trial(session, subject, rho=3.0)
    admin = principal_of(world.admin)
    study = studies.create_study(
        session,
        admin,
        name="like S02",
        mode="robot",
        objective="similarity",
        subject_id=subject.id,
    )
    assert study.target == subject.code
    assert set(study.objective_spec["features"]) >= {"smoothness", "energy"}
    same = studies.tell(
        session,
        admin,
        study,
        rho=3.0,
        force_profiles=simulated_trial(3.0, phantom_seed=4).tolist(),
        unit="newton",
        reference_force_n=1.0,
    )
    assert same.value == pytest.approx(0.0, abs=1e-9)
    other = studies.tell(
        session,
        admin,
        study,
        rho=9.5,
        force_profiles=simulated_trial(9.5, phantom_seed=4).tolist(),
        unit="normalised",
    )
    assert other.value < same.value
    instructor = principal_of(world.instructor)
    with pytest.raises(NotFound, match=f"^no subject with id {subject.id}$"):
        studies.create_study(
            session,
            instructor,
            name="x",
            mode="robot",
            objective="similarity",
            subject_id=subject.id,
        )


def test_similarity_target_skips_a_trial_that_cannot_be_analysed(session, world):
    """Issue 10 finding 15 at subject level: one unfittable trial is skipped, not fatal."""
    subject = world.other_subject
    session.delete(world.other_trial)
    simulated_subject_trial(session, subject, rho=3.0)
    # Two 3-sample incisions: the upload the finding describes, which no HMM can be fitted to.
    broken = factories.trial(session, subject, attempt=2, n_incisions=0)
    broken.incisions.extend(
        Incision(
            index=index,
            excision_number=excision_of(index),
            side=side_of(index),
            sample_rate_hz=30.0,
            force_n=[0.1, 0.2, 0.1],
            force_normalised=[0.1, 0.2, 0.1],
        )
        for index in (1, 2)
    )
    session.flush()
    study = studies.create_study(
        session,
        principal_of(world.admin),
        name="like S02 with a broken upload",
        mode="robot",
        objective="similarity",
        subject_id=subject.id,
    )
    assert study.target == subject.code


def test_simulated_study_matches_the_offline_study(session, world):
    principal = principal_of(world.instructor)
    study = studies.create_study(
        session,
        principal,
        name="sim",
        mode="simulated",
        objective="feature",
        target="smoothness",
        seed=2,
        phantom_seeds=1,
        max_iterations=4,
    )
    stored = [studies.store_simulated(session, principal, study, studies.plan_simulated(study))
              for _ in range(4)]  # fmt: skip
    offline = studies.offline_study("feature", "smoothness", iterations=4, seed=2, phantom_seeds=1)
    assert [(o.rho, o.value) for o in stored] == [
        (o["rho"], o["value"]) for o in offline["observations"]
    ]
    assert offline["simulated"] and offline["label"].startswith("SIMULATED")


def test_a_simulated_iteration_overtaken_by_an_ask_is_not_stored(session, world):
    """A run computes an iteration from a snapshot; if the study changed before it is stored
    (here an ask stored a pending rho), nothing is stored and planning again continues."""
    principal = principal_of(world.instructor)
    study = studies.create_study(
        session, principal, name="sim", mode="simulated", objective="feature",
        target="smoothness", seed=2, phantom_seeds=1, max_iterations=3,
    )  # fmt: skip
    step = studies.plan_simulated(study)
    asked = studies.ask(session, study)
    assert studies.store_simulated(session, principal, study, step) is None
    assert study.observations == [] and study.state["observations"] == []
    again = studies.store_simulated(session, principal, study, studies.plan_simulated(study))
    assert again is not None and again.rho == asked.rho == step.rho
    assert again.iteration == 1 and len(study.state["observations"]) == 1


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"max_iterations": 0}, "max_iterations"),
        ({"phantom_seeds": 99}, "phantom_seeds"),
        ({"n_initial": 0}, "n_initial"),
        ({"name": "  "}, "name"),
    ],
)
def test_bad_study_settings(session, world, kwargs, fragment):
    principal = principal_of(world.instructor)
    arguments = {"name": "s", "mode": "robot", "objective": "feature", "target": "energy"}
    with pytest.raises(InvalidInput, match=fragment):
        studies.create_study(session, principal, **(arguments | kwargs))
