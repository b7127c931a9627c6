"""The elliptical-excision force model: a Gaussian HMM on the virtual velocity (thesis 5.3).

Each trial's incision forces are turned into virtual velocities by the Maxwell model
(:mod:`forceskill.analysis.maxwell`); a K-regime HMM with 1-D Gaussian emissions
``v ~ N(v_k, sigma_k^2)`` and transition matrix ``Q`` is fitted to all incisions of the trial
(one sequence per incision, Fig. 5.4b-c).

A single EM run from a random start finds local optima and differs from run to run, so the fit
here is deterministic multi-start EM: a k-means start, a quantile start, two narrow/wide starts
and seeded random starts, iterated together; the best log-likelihood of a non-degenerate start
is kept and regimes are ordered by mean (``L`` lowest, ``U`` highest). To spend less time
than one published hmmlearn fit, starts that meet are followed once, starts trailing far behind
after a few iterations are stopped (both reported), and the forward-backward recursions are
hmmlearn's compiled kernels (those ``GaussianHMM`` uses) driven directly, so that all starts
share one emission evaluation and one vectorised M-step per iteration; after the screening the
starts still running are accelerated by SQUAREM (two EM steps, then a squared extrapolation kept
only where it does not lower the likelihood): on the reference cohort the best starts converge
to the same optima in 279 M-steps instead of plain EM's 544. The M-step is plain maximum
likelihood (hmmlearn adds a small variance prior), with a variance floor that flags collapsing
regimes.

Sequences are put in a canonical order before fitting, so the result does not depend on the
order in which incisions are given.

The package: `profiles` (validation, window, canonical order), `fit_result` (the fitted model),
`multistart_em` (the EM engine), `fit` (`fit_force_model`), `regimes` (where the Viterbi regime
path switches), `sampling` (synthetic profiles and the predictive check) and `estimator`
(`ForceModel`). Callers import the public names from here.
"""

from forceskill.analysis.force_model.estimator import ForceModel
from forceskill.analysis.force_model.fit import fit_force_model
from forceskill.analysis.force_model.fit_result import ForceModelFit
from forceskill.analysis.force_model.profiles import (
    PUBLISHED_DT,
    PUBLISHED_WINDOW,
    InvalidProfilesError,
    InvalidSettingsError,
    canonical_order,
    prepare_profiles,
)
from forceskill.analysis.force_model.regimes import RegimeSwitch, regime_switches
from forceskill.analysis.force_model.sampling import (
    PredictiveCheck,
    SyntheticProfiles,
    predictive_check,
    sample_profiles,
)

__all__ = [
    "PUBLISHED_DT",
    "PUBLISHED_WINDOW",
    "ForceModel",
    "ForceModelFit",
    "InvalidProfilesError",
    "InvalidSettingsError",
    "PredictiveCheck",
    "RegimeSwitch",
    "SyntheticProfiles",
    "canonical_order",
    "fit_force_model",
    "predictive_check",
    "prepare_profiles",
    "regime_switches",
    "sample_profiles",
]
