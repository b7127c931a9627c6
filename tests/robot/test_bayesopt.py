"""Tests of the Bayesian optimisation of rho (thesis 6.3.3)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from sklearn.gaussian_process.kernels import Matern

from forceskill.robot.bayesopt import (
    BayesianOptimiser,
    BayesOptError,
    BayesOptSettings,
    expected_improvement,
    expert_score_objective,
    feature_objective,
    matern_kernel,
    run_study,
    similarity_objective,
)


def bumpy(rho: float) -> float:
    """A known 1-D objective with its maximum near rho = 6.9 and a side bump near 2."""
    return float(np.exp(-((rho - 7.0) ** 2) / 4) + 0.4 * np.exp(-((rho - 2.0) ** 2)))


@pytest.mark.parametrize("nu", [0.5, 1.5, 2.5, 2.0])
def test_matern_kernel_matches_scikit_learn(nu: float) -> None:
    points = np.linspace(0, 4, 9)
    expected = Matern(length_scale=1.3, nu=nu)(points[:, None])
    np.testing.assert_allclose(matern_kernel(points, points, nu, 1.3), expected, atol=1e-10)


def test_expected_improvement_closed_form() -> None:
    mean, std = np.array([1.0, 0.0, 2.0]), np.array([1.0, 0.5, 0.0])
    ei = expected_improvement(mean, std, best=0.5, epsilon=0.1)
    z = (1.0 - 0.6) / 1.0
    from scipy.stats import norm

    assert ei[0] == pytest.approx(0.4 * norm.cdf(z) + norm.pdf(z))
    assert ei[2] == pytest.approx(1.4)  # sigma = 0: plain improvement
    assert 0 < ei[1] < ei[0]


def test_finds_the_maximum_of_a_known_function() -> None:
    grid = BayesOptSettings().grid
    optimum = grid[np.argmax([bumpy(r) for r in grid])]
    found = [run_study(bumpy, n_iter=8, seed=seed).best_rho for seed in range(20)]
    assert np.mean(np.abs(np.array(found) - optimum) <= 0.5) >= 0.9


def test_state_round_trip_gives_the_same_next_ask() -> None:
    optimiser = BayesianOptimiser(seed=4)
    for _ in range(4):
        rho = optimiser.ask()
        optimiser.tell(rho, bumpy(rho))
    pending = optimiser.ask()
    stored = json.dumps(optimiser.state())
    restored = BayesianOptimiser.from_state(json.loads(stored))
    assert restored.ask() == pending
    assert restored.state() == optimiser.state()
    # both continue identically
    for _ in range(3):
        a, b = optimiser.ask(), restored.ask()
        assert a == b
        optimiser.tell(a, bumpy(a))
        restored.tell(b, bumpy(b))
    assert restored.best == optimiser.best


def test_restart_mid_study_matches_an_uninterrupted_study() -> None:
    uninterrupted = run_study(bumpy, n_iter=6, seed=9)
    optimiser = BayesianOptimiser(seed=9)
    for _ in range(3):
        rho = optimiser.ask()
        optimiser.tell(rho, bumpy(rho))
    optimiser = BayesianOptimiser.from_state(json.loads(json.dumps(optimiser.state())))
    for _ in range(3):
        rho = optimiser.ask()
        optimiser.tell(rho, bumpy(rho))
    np.testing.assert_array_equal(optimiser.observations[0], uninterrupted.rhos)


def test_ask_is_idempotent_and_initial_design_is_seeded() -> None:
    optimiser = BayesianOptimiser(seed=1)
    assert optimiser.ask() == optimiser.ask()
    assert BayesianOptimiser(seed=1).ask() == optimiser.ask()
    first_asks = {BayesianOptimiser(seed=s).ask() for s in range(10)}
    assert len(first_asks) > 1
    for seed in range(10):  # a Latin hypercube: one initial point per third of [1, 10]
        design = sorted(BayesianOptimiser(seed=seed).state()["initial_design"])
        assert [int((r - 1.0) // 3.0001) for r in design] == [0, 1, 2]
    thesis_start = BayesianOptimiser(BayesOptSettings(initial_rhos=(1.0,)), seed=0)
    assert thesis_start.ask() == 1.0


def test_history_gives_posterior_band_and_acquisition_per_iteration() -> None:
    result = run_study(bumpy, n_iter=5, seed=2)
    optimiser = BayesianOptimiser.from_state(result.state)
    history = optimiser.history()
    assert [h.iteration for h in history] == [1, 2, 3, 4, 5]
    last = history[-1]
    assert last.grid.shape == last.mean.shape == last.acquisition.shape == (91,)
    assert np.all(last.lower <= last.mean) and np.all(last.mean <= last.upper)
    assert np.all(last.acquisition >= 0)
    assert [h.chosen_by for h in history[:3]] == ["initial design"] * 2 + ["expected improvement"]
    # the chosen rho of iteration k is the observation k + 1
    np.testing.assert_array_equal([h.next_rho for h in history[:-1]], result.rhos[1:])
    # at observed points the band is narrow compared with far away
    index = int(np.argmin(np.abs(last.grid - result.rhos[0])))
    assert (last.upper - last.lower)[index] < 0.5 * np.max(last.upper - last.lower)


def test_invalid_tell_settings_and_state_are_rejected() -> None:
    optimiser = BayesianOptimiser()
    with pytest.raises(BayesOptError, match="rho must lie"):
        optimiser.tell(11.0, 1.0)
    with pytest.raises(BayesOptError, match="finite"):
        optimiser.tell(5.0, float("nan"))
    with pytest.raises(BayesOptError, match="no observations"):
        _ = optimiser.best
    with pytest.raises(BayesOptError, match="bounds"):
        BayesOptSettings(bounds=(5.0, 1.0))
    with pytest.raises(BayesOptError, match="format"):
        BayesianOptimiser.from_state({"format": "other"})
    state = optimiser.state()
    state["iteration"] = 3
    with pytest.raises(BayesOptError, match="iteration"):
        BayesianOptimiser.from_state(state)
    with pytest.raises(BayesOptError, match="malformed"):
        BayesianOptimiser.from_state({**optimiser.state(), "observations": [[1.0]]})
    with pytest.raises(BayesOptError, match="malformed"):
        BayesianOptimiser.from_state({k: v for k, v in optimiser.state().items() if k != "seed"})
    with pytest.raises(BayesOptError, match="pending"):
        BayesianOptimiser.from_state({**optimiser.state(), "pending": 42.0})


def test_objective_helpers_compose_feature_functions() -> None:
    def features_of(rho: float) -> dict[str, float]:
        return {"Smoothness": rho / 10, "Energy": 1 - rho / 10}

    assert feature_objective(features_of, "Smoothness")(5.0) == pytest.approx(0.5)
    with pytest.raises(BayesOptError, match="not among"):
        feature_objective(features_of, "Nope")(5.0)
    score = expert_score_objective(features_of, lambda f: 3 * f["Smoothness"])
    assert score(10.0) == pytest.approx(3.0)
    similar = similarity_objective(features_of, {"Smoothness": 0.3, "Energy": 0.7})
    assert similar(3.0) == pytest.approx(0.0)
    assert similar(8.0) == pytest.approx(-np.hypot(0.5, 0.5))
    assert run_study(similar, n_iter=8, seed=0).best_rho == pytest.approx(3.0, abs=0.5)
    with pytest.raises(BayesOptError, match="lacks"):
        similarity_objective(features_of, {"Smoothness": 0.3}, names=["Energy"])


def test_thesis_settings_start_at_one_with_a_raw_epsilon_of_two() -> None:
    thesis = BayesOptSettings.thesis()
    assert (thesis.initial_rhos, thesis.epsilon, thesis.epsilon_units) == ((1.0,), 2.0, "raw")
    optimiser = BayesianOptimiser(thesis, seed=0)
    assert optimiser.ask() == 1.0
    for rho in (1.0, 4.0, 8.0):
        optimiser.tell(rho, 10 * bumpy(rho))
    posterior = optimiser.posterior()
    std = (posterior.upper - posterior.mean) / 1.96
    raw = expected_improvement(posterior.mean, std, posterior.best_value, 2.0)
    np.testing.assert_allclose(posterior.acquisition, raw, atol=1e-12)
    # forceskill's default scales epsilon by the observations' spread instead
    scaled = BayesianOptimiser(BayesOptSettings(initial_rhos=(1.0,), epsilon=2.0), seed=0)
    for rho in (1.0, 4.0, 8.0):
        scaled.tell(rho, 10 * bumpy(rho))
    assert not np.allclose(scaled.posterior().acquisition, raw)
    restored = BayesianOptimiser.from_state(json.loads(json.dumps(optimiser.state())))
    assert restored.settings == thesis and restored.ask() == optimiser.ask()
    old = optimiser.state()
    del old["settings"]["epsilon_units"]  # a state stored before the setting existed
    assert BayesianOptimiser.from_state(old).settings.epsilon_units == "standardised"
    with pytest.raises(BayesOptError, match="epsilon_units"):
        BayesOptSettings(epsilon_units="percent")
