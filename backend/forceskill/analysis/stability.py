"""Which incisions a force-model fit describes worst: per-incision log-likelihood (5.3).

When the multi-start fit is unstable (few starts reach the best optimum), the usual cause is a
few incisions unlike the rest (a restart, a slip, a truncated cut). Each incision is scored under
the fitted model per sample; incisions far below the trial's median (a robust z-score under
:data:`OUTLIER_Z`) are named.
"""

from __future__ import annotations

import numpy as np

from forceskill.analysis.force_model import ForceModelFit
from forceskill.analysis.maxwell import virtual_velocity

OUTLIER_Z = -2.5  # robust z (median, 1.4826 MAD) of an incision's per-sample log-likelihood


def incision_logliks(fit: ForceModelFit, profiles: np.ndarray) -> np.ndarray:
    """Per-sample log-likelihood of each incision under ``fit``.

    Parameters
    ----------
    fit : ForceModelFit
    profiles : ndarray, shape (n_incisions, n_samples)
        The normalised, cropped profiles the fit was made on.

    Returns
    -------
    ndarray, shape (n_incisions,)
    """
    settings = fit.settings
    velocity = virtual_velocity(
        np.asarray(profiles, dtype=float),
        float(settings["dt"]),
        float(settings["stiffness"]),
        float(settings["damping"]),
    )
    model = fit.to_hmmlearn()
    return np.array([model.score(v.reshape(-1, 1)) / len(v) for v in velocity])


def poorly_described(logliks: np.ndarray) -> list[int]:
    """Indices of incisions whose per-sample log-likelihood is a low outlier (robust z)."""
    values = np.asarray(logliks, dtype=float)
    median = np.median(values)
    spread = 1.4826 * np.median(np.abs(values - median))
    if spread == 0:
        return []
    return [int(i) for i in np.flatnonzero((values - median) / spread < OUTLIER_Z)]
