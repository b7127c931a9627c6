"""What a rho study maximises, and the SIMULATED robot that feeds it in simulated mode.

An objective is fixed when a study is created (thesis 6.3.3): one force feature of the force
model (Smoothness, Amplitude, Consistency, Energy, Confidence), an expert's score predicted by
1-NN on the reference (6.3.2), or the closeness of the features to a subject's mean features.
Force profiles told by a robot (or produced by the phantom) become the objective through the
same path: force model fit with the reference's settings, projection on the reference axes,
then the objective of those coordinates.

The simulated robot (used by studies, ``services/robot/phantom_report.py`` and
``benchmarks/bayesopt.py``): a sawing model learnt from the generated demonstration set with the
settings mode's choices (:data:`SETTINGS_MODES`), six excisions (upper and lower arc each, 12
incisions) per trial, the phantom's newtons compared with normalised reference forces through
:data:`PHANTOM_REFERENCE_FORCE_N`; phantom seed ``k`` fixes the trajectory innovations and the
phantom's events and noise, so every rho of a study sees the same random numbers.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np

from forceskill.analysis import pipeline
from forceskill.analysis.experts import NEAREST
from forceskill.analysis.force_model import fit_force_model, prepare_profiles
from forceskill.robot.phantom import PhantomParameters, simulate_trial
from forceskill.robot.sawing import (
    PoseTrajectory,
    SawingModel,
    elliptical_arc,
    make_demonstrations,
)
from forceskill.services.errors import InvalidInput

OBJECTIVE_FEATURES = ("smoothness", "amplitude", "consistency", "energy", "confidence")
OBJECTIVE_KINDS = ("feature", "expert", "similarity")
PHANTOM_REFERENCE_FORCE_N = 1.0
"""The phantom is calibrated so its mean force in newtons matches the cohort's mean normalised
force; this is the fixed reference force that normalises its profiles."""
PHANTOM_SAMPLE_RATE_HZ = 30.0
N_EXCISIONS = 6
FORCESKILL = "forceskill"
THESIS = "thesis"
SETTINGS_MODES = (FORCESKILL, THESIS)
"""Settings modes: "thesis" uses the thesis' generator and optimiser choices (single-pass
filter, rho -> (a1, a2), epsilon = 2 in raw units, start at rho = 1); "forceskill" the
documented departures (forward-backward filter, rho -> (a1, a2, c, log sigma), epsilon 0.01
in standardised units, a 3-point Latin hypercube start)."""


@dataclass(frozen=True)
class ObjectiveSpec:
    """A study's objective, JSON-safe through :meth:`to_dict`.

    Attributes
    ----------
    kind : {"feature", "expert", "similarity"}
    target : str
        Feature name, expert code, or the subject code whose features are the target.
    features : dict of str to float
        The similarity target (mean features of the subject); empty otherwise.
    """

    kind: str
    target: str
    features: Mapping[str, float]

    @property
    def label(self) -> str:
        """A human label of the objective, e.g. ``Smoothness`` or ``Expert B 1-NN score``."""
        if self.kind == "feature":
            return self.target.capitalize()
        if self.kind == "expert":
            return f"Expert {self.target} predicted score (1-NN)"
        return f"Similarity to subject {self.target} (-distance)"

    @property
    def unit(self) -> str:
        """Unit of the objective's values, for axis titles."""
        if self.kind == "expert":
            return "points, 0-3"
        return "standardised units"

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "target": self.target, "features": dict(self.features)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ObjectiveSpec:
        return cls(str(data["kind"]), str(data["target"]), dict(data.get("features", {})))


def check_objective(
    kind: str, target: str | None, reference: pipeline.ReferenceModel
) -> tuple[str, str]:
    """Validate a feature or expert objective against the reference; returns (kind, target).

    Raises
    ------
    InvalidInput
        Unknown kind, unknown feature, or an expert without a 1-NN predictor.
    """
    if kind not in OBJECTIVE_KINDS:
        raise InvalidInput(
            f"unknown objective {kind!r}; choose one of {', '.join(OBJECTIVE_KINDS)}"
        )
    if kind == "feature":
        name = (target or "").strip().lower()
        if name not in OBJECTIVE_FEATURES:
            raise InvalidInput(
                f"unknown feature {target!r}; choose one of {', '.join(OBJECTIVE_FEATURES)}"
            )
        return kind, name
    if kind == "expert":
        code = (target or "").strip().upper()
        if code not in expert_codes(reference):
            raise InvalidInput(
                f"unknown expert {target!r}; the reference has 1-NN predictors for "
                f"{', '.join(expert_codes(reference))}"
            )
        return kind, code
    return kind, target or ""


def expert_codes(reference: pipeline.ReferenceModel) -> list[str]:
    """Experts with a 1-NN score predictor on the reference, sorted."""
    return sorted(
        e for e, ps in reference.predictors.items() if any(p.method == NEAREST for p in ps)
    )


def objective_value(
    spec: ObjectiveSpec, coordinates: Mapping[str, float], reference: pipeline.ReferenceModel
) -> float:
    """The objective of one trial's coordinates (PCs, features, parameters) on ``reference``."""
    if spec.kind == "feature":
        return float(coordinates[spec.target])
    if spec.kind == "expert":
        nearest = next(p for p in reference.predictors[spec.target] if p.method == NEAREST)
        return float(nearest.predict(coordinates).value)
    names = list(spec.features)
    target = np.array([spec.features[n] for n in names])
    return -float(np.linalg.norm(np.array([coordinates[n] for n in names]) - target))


def profile_coordinates(
    profiles: Sequence[Sequence[float]] | np.ndarray,
    reference: pipeline.ReferenceModel,
    force_scale: float,
    sample_rate_hz: float,
) -> dict[str, float]:
    """Coordinates of one trial's incision profiles on the reference (force model, 5.3).

    Parameters
    ----------
    profiles : array-like, shape (n_incisions, n_samples)
        Onset-aligned forces in newtons (``force_scale`` = the reference force) or normalised
        (``force_scale`` = 1); at least the reference's window (120 samples at 30 Hz).
    reference : ReferenceModel
    force_scale : float
        The fixed force dividing the profiles into the reference's normalised units.
    sample_rate_hz : float
        Must match the reference's rate: transition probabilities are per sample.

    Raises
    ------
    InvalidInput
        Profiles the force model refuses, or a sampling rate other than the reference's.
    """
    settings = dict(reference.fit_settings)
    if not np.isclose(1.0 / sample_rate_hz, settings["dt"], rtol=1e-3):
        raise InvalidInput(
            f"profiles sampled at {sample_rate_hz:g} Hz; the reference needs "
            f"{1.0 / settings['dt']:g} Hz (resample before telling)"
        )
    try:
        cropped = prepare_profiles(profiles, settings["window"])
        fit = fit_force_model(cropped / force_scale, **settings)
    except ValueError as error:
        raise InvalidInput(f"the force profiles cannot be fitted: {error}") from None
    return reference.coordinates(fit.parameter_vector())


def mean_coordinates(runs: Sequence[Mapping[str, float]]) -> dict[str, float]:
    """Coordinates averaged over trials (same keys in every run)."""
    return {key: float(np.mean([run[key] for run in runs])) for key in runs[0]}


@cache
def sawing_model(settings_mode: str = FORCESKILL) -> SawingModel:
    """The sawing generator learnt from the generated demonstration set (deterministic).

    ``settings_mode`` "thesis" builds it with the thesis' choices (:meth:`SawingModel.thesis`),
    "forceskill" with forceskill's documented departures (the defaults).
    """
    check_settings_mode(settings_mode)
    model = SawingModel.thesis() if settings_mode == THESIS else SawingModel()
    return model.fit(make_demonstrations(random_state=0))


def check_settings_mode(settings_mode: str) -> str:
    """Return ``settings_mode`` or raise :class:`InvalidInput` naming the two choices."""
    if settings_mode not in SETTINGS_MODES:
        raise InvalidInput(
            f"unknown settings mode {settings_mode!r}; choose one of {', '.join(SETTINGS_MODES)}"
        )
    return settings_mode


def modes_of(choice: str) -> tuple[str, ...]:
    """The settings modes a report choice names: "both", or one mode (checked)."""
    return SETTINGS_MODES if choice == "both" else (check_settings_mode(choice),)


def simulated_trial(
    rho: float,
    phantom_seed: int,
    settings_mode: str = FORCESKILL,
    parameters: PhantomParameters | None = None,
) -> np.ndarray:
    """SIMULATED force profiles (12, 120) in newtons of a robot excision trial at ``rho``.

    Six excisions, upper and lower arc each, generated by the sawing model (6.1-6.4) of
    ``settings_mode`` and cut through the phantom (``parameters``, default the fitted ones);
    ``phantom_seed`` fixes every random number involved.
    """
    nominals = [elliptical_arc(arc) for _ in range(N_EXCISIONS) for arc in ("upper", "lower")]
    seeds = np.random.SeedSequence([phantom_seed, 1]).spawn(len(nominals))
    model = sawing_model(settings_mode)
    trajectories = [
        model.generate(rho, nominal, np.random.default_rng(seed))
        for nominal, seed in zip(nominals, seeds, strict=True)
    ]
    return simulate_trial(trajectories, random_state=phantom_seed, parameters=parameters)


def simulated_trajectories(
    rhos: Sequence[float], seed: int, settings_mode: str = FORCESKILL
) -> dict[float, PoseTrajectory]:
    """Upper-arc trajectories generated at each rho with the same innovations seed."""
    model, nominal = sawing_model(settings_mode), elliptical_arc("upper")
    return {float(rho): model.generate(rho, nominal, seed) for rho in rhos}
