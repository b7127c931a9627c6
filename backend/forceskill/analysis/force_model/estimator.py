"""A scikit-learn style estimator around `fit_force_model` and `sample_profiles`."""

from __future__ import annotations

from typing import Any

import numpy as np
from sklearn.base import BaseEstimator
from sklearn.utils.validation import check_is_fitted

from forceskill.analysis.force_model.fit import fit_force_model
from forceskill.analysis.force_model.profiles import (
    PUBLISHED_DT,
    PUBLISHED_WINDOW,
    prepare_profiles,
)
from forceskill.analysis.force_model.sampling import SyntheticProfiles, sample_profiles
from forceskill.analysis.maxwell import DEFAULT_DAMPING, DEFAULT_STIFFNESS, virtual_velocity


class ForceModel(BaseEstimator):
    """scikit-learn style estimator around :func:`fit_force_model`.

    Parameters are those of :func:`fit_force_model`; they are stored untouched and validated
    in :meth:`fit`. After fitting: ``fit_`` (:class:`ForceModelFit`), ``means_``,
    ``variances_``, ``transmat_``, ``startprob_``.
    """

    def __init__(
        self,
        n_states: int = 2,
        window: int | None = PUBLISHED_WINDOW,
        dt: float = PUBLISHED_DT,
        stiffness: float = DEFAULT_STIFFNESS,
        damping: float = DEFAULT_DAMPING,
        n_starts: int = 8,
        n_iter: int = 1000,
        tol: float = 1e-4,
        screen_iter: int = 5,
        screen_margin: float = 0.03,
        random_state: int | None = 0,
    ) -> None:
        self.n_states = n_states
        self.window = window
        self.dt = dt
        self.stiffness = stiffness
        self.damping = damping
        self.n_starts = n_starts
        self.n_iter = n_iter
        self.tol = tol
        self.screen_iter = screen_iter
        self.screen_margin = screen_margin
        self.random_state = random_state

    def fit(self, profiles: Any, y: None = None) -> ForceModel:
        """Fit to one trial's profiles, shape (n_incisions, n_samples); returns self."""
        self.fit_ = fit_force_model(profiles, **self.get_params())
        self.means_ = np.array(self.fit_.means)
        self.variances_ = np.array(self.fit_.variances)
        self.transmat_ = np.array(self.fit_.transmat)
        self.startprob_ = np.array(self.fit_.startprob)
        return self

    def score(self, profiles: Any, y: None = None) -> float:
        """Log-likelihood per sample of other profiles of the same length under the fit."""
        check_is_fitted(self, "fit_")
        force = prepare_profiles(profiles, self.window)
        velocity = virtual_velocity(force, self.dt, self.stiffness, self.damping)
        model = self.fit_.to_hmmlearn()
        lengths = [velocity.shape[1]] * velocity.shape[0]
        return float(model.score(velocity.reshape(-1, 1), lengths) / velocity.size)

    def sample(
        self, n_profiles: int, n_samples: int | None = None, random_state: int = 0
    ) -> SyntheticProfiles:
        """Synthetic profiles from the fitted model, see :func:`sample_profiles`."""
        check_is_fitted(self, "fit_")
        return sample_profiles(self.fit_, n_profiles, n_samples, random_state)
