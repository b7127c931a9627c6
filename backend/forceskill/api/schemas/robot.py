"""Robot lab schemas: rho studies (ask / tell), DMP demonstrations and rollouts, media."""

from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from pydantic import BaseModel, Field

from forceskill.api.schemas.common import (
    Boolean,
    Integer,
    Number,
    ORMModel,
    ReferenceForce,
    SampleRate,
    StrictInput,
)
from forceskill.robot.bayesopt import Posterior
from forceskill.services.robot import studies
from forceskill.services.robot.objectives import ObjectiveSpec
from forceskill.storage.models_robot import RobotStudy, StudyMode

RolloutKind = Literal["regular", "constrained", "optimised"]
SettingsMode = Literal["forceskill", "thesis"]


class StudyCreate(StrictInput):
    """A new study; ``target`` is a feature (smoothness, amplitude, consistency, energy,
    confidence) or an expert code; the similarity objective takes ``subject_id`` instead."""

    name: str = Field(min_length=1, max_length=120)
    mode: str = Field("simulated", description="simulated (phantom) or robot (ask / tell)")
    objective: str = Field(description="feature, expert or similarity")
    target: str | None = Field(None, max_length=64)
    subject_id: Integer | None = None
    seed: Integer = Field(0, ge=0, le=2**31 - 1)
    n_initial: Integer = Field(3, ge=1, le=10)
    epsilon: Number = Field(0.01, ge=0, le=10)
    phantom_seeds: Integer = Field(3, ge=1, le=studies.MAX_PHANTOM_SEEDS)
    max_iterations: Integer = Field(30, ge=1, le=studies.MAX_ITERATIONS)
    settings_mode: SettingsMode = Field(
        "forceskill",
        description="thesis: start at rho = 1, epsilon = 2 in the objective's units and the "
        "thesis' sawing generator (n_initial and epsilon are ignored); forceskill: the "
        "documented departures",
    )


class StudyRead(BaseModel):
    id: int
    name: str
    mode: StudyMode
    status: str
    simulated: bool
    simulated_label: str | None
    objective: str
    target: str
    objective_label: str
    objective_unit: str
    subject_id: int | None
    seed: int
    settings: dict[str, Any]
    reference_version: str
    owner_id: int | None
    iteration: int
    pending_rho: float | None
    best_rho: float | None
    best_value: float | None
    created_at: datetime
    updated_at: datetime


def study_read(study: RobotStudy) -> StudyRead:
    state = study.state
    observations = state["observations"]
    best = max(observations, key=lambda o: o[1]) if observations else (None, None)
    spec = ObjectiveSpec.from_dict(study.objective_spec)
    simulated = study.mode is StudyMode.SIMULATED
    return StudyRead(
        id=study.id,
        name=study.name,
        mode=study.mode,
        status=study.status.value,
        simulated=simulated,
        simulated_label=studies.SIMULATED_LABEL if simulated else None,
        objective=study.objective,
        target=study.target,
        objective_label=spec.label,
        objective_unit=spec.unit,
        subject_id=study.subject_id,
        seed=study.seed,
        settings=study.settings,
        reference_version=study.reference_model.version,
        owner_id=study.owner_id,
        iteration=int(state["iteration"]),
        pending_rho=state["pending"],
        best_rho=best[0],
        best_value=best[1],
        created_at=study.created_at,
        updated_at=study.updated_at,
    )


class SuggestionRead(BaseModel):
    study_id: int
    iteration: int = Field(description="the number the observation of this rho will get")
    rho: float
    chosen_by: str


class TellCreate(StrictInput):
    """The result of running rho (default: the pending ask): the objective ``value``, or the
    trial's force ``profiles`` (12 incisions, at the reference's 30 Hz, >= 120 samples each)."""

    rho: Number | None = None
    value: Number | None = None
    profiles: list[list[Number]] | None = None
    unit: Literal["newton", "normalised"] = "normalised"
    reference_force_n: ReferenceForce | None = None
    sample_rate_hz: SampleRate = 30.0


class ObservationRead(ORMModel):
    id: int
    study_id: int
    iteration: int
    rho: float
    value: float
    source: str
    simulated: bool
    unit: str | None
    reference_force_n: float | None
    sample_rate_hz: float | None
    coordinates: dict[str, float] | None
    created_at: datetime


class ObservationDetail(ObservationRead):
    profiles: list[list[list[float]]] | None = Field(
        description="the trial(s) the value was computed from: (trials, incisions, samples)"
    )


class RunCreate(StrictInput):
    iterations: Integer = Field(6, ge=1, le=studies.MAX_ITERATIONS)


class RunRead(BaseModel):
    study: StudyRead
    observations: list[ObservationRead]


class PosteriorRead(BaseModel):
    """One iteration of the optimiser (thesis Figs. 6.4 / 6.5); arrays over the rho grid."""

    iteration: int
    grid: list[float]
    mean: list[float]
    lower: list[float]
    upper: list[float]
    acquisition: list[float]
    rhos: list[float]
    values: list[float]
    next_rho: float
    chosen_by: str
    best_rho: float | None
    best_value: float | None


def posterior_read(posterior: Posterior) -> PosteriorRead:
    finite = posterior.iteration > 0
    return PosteriorRead(
        iteration=posterior.iteration,
        grid=posterior.grid.tolist(),
        mean=posterior.mean.tolist(),
        lower=posterior.lower.tolist(),
        upper=posterior.upper.tolist(),
        acquisition=posterior.acquisition.tolist(),
        rhos=posterior.rhos.tolist(),
        values=posterior.values.tolist(),
        next_rho=posterior.next_rho,
        chosen_by=posterior.chosen_by,
        best_rho=posterior.best_rho if finite else None,
        best_value=posterior.best_value if finite else None,
    )


class HistoryRead(BaseModel):
    study_id: int
    objective_label: str
    objective_unit: str
    simulated: bool
    iterations: list[PosteriorRead]
    observations: list[ObservationRead]


class StudyFiguresRead(BaseModel):
    study_id: int
    iteration: int
    posterior: dict[str, Any]
    features: dict[str, Any] | None = Field(
        description="features against rho (Fig. 6.6), when observations carry coordinates"
    )


class ExpertSweepCreate(StrictInput):
    iterations: Integer = Field(6, ge=1, le=20)
    seed: Integer = Field(0, ge=0, le=2**31 - 1)
    phantom_seeds: Integer = Field(3, ge=1, le=5)


class ExpertOptimumRead(BaseModel):
    expert: str
    study_id: int
    best_rho: float
    best_value: float


class ExpertSweepRead(BaseModel):
    simulated: bool = True
    simulated_label: str
    items: list[ExpertOptimumRead]


class FigureRead(BaseModel):
    simulated: bool
    figure: dict[str, Any]


class DemonstrationCreate(StrictInput):
    """A pose trajectory: t (s, increasing), positions (m), scalar-last unit quaternions."""

    name: str = Field(min_length=1, max_length=120)
    t: list[Number]
    positions: list[list[Number]]
    quaternions: list[list[Number]]


class DemonstrationRead(ORMModel):
    id: int
    name: str
    source: str
    owner_id: int | None
    n_samples: int
    duration_s: float
    created_at: datetime


class DemonstrationDetail(DemonstrationRead):
    t: list[float]
    positions: list[list[float]]
    quaternions: list[list[float]]


class RolloutCreate(StrictInput):
    kinds: list[RolloutKind] = Field(
        default_factory=lambda: ["regular", "constrained", "optimised"], min_length=1
    )
    start: list[Number] | None = Field(None, description="new start position (x, y, z) in m")
    goal: list[Number] | None = Field(None, description="new goal position (x, y, z) in m")
    tau: Number | None = Field(None, ge=0.001, le=100, description="seconds")
    dt: Number | None = Field(None, ge=1e-5, le=0.1, description="seconds")
    figures: Boolean = True
    trajectories: Boolean = True


class RolloutSummary(BaseModel):
    kind: RolloutKind
    samples: int
    duration_s: float
    position_rmse_m: float
    max_residual_m_per_s: float
    rollout_seconds: float


class RolloutTrajectory(BaseModel):
    kind: RolloutKind
    t: list[float]
    positions: list[list[float]]
    quaternions: list[list[float]]
    residual: list[float]


class RolloutRead(BaseModel):
    demonstration_id: int
    demonstration_max_residual_m_per_s: float
    summaries: list[RolloutSummary]
    trajectories: list[RolloutTrajectory] | None
    figures: dict[str, dict[str, Any]] | None


class MediumCreate(StrictInput):
    seed: Integer = Field(0, ge=0, le=2**31 - 1)
    n_boundaries: Integer = Field(200, ge=20, le=1000)
    n_training_traces: Integer = Field(111, ge=20, le=300)


class MediumRead(BaseModel):
    simulated: bool = True
    simulated_label: str
    seed: int
    n_boundaries: int
    open_loop_successes: int
    closed_loop_successes: int
    open_loop_rate: float
    closed_loop_rate: float
    open_loop_ci: list[float]
    closed_loop_ci: list[float]
    only_closed_succeeded: int
    only_open_succeeded: int
    paired_p_value: float
    n_training_traces: int
    training_stuck_fraction: float
    classifier_C: float
    validation_confusion: list[list[float]]
    figure: dict[str, Any]


class PhantomFeatureRead(BaseModel):
    """Pearson r (and two-sided p) of rho against one feature, beside the thesis' r."""

    r: float
    p: float
    r_interval: list[float] = Field(
        description="percentile interval of r over resamples of the phantom seeds (at the "
        "mode's interval_level); empty with one seed"
    )
    thesis_r: float | None = Field(description="None: the thesis found no significant r")


class PhantomExpertRead(BaseModel):
    """One expert's 1-NN predicted score over the rho grid and where it is best."""

    scores: list[float]
    best_score: float
    optimum_rho: float
    plateau: list[list[float]]
    score_at_lowest_rho: float


class PhantomModeRead(BaseModel):
    settings_mode: SettingsMode
    rhos: list[float]
    phantom_seeds: list[int]
    trials: int
    features: dict[str, PhantomFeatureRead]
    experts: dict[str, PhantomExpertRead]
    checks: dict[str, bool]
    check_support: dict[str, float] = Field(
        description="share of resamples of the phantom seeds in which each check holds"
    )
    interval_level: float


class PhantomReportCreate(StrictInput):
    """Which settings modes the phantom report compares with the thesis."""

    settings: Literal["both", "forceskill", "thesis"] = "both"


class PhantomReportRead(BaseModel):
    """The SIMULATED phantom's chapter 6 relationships beside the thesis' published values."""

    simulated: bool
    label: str
    reference_version: str
    phantom_parameters: dict[str, Any]
    thesis: dict[str, Any]
    modes: dict[str, PhantomModeRead]
