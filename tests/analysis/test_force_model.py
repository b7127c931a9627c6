"""The excision force model: multi-start HMM fits that beat hmmlearn and are reproducible."""

import json
import logging
import math
import subprocess
import sys

import numpy as np
import pytest
from hmmlearn.hmm import GaussianHMM
from sklearn.base import clone
from sklearn.exceptions import NotFittedError
from threadpoolctl import threadpool_limits

from forceskill.analysis.force_model import (
    ForceModel,
    ForceModelFit,
    InvalidProfilesError,
    InvalidSettingsError,
    fit_force_model,
    predictive_check,
    sample_profiles,
)
from forceskill.analysis.maxwell import virtual_velocity
from forceskill.reference_data import load_trials

TRIALS = load_trials()
DT = 1.0 / 30.0


def _velocity(profiles):
    v = virtual_velocity(profiles[:, :120], DT)
    return v.reshape(-1, 1), [v.shape[1]] * v.shape[0]


@pytest.fixture(scope="module")
def fits():
    return {t.label: fit_force_model(t.profiles) for t in TRIALS}


@pytest.fixture(scope="module", autouse=True)
def single_threaded_quiet_hmmlearn():
    # hmmlearn's k-means init spins OpenMP threads, which crawls on a shared 2-core machine.
    logging.getLogger("hmmlearn").setLevel(logging.ERROR)
    with threadpool_limits(limits=1):
        yield


@pytest.mark.parametrize("trial", TRIALS, ids=[t.label for t in TRIALS])
def test_fit_is_at_least_the_best_of_twenty_published_single_start_fits(fits, trial):
    x, lengths = _velocity(trial.profiles)
    best = max(
        GaussianHMM(n_components=2, random_state=seed).fit(x, lengths).score(x, lengths)
        for seed in range(20)
    )
    assert fits[trial.label].loglik >= best


def test_squarem_reaches_plain_ems_optimum_in_fewer_m_steps(fits):
    # screen_iter beyond n_iter: every start runs plain EM to convergence, nothing screened
    plain = {t.label: fit_force_model(t.profiles, screen_iter=1000) for t in TRIALS}
    for label, fit in fits.items():
        assert fit.converged and plain[label].converged
        assert fit.loglik >= plain[label].loglik - 1e-4, label
    assert sum(f.n_iter_run for f in fits.values()) < 0.8 * sum(
        f.n_iter_run for f in plain.values()
    )


def test_reported_loglik_is_hmmlearns_score_of_the_reported_parameters(fits):
    for trial in TRIALS:
        fit = fits[trial.label]
        x, lengths = _velocity(trial.profiles)
        assert fit.to_hmmlearn().score(x, lengths) == pytest.approx(fit.loglik, abs=1e-8)


def test_reference_fits_are_ordered_converged_and_well_formed(fits):
    for fit in fits.values():
        q = np.array(fit.transmat)
        assert fit.v_L < fit.v_U
        np.testing.assert_allclose(q.sum(axis=1), 1.0)
        np.testing.assert_allclose(np.array(fit.stationary) @ q, fit.stationary, atol=1e-10)
        np.testing.assert_allclose(fit.dwell_time_s, DT / (1.0 - np.diag(q)))
        assert fit.converged and not fit.degenerate and fit.messages == ()
        assert 1 <= fit.n_best <= fit.n_starts == 8
        assert fit.loglik_per_sample == pytest.approx(fit.loglik / fit.n_samples)
        assert fit.bic == pytest.approx(-2 * fit.loglik + 7 * math.log(fit.n_samples))


def test_subject_h_has_the_slow_balanced_switching_the_thesis_describes(fits):
    # Thesis 5.5: H switches slowly and evenly (q12 = q21 = 0.037 in the published fit).
    q = fits["H"].transmat
    assert q[0][1] < 0.05 and q[1][0] < 0.05


def test_incision_order_does_not_change_the_fit(fits):
    trial = TRIALS[3]
    shuffled = trial.profiles[np.random.default_rng(1).permutation(len(trial.profiles))]
    assert fit_force_model(shuffled) == fits[trial.label]


_CHILD = """
import json, sys
from forceskill.analysis.force_model import fit_force_model
from forceskill.reference_data import load_trials
trials = {t.label: t for t in load_trials()}
print(json.dumps([fit_force_model(trials[l].profiles).to_dict() for l in sys.argv[1:]]))
"""


def test_two_processes_give_bit_identical_fits(fits):
    labels = ["D1", "C2", "SA"]
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, *labels], capture_output=True, text=True, check=True
    )
    child = [ForceModelFit.from_dict(d) for d in json.loads(out.stdout)]
    assert child == [fits[label] for label in labels]


def test_to_dict_is_json_safe_and_round_trips(fits):
    fit = fits["A1"]
    text = json.dumps(fit.to_dict(), allow_nan=False)
    assert ForceModelFit.from_dict(json.loads(text)) == fit


def test_hitting_n_iter_is_reported_as_not_converged():
    fit = fit_force_model(TRIALS[0].profiles, n_iter=2)
    assert not fit.converged
    assert any("did not converge" in m for m in fit.messages)


def test_a_collapsing_regime_is_flagged_not_returned_as_nan():
    # Force is exactly zero before a late bump, so one regime can sit on identical zeros.
    profiles = np.zeros((4, 120))
    profiles[:, 100:] = np.linspace(0.0, 1.0, 20)
    fit = fit_force_model(profiles)
    assert fit.degenerate and fit.messages
    assert all(math.isfinite(v) for v in fit.parameter_vector())
    json.dumps(fit.to_dict(), allow_nan=False)


def _unequal():
    return [np.ones(120), np.linspace(0, 1, 119)]


@pytest.mark.parametrize(
    "profiles, message",
    [
        (np.linspace(0, 1, 120)[None, :], "at least 2"),
        (np.where(np.eye(2, 120) > 0, np.nan, 0.5) + np.linspace(0, 1, 120), "non-finite"),
        (np.where(np.eye(2, 120) > 0, np.inf, 0.5) + np.linspace(0, 1, 120), "non-finite"),
        (_unequal(), "unequal lengths"),
        (np.vstack([np.linspace(0, 1, 120), np.full(120, 0.3)]), "constant"),
        (np.random.default_rng(0).random((3, 60)), "window"),
    ],
    ids=["one-incision", "nan", "inf", "unequal", "constant", "too-short"],
)
def test_bad_input_gets_a_clear_value_error(profiles, message):
    with pytest.raises(InvalidProfilesError, match=message) as error:
        fit_force_model(profiles)
    assert isinstance(error.value, ValueError)


@pytest.mark.parametrize(
    "setting", [{"n_starts": 1}, {"n_states": 0}, {"dt": -1.0}, {"tol": 0}, {"window": 2.5}]
)
def test_bad_settings_are_rejected_in_fit(setting):
    model = ForceModel(**setting)  # stored untouched
    assert model.get_params()[next(iter(setting))] == next(iter(setting.values()))
    with pytest.raises(InvalidSettingsError):
        model.fit(TRIALS[0].profiles)


def test_estimator_follows_scikit_learn_conventions(fits):
    model = ForceModel(random_state=0)
    with pytest.raises(NotFittedError):
        model.sample(1)
    assert model.fit(TRIALS[0].profiles) is model
    assert model.fit_ == fits[TRIALS[0].label]
    np.testing.assert_array_equal(model.means_, fits[TRIALS[0].label].means)
    assert clone(model).get_params() == model.get_params()
    assert model.score(TRIALS[0].profiles) == pytest.approx(model.fit_.loglik_per_sample)


def test_sampling_is_seeded_and_follows_the_model(fits):
    fit = fits["K"]
    first = sample_profiles(fit, 300, random_state=3)
    again = sample_profiles(fit, 300, random_state=3)
    np.testing.assert_array_equal(first.force, again.force)
    assert first.force.shape == (300, 120) and first.velocity.shape == (300, 119)
    for k in range(2):
        drawn = first.velocity[first.states == k]
        assert drawn.mean() == pytest.approx(fit.means[k], abs=0.05)
    stay = np.mean(first.states[:, 1:][first.states[:, :-1] == 1] == 1)
    assert stay == pytest.approx(fit.transmat[1][1], abs=0.02)


def test_predictive_check_reports_envelope_coverage(fits):
    for label in ("H", "D2", "SB"):
        check = predictive_check(
            fits[label], TRIALS[[t.label for t in TRIALS].index(label)].profiles
        )
        assert 0.3 < check.band_coverage <= 1.0
        assert 0.0 <= check.mean_inside <= 1.0 and 0.0 <= check.range_coverage <= 1.0
