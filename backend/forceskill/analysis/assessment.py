"""Strict, nested leave-one-out of expert-score prediction, with baselines and intervals.

Everything a reference learns from its trials is learnt by :func:`learn` from the training
trials alone: the standardisation, the PCA and its sign convention
(:func:`~forceskill.analysis.features.fit_reference_transform`), every candidate predictor of
:data:`~forceskill.analysis.experts.CANDIDATES` and, per target (an expert, or the consensus:
the mean of the available experts' scores), the choice of one headline predictor. That choice
is made by an inner leave-one-out in which the feature axes are refit without the inner
held-out trial too; the chosen predictor's inner residuals give a split-conformal prediction
interval (the ``ceil(level (m + 1))``-th smallest of the ``m`` absolute residuals, clamped
to the score scale).

:func:`nested_loo` wraps the whole of :func:`learn` in an outer leave-one-out, so a trial's
LOO prediction *is* its prediction against a reference learnt without it, and the reported
error, rank correlation and interval coverage are those of the whole procedure. Beside it
stands the constant baseline: predict the mean of the other trials' scores.

Arrays: ``parameters`` (n, 8) in :data:`~forceskill.analysis.features.PARAMETER_NAMES` order;
``targets`` maps a target name to scores (n,), NaN where the trial is unrated.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from forceskill.analysis.experts import (
    CANDIDATES,
    SCORE_RANGE,
    smoother_weights,
    spearman_or_none,
)
from forceskill.analysis.features import (
    FEATURE_NAMES,
    PARAMETER_NAMES,
    ReferenceTransform,
    fit_reference_transform,
)

CONSENSUS = "consensus"
DEFAULT_LEVEL = 0.8
MIN_RATED = 4  # a target needs this many rated training trials (3 left in every inner fold)

Candidate = tuple[str, tuple[str, ...]]


def candidate_name(candidate: Candidate) -> str:
    """``method(space, ...)``: how a candidate predictor is named in reports."""
    method, space = candidate
    return f"{method}({', '.join(space)})"


def coordinate_table(
    transform: ReferenceTransform, parameters: np.ndarray
) -> dict[str, np.ndarray]:
    """Every named coordinate (PCs, features, raw parameters) of trials (n, 8): name -> (n,)."""
    p = np.atleast_2d(np.asarray(parameters, dtype=float))
    pcs = transform.project(p)
    features = transform.features(p)
    table = {f"pc{j + 1}": pcs[:, j] for j in range(pcs.shape[1])}
    table |= {name: features[:, j] for j, name in enumerate(FEATURE_NAMES)}
    table |= {name: p[:, j] for j, name in enumerate(PARAMETER_NAMES)}
    return table


def conformal_half_width(residuals: Sequence[float], level: float) -> float | None:
    """Split-conformal half-width: the ``ceil(level (m + 1))``-th smallest absolute residual.

    None when ``m`` is too small for that rank (the interval is then the whole scale).
    """
    r = np.sort(np.abs(np.asarray(residuals, dtype=float)))
    rank = math.ceil(level * (len(r) + 1) - 1e-9)
    return None if rank > len(r) or rank < 1 else float(r[rank - 1])


def _clip(value: float) -> float:
    return min(max(float(value), SCORE_RANGE[0]), SCORE_RANGE[1])


@dataclass(frozen=True)
class Interval:
    """One prediction with its interval; ``extrapolated``: outside the training points."""

    score: float
    low: float
    high: float
    extrapolated: bool


@dataclass(frozen=True, eq=False)
class Headline:
    """The predictor a reference chose for one target, ready to predict new trials.

    ``points`` are the rated training trials' coordinates in ``space`` (on the reference's own
    axes), ``half_width`` the conformal half-width (None: the whole scale), ``inner_mae`` each
    candidate's inner leave-one-out MAE (the basis of the choice).
    """

    target: str
    method: str
    space: tuple[str, ...]
    points: np.ndarray
    scores: np.ndarray
    half_width: float | None
    inner_mae: dict[str, float]
    inner_loo: dict[str, np.ndarray]
    rated: np.ndarray

    @property
    def name(self) -> str:
        return candidate_name((self.method, self.space))

    def __eq__(self, other: object) -> bool:
        """Equal when every stored number is (arrays compared element-wise)."""
        if not isinstance(other, Headline):
            return NotImplemented
        return _headline_to_dict(self) == _headline_to_dict(other)

    __hash__ = None  # type: ignore[assignment]  # mutable arrays inside

    def predict(self, coordinates: Mapping[str, float | np.ndarray]) -> Interval:
        query = np.array([float(np.asarray(coordinates[n]).ravel()[0]) for n in self.space])
        weights, extrapolated = smoother_weights(self.method, self.points, query)
        score = _clip(weights @ self.scores)
        if self.half_width is None:
            low, high = SCORE_RANGE
        else:
            low, high = _clip(score - self.half_width), _clip(score + self.half_width)
        return Interval(score, float(low), float(high), extrapolated)


@dataclass(frozen=True)
class Learned:
    """What a reference learns from its training trials: axes and one headline per target."""

    transform: ReferenceTransform
    headlines: dict[str, Headline]

    def predict(self, parameters: np.ndarray) -> dict[str, Interval]:
        """Each target's headline prediction of one trial's parameter vector (8,)."""
        table = coordinate_table(self.transform, np.asarray(parameters, dtype=float)[None, :])
        return {t: h.predict(table) for t, h in self.headlines.items()}


def _assessable(targets: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    return {
        t: np.asarray(y, dtype=float)
        for t, y in targets.items()
        if np.isfinite(np.asarray(y, dtype=float)).sum() >= MIN_RATED
    }


def _inner_loo(
    parameters: np.ndarray, targets: Mapping[str, np.ndarray]
) -> dict[str, dict[Candidate, np.ndarray]]:
    """Per target and candidate, LOO predictions (n,) with the axes refit in every fold.

    NaN where the trial is unrated. Weights are shared between targets rated on the same
    trials (each predictor is linear in the scores).
    """
    n = len(parameters)
    masks = {t: np.isfinite(y) for t, y in targets.items()}
    loo = {t: {c: np.full(n, np.nan) for c in CANDIDATES} for t in targets}
    for j in range(n):
        rated_here = [t for t, m in masks.items() if m[j]]
        if not rated_here:
            continue
        others = np.arange(n) != j
        table = coordinate_table(fit_reference_transform(parameters[others]), parameters)
        for candidate in CANDIDATES:
            method, space = candidate
            x = np.column_stack([table[name] for name in space])
            cache: dict[bytes, np.ndarray] = {}
            for t in rated_here:
                train = masks[t] & others
                key = train.tobytes()
                if key not in cache:
                    cache[key] = smoother_weights(method, x[train], x[j])[0]
                loo[t][candidate][j] = _clip(cache[key] @ targets[t][train])
    return loo


def learn(
    parameters: np.ndarray, targets: Mapping[str, np.ndarray], level: float = DEFAULT_LEVEL
) -> Learned:
    """Learn the axes and, per target, the headline predictor and its interval.

    Parameters
    ----------
    parameters : ndarray, shape (n, 8)
        The training trials' force-model parameters.
    targets : mapping of target name to ndarray (n,)
        Scores, NaN where unrated; targets with fewer than :data:`MIN_RATED` are skipped.
    level : float
        Nominal coverage of the prediction interval.

    Returns
    -------
    Learned
    """
    p = np.asarray(parameters, dtype=float)
    usable = _assessable(targets)
    transform = fit_reference_transform(p)
    table = coordinate_table(transform, p)
    loo = _inner_loo(p, usable)
    headlines = {}
    for t, y in usable.items():
        rated = np.isfinite(y)
        mae = {c: float(np.mean(np.abs(loo[t][c][rated] - y[rated]))) for c in CANDIDATES}
        best = min(CANDIDATES, key=lambda c: (mae[c], CANDIDATES.index(c)))
        method, space = best
        headlines[t] = Headline(
            target=t,
            method=method,
            space=space,
            points=np.column_stack([table[name][rated] for name in space]),
            scores=y[rated],
            half_width=conformal_half_width(loo[t][best][rated] - y[rated], level),
            inner_mae={candidate_name(c): mae[c] for c in CANDIDATES},
            inner_loo={candidate_name(c): loo[t][c][rated] for c in CANDIDATES},
            rated=rated,
        )
    return Learned(transform=transform, headlines=headlines)


@dataclass(frozen=True)
class TargetRecord:
    """The honest record of one target: the whole procedure's LOO against the baseline."""

    target: str
    predictor: str
    method: str
    space: tuple[str, ...]
    n_rated: int
    loo_mae: float
    baseline_mae: float
    beats_baseline: bool
    spearman: float | None
    interval_coverage: float
    level: float
    half_width: float | None
    selected: dict[str, int]
    candidates: list[dict[str, Any]]

    def to_dict(self) -> dict[str, Any]:
        return {
            "target": self.target,
            "predictor": self.predictor,
            "method": self.method,
            "space": list(self.space),
            "n_rated": self.n_rated,
            "loo_mae": self.loo_mae,
            "baseline_mae": self.baseline_mae,
            "beats_baseline": self.beats_baseline,
            "spearman": self.spearman,
            "interval_coverage": self.interval_coverage,
            "level": self.level,
            "half_width": self.half_width,
            "selected": dict(self.selected),
            "candidates": [dict(c) for c in self.candidates],
        }


def baseline_loo(scores: np.ndarray) -> np.ndarray:
    """The constant baseline's LOO predictions: the mean of the other rated trials' scores."""
    y = np.asarray(scores, dtype=float)
    rated = np.isfinite(y)
    total, count = y[rated].sum(), rated.sum()
    result = np.full(len(y), np.nan)
    result[rated] = (total - y[rated]) / (count - 1)
    return result


@dataclass(frozen=True)
class NestedLoo:
    """Outer folds (one per trial), their held-out predictions and each target's record."""

    full: Learned
    folds: tuple[Learned, ...]
    predictions: tuple[dict[str, Interval], ...]
    records: dict[str, TargetRecord]


def nested_loo(
    parameters: np.ndarray,
    targets: Mapping[str, np.ndarray],
    level: float = DEFAULT_LEVEL,
    progress: Callable[[int, int], None] | None = None,
) -> NestedLoo:
    """Learn on all trials, then leave each trial out of the whole of :func:`learn`.

    Parameters
    ----------
    parameters : ndarray, shape (n, 8)
    targets : mapping of target name to ndarray (n,), NaN where unrated
    level : float
        Nominal interval coverage.
    progress : callable(done, total), optional
        Called after each outer fold (builds take seconds; the CLI shows it).

    Returns
    -------
    NestedLoo
        ``predictions[i]``: trial i's predictions by the fold that never saw it, per target.
    """
    p = np.asarray(parameters, dtype=float)
    usable = _assessable(targets)
    full = learn(p, usable, level)
    folds, predictions = [], []
    n = len(p)
    for i in range(n):
        keep = np.arange(n) != i
        fold = learn(p[keep], {t: y[keep] for t, y in usable.items()}, level)
        folds.append(fold)
        predictions.append(fold.predict(p[i]))
        if progress is not None:
            progress(i + 1, n)
    records = {}
    for t, headline in full.headlines.items():
        y = usable[t]
        rated = np.flatnonzero(np.isfinite(y))
        scored = [i for i in rated if t in predictions[i]]
        loo = np.array([predictions[i][t].score for i in scored])
        truth = y[scored]
        covered = [predictions[i][t].low <= y[i] <= predictions[i][t].high for i in scored]
        loo_mae = float(np.mean(np.abs(loo - truth)))
        baseline_mae = float(np.nanmean(np.abs(baseline_loo(y) - y)))
        records[t] = TargetRecord(
            target=t,
            predictor=headline.name,
            method=headline.method,
            space=headline.space,
            n_rated=len(rated),
            loo_mae=loo_mae,
            baseline_mae=baseline_mae,
            beats_baseline=bool(loo_mae < baseline_mae),
            spearman=spearman_or_none(loo, truth),
            interval_coverage=float(np.mean(covered)),
            level=level,
            half_width=headline.half_width,
            selected=dict(Counter(folds[i].headlines[t].name for i in scored)),
            candidates=[
                {
                    "predictor": name,
                    "loo_mae": headline.inner_mae[name],
                    "spearman": spearman_or_none(headline.inner_loo[name], headline.scores),
                }
                for name in headline.inner_mae
            ],
        )
    return NestedLoo(full=full, folds=tuple(folds), predictions=tuple(predictions), records=records)


def consensus_scores(targets: Mapping[str, np.ndarray]) -> np.ndarray:
    """Per trial the mean of the available experts' scores (NaN where nobody rated it)."""
    table = np.column_stack([np.asarray(y, dtype=float) for y in targets.values()])
    counts = np.isfinite(table).sum(axis=1)
    sums = np.nansum(table, axis=1)
    return np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)


def no_prediction_sentence(target: str, loo_mae: float, baseline_mae: float) -> str:
    """The honest statement shown instead of a score that does not beat the baseline."""
    whose = "the experts' consensus" if target == CONSENSUS else "this expert's"
    return (
        f"force does not predict {whose} score on this reference (error {loo_mae:.2f} vs "
        f"{baseline_mae:.2f} for always guessing the average)"
    )


def outside_reference(
    coordinates: Mapping[str, float], ranges: Mapping[str, tuple[float, float]]
) -> list[dict[str, Any]]:
    """Coordinates of a trial outside the reference trials' range: name, side, value, bound."""
    marks = []
    for name, (low, high) in ranges.items():
        value = float(coordinates[name])
        if value < low or value > high:
            side = "below" if value < low else "above"
            marks.append(
                {"name": name, "side": side, "value": value, "bound": low if value < low else high}
            )
    return marks


def _headline_to_dict(h: Headline) -> dict[str, Any]:
    return {
        "target": h.target,
        "method": h.method,
        "space": list(h.space),
        "points": h.points.tolist(),
        "scores": h.scores.tolist(),
        "half_width": h.half_width,
        "inner_mae": dict(h.inner_mae),
        "inner_loo": {k: v.tolist() for k, v in h.inner_loo.items()},
        "rated": h.rated.tolist(),
    }


def _headline_from_dict(data: Mapping[str, Any]) -> Headline:
    return Headline(
        target=str(data["target"]),
        method=str(data["method"]),
        space=tuple(data["space"]),
        points=np.array(data["points"], dtype=float),
        scores=np.array(data["scores"], dtype=float),
        half_width=None if data["half_width"] is None else float(data["half_width"]),
        inner_mae={k: float(v) for k, v in data["inner_mae"].items()},
        inner_loo={k: np.array(v, dtype=float) for k, v in data["inner_loo"].items()},
        rated=np.array(data["rated"], dtype=bool),
    )


def _record_from_dict(data: Mapping[str, Any]) -> TargetRecord:
    return TargetRecord(
        target=str(data["target"]),
        predictor=str(data["predictor"]),
        method=str(data["method"]),
        space=tuple(data["space"]),
        n_rated=int(data["n_rated"]),
        loo_mae=float(data["loo_mae"]),
        baseline_mae=float(data["baseline_mae"]),
        beats_baseline=bool(data["beats_baseline"]),
        spearman=None if data["spearman"] is None else float(data["spearman"]),
        interval_coverage=float(data["interval_coverage"]),
        level=float(data["level"]),
        half_width=None if data["half_width"] is None else float(data["half_width"]),
        selected={k: int(v) for k, v in data["selected"].items()},
        candidates=[dict(c) for c in data["candidates"]],
    )


@dataclass(frozen=True)
class ReferenceAssessment:
    """A reference's headline predictors, their honest records and every trial's LOO answer.

    ``loo[label][target]`` is the trial's prediction by the reference learnt without it;
    ``ranges`` the reference trials' min and max of every coordinate a headline or a feature
    reads, for the extrapolation marks.
    """

    level: float
    headlines: dict[str, Headline]
    records: dict[str, TargetRecord]
    loo: dict[str, dict[str, Interval]]
    ranges: dict[str, tuple[float, float]]

    def predict(self, coordinates: Mapping[str, float]) -> dict[str, dict[str, Any]]:
        """Per target one answer: score, interval, whether to trust it, and why not.

        ``reliable`` is true when the headline beat the constant baseline in the nested
        leave-one-out and the trial lies inside the reference on the headline's coordinates
        (and, for interpolation, inside the rated trials' hull). ``statement`` replaces the
        score for display when the predictor does not beat the baseline.
        """
        answers = {}
        for target, headline in self.headlines.items():
            record = self.records[target]
            interval = headline.predict(coordinates)
            outside = outside_reference(
                coordinates, {n: self.ranges[n] for n in headline.space if n in self.ranges}
            )
            answers[target] = {
                "score": interval.score,
                "low": interval.low,
                "high": interval.high,
                "level": self.level,
                "reliable": record.beats_baseline and not interval.extrapolated and not outside,
                "predictor": record.predictor,
                "method": record.method,
                "space": list(record.space),
                "loo_mae": record.loo_mae,
                "baseline_mae": record.baseline_mae,
                "beats_baseline": record.beats_baseline,
                "spearman": record.spearman,
                "interval_coverage": record.interval_coverage,
                "extrapolated": interval.extrapolated,
                "outside": outside,
                "statement": None
                if record.beats_baseline
                else no_prediction_sentence(target, record.loo_mae, record.baseline_mae),
            }
        return answers

    def report(self) -> dict[str, Any]:
        """``forceskill reference report --json``: per target the record, per trial its LOO."""
        keys = ("predictor", "loo_mae", "baseline_mae", "beats_baseline", "spearman")
        return {
            "experts": {
                t: {k: getattr(r, k) for k in keys} | {"interval_coverage": r.interval_coverage}
                for t, r in self.records.items()
            },
            "trials": {
                label: {"loo_predictions": {t: i.score for t, i in answers.items()}}
                for label, answers in self.loo.items()
            },
        }

    def to_dict(self) -> dict[str, Any]:
        return {
            "level": self.level,
            "headlines": {t: _headline_to_dict(h) for t, h in self.headlines.items()},
            "records": {t: r.to_dict() for t, r in self.records.items()},
            "loo": {
                label: {t: vars(i).copy() for t, i in answers.items()}
                for label, answers in self.loo.items()
            },
            "ranges": {n: list(r) for n, r in self.ranges.items()},
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ReferenceAssessment:
        return cls(
            level=float(data["level"]),
            headlines={t: _headline_from_dict(h) for t, h in data["headlines"].items()},
            records={t: _record_from_dict(r) for t, r in data["records"].items()},
            loo={
                label: {t: Interval(**i) for t, i in answers.items()}
                for label, answers in data["loo"].items()
            },
            ranges={n: (float(r[0]), float(r[1])) for n, r in data["ranges"].items()},
        )


def assess_reference(
    labels: Sequence[str],
    parameters: np.ndarray,
    targets: Mapping[str, np.ndarray],
    level: float = DEFAULT_LEVEL,
    progress: Callable[[int, int], None] | None = None,
) -> ReferenceAssessment:
    """Run :func:`nested_loo` on a reference's trials and keep what reports and fits need."""
    p = np.asarray(parameters, dtype=float)
    result = nested_loo(p, targets, level, progress)
    table = coordinate_table(result.full.transform, p)
    names = list(FEATURE_NAMES) + [
        n for h in result.full.headlines.values() for n in h.space if n not in FEATURE_NAMES
    ]
    return ReferenceAssessment(
        level=level,
        headlines=result.full.headlines,
        records=result.records,
        loo=dict(zip(labels, result.predictions, strict=True)),
        ranges={n: (float(table[n].min()), float(table[n].max())) for n in dict.fromkeys(names)},
    )
