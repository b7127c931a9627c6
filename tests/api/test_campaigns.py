"""Rating campaigns (issue 26) over REST on SQLite and PostgreSQL: forms and their versions,
balanced assignment, blinding, drafts, finals and amendments, refusals that store nothing,
reliability as ratings land, and the formula-safe export."""

from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass
from datetime import UTC, datetime

import numpy as np
import pytest
from sqlalchemy import func, select
from tests import factories
from tests.conftest import login_client

from forceskill.analysis.reliability import icc
from forceskill.storage.models import AuditEntry, Trial, UserRole
from forceskill.storage.models_campaigns import (
    Campaign,
    CampaignAssignment,
    CampaignItem,
    CampaignRating,
    CampaignRatingRevision,
)

BASE = "/api/v1/campaigns"
OSATS_KEYS = (
    "respect_for_tissue",
    "time_and_motion",
    "instrument_handling",
    "knowledge_of_instruments",
    "use_of_assistants",
    "flow_of_operation",
    "knowledge_of_procedure",
)
SEED = 20260126
"""Recorded seed of the campaigns here, so their shuffles are the same every run."""


@dataclass
class Setup:
    trials: list[Trial]
    raters: list
    clients: list


@pytest.fixture
def setup(app, world, session) -> Setup:  # type: ignore[no-untyped-def]
    """Six completed trials of the instructor's cohort and three rater accounts logged in."""
    trials = [world.trial] + [factories.trial(session, world.subject, a) for a in range(2, 7)]
    raters = [factories.user(session, f"rater{i}@test.local", UserRole.RATER) for i in range(1, 4)]
    raters[2].display_name = "=HYPERLINK(0)"  # a formula in a name, for the export
    session.commit()
    clients = [login_client(app, r.email) for r in raters]
    return Setup(trials, raters, clients)


def _create(client, setup: Setup, **body):  # type: ignore[no-untyped-def]
    payload = {
        "name": "Semester review",
        "form": "osats",
        "trial_ids": [t.id for t in setup.trials],
        "rater_ids": [r.id for r in setup.raters],
        "ratings_per_trial": 2,
        "seed": SEED,
    } | body
    return client.post(BASE, json=payload)


def _all_scores(value: int) -> dict[str, int]:
    return dict.fromkeys(OSATS_KEYS, value)


def _count(session, model) -> int:  # type: ignore[no-untyped-def]
    return session.scalar(select(func.count()).select_from(model))


def _keys(value: object) -> set[str]:
    """Every key of a JSON document, however deep."""
    if isinstance(value, dict):
        return set(value) | {k for v in value.values() for k in _keys(v)}
    if isinstance(value, list):
        return {k for v in value for k in _keys(v)}
    return set()


def _score_values(value: object) -> set[int]:
    """Every value of every ``scores`` object in a JSON document (figures left out)."""
    if isinstance(value, list):
        return {s for v in value for s in _score_values(v)}
    if not isinstance(value, dict):
        return set()
    found = set(value["scores"].values()) if isinstance(value.get("scores"), dict) else set()
    return found | {s for k, v in value.items() if k != "force" for s in _score_values(v)}


def test_osats_campaign_is_created_balanced_with_its_form_and_audited(
    as_instructor, setup, session
):
    response = _create(as_instructor, setup)
    assert response.status_code == 201, response.text
    campaign = response.json()
    assert campaign["state"] == "open" and campaign["n_items"] == 6
    form = campaign["form"]
    assert (form["key"], form["version"]) == ("osats", 1)
    assert [i["key"] for i in form["items"]] == list(OSATS_KEYS)
    assert all((i["min"], i["max"]) == (1, 5) for i in form["items"])
    assert all([a["value"] for a in i["anchors"]] == [1, 3, 5] for i in form["items"])
    manager = campaign["manager"]
    assert manager["seed"] == SEED and manager["ratings_needed"] == 12
    assert sorted(manager["trial_ids"]) == sorted(t.id for t in setup.trials)
    assert [r["total"] for r in manager["raters"]] == [4, 4, 4]  # 6 x 2 over 3 raters
    per_item = session.execute(
        select(CampaignAssignment.item_id, func.count()).group_by(CampaignAssignment.item_id)
    ).all()
    assert sorted(n for _, n in per_item) == [2] * 6
    audit = session.scalar(select(AuditEntry).where(AuditEntry.entity == "campaign"))
    assert audit.action == "create" and audit.details["seed"] == SEED


def test_built_in_forms_hold_osats_and_the_thesis_scales(as_instructor):
    forms = {f["key"]: f for f in as_instructor.get(f"{BASE}/forms").json()}
    assert len(forms["osats"]["items"]) == 7 and forms["osats"]["total_max"] == 35
    (thesis,) = forms["thesis"]["items"]
    assert (thesis["min"], thesis["max"]) == (0, 3)
    (rubric,) = forms["thesis_rubric"]["items"]
    assert (rubric["min"], rubric["max"]) == (0, 5) and len(rubric["anchors"]) == 6


def test_site_forms_are_versioned_and_a_rating_keeps_its_version(as_instructor, setup, session):
    item = {"key": "depth", "label": "Depth control", "min": 0, "max": 4,
            "anchors": [{"value": 0, "text": "Uneven"}, {"value": 4, "text": "Even"}]}  # fmt: skip
    first = as_instructor.post(
        f"{BASE}/forms", json={"key": "site", "name": "Site", "items": [item]}
    )
    assert first.status_code == 201 and first.json()["version"] == 1
    made = _create(as_instructor, setup, form="site", ratings_per_trial=1).json()
    second = as_instructor.post(
        f"{BASE}/forms", json={"key": "site", "name": "Site v2", "items": [item | {"max": 6}]}
    )
    assert second.json()["version"] == 2
    assert as_instructor.get(f"{BASE}/{made['id']}").json()["form"]["version"] == 1
    rater = next(c for c in setup.clients if c.get(f"{BASE}/{made['id']}/next").status_code == 200)
    queued = rater.get(f"{BASE}/{made['id']}/next").json()
    saved = rater.post(
        f"{BASE}/{made['id']}/ratings",
        json={"item": queued["item"], "scores": {"depth": 4}, "final": True},
    )
    assert saved.status_code == 200, saved.text
    assert (saved.json()["form_key"], saved.json()["form_version"]) == ("site", 1)
    off = rater.post(
        f"{BASE}/{made['id']}/ratings",
        json={"item": queued["item"], "scores": {"depth": 6}, "final": True, "reason": "x"},
    )
    assert off.status_code == 422  # 6 is on version 2's scale, not on the campaign's
    refused = as_instructor.post(
        f"{BASE}/forms", json={"key": "osats", "name": "Mine", "items": [item]}
    )
    assert refused.status_code == 409


def _walk(client, campaign_id: int, score: int) -> list[dict]:  # type: ignore[no-untyped-def]
    """Rate every item of the client's queue (a draft, then final); every response body."""
    bodies = []
    while (response := client.get(f"{BASE}/{campaign_id}/next")).status_code == 200:
        item = response.json()
        bodies.append(item)
        force = client.get(item["force_url"])
        assert force.status_code == 200
        bodies.append(force.json())
        draft = client.post(
            f"{BASE}/{campaign_id}/ratings",
            json={"item": item["item"], "scores": {OSATS_KEYS[0]: score}},
        )
        bodies.append(draft.json())
        final = client.post(
            f"{BASE}/{campaign_id}/ratings",
            json={"item": item["item"], "scores": _all_scores(score), "final": True},
        )
        assert final.status_code == 200, final.text
        bodies.append(final.json())
    assert response.status_code == 204 and response.content == b""
    bodies.append(client.get(f"{BASE}/{campaign_id}").json())
    bodies.append(client.get(BASE).json())
    bodies.append(client.get(f"{BASE}/{campaign_id}/queue").json())
    return bodies


def test_no_response_to_a_rater_names_the_trial_or_shows_others_scores(as_instructor, setup, world):
    campaign_id = _create(as_instructor, setup).json()["id"]
    trials = setup.trials
    forbidden = [world.subject.code, world.cohort.name, *(t.label for t in trials)]
    forbidden += [t.performed_on.isoformat() for t in trials]
    for client, score in zip(setup.clients, (2, 4, 5), strict=True):
        before = [score]  # no other rater's score may reach this rater
        bodies = _walk(client, campaign_id, score)
        text = json.dumps(bodies)
        assert not [word for word in forbidden if word in text]
        keys = _keys(
            [{k: v for k, v in b.items() if k != "force"} for b in bodies if isinstance(b, dict)]
        )
        keys |= _keys([b for b in bodies if isinstance(b, list)])
        assert not keys & {"trial_id", "trial_ids", "subject", "cohort", "seed", "raters"}
        assert not keys & {"predictions", "prediction", "consensus", "loo", "score"}
        assert all(b["manager"] is None for b in bodies if isinstance(b, dict) and "manager" in b)
        assert _score_values(bodies) == set(before)


def test_two_raters_orders_differ_and_an_unassigned_item_reads_as_missing(
    as_instructor, setup, session
):
    crossed = _create(as_instructor, setup, ratings_per_trial=3).json()["id"]
    orders = [
        list(
            session.scalars(
                select(CampaignAssignment.item_id)
                .where(
                    CampaignAssignment.campaign_id == crossed, CampaignAssignment.rater_id == r.id
                )
                .order_by(CampaignAssignment.position)
            )
        )
        for r in setup.raters
    ]
    assert sorted(orders[0]) == sorted(orders[1]) == sorted(orders[2])  # fully crossed
    assert orders[0] != orders[1] and orders[1] != orders[2]
    first = setup.clients[0].get(f"{BASE}/{crossed}/next").json()
    assert first["item"] == orders[0][0] and (first["position"], first["total"]) == (1, 6)

    balanced = _create(as_instructor, setup).json()["id"]
    mine = set(
        session.scalars(
            select(CampaignAssignment.item_id).where(
                CampaignAssignment.campaign_id == balanced,
                CampaignAssignment.rater_id == setup.raters[0].id,
            )
        )
    )
    everyone = set(
        session.scalars(
            select(CampaignAssignment.item_id).where(CampaignAssignment.campaign_id == balanced)
        )
    )
    other = min(everyone - mine)
    client = setup.clients[0]
    assert client.get(f"{BASE}/{balanced}/items/{other}").status_code == 404
    assert client.get(f"{BASE}/{balanced}/items/{other}/force").status_code == 404
    refused = client.post(
        f"{BASE}/{balanced}/ratings", json={"item": other, "scores": _all_scores(3), "final": True}
    )
    assert refused.status_code == 404
    assert refused.json()["error"]["message"] == f"no item with id {other}"
    assert _count(session, CampaignRating) == 0


def test_a_trainee_gets_403_and_a_rater_reaches_nothing_but_their_queues(
    as_instructor, as_trainee, setup
):
    campaign_id = _create(as_instructor, setup).json()["id"]
    for url in (BASE, f"{BASE}/{campaign_id}", f"{BASE}/{campaign_id}/next",
                f"{BASE}/{campaign_id}/reliability", f"{BASE}/forms"):  # fmt: skip
        response = as_trainee.get(url)
        assert response.status_code == 403, url
        assert response.json()["error"]["code"] == "forbidden"
    rater = setup.clients[0]
    for url in ("/api/v1/trials", "/api/v1/cohorts", "/api/v1/subjects", "/api/v1/experts",
                f"/api/v1/trials/{setup.trials[0].id}", f"{BASE}/forms", f"{BASE}/raters",
                f"{BASE}/{campaign_id}/reliability", f"{BASE}/{campaign_id}/export"):  # fmt: skip
        assert rater.get(url).status_code == 403, url
    assert rater.post(BASE, json={}).status_code in (403, 422)
    assert rater.get(f"{BASE}/{campaign_id}").status_code == 200


def test_bad_ratings_are_refused_with_the_error_body_and_store_nothing(
    as_instructor, setup, session
):
    campaign_id = _create(as_instructor, setup).json()["id"]
    client = setup.clients[0]
    item = client.get(f"{BASE}/{campaign_id}/next").json()["item"]
    url = f"{BASE}/{campaign_id}/ratings"

    def refused(body: dict, status: int, text: str) -> None:
        before = (_count(session, CampaignRating), _count(session, CampaignRatingRevision))
        response = client.post(url, json={"item": item} | body)
        assert response.status_code == status, response.text
        error = response.json()["error"]
        assert text in error["message"] and set(error) == {"code", "message", "details"}
        after = (_count(session, CampaignRating), _count(session, CampaignRatingRevision))
        assert after == before

    refused({"scores": _all_scores(3) | {OSATS_KEYS[1]: 6}, "final": True}, 422, "off the scale")
    refused({"scores": {OSATS_KEYS[0]: 0}}, 422, "off the scale")
    refused({"scores": {OSATS_KEYS[0]: 2.5}}, 422, "whole point")
    refused({"scores": {"made_up": 2}}, 422, "is not an item")
    refused({"scores": {OSATS_KEYS[0]: 3}, "final": True}, 422, "missing: time_and_motion")
    refused({"scores": {OSATS_KEYS[0]: True}}, 422, "")
    refused({"scores": _all_scores(3), "final": True, "reason": "why"}, 422, "only with the")
    first = client.post(url, json={"item": item, "scores": _all_scores(3), "final": True})
    assert first.status_code == 200
    refused({"scores": _all_scores(4), "final": True}, 409, "needs a reason")
    refused({"scores": _all_scores(4)}, 409, "is final")
    assert (
        as_instructor.put(f"{BASE}/{campaign_id}/state", json={"state": "closed"}).status_code
        == 200
    )
    refused({"scores": _all_scores(4), "final": True, "reason": "late"}, 409, "is closed")
    assert session.scalar(select(CampaignRating.scores)) == _all_scores(3)


def test_drafts_autosave_then_a_final_is_amended_only_with_a_reason_and_kept(
    as_instructor, setup, session
):
    campaign_id = _create(as_instructor, setup).json()["id"]
    client = setup.clients[1]
    item = client.get(f"{BASE}/{campaign_id}/next").json()["item"]
    url = f"{BASE}/{campaign_id}/ratings"
    draft = client.post(url, json={"item": item, "scores": {OSATS_KEYS[0]: 2}, "comment": "so"})
    assert draft.json()["final"] is False and draft.json()["revision"] == 0
    again = client.get(f"{BASE}/{campaign_id}/next").json()
    assert again["item"] == item and again["rating"]["scores"] == {OSATS_KEYS[0]: 2}
    client.post(url, json={"item": item, "scores": _all_scores(2), "final": True})
    amended = client.post(
        url,
        json={"item": item, "scores": _all_scores(3), "final": True, "reason": "re-watched"},
    )
    assert amended.status_code == 200
    body = amended.json()
    assert body["revision"] == 2 and body["scores"] == _all_scores(3)
    assert [(h["revision"], h["reason"], h["scores"][OSATS_KEYS[0]]) for h in body["history"]] == [
        (1, "", 2),
        (2, "re-watched", 3),
    ]
    assert client.get(f"{BASE}/{campaign_id}/next").json()["item"] != item
    entries = client.get(f"{BASE}/{campaign_id}/queue").json()
    assert [e["position"] for e in entries] == [1, 2, 3, 4]
    assert [(e["item"], e["final"], e["revision"]) for e in entries if e["final"]] == [
        (item, True, 2)
    ]
    assert "scores" not in json.dumps(entries)
    actions = list(
        session.scalars(
            select(AuditEntry.action)
            .where(AuditEntry.entity == "campaign_rating")
            .order_by(AuditEntry.id)
        )
    )
    assert actions == ["save_draft", "rate", "amend"]


def test_reliability_follows_the_ratings_as_they_land_and_blinds_open_raters(
    as_instructor, setup, session
):
    campaign_id = _create(as_instructor, setup, ratings_per_trial=3, form="thesis").json()["id"]
    url = f"{BASE}/{campaign_id}/reliability"
    empty = as_instructor.get(url).json()
    assert empty["n_final"] == 0 and empty["total"]["icc"] is None
    assert "at least 3 items" in empty["total"]["icc_reason"]
    rng = np.random.default_rng(5)
    truth = {t.id: int(rng.integers(0, 4)) for t in setup.trials}
    trial_of = {
        i.id: i.trial_id
        for i in session.scalars(
            select(CampaignItem).where(CampaignItem.campaign_id == campaign_id)
        )
    }
    table = {}
    for column, client in enumerate(setup.clients):
        while (r := client.get(f"{BASE}/{campaign_id}/next")).status_code == 200:
            item = r.json()["item"]
            score = int(np.clip(truth[trial_of[item]] + rng.integers(-1, 2), 0, 3))
            table[(item, column)] = score
            client.post(
                f"{BASE}/{campaign_id}/ratings",
                json={"item": item, "scores": {"proficiency": score}, "final": True},
            )
        partial = as_instructor.get(url).json()
        assert partial["n_final"] == 6 * (column + 1)
    items = sorted({i for i, _ in table})
    matrix = np.array([[table[(i, c)] for c in range(3)] for i in items], dtype=float)
    expected = icc(matrix, 3)
    result = as_instructor.get(url).json()
    assert result["design"] == "crossed"
    single = result["total"]["icc"]["single"]
    assert single["value"] == pytest.approx(expected.single.value)
    assert single["method"].startswith("ICC(2,1)")
    assert result["total"]["icc"]["average"]["method"].startswith("ICC(2,k)")
    assert result["total"]["alpha"] is None or result["total"]["alpha"]["n_items"] == 6
    assert {b["rater"] for b in result["raters"]} == {r.id for r in setup.raters}
    assert result["model"]["result"] is None and result["model"]["n_predicted"] == 0
    assert as_instructor.get(url).json()["total"] == result["total"]  # seeded: the same again


def test_export_is_long_form_and_formula_safe(as_instructor, setup):
    campaign_id = _create(as_instructor, setup).json()["id"]
    for client, score in zip(setup.clients, (1, 3, 5), strict=True):
        _walk(client, campaign_id, score)
    response = as_instructor.get(f"{BASE}/{campaign_id}/export")
    assert response.status_code == 200
    assert response.headers["content-type"].startswith("text/csv")
    rows = list(csv.DictReader(io.StringIO(response.text)))
    assert len(rows) == 12 * 7  # every final rating x every OSATS item
    assert {r["rater"] for r in rows} >= {"'=HYPERLINK(0)"}
    assert {r["form"] + r["form_version"] for r in rows} == {"osats1"}
    assert {int(r["trial_id"]) for r in rows} == {t.id for t in setup.trials}


def test_create_refuses_bad_designs_and_invisible_trials(as_instructor, setup, world, session):
    before = _count(session, CampaignAssignment)
    assert _create(as_instructor, setup, ratings_per_trial=4).status_code == 422
    trainee_rater = _create(as_instructor, setup, rater_ids=[world.trainee.id])
    assert trainee_rater.status_code == 422
    assert "not an active instructor or rater" in trainee_rater.json()["error"]["message"]
    hidden = _create(as_instructor, setup, trial_ids=[world.other_trial.id])
    assert hidden.status_code == 404
    assert hidden.json()["error"]["message"] == f"no trial with id {world.other_trial.id}"
    twice = _create(as_instructor, setup, trial_ids=[setup.trials[0].id] * 2)
    assert twice.status_code == 422
    assert _create(as_instructor, setup, form="nope").status_code == 404
    assert _count(session, CampaignAssignment) == before


def test_a_passed_deadline_closes_the_campaign_for_ratings(as_instructor, setup, session):
    past = _create(as_instructor, setup, deadline="2020-01-01T00:00:00Z")
    assert past.status_code == 422 and "future" in past.json()["error"]["message"]
    made = _create(as_instructor, setup, deadline="2099-01-01T00:00:00+02:00").json()
    assert made["deadline"].startswith("2098-12-31T22:00:00")
    client = setup.clients[0]
    item = client.get(f"{BASE}/{made['id']}/next").json()["item"]
    campaign = session.get(Campaign, made["id"])
    campaign.deadline = datetime(2021, 1, 1, tzinfo=UTC)
    session.commit()
    assert client.get(f"{BASE}/{made['id']}").json()["state"] == "closed"
    late = client.post(
        f"{BASE}/{made['id']}/ratings", json={"item": item, "scores": _all_scores(3)}
    )
    assert late.status_code == 409 and late.json()["error"]["code"] == "campaign_closed"
    assert _count(session, CampaignRating) == 0


def test_an_instructor_rates_too_but_sees_results_only_once_it_is_closed(
    as_admin, as_instructor, setup, world
):
    raters = [world.instructor.id, setup.raters[0].id]
    made = as_admin.post(
        BASE,
        json={"name": "Mixed", "form": "thesis", "trial_ids": [t.id for t in setup.trials],
              "rater_ids": raters, "ratings_per_trial": 2, "seed": SEED},
    ).json()  # fmt: skip
    assert made["manager"] is not None  # an admin manages every campaign
    mine = as_instructor.get(f"{BASE}/{made['id']}").json()
    assert mine["manager"] is None and mine["my_progress"] == {"done": 0, "total": 6}
    assert as_instructor.get(f"{BASE}/{made['id']}/next").status_code == 200
    own = _create(as_instructor, setup, rater_ids=raters, form="thesis").json()["id"]
    blind = as_instructor.get(f"{BASE}/{own}/reliability")
    assert (
        blind.status_code == 403 and "does not see its results" in blind.json()["error"]["message"]
    )
    assert as_instructor.get(f"{BASE}/{own}/export").status_code == 403
    assert as_instructor.put(f"{BASE}/{own}/state", json={"state": "closed"}).status_code == 200
    assert as_instructor.get(f"{BASE}/{own}/reliability").status_code == 200
    assert as_admin.get(f"{BASE}/{made['id']}/reliability").status_code == 200
