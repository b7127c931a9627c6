"""Campaign reliability against the oracles: pingouin's ICC forms on fully crossed and one-way
designs, the `krippendorff` package's ordinal alpha on incomplete designs with missing ratings."""

import krippendorff
import numpy as np
import pandas as pd
import pingouin
import pytest

from forceskill.analysis.experts import RatingsError
from forceskill.analysis.reliability import (
    alpha_estimate,
    bootstrap_interval,
    icc,
    krippendorff_alpha_ordinal,
    model_agreement,
    rater_bias,
)


def _pingouin(table: np.ndarray) -> pd.DataFrame:
    long = pd.DataFrame(
        [(i, j, table[i, j]) for i in range(table.shape[0]) for j in range(table.shape[1])],
        columns=["item", "rater", "score"],
    )
    out = pingouin.intraclass_corr(long, targets="item", raters="rater", ratings="score")
    return out.set_index("Type")


def _random_scores(rng: np.random.Generator, n: int, k: int) -> np.ndarray:
    """Scores 1-5 sharing a per-item truth, so the ICC is neither 0 nor 1."""
    truth = rng.integers(1, 6, size=(n, 1))
    return np.clip(truth + rng.integers(-1, 2, size=(n, k)), 1, 5).astype(float)


@pytest.mark.parametrize("seed", range(6))
def test_crossed_design_gives_pingouins_icc_2_1_and_2_k(seed):
    rng = np.random.default_rng(seed)
    n, k = int(rng.integers(5, 30)), int(rng.integers(2, 6))
    table = _random_scores(rng, n, k)
    result = icc(table, k)
    oracle = _pingouin(table)
    assert result.design == "crossed" and result.k == k
    assert result.single.value == pytest.approx(oracle.loc["ICC(A,1)", "ICC"], abs=1e-12)
    assert result.average.value == pytest.approx(oracle.loc["ICC(A,k)", "ICC"], abs=1e-12)
    # pingouin rounds its intervals to two decimals
    np.testing.assert_allclose(
        [result.single.low, result.single.high], oracle.loc["ICC(A,1)", "CI95"], atol=0.005 + 1e-9
    )
    assert result.single.n_items == n


@pytest.mark.parametrize("seed", range(6))
def test_raters_differing_by_item_give_pingouins_icc_1_1(seed):
    rng = np.random.default_rng(100 + seed)
    n, raters, k = int(rng.integers(6, 25)), 5, 3
    full = _random_scores(rng, n, raters)
    table = np.full_like(full, np.nan)
    for i in range(n):  # each item rated by k raters chosen at random
        chosen = rng.choice(raters, size=k, replace=False)
        table[i, chosen] = full[i, chosen]
    table[0, np.isfinite(table[0])] = [np.nan, 2.0, 3.0]  # one item short of k: left out
    result = icc(table, k)
    kept = [row[np.isfinite(row)] for row in table if np.isfinite(row).sum() >= k]
    oracle = _pingouin(np.array(kept))
    assert result.design == "one_way" and result.average is None
    assert result.single.n_items == n - 1
    assert result.single.value == pytest.approx(oracle.loc["ICC(1,1)", "ICC"], abs=1e-12)
    np.testing.assert_allclose(
        [result.single.low, result.single.high], oracle.loc["ICC(1,1)", "CI95"], atol=0.005 + 1e-9
    )


@pytest.mark.parametrize("seed", range(10))
def test_ordinal_alpha_equals_the_krippendorff_package_with_missing_ratings(seed):
    rng = np.random.default_rng(200 + seed)
    n, raters = int(rng.integers(4, 40)), int(rng.integers(2, 7))
    table = _random_scores(rng, n, raters)
    table[rng.random(table.shape) < 0.4] = np.nan  # incomplete design, some items unpairable
    oracle = krippendorff.alpha(reliability_data=table.T, level_of_measurement="ordinal")
    assert krippendorff_alpha_ordinal(table) == pytest.approx(oracle, abs=1e-12)


def test_alpha_on_the_reference_cohort_with_its_unrated_trials():
    from forceskill.reference_data import EXPERTS, load_trials

    table = np.array(
        [[np.nan if t.scores[e] is None else t.scores[e] for e in EXPERTS] for t in load_trials()]
    )
    assert np.isnan(table).any()  # surgeons and T were not rated
    oracle = krippendorff.alpha(reliability_data=table.T, level_of_measurement="ordinal")
    assert krippendorff_alpha_ordinal(table) == pytest.approx(oracle, abs=1e-12)


def test_perfect_agreement_is_one_and_flat_ratings_are_refused():
    table = np.array([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0], [5.0, 5.0]])
    assert krippendorff_alpha_ordinal(table) == pytest.approx(1.0)
    with pytest.raises(RatingsError, match="do not vary"):
        alpha_estimate(np.full((5, 3), 2.0), seed=1)
    with pytest.raises(RatingsError, match="at least 3 items"):
        alpha_estimate(np.array([[1.0, 2.0], [3.0, np.nan], [2.0, 2.0]]), seed=1)


def test_alpha_interval_is_seeded_and_holds_the_estimate():
    rng = np.random.default_rng(7)
    table = _random_scores(rng, 30, 3)
    first, again = alpha_estimate(table, seed=11), alpha_estimate(table, seed=11)
    assert first == again
    assert first.low < first.value < first.high
    assert alpha_estimate(table, seed=12).low != first.low


def test_bootstrap_gives_no_interval_when_most_resamples_are_undefined():
    assert bootstrap_interval(lambda mult: np.nan, 10, seed=0) == (None, None)


def test_a_rater_scoring_one_point_high_is_flagged_and_the_others_not():
    rng = np.random.default_rng(3)
    truth = rng.integers(1, 5, size=(20, 1)).astype(float)
    table = np.repeat(truth, 4, axis=1) + rng.normal(0, 0.3, size=(20, 4)).round()
    table[:, 2] += 1.0
    biases = {b.rater: b for b in rater_bias(table)}
    assert biases[2].flagged and biases[2].low > 0
    assert biases[2].bias == pytest.approx(
        np.mean(table[:, 2] - np.delete(table, 2, axis=1).mean(axis=1))
    )
    assert not any(biases[r].flagged and biases[r].low > 0 for r in (0, 1, 3))


def test_model_agreement_reads_mae_against_the_constant_baseline():
    consensus = np.array([1.0, 2.0, 3.0, 2.0, 1.0, 3.0])
    good = model_agreement(consensus + 0.1, consensus, seed=1)
    assert good.mae == pytest.approx(0.1)
    assert good.baseline_mae == pytest.approx(np.mean(np.abs(
        (consensus.sum() - consensus) / 5 - consensus)))  # fmt: skip
    assert good.beats_baseline and good.spearman.value == pytest.approx(1.0)
    flat = model_agreement(np.full(6, 2.0), consensus, seed=1)
    assert flat.spearman is None and flat.n_items == 6
