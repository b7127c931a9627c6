"""The statements of progression (issue 27 item 1 on issue 24): reaching proficiency, relapsing,
and a retention test, written with their stored events and accepted by a real LRS (ralph), once
each, however often the trials are judged again. Both databases."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session
from tests import factories
from tests.lrs import Ralph

from forceskill import reference_data
from forceskill.analysis import pipeline
from forceskill.services.assessment import fitting, reference_evidence
from forceskill.services.assessment.proficiency_standard import StandardMethod
from forceskill.services.catalog.trials import excision_of, side_of
from forceskill.services.progression import criteria, outcomes
from forceskill.services.progression.criteria import CriterionInput, ScorePart
from forceskill.services.xapi import profile
from forceskill.services.xapi.sender import deliver_once
from forceskill.storage.models import Incision, Trial
from forceskill.storage.models_criteria import ProgressionEvent
from forceskill.storage.models_progression import FeedbackKind, ScheduleSource, TrialFeedback

from .conftest import SITE
from .test_outbox import admin_of, rows

# copies of reference trials: the pre-specified 1-NN answers their consensus, 2.25 and 0.0
GOOD, BAD = "E", "F"


def rule(limit: float) -> CriterionInput:
    """Success at a predicted consensus of 2 or more; proficient after 2 in a row."""
    return CriterionInput(
        score=ScorePart(2.0, False), features=None, combine="all", streak=2, acceptable=0.1,
        unacceptable=0.5, limit=limit, alpha=None, horizon=None, gaussian=None,
        gaussian_limit=None, stuck_window=3,
    )  # fmt: skip


def fitted(
    session: Session, world: factories.World, attempt: int, label: str, retention: bool = False
) -> Trial:
    """A trial of the subject S01 holding ``label``'s reference profiles (newtons), fitted;
    recorded as a retention test (feedback off) with ``retention``."""
    trial = factories.trial(session, world.subject, attempt, n_incisions=0)
    if retention:
        feedback = TrialFeedback(trial_id=trial.id, kind=FeedbackKind.NONE,
                                 source=ScheduleSource.RETENTION, retention_test=True)  # fmt: skip
        session.add(feedback)
    source = next(t for t in reference_data.load_trials() if t.label == label)
    for index, profile_row in enumerate(source.profiles, start=1):
        force = [10.0 * float(f) for f in profile_row]
        trial.incisions.append(
            Incision(index=index, excision_number=excision_of(index), side=side_of(index),
                     sample_rate_hz=30.0, force_n=force, force_normalised=[f / 10.0 for f in force])
        )  # fmt: skip
    session.flush()
    fitting.fit_trial(session, trial)
    session.commit()
    return trial


def test_proficiency_relapse_and_retention_reach_the_lrs_once_each(
    session, session_factory, world, xapi_on, ralph: Ralph, settings
):
    row = fitting.build_reference_model(session, None)
    model = pipeline.ReferenceModel.from_dict(row.data)
    row.evidence = reference_evidence.compute(model, lambda *_: 0)  # as its job stores it
    site = StandardMethod.of(settings)
    admin = admin_of(world)
    first = criteria.set_criterion(session, admin, world.cohort.id, rule(2.0), site)
    session.commit()
    trials = [fitted(session, world, n, label) for n, label in enumerate([GOOD, GOOD, BAD], 10)]
    fitting.fit_trial(session, trials[1])  # judged again: no second proficiency
    session.commit()
    retention = fitted(session, world, 14, BAD, retention=True)  # outside the practice sequence
    trials.append(fitted(session, world, 15, BAD))  # 1.61 + 1.61 past the limit 2: relapsed
    outcomes.assess_unjudged(session, admin, world.cohort.id)
    session.commit()
    second = criteria.set_criterion(session, admin, world.cohort.id, rule(3.0), site)
    session.commit()

    written = rows(session)
    assert [r.verb for r in written if r.verb != "completed"] == ["mastered", "relapsed"] * 2
    assert sum(r.verb == "completed" for r in written) == 5
    assert deliver_once(session_factory, xapi_on) == len(written)
    stored = ralph.statements()
    assert sorted(s["id"] for s in stored) == sorted(r.statement_id for r in written)  # once each
    ralph.validate(stored)  # and the strict xAPI model holds for every one
    by_id = {s["id"]: s for s in stored}
    events = list(session.scalars(select(ProgressionEvent).order_by(ProgressionEvent.id)))
    progression = [by_id[r.statement_id] for r in written if r.verb in ("mastered", "relapsed")]
    for statement, event, version in zip(
        progression, events, (first, first, second, second), strict=True
    ):
        context = statement["context"]["extensions"]
        assert context[profile.EXT_EVENT] == event.id
        assert context[profile.EXT_CRITERION]["version"] == version["version"]
        assert statement["object"]["id"] == f"{SITE}trial?id={event.trial_id}"
        assert statement["actor"]["account"] == {"homePage": SITE, "name": "S01"}
    mastered, relapsed = progression[:2]
    assert mastered["verb"]["id"] == profile.VERB_MASTERED
    assert mastered["object"]["id"] == f"{SITE}trial?id={trials[1].id}"
    assert mastered["result"] == {"success": True, "extensions": {profile.EXT_PRACTICE_TRIAL: 2}}
    assert relapsed["verb"]["id"] == profile.VERB_RELAPSED
    assert relapsed["object"]["id"] == f"{SITE}trial?id={trials[3].id}"
    cusum = relapsed["result"]["extensions"][profile.EXT_CUSUM]
    assert cusum["limit"] == 2.0 and round(cusum["score"], 4) == 3.2189
    assert relapsed["result"]["extensions"][profile.EXT_PRACTICE_TRIAL] == 4
    # the retention test is a completed statement of its own activity type
    [test] = [s for s in stored if s["object"]["id"] == f"{SITE}trial?id={retention.id}"]
    assert test["verb"]["id"] == profile.VERB_COMPLETED
    assert test["object"]["definition"]["type"] == profile.TYPE_RETENTION_TEST
    assert deliver_once(session_factory, xapi_on) == 0  # nothing left to send
