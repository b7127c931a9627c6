"""Robot lab services: demonstration parsing and validation, DMP rollouts, the medium experiment."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from tests import factories

from forceskill.services.accounts.access import ROLE_SCOPES, Principal
from forceskill.services.errors import Forbidden, InvalidInput, NotFound
from forceskill.services.robot import lab
from forceskill.services.robot.dmp import write_numerical_example_csv
from forceskill.storage.models import UserRole


def principal_of(user) -> Principal:  # type: ignore[no-untyped-def]
    return Principal(user, ROLE_SCOPES[user.role], "session")


@pytest.fixture
def example_csv(tmp_path: Path) -> str:
    return write_numerical_example_csv(tmp_path / "DEMO.csv", dt=0.01).read_text()


def replace_cell(text: str, row: int, column: int, value: str) -> str:
    lines = text.splitlines()
    cells = lines[row].split(",")
    cells[column] = value
    lines[row] = ",".join(cells)
    return "\n".join(lines)


def test_csv_round_trip_of_the_numerical_example(example_csv):
    trajectory = lab.parse_demonstration_csv(example_csv)
    assert trajectory.t.shape == (101,)
    assert trajectory.positions[-1] == pytest.approx([0.0, 1.0, 0.0], abs=1e-12)
    assert np.allclose(np.linalg.norm(trajectory.quaternions, axis=1), 1.0)


@pytest.mark.parametrize(
    ("row", "column", "value", "fragment"),
    [
        (4, 2, "nan", "NaN"),
        (4, 0, "0.0", "strictly increasing"),
        (4, 4, "0.9", "unit norm"),
        (4, 3, "", "line 5"),
    ],
)
def test_malformed_csv_is_refused_with_a_clear_message(example_csv, row, column, value, fragment):
    with pytest.raises(InvalidInput, match=fragment):
        lab.parse_demonstration_csv(replace_cell(example_csv, row, column, value))


def test_csv_structure_errors(example_csv):
    header, *rows = example_csv.splitlines()
    with pytest.raises(InvalidInput, match="qw"):
        lab.parse_demonstration_csv(header.replace(",qw", ",w") + "\n" + "\n".join(rows))
    with pytest.raises(InvalidInput, match="no samples"):
        lab.parse_demonstration_csv(header + "\n")
    with pytest.raises(InvalidInput, match="at least 16 samples"):
        lab.parse_demonstration_csv("\n".join([header, *rows[:5]]))


def test_rollouts_generalise_goal_and_tau(session, world, example_csv):
    principal = principal_of(world.instructor)
    trajectory = lab.parse_demonstration_csv(example_csv)
    row = lab.create_demonstration(session, principal, "coarse", trajectory)
    experiment = lab.run_rollouts(row, ["optimised"], goal=[0.5, 1.5, 0.0], tau=2.0)
    (rollout,) = experiment.rollouts
    assert rollout.t[-1] == pytest.approx(2.0)
    assert rollout.positions[-1] == pytest.approx([0.5, 1.5, 0.0], abs=0.02)
    assert rollout.max_residual_m_per_s <= 1e-9
    nominal = lab.run_rollouts(row, ["regular", "optimised"]).rollouts
    assert nominal[0].max_residual_m_per_s > 0.1
    assert nominal[1].position_rmse_m < 0.01


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"kinds": ["sideways"]}, "kinds"),
        ({"kinds": []}, "kinds"),
        ({"start": [0.0, 1.0]}, "start"),
        ({"goal": [0.0, float("nan"), 0.0]}, "goal"),
        ({"tau": -1.0}, "tau"),
        ({"tau": 1000.0}, "steps"),
        ({"tau": 5e-324}, "shorter than 10 steps"),
        ({"dt": 1.0}, "dt"),
    ],
)
def test_bad_rollout_settings(session, world, example_csv, kwargs, fragment):
    principal = principal_of(world.instructor)
    trajectory = lab.parse_demonstration_csv(example_csv)
    row = lab.create_demonstration(session, principal, "coarse", trajectory)
    with pytest.raises(InvalidInput, match=fragment):
        lab.run_rollouts(row, **kwargs)


def test_demonstrations_belong_to_their_owner(session, world):
    owner = principal_of(world.instructor)
    row = lab.create_numerical_example(session, owner, dt=0.01)
    assert row.source == "example" and row.n_samples == 101
    other = principal_of(factories.user(session, "third@test.local", UserRole.INSTRUCTOR))
    with pytest.raises(NotFound, match=f"^no demonstration with id {row.id}$"):
        lab.get_demonstration(session, other, row.id)
    assert lab.list_demonstrations(session, other).total == 0
    assert lab.get_demonstration(session, principal_of(world.admin), row.id) is row
    with pytest.raises(Forbidden):
        lab.create_numerical_example(session, principal_of(world.trainee))


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [({"n_boundaries": 10}, "n_boundaries"), ({"n_training_traces": 5}, "n_training_traces")],
)
def test_medium_experiment_bounds(kwargs, fragment):
    with pytest.raises(InvalidInput, match=fragment):
        lab.medium_experiment(**kwargs)
