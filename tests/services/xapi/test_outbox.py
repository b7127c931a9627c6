"""The xAPI outbox against a real LRS (ralph): statements written with their events, accepted
by the LRS, and delivered once each across an LRS outage. Both databases."""

from __future__ import annotations

import time
from collections.abc import Callable

from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker
from tests import factories
from tests.lrs import Ralph

from forceskill import reference_data
from forceskill.analysis import pipeline
from forceskill.services.accounts.access import ROLE_SCOPES, Principal
from forceskill.services.assessment import evidence_answers, fitting, ratings, reference_evidence
from forceskill.services.catalog.trials import excision_of, side_of
from forceskill.services.xapi import config as xapi_config
from forceskill.services.xapi import outbox, profile
from forceskill.services.xapi.config import XapiConfig
from forceskill.services.xapi.sender import deliver_once
from forceskill.storage.models import Expert, Incision, Trial, UserRole
from forceskill.storage.models_progression import FeedbackKind, ScheduleSource, TrialFeedback
from forceskill.storage.models_xapi import OutboxState, XapiStatement

from .conftest import SITE, lrs_config


def admin_of(world: factories.World) -> Principal:
    return Principal(world.admin, ROLE_SCOPES[UserRole.ADMIN], "session")


def rows(session: Session) -> list[XapiStatement]:
    session.expire_all()
    return list(session.scalars(select(XapiStatement).order_by(XapiStatement.id)))


def wait_until(condition: Callable[[], bool], what: str, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


def give_reference_profiles(session: Session, trial: Trial) -> None:
    """Replace the factory's toy incisions with a reference trial's, in newtons (fittable)."""
    trial.incisions.clear()
    session.flush()
    for index, row in enumerate(reference_data.load_trials()[1].profiles, start=1):
        force = [10.0 * float(f) for f in row]
        trial.incisions.append(
            Incision(index=index, excision_number=excision_of(index), side=side_of(index),
                     sample_rate_hz=30.0, force_n=force, force_normalised=[f / 10.0 for f in force])
        )  # fmt: skip
    session.flush()


def test_nothing_is_written_when_xapi_is_off(session, world):
    xapi_config.install(None)
    ratings.create_rating(
        session, admin_of(world), expert_id=world.expert.id, trial_id=world.trial.id, score=2.0
    )
    assert rows(session) == []


def test_a_statement_is_written_and_rolled_back_with_its_event(session_factory, world):
    xapi_config.install(lrs_config("http://127.0.0.1:9/xAPI/"))  # not sent in this test
    try:
        with session_factory() as session:
            ratings.create_rating(session, admin_of(world), expert_id=world.expert.id,
                                  trial_id=world.trial.id, score=2.0)  # fmt: skip
            assert len(rows(session)) == 1
            session.rollback()  # the rating is not stored: neither is its statement
            assert rows(session) == []
            rating = ratings.create_rating(session, admin_of(world), expert_id=world.expert.id,
                                           trial_id=world.trial.id, score=1.0)  # fmt: skip
            session.commit()
            [row] = rows(session)
            assert row.state is OutboxState.PENDING and row.subject_id == world.subject.id
            statement = row.statement
            assert statement["id"] == row.statement_id  # fixed at write time
            assert statement["verb"]["id"] == profile.VERB_SCORED
            assert statement["context"]["extensions"][profile.EXT_RATING] == rating.id
            assert statement["result"]["score"] == {"raw": 1.0, "min": 0.0, "max": 3.0,
                                                    "scaled": 1 / 3}  # fmt: skip
            assert statement["actor"]["account"] == {"homePage": SITE, "name": "S01"}
            ratings.update_rating(session, admin_of(world), rating.id,
                                  changes={"comment": "steadier"})  # fmt: skip
            assert len(rows(session)) == 1  # a comment alone is no new score
    finally:
        xapi_config.install(None)


def test_the_lrs_accepts_the_profiles_statements(session, session_factory, world, xapi_on, ralph):
    row = fitting.build_reference_model(session, None)
    model = pipeline.ReferenceModel.from_dict(row.data)
    row.evidence = reference_evidence.compute(model, lambda *_: 0)  # as its job stores it
    give_reference_profiles(session, world.trial)
    session.add(TrialFeedback(trial_id=world.trial.id, kind=FeedbackKind.NONE,
                              source=ScheduleSource.RETENTION, retention_test=True))  # fmt: skip
    session.flush()
    outcome = fitting.fit_trial(session, world.trial)
    fitting.fit_trial(session, world.trial)  # a re-analysis is no second completion
    wide = Expert(code="W", name="Expert W", scale_max=5)
    session.add(wide)
    session.flush()
    ratings.create_rating(session, admin_of(world), expert_id=wide.id, trial_id=world.trial.id,
                          score=2.4, raw_score=4.0, raw_scale_max=5.0)  # fmt: skip
    session.commit()
    written = rows(session)
    assert [r.verb for r in written] == ["completed", "scored"]

    assert deliver_once(session_factory, xapi_on) == 2
    assert {r.state for r in rows(session)} == {OutboxState.SENT}
    [completed] = ralph.with_id(written[0].statement_id)
    assert completed["verb"]["id"] == profile.VERB_COMPLETED
    assert completed["object"]["definition"]["type"] == profile.TYPE_RETENTION_TEST
    assert completed["object"]["id"] == f"{SITE}trial?id={world.trial.id}"
    extensions = completed["result"]["extensions"]
    assert extensions[profile.EXT_FEATURES] == outcome.analysis["features"]
    predictions = extensions[profile.EXT_PREDICTIONS]
    parameters = outcome.analysis["parameters"]
    answers = evidence_answers.trial_answers(session, row, parameters)["targets"]
    assert set(predictions) == set(answers) == {"A", "B", "C", "D", "consensus"}
    # a score only where the evidence calls the target reliable: the consensus (Holm p 0.042)
    assert {t for t, p in predictions.items() if p["reliable"]} == {"consensus"}
    assert all(predictions[t]["score"] is None for t in "ABCD")
    assert predictions["consensus"]["score"] is not None
    for target, answer in answers.items():
        assert predictions[target]["score"] == answer["score"]
        assert (predictions[target]["low"], predictions[target]["high"]) == (
            answer["low"], answer["high"])  # fmt: skip
    context = completed["context"]["extensions"]
    assert context[profile.EXT_FEEDBACK] == "none"
    assert context[profile.EXT_REFERENCE] == outcome.analysis["reference_version"]
    [scored] = ralph.with_id(written[1].statement_id)
    ralph.validate([completed, scored])  # and the strict xAPI model holds for both
    assert scored["result"]["extensions"][profile.EXT_RAW_SCORE] == {"score": 4.0, "max": 5.0}
    assert scored["context"]["instructor"]["account"]["name"] == "expert:W"


def test_a_statement_the_lrs_refuses_is_kept_and_not_resent(
    session, session_factory, world, xapi_on: XapiConfig, ralph
):
    def broken(statement_id, at, site):  # an actor without an identifier: invalid xAPI
        return profile.scored(statement_id, at, site, subject_code="S01", cohort=(1, "c"),
                              trial=(1, "t", False), expert=("X", "x"), rating_id=1,
                              score=1.0, scale=(0.0, 3.0), raw=None) | {
            "actor": {"objectType": "Agent", "name": "nobody"}}  # fmt: skip

    outbox.add(session, "scored", world.subject.id, broken)
    session.commit()
    assert deliver_once(session_factory, xapi_on) == 0
    [row] = rows(session)
    assert row.state is OutboxState.REJECTED and row.last_error.startswith("HTTP 422")
    assert deliver_once(session_factory, xapi_on) == 0
    assert rows(session)[0].attempts == 1  # never sent again
    assert ralph.statements() == []


def test_an_lrs_outage_then_recovery_delivers_each_statement_once(
    session: Session, session_factory: sessionmaker[Session], world, xapi_on, ralph: Ralph
):
    ralph.stop()
    principal = admin_of(world)
    for trial in (world.trial, world.other_trial):
        ratings.create_rating(session, principal, expert_id=world.expert.id, trial_id=trial.id,
                              score=2.0)  # fmt: skip
    session.commit()
    assert deliver_once(session_factory, xapi_on) == 0  # the LRS is down
    failed = rows(session)
    assert [r.state for r in failed] == [OutboxState.PENDING] * 2
    assert all(r.attempts == 1 and r.last_error for r in failed)
    assert all(r.next_attempt_at > r.created_at for r in failed)  # backed off
    wait_until(lambda: deliver_once(session_factory, xapi_on) == 0 and
               all(r.attempts >= 2 for r in rows(session)), "a retry while down")  # fmt: skip

    ralph.start()
    wait_until(lambda: deliver_once(session_factory, xapi_on) >= 0 and
               all(r.state is OutboxState.SENT for r in rows(session)), "delivery")  # fmt: skip
    stored = [s["id"] for s in ralph.statements()]
    assert sorted(stored) == sorted(r.statement_id for r in rows(session))  # each exactly once
    assert deliver_once(session_factory, xapi_on) == 0  # nothing left to send


def test_back_off_doubles_up_to_ten_minutes():
    config = lrs_config("http://127.0.0.1:9/xAPI/", backoff_s=2.0)
    assert [config.backoff_after(n) for n in (1, 2, 3, 4)] == [2.0, 4.0, 8.0, 16.0]
    assert config.backoff_after(30) == 600.0
