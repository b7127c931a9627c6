"""Per-incision log-likelihood names the incisions unlike the rest of a trial."""

import numpy as np

from forceskill.analysis.force_model import fit_force_model, prepare_profiles
from forceskill.analysis.stability import incision_logliks, poorly_described
from forceskill.reference_data import load_trials


def test_an_incision_unlike_the_others_is_named():
    trial = next(t for t in load_trials() if t.label == "H")
    profiles = prepare_profiles(trial.profiles, 120).copy()
    rng = np.random.default_rng(0)
    profiles[4] = profiles[4] + rng.normal(scale=0.15, size=profiles.shape[1])  # a shaky cut
    fit = fit_force_model(profiles)
    logliks = incision_logliks(fit, profiles)
    assert logliks.shape == (len(profiles),)
    assert 4 in poorly_described(logliks)
    clean = prepare_profiles(trial.profiles, 120)
    assert poorly_described(incision_logliks(fit_force_model(clean), clean)) == []


def test_identical_incisions_have_no_outlier():
    assert poorly_described(np.array([1.0, 1.0, 1.0])) == []
    assert poorly_described(np.array([1.0, 1.1, 0.9, 1.0, -5.0])) == [4]
