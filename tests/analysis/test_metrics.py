"""Descriptive force metrics and group tests, checked against pingouin and published tables."""

import numpy as np
import pandas as pd
import pingouin
import pytest
from scipy import stats

from forceskill.analysis.metrics import (
    InsufficientGroupsError,
    force_metrics,
    games_howell_p,
    group_tests,
    spearman_critical_value,
    spearman_table,
)


def test_metrics_of_a_known_profile():
    profiles = np.array([[0.0, 1.0, 2.0, 1.0], [0.0, 2.0, 2.0, 2.0]])
    m = force_metrics(profiles, dt=0.5)
    assert m.mean_force == pytest.approx(10 / 8)
    assert m.force_sd == pytest.approx(np.std(profiles))
    assert m.peak_force == 2.0
    assert m.scaled_force == pytest.approx(10 / 8 / 2)
    assert m.mean_abs_derivative == pytest.approx(np.mean([1, 1, 1, 2, 0, 0]) / 0.5)
    assert m.force_integral == pytest.approx(np.mean([4 * 0.5, 6 * 0.5]))


@pytest.fixture(scope="module")
def samples():
    rng = np.random.default_rng(5)
    groups = np.repeat([0, 1, 2, 3], [40, 25, 30, 35])
    values = rng.normal(loc=groups * 0.3, scale=0.2 + 0.2 * groups)
    return values, groups


def test_welch_anova_and_games_howell_match_pingouin(samples):
    values, groups = samples
    result = group_tests(values, groups)
    frame = pd.DataFrame({"v": values, "g": groups})
    welch = pingouin.welch_anova(frame, dv="v", between="g")
    assert result.welch_statistic == pytest.approx(welch["F"].iloc[0], rel=1e-6)
    assert result.welch_p == pytest.approx(welch["p_unc"].iloc[0], rel=1e-4, abs=1e-12)
    gh = pingouin.pairwise_gameshowell(frame, dv="v", between="g")
    for pair in result.pairwise:
        row = gh[(gh["A"] == pair.group_a) & (gh["B"] == pair.group_b)].iloc[0]
        assert pair.mean_difference == pytest.approx(row["diff"], rel=1e-9)
        assert pair.p_value == pytest.approx(row["pval"], abs=2e-3)
    levene = pingouin.homoscedasticity(frame, dv="v", group="g", method="levene")
    assert result.levene_p == pytest.approx(levene["pval"].iloc[0], rel=1e-6)


def test_games_howell_of_the_pairs_asked_equals_scipys_whole_matrix(samples):
    # Only the pairs above the diagonal are integrated; each must be scipy's own p-value.
    values, groups = samples
    parts = [values[groups == g] for g in range(4)]
    pairs = [(0, 1), (0, 3), (1, 2), (2, 3)]
    expected = stats.tukey_hsd(*parts, equal_var=False).pvalue
    np.testing.assert_allclose(
        games_howell_p(parts, pairs), [expected[i, j] for i, j in pairs], rtol=1e-12
    )


def test_group_tests_need_two_groups():
    with pytest.raises(InsufficientGroupsError):
        group_tests([1.0, 2.0, 3.0], ["a", "a", "a"])


@pytest.mark.parametrize(
    "n, expected", [(5, 0.900), (6, 0.829), (7, 0.714), (8, 0.643), (9, 0.600)]
)
def test_exact_spearman_critical_values_match_the_tables(n, expected):
    assert spearman_critical_value(n) == pytest.approx(expected, abs=1e-3)


def test_critical_value_for_15_trials_is_the_thesis_value():
    assert spearman_critical_value(15) == pytest.approx(0.446, abs=0.01)
    assert spearman_critical_value(15, tails=2) > spearman_critical_value(15)


def test_spearman_table_flags_significance_and_constants():
    scores = [0, 1, 1, 2, 2, 3, 3, 0, 1, 2]
    table = spearman_table(
        {"same": scores, "flat": [1.0] * 10, "noise": [5, 3, 9, 1, 7, 2, 8, 6, 4, 0]}, scores
    )
    by_name = {c.name: c for c in table}
    assert by_name["same"].significant and by_name["same"].rho == pytest.approx(1.0)
    assert by_name["flat"].rho is None and not by_name["flat"].significant
    assert by_name["noise"].critical_value == by_name["same"].critical_value
