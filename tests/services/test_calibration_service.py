"""The load-test use case: plan order, recording, fitting, storing with the report, audit."""

from __future__ import annotations

import pytest
from sqlalchemy import func, select

from forceskill.instrument.calibration import NOMINAL_SENSITIVITY, simulate_load_test
from forceskill.services.accounts.access import ROLE_SCOPES, Principal
from forceskill.services.errors import Conflict, Forbidden, InvalidInput, NotFound
from forceskill.services.instruments import calibration, instruments
from forceskill.storage.models import AuditEntry, Calibration

MASSES = (0.1, 0.2, 0.3, 0.4, 0.5)


def principal(user) -> Principal:  # type: ignore[no-untyped-def]
    return Principal(user=user, scopes=ROLE_SCOPES[user.role], via="session")


@pytest.fixture
def instructor(world) -> Principal:  # type: ignore[no-untyped-def]
    return principal(world.instructor)


@pytest.fixture
def scalpel(session, instructor):  # type: ignore[no-untyped-def]
    return instruments.create_instrument(session, instructor, serial="SC-1", name="Scalpel one")


def steps_of(test) -> list[calibration.StepReadings]:  # type: ignore[no-untyped-def]
    return [
        calibration.StepReadings(s.mass_kg, s.direction, tuple(s.readings.tolist()))
        for s in test.steps
    ]


def count(session, model) -> int:  # type: ignore[no-untyped-def]
    return session.scalar(select(func.count()).select_from(model))


def test_plan_loads_ascending_then_unloads():
    test_plan = calibration.plan((0.3, 0.1, 0.2), readings_per_step=4)
    assert [(s.mass_kg, s.direction) for s in test_plan.steps] == [
        (0.1, "loading"),
        (0.2, "loading"),
        (0.3, "loading"),
        (0.2, "unloading"),
        (0.1, "unloading"),
    ]
    assert {s.readings_needed for s in test_plan.steps} == {4}


@pytest.mark.parametrize(
    ("masses", "readings"), [((0.1,), 10), ((0.1, 0.1), 10), ((-0.1, 0.2), 10), (MASSES, 1)]
)
def test_bad_plan_is_invalid_input(masses, readings):
    with pytest.raises(InvalidInput):
        calibration.plan(masses, readings)


def test_load_test_stores_fit_report_and_readings(session, instructor, scalpel, world):
    test_plan = calibration.plan(MASSES, 6)
    truth = simulate_load_test(sensitivity=2000.0, offset=150.0, masses=MASSES, seed=3,
                               readings_per_step=6)  # fmt: skip
    stored = calibration.run_load_test(
        session, instructor, scalpel.id, test_plan=test_plan, steps=steps_of(truth)
    )
    row = session.get(Calibration, stored.row.id)
    assert row.sensitivity_counts_per_n == pytest.approx(2000.0, rel=0.02)
    assert row.offset_counts == pytest.approx(150.0, abs=30.0)
    assert row.hysteresis_pct_fs == pytest.approx(3.9, abs=1.0)
    assert row.full_scale_n == pytest.approx(0.5 * 9.80665)
    assert row.load_test["source"] == "operator"
    assert [s["readings"] for s in row.load_test["steps"]] == [
        list(s.readings) for s in steps_of(truth)
    ]
    assert calibration.report_of(row)["n_readings"] == 6 * len(test_plan.steps)
    actions = session.scalars(
        select(AuditEntry.action).where(AuditEntry.entity == "calibration")
    ).all()
    assert set(actions) == {"create", "load_test"}
    again = calibration.stored_load_test(session, instructor, scalpel.id, row.id)
    assert again.calibration.sensitivity_counts_per_n == row.sensitivity_counts_per_n
    assert len(again.test.steps) == len(test_plan.steps)


def test_simulated_readings_follow_the_plan_and_fit_the_thesis_unit(session, instructor, scalpel):
    test_plan = calibration.plan(readings_per_step=10)
    readings = calibration.simulated_readings(test_plan, seed=1)
    assert [(r.mass_kg, r.direction) for r in readings] == [
        (s.mass_kg, s.direction) for s in test_plan.steps
    ]
    stored = calibration.run_load_test(
        session, instructor, scalpel.id, test_plan=test_plan, steps=readings, source="simulated"
    )
    assert stored.row.sensitivity_counts_per_n == pytest.approx(NOMINAL_SENSITIVITY, rel=0.01)
    assert calibration.source_of(stored.row) == "simulated"


def test_loading_only_plan_has_no_hysteresis(session, instructor, scalpel):
    test_plan = calibration.plan(MASSES, 3, unload=False)
    readings = calibration.simulated_readings(test_plan)
    assert {r.direction for r in readings} == {"loading"}
    stored = calibration.run_load_test(
        session, instructor, scalpel.id, test_plan=test_plan, steps=readings
    )
    assert stored.row.hysteresis_pct_fs is None


def _bad_steps(kind: str, good: list[calibration.StepReadings]) -> list:  # type: ignore[type-arg]
    first = good[0]
    if kind == "short":
        return [calibration.StepReadings(first.mass_kg, first.direction, first.readings[:-1])]
    if kind == "wrong mass":
        return [calibration.StepReadings(9.0, first.direction, first.readings), *good[1:]]
    if kind == "wrong direction":
        return [calibration.StepReadings(first.mass_kg, "unloading", first.readings), *good[1:]]
    if kind == "incomplete":
        return good[:-1]
    if kind == "extra":
        return [*good, good[-1]]
    if kind == "flat":
        return [calibration.StepReadings(s.mass_kg, s.direction, (5.0, 6.0, 5.5)) for s in good]
    raise AssertionError(kind)


@pytest.mark.parametrize(
    "kind", ["short", "wrong mass", "wrong direction", "incomplete", "extra", "flat"]
)
def test_bad_readings_change_nothing(session, instructor, scalpel, kind):
    test_plan = calibration.plan(MASSES, 3)
    good = list(calibration.simulated_readings(test_plan))
    before = (count(session, Calibration), count(session, AuditEntry))
    with pytest.raises(InvalidInput):
        calibration.run_load_test(
            session, instructor, scalpel.id, test_plan=test_plan, steps=_bad_steps(kind, good)
        )
    assert (count(session, Calibration), count(session, AuditEntry)) == before


def test_trainee_may_not_calibrate(session, world, scalpel):
    test_plan = calibration.plan(MASSES, 3)
    with pytest.raises(Forbidden):
        calibration.run_load_test(
            session,
            principal(world.trainee),
            scalpel.id,
            test_plan=test_plan,
            steps=calibration.simulated_readings(test_plan),
        )


def test_unknown_instrument_and_manual_calibration_are_not_found(session, instructor, scalpel):
    with pytest.raises(NotFound):
        calibration.stored_load_test(session, instructor, scalpel.id + 999, 1)
    manual = instruments.add_calibration(
        session, instructor, scalpel.id, sensitivity_counts_per_n=3000.0, offset_counts=0.0
    )
    assert calibration.source_of(manual) == "manual"
    assert calibration.report_of(manual) is None
    with pytest.raises(Conflict, match="without a load test"):
        calibration.stored_load_test(session, instructor, scalpel.id, manual.id)
