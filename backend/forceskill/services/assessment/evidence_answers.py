"""A trial's predicted expert scores as its reference's stored evidence allows them.

Per target (each expert and the consensus) the answer carries the evidence's verdict (the
permutation p and its Holm correction), the constant's CV+ interval and, only where the target
is reliable (Holm-corrected p below 0.05 and better than the constant), the pre-specified
predictor's score with its CV+ interval. ``headline`` is true only where the score is shown and
the trial lies inside the reference on the predictor's features. A trial the reference learnt
from (its fitted parameters are a reference trial's, bit for bit) is answered as the evidence
judged it, by the reference learnt without its subject (``held_out``), never by itself. While
the evidence is being computed (or could not be) there are no targets and ``message`` says why.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from forceskill.analysis import evidence
from forceskill.analysis.evidence import TrialInterval
from forceskill.analysis.features import PARAMETER_NAMES
from forceskill.analysis.pipeline import ReferenceModel as Reference
from forceskill.analysis.prespecified import (
    FoldAxes,
    HeldOut,
    NewTrialError,
    fold_axes,
    held_out,
    new_trial_answer,
    trial_points,
)
from forceskill.services.assessment import fitting, reference_evidence
from forceskill.storage.models import ReferenceModel

_AXES: dict[tuple[str, str], tuple[FoldAxes, dict[str, HeldOut]]] = {}


def _axes(
    row: ReferenceModel, model: Reference, stored: dict[str, Any]
) -> tuple[FoldAxes, dict[str, HeldOut]]:
    """The version's axes refit without each of its evidence's folds and each target's
    held-out errors on them (cached per version and unit: both are immutable)."""
    key = (row.version, stored["unit"])
    if key not in _AXES:
        groups = np.array([stored["trials"][label]["fold"] for label in model.labels])
        axes = fold_axes(np.array(model.parameters), groups)
        targets = evidence.score_targets(model.scores)
        _AXES[key] = axes, {t: held_out(axes, targets[t]) for t in stored["targets"]}
    return _AXES[key]


def _settings(stored: dict[str, Any]) -> dict[str, Any]:
    keys = ("unit", "prespecified", "permutations", "seed", "alpha", "level", "family")
    return {k: stored[k] for k in keys}


def _answer(
    target: str,
    verdict: dict[str, Any],
    interval: TrialInterval,
    outside: list[dict[str, Any]],
    held_out: bool,
) -> dict[str, Any]:
    """One target's answer; the predictor's score and interval only where it is reliable."""
    reliable = bool(verdict["reliable"])
    record = verdict["interval"]
    return {
        "target": target,
        "reliable": reliable,
        "headline": reliable and not outside,
        "held_out": held_out,
        "score": interval.score if reliable else None,
        "low": interval.low if reliable else None,
        "high": interval.high if reliable else None,
        "constant": interval.constant,
        "constant_low": interval.constant_low,
        "constant_high": interval.constant_high,
        "level": record["level"],
        "interval_method": record["method"],
        "mean_width": record["mean_width"],
        "constant_mean_width": record["constant_mean_width"],
        "permutation_p": verdict["permutation_p"],
        "permutation_p_holm": verdict["permutation_p_holm"],
        "held_out_mae": verdict["held_out_mae"],
        "baseline_mae": verdict["baseline_mae"],
        "statement": verdict["statement"],
        "outside": outside,
    }


def trial_answers(
    session: Session, row: ReferenceModel, parameters: Mapping[str, float]
) -> dict[str, Any]:
    """A fitted trial's answers on `row` (its stored analysis' ``parameters``); only reads."""
    return answers_on(reference_evidence.evidence_state(session, row), row, parameters)


def answers_on(
    state: dict[str, Any], row: ReferenceModel, parameters: Mapping[str, float]
) -> dict[str, Any]:
    """A fitted trial's answers on `row` given its ``evidence_state`` (read once for many)."""
    base = {"state": state["state"], "message": state["message"], "job_id": state["job_id"]}
    stored = state["evidence"]
    if stored is None:
        return base | {"targets": {}, "skipped": {}}
    model = fitting.reference_of(row)
    x = np.array([float(parameters[name]) for name in PARAMETER_NAMES])
    features = set(evidence.PRESPECIFIED.features)
    outside = [m for m in model.outside(model.coordinates(x)) if m["name"] in features]
    targets = evidence.score_targets(model.scores)
    same = np.flatnonzero(np.all(np.array(model.parameters) == x, axis=1))
    own = stored["trials"][model.labels[same[0]]]["predictions"] if len(same) else None
    answers = {}
    try:
        axes, errors = _axes(row, model, stored)
        points = trial_points(axes, x) if own is None else None
        for target, verdict in stored["targets"].items():
            interval = (
                TrialInterval(**own[target])
                if own is not None
                else new_trial_answer(
                    axes,
                    targets[target],
                    x,
                    verdict["interval"]["level"],
                    errors[target],
                    points,
                )
            )
            answers[target] = _answer(target, verdict, interval, outside, own is not None)
    except NewTrialError as exc:
        failed = {"state": reference_evidence.FAILED, "message": str(exc)}
        return base | failed | {"targets": {}, "skipped": {}}
    return base | _settings(stored) | {"targets": answers, "skipped": stored["skipped"]}
