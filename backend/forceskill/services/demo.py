"""The demo site: reference cohort, an admin, an instructor rating as an expert of their own,
and a trainee with their subject."""

from __future__ import annotations

from dataclasses import dataclass, field

from sqlalchemy import select
from sqlalchemy.orm import Session

from forceskill.services.accounts.access import ROLE_SCOPES, Principal
from forceskill.services.accounts.security import new_password
from forceskill.services.accounts.users import create_user
from forceskill.services.assessment.expert_links import link_expert, link_of
from forceskill.services.assessment.ratings import create_expert
from forceskill.services.assessment.reference_cohort import import_reference
from forceskill.services.catalog.cohorts import assign_instructor
from forceskill.services.instruments import calibration
from forceskill.services.instruments.instruments import create_instrument
from forceskill.storage.models import (
    Cohort,
    Expert,
    ExpertLink,
    Instrument,
    Subject,
    SubjectRole,
    User,
    UserRole,
)

DEMO_COHORT = "Demo cohort"
DEMO_INSTRUMENT = "EMU-0001"  # the serial number scalpel-emu reports
DEMO_SUBJECT = "DEMO-01"
DEMO_ACCOUNTS = (
    ("admin@forceskill.local", "Demo admin", UserRole.ADMIN),
    ("instructor@forceskill.local", "Demo instructor", UserRole.INSTRUCTOR),
    ("trainee@forceskill.local", "Demo trainee", UserRole.TRAINEE),
)
# The demo instructor's own expert, never one of the shipped cohort's (whose Table A.1 ratings
# stay as published); on 0-5 like expert B, so the trial page shows the conversion to 0-3.
DEMO_EXPERT = ("DEMO", "Demo instructor", 5)


@dataclass
class DemoSetup:
    """What the demo created: new accounts' passwords (shown once) and the import counts."""

    new_passwords: dict[str, str] = field(default_factory=dict)
    trials_added: int = 0


def ensure_demo(session: Session, reference_force_n: float) -> DemoSetup:
    """Create what is missing; existing accounts keep their passwords (never printed again)."""
    setup = DemoSetup()
    summary = import_reference(session, None, reference_force_n)
    setup.trials_added = summary.trials_added
    users: dict[UserRole, User] = {}
    for email, name, role in DEMO_ACCOUNTS:
        user = session.scalar(select(User).where(User.email == email))
        if user is None:
            password = new_password()
            user = create_user(
                session, None, email=email, display_name=name, role=role, password=password
            )
            setup.new_passwords[email] = password
        users[role] = user
    demo_cohort = session.scalar(select(Cohort).where(Cohort.name == DEMO_COHORT))
    if demo_cohort is None:
        demo_cohort = Cohort(name=DEMO_COHORT, description="Trainees of the demo site.")
        session.add(demo_cohort)
        session.flush()
    reference = session.get_one(Cohort, summary.cohort_id)
    for cohort in (reference, demo_cohort):
        assign_instructor(session, None, cohort, users[UserRole.INSTRUCTOR])
    if session.scalar(select(Subject).where(Subject.code == DEMO_SUBJECT)) is None:
        session.add(
            Subject(
                code=DEMO_SUBJECT,
                cohort_id=demo_cohort.id,
                role=SubjectRole.STUDENT,
                user_id=users[UserRole.TRAINEE].id,
            )
        )
    if session.scalar(select(Instrument).where(Instrument.serial == DEMO_INSTRUMENT)) is None:
        _add_demo_instrument(session, users[UserRole.ADMIN])
    _link_demo_instructor(session, users[UserRole.ADMIN], users[UserRole.INSTRUCTOR])
    session.flush()
    return setup


def _link_demo_instructor(session: Session, admin: User, instructor: User) -> None:
    """The demo admin creates the demo expert and links the instructor to it (both audited),
    unless the instructor already rates as an expert or another account rates as that one."""
    if link_of(session, instructor) is not None:
        return
    principal = Principal(user=admin, scopes=ROLE_SCOPES[UserRole.ADMIN], via="session")
    code, name, scale_max = DEMO_EXPERT
    expert = session.scalar(select(Expert).where(Expert.code == code))
    if expert is None:
        expert = create_expert(session, principal, code=code, name=name, scale_max=scale_max)
    elif session.get(ExpertLink, expert.id) is not None:
        return  # an admin gave the demo expert to another account: theirs to keep
    link_expert(session, principal, expert.id, instructor.id)


def _add_demo_instrument(session: Session, admin: User) -> None:
    """The emulated scalpel, calibrated by a simulated load test (marked simulated)."""
    principal = Principal(user=admin, scopes=ROLE_SCOPES[UserRole.ADMIN], via="session")
    instrument = create_instrument(
        session,
        principal,
        serial=DEMO_INSTRUMENT,
        name="Emulated scalpel",
        description="scalpel-emu, the firmware core running on this computer (no hardware).",
    )
    test_plan = calibration.plan()
    calibration.run_load_test(
        session,
        principal,
        instrument.id,
        test_plan=test_plan,
        steps=calibration.simulated_readings(test_plan, seed=0),
        source="simulated",
        note="Demo: simulated load test of the emulated scalpel.",
    )
