"""Bayesian optimisation studies of the sawing parameter rho (thesis 6.3.3), stored and resumable.

A robot runs the loop through ask / tell: ask for the next rho, execute the excision trial, tell
the objective value or the trial's force profiles (12 incisions, newtons or normalised), which
this service turns into the objective through the force model on the study's reference. A
simulated study runs the same loop against the SIMULATED phantom. The optimiser's whole state is
stored with the study after every ask and tell, so a restarted server continues with the same
next rho; the objective and the reference model are fixed when the study is created.
"""

from __future__ import annotations

import copy
import logging
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from forceskill.analysis import pipeline
from forceskill.robot.bayesopt import BayesianOptimiser, BayesOptError, BayesOptSettings, Posterior
from forceskill.robot.phantom import SIMULATED_LABEL
from forceskill.services.accounts import audit
from forceskill.services.accounts.access import Principal, ensure_can_read_subject, missing
from forceskill.services.assessment import analytics, fitting
from forceskill.services.catalog import profiles
from forceskill.services.errors import Conflict, InvalidInput
from forceskill.services.pages import keyset_page
from forceskill.services.robot import objectives
from forceskill.services.robot.objectives import (
    PHANTOM_REFERENCE_FORCE_N,
    PHANTOM_SAMPLE_RATE_HZ,
    ObjectiveSpec,
)
from forceskill.storage.base import utcnow
from forceskill.storage.models import Subject, Trial, UserRole
from forceskill.storage.models_robot import RobotObservation, RobotStudy, StudyMode, StudyStatus
from forceskill.storage.queries import Page

log = logging.getLogger(__name__)

MAX_ITERATIONS = 50
MAX_PHANTOM_SEEDS = 10


@dataclass(frozen=True)
class Suggestion:
    """The next rho to run: ``iteration`` is the number the observation will get (1-based)."""

    study_id: int
    iteration: int
    rho: float
    chosen_by: str


def require_robot_access(principal: Principal) -> None:
    """Robot studies and experiments are for instructors and admins with the 'robot' scope."""
    principal.require_scope("robot")
    principal.require_role(UserRole.ADMIN, UserRole.INSTRUCTOR)


def _bounded(name: str, value: int, low: int, high: int) -> int:
    if not low <= value <= high:
        raise InvalidInput(f"{name} must be between {low} and {high}, got {value}")
    return value


def _similarity_target(
    session: Session, principal: Principal, subject_id: int | None
) -> tuple[Subject, dict[str, float]]:
    """The subject and its mean features over its fitted trials (the similarity target)."""
    if subject_id is None:
        raise InvalidInput("the similarity objective needs subject_id")
    subject = session.get(Subject, subject_id)
    if subject is None:
        raise missing("subject", subject_id)
    ensure_can_read_subject(session, principal, subject)
    trials = session.scalars(select(Trial).where(Trial.subject_id == subject.id)).all()
    fitted, _ = analytics.analysable(session, [t for t in trials if t.incisions], principal.user)
    features = [analysis["features"] for _, analysis in fitted]
    if not features:
        raise InvalidInput(f"subject {subject.code} has no trials that can be analysed")
    return subject, objectives.mean_coordinates(features)


def create_study(
    session: Session,
    principal: Principal,
    *,
    name: str,
    mode: str,
    objective: str,
    target: str | None = None,
    subject_id: int | None = None,
    seed: int = 0,
    n_initial: int = 3,
    epsilon: float = 0.01,
    phantom_seeds: int = 3,
    max_iterations: int = 30,
    settings_mode: str = objectives.FORCESKILL,
) -> RobotStudy:
    """Create a study on the active reference with a fresh optimiser.

    Parameters
    ----------
    mode : {"simulated", "robot"}
        Simulated studies may be run against the phantom; robot studies only by ask / tell.
    objective : {"feature", "expert", "similarity"}
    target : str
        Feature name (smoothness, amplitude, consistency, energy, confidence) or expert code;
        unused for similarity, whose target is ``subject_id``'s mean features.
    seed : int
        Seed of the initial design (and nothing else: later asks are deterministic).
    n_initial, epsilon
        Initial design size and exploration margin of expected improvement (6.7), in
        standardised units (forceskill settings; ignored in thesis settings).
    settings_mode : {"forceskill", "thesis"}
        "thesis": start at rho = 1, epsilon = 2 in the objective's units, and (simulated
        mode) the thesis' sawing generator; "forceskill": the documented departures.
    phantom_seeds : int
        Simulated mode: trials per evaluation (common random numbers 0 .. phantom_seeds - 1).
    max_iterations : int
        The study is complete after this many observations.

    Raises
    ------
    InvalidInput
        Unknown mode or objective, settings out of range, a subject without trials.
    """
    require_robot_access(principal)
    try:
        study_mode = StudyMode(mode)
    except ValueError:
        raise InvalidInput(f"unknown mode {mode!r}; choose simulated or robot") from None
    name = name.strip()
    if not name:
        raise InvalidInput("a study needs a name")
    _bounded("max_iterations", max_iterations, 1, MAX_ITERATIONS)
    _bounded("phantom_seeds", phantom_seeds, 1, MAX_PHANTOM_SEEDS)
    _bounded("seed", seed, 0, 2**31 - 1)
    reference_row = fitting.active_reference(session)
    reference = fitting.reference_of(reference_row)
    kind, checked = objectives.check_objective(objective, target, reference)
    subject = None
    features: dict[str, float] = {}
    if kind == "similarity":
        subject, features = _similarity_target(session, principal, subject_id)
        checked = subject.code
    objectives.check_settings_mode(settings_mode)
    try:
        if settings_mode == objectives.THESIS:
            settings = BayesOptSettings.thesis()
        else:
            settings = BayesOptSettings(n_initial=n_initial, epsilon=epsilon)
    except BayesOptError as error:
        raise InvalidInput(str(error)) from None
    optimiser = BayesianOptimiser(settings, seed)
    study = RobotStudy(
        name=name,
        mode=study_mode,
        status=StudyStatus.ACTIVE,
        objective=kind,
        target=checked,
        objective_spec=ObjectiveSpec(kind, checked, features).to_dict(),
        settings={
            "bayesopt": settings.to_dict(),
            "phantom_seeds": phantom_seeds,
            "max_iterations": max_iterations,
            "settings_mode": settings_mode,
        },
        state=optimiser.state(),
        seed=seed,
        owner_id=principal.user.id,
        subject_id=subject.id if subject else None,
        reference_model_id=reference_row.id,
    )
    session.add(study)
    session.flush()
    audit.record(session, principal.user, "create", "robot_study", study.id, objective=kind)
    return study


def _visible(principal: Principal, study: RobotStudy) -> bool:
    return principal.role is UserRole.ADMIN or study.owner_id == principal.user.id


def list_studies(
    session: Session,
    principal: Principal,
    *,
    page: int = 1,
    page_size: int = 50,
    after: str | None = None,
) -> Page[RobotStudy]:
    """The caller's studies (every study for admins), newest first; keyset pages `after`."""
    require_robot_access(principal)
    stmt = select(RobotStudy)
    if principal.role is not UserRole.ADMIN:
        stmt = stmt.where(RobotStudy.owner_id == principal.user.id)
    return keyset_page(
        session,
        stmt,
        (RobotStudy.id,),
        page=page,
        page_size=page_size,
        after=after,
        descending=True,
    )


def get_study(
    session: Session, principal: Principal, study_id: int, *, for_update: bool = False
) -> RobotStudy:
    """A study the caller owns (any study for admins); 404 if missing or someone else's.

    ``for_update`` locks the row (PostgreSQL) so concurrent asks and tells of one study run one
    after the other instead of overwriting each other's optimiser state.
    """
    require_robot_access(principal)
    study = session.get(RobotStudy, study_id, with_for_update=for_update)
    if study is None or not _visible(principal, study):
        raise missing("study", study_id)
    return study


def optimiser_of(study: RobotStudy) -> BayesianOptimiser:
    """The study's optimiser, restored from its stored state."""
    return BayesianOptimiser.from_state(study.state)


def reference_of(study: RobotStudy) -> pipeline.ReferenceModel:
    """The reference model the study's objective is computed on."""
    return fitting.reference_of(study.reference_model)


def _save(study: RobotStudy, optimiser: BayesianOptimiser) -> None:
    study.state = optimiser.state()
    study.updated_at = utcnow()
    if optimiser.iteration >= study.settings["max_iterations"]:
        study.status = StudyStatus.COMPLETE


def _require_active(study: RobotStudy) -> None:
    if study.status is StudyStatus.COMPLETE:
        raise Conflict(
            f"study {study.id} is complete after {study.settings['max_iterations']} iterations"
        )


def ask(session: Session, study: RobotStudy) -> Suggestion:
    """The next rho; asking again before a tell returns the same rho (it is stored)."""
    _require_active(study)
    optimiser = optimiser_of(study)
    rho = optimiser.ask()
    chosen_by = optimiser.posterior().chosen_by
    _save(study, optimiser)
    session.flush()
    return Suggestion(study.id, optimiser.iteration + 1, rho, chosen_by)


def _record(
    session: Session,
    study: RobotStudy,
    optimiser: BayesianOptimiser,
    rho: float | None,
    value: float,
    **provenance: Any,
) -> RobotObservation:
    """Tell the optimiser and store the observation with what it was computed from."""
    if rho is None:
        rho = optimiser.state()["pending"]
        if rho is None:
            raise Conflict("no rho is pending: ask for the next rho first, or send the rho you ran")
    try:
        optimiser.tell(rho, value)
    except BayesOptError as error:
        raise InvalidInput(str(error)) from None
    observation = RobotObservation(
        study_id=study.id, iteration=optimiser.iteration, rho=float(rho), value=value, **provenance
    )
    session.add(observation)
    _save(study, optimiser)
    session.flush()
    return observation


def tell(
    session: Session,
    principal: Principal,
    study: RobotStudy,
    *,
    rho: float | None = None,
    value: float | None = None,
    force_profiles: Sequence[Sequence[float]] | None = None,
    unit: str = "normalised",
    reference_force_n: float | None = None,
    sample_rate_hz: float = PHANTOM_SAMPLE_RATE_HZ,
) -> RobotObservation:
    """Record the result of running ``rho`` (default: the pending ask).

    Give either the objective ``value`` or the trial's ``force_profiles`` (shape (n_incisions,
    n_samples), at the reference's rate): newtons with the ``reference_force_n`` that
    normalises them, or already normalised.

    Raises
    ------
    InvalidInput
        rho outside [1, 10], neither or both of value and profiles, unusable profiles.
    Conflict
        The study is complete, or no rho is pending and none was given.
    """
    _require_active(study)
    if (value is None) == (force_profiles is None):
        raise InvalidInput("tell either the objective value or the force profiles, not both")
    optimiser = optimiser_of(study)
    if value is not None:
        if not np.isfinite(value):
            raise InvalidInput(f"the objective value must be a finite number, got {value}")
        observation = _record(session, study, optimiser, rho, float(value), source="value")
    else:
        uploaded = profiles.validate_profiles(force_profiles or [], unit)
        if unit == "newton" and not (reference_force_n and np.isfinite(reference_force_n)):
            raise InvalidInput("profiles in newtons need reference_force_n > 0 to normalise them")
        if reference_force_n is not None and reference_force_n <= 0:
            raise InvalidInput("reference_force_n must be positive")
        scale = float(reference_force_n) if unit == "newton" else 1.0
        reference = reference_of(study)
        coordinates = objectives.profile_coordinates(
            uploaded.profiles, reference, scale, sample_rate_hz
        )
        spec = ObjectiveSpec.from_dict(study.objective_spec)
        observation = _record(
            session,
            study,
            optimiser,
            rho,
            objectives.objective_value(spec, coordinates, reference),
            source="profiles",
            unit=unit,
            reference_force_n=reference_force_n if unit == "newton" else None,
            sample_rate_hz=sample_rate_hz,
            profiles=[uploaded.profiles],
            coordinates=coordinates,
        )
    audit.record(
        session, principal.user, "tell", "robot_study", study.id, iteration=observation.iteration
    )
    return observation


_RUNS: OrderedDict[tuple[str, str, float, int], tuple[np.ndarray, dict[str, float]]] = OrderedDict()
_RUN_CACHE_SIZE = 1024


def study_settings_mode(study: RobotStudy) -> str:
    """The study's settings mode (studies created before modes existed are "forceskill")."""
    return str(study.settings.get("settings_mode", objectives.FORCESKILL))


def simulated_run(
    rho: float,
    phantom_seed: int,
    reference: pipeline.ReferenceModel,
    settings_mode: str = objectives.FORCESKILL,
) -> tuple[np.ndarray, dict[str, float]]:
    """One SIMULATED trial at rho and its coordinates on ``reference``.

    The phantom and the fit are deterministic, so runs are cached per (reference version,
    settings mode, rho, phantom seed): studies on the same grid of rho reuse them.

    Returns
    -------
    trial : ndarray, shape (12, 120)
        Phantom forces in newtons.
    coordinates : dict
    """
    key = (reference.version, settings_mode, float(rho), int(phantom_seed))
    if key not in _RUNS:
        trial = objectives.simulated_trial(rho, phantom_seed, settings_mode)
        coordinates = objectives.profile_coordinates(
            trial, reference, PHANTOM_REFERENCE_FORCE_N, PHANTOM_SAMPLE_RATE_HZ
        )
        _RUNS[key] = (trial, coordinates)
        while len(_RUNS) > _RUN_CACHE_SIZE:
            _RUNS.popitem(last=False)
    _RUNS.move_to_end(key)
    return _RUNS[key]


def simulated_evaluation(
    rho: float,
    spec: ObjectiveSpec,
    reference: pipeline.ReferenceModel,
    phantom_seeds: int,
    settings_mode: str = objectives.FORCESKILL,
) -> tuple[float, list[list[list[float]]], dict[str, float]]:
    """SIMULATED trials at rho (phantom seeds 0 .. phantom_seeds - 1) and their objective.

    Returns
    -------
    value : float
        The objective of the trials' mean coordinates.
    trials : list, shape (phantom_seeds, 12, 120)
        Phantom forces in newtons.
    coordinates : dict
        Mean over the trials of the force-model coordinates.
    """
    runs = [simulated_run(rho, seed, reference, settings_mode) for seed in range(phantom_seeds)]
    coordinates = objectives.mean_coordinates([c for _, c in runs])
    value = objectives.objective_value(spec, coordinates, reference)
    return value, [trial.tolist() for trial, _ in runs], coordinates


@dataclass(frozen=True)
class SimulatedStep:
    """One simulated iteration computed from a snapshot of its study's optimiser state; it is
    stored only if the study still has that state (no tell or other run came in between)."""

    state: dict[str, Any]
    optimiser: BayesianOptimiser
    rho: float
    value: float
    trials: list[list[list[float]]]
    coordinates: dict[str, float]


def plan_simulated(study: RobotStudy) -> SimulatedStep:
    """Ask for the next rho of a simulated study and evaluate it on the phantom; writes nothing,
    so the slow part (simulate, fit, score) runs outside any write transaction."""
    if study.mode is not StudyMode.SIMULATED:
        raise Conflict(f"study {study.id} is a robot study; run it with ask and tell")
    _require_active(study)
    state = copy.deepcopy(study.state)  # the snapshot compared when storing
    optimiser = BayesianOptimiser.from_state(state)
    rho = optimiser.ask()
    value, trials, coordinates = simulated_evaluation(
        rho,
        ObjectiveSpec.from_dict(study.objective_spec),
        reference_of(study),
        int(study.settings["phantom_seeds"]),
        study_settings_mode(study),
    )
    return SimulatedStep(state, optimiser, rho, value, trials, coordinates)


def store_simulated(
    session: Session, principal: Principal, study: RobotStudy, step: SimulatedStep
) -> RobotObservation | None:
    """Store `step` as the study's next observation (marked simulated, with the phantom's
    forces); None, storing nothing, if the study has moved on since `step` was planned."""
    if study.status is StudyStatus.COMPLETE or study.state != step.state:
        return None
    observation = _record(
        session,
        study,
        step.optimiser,
        step.rho,
        step.value,
        source="simulated",
        simulated=True,
        unit="newton",
        reference_force_n=PHANTOM_REFERENCE_FORCE_N,
        sample_rate_hz=PHANTOM_SAMPLE_RATE_HZ,
        profiles=step.trials,
        coordinates=step.coordinates,
    )
    audit.record(session, principal.user, "run", "robot_study", study.id, iterations=1)
    log.info("study %d: simulated iteration %d", study.id, observation.iteration)
    return observation


def history(study: RobotStudy) -> list[Posterior]:
    """GP posterior, acquisition and choice after each observation (thesis Figs. 6.4 / 6.5)."""
    return optimiser_of(study).history()


def offline_study(
    objective: str,
    target: str | None,
    *,
    iterations: int = 6,
    seed: int = 0,
    phantom_seeds: int = 3,
    reference: pipeline.ReferenceModel | None = None,
    settings_mode: str = objectives.FORCESKILL,
) -> dict[str, Any]:
    """A simulated study in memory (nothing stored), for the command line.

    ``settings_mode`` "thesis" uses the thesis' generator and optimiser settings.

    Returns
    -------
    dict
        ``objective``, ``target``, ``simulated`` (True), ``label``, ``best_rho``,
        ``best_value``, ``observations`` (list of ``{"iteration", "rho", "value",
        "chosen_by"}``), ``reference_version`` and the optimiser ``state``.
    """
    _bounded("iterations", iterations, 1, MAX_ITERATIONS)
    _bounded("phantom_seeds", phantom_seeds, 1, MAX_PHANTOM_SEEDS)
    reference = reference or fitting.shipped_reference()
    kind, checked = objectives.check_objective(objective, target, reference)
    if kind == "similarity":
        raise InvalidInput("the similarity objective needs a stored subject; use the REST API")
    spec = ObjectiveSpec(kind, checked, {})
    objectives.check_settings_mode(settings_mode)
    thesis = settings_mode == objectives.THESIS
    optimiser = BayesianOptimiser(BayesOptSettings.thesis() if thesis else BayesOptSettings(), seed)
    observations = []
    for iteration in range(1, iterations + 1):
        chosen_by = optimiser.posterior().chosen_by
        rho = optimiser.ask()
        value, _, _ = simulated_evaluation(rho, spec, reference, phantom_seeds, settings_mode)
        optimiser.tell(rho, value)
        observations.append(
            {"iteration": iteration, "rho": rho, "value": value, "chosen_by": chosen_by}
        )
    best_rho, best_value = optimiser.best
    return {
        "objective": kind,
        "target": checked,
        "settings_mode": settings_mode,
        "simulated": True,
        "label": SIMULATED_LABEL,
        "reference_version": reference.version,
        "best_rho": best_rho,
        "best_value": best_value,
        "observations": observations,
        "state": optimiser.state(),
    }
