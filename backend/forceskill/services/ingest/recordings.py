"""Recording trials and their sessions, as a station finds them again: resume, stop, discard.

A browser closed mid-trial leaves the trial ``recording`` and maybe its session running. These
use cases let the Live page, the Trials list and the trial report find such trials (the ones
the caller may see, each with its running session and who started it) and discard one with
what it recorded, after its sessions are stopped; resuming is watching the trial's running
session again, or a new session on the trial once it stopped.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import Select, exists, func, select
from sqlalchemy.orm import Session

from forceskill.services.accounts import audit
from forceskill.services.accounts.access import Principal, missing, subject_visibility
from forceskill.services.catalog import trials as catalog
from forceskill.services.errors import Conflict
from forceskill.services.ingest.registry import IngestRegistry
from forceskill.services.ingest.streams import ensure_can_ingest
from forceskill.storage.base import utcnow
from forceskill.storage.engine import read_transaction, transaction
from forceskill.storage.models import Incision, Subject, Trial, TrialStatus
from forceskill.storage.models_ingest import IngestSource, IngestState, IngestStream

MAX_RECORDINGS = 50
"""Most recording trials listed (the newest); a station has one or two."""


@dataclass(frozen=True)
class Recording:
    """A recording trial with sessions, as of now."""

    trial_id: int
    trial_label: str
    subject_code: str
    incisions: int
    incisions_per_trial: int
    session_id: int
    """The running session, else the newest one."""
    source: IngestSource
    state: IngestState
    live: bool
    """Read by this server process now (a running serial session or a bridge pipeline)."""
    started_by_you: bool
    started_at: datetime
    samples: int
    ended_reason: str | None
    """Why the newest session ended (the server's stop of an abandoned one, a failure)."""


def list_recordings(registry: IngestRegistry, principal: Principal) -> list[Recording]:
    """The recording trials the caller may see that have an ingest session, newest first
    (at most ``MAX_RECORDINGS``): a trainee's own subject's, an instructor's cohorts'."""
    principal.require_scope("ingest")
    with read_transaction(registry.session_factory) as session:
        trials = list(
            session.scalars(
                select(Trial)
                .join(Subject, Trial.subject_id == Subject.id)
                .where(
                    Trial.status == TrialStatus.RECORDING,
                    subject_visibility(principal),
                    exists().where(IngestStream.trial_id == Trial.id),
                )
                .order_by(Trial.id.desc())
                .limit(MAX_RECORDINGS)
            )
        )
        ids = [t.id for t in trials]
        streams: dict[int, list[IngestStream]] = {}
        for stream in session.scalars(
            select(IngestStream).where(IngestStream.trial_id.in_(ids)).order_by(IngestStream.id)
        ):
            streams.setdefault(stream.trial_id, []).append(stream)
        counted = session.execute(
            select(Incision.trial_id, func.count())
            .where(Incision.trial_id.in_(ids))
            .group_by(Incision.trial_id)
        )
        counts = {trial_id: n for trial_id, n in counted}
        return [
            _recording(registry, principal, t, streams[t.id], counts.get(t.id, 0)) for t in trials
        ]


def _recording(
    registry: IngestRegistry,
    principal: Principal,
    trial: Trial,
    streams: list[IngestStream],
    incisions: int,
) -> Recording:
    running = [s for s in streams if s.state is IngestState.RUNNING]
    stream = running[-1] if running else streams[-1]
    # a stored end is the truth: a reading thread still finishing after its stopped row is
    # not a live session (the pages would offer to watch a stream that has ended)
    live = stream.state is IngestState.RUNNING and (
        registry.serial_session(stream.id) is not None
        or registry.pipeline(stream.stream_id) is not None
    )
    return Recording(
        trial_id=trial.id,
        trial_label=trial.label,
        subject_code=trial.subject.code,
        incisions=incisions,
        incisions_per_trial=int(stream.settings.get("incisions_per_trial", 12)),
        session_id=stream.id,
        source=stream.source,
        state=stream.state,
        live=live,
        started_by_you=stream.user_id == principal.user.id,
        started_at=stream.started_at,
        samples=sum(s.samples for s in streams),
        ended_reason=None if stream.state is IngestState.RUNNING else stream.error,
    )


def discard_recording(
    registry: IngestRegistry, principal: Principal, trial_id: int, *, incisions: int
) -> None:
    """Stop a recording trial's sessions and delete it with everything it recorded (its
    streams, samples and incisions), audited: the attempt no longer counts.

    ``incisions`` is the count the caller confirmed (the page shows it before asking): a trial
    that holds another number by now is refused, so nothing unseen is deleted.

    Raises
    ------
    NotFound
        Unknown trial, or one the caller may not record into.
    Conflict
        Not recording, holding another number of incisions than confirmed, or a session
        another server process runs (nothing is changed).
    """
    with read_transaction(registry.session_factory) as session:
        trial = _recording_trial(session, principal, trial_id, incisions)
        running = [
            s.id for s in session.scalars(_running(trial_id)) if s.source is IngestSource.SERIAL
        ]
    for stream_pk in running:
        serial = registry.serial_session(stream_pk)
        if serial is None:
            raise Conflict(
                "another server process records this trial; stop its session there first"
            )
        serial.stop()
    with transaction(registry.session_factory) as session:
        trial = _recording_trial(session, principal, trial_id, incisions)
        for stream in session.scalars(_running(trial_id)):
            if stream.source is IngestSource.BRIDGE:
                with registry.stream_lock(stream.stream_id):
                    stream.state = IngestState.STOPPED
                    stream.ended_at = utcnow()
                    registry.drop_pipeline(stream.stream_id)
        for stream_pk in running:
            audit.record(session, principal.user, "stop", "ingest_stream", stream_pk)
        samples = sum(s.samples for s in session.scalars(_streams(trial_id)))
        catalog.discard_recorded_trial(session, principal, trial, samples=samples)


def _recording_trial(
    session: Session, principal: Principal, trial_id: int, incisions: int
) -> Trial:
    """The recording trial the caller may record into, holding ``incisions`` incisions."""
    trial = session.get(Trial, trial_id)
    if trial is None:
        raise missing("trial", trial_id)
    ensure_can_ingest(session, principal, trial)
    if trial.status is not TrialStatus.RECORDING:
        raise Conflict(
            f"trial {trial.label} is {trial.status.value}; only a recording trial is discarded"
        )
    count = len(trial.incisions)
    if count != incisions:
        raise Conflict(
            f"trial {trial.label} holds {count} incisions, not the {incisions} confirmed; "
            "look at it again before discarding",
            details={"incisions": count},
        )
    return trial


def _running(trial_id: int) -> Select[tuple[IngestStream]]:
    return select(IngestStream).where(
        IngestStream.trial_id == trial_id, IngestStream.state == IngestState.RUNNING
    )


def _streams(trial_id: int) -> Select[tuple[IngestStream]]:
    return select(IngestStream).where(IngestStream.trial_id == trial_id)
