"""Expert ratings: agreement between raters and score predictors with honest errors.

Agreement is the intraclass correlation in the six Shrout-Fleiss forms with 95 % confidence
intervals (the thesis reports ICC(2,1) of 0.45 for four experts on 15 trials, 5.5).

Predictors map a trial's position (features, principal components or ``v_L, v_U``) to one
expert's 0-3 score: the thesis' 1-nearest-neighbour regression (6.3.2), its linear
interpolation over the parameter planes (Fig. 5.13) and two alternatives (k-NN with k = 3 and
ridge regression), all in :data:`CANDIDATES`. Every one is linear in the scores
(:func:`smoother_weights`). Their strict, nested leave-one-out evaluation and the choice of one
headline predictor per expert live in :mod:`forceskill.analysis.assessment`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from scipy import stats
from scipy.spatial import Delaunay, QhullError

ICC_FORMS = ("ICC1", "ICC2", "ICC3", "ICC1k", "ICC2k", "ICC3k")
SCORE_RANGE = (0.0, 3.0)


class RatingsError(ValueError):
    """Raised for a ratings table that cannot be analysed (missing values, too small)."""


@dataclass(frozen=True)
class IntraclassCorrelation:
    """One Shrout-Fleiss ICC form with its F test and 95 % confidence interval."""

    form: str
    description: str
    icc: float
    f_statistic: float
    df1: int
    df2: int
    p_value: float
    ci_low: float
    ci_high: float

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def intraclass_correlations(
    ratings: np.ndarray, alpha: float = 0.05
) -> list[IntraclassCorrelation]:
    """All six Shrout-Fleiss ICC forms of a complete targets x raters table.

    Parameters
    ----------
    ratings : ndarray, shape (n_targets, k_raters)
        No missing values (drop incompletely rated targets first).
    alpha : float
        1 - confidence level of the intervals.

    Returns
    -------
    list of IntraclassCorrelation
        In :data:`ICC_FORMS` order: one-way random (ICC1), two-way random (ICC2, absolute
        agreement), two-way mixed (ICC3, consistency), single measures then average of k.
    """
    x = np.asarray(ratings, dtype=float)
    if x.ndim != 2 or x.shape[0] < 2 or x.shape[1] < 2:
        raise RatingsError("ratings must be a (n_targets >= 2, k_raters >= 2) table")
    if not np.all(np.isfinite(x)):
        raise RatingsError("ratings contain missing values; drop incompletely rated targets")
    n, k = x.shape
    grand = x.mean()
    ss_targets = k * np.sum((x.mean(axis=1) - grand) ** 2)
    ss_raters = n * np.sum((x.mean(axis=0) - grand) ** 2)
    ss_total = np.sum((x - grand) ** 2)
    ss_error = ss_total - ss_targets - ss_raters
    df_targets, df_raters = n - 1, k - 1
    df_error, df_within = df_targets * df_raters, n * (k - 1)
    ms_targets = ss_targets / df_targets
    ms_raters = ss_raters / df_raters
    ms_error = ss_error / df_error
    ms_within = (ss_total - ss_targets) / df_within
    if ms_targets == 0 or ms_error == 0 or ms_within == 0:
        raise RatingsError("ratings without variance between or within targets have no ICC")

    icc1 = (ms_targets - ms_within) / (ms_targets + (k - 1) * ms_within)
    icc2 = (ms_targets - ms_error) / (
        ms_targets + (k - 1) * ms_error + k * (ms_raters - ms_error) / n
    )
    icc3 = (ms_targets - ms_error) / (ms_targets + (k - 1) * ms_error)
    f1 = ms_targets / ms_within
    f3 = ms_targets / ms_error
    q = 1.0 - alpha / 2.0
    f1_low = f1 / stats.f.ppf(q, df_targets, df_within)
    f1_high = f1 * stats.f.ppf(q, df_within, df_targets)
    f3_low = f3 / stats.f.ppf(q, df_targets, df_error)
    f3_high = f3 * stats.f.ppf(q, df_error, df_targets)
    # ICC(2,1) interval: Satterthwaite degrees of freedom (McGraw & Wong 1996).
    fj = ms_raters / ms_error
    common = n * (1 + (k - 1) * icc2) - k * icc2
    v = (df_error * (k * icc2 * fj + common) ** 2) / (
        df_targets * k**2 * icc2**2 * fj**2 + common**2
    )
    f2_high = stats.f.ppf(q, n - 1, v)
    f2_low = stats.f.ppf(q, v, n - 1)
    denominator = k * ms_raters + (k * n - k - n) * ms_error
    icc2_low = n * (ms_targets - f2_high * ms_error) / (f2_high * denominator + n * ms_targets)
    icc2_high = n * (f2_low * ms_targets - ms_error) / (denominator + n * f2_low * ms_targets)

    def one(lo_f: float) -> float:
        return (lo_f - 1.0) / (lo_f + (k - 1))

    def average(single: float) -> float:
        return single * k / (1.0 + single * (k - 1))

    one_way = (f1, df_within, float(stats.f.sf(f1, df_targets, df_within)))
    two_way = (f3, df_error, float(stats.f.sf(f3, df_targets, df_error)))

    def row(form: str, text: str, value: float, test: tuple, low: float, high: float):
        f_value, df2, p_value = test
        return IntraclassCorrelation(
            form=form,
            description=text,
            icc=float(value),
            f_statistic=float(f_value),
            df1=int(df_targets),
            df2=int(df2),
            p_value=p_value,
            ci_low=float(low),
            ci_high=float(high),
        )

    icc1k = (ms_targets - ms_within) / ms_targets
    icc2k = (ms_targets - ms_error) / (ms_targets + (ms_raters - ms_error) / n)
    icc3k = (ms_targets - ms_error) / ms_targets
    return [
        row("ICC1", "one-way random, single", icc1, one_way, one(f1_low), one(f1_high)),
        row("ICC2", "two-way random, absolute, single", icc2, two_way, icc2_low, icc2_high),
        row("ICC3", "two-way mixed, consistency, single", icc3, two_way, one(f3_low), one(f3_high)),
        row("ICC1k", "one-way random, average", icc1k, one_way, 1 - 1 / f1_low, 1 - 1 / f1_high),
        row(
            "ICC2k",
            "two-way random, absolute, average",
            icc2k,
            two_way,
            average(icc2_low),
            average(icc2_high),
        ),
        row(
            "ICC3k",
            "two-way mixed, consistency, average",
            icc3k,
            two_way,
            1 - 1 / f3_low,
            1 - 1 / f3_high,
        ),
    ]


# --- score predictors -----------------------------------------------------------------------

NEAREST = "nearest_neighbour"
INTERPOLATION = "linear_interpolation"
KNN = "k_nearest_neighbours"
RIDGE = "ridge"
KNN_K = 3
RIDGE_ALPHA = 1.0
THESIS_SPACE = ("amplitude", "consistency")  # the features evaluated in [2] (6.3.2)
INTERPOLATION_PLANES = (("pc1", "pc2"), ("pc1", "pc3"), ("v_L", "v_U"))  # Fig. 5.13
RIDGE_SPACE = ("abruptness", "energy", "confidence", "amplitude", "consistency")
# Every predictor the reference trains per expert, in the order ties are broken.
CANDIDATES: tuple[tuple[str, tuple[str, ...]], ...] = (
    (NEAREST, THESIS_SPACE),
    *((INTERPOLATION, plane) for plane in INTERPOLATION_PLANES),
    (KNN, THESIS_SPACE),
    (RIDGE, RIDGE_SPACE),
)


@dataclass(frozen=True)
class ScorePrediction:
    """A predicted score with the leave-one-out error of the predictor that made it."""

    expert: str
    method: str
    space: tuple[str, ...]
    value: float
    loo_mae: float
    loo_spearman: float | None
    extrapolated: bool

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["space"] = list(self.space)
        return data


def _nearest(x: np.ndarray, query: np.ndarray, k: int) -> np.ndarray:
    distance = np.sqrt(((x - query) ** 2).sum(axis=1))
    return np.argsort(distance, kind="stable")[:k]


def interpolation_weights(x: np.ndarray, query: np.ndarray) -> np.ndarray | None:
    """Barycentric weights (n,) of ``query`` on the Delaunay triangulation of ``x`` (n, d).

    Returns None outside the convex hull or when the points span no simplex (the same
    result as scipy's ``LinearNDInterpolator``, without its slow first point location).
    """
    try:
        simplices = Delaunay(x).simplices
    except QhullError:
        return None
    corners = x[simplices]  # (m, d + 1, d)
    edges = np.swapaxes(corners[:, 1:] - corners[:, :1], 1, 2)  # (m, d, d)
    solvable = np.abs(np.linalg.det(edges)) > 1e-12
    if not solvable.any():
        return None
    offsets = (query - corners[solvable, 0])[..., None]
    weights = np.linalg.solve(edges[solvable], offsets)[..., 0]  # barycentric, minus the first
    barycentric = np.concatenate([1.0 - weights.sum(axis=1, keepdims=True), weights], axis=1)
    inside = np.flatnonzero(np.all(barycentric >= -1e-10, axis=1))
    if inside.size == 0:
        return None
    first = inside[0]
    result = np.zeros(len(x))
    result[simplices[solvable][first]] = barycentric[first]
    return result


def _linear_interpolation(x: np.ndarray, y: np.ndarray, query: np.ndarray) -> float | None:
    """Piecewise-linear interpolation on the Delaunay triangulation of ``x`` (n, d)."""
    weights = interpolation_weights(x, query)
    return None if weights is None else float(weights @ y)


def smoother_weights(method: str, x: np.ndarray, query: np.ndarray) -> tuple[np.ndarray, bool]:
    """Every predictor here is linear in the scores: weights ``w`` (n,) with value ``w @ y``.

    Returns ``(w, extrapolated)``; the value is clipped to :data:`SCORE_RANGE` by the caller
    (only ridge can leave it). Computing the weights once serves every expert rated on the same
    trials, which keeps the nested leave-one-out of :mod:`forceskill.analysis.assessment` fast.
    """
    n = len(x)
    weights = np.zeros(n)
    outside_box = bool(np.any(query < x.min(axis=0)) or np.any(query > x.max(axis=0)))
    if method in (NEAREST, KNN):
        chosen = _nearest(x, query, 1 if method == NEAREST else min(KNN_K, n))
        weights[chosen] = 1.0 / len(chosen)
        return weights, outside_box
    if method == RIDGE:
        centre = x.mean(axis=0)
        xc = x - centre
        gram = xc.T @ xc + RIDGE_ALPHA * np.eye(x.shape[1])
        return 1.0 / n + xc @ np.linalg.solve(gram, query - centre), outside_box
    if method == INTERPOLATION:
        inside = interpolation_weights(x, query)
        if inside is not None:
            return inside, False
        weights[_nearest(x, query, 1)[0]] = 1.0
        return weights, True
    raise ValueError(f"unknown predictor method {method!r}")


def _raw_predict(
    method: str, x: np.ndarray, y: np.ndarray, query: np.ndarray
) -> tuple[float, bool]:
    """Predict one score from training points; returns (value, extrapolated)."""
    weights, extrapolated = smoother_weights(method, x, query)
    return float(np.clip(weights @ y, *SCORE_RANGE)), extrapolated


@dataclass(frozen=True)
class ScorePredictor:
    """One expert's score predictor: its training points and leave-one-out record.

    ``improvement_over_nearest`` is 1-NN's LOO MAE minus this predictor's (positive = better);
    None for 1-NN itself.
    """

    expert: str
    method: str
    space: tuple[str, ...]
    labels: tuple[str, ...]
    points: tuple[tuple[float, ...], ...]
    scores: tuple[float, ...]
    loo_predictions: tuple[float, ...]
    loo_mae: float
    loo_spearman: float | None
    improvement_over_nearest: float | None

    def predict(self, coordinates: Mapping[str, float]) -> ScorePrediction:
        """Predict the score of a trial given its coordinates (names as in ``space``)."""
        query = np.array([float(coordinates[name]) for name in self.space])
        value, extrapolated = _raw_predict(
            self.method, np.array(self.points), np.array(self.scores), query
        )
        return ScorePrediction(
            expert=self.expert,
            method=self.method,
            space=self.space,
            value=value,
            loo_mae=self.loo_mae,
            loo_spearman=self.loo_spearman,
            extrapolated=extrapolated,
        )

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["points"] = [list(p) for p in self.points]
        for key in ("space", "labels", "scores", "loo_predictions"):
            data[key] = list(data[key])
        return data

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ScorePredictor:
        return cls(
            expert=str(data["expert"]),
            method=str(data["method"]),
            space=tuple(data["space"]),
            labels=tuple(data["labels"]),
            points=tuple(tuple(float(v) for v in p) for p in data["points"]),
            scores=tuple(float(v) for v in data["scores"]),
            loo_predictions=tuple(float(v) for v in data["loo_predictions"]),
            loo_mae=float(data["loo_mae"]),
            loo_spearman=None if data["loo_spearman"] is None else float(data["loo_spearman"]),
            improvement_over_nearest=None
            if data["improvement_over_nearest"] is None
            else float(data["improvement_over_nearest"]),
        )


def spearman_or_none(a: np.ndarray, b: np.ndarray) -> float | None:
    if np.ptp(a) == 0 or np.ptp(b) == 0:
        return None
    rho = float(stats.spearmanr(a, b).statistic)
    return rho if math.isfinite(rho) else None


def train_predictor(
    expert: str,
    method: str,
    space: Sequence[str],
    labels: Sequence[str],
    coordinates: Sequence[Mapping[str, float]],
    scores: Sequence[float],
    nearest_mae: float | None = None,
    loo_predictions: Sequence[float] | None = None,
) -> ScorePredictor:
    """Build one predictor and record its leave-one-out predictions.

    Parameters
    ----------
    expert, method : str
    space : sequence of coordinate names
    labels : trial labels, length n (the rated trials only)
    coordinates : per trial a mapping of coordinate name -> value
    scores : the expert's scores, length n
    nearest_mae : float, optional
        1-NN's LOO MAE for the same expert, to record the improvement.
    loo_predictions : sequence of float, optional
        Strict leave-one-out predictions computed by the caller (the reference pipeline refits
        the feature axes in every fold, :mod:`forceskill.analysis.assessment`); without them
        each trial is left out of the predictor only, on coordinates fixed beforehand.

    Returns
    -------
    ScorePredictor
    """
    if len(labels) < 3:
        raise RatingsError(f"expert {expert}: need at least 3 rated trials, got {len(labels)}")
    x = np.array([[float(c[name]) for name in space] for c in coordinates])
    y = np.asarray(scores, dtype=float)
    if loo_predictions is not None:
        loo = np.asarray(loo_predictions, dtype=float)
    else:
        loo = np.array(
            [
                _raw_predict(method, np.delete(x, i, axis=0), np.delete(y, i), x[i])[0]
                for i in range(len(y))
            ]
        )
    mae = float(np.mean(np.abs(loo - y)))
    return ScorePredictor(
        expert=expert,
        method=method,
        space=tuple(space),
        labels=tuple(labels),
        points=tuple(tuple(float(v) for v in row) for row in x),
        scores=tuple(float(v) for v in y),
        loo_predictions=tuple(float(v) for v in loo),
        loo_mae=mae,
        loo_spearman=spearman_or_none(loo, y),
        improvement_over_nearest=None if nearest_mae is None else nearest_mae - mae,
    )
