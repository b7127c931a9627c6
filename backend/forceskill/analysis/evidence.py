"""What force may claim about expert scores: one predictor fixed in advance, judged on held-out
trials against the constant, with a permutation p-value of the whole procedure, Holm's
correction across the targets, CV+ intervals beside the constant's, and the raters' yardstick.

- **Folds**: leave-subject-out by default (every trial of a subject out together), or one trial
  per fold (``unit="trial"``). In every fold the standardisation and PCA are refit on the
  training trials alone (:func:`~forceskill.analysis.features.fit_reference_transform`).
- **Linearity**: every predictor is ``clip(w @ y)`` with weights ``w`` computed from the
  parameters, the folds and which trials are rated, never from the scores
  (:func:`~forceskill.analysis.experts.smoother_weights`; the constant's weights are uniform).
  :func:`prepare` computes those weights once (:class:`Design`); :func:`evaluate` applies them to
  the scores and to every shuffle of them as one matrix product, so each shuffle runs the whole
  procedure.
- **Test statistic**: held-out MAE minus the constant's held-out MAE under the same folds
  (lower is better); the p-value counts shuffles of the scores across the rated trials whose
  statistic is as low (:func:`~forceskill.analysis.inference.permutation_p`). Holm's correction
  runs over the family of targets (the experts and their consensus). A target's prediction is
  ``reliable`` only when its corrected p is below :data:`ALPHA` and it beats the constant.
- **Exploratory** (labelled so, never a verdict): every candidate of
  :data:`~forceskill.analysis.experts.CANDIDATES` fixed in advance (Holm over candidates x
  targets), and per-fold selection of the candidate by an inner cross-validation of the same
  unit, redone inside every shuffle.
- **Intervals**: for each trial the CV+ interval (jackknife+ with one trial per fold; Barber et
  al. 2021, :func:`~forceskill.analysis.inference.cv_plus`) that a reference learnt without its
  fold gives: the inner models leave out the trial's fold and one more fold each.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from forceskill.analysis.assessment import (
    CONSENSUS,
    MIN_RATED,
    candidate_name,
    consensus_scores,
    coordinate_table,
)
from forceskill.analysis.experts import (
    CANDIDATES,
    NEAREST,
    SCORE_RANGE,
    THESIS_SPACE,
    smoother_weights,
    spearman_or_none,
)
from forceskill.analysis.features import PARAMETER_NAMES, fit_reference_transform
from forceskill.analysis.inference import cv_plus, holm, permutation_p, subject_folds
from forceskill.analysis.rater_yardstick import YardstickError, rater_yardstick

UNITS = ("subject", "trial")
DEFAULT_UNIT = "subject"
DEFAULT_PERMUTATIONS = 10_000
DEFAULT_SEED = 0
DEFAULT_LEVEL = 0.8
ALPHA = 0.05
MIN_FOLDS = 3  # rated trials in at least 3 folds: every model leaving out 2 folds has data
MAX_TRIALS = 200  # the weights take 7 n (folds) (rated) numbers: 0.45 GB at 200 of each
CONSTANT = "constant"


@dataclass(frozen=True)
class Prespecified:
    """A predictor chosen before the data it is judged on: family, features and settings."""

    family: str
    features: tuple[str, ...]
    settings: Mapping[str, Any]
    source: str

    @property
    def name(self) -> str:
        return candidate_name((self.family, self.features))

    def to_dict(self) -> dict[str, Any]:
        return {
            "family": self.family,
            "features": list(self.features),
            "settings": dict(self.settings),
            "source": self.source,
        }


PRESPECIFIED = Prespecified(
    family=NEAREST,
    features=THESIS_SPACE,
    settings={"k": 1, "distance": "euclidean", "ties": "the first trial in label order"},
    source=(
        "Straizys' thesis 6.3.2: k-nearest-neighbour regression with k = 1 on the Amplitude and "
        "Consistency features predicts an expert's rating (Fig. 5.13's interpolated planes "
        "describe the scores, they are not a predictor)"
    ),
)
"""The one predictor every verdict rests on, fixed from the thesis (docs/reproduction.md)."""

METHODS: tuple[tuple[str, tuple[str, ...]], ...] = (*CANDIDATES, (CONSTANT, ()))
PRIMARY = METHODS.index((PRESPECIFIED.family, PRESPECIFIED.features))
BASELINE = len(METHODS) - 1


class EvidenceError(ValueError):
    """Inputs the evidence cannot be computed from, with the reason."""


NO_SUBJECTS = (
    "this reference keeps no subjects (written before they were stored, or its trials.csv has "
    "no subject column): rebuild it with `forceskill reference build` from a trials.csv with a "
    "subject column, or ask for --unit trial"
)


def fold_groups(unit: str, n: int, subjects: Sequence[str] | None) -> np.ndarray:
    """Each trial's fold (n,): its subject's, in order of first appearance, or its own."""
    if unit not in UNITS:
        raise EvidenceError(f"the resampling unit must be one of {', '.join(UNITS)}, got {unit!r}")
    if unit == "trial":
        return np.arange(n)
    if subjects is None:
        raise EvidenceError(NO_SUBJECTS)
    if len(subjects) != n:
        raise EvidenceError(f"{len(subjects)} subjects for {n} trials")
    groups = np.empty(n, dtype=int)
    for k, members in enumerate(subject_folds(list(subjects))):
        groups[members] = k
    return groups


def score_targets(scores: Mapping[str, Sequence[float | None]]) -> dict[str, np.ndarray]:
    """Each expert's scores (NaN where unrated) and their consensus (mean of those given)."""
    experts = {
        e: np.array([np.nan if v is None else float(v) for v in s]) for e, s in scores.items()
    }
    return experts | ({CONSENSUS: consensus_scores(experts)} if experts else {})


@dataclass(frozen=True, eq=False)
class Design:
    """The score-free weights of one set of rated trials under one fold structure.

    ``outer[c, a]`` (m,): method ``c``'s weights on the rated trials for trial ``a`` by the
    model learnt without ``a``'s fold; ``pair[c, a, h]`` the same by the model learnt without
    ``a``'s fold and fold ``h`` (zero where ``h`` is ``a``'s fold). Methods are :data:`METHODS`.
    """

    groups: np.ndarray
    rated: np.ndarray
    outer: np.ndarray
    pair: np.ndarray


@dataclass(frozen=True, eq=False)
class Prepared:
    """Designs per target, computed once from parameters, folds and rated trials."""

    unit: str
    groups: np.ndarray
    designs: dict[str, Design]
    skipped: dict[str, str]


def _weights(
    method: tuple[str, tuple[str, ...]], x: np.ndarray, train: np.ndarray, a: int
) -> np.ndarray:
    """One method's weights (len(train),) on the training trials for trial ``a``."""
    if method[0] == CONSTANT:
        return np.full(len(train), 1.0 / len(train))
    return smoother_weights(method[0], x[train], x[a])[0]


Axes = dict[tuple[int, ...], list[np.ndarray]]


def _coordinates(
    parameters: np.ndarray, groups: np.ndarray, out: tuple[int, ...], axes: Axes
) -> list[np.ndarray]:
    """Each method's coordinates (n, d) of every trial on axes refit without the ``out`` folds
    (kept in ``axes``: targets rated on different trials share the refits)."""
    if out not in axes:
        keep = ~np.isin(groups, out)
        table = coordinate_table(fit_reference_transform(parameters[keep]), parameters)
        axes[out] = [
            np.column_stack([table[name] for name in space])
            if space
            else np.empty((len(parameters), 0))
            for _, space in METHODS
        ]
    return axes[out]


def prepare(
    parameters: np.ndarray,
    targets: Mapping[str, np.ndarray],
    subjects: Sequence[str] | None,
    unit: str = DEFAULT_UNIT,
    progress: Callable[[int, int], None] | None = None,
) -> Prepared:
    """Compute every fold's weights for each target's rated trials (no score is read but which
    trials are rated). ``progress(done, total)`` after each refit of the axes."""
    p = np.asarray(parameters, dtype=float)
    if p.ndim != 2 or p.shape[1] != len(PARAMETER_NAMES):
        raise EvidenceError(f"parameters must be (n, {len(PARAMETER_NAMES)}), got {p.shape}")
    n = len(p)
    if n > MAX_TRIALS:
        raise EvidenceError(f"the evidence is computed for at most {MAX_TRIALS} trials, got {n}")
    groups = fold_groups(unit, n, subjects)
    masks: dict[bytes, np.ndarray] = {}
    skipped: dict[str, str] = {}
    chosen: dict[str, bytes] = {}
    for target, y in targets.items():
        rated = np.isfinite(np.asarray(y, dtype=float))
        if len(rated) != n:
            raise EvidenceError(f"target {target} has {len(rated)} scores for {n} trials")
        folds = len(set(groups[rated].tolist()))
        if rated.sum() < MIN_RATED or folds < MIN_FOLDS:
            skipped[target] = (
                f"{int(rated.sum())} rated trials in {folds} folds; the evidence needs at least "
                f"{MIN_RATED} in {MIN_FOLDS}"
            )
            continue
        chosen[target] = rated.tobytes()
        masks.setdefault(rated.tobytes(), rated)
    axes: Axes = {}
    built = {key: _design(p, groups, mask, axes, progress) for key, mask in masks.items()}
    return Prepared(unit, groups, {t: built[k] for t, k in chosen.items()}, skipped)


def _design(
    p: np.ndarray,
    groups: np.ndarray,
    rated: np.ndarray,
    axes: Axes,
    progress: Callable[[int, int], None] | None,
) -> Design:
    """Every fold's and fold pair's weights for one set of rated trials."""
    n, methods, n_groups = len(p), len(METHODS), int(groups.max()) + 1
    index = np.flatnonzero(rated)
    outer = np.zeros((methods, n, len(index)))
    pair = np.zeros((methods, n, n_groups, len(index)))
    total, done = n_groups + n_groups * (n_groups - 1) // 2, 0
    for g in range(n_groups):
        keep = groups != g
        coordinates, train = _coordinates(p, groups, (g,), axes), np.flatnonzero(keep[index])
        for a in np.flatnonzero(~keep):
            for c in range(methods):
                outer[c, a, train] = _weights(METHODS[c], coordinates[c], index[train], a)
        done += 1
        if progress is not None:
            progress(done, total)
        for h in range(g + 1, n_groups):
            keep2 = keep & (groups != h)
            coordinates = _coordinates(p, groups, (g, h), axes)
            train = np.flatnonzero(keep2[index])
            for a, other in [(a, h) for a in np.flatnonzero(groups == g)] + [
                (a, g) for a in np.flatnonzero(groups == h)
            ]:
                for c in range(methods):
                    pair[c, a, other, train] = _weights(METHODS[c], coordinates[c], index[train], a)
            done += 1
            if progress is not None:
                progress(done, total)
    return Design(groups=groups, rated=rated, outer=outer, pair=pair)


def _clip(values: np.ndarray) -> np.ndarray:
    return np.clip(values, *SCORE_RANGE)


def _mae(predictions: np.ndarray, scores: np.ndarray) -> np.ndarray:
    return np.mean(np.abs(predictions - scores), axis=-1)


@dataclass(frozen=True)
class TrialInterval:
    """One trial's held-out prediction and the CV+ intervals of it and of the constant."""

    score: float
    low: float
    high: float
    constant: float
    constant_low: float
    constant_high: float
    guaranteed: float | None


@dataclass(frozen=True)
class TargetEvidence:
    """One target's verdict and what it rests on (see the module docstring)."""

    target: str
    unit: str
    n_rated: int
    n_folds: int
    held_out_mae: float
    baseline_mae: float
    spearman: float | None
    permutation_p: float
    permutation_p_holm: float
    reliable: bool
    interval: dict[str, Any]
    exploratory: dict[str, Any]

    @property
    def beats_baseline(self) -> bool:
        return self.held_out_mae < self.baseline_mae

    @property
    def statement(self) -> str | None:
        """None when reliable, else the sentence a page shows instead of a score."""
        return None if self.reliable else not_reliable_sentence(self.target)

    def to_dict(self) -> dict[str, Any]:
        return {
            "target": self.target,
            "unit": self.unit,
            "prespecified": PRESPECIFIED.to_dict(),
            "n_rated": self.n_rated,
            "n_folds": self.n_folds,
            "held_out_mae": self.held_out_mae,
            "baseline_mae": self.baseline_mae,
            "beats_baseline": self.beats_baseline,
            "spearman": self.spearman,
            "permutation_p": self.permutation_p,
            "permutation_p_holm": self.permutation_p_holm,
            "reliable": self.reliable,
            "statement": self.statement,
            "interval": dict(self.interval),
            "exploratory": dict(self.exploratory),
        }


def not_reliable_sentence(target: str) -> str:
    """What is said instead of a score force has not been shown to predict."""
    whose = "the experts' consensus" if target == CONSENSUS else f"expert {target}'s"
    return f"force does not predict {whose} scores better than their average yet"


@dataclass(frozen=True, eq=False)
class Evidence:
    """Every target's evidence, each trial's held-out answers, and how they were obtained."""

    unit: str
    level: float
    permutations: int
    seed: int
    labels: tuple[str, ...]
    groups: np.ndarray
    targets: dict[str, TargetEvidence]
    trials: dict[str, dict[str, TrialInterval]]
    skipped: dict[str, str]

    def to_dict(self) -> dict[str, Any]:
        return {
            "unit": self.unit,
            "folds": int(self.groups.max()) + 1,
            "prespecified": PRESPECIFIED.to_dict(),
            "permutations": self.permutations,
            "seed": self.seed,
            "alpha": ALPHA,
            "level": self.level,
            "family": (
                f"Holm over the {len(self.targets)} targets ({', '.join(self.targets)}), "
                "the pre-specified predictor only"
            ),
            "statistic": "held-out MAE minus the constant's held-out MAE, same folds",
            "targets": {t: e.to_dict() for t, e in self.targets.items()},
            "trials": {
                label: {
                    "fold": int(self.groups[i]),
                    "predictions": {t: vars(v).copy() for t, v in self.trials[label].items()},
                }
                for i, label in enumerate(self.labels)
            },
            "skipped": dict(self.skipped),
        }


def _shuffles(rng: np.random.Generator, m: int, count: int) -> np.ndarray:
    return rng.permuted(np.tile(np.arange(m), (count, 1)), axis=1)


def _selection(design: Design, scores: np.ndarray) -> tuple[np.ndarray, Counter[str]]:
    """Per-fold selection's held-out MAE per row of ``scores`` (rows, m) and the observed
    row's choices: in each fold the candidate of lowest inner error (first on a tie)."""
    index = np.flatnonzero(design.rated)
    groups = design.groups[index]
    candidates = range(len(CANDIDATES))
    errors = np.zeros(len(scores))
    chosen: Counter[str] = Counter()
    for g in np.unique(groups):
        held, train = np.flatnonzero(groups == g), np.flatnonzero(groups != g)
        inner = np.array(
            [
                _mae(_clip(scores @ design.pair[c, index[train], g].T), scores[:, train])
                for c in candidates
            ]
        )
        choice = np.argmin(inner, axis=0)
        outer = np.array([_clip(scores @ design.outer[c, index[held]].T) for c in candidates])
        picked = np.take_along_axis(outer, choice[None, :, None], axis=0)[0]
        errors += np.abs(picked - scores[:, held]).sum(axis=1)
        chosen[candidate_name(CANDIDATES[int(choice[0])])] += len(held)
    return errors / len(index), chosen


def _intervals(design: Design, y: np.ndarray, level: float) -> list[TrialInterval]:
    """Each trial's CV+ interval by the reference learnt without its fold (and the constant's)."""
    index = np.flatnonzero(design.rated)
    groups, scores = design.groups, y[index]
    result = []
    for a in range(len(groups)):
        others = index[groups[index] != groups[a]]
        sizes = list(Counter(groups[others].tolist()).values())
        ends = []
        for c in (PRIMARY, BASELINE):
            mu = _clip(design.pair[c, a, groups[others]] @ scores)
            own = _clip(design.pair[c, others, groups[a]] @ scores)
            ends.append(
                cv_plus(mu, np.abs(y[others] - own), level, bounds=SCORE_RANGE, fold_sizes=sizes)
            )
        result.append(
            TrialInterval(
                score=float(_clip(design.outer[PRIMARY, a] @ scores)),
                low=ends[0].low,
                high=ends[0].high,
                constant=float(design.outer[BASELINE, a] @ scores),
                constant_low=ends[1].low,
                constant_high=ends[1].high,
                guaranteed=ends[0].guaranteed,
            )
        )
    return result


def _interval_record(
    unit: str, level: float, intervals: Sequence[TrialInterval], design: Design, y: np.ndarray
) -> dict[str, Any]:
    rated = [(intervals[a], y[a]) for a in np.flatnonzero(design.rated)]
    guarantees = [i.guaranteed for i, _ in rated]
    guaranteed = None if None in guarantees else min(g for g in guarantees if g is not None)
    return {
        "method": "jackknife+" if unit == "trial" else "CV+",
        "level": level,
        "mean_width": float(np.mean([i.high - i.low for i, _ in rated])),
        "constant_mean_width": float(np.mean([i.constant_high - i.constant_low for i, _ in rated])),
        "coverage": float(np.mean([i.low <= v <= i.high for i, v in rated])),
        "constant_coverage": float(
            np.mean([i.constant_low <= v <= i.constant_high for i, v in rated])
        ),
        "guarantee": guaranteed,
        "guarantee_note": (
            f"at least {guaranteed:.2f} for exchangeable trials (Barber et al. 2021)"
            if guaranteed is not None
            else "none: Barber et al.'s bound assumes folds of equal size, and these differ"
        ),
    }


@dataclass(frozen=True)
class _Measured:
    """One target's numbers before the correction across targets."""

    mae: np.ndarray  # (methods,) held-out MAE of each of METHODS
    p: np.ndarray  # (methods - 1,) each candidate's permutation p (the constant has none)
    selection_mae: float
    selection_p: float
    selected: Counter[str]
    spearman: float | None
    n_rated: int
    n_folds: int
    intervals: list[TrialInterval]


def _measure(design: Design, y: np.ndarray, order: np.ndarray, level: float) -> _Measured:
    """Held-out errors, permutation p-values and intervals of one target's scores ``y`` (n,);
    ``order`` (shuffles, m) rearranges the rated scores."""
    index = np.flatnonzero(design.rated)
    rows = np.vstack([y[index], y[index][order]])  # row 0: the observed scores
    mae = np.array(
        [_mae(_clip(rows @ design.outer[c, index].T), rows) for c in range(len(METHODS))]
    )
    gain = mae - mae[BASELINE]  # the statistic, per method and row
    selection, selected = _selection(design, rows)
    chosen_gain = selection - mae[BASELINE]
    return _Measured(
        mae=mae[:, 0],
        p=np.array([permutation_p(g[0], g[1:]) for g in gain[:BASELINE]]),
        selection_mae=float(selection[0]),
        selection_p=permutation_p(chosen_gain[0], chosen_gain[1:]),
        selected=selected,
        spearman=spearman_or_none(_clip(design.outer[PRIMARY, index] @ y[index]), y[index]),
        n_rated=len(index),
        n_folds=len(set(design.groups[index].tolist())),
        intervals=_intervals(design, y, level),
    )


def _exploratory(
    measured: _Measured, grid: np.ndarray, selection_holm: float, n_targets: int
) -> dict[str, Any]:
    """The candidates fixed in advance and per-fold selection, labelled as no verdict."""
    return {
        "note": "exploratory: chosen after looking, never a verdict",
        "candidates": [
            {
                "predictor": candidate_name(candidate),
                "held_out_mae": float(measured.mae[c]),
                "permutation_p": float(measured.p[c]),
                "permutation_p_holm": float(grid[c]),
            }
            for c, candidate in enumerate(CANDIDATES)
        ],
        "candidates_family": f"Holm over {len(CANDIDATES)} candidates x {n_targets} targets",
        "selection": {
            "held_out_mae": measured.selection_mae,
            "permutation_p": measured.selection_p,
            "permutation_p_holm": selection_holm,
            "selected": dict(measured.selected),
        },
    }


def evaluate(
    prepared: Prepared,
    labels: Sequence[str],
    targets: Mapping[str, np.ndarray],
    *,
    permutations: int = DEFAULT_PERMUTATIONS,
    seed: int = DEFAULT_SEED,
    level: float = DEFAULT_LEVEL,
) -> Evidence:
    """Judge each prepared target's scores; shuffles are drawn per set of rated trials, so
    targets rated on the same trials are shuffled together (whole rows of the rating table)."""
    if not 1 <= permutations <= 100_000:
        raise EvidenceError(f"permutations must be 1 to 100000, got {permutations}")
    if not 0.0 < level < 1.0:
        raise EvidenceError(f"the level must be between 0 and 1, got {level!r}")
    if len(labels) != len(prepared.groups):
        raise EvidenceError(f"{len(labels)} labels for {len(prepared.groups)} trials")
    rng = np.random.default_rng(seed)
    orders: dict[bytes, np.ndarray] = {}
    measured: dict[str, _Measured] = {}
    for target, design in prepared.designs.items():
        y = np.asarray(targets[target], dtype=float)
        if not np.array_equal(np.isfinite(y), design.rated):
            raise EvidenceError(f"target {target} is rated on other trials than its design")
        key = design.rated.tobytes()
        if key not in orders:
            orders[key] = _shuffles(rng, int(design.rated.sum()), permutations)
        measured[target] = _measure(design, y, orders[key], level)
    names = list(measured)
    records = {}
    if names:
        primary = holm([measured[t].p[PRIMARY] for t in names])
        selection = holm([measured[t].selection_p for t in names])
        grid = holm(np.concatenate([measured[t].p for t in names])).reshape(len(names), -1)
    for k, t in enumerate(names):
        m = measured[t]
        held_out, baseline = float(m.mae[PRIMARY]), float(m.mae[BASELINE])
        y = np.asarray(targets[t], dtype=float)
        records[t] = TargetEvidence(
            target=t,
            unit=prepared.unit,
            n_rated=m.n_rated,
            n_folds=m.n_folds,
            held_out_mae=held_out,
            baseline_mae=baseline,
            spearman=m.spearman,
            permutation_p=float(m.p[PRIMARY]),
            permutation_p_holm=float(primary[k]),
            reliable=bool(primary[k] < ALPHA and held_out < baseline),
            interval=_interval_record(prepared.unit, level, m.intervals, prepared.designs[t], y),
            exploratory=_exploratory(m, grid[k], float(selection[k]), len(names)),
        )
    trials = {label: {t: measured[t].intervals[i] for t in names} for i, label in enumerate(labels)}
    return Evidence(
        unit=prepared.unit,
        level=level,
        permutations=permutations,
        seed=seed,
        labels=tuple(labels),
        groups=prepared.groups,
        targets=records,
        trials=trials,
        skipped=dict(prepared.skipped),
    )


def assess(
    labels: Sequence[str],
    parameters: np.ndarray,
    scores: Mapping[str, Sequence[float | None]],
    subjects: Sequence[str] | None,
    *,
    unit: str = DEFAULT_UNIT,
    permutations: int = DEFAULT_PERMUTATIONS,
    seed: int = DEFAULT_SEED,
    level: float = DEFAULT_LEVEL,
    progress: Callable[[int, int], None] | None = None,
) -> Evidence:
    """The whole evidence of a reference's trials: :func:`prepare`, then :func:`evaluate`."""
    targets = score_targets(scores)
    prepared = prepare(parameters, targets, subjects, unit, progress)
    return evaluate(prepared, labels, targets, permutations=permutations, seed=seed, level=level)


YARDSTICK_READING = (
    "each expert against the mean of the other experts, on the trials all of them rated: "
    "the error a human rater makes, to read the model's held-out error against"
)


def yardstick(scores: Mapping[str, Sequence[float | None]]) -> dict[str, Any]:
    """Each expert against the others' mean (MAE, quadratic kappa), or why it cannot be had."""
    experts = {e: y for e, y in score_targets(scores).items() if e != CONSENSUS}
    try:
        raters = rater_yardstick(experts)
    except YardstickError as exc:
        return {"raters": {}, "reason": str(exc), "reading": YARDSTICK_READING}
    return {
        "raters": {r.expert: {"mae": r.mae, "kappa": r.kappa, "n": r.n} for r in raters},
        "reason": None,
        "reading": YARDSTICK_READING,
    }
