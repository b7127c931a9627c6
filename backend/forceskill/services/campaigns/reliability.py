"""A campaign's reliability, computed from its final ratings whenever it is asked for (so it
follows the ratings as they land): per form item and for the total, the ICC form its design
allows and Krippendorff's ordinal alpha; each rater's bias on the total; and the active
reference's held-out prediction against the raters' consensus (docs/campaigns.md).
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from forceskill.analysis.experts import RatingsError
from forceskill.analysis.reliability import (
    MIN_ITEMS,
    alpha_estimate,
    icc,
    model_agreement,
    rater_bias,
)
from forceskill.reference_data import SCORE_SCALE
from forceskill.services.accounts.access import Principal
from forceskill.services.assessment.fitting import reference_of
from forceskill.services.assessment.stored import stored_analyses
from forceskill.services.campaigns.campaigns import campaign_form, managed_campaign
from forceskill.services.campaigns.forms import Form
from forceskill.storage.base import utcnow
from forceskill.storage.models import Cohort, ReferenceModel, Subject, Trial, User
from forceskill.storage.models_campaigns import (
    Campaign,
    CampaignItem,
    CampaignRater,
    CampaignRating,
)

TOTAL = "total"


def final_table(session: Session, campaign: Campaign, form: Form) -> dict[str, Any]:
    """The final ratings as tables (n_items, n_raters) per item key and for the total, NaN
    where unrated; items by id and raters by account id."""
    items = [i.id for i in campaign.items]
    raters = list(
        session.scalars(
            select(CampaignRater.user_id)
            .where(CampaignRater.campaign_id == campaign.id)
            .order_by(CampaignRater.user_id)
        )
    )
    row_of = {item: r for r, item in enumerate(items)}
    col_of = {rater: c for c, rater in enumerate(raters)}
    keys = [i.key for i in form.items]
    tables = {k: np.full((len(items), len(raters)), np.nan) for k in [*keys, TOTAL]}
    ratings = session.scalars(
        select(CampaignRating).where(
            CampaignRating.campaign_id == campaign.id, CampaignRating.final.is_(True)
        )
    )
    n_final = 0
    for rating in ratings:
        r, c = row_of[rating.item_id], col_of[rating.rater_id]
        for key in keys:
            tables[key][r, c] = rating.scores[key]
        tables[TOTAL][r, c] = sum(rating.scores[k] for k in keys)
        n_final += 1
    return {"items": items, "raters": raters, "tables": tables, "n_final": n_final}


def _estimate(value: Any) -> dict[str, Any] | None:
    return None if value is None else asdict(value)


def _coefficients(table: np.ndarray, k: int, seed: int) -> dict[str, Any]:
    """ICC and alpha of one table, each None with its reason when it cannot be computed yet."""
    out: dict[str, Any] = {"icc": None, "icc_reason": None, "alpha": None, "alpha_reason": None}
    try:
        result = icc(table, k)
        out["icc"] = {
            "design": result.design,
            "k": result.k,
            "single": _estimate(result.single),
            "average": _estimate(result.average),
        }
    except RatingsError as error:
        out["icc_reason"] = str(error)
    try:
        out["alpha"] = _estimate(alpha_estimate(table, seed))
    except RatingsError as error:
        out["alpha_reason"] = str(error)
    return out


def _reference_labels(
    session: Session, row: ReferenceModel, trial_ids: list[int]
) -> dict[int, str]:
    """Trial id -> its name among the active reference's own trials, for those it learnt from:
    the shipped reference the reference cohort's, a site build its cohorts', a campaign's that
    campaign's trials."""
    provenance = row.provenance or {}
    rows = session.execute(
        select(Trial.id, Trial.label, Subject.code, Subject.cohort_id)
        .join(Subject)
        .where(Trial.id.in_(trial_ids))
    ).all()
    if provenance.get("source") == "campaign":
        learnt = set(
            session.scalars(
                select(CampaignItem.trial_id).where(
                    CampaignItem.campaign_id == provenance["campaign"]["id"]
                )
            )
        )
        rows = [r for r in rows if r.id in learnt]
    else:
        if provenance.get("source") == "site":
            cohorts = {c["id"] for c in provenance.get("cohorts", [])}
        else:
            shipped = select(Cohort.id).where(Cohort.is_reference.is_(True))
            cohorts = set(session.scalars(shipped))
        rows = [r for r in rows if r.cohort_id in cohorts]
    loo = reference_of(row).assessment.loo
    labels = {}
    for r in rows:
        label = next((n for n in (f"{r.code}/{r.label}", r.label) if n in loo), None)
        if label is not None:
            labels[r.id] = label
    return labels


def held_out_predictions(session: Session, trial_ids: list[int]) -> dict[int, float]:
    """Per trial the active reference's consensus prediction from a reference learnt without
    it: its strict leave-one-out answer for the reference's own trials, its stored fit's
    prediction for any other (never learnt from); absent when neither exists."""
    row = session.scalar(select(ReferenceModel).where(ReferenceModel.is_active.is_(True)))
    if row is None:
        return {}
    fitted = stored_analyses(session, trial_ids, row)
    loo = reference_of(row).assessment.loo
    own = _reference_labels(session, row, trial_ids)
    result: dict[int, float] = {}
    for trial_id in trial_ids:
        if trial_id in own:
            answer = loo[own[trial_id]].get("consensus")
            if answer is not None:
                result[trial_id] = float(answer.score)
            continue
        stored = fitted.get(trial_id, {}).get("predictions", {}).get("consensus")
        if stored is not None and stored.get("score") is not None:
            result[trial_id] = float(stored["score"])
    return result


def _model(
    session: Session, campaign: Campaign, form: Form, table: np.ndarray, items: list[int]
) -> dict[str, Any]:
    """The held-out consensus predictions (0-3) against the raters' mean total, put on 0-3 in
    proportion to the form's total range (the thesis form is on 0-3 already)."""
    low, high = form.total_range
    top = SCORE_SCALE[1]
    trial_of = {i.id: i.trial_id for i in campaign.items}
    rated = [r for r in range(len(items)) if np.isfinite(table[r]).any()]
    predictions = held_out_predictions(session, [trial_of[items[r]] for r in rated])
    pairs = [
        (predictions[trial_of[items[r]]], (np.nanmean(table[r]) - low) / (high - low) * top)
        for r in rated
        if trial_of[items[r]] in predictions
    ]
    out: dict[str, Any] = {
        "n_rated_items": len(rated),
        "n_predicted": len(pairs),
        "scale": f"0-{top}",
        "result": None,
        "reason": None,
    }
    if len(pairs) < MIN_ITEMS:
        out["reason"] = (
            f"the model is compared on at least {MIN_ITEMS} rated items with a held-out "
            f"prediction, there are {len(pairs)}"
        )
        return out
    p, c = np.array(pairs).T
    agreement = model_agreement(p, c, campaign.seed)
    out["result"] = asdict(agreement)
    return out


def reliability(session: Session, principal: Principal, campaign_id: int) -> dict[str, Any]:
    """The campaign's reliability now, from its final ratings (its managers only)."""
    campaign = managed_campaign(session, principal, campaign_id)
    form = campaign_form(session, campaign)
    data = final_table(session, campaign, form)
    k, seed = campaign.ratings_per_trial, campaign.seed
    tables = data["tables"]
    names = {
        u.id: u.display_name
        for u in session.scalars(select(User).where(User.id.in_(data["raters"])))
    }
    biases = [
        asdict(b)
        | {"rater": data["raters"][b.rater], "display_name": names[data["raters"][b.rater]]}
        for b in rater_bias(tables[TOTAL])
    ]
    return {
        "campaign_id": campaign.id,
        "computed_at": utcnow(),
        "n_final": data["n_final"],
        "n_items": len(data["items"]),
        "n_raters": len(data["raters"]),
        "ratings_per_trial": k,
        "design": "crossed" if k == len(data["raters"]) else "one_way",
        "seed": seed,
        "items": [
            {"key": item.key, "label": item.label} | _coefficients(tables[item.key], k, seed)
            for item in form.items
        ],
        "total": {"key": TOTAL, "label": "Total"} | _coefficients(tables[TOTAL], k, seed),
        "raters": biases,
        "model": _model(session, campaign, form, tables[TOTAL], data["items"]),
    }
