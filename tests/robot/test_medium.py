import numpy as np
import pytest

from forceskill.robot.medium import (
    MediumClassifier,
    MediumError,
    TwoMediumSimulator,
    corrected_position,
    run_medium_experiment,
)


def _traces(rng: np.random.Generator, n: int = 60):
    labels = np.arange(n) % 2
    torques = rng.normal(size=(n, 24, 7)) + labels[:, None, None] * np.linspace(0, 2, 7)
    return torques, labels


def test_classifier_separates_media_and_reports_validation():
    rng = np.random.default_rng(0)
    torques, labels = _traces(rng)
    classifier = MediumClassifier().fit(torques, labels)
    test, test_labels = _traces(rng, 20)
    probability = classifier.probability(test.reshape(-1, 7), np.tile(np.arange(24), 20))
    assert np.mean((probability > 0.5) == np.repeat(test_labels, 24)) > 0.9
    assert classifier.validation_confusion_.sum() == 60 * 24
    assert np.trace(classifier.validation_confusion_) > 0.9 * 60 * 24


def test_classifier_refuses_bad_input():
    rng = np.random.default_rng(0)
    torques, labels = _traces(rng)
    with pytest.raises(MediumError, match="both classes"):
        MediumClassifier().fit(torques, np.zeros_like(labels))
    bad = torques.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(MediumError, match="NaN"):
        MediumClassifier().fit(bad, labels)
    with pytest.raises(MediumError, match="not fitted"):
        MediumClassifier().probability(torques[0], np.arange(24))


def test_correction_law_3_2():
    nominal = np.array([[1.0, 2.0], [3.0, 4.0]])
    gain = np.array([[0.0, 0.01], [0.01, 0.0]])
    corrected = corrected_position(nominal, gain, np.array([1.0, 0.5]))
    assert np.allclose(corrected, [[1.0, 2.005], [3.0, 4.0]])
    assert np.allclose(corrected_position(nominal[0], np.array([0.02, 0.0]), 0.0), [0.99, 2.0])


def test_simulator_is_seeded_and_medium_dependent():
    simulator = TwoMediumSimulator(random_state=1)
    boundaries = simulator.sample_boundaries(50, np.random.default_rng(2))
    first = simulator.cut(boundaries, np.random.default_rng(3))
    again = TwoMediumSimulator(random_state=1).cut(boundaries, np.random.default_rng(3))
    assert np.array_equal(first.torques, again.torques)
    assert np.allclose(first.depth[:, 0], 0.0, atol=1e-9)  # the cut starts on the boundary
    deep = first.depth > 0.002
    shallow = first.depth < -0.002
    magnitude = np.linalg.norm(first.torques, axis=2)
    assert magnitude[deep].mean() > magnitude[shallow].mean()


def test_closed_loop_beats_open_loop_on_200_boundaries():
    result = run_medium_experiment(n_training_traces=111, n_boundaries=200, random_state=0)
    assert result.n_boundaries == 200
    assert result.closed_loop_successes > result.open_loop_successes
    assert result.only_closed_succeeded > result.only_open_succeeded
    low, high = result.open_loop_ci
    assert low < result.open_loop_rate < high
