"""Progression criteria (issue 24 items 1-3, 5): set per cohort by its instructors, versioned and
audited; each trial judged when its fit is stored, by the version then in force; proficiency,
relapse and stuck on the subject report and the cohort page; retention against the end of
practice. Real fits of reference trials, on SQLite and PostgreSQL."""

from __future__ import annotations

import math
from datetime import timedelta

import numpy as np
import pytest
from scipy import stats
from sqlalchemy import func, select
from tests import factories
from tests.conftest import login_client

from forceskill import reference_data
from forceskill.analysis import pipeline
from forceskill.analysis.features import FEATURE_NAMES
from forceskill.services.accounts.access import ROLE_SCOPES, Principal
from forceskill.services.assessment import fitting, reference_evidence, reference_versions
from forceskill.services.assessment.stored import stored_reference
from forceskill.storage.models import AuditEntry, Trial, UserRole
from forceskill.storage.models_campaigns import CampaignItem
from forceskill.storage.models_criteria import ProgressionCriterion, ProgressionEvent

CRITERION = "/api/v1/progression/cohorts/{}/criterion"
SUBJECT = "/api/v1/progression/subjects/{}"
COHORT = "/api/v1/progression/cohorts/{}"
# copies of reference trials: as new trials the pre-specified 1-NN finds the trial itself, so
# the evidence answers their consensus, 2.25 and 0.0 (0-3)
GOOD, BAD = "E", "F"
RULE = {
    "score": {"threshold": 2.0},
    "streak": 3,
    "acceptable": 0.1,
    "unacceptable": 0.5,
    "limit": 2.0,
    "stuck_window": 3,
}


@pytest.fixture
def active_reference(session, world):  # type: ignore[no-untyped-def]
    """The shipped reference, active, with its evidence stored as its job stores it (the
    consensus is reliable on it: Holm p 0.042)."""
    row = fitting.build_reference_model(session, None)
    model = pipeline.ReferenceModel.from_dict(row.data)
    row.evidence = reference_evidence.compute(model, lambda *_: 0)
    session.commit()


@pytest.fixture
def reference_without_evidence(session, world):  # type: ignore[no-untyped-def]
    """The shipped reference, active, its evidence not yet computed."""
    fitting.build_reference_model(session, None)
    session.commit()


def _profiles(label: str) -> list[list[float]]:
    trial = next(t for t in reference_data.load_trials() if t.label == label)
    return [[10.0 * f for f in p] for p in trial.profiles]


def _uploaded_trial(client, subject_id: int, label: str, **body) -> int:  # type: ignore[no-untyped-def]
    """A trial of ``label``'s profiles created and uploaded, not fitted yet; its id."""
    created = client.post("/api/v1/trials", json={"subject_id": subject_id, **body})
    assert created.status_code == 201, created.text
    trial_id = created.json()["id"]
    upload = client.put(
        f"/api/v1/trials/{trial_id}/incisions",
        json={"unit": "newton", "sample_rate_hz": 30.0, "profiles": _profiles(label)},
    )
    assert upload.status_code == 200, upload.text
    return trial_id


def _fit(session, trial_id: int) -> None:  # type: ignore[no-untyped-def]
    fitting.fit_trial(session, session.get_one(Trial, trial_id))
    session.commit()


def _fitted_trial(client, session, subject_id: int, label: str, **body) -> int:  # type: ignore[no-untyped-def]
    """A trial of ``label``'s profiles created, uploaded and fitted (the real path); its id."""
    trial_id = _uploaded_trial(client, subject_id, label, **body)
    _fit(session, trial_id)
    return trial_id


def _count(session, model) -> int:  # type: ignore[no-untyped-def]
    return session.scalar(select(func.count()).select_from(model))


def _audits(session, action: str) -> int:  # type: ignore[no-untyped-def]
    return session.scalar(
        select(func.count()).select_from(AuditEntry).where(AuditEntry.action == action)
    )


def test_an_instructor_sets_versions_of_a_criterion_audited(
    as_instructor, as_trainee, world, session
):
    url = CRITERION.format(world.cohort.id)
    empty = as_trainee.get(url).json()
    assert empty["current"] is None and empty["history"] == []
    assert empty["campaigns"] == []  # a trainee manages no campaign
    first = as_instructor.put(url, json=RULE)
    assert first.status_code == 200, first.text
    second = as_instructor.put(url, json=RULE | {"score": {"threshold": 2.5, "lower_bound": True}})
    assert second.status_code == 200, second.text
    read = as_trainee.get(url).json()
    assert read["current"]["version"] == 2 and read["current"]["id"] == second.json()["id"]
    assert read["current"]["rule"]["score"] == {"threshold": 2.5, "lower_bound": True}
    assert [v["version"] for v in read["history"]] == [2, 1]
    assert read["current"]["limits"]["cusum"] == {"limit": 2.0, "method": "given"}
    assert _audits(session, "set_progression_criterion") == 2


def test_limits_chosen_by_alpha_and_horizon_hold_their_false_signal_probability(
    as_instructor, world
):
    body = {k: v for k, v in RULE.items() if k != "limit"} | {
        "alpha": 0.05,
        "horizon": 50,
        "gaussian": {"target": 2.0, "sd": 0.5, "shift": 1.0},
    }
    response = as_instructor.put(CRITERION.format(world.cohort.id), json=body)
    assert response.status_code == 200, response.text
    limits = response.json()["limits"]
    for chart in ("cusum", "lc_cusum"):
        assert limits[chart]["method"] == "exact (Markov chain)"
        assert 0 < limits[chart]["false_signal_probability"] <= 0.05
    assert limits["gaussian"]["method"] == "simulation"
    assert limits["gaussian"]["false_signal_probability"] <= 0.05 + 0.005


def test_who_may_set_a_criterion(as_instructor, as_trainee, world, session):
    assert as_trainee.put(CRITERION.format(world.cohort.id), json=RULE).status_code == 403
    assert as_instructor.put(CRITERION.format(world.other_cohort.id), json=RULE).status_code == 404
    assert as_instructor.get(CRITERION.format(world.other_cohort.id)).status_code == 404
    assert _count(session, ProgressionCriterion) == 0


@pytest.mark.parametrize(
    "body",
    [
        {},  # judges nothing
        RULE | {"score": {"threshold": 3.5}},
        '{"score": {"threshold": NaN}, "limit": 2.0}',
        RULE | {"score": {"threshold": "2"}},
        RULE | {"streak": 0},
        RULE | {"streak": 21},
        RULE | {"acceptable": 0.5, "unacceptable": 0.1},
        RULE | {"acceptable": 0.0},
        RULE | {"limit": None},  # neither a limit nor alpha and horizon
        RULE | {"alpha": 0.05, "horizon": 20},  # both
        RULE | {"alpha": 0.05},  # a limit and half a choice
        RULE | {"limit": None, "alpha": 0.05},  # no horizon
        RULE | {"limit": None, "alpha": 0.05, "horizon": 201},
        RULE | {"features": {"names": ["energy", "energy"]}},
        RULE | {"features": {"names": ["charm"]}},
        RULE | {"combine": "most"},
        RULE | {"stuck_window": 1},
        RULE | {"unknown": 1},
    ],
)
def test_a_bad_criterion_is_refused_and_changes_nothing(as_instructor, world, session, body):
    url = CRITERION.format(world.cohort.id)
    if isinstance(body, str):
        headers = {"content-type": "application/json"}
        response = as_instructor.put(url, content=body, headers=headers)
    else:
        response = as_instructor.put(url, json=body)
    assert response.status_code == 422, response.text
    assert "error" in response.json()
    assert _count(session, ProgressionCriterion) == 0
    assert _audits(session, "set_progression_criterion") == 0


def test_a_score_the_evidence_calls_unreliable_cannot_be_a_criterion(
    as_instructor, world, session, reference_without_evidence
):
    row = stored_reference(session)
    stored = reference_evidence.compute(pipeline.ReferenceModel.from_dict(row.data), lambda *_: 0)
    consensus = stored["targets"]["consensus"]  # as a site's own reference might find:
    consensus.update(reliable=False, permutation_p_holm=0.21)
    row.evidence = stored
    session.commit()
    response = as_instructor.put(CRITERION.format(world.cohort.id), json=RULE)
    assert response.status_code == 409
    assert response.json()["error"]["message"].startswith(
        "the predicted score cannot be part of a criterion: force does not predict the experts' "
        "consensus better than its average yet (Holm-corrected permutation p = 0.210)"
    )
    assert _count(session, ProgressionCriterion) == 0
    assert _audits(session, "set_progression_criterion") == 0


def test_with_too_few_experts_a_criterion_cannot_use_features(
    as_instructor, world, session, active_reference
):
    url = CRITERION.format(world.cohort.id)
    features = as_instructor.get(url).json()["features"]
    # the active reference is the shipped one: its 2 surgeons cannot set a standard
    assert features["usable"] is False and features["n_expert"] == 2
    assert (
        "needs at least 15 experts' (surgeons') trials in the active reference, and it has 2"
        in (features["reason"])
    )
    body = RULE | {"features": {"names": ["energy"], "method": "tolerance_interval"}}
    response = as_instructor.put(url, json=body)
    assert response.status_code == 422
    assert "feature energy cannot be part of a criterion" in response.json()["error"]["message"]
    assert _count(session, ProgressionCriterion) == 0


@pytest.fixture
def reference_of_15_surgeons(session, world):  # type: ignore[no-untyped-def]
    """A site reference of the shipped trials' fits, active, in which 15 trials are surgeons'
    (all but C2, F and G, the three lowest in energy): enough for a tolerance interval of the
    surgeons' trials, too few students (3) for contrasting groups. Its labels are the site's
    own (a reference's version hashes labels, not roles). Returns the surgeons' energies."""
    shipped = fitting.shipped_reference()
    students = {"C2", "F", "G"}
    roles = ["student" if label in students else "surgeon" for label in shipped.labels]
    model = pipeline.reference_from_parameters(
        [f"site-{label}" for label in shipped.labels],
        roles,
        np.asarray(shipped.parameters),
        shipped.scores,
        shipped.fit_settings,
        subjects=shipped.subjects,
    )
    row, _ = reference_versions.store_version(
        session, model, name="15 surgeons", provenance={}, actor=None
    )
    reference_versions.activate_version(
        session, Principal(world.admin, frozenset(ROLE_SCOPES[UserRole.ADMIN]), "session"), row.id
    )
    session.commit()
    energy = FEATURE_NAMES.index("energy")
    return [f[energy] for f, role in zip(model.features, roles, strict=True) if role == "surgeon"]


def _howe_interval(values: list[float], coverage: float, confidence: float) -> tuple[float, float]:
    """Howe's two-sided normal tolerance interval, worked out here from its formula."""
    n = len(values)
    mean = sum(values) / n
    sd = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))
    z = stats.norm.ppf(0.5 + coverage / 2)
    k = math.sqrt((n - 1) * (1 + 1 / n) * z**2 / stats.chi2.ppf(1 - confidence, n - 1))
    return mean - k * sd, mean + k * sd


def test_a_feature_criterion_judges_trials_against_the_sites_standard_end_to_end(
    as_instructor, as_trainee, world, session, reference_of_15_surgeons
):
    """Was covered only through its refusal (2 surgeons) and the standard's unit tests: with a
    reference whose standard can be set, the criterion copies it and judges fitted trials."""
    url = CRITERION.format(world.cohort.id)
    available = as_instructor.get(url).json()["features"]
    assert available["usable"] is True and available["contrasting_groups"] is False
    assert (available["n_expert"], available["n_novice"]) == (15, 3)
    rule = {k: v for k, v in RULE.items() if k != "score"} | {"streak": 1}
    # contrasting groups needs 15 students too: refused, nothing stored
    refused = as_instructor.put(
        url, json=rule | {"features": {"names": ["energy"], "method": "contrasting_groups"}}
    )
    assert refused.status_code == 422, refused.text
    assert "feature energy cannot be part of a criterion" in refused.json()["error"]["message"]
    assert _count(session, ProgressionCriterion) == 0

    body = rule | {"features": {"names": ["energy"], "method": "tolerance_interval"}}
    created = as_instructor.put(url, json=body)
    assert created.status_code == 200, created.text
    (copied,) = created.json()["rule"]["features"]["standards"]
    low, high = _howe_interval(reference_of_15_surgeons, copied["coverage"], copied["confidence"])
    assert (copied["name"], copied["method"], copied["n_expert"]) == (
        "energy", "tolerance_interval", 15,
    )  # fmt: skip
    assert (copied["low"], copied["high"]) == (pytest.approx(low), pytest.approx(high))

    subject = world.subject.id
    good, bad = (_fitted_trial(as_trainee, session, subject, label) for label in (GOOD, BAD))
    trials = {t["trial_id"]: t for t in as_trainee.get(SUBJECT.format(subject)).json()["trials"]}
    for trial_id, inside in ((good, True), (bad, False)):
        energy = as_trainee.get(f"/api/v1/trials/{trial_id}/features").json()["features"]["energy"]
        assert (low <= energy <= high) is inside, (energy, low, high)  # E inside, F below
        outcome = trials[trial_id]["outcome"]
        assert outcome["success"] is inside
        (check,) = outcome["detail"]["parts"]["features"]["checks"]
        assert check == {"name": "energy", "value": pytest.approx(energy), "met": inside}
    # one success in a row is proficiency (streak 1): the trainee is proficient since E
    report = as_trainee.get(SUBJECT.format(subject)).json()
    assert report["tests"]["proficient"] is True
    assert report["tests"]["proficient_at"]["trial_id"] == good
    assert [(e["kind"], e["trial_id"]) for e in report["events"]] == [("proficient", good)]


def test_a_trial_is_judged_when_its_fit_is_stored_and_a_new_criterion_never_rewrites_it(
    as_instructor, as_trainee, world, session, active_reference
):
    subject = world.subject.id
    before = _fitted_trial(as_trainee, session, subject, GOOD)  # no criterion yet: no outcome
    first = as_instructor.put(CRITERION.format(world.cohort.id), json=RULE).json()
    judged = _fitted_trial(as_trainee, session, subject, GOOD)
    second = as_instructor.put(
        CRITERION.format(world.cohort.id), json=RULE | {"score": {"threshold": 2.5}}
    ).json()
    later = _fitted_trial(as_trainee, session, subject, GOOD)
    trials = {t["trial_id"]: t for t in as_trainee.get(SUBJECT.format(subject)).json()["trials"]}
    assert trials[before]["outcome"] is None
    outcome = trials[judged]["outcome"]
    assert (outcome["success"], outcome["criterion_id"], outcome["criterion_version"]) == (
        True, first["id"], 1,
    )  # fmt: skip
    # the score judged is the one the trial report shows: the evidence's answer
    shown = as_trainee.get(f"/api/v1/trials/{judged}/predictions").json()["evidence"]
    assert outcome["score"] == shown["targets"]["consensus"]["score"] == pytest.approx(2.25)
    assert outcome["detail"]["parts"]["score"]["met"] is True
    later_outcome = trials[later]["outcome"]
    assert (later_outcome["success"], later_outcome["criterion_id"]) == (False, second["id"])

    # judging the unjudged fills the trial fitted before any criterion, by the version in force
    assess = as_instructor.post(f"/api/v1/progression/cohorts/{world.cohort.id}/outcomes")
    assert assess.json() == {
        "cohort_id": world.cohort.id,
        "criterion_id": second["id"],
        "judged": 1,
    }
    trials = {t["trial_id"]: t for t in as_trainee.get(SUBJECT.format(subject)).json()["trials"]}
    assert trials[before]["outcome"]["criterion_version"] == 2
    assert trials[judged]["outcome"]["criterion_version"] == 1  # untouched
    assert _audits(session, "assess_unjudged_trials") == 1
    assert (
        as_trainee.post(f"/api/v1/progression/cohorts/{world.cohort.id}/outcomes").status_code
        == 403
    )


def test_k_successes_in_a_row_make_a_trainee_proficient_and_a_relapse_alerts_the_instructor(
    as_instructor, as_trainee, world, session, active_reference
):
    assert as_instructor.put(CRITERION.format(world.cohort.id), json=RULE).status_code == 200
    subject = world.subject.id
    labels = [BAD, BAD, GOOD, GOOD, GOOD]  # the third success in a row: trial 5
    ids = [_fitted_trial(as_trainee, session, subject, label) for label in labels]
    report = as_trainee.get(SUBJECT.format(subject)).json()
    tests = report["tests"]
    assert tests["proficient"] is True
    assert tests["proficient_at"] == {
        "number": 5,
        "trial_id": ids[4],
        "label": report["trials"][5]["label"],
    }
    assert tests["relapse_at"] is None and tests["alerts"] == []
    row = as_instructor.get(COHORT.format(world.cohort.id)).json()["subjects"][0]
    assert (row["proficient"], row["trials_to_proficiency"], row["relapsed"]) == (True, 5, False)

    # two failures after proficiency: the CUSUM restarted at 0 adds ln(0.5/0.1) = 1.61 twice
    ids += [_fitted_trial(as_trainee, session, subject, BAD) for _ in range(2)]
    tests = as_trainee.get(SUBJECT.format(subject)).json()["tests"]
    assert tests["relapse_at"]["trial_id"] == ids[6]
    assert tests["cusum"]["score"][5:] == pytest.approx([1.6094, 3.2189], abs=1e-4)
    assert tests["cusum"]["signal"]["number"] == 7
    cohort = as_instructor.get(COHORT.format(world.cohort.id)).json()
    row = cohort["subjects"][0]
    assert (row["proficient"], row["trials_to_proficiency"], row["relapsed"]) == (True, 5, True)
    assert [(a["kind"], a["at"]["trial_id"]) for a in cohort["alerts"]] == [("relapse", ids[6])]
    assert cohort["relapsed"] == 1 and cohort["median_trials_to_proficiency"] == 5
    assert as_trainee.get(COHORT.format(world.cohort.id)).status_code == 403


def test_the_subject_report_draws_the_charts_with_units_and_compares_retention(
    as_instructor, as_trainee, world, session, active_reference
):
    assert as_instructor.put(CRITERION.format(world.cohort.id), json=RULE).status_code == 200
    subject = world.subject.id
    labels = [BAD, GOOD, BAD, GOOD, GOOD, GOOD]
    ids = [_fitted_trial(as_trainee, session, subject, label) for label in labels]
    for back, trial_id in enumerate(reversed([world.trial.id, *ids]), start=8):  # 8 days ago
        session.get_one(Trial, trial_id).created_at -= timedelta(days=back)
    session.commit()
    retention = _fitted_trial(as_trainee, session, subject, BAD, retention_test=True)
    report = as_trainee.get(SUBJECT.format(subject)).json()
    assert report["judged"] == 6  # the retention test stays out of the practice sequence
    (compared,) = report["retention"]
    assert compared["trial_id"] == retention and compared["success"] is False
    assert compared["end_of_practice"]["trial_ids"] == ids[-3:]
    assert compared["end_of_practice"]["mean_score"] == pytest.approx(2.25)
    assert compared["difference"] == pytest.approx(-2.25)
    assert compared["days_after"] >= 8
    curve = report["tests"]["curve"]
    assert curve["fitted"] is True and len(curve["curve"]) == 6
    figures = report["figures"]
    assert set(figures) == {"outcome_strip", "cusum", "curve"}
    for figure in figures.values():
        for key, axis in figure["layout"].items():
            if key.startswith(("xaxis", "yaxis")) and axis.get("title", {}).get("text"):
                assert "(" in axis["title"]["text"] or axis["title"]["text"] in (
                    "trial kind", "schedule",
                ), axis["title"]  # fmt: skip
    limits = [
        t
        for t in figures["cusum"]["data"]
        if t["name"].startswith(
            ("LC-CUSUM (competence): limit", "Bernoulli CUSUM (deterioration, relapse): limit")
        )
    ]
    assert [t["y"][0] for t in limits] == [2.0, 2.0]
    strip = figures["outcome_strip"]["data"]
    schedules = next(t for t in strip if t["name"] == "schedule")["y"]
    assert schedules[-1] == "none"  # the retention test recorded without feedback


def test_proficiency_and_relapse_are_stored_once_per_criterion_version(
    as_instructor, as_trainee, world, session, active_reference
):
    cohort, subject = world.cohort.id, world.subject.id
    first = as_instructor.put(CRITERION.format(cohort), json=RULE).json()
    ids = [_fitted_trial(as_trainee, session, subject, label) for label in [BAD, GOOD, GOOD, GOOD]]
    events = as_trainee.get(SUBJECT.format(subject)).json()["events"]
    assert [(e["kind"], e["trial_id"], e["number"], e["criterion_version"], e["cause"])
            for e in events] == [("proficient", ids[3], 4, 1, "outcome")]  # fmt: skip

    # judging again (a re-analysis, the unjudged judged) adds no second event
    fitting.fit_trial(session, session.get_one(Trial, ids[3]))
    session.commit()
    as_instructor.post(f"/api/v1/progression/cohorts/{cohort}/outcomes")
    assert _count(session, ProgressionEvent) == 1

    ids += [_fitted_trial(as_trainee, session, subject, BAD) for _ in range(2)]  # 1.61 + 1.61
    page = as_instructor.get(COHORT.format(cohort)).json()
    relapse = page["events"][-1]
    assert (relapse["kind"], relapse["trial_id"], relapse["number"], relapse["code"]) == (
        "relapse", ids[5], 6, "S01",
    )  # fmt: skip
    [alert] = page["alerts"]
    assert (alert["kind"], alert["event_id"]) == ("relapse", relapse["id"])
    assert alert["recorded_at"] == relapse["recorded_at"]

    # a new version the stored outcomes meet records its own events now; the old ones stay
    second = as_instructor.put(CRITERION.format(cohort), json=RULE | {"limit": 3.0}).json()
    report = as_trainee.get(SUBJECT.format(subject)).json()
    assert [(e["kind"], e["criterion_id"], e["cause"]) for e in report["events"]] == [
        ("proficient", first["id"], "outcome"),
        ("relapse", first["id"], "outcome"),
        ("proficient", second["id"], "criterion"),
        ("relapse", second["id"], "criterion"),
    ]
    assert report["tests"]["alerts"][0]["event_id"] == report["events"][3]["id"]
    # a stricter version the outcomes do not meet records nothing and removes nothing
    as_instructor.put(CRITERION.format(cohort), json=RULE | {"streak": 5})
    report = as_trainee.get(SUBJECT.format(subject)).json()
    assert report["tests"]["proficient"] is False and len(report["events"]) == 4
    assert _count(session, ProgressionEvent) == 4


OSATS = (
    "respect_for_tissue", "time_and_motion", "instrument_handling", "knowledge_of_instruments",
    "use_of_assistants", "flow_of_operation", "knowledge_of_procedure",
)  # fmt: skip


def _rate(client, campaign_id: int, item_id: int, value: int):  # type: ignore[no-untyped-def]
    return client.post(
        f"/api/v1/campaigns/{campaign_id}/ratings",
        json={"item": item_id, "scores": dict.fromkeys(OSATS, value), "final": True},
    )


def _two_trial_campaign(app, as_instructor, as_trainee, world, session, name: str):  # type: ignore[no-untyped-def]
    """Two raters' clients, the BAD and GOOD trials uploaded for the world's subject, and a
    campaign of both trials that each rater rates; returns (clients, trial ids, campaign id)."""
    slug = name.lower().replace(" ", "-")
    raters = [factories.user(session, f"{slug}-{i}@test.local", UserRole.RATER) for i in (1, 2)]
    session.commit()
    clients = [login_client(app, r.email) for r in raters]
    rated = [_uploaded_trial(as_trainee, world.subject.id, label) for label in (BAD, GOOD)]
    made = as_instructor.post("/api/v1/campaigns", json={
        "name": name, "form": "osats", "trial_ids": rated,
        "rater_ids": [r.id for r in raters], "ratings_per_trial": 2, "seed": 7,
    })  # fmt: skip
    assert made.status_code == 201, made.text
    return clients, rated, made.json()["id"]


def test_a_campaigns_consensus_judges_a_trial_once_its_raters_have_rated(
    app, as_instructor, as_trainee, world, session, active_reference
):
    clients, rated, campaign = _two_trial_campaign(
        app, as_instructor, as_trainee, world, session, "Block 1"
    )
    subject, cohort = world.subject.id, world.cohort.id
    offered = as_instructor.get(CRITERION.format(cohort)).json()["campaigns"]
    assert [(c["id"], c["ratings_per_trial"], c["n_items"]) for c in offered] == [(campaign, 2, 2)]

    url = CRITERION.format(cohort)
    body = RULE | {"score": None, "campaign": {"campaign_id": campaign, "threshold": 2.0},
                   "streak": 1}  # fmt: skip
    for bad, status in (({"campaign_id": 999, "threshold": 2.0}, 404),
                        ({"campaign_id": campaign, "threshold": 3.5}, 422),
                        ({"campaign_id": campaign}, 422)):  # fmt: skip
        assert as_instructor.put(url, json=body | {"campaign": bad}).status_code == status
    assert _count(session, ProgressionCriterion) == 0
    assert as_trainee.put(url, json=body).status_code == 403
    criterion = as_instructor.put(url, json=body)
    assert criterion.status_code == 200, criterion.text
    part = criterion.json()["rule"]["campaign"]
    assert (part["name"], part["ratings_per_trial"], part["form"]) == (
        "Block 1", 2, {"key": "osats", "version": 1},
    )  # fmt: skip

    for trial_id in rated:  # fitted before any rating: each waits for its consensus
        _fit(session, trial_id)
    outside = _fitted_trial(as_trainee, session, subject, GOOD)  # not in the campaign: fails
    items = dict(session.execute(
        select(CampaignItem.trial_id, CampaignItem.id).where(CampaignItem.campaign_id == campaign)
    ).all())  # fmt: skip
    assert _rate(clients[0], campaign, items[rated[1]], 5).status_code == 200
    session.expire_all()
    report = as_trainee.get(SUBJECT.format(subject)).json()
    trials = {t["trial_id"]: t for t in report["trials"]}
    assert trials[rated[1]]["outcome"] is None  # one of the two ratings needed
    assert trials[outside]["outcome"]["success"] is False
    assert trials[outside]["outcome"]["detail"]["parts"]["campaign"]["in_campaign"] is False

    assert _rate(clients[1], campaign, items[rated[1]], 4).status_code == 200  # the second
    for client, value in zip(clients, (1, 2), strict=True):
        assert _rate(client, campaign, items[rated[0]], value).status_code == 200
    report = as_trainee.get(SUBJECT.format(subject)).json()
    trials = {t["trial_id"]: t for t in report["trials"]}
    good = trials[rated[1]]["outcome"]["detail"]["parts"]["campaign"]
    # OSATS totals 35 and 28 on 7-35, put on 0-3: 3.0 and 2.25; their mean 2.625
    assert (good["value"], good["ratings"], good["met"]) == (pytest.approx(2.625), 2, True)
    bad = trials[rated[0]]["outcome"]["detail"]["parts"]["campaign"]
    assert (bad["value"], bad["met"]) == (pytest.approx(0.375), False)  # totals 7 and 14
    # the rating that completed the consensus made the trainee proficient (one success)
    assert [(e["kind"], e["trial_id"]) for e in report["events"]] == [("proficient", rated[1])]
    # an amendment after the judgment does not judge the trial again
    amend = clients[0].post(f"/api/v1/campaigns/{campaign}/ratings", json={
        "item": items[rated[1]], "scores": dict.fromkeys(OSATS, 1), "final": True,
        "reason": "second look",
    })  # fmt: skip
    assert amend.status_code == 200, amend.text
    again = as_trainee.get(SUBJECT.format(subject)).json()
    assert {t["trial_id"]: t for t in again["trials"]}[rated[1]]["outcome"]["success"] is True


def test_closing_a_campaign_judges_the_trials_still_waiting_for_its_consensus(
    app, as_instructor, as_trainee, world, session, active_reference
):
    """Was: a trial waiting for a campaign's consensus stayed unjudged once the campaign was
    closed with its ratings incomplete (no rating could come any more). Closing judges it: its
    campaign part fails; a trial judged before keeps its outcome."""
    clients, rated, campaign = _two_trial_campaign(
        app, as_instructor, as_trainee, world, session, "Block 2"
    )
    subject, cohort = world.subject.id, world.cohort.id
    body = RULE | {"score": None, "campaign": {"campaign_id": campaign, "threshold": 2.0},
                   "streak": 1}  # fmt: skip
    assert as_instructor.put(CRITERION.format(cohort), json=body).status_code == 200
    for trial_id in rated:
        _fit(session, trial_id)
    items = dict(session.execute(
        select(CampaignItem.trial_id, CampaignItem.id).where(CampaignItem.campaign_id == campaign)
    ).all())  # fmt: skip
    for client in clients:  # the good trial gets both its ratings, the bad one only one
        assert _rate(client, campaign, items[rated[1]], 5).status_code == 200
    assert _rate(clients[0], campaign, items[rated[0]], 5).status_code == 200

    def outcomes() -> dict[int, dict | None]:  # type: ignore[type-arg]
        report = as_trainee.get(SUBJECT.format(subject)).json()
        return {t["trial_id"]: t["outcome"] for t in report["trials"]}

    before = outcomes()
    assert before[rated[0]] is None and before[rated[1]]["success"] is True
    closed = as_instructor.put(f"/api/v1/campaigns/{campaign}/state", json={"state": "closed"})
    assert closed.status_code == 200, closed.text
    after = outcomes()
    part = after[rated[0]]["detail"]["parts"]["campaign"]
    assert (after[rated[0]]["success"], part["value"], part["ratings"]) == (False, None, 1)
    assert after[rated[1]] == before[rated[1]]
