"""A trainee's progression from their trials' outcomes: proficiency, relapse, stuck (issue 24).

Pure functions over outcomes in trial order (1 failure, 0 success, as in :mod:`cusum`) and the
continuous outcome beside them (a predicted score, higher better):

- **proficient** at the trial that completes the first run of ``streak`` successes in a row;
- **competence** (LC-CUSUM over every trial) at its first signal;
- **deterioration** (Bernoulli CUSUM from the first trial up to proficiency) and **relapse** (the
  same chart started again from 0 after the proficient trial) at their first signals: the chart
  restarts at proficiency so that a relapse is judged on what came after it only;
- **stuck**: not proficient, more than ``window`` trials, and none of the last ``window``
  beat the best score before them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from forceskill.analysis import cusum


@dataclass(frozen=True)
class Progression:
    """What the outcomes of one trainee say; trials are 1-based, None where nothing happened.

    ``cusum_score`` is the Bernoulli chart over all trials, restarted at 0 after ``proficient_at``;
    ``lc_score`` the LC-CUSUM over all trials.
    """

    proficient_at: int | None
    competence_at: int | None
    deterioration_at: int | None
    relapse_at: int | None
    stuck: bool
    cusum_score: NDArray[np.float64]
    lc_score: NDArray[np.float64]


def proficient_at(outcomes: ArrayLike, streak: int) -> int | None:
    """The 1-based trial completing the first ``streak`` successes (0s) in a row, or None."""
    if streak < 1:
        raise ValueError(f"the streak must be at least 1, got {streak}")
    run = 0
    for trial, outcome in enumerate(cusum.binary_outcomes(outcomes).tolist(), start=1):
        run = run + 1 if outcome == 0 else 0
        if run == streak:
            return trial
    return None


def is_stuck(scores: ArrayLike, window: int) -> bool:
    """Whether none of the last ``window`` scores beat the best before them (needs more than
    ``window`` finite scores)."""
    y = np.asarray(scores, dtype=float).ravel()
    if window < 1 or y.size <= window or not np.all(np.isfinite(y)):
        return False
    return bool(y[-window:].max() <= y[:-window].max())


def progression(
    outcomes: ArrayLike,
    scores: ArrayLike,
    *,
    streak: int,
    p0: float,
    p1: float,
    cusum_limit: float,
    lc_limit: float,
    window: int,
) -> Progression:
    """Proficiency, competence, deterioration, relapse and stuck from one trainee's trials."""
    values = cusum.binary_outcomes(outcomes)
    reached = proficient_at(values, streak)
    lc = cusum.bernoulli_cusum(values, p0, p1, lc_limit, learning=True)
    split = reached if reached is not None else values.size
    before = cusum.bernoulli_cusum(values[:split], p0, p1, cusum_limit)
    score, relapse = before.score, None
    if split < values.size:
        after = cusum.bernoulli_cusum(values[split:], p0, p1, cusum_limit)
        score = np.concatenate([before.score, after.score])
        relapse = None if after.signal is None else split + after.signal
    return Progression(
        proficient_at=reached,
        competence_at=lc.signal,
        deterioration_at=before.signal,
        relapse_at=relapse,
        stuck=reached is None and is_stuck(scores, window),
        cusum_score=score,
        lc_score=lc.score,
    )
