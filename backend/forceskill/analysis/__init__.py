"""Pure numerics of the excision force model (thesis chapter 5 and 6.3): arrays in, results out.

Notation: f force (N, or normalised to the reference force), dt sampling step (s), E Maxwell
spring constant (N/cm, default 1), eta damping (N s/cm, default 0.5), x virtual displacement and
x' virtual velocity (5.1, 5.2, 5.5); K regimes of the HMM on x', ordered by mean: L lower, U upper,
with means v_L < v_U, variances sigma2_L, sigma2_U and transition matrix Q = [[q11, q12],
[q21, q22]] (q12: L -> U, a sudden rise; q21: U -> L, a sudden drop). The feature axes come from a
PCA of the standardised (v_L, v_U, sigma2_L, sigma2_U, q11, q12, q21, q22) of a reference set.

Modules: maxwell (force <-> virtual velocity, SLDS simulation), force_model (deterministic
multi-start HMM fit, sampling, predictive check), features (reference transform, feature
positions), metrics (descriptive metrics, group tests, Spearman), experts (ICC, score predictors
as linear smoothers), assessment (strict nested leave-one-out, constant baseline, conformal
intervals, one answer per expert), stability (incisions a fit describes worst), segmentation
(incisions in a force stream), pipeline (what services call). Nothing here does I/O or imports
the rest of forceskill.
"""
