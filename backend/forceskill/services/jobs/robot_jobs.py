"""Robot lab jobs: simulated study runs, the expert sweep, DMP rollouts and the two-medium
experiment.

Each simulated iteration is computed in a read transaction and stored in a short write
transaction of its own (the study row locked), so no simulation runs while the write lock is
held, and progress is reported between iterations.
Results are plain data (ids, numbers); the robot router shows them as its REST resources.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from typing import Any

import numpy as np
from sqlalchemy.orm import Session, sessionmaker

from forceskill.robot.medium import MediumExperimentResult
from forceskill.services.accounts.access import Principal
from forceskill.services.assessment import fitting
from forceskill.services.errors import Conflict
from forceskill.services.jobs.principals import principal_from, principal_params
from forceskill.services.jobs.registry import Progress, job_handler
from forceskill.services.jobs.submit import submit_job
from forceskill.services.robot import lab, objectives, phantom_report, studies
from forceskill.storage.engine import read_transaction, transaction
from forceskill.storage.models_jobs import Job
from forceskill.storage.models_robot import RobotStudy, StudyMode, StudyStatus

STUDY_RUN = "robot.study-run"
EXPERT_SWEEP = "robot.expert-sweep"
MEDIUM = "robot.medium"
PHANTOM_REPORT = "robot.phantom-report"
DMP_ROLLOUTS = "robot.dmp-rollouts"
MAX_OVERTAKEN = 5  # times in a row an ask or tell may overtake an iteration before the run stops


def submit_study_run(
    session: Session, principal: Principal, study: RobotStudy, iterations: int
) -> Job:
    """The job running `iterations` more simulated iterations of `study` (refused at once if
    the study cannot run); asking again before it ran returns the same job."""
    if study.mode is not StudyMode.SIMULATED:
        raise Conflict(f"study {study.id} is a robot study; run it with ask and tell")
    if study.status is StudyStatus.COMPLETE:
        raise Conflict(f"study {study.id} is complete")
    done = len(study.state["observations"])
    return submit_job(
        session,
        kind=STUDY_RUN,
        key=f"robot:study:{study.id}:after:{done}:run:{iterations}",
        params={
            "study_id": study.id,
            "iterations": iterations,
            "principal": principal_params(principal),
        },
        principal=principal,
        retry=True,
    )


def submit_expert_sweep(
    session: Session, principal: Principal, *, iterations: int, seed: int, phantom_seeds: int
) -> Job:
    """The job of one simulated study per expert (the same sweep asked twice is one job)."""
    studies.require_robot_access(principal)
    reference = fitting.active_reference(session)
    return submit_job(
        session,
        kind=EXPERT_SWEEP,
        key=f"robot:sweep:user:{principal.user.id}:ref:{reference.id}:"
        f"it:{iterations}:seed:{seed}:phantoms:{phantom_seeds}",
        params={
            "iterations": iterations,
            "seed": seed,
            "phantom_seeds": phantom_seeds,
            "principal": principal_params(principal),
        },
        principal=principal,
        retry=True,
    )


def submit_medium_experiment(session: Session, principal: Principal, **settings: int) -> Job:
    """The job of the SIMULATED two-medium experiment (deterministic in its settings)."""
    studies.require_robot_access(principal)
    named = ":".join(f"{k}={v}" for k, v in sorted(settings.items()))
    return submit_job(
        session,
        kind=MEDIUM,
        key=f"robot:medium:user:{principal.user.id}:{named}",
        params=dict(settings),
        principal=principal,
        retry=True,
    )


def submit_rollouts(
    session: Session, principal: Principal, demonstration_id: int, settings: dict[str, Any]
) -> Job:
    """The job fitting the DMP to a demonstration and rolling it out (``settings``: kinds,
    start, goal, tau, dt, figures, trajectories as the route takes them), checked now so a bad
    setting is refused at once; the same rollouts asked again before they ran are one job."""
    row = lab.get_demonstration(session, principal, demonstration_id)
    lab.plan_rollouts(row, settings["kinds"], start=settings["start"], goal=settings["goal"],
                      tau=settings["tau"], dt=settings["dt"])  # fmt: skip
    digest = hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:16]
    return submit_job(
        session,
        kind=DMP_ROLLOUTS,
        key=f"robot:rollouts:user:{principal.user.id}:demo:{row.id}:{digest}",
        params={
            "demonstration_id": row.id,
            "settings": settings,
            "principal": principal_params(principal),
        },
        principal=principal,
        retry=True,
    )


def submit_phantom_report(session: Session, principal: Principal, settings: str) -> Job:
    """The job computing the phantom report (small size) on the report's reference: one job
    per reference, phantom, report format and settings, so its stored result serves every later
    request of the same code."""
    reference = phantom_report.report_reference(session, principal)
    return submit_job(
        session,
        kind=PHANTOM_REPORT,
        key=f"robot:phantom-report:ref:{reference.version}:"
        f"phantom:{phantom_report.parameters_digest()}:format:{phantom_report.REPORT_FORMAT}:"
        f"settings:{settings}:size:small",
        params={
            "settings": settings,
            "reference_version": reference.version,
            "principal": principal_params(principal),
        },
        principal=principal,
        retry=True,
    )


def _run_iterations(
    factory: sessionmaker[Session],
    principal_data: dict[str, Any],
    study_id: int,
    iterations: int,
    progress: Progress,
) -> list[int]:
    """Run up to `iterations` simulated iterations; the new observation ids.

    Each iteration is planned and evaluated in a read transaction and stored in a short write
    transaction of its own; one that a concurrent ask or tell overtook is planned again.
    """
    observation_ids: list[int] = []
    number = overtaken = 0
    while number < iterations:
        if overtaken > MAX_OVERTAKEN:
            raise Conflict(f"study {study_id} kept changing while this run computed; run it again")
        with read_transaction(factory) as session:
            principal = principal_from(session, principal_data)
            study = studies.get_study(session, principal, study_id)
            if study.status is StudyStatus.COMPLETE:
                break
            step = studies.plan_simulated(study)
        with transaction(factory) as session:
            principal = principal_from(session, principal_data)
            study = studies.get_study(session, principal, study_id, for_update=True)
            stored = studies.store_simulated(session, principal, study, step)
            if stored is None:
                overtaken += 1
                continue
            session.flush()
            observation_ids.append(stored.id)
        number, overtaken = number + 1, 0
        progress(number / iterations, f"iteration {number} of {iterations}")
    return observation_ids


def _part_of(progress: Progress, index: int, parts: int, label: str) -> Progress:
    """The progress of part `index` of `parts` equal parts of a job, reported as the job's."""

    def part(fraction: float, message: str) -> None:
        progress((index + fraction) / parts, f"{label}: {message}")

    return part


@job_handler(STUDY_RUN)
def run_study(
    factory: sessionmaker[Session], params: dict[str, Any], progress: Progress
) -> dict[str, Any]:
    """Run a simulated study for some iterations; the study with its new observations."""
    study_id = int(params["study_id"])
    new_ids = _run_iterations(
        factory, params["principal"], study_id, int(params["iterations"]), progress
    )
    return {"study_id": study_id, "observation_ids": sorted(new_ids)}


@job_handler(EXPERT_SWEEP)
def sweep_experts(
    factory: sessionmaker[Session], params: dict[str, Any], progress: Progress
) -> dict[str, Any]:
    """One SIMULATED study per expert's predicted 1-NN score, each run to the end (6.3.2)."""
    iterations, seed = int(params["iterations"]), int(params["seed"])
    with transaction(factory) as session:
        experts = objectives.expert_codes(fitting.reference_of(fitting.active_reference(session)))
    items = []
    for number, expert in enumerate(experts):
        with transaction(factory) as session:
            principal = principal_from(session, params["principal"])
            study_id = studies.create_study(
                session,
                principal,
                name=f"Expert {expert} score (simulated sweep, seed {seed})",
                mode=StudyMode.SIMULATED.value,
                objective="expert",
                target=expert,
                seed=seed,
                phantom_seeds=int(params["phantom_seeds"]),
                max_iterations=iterations,
            ).id

        part = _part_of(progress, number, len(experts), f"expert {expert}")
        _run_iterations(factory, params["principal"], study_id, iterations, part)
        with transaction(factory) as session:
            principal = principal_from(session, params["principal"])
            best_rho, best_value = studies.optimiser_of(
                studies.get_study(session, principal, study_id)
            ).best
        items.append(
            {"expert": expert, "study_id": study_id, "best_rho": best_rho, "best_value": best_value}
        )
    return {"items": items}


@job_handler(PHANTOM_REPORT)
def compute_phantom_report(
    factory: sessionmaker[Session], params: dict[str, Any], progress: Progress
) -> dict[str, Any]:
    """The SIMULATED phantom's rho -> feature r and expert optima beside the thesis' (6.4)."""
    with read_transaction(factory) as session:
        reference = phantom_report.report_reference(
            session, principal_from(session, params["principal"])
        )
    if reference.version != params["reference_version"]:
        raise Conflict("the active reference changed after this report was asked for; ask again")
    modes = objectives.modes_of(str(params["settings"]))
    return phantom_report.phantom_report(reference, settings_modes=modes, progress=progress)


@job_handler(DMP_ROLLOUTS)
def dmp_rollouts(
    factory: sessionmaker[Session], params: dict[str, Any], progress: Progress
) -> dict[str, Any]:
    """The DMP fitted to a demonstration and rolled out (thesis 4.3, 4.4.1): per path its
    samples and constraint residual, per rollout its summary. Computed in a read transaction
    (it stores nothing but the job's result)."""
    settings = params["settings"]
    progress(0.05, "fitting the DMP and integrating the rollouts")
    with read_transaction(factory) as session:
        principal = principal_from(session, params["principal"])
        row = lab.get_demonstration(session, principal, int(params["demonstration_id"]))
        experiment = lab.run_rollouts(row, settings["kinds"], start=settings["start"],
                                      goal=settings["goal"], tau=settings["tau"],
                                      dt=settings["dt"])  # fmt: skip
    demo = experiment.demonstration
    return {
        "demonstration_id": int(params["demonstration_id"]),
        "demonstration": _path(
            demo.t - demo.t[0], demo.positions, demo.rotations, experiment.demonstration_residual
        ),
        "figures": bool(settings.get("figures", True)),
        "trajectories": bool(settings.get("trajectories", True)),
        "rollouts": [
            _path(r.t, r.positions, r.rotations, r.residual) | {"summary": r.summary()}
            for r in experiment.rollouts
        ],
    }


def _path(t: Any, positions: Any, rotations: Any, residual: Any) -> dict[str, Any]:
    """A path as plain lists: times, positions, scalar-last quaternions, residual."""
    return {
        "t": _plain(t),
        "positions": _plain(positions),
        "quaternions": _plain(lab.quaternions_of(rotations)),
        "residual": _plain(residual),
    }


@job_handler(MEDIUM)
def medium_experiment(
    _factory: sessionmaker[Session], params: dict[str, Any], progress: Progress
) -> dict[str, Any]:
    """The SIMULATED two-medium cut (chapter 3): open- against closed-loop success with CIs."""
    progress(0.05, "simulating the two-medium cuts")
    seed = int(params["seed"])
    result = lab.medium_experiment(
        seed, int(params["n_boundaries"]), int(params["n_training_traces"])
    )
    fields = {name: _plain(value) for name, value in dataclasses.asdict(result).items()}
    return fields | {"seed": seed}


def _plain(value: Any) -> Any:
    """JSON-able: numpy scalars and arrays become Python numbers and lists."""
    if isinstance(value, np.ndarray | tuple | list):
        return [_plain(v) for v in value]
    return value.item() if isinstance(value, np.generic) else value


def medium_result(stored: dict[str, Any]) -> MediumExperimentResult:
    """The experiment's result object again from a medium job's stored result."""
    fields = {f.name: stored[f.name] for f in dataclasses.fields(MediumExperimentResult)}
    return MediumExperimentResult(
        **fields
        | {
            "open_loop_ci": tuple(stored["open_loop_ci"]),
            "closed_loop_ci": tuple(stored["closed_loop_ci"]),
            "validation_confusion": np.array(stored["validation_confusion"]),
        }
    )
