"""A campaign over the 18 reference trials (issue 26): the model against the raters uses the
shipped reference's strict leave-one-out predictions, and a closed campaign's final ratings
become a new site reference version (each rater a target, their consensus the mean) through
the reference build, versions and activate path."""

from __future__ import annotations

import numpy as np
import pytest
from sqlalchemy import select
from tests import factories

from forceskill.analysis.assessment import baseline_loo
from forceskill.reference_data import load_trials
from forceskill.services.accounts.access import ROLE_SCOPES, Principal
from forceskill.services.assessment import fitting, reference_versions
from forceskill.services.assessment.reference_cohort import import_reference
from forceskill.services.campaigns import campaigns, queue, ratings, reliability, to_reference
from forceskill.services.errors import Conflict
from forceskill.services.jobs.registry import handler_for
from forceskill.storage.models import ReferenceModel, Trial, UserRole
from forceskill.storage.models_campaigns import CampaignItem, CampaignRater, CampaignState


def _principal(user) -> Principal:  # type: ignore[no-untyped-def]
    return Principal(user=user, scopes=ROLE_SCOPES[user.role], via="session")


@pytest.fixture
def rated_campaign(session):  # type: ignore[no-untyped-def]
    """The reference cohort in a crossed thesis-form campaign, its three raters scoring each
    trial as experts A, C and D did (0-3; the unrated trials as expert A's mean, rounded)."""
    cohort_id = import_reference(session, None, reference_force_n=10.0).cohort_id
    fitting.active_reference(session)
    admin = _principal(factories.user(session, "campaign-admin@test.local", UserRole.ADMIN))
    raters = [factories.user(session, f"r{i}@test.local", UserRole.RATER) for i in range(3)]
    trials = list(session.scalars(select(Trial).where(Trial.subject.has(cohort_id=cohort_id))))
    campaign = campaigns.create_campaign(
        session, admin, name="Reference, blinded", form_key="thesis", form_version=None,
        trial_ids=[t.id for t in trials], rater_ids=[r.id for r in raters],
        ratings_per_trial=3, seed=7,
    )  # fmt: skip
    shipped = {t.label: t for t in load_trials()}
    for rater, expert in zip(raters, ("A", "C", "D"), strict=True):
        principal = _principal(rater)
        while (item := queue.next_item(session, principal, campaign.id)) is not None:
            trial = session.get_one(Trial, session.get_one(CampaignItem, item["item"]).trial_id)
            score = shipped[trial.label].scores[expert]
            ratings.save_rating(
                session, principal, campaign.id, item_id=item["item"],
                scores={"proficiency": 2 if score is None else score}, final=True,
                comment="", reason=None,
            )  # fmt: skip
    return admin, campaign


def test_the_model_is_compared_on_the_references_leave_one_out_predictions(session, rated_campaign):
    admin, campaign = rated_campaign
    result = reliability.reliability(session, admin, campaign.id)
    model = result["model"]
    assert model["n_predicted"] == 18 and model["result"] is not None
    loo = fitting.reference_of(fitting.active_reference(session)).assessment.loo
    items = sorted(campaign.items, key=lambda i: i.id)
    table = reliability.final_table(session, campaign, campaigns.campaign_form(session, campaign))
    consensus = np.nanmean(table["tables"]["total"], axis=1)
    labels = [session.get_one(Trial, i.trial_id).label for i in items]
    predicted = np.array([loo[label]["consensus"].score for label in labels])
    assert model["result"]["mae"] == pytest.approx(np.mean(np.abs(predicted - consensus)))
    baseline = np.mean(np.abs(baseline_loo(consensus) - consensus))
    assert model["result"]["baseline_mae"] == pytest.approx(baseline)


def test_a_closed_campaign_becomes_a_reference_version_that_can_be_activated(
    session, session_factory, rated_campaign
):
    admin, campaign = rated_campaign
    with pytest.raises(Conflict, match="close the campaign first"):
        to_reference.request_reference(session, admin, campaign.id, name="From the campaign")
    campaigns.set_state(session, admin, campaign.id, state=CampaignState.CLOSED)
    job = to_reference.request_reference(session, admin, campaign.id, name="From the campaign")
    session.flush()
    result = handler_for(job.kind)(session_factory, dict(job.params), lambda f, m: None)
    session.expire_all()
    row = session.get_one(ReferenceModel, result["reference_id"])
    assert row.provenance["source"] == "campaign" and not row.is_active
    assert row.provenance["campaign"]["id"] == campaign.id
    assert (row.provenance["n_trials"], row.provenance["n_surgeon"]) == (18, 2)
    model = fitting.reference_of(row)
    raters = {to_reference.rater_target(r.user_id) for r in _raters(session, campaign.id)}
    assert set(model.scores) == raters  # each rater's scores kept as a target
    assert "consensus" in model.assessment.records
    activated = reference_versions.activate_version(session, admin, row.id)
    assert activated.is_active
    again = reliability.reliability(session, admin, campaign.id)["model"]
    assert again["n_predicted"] == 18  # the campaign's own trials, by leave-one-out


def _raters(session, campaign_id: int):  # type: ignore[no-untyped-def]
    return list(
        session.scalars(select(CampaignRater).where(CampaignRater.campaign_id == campaign_id))
    )
