"""Skill features from force-model parameters, on a frozen reference PCA (thesis 5.5, 6.3.1).

The parameter vector ``(v_L, v_U, sigma2_L, sigma2_U, q11, q12, q21, q22)`` of every reference
trial is standardised and projected by PCA. PCA signs are arbitrary, so they are fixed by the
thesis' reading of the components: PC1 rises with ``q21`` (sudden drops), PC2 rises with
``q12`` (sudden rises), PC3 falls with ``v_U``. The features are

- Abruptness = (PC1 + PC2) / sqrt2, Smoothness = -Abruptness,
- Energy = -(PC1 + PC3) / sqrt2, Confidence = (PC3 - PC1) / sqrt2,
- Amplitude = (z(v_L) + z(v_U)) / sqrt2, Consistency = (z(v_L) - z(v_U)) / sqrt2,

with ``z`` the reference standardisation. The transform is stored in a versioned
:class:`ReferenceTransform`; projecting a new trial never changes it, so old results stay put.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from scipy import stats

from forceskill.analysis.surgeon_range import surgeon_range

PARAMETER_NAMES = ("v_L", "v_U", "sigma2_L", "sigma2_U", "q11", "q12", "q21", "q22")
FEATURE_NAMES = ("abruptness", "smoothness", "energy", "confidence", "amplitude", "consistency")
# What a higher value of each feature means, in words a trainee can act on (thesis 5.5).
FEATURE_MEANINGS = {
    "abruptness": "force drops and rises suddenly more often",
    "smoothness": "force changes level less often and less suddenly",
    "energy": "more force held for longer, with fewer losses of force",
    "confidence": "force held evenly at a narrow, steady level with rare drops",
    "amplitude": "higher force overall",
    "consistency": "a narrower spread between the lower and the upper force level",
}
N_COMPONENTS = 3
_SQRT2 = math.sqrt(2.0)
# Sign convention: (component index, parameter it must correlate with, required sign).
SIGN_CONVENTION = ((0, "q21", 1.0), (1, "q12", 1.0), (2, "v_U", -1.0))


class ReferenceSetError(ValueError):
    """Raised when a reference set cannot define feature axes, or a vector does not fit it."""


@dataclass(frozen=True)
class ReferenceTransform:
    """Standardisation and sign-fixed PCA learnt from a reference set.

    ``components`` has shape (3, 8): rows are PC1-PC3 in parameter space. ``version`` is a
    hash of the transform's numbers, so any change of reference shows up as a new version.
    """

    parameter_names: tuple[str, ...]
    mean: tuple[float, ...]
    scale: tuple[float, ...]
    components: tuple[tuple[float, ...], ...]
    explained_variance_ratio: tuple[float, ...]
    version: str

    def standardise(self, parameters: np.ndarray) -> np.ndarray:
        """``(p - mean) / scale``; parameters of shape (..., 8)."""
        p = _check_parameters(parameters, len(self.parameter_names))
        return (p - np.array(self.mean)) / np.array(self.scale)

    def project(self, parameters: np.ndarray) -> np.ndarray:
        """Principal-component scores, shape (..., 3)."""
        return self.standardise(parameters) @ np.array(self.components).T

    def features(self, parameters: np.ndarray) -> np.ndarray:
        """The six skill features in :data:`FEATURE_NAMES` order, shape (..., 6)."""
        z = self.standardise(parameters)
        pc = z @ np.array(self.components).T
        pc1, pc2, pc3 = pc[..., 0], pc[..., 1], pc[..., 2]
        z_low = z[..., self.parameter_names.index("v_L")]
        z_up = z[..., self.parameter_names.index("v_U")]
        abruptness = (pc1 + pc2) / _SQRT2
        return np.stack(
            [
                abruptness,
                -abruptness,
                -(pc1 + pc3) / _SQRT2,
                (pc3 - pc1) / _SQRT2,
                (z_low + z_up) / _SQRT2,
                (z_low - z_up) / _SQRT2,
            ],
            axis=-1,
        )

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["components"] = [list(row) for row in self.components]
        for key in ("parameter_names", "mean", "scale", "explained_variance_ratio"):
            data[key] = list(data[key])
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ReferenceTransform:
        return cls(
            parameter_names=tuple(data["parameter_names"]),
            mean=tuple(float(v) for v in data["mean"]),
            scale=tuple(float(v) for v in data["scale"]),
            components=tuple(tuple(float(v) for v in row) for row in data["components"]),
            explained_variance_ratio=tuple(float(v) for v in data["explained_variance_ratio"]),
            version=str(data["version"]),
        )


def _check_parameters(parameters: np.ndarray, width: int) -> np.ndarray:
    p = np.asarray(parameters, dtype=float)
    if p.shape[-1:] != (width,):
        raise ReferenceSetError(f"parameter vectors must have {width} entries, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ReferenceSetError("parameter vectors contain non-finite values")
    return p


def _transform_version(mean: np.ndarray, scale: np.ndarray, components: np.ndarray) -> str:
    payload = json.dumps(
        [mean.tolist(), scale.tolist(), components.tolist()], separators=(",", ":")
    )
    return "ref-" + hashlib.sha256(payload.encode()).hexdigest()[:12]


def fit_reference_transform(parameters: np.ndarray) -> ReferenceTransform:
    """Learn the standardisation and the sign-fixed PCA from reference parameter vectors.

    Parameters
    ----------
    parameters : ndarray, shape (n_trials, 8)
        In :data:`PARAMETER_NAMES` order and in a fixed (caller-defined) trial order; the
        result does not depend on that order beyond rounding, and the pipeline sorts trials
        by label so it is bit-for-bit order-free.

    Returns
    -------
    ReferenceTransform
    """
    p = _check_parameters(parameters, len(PARAMETER_NAMES))
    if p.ndim != 2 or p.shape[0] < N_COMPONENTS + 1:
        raise ReferenceSetError(
            f"a reference needs at least {N_COMPONENTS + 1} trials, got {p.shape[0]}"
        )
    mean = p.mean(axis=0)
    scale = p.std(axis=0)
    flat = [PARAMETER_NAMES[j] for j in np.flatnonzero(scale == 0)]
    if flat:
        raise ReferenceSetError(f"parameters {flat} are identical across the reference trials")
    z = (p - mean) / scale
    _, singular, vt = np.linalg.svd(z, full_matrices=False)
    components = vt[:N_COMPONENTS].copy()
    scores = z @ components.T
    for index, name, sign in SIGN_CONVENTION:
        column = p[:, PARAMETER_NAMES.index(name)]
        if sign * np.corrcoef(scores[:, index], column)[0, 1] < 0:
            components[index] *= -1.0
            scores[:, index] *= -1.0
    variance = singular**2
    return ReferenceTransform(
        parameter_names=PARAMETER_NAMES,
        mean=tuple(float(v) for v in mean),
        scale=tuple(float(v) for v in scale),
        components=tuple(tuple(float(v) for v in row) for row in components),
        explained_variance_ratio=tuple(float(v) for v in variance[:N_COMPONENTS] / variance.sum()),
        version=_transform_version(mean, scale, components),
    )


@dataclass(frozen=True)
class FeaturePosition:
    """Where one feature value of a trial sits in the reference cohort.

    ``surgeons_side`` is "higher" or "lower" when every surgeon trial lies on that side of the
    reference median (the only case where the reference supports a direction), else None;
    ``toward_surgeons`` is then whether the value is inside the surgeons' range or beyond it on
    their side (True) or on the other side of it (False).
    """

    name: str
    value: float
    percentile: float
    surgeon_min: float | None
    surgeon_max: float | None
    surgeon_mean: float | None
    surgeon_sd: float | None
    within_surgeon_range: bool | None
    meaning: str = ""
    n_surgeon_trials: int = 0
    surgeons_side: str | None = None
    toward_surgeons: bool | None = None


def feature_positions(
    features: Sequence[float],
    reference_features: np.ndarray,
    surgeon_mask: Sequence[bool] | np.ndarray,
) -> list[FeaturePosition]:
    """Percentile of each feature in the reference and its place against the surgeons.

    Parameters
    ----------
    features : sequence of 6 floats
        One trial's features in :data:`FEATURE_NAMES` order.
    reference_features : ndarray, shape (n_reference, 6)
    surgeon_mask : array of bool, shape (n_reference,)
        Which reference trials are surgeons'.

    Returns
    -------
    list of FeaturePosition
        Percentile in [0, 100] (ties counted half); surgeon statistics are None when the
        reference has no surgeon trial.
    """
    ref = np.asarray(reference_features, dtype=float)
    mask = np.asarray(surgeon_mask, dtype=bool)
    surgeons = ref[mask]
    positions = []
    for j, name in enumerate(FEATURE_NAMES):
        value = float(features[j])
        column = surgeons[:, j]
        span = surgeon_range(column)
        side, toward = None, None
        if span is not None:
            median = float(np.median(ref[:, j]))
            if span.low > median:
                side, toward = "higher", bool(value >= span.low)
            elif span.high < median:
                side, toward = "lower", bool(value <= span.high)
        positions.append(
            FeaturePosition(
                name=name,
                value=value,
                percentile=float(stats.percentileofscore(ref[:, j], value, kind="mean")),
                surgeon_min=None if span is None else span.low,
                surgeon_max=None if span is None else span.high,
                surgeon_mean=float(column.mean()) if span is not None else None,
                surgeon_sd=float(column.std()) if span is not None else None,
                within_surgeon_range=None if span is None else span.contains(value),
                meaning=FEATURE_MEANINGS[name],
                n_surgeon_trials=int(column.size),
                surgeons_side=side,
                toward_surgeons=toward,
            )
        )
    return positions
