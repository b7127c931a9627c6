"""The batched E-step against a plain log-space forward-backward, sequence by sequence; the
k-means assignment against argmin."""

import numpy as np
import pytest
from scipy.special import logsumexp
from scipy.stats import norm

from forceskill.analysis.force_model.multistart_em import _expectation, _nearest, _Starts


def _naive_statistics(sequences, startprob, transmat, means, variances):
    """Log-likelihood, occupancy, first-frame posteriors, weighted sums and expected
    transitions of one start, each sequence on its own, in log space without scaling."""
    k = len(means)
    stats = {"loglik": 0.0, "occupancy": np.zeros(k), "first": np.zeros(k)}
    stats |= {"weighted_sum": np.zeros(k), "weighted_square": np.zeros(k)}
    stats["xi_sum"] = np.zeros((k, k))
    log_q = np.log(transmat)
    for x in sequences:
        log_b = norm.logpdf(x[:, None], means[None, :], np.sqrt(variances)[None, :])
        n_t = len(x)
        alpha, beta = np.empty((n_t, k)), np.zeros((n_t, k))
        alpha[0] = np.log(startprob) + log_b[0]
        for t in range(1, n_t):
            alpha[t] = logsumexp(alpha[t - 1][:, None] + log_q, axis=0) + log_b[t]
        for t in range(n_t - 2, -1, -1):
            beta[t] = logsumexp(log_q + (log_b[t + 1] + beta[t + 1])[None, :], axis=1)
        loglik = logsumexp(alpha[-1])
        posteriors = np.exp(alpha + beta - loglik)
        stats["loglik"] += loglik
        stats["occupancy"] += posteriors.sum(axis=0)
        stats["first"] += posteriors[0]
        stats["weighted_sum"] += posteriors.T @ x
        stats["weighted_square"] += posteriors.T @ (x * x)
        for t in range(n_t - 1):
            pair = alpha[t][:, None] + log_q + (log_b[t + 1] + beta[t + 1])[None, :]
            stats["xi_sum"] += np.exp(pair - loglik)
    return stats


@pytest.mark.parametrize("n_states", [2, 3])
def test_batched_e_step_matches_each_sequence_computed_alone(n_states):
    # Several starts and sequences at once: the batched statistics (one emission array, one
    # product for the transitions across all sequences) must equal the per-sequence sums, so no
    # transition is counted across the join of two sequences.
    rng = np.random.default_rng(7)
    sequences = rng.normal(size=(4, 9)) + np.linspace(-1.0, 1.0, 9)
    n_starts = 3
    starts = _Starts(
        startprob=rng.dirichlet(np.ones(n_states), size=n_starts),
        transmat=rng.dirichlet(np.ones(n_states) * 3.0, size=(n_starts, n_states)),
        means=rng.normal(size=(n_starts, n_states)),
        variances=rng.uniform(0.3, 2.0, size=(n_starts, n_states)),
    )
    active = np.array([2, 0])
    batched = _expectation(sequences.ravel(), sequences.shape[1], starts, active)
    for row, s in enumerate(active):
        expected = _naive_statistics(
            sequences, starts.startprob[s], starts.transmat[s], starts.means[s], starts.variances[s]
        )
        for name, value in expected.items():
            np.testing.assert_allclose(getattr(batched, name)[row], value, rtol=1e-10, err_msg=name)


@pytest.mark.parametrize("centres", [[-1.0, 1.0], [0.5, -0.5], [-1.0, 0.0, 1.0], [2.0, 0.0, 0.0]])
def test_nearest_centre_is_argmin_ties_included(centres):
    """The first nearest centre, as argmin gives it: points exactly between two centres (and
    two equal centres) take the lower index."""
    x = np.concatenate([np.random.default_rng(3).normal(size=500), [0.0, 0.5, 1.0, -0.5, 2.0]])
    centres = np.array(centres)
    expected = np.argmin(np.abs(x[None, :] - centres[:, None]), axis=0)
    np.testing.assert_array_equal(_nearest(x, centres), expected)
