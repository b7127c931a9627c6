"""Incision profiles for the force model: validation, the analysis window, canonical order."""

from __future__ import annotations

from typing import Any

import numpy as np

PUBLISHED_DT = 1.0 / 30.0  # the published 0.0333 s step (30 Hz)
PUBLISHED_WINDOW = 120  # first 4 s of each incision


class InvalidProfilesError(ValueError):
    """Raised when incision profiles cannot be fitted; the message says what to change."""


class InvalidSettingsError(ValueError):
    """Raised when a hyperparameter of :class:`ForceModel` is out of range."""


def prepare_profiles(profiles: Any, window: int | None) -> np.ndarray:
    """Validate incision force profiles and crop them to the analysis window.

    Parameters
    ----------
    profiles : array-like, shape (n_incisions, n_samples), or a sequence of 1-D profiles
        Force per incision, aligned at onset.
    window : int or None
        Number of leading samples to keep (None keeps all).

    Returns
    -------
    ndarray, shape (n_incisions, window)

    Raises
    ------
    InvalidProfilesError
        Fewer than 2 incisions, profiles of unequal length, non-finite samples, a window longer
        than the profiles, or a constant profile (which has no dynamics to fit).
    """
    if isinstance(profiles, np.ndarray):
        if profiles.ndim != 2:
            raise InvalidProfilesError(
                f"profiles must be an (n_incisions, n_samples) array, got shape {profiles.shape}"
            )
        rows = list(profiles)
    else:
        try:
            rows = [np.asarray(p, dtype=float) for p in profiles]
        except (TypeError, ValueError) as error:
            raise InvalidProfilesError(f"profiles must be numeric sequences: {error}") from None
    if len(rows) < 2:
        raise InvalidProfilesError(
            f"a trial needs at least 2 incision profiles to fit, got {len(rows)}"
        )
    if any(np.ndim(r) != 1 for r in rows):
        raise InvalidProfilesError("each incision profile must be a 1-D sequence of samples")
    lengths = sorted({len(r) for r in rows})
    if len(lengths) > 1:
        raise InvalidProfilesError(
            f"incision profiles have unequal lengths {lengths}; crop or pad them to one length "
            "(the published analysis uses the first 120 samples)"
        )
    data = np.asarray(rows, dtype=float)
    bad = np.argwhere(~np.isfinite(data))
    if bad.size:
        incision, sample = (int(i) for i in bad[0])
        raise InvalidProfilesError(
            f"{len(bad)} non-finite force samples (first: incision {incision}, sample {sample}); "
            "remove or repair them before fitting"
        )
    if window is not None:
        if data.shape[1] < window:
            raise InvalidProfilesError(
                f"profiles have {data.shape[1]} samples but the analysis window is {window}; "
                "pass a shorter window"
            )
        data = data[:, :window]
    if data.shape[1] < 3:
        raise InvalidProfilesError("profiles need at least 3 samples")
    constant = np.flatnonzero(np.ptp(data, axis=1) == 0)
    if constant.size:
        raise InvalidProfilesError(
            f"incision(s) {constant.tolist()} have a constant force profile in the analysis "
            "window (no cut was recorded); drop them"
        )
    return data


def canonical_order(sequences: np.ndarray) -> np.ndarray:
    """Indices sorting rows lexicographically, so fits ignore the incisions' input order.

    Parameters
    ----------
    sequences : ndarray, shape (n_sequences, n_samples)

    Returns
    -------
    ndarray of int, shape (n_sequences,)
    """
    return np.lexsort(sequences.T[::-1])
