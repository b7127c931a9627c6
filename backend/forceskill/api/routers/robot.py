"""The Robot lab over REST: rho studies (ask / tell, simulated runs, history, figures), DMP
demonstrations and rollouts, and the simulated medium-classifier experiment. Instructors and
admins with the 'robot' scope only."""

from __future__ import annotations

from typing import Annotated, Any

import numpy as np
from fastapi import APIRouter, Path, Query, Request
from fastapi.responses import JSONResponse
from sqlalchemy.orm import Session

from forceskill.api.deps import (
    CurrentPrincipal,
    DbSession,
    require_scope,
)
from forceskill.api.job_results import result_reader
from forceskill.api.paging import PageParams, page_response
from forceskill.api.routers.jobs import accepted
from forceskill.api.schemas.common import Page, PlainText
from forceskill.api.schemas.jobs import JobRead
from forceskill.api.schemas.robot import (
    DemonstrationCreate,
    DemonstrationDetail,
    DemonstrationRead,
    ExpertOptimumRead,
    ExpertSweepCreate,
    ExpertSweepRead,
    FigureRead,
    HistoryRead,
    MediumCreate,
    MediumRead,
    ObservationDetail,
    ObservationRead,
    PhantomReportCreate,
    PhantomReportRead,
    RolloutCreate,
    RolloutRead,
    RolloutSummary,
    RolloutTrajectory,
    RunCreate,
    RunRead,
    StudyCreate,
    StudyFiguresRead,
    StudyRead,
    SuggestionRead,
    TellCreate,
    posterior_read,
    study_read,
)
from forceskill.api.uploads import json_or_csv_body, read_json_or_csv
from forceskill.services.accounts.access import Principal
from forceskill.services.errors import InvalidInput, NotFound
from forceskill.services.jobs import robot_jobs
from forceskill.services.robot import lab, objectives, studies
from forceskill.services.robot.objectives import ObjectiveSpec
from forceskill.storage.models_robot import StudyMode
from forceskill.views import robot as figures

router = APIRouter(prefix="/robot", tags=["robot"])
DEFAULT_RHOS = (1.0, 5.5, 10.0)
RowId = Annotated[int, Path(ge=1, le=2**63 - 1, description="database id")]
IterationNumber = Annotated[int, Path(ge=1, le=studies.MAX_ITERATIONS)]

DEMONSTRATION_BODY = json_or_csv_body(DemonstrationCreate, "t,x,y,z,qx,qy,qz,qw")


@router.get("/studies", response_model=Page[StudyRead], dependencies=[require_scope("robot")])
def list_studies(
    principal: CurrentPrincipal,
    session: DbSession,
    paging: PageParams,
) -> Page[StudyRead]:
    """The caller's studies, newest first; follow ``next_after`` or number the pages."""
    result = studies.list_studies(
        session, principal, page=paging.page, page_size=paging.page_size, after=paging.after
    )
    return page_response(result, study_read)


@router.post(
    "/studies", response_model=StudyRead, status_code=201, dependencies=[require_scope("robot")]
)
def create_study(body: StudyCreate, principal: CurrentPrincipal, session: DbSession) -> StudyRead:
    """A new rho study on the active reference (thesis 6.3.3)."""
    return study_read(studies.create_study(session, principal, **body.model_dump()))


@router.post(
    "/studies/expert-sweep",
    response_model=JobRead,
    status_code=202,
    dependencies=[require_scope("robot")],
)
def expert_sweep(
    body: ExpertSweepCreate, principal: CurrentPrincipal, session: DbSession
) -> JSONResponse:
    """A job running one SIMULATED study per expert's predicted 1-NN score to the end; its
    result (ExpertSweepRead) is the optimal rho per expert (thesis 6.3.2, Fig. 6.5)."""
    return accepted(robot_jobs.submit_expert_sweep(session, principal, **body.model_dump()))


@router.get("/studies/{study_id}", response_model=StudyRead, dependencies=[require_scope("robot")])
def read_study(study_id: RowId, principal: CurrentPrincipal, session: DbSession) -> StudyRead:
    return study_read(studies.get_study(session, principal, study_id))


@router.post(
    "/studies/{study_id}/ask", response_model=SuggestionRead, dependencies=[require_scope("robot")]
)
def ask(study_id: RowId, principal: CurrentPrincipal, session: DbSession) -> SuggestionRead:
    """The next rho to run; the same rho until a result is told."""
    study = studies.get_study(session, principal, study_id, for_update=True)
    return SuggestionRead(**vars(studies.ask(session, study)))


@router.post(
    "/studies/{study_id}/tell",
    response_model=ObservationRead,
    status_code=201,
    dependencies=[require_scope("robot")],
)
def tell(
    study_id: RowId, body: TellCreate, principal: CurrentPrincipal, session: DbSession
) -> ObservationRead:
    """Record the objective value or the force profiles of the trial run at rho."""
    study = studies.get_study(session, principal, study_id, for_update=True)
    observation = studies.tell(
        session,
        principal,
        study,
        rho=body.rho,
        value=body.value,
        force_profiles=body.profiles,
        unit=body.unit,
        reference_force_n=body.reference_force_n,
        sample_rate_hz=body.sample_rate_hz,
    )
    return ObservationRead.model_validate(observation)


@router.post(
    "/studies/{study_id}/run",
    response_model=JobRead,
    status_code=202,
    dependencies=[require_scope("robot")],
)
def run_simulated(
    study_id: RowId, body: RunCreate, principal: CurrentPrincipal, session: DbSession
) -> JSONResponse:
    """A job running a SIMULATED study against the phantom for some iterations; its result
    (RunRead) is the study with the new observations."""
    study = studies.get_study(session, principal, study_id)
    return accepted(robot_jobs.submit_study_run(session, principal, study, body.iterations))


@router.get(
    "/studies/{study_id}/history", response_model=HistoryRead, dependencies=[require_scope("robot")]
)
def history(study_id: RowId, principal: CurrentPrincipal, session: DbSession) -> HistoryRead:
    """GP posterior, EI and choice after every observation (thesis Figs. 6.4 / 6.5)."""
    study = studies.get_study(session, principal, study_id)
    spec = ObjectiveSpec.from_dict(study.objective_spec)
    return HistoryRead(
        study_id=study.id,
        objective_label=spec.label,
        objective_unit=spec.unit,
        simulated=study.mode is StudyMode.SIMULATED,
        iterations=[posterior_read(p) for p in studies.history(study)],
        observations=[ObservationRead.model_validate(o) for o in study.observations],
    )


@router.get(
    "/studies/{study_id}/figures",
    response_model=StudyFiguresRead,
    dependencies=[require_scope("robot")],
)
def study_figures(
    study_id: RowId,
    principal: CurrentPrincipal,
    session: DbSession,
    iteration: int | None = Query(None, ge=0, le=studies.MAX_ITERATIONS),
) -> StudyFiguresRead:
    """The GP figure after ``iteration`` observations (default all) and features against rho."""
    study = studies.get_study(session, principal, study_id)
    optimiser = studies.optimiser_of(study)
    count = optimiser.iteration if iteration is None else iteration
    if count > optimiser.iteration:
        raise InvalidInput(f"the study has {optimiser.iteration} observations, not {count}")
    snapshots = studies.history(study)
    posterior = snapshots[count - 1] if count else optimiser.posterior()
    spec = ObjectiveSpec.from_dict(study.objective_spec)
    simulated = study.mode is StudyMode.SIMULATED
    with_coordinates = [o for o in study.observations[:count] if o.coordinates]
    return StudyFiguresRead(
        study_id=study.id,
        iteration=count,
        posterior=figures.posterior_figure(posterior, spec.label, spec.unit, simulated=simulated),
        features=figures.rho_features_figure(
            [o.rho for o in with_coordinates],
            [o.coordinates for o in with_coordinates],
            simulated=simulated,
        )
        if with_coordinates
        else None,
    )


@router.get(
    "/studies/{study_id}/observations/{iteration}",
    response_model=ObservationDetail,
    dependencies=[require_scope("robot")],
)
def read_observation(
    study_id: RowId, iteration: IterationNumber, principal: CurrentPrincipal, session: DbSession
) -> ObservationDetail:
    """One observation with the force profiles it was computed from."""
    study = studies.get_study(session, principal, study_id)
    match = next((o for o in study.observations if o.iteration == iteration), None)
    if match is None:
        raise NotFound(f"study {study_id} has no observation {iteration}")
    return ObservationDetail.model_validate(match)


@router.get(
    "/sawing/trajectories", response_model=FigureRead, dependencies=[require_scope("robot")]
)
def sawing_trajectories(
    principal: CurrentPrincipal,
    rho: Annotated[list[float] | None, Query(max_length=8)] = None,
    seed: int = Query(0, ge=0, le=2**31 - 1),
) -> FigureRead:
    """SIMULATED excision trajectories generated for several rho (thesis 6.1-6.4)."""
    studies.require_robot_access(principal)
    try:
        generated = objectives.simulated_trajectories(rho or DEFAULT_RHOS, seed)
    except ValueError as error:
        raise InvalidInput(str(error)) from None
    return FigureRead(simulated=True, figure=figures.sawing_trajectories_figure(generated))


async def _read_demonstration(request: Request, name: str | None) -> tuple[str, lab.PoseTrajectory]:
    body = await read_json_or_csv(request, DemonstrationCreate)
    if isinstance(body, str):
        return name or "Uploaded demonstration", lab.parse_demonstration_csv(body)
    return body.name, lab.trajectory_from_json(body.t, body.positions, body.quaternions)


@router.post(
    "/demonstrations",
    response_model=DemonstrationRead,
    status_code=201,
    openapi_extra=DEMONSTRATION_BODY,
    dependencies=[require_scope("robot")],
)
async def upload_demonstration(
    request: Request,
    principal: CurrentPrincipal,
    session: DbSession,
    name: Annotated[PlainText | None, Query(min_length=1, max_length=120)] = None,
) -> DemonstrationRead:
    """Store a demonstration: JSON (DemonstrationCreate) or CSV t,x,y,z,qx,qy,qz,qw (``name``
    as a query parameter)."""
    studies.require_robot_access(principal)
    label, trajectory = await _read_demonstration(request, name)
    row = lab.create_demonstration(session, principal, label, trajectory)
    return DemonstrationRead.model_validate(row)


@router.post(
    "/demonstrations/example",
    response_model=DemonstrationRead,
    status_code=201,
    dependencies=[require_scope("robot")],
)
def create_example(principal: CurrentPrincipal, session: DbSession) -> DemonstrationRead:
    """Store the numerical example's demonstration (thesis 4.4.1)."""
    return DemonstrationRead.model_validate(lab.create_numerical_example(session, principal))


@router.get(
    "/demonstrations", response_model=Page[DemonstrationRead], dependencies=[require_scope("robot")]
)
def list_demonstrations(
    principal: CurrentPrincipal,
    session: DbSession,
    paging: PageParams,
) -> Page[DemonstrationRead]:
    """The caller's demonstrations, newest first; follow ``next_after`` or number the pages."""
    result = lab.list_demonstrations(
        session, principal, page=paging.page, page_size=paging.page_size, after=paging.after
    )
    return page_response(result, DemonstrationRead.model_validate)


@router.get(
    "/demonstrations/{demonstration_id}",
    response_model=DemonstrationDetail,
    dependencies=[require_scope("robot")],
)
def read_demonstration(
    demonstration_id: RowId, principal: CurrentPrincipal, session: DbSession
) -> DemonstrationDetail:
    row = lab.get_demonstration(session, principal, demonstration_id)
    return DemonstrationDetail(**DemonstrationRead.model_validate(row).model_dump(), **row.samples)


@router.post(
    "/demonstrations/{demonstration_id}/rollouts",
    response_model=JobRead,
    status_code=202,
    dependencies=[require_scope("robot")],
)
def rollouts(
    demonstration_id: RowId, body: RolloutCreate, principal: CurrentPrincipal, session: DbSession
) -> JSONResponse:
    """A job fitting the DMP and rolling it out regular / constrained / optimised (thesis 4.3,
    4.4.1), like the other simulations; its result (RolloutRead) has the summaries, the
    trajectories and the figures. Settings are checked at once (422, no job)."""
    return accepted(
        robot_jobs.submit_rollouts(session, principal, demonstration_id, body.model_dump())
    )


@router.post(
    "/medium/experiments",
    response_model=JobRead,
    status_code=202,
    dependencies=[require_scope("robot")],
)
def medium_experiment(
    body: MediumCreate, principal: CurrentPrincipal, session: DbSession
) -> JSONResponse:
    """A job running the SIMULATED two-medium cut (chapter 3); its result (MediumRead) is the
    open- against closed-loop success with CIs."""
    return accepted(robot_jobs.submit_medium_experiment(session, principal, **body.model_dump()))


@router.post(
    "/phantom-report",
    response_model=JobRead,
    status_code=202,
    dependencies=[require_scope("robot")],
)
def phantom_report_job(
    body: PhantomReportCreate, principal: CurrentPrincipal, session: DbSession
) -> JSONResponse:
    """A job comparing the SIMULATED phantom's rho -> feature r and expert optima with the
    thesis' (6.4), 7 rhos x 3 phantom seeds per mode; its result is a PhantomReportRead. One
    job per reference, phantom and settings: asking again returns it (with its result)."""
    return accepted(robot_jobs.submit_phantom_report(session, principal, body.settings))


@result_reader(robot_jobs.STUDY_RUN)
def run_result(session: Session, principal: Principal, result: dict[str, Any]) -> RunRead:
    """A study run's result: the study and the observations the run added."""
    study = studies.get_study(session, principal, int(result["study_id"]))
    added = set(result["observation_ids"])
    return RunRead(
        study=study_read(study),
        observations=[
            ObservationRead.model_validate(o) for o in study.observations if o.id in added
        ],
    )


@result_reader(robot_jobs.EXPERT_SWEEP)
def sweep_result(
    _session: Session, _principal: Principal, result: dict[str, Any]
) -> ExpertSweepRead:
    """The expert sweep's optimal rho per expert (thesis 6.3.2, Fig. 6.5)."""
    return ExpertSweepRead(
        simulated_label=studies.SIMULATED_LABEL,
        items=[ExpertOptimumRead(**item) for item in result["items"]],
    )


@result_reader(robot_jobs.PHANTOM_REPORT)
def phantom_report_result(
    _session: Session, _principal: Principal, result: dict[str, Any]
) -> PhantomReportRead:
    """The phantom report a job computed."""
    return PhantomReportRead(**result)


@result_reader(robot_jobs.DMP_ROLLOUTS)
def rollouts_result(
    _session: Session, _principal: Principal, result: dict[str, Any]
) -> RolloutRead:
    """The rollouts a job computed, with their figures drawn from its stored paths."""
    stored = [("demonstration", result["demonstration"])] + [
        (r["summary"]["kind"], r) for r in result["rollouts"]
    ]
    arrays = [
        (kind, np.asarray(p["t"]), np.asarray(p["positions"]), lab.rotations_of(p["quaternions"]),
         np.asarray(p["residual"]))
        for kind, p in stored
    ]  # fmt: skip
    return RolloutRead(
        demonstration_id=int(result["demonstration_id"]),
        demonstration_max_residual_m_per_s=float(np.abs(arrays[0][4]).max()),
        summaries=[RolloutSummary(**r["summary"]) for r in result["rollouts"]],
        trajectories=[
            RolloutTrajectory(
                kind=r["summary"]["kind"],
                t=r["t"],
                positions=r["positions"],
                quaternions=r["quaternions"],
                residual=r["residual"],
            )
            for r in result["rollouts"]
        ]
        if result["trajectories"]
        else None,
        figures={
            "path_3d": figures.dmp_3d_figure([(k, t, p, rot) for k, t, p, rot, _ in arrays]),
            "traces": figures.dmp_traces_figure([(k, t, p, rot) for k, t, p, rot, _ in arrays]),
            "residual": figures.residual_figure([(k, t, res) for k, t, _, _, res in arrays]),
        }
        if result["figures"]
        else None,
    )


@result_reader(robot_jobs.MEDIUM)
def medium_result(_session: Session, _principal: Principal, stored: dict[str, Any]) -> MediumRead:
    """The SIMULATED two-medium cut: open- against closed-loop success with CIs and figure."""
    result = robot_jobs.medium_result(stored)
    return MediumRead(
        simulated_label=lab.MEDIUM_LABEL,
        seed=int(stored["seed"]),
        n_boundaries=result.n_boundaries,
        open_loop_successes=result.open_loop_successes,
        closed_loop_successes=result.closed_loop_successes,
        open_loop_rate=result.open_loop_rate,
        closed_loop_rate=result.closed_loop_rate,
        open_loop_ci=list(result.open_loop_ci),
        closed_loop_ci=list(result.closed_loop_ci),
        only_closed_succeeded=result.only_closed_succeeded,
        only_open_succeeded=result.only_open_succeeded,
        paired_p_value=result.paired_p_value,
        n_training_traces=result.n_training_traces,
        training_stuck_fraction=result.training_stuck_fraction,
        classifier_C=result.classifier_C,
        validation_confusion=result.validation_confusion.tolist(),
        figure=figures.medium_figure(result),
    )
