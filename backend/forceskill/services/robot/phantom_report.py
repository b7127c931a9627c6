"""How the SIMULATED phantom's rho -> feature relationships compare with the thesis (6.4.1).

The thesis measured, on the real robot, Pearson r of the sawing parameter rho against the
force features of the excisions it cut (Fig. 6.4/6.6): Smoothness +0.74, Consistency +0.82,
Confidence +0.78, Energy +0.58 (all p < 0.05), Amplitude not significant; and, optimising each
expert's predicted score (Fig. 6.5), higher rho scored better, expert A's best near rho = 6.

This module measures the same quantities on the simulator through the full pipeline: sawing
generator -> SIMULATED robot and phantom -> force -> force model (HMM) -> features on the
reference. Each (rho, phantom seed) pair is one simulated trial (12 incisions) and one point of
the correlation, as each excision trial was one point in the thesis. The expert objectives are
each expert's 1-NN predicted score of the seed-averaged coordinates, as a simulated study
computes them. ``scripts/fit_phantom.py`` fits the phantom to these published numbers with the
same functions.

A phantom seed fixes every random number of its trials at every rho (common random numbers), so
the seed, not the trial, is the independent unit: each r carries a percentile interval from
resampling the seeds with replacement, and each check the share of those resamples in which it
holds (:func:`seed_bootstrap`). On a few seeds an r moves by tenths; the interval says how much.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from itertools import pairwise
from typing import Any

import numpy as np
from scipy import stats
from sqlalchemy import select
from sqlalchemy.orm import Session

from forceskill.analysis import pipeline
from forceskill.robot.phantom import SIMULATED_LABEL, PhantomParameters
from forceskill.services.accounts.access import Principal
from forceskill.services.assessment import fitting
from forceskill.services.errors import InvalidInput
from forceskill.services.robot import objectives
from forceskill.services.robot.objectives import (
    PHANTOM_REFERENCE_FORCE_N,
    PHANTOM_SAMPLE_RATE_HZ,
    SETTINGS_MODES,
    ObjectiveSpec,
)
from forceskill.services.robot.studies import require_robot_access
from forceskill.storage.models import ReferenceModel

REPORT_FEATURES = ("smoothness", "consistency", "confidence", "energy", "amplitude")
THESIS_CORRELATIONS: dict[str, float | None] = {
    "smoothness": 0.74,
    "consistency": 0.82,
    "confidence": 0.78,
    "energy": 0.58,
    "amplitude": None,
}
"""Pearson r of rho against each feature on the real robot (thesis 6.4.1, Figs. 6.4, 6.6);
None: "no significant correlation" (no value published)."""
THESIS_SIGNIFICANCE = 0.05
TOLERANCE_R = 0.25
THESIS_OPTIMA = {
    "summary": "higher rho scored better for every expert; expert A's optimum rho ~ 6",
    "expert_a_rho": 6.0,
    "source": "thesis 6.4, Fig. 6.5",
}
EXPERT_A_WINDOW = 1.0
"""Expert A's optimum counts as "near 6" within this distance."""
HIGH_RHO = 4.0
"""An expert's optimum counts as "higher rho better" when it is at or above this rho (the
upper half of the range studied) and beats the score at rho = 1."""
RHO_RANGE = (1.0, 7.0)
SIZES = {"small": (7, 3), "full": (13, 20)}
"""Report sizes: (rho grid points over [1, 7], phantom seeds)."""
MAX_RHOS = 25
MAX_SEEDS = 20
BOOTSTRAP_RESAMPLES = 200
INTERVAL_LEVEL = 0.9
REPORT_FORMAT = 2
"""Bumped when the report's content or the phantom's code changes (2: onset-aligned profiles,
seed intervals): a stored report of an older format is not served for a new request."""


@dataclass(frozen=True)
class Measurements:
    """Coordinates of SIMULATED trials on a rho grid, one per (rho, phantom seed).

    Attributes
    ----------
    rhos : tuple of float
        The rho grid.
    seeds : tuple of int
        Phantom seeds.
    coordinates : tuple of tuple of dict
        ``coordinates[i][j]`` of rho ``rhos[i]`` and seed ``seeds[j]``.
    """

    settings_mode: str
    rhos: tuple[float, ...]
    seeds: tuple[int, ...]
    coordinates: tuple[tuple[dict[str, float], ...], ...]

    def mean(self, index: int) -> dict[str, float]:
        """Seed-averaged coordinates at ``rhos[index]`` (what a study's objective uses)."""
        return objectives.mean_coordinates(self.coordinates[index])

    def of_seeds(self, picks: Sequence[int]) -> Measurements:
        """The measurements of the seeds at positions ``picks`` (repeats allowed)."""
        return Measurements(
            self.settings_mode,
            self.rhos,
            tuple(self.seeds[i] for i in picks),
            tuple(tuple(runs[i] for i in picks) for runs in self.coordinates),
        )


def rho_grid(points: int) -> tuple[float, ...]:
    """``points`` evenly spaced rhos over [1, 7] (the range of Fig. 6.6)."""
    return tuple(float(r) for r in np.linspace(*RHO_RANGE, points))


def measure(
    reference: pipeline.ReferenceModel,
    rhos: Sequence[float],
    seeds: Sequence[int],
    settings_mode: str = objectives.FORCESKILL,
    parameters: PhantomParameters | None = None,
    progress: Callable[[float], None] | None = None,
) -> Measurements:
    """Simulate and fit one trial per (rho, seed): generator -> phantom -> HMM -> features;
    `progress` gets the fraction of the rhos done after each."""
    objectives.check_settings_mode(settings_mode)
    coordinates = []
    for done, rho in enumerate(rhos, start=1):
        coordinates.append(
            tuple(
                objectives.profile_coordinates(
                    objectives.simulated_trial(rho, seed, settings_mode, parameters),
                    reference,
                    PHANTOM_REFERENCE_FORCE_N,
                    PHANTOM_SAMPLE_RATE_HZ,
                )
                for seed in seeds
            )
        )
        if progress is not None:
            progress(done / len(rhos))
    return Measurements(
        settings_mode,
        tuple(float(r) for r in rhos),
        tuple(int(s) for s in seeds),
        tuple(coordinates),
    )


def correlations(measurements: Measurements) -> dict[str, dict[str, float]]:
    """Pearson r and two-sided p of rho against each feature over all simulated trials, and the
    least-squares slope (feature units per unit of rho): r depends on the rho design (its
    range and spacing), the slope is what a unit of rho changes."""
    pairs = zip(measurements.rhos, measurements.coordinates, strict=True)
    x = [rho for rho, runs in pairs for _ in runs]
    result = {}
    for name in REPORT_FEATURES:
        y = [run[name] for runs in measurements.coordinates for run in runs]
        r, p = stats.pearsonr(x, y)
        slope = stats.linregress(x, y).slope
        result[name] = {"r": float(r), "p": float(p), "slope": float(slope)}
    return result


def _intervals(rhos: np.ndarray, step: float) -> list[list[float]]:
    """Sorted grid points as contiguous ``[start, end]`` intervals."""
    runs, start = [], float(rhos[0])
    for previous, current in pairwise(rhos):
        if current - previous > 1.5 * step:
            runs.append([start, float(previous)])
            start = float(current)
    runs.append([start, float(rhos[-1])])
    return runs


def expert_optima(
    measurements: Measurements, reference: pipeline.ReferenceModel
) -> dict[str, dict[str, Any]]:
    """Per expert: the 1-NN predicted score over the grid, its optimum rho and plateau.

    The optimum is the middle of the widest interval of grid points on the maximum (1-NN
    scores are steps, so the maximum is usually a plateau); ``plateau`` lists every interval.
    """
    rhos = np.array(measurements.rhos)
    step = float(rhos[1] - rhos[0]) if len(rhos) > 1 else 1.0
    means = [measurements.mean(i) for i in range(len(rhos))]
    result = {}
    for expert in objectives.expert_codes(reference):
        spec = ObjectiveSpec("expert", expert, {})
        values = np.array([objectives.objective_value(spec, c, reference) for c in means])
        plateau = _intervals(rhos[np.isclose(values, values.max())], step)
        widest = max(plateau, key=lambda interval: interval[1] - interval[0])
        result[expert] = {
            "scores": values.tolist(),
            "best_score": float(values.max()),
            "optimum_rho": float(np.mean(widest)),
            "plateau": plateau,
            "score_at_lowest_rho": float(values[0]),
        }
    return result


def checks(
    correlation: Mapping[str, Mapping[str, float]], optima: Mapping[str, Mapping[str, Any]]
) -> dict[str, bool]:
    """Which of the thesis' chapter 6 findings the measurements reproduce."""
    result = {}
    for name, published in THESIS_CORRELATIONS.items():
        r, p = correlation[name]["r"], correlation[name]["p"]
        if published is None:
            result[f"{name}_not_significant"] = p >= THESIS_SIGNIFICANCE
        else:
            result[f"{name}_sign"] = r > 0
            result[f"{name}_within_{TOLERANCE_R}"] = abs(r - published) <= TOLERANCE_R
    for expert, optimum in optima.items():
        result[f"expert_{expert}_higher_rho_better"] = (
            optimum["optimum_rho"] >= HIGH_RHO
            and optimum["best_score"] > optimum["score_at_lowest_rho"]
        )
    if "A" in optima:
        result["expert_A_near_6"] = any(
            low - EXPERT_A_WINDOW <= THESIS_OPTIMA["expert_a_rho"] <= high + EXPERT_A_WINDOW
            for low, high in optima["A"]["plateau"]
        )
    return result


def findings(measurements: Measurements, reference: pipeline.ReferenceModel) -> dict[str, Any]:
    """One settings mode's r and p per feature, optima per expert and the checks of both."""
    correlation = correlations(measurements)
    optima = expert_optima(measurements, reference)
    return {"features": correlation, "experts": optima, "checks": checks(correlation, optima)}


def findings_line(found: dict[str, Any]) -> str:
    """:func:`findings` on one line (r per feature, optima, failed checks), for the scripts."""
    rs = " ".join(f"{name[:5]} {value['r']:+.2f}" for name, value in found["features"].items())
    best = " ".join(f"{e} {value['optimum_rho']:.1f}" for e, value in found["experts"].items())
    failed = [name for name, ok in found["checks"].items() if not ok]
    return f"{rs}; optima {best}; failed: {', '.join(failed) or '-'}"


def seed_bootstrap(
    measurements: Measurements, reference: pipeline.ReferenceModel
) -> tuple[dict[str, list[float]], dict[str, float]]:
    """Per feature the :data:`INTERVAL_LEVEL` percentile interval of r, and per check the share
    of :data:`BOOTSTRAP_RESAMPLES` seed resamples in which it holds (seeded: deterministic).

    With one seed there is nothing to resample: the intervals are empty and the shares 0 or 1.
    """
    count = len(measurements.seeds)
    rng = np.random.default_rng(0)
    draws = [rng.integers(0, count, count) for _ in range(BOOTSTRAP_RESAMPLES if count > 1 else 1)]
    resampled = [findings(measurements.of_seeds(picks), reference) for picks in draws]
    tail = 50 * (1 - INTERVAL_LEVEL)
    intervals = {
        name: np.percentile(
            [f["features"][name]["r"] for f in resampled], [tail, 100 - tail]
        ).tolist()
        if count > 1
        else []
        for name in REPORT_FEATURES
    }
    support = {
        name: sum(f["checks"][name] for f in resampled) / len(resampled)
        for name in resampled[0]["checks"]
    }
    return intervals, support


def report_of(measurements: Measurements, reference: pipeline.ReferenceModel) -> dict[str, Any]:
    """The JSON-safe report of one settings mode: r, p, optima, thesis values, checks, and
    how firmly the seeds support each r and check (:func:`seed_bootstrap`)."""
    found = findings(measurements, reference)
    intervals, support = seed_bootstrap(measurements, reference)
    return {
        "settings_mode": measurements.settings_mode,
        "rhos": list(measurements.rhos),
        "phantom_seeds": list(measurements.seeds),
        "trials": len(measurements.rhos) * len(measurements.seeds),
        "features": {
            name: found["features"][name]
            | {"r_interval": intervals[name], "thesis_r": THESIS_CORRELATIONS[name]}
            for name in REPORT_FEATURES
        },
        "experts": found["experts"],
        "checks": found["checks"],
        "check_support": support,
        "interval_level": INTERVAL_LEVEL,
    }


def report_grid(size: str, rho_points: int | None, seeds: int | None) -> tuple[int, int]:
    """(rho grid points, phantom seeds) of a report size with its overrides, or InvalidInput."""
    if size not in SIZES:
        raise InvalidInput(f"unknown report size {size!r}; choose one of {', '.join(SIZES)}")
    default_rhos, default_seeds = SIZES[size]
    points = default_rhos if rho_points is None else rho_points
    count = default_seeds if seeds is None else seeds
    if not 3 <= points <= MAX_RHOS:
        raise InvalidInput(f"rho points must be between 3 and {MAX_RHOS}, got {points}")
    if not 1 <= count <= MAX_SEEDS:
        raise InvalidInput(f"phantom seeds must be between 1 and {MAX_SEEDS}, got {count}")
    return points, count


_REPORTS: dict[tuple[str, str, int, int], dict[str, Any]] = {}


def _cached_report(
    reference: pipeline.ReferenceModel,
    settings_mode: str,
    points: int,
    seeds: int,
    progress: Callable[[float], None] | None,
) -> dict[str, Any]:
    key = (reference.version, settings_mode, points, seeds)
    if key not in _REPORTS:
        measurements = measure(
            reference, rho_grid(points), range(seeds), settings_mode, progress=progress
        )
        _REPORTS[key] = report_of(measurements, reference)
    return _REPORTS[key]


def phantom_report(
    reference: pipeline.ReferenceModel,
    *,
    settings_modes: Sequence[str] = SETTINGS_MODES,
    size: str = "small",
    rho_points: int | None = None,
    seeds: int | None = None,
    progress: Callable[[float, str], None] | None = None,
) -> dict[str, Any]:
    """The SIMULATED phantom against the thesis' chapter 6 numbers, per settings mode.

    Deterministic, so cached per (reference version, mode, size) in the process; `progress`
    gets the fraction done and what is being simulated.

    Parameters
    ----------
    settings_modes : sequence of {"forceskill", "thesis"}
    size : {"small", "full"}
        ``small``: 7 rhos x 3 seeds; ``full``: 13 rhos x 20 seeds (per mode).
    rho_points, seeds : int, optional
        Override the size's grid (3-25 rhos over [1, 7], 1-20 phantom seeds).

    Raises
    ------
    InvalidInput
        Unknown mode or size, or a grid out of range.
    """
    modes = [objectives.check_settings_mode(m) for m in settings_modes]
    if not modes:
        raise InvalidInput("choose at least one settings mode")
    points, count = report_grid(size, rho_points, seeds)

    def part(index: int, mode: str) -> Callable[[float], None] | None:
        if progress is None:
            return None
        return lambda done: progress((index + done) / len(modes), f"{mode} settings")

    reports = {
        m: _cached_report(reference, m, points, count, part(i, m)) for i, m in enumerate(modes)
    }
    return {
        "simulated": True,
        "label": SIMULATED_LABEL,
        "reference_version": reference.version,
        "phantom_parameters": PhantomParameters().to_dict(),
        "thesis": {
            "correlations": dict(THESIS_CORRELATIONS),
            "significance": THESIS_SIGNIFICANCE,
            "optima": dict(THESIS_OPTIMA),
            "tolerance_r": TOLERANCE_R,
        },
        "modes": reports,
    }


def report_reference(session: Session, principal: Principal) -> pipeline.ReferenceModel:
    """The reference the Robot lab's phantom report is computed on (robot scope): the active
    one; before any reference is stored, the shipped one, which the first use would activate.
    Read-only."""
    require_robot_access(principal)
    row = session.scalar(select(ReferenceModel).where(ReferenceModel.is_active.is_(True)))
    return fitting.shipped_reference() if row is None else fitting.reference_of(row)


def parameters_digest() -> str:
    """A short digest of the phantom's parameters: a stored report names the phantom it is of."""
    text = json.dumps(PhantomParameters().to_dict(), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:12]
