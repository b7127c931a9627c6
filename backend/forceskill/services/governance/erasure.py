"""Erasing a subject: everything recorded of them goes, everywhere; the audit log keeps that an
erasure happened (who, when, how much), not what was erased.

One transaction (an admin's, confirmed by the subject's code) removes the subject with their
trials and all that hangs on them: raw samples (stream chunks, ingest streams and gaps),
incisions, fits and features, ratings of their trials (campaign items, assignments, ratings
and revisions), goals and self-assessments, feedback schedules, progression outcomes, consent,
jobs about them, xAPI statements (pending ones are never sent), videos and uploads (rows now,
bytes in the media store once the transaction commits), and their trainee account with its
sessions and tokens. Audit rows about them or their trials lose their details and entity id;
their code, email and name are replaced in others' free text and in reference versions
(`scrub.FREE_TEXT`). Refused with 409 for a subject under a legal hold or while an ingest
session records into one of their trials; then nothing is changed.
"""

from __future__ import annotations

import secrets
from dataclasses import asdict, dataclass

from sqlalchemy import Select, Text, and_, cast, delete, func, or_, select
from sqlalchemy.orm import Session

from forceskill.services.accounts import audit
from forceskill.services.accounts.access import Principal, missing
from forceskill.services.errors import Conflict, InvalidInput
from forceskill.services.governance import scrub
from forceskill.services.governance.holds import ensure_not_held
from forceskill.services.media import videos
from forceskill.services.media.store import MediaStore
from forceskill.storage.models import (
    ApiToken,
    AuditEntry,
    Rating,
    StreamChunk,
    Subject,
    Trial,
    User,
    UserRole,
)
from forceskill.storage.models_campaigns import CampaignItem, CampaignRating
from forceskill.storage.models_ingest import IngestState, IngestStream
from forceskill.storage.models_media import MediaUpload, TrialVideo
from forceskill.storage.models_xapi import OutboxState, XapiStatement

ERASED = {"erased": True}
"""The details an audit row about an erased subject keeps."""
ID_KEYS = {"subject_id": "subject", "trial": "trial", "trial_id": "trial", "trial_ids": "trial"}
"""Audit detail keys that hold subject or trial ids."""


class ConfirmationMismatch(InvalidInput):
    """The confirmation does not repeat the subject's code."""

    code = "confirmation_mismatch"


@dataclass(frozen=True)
class Erased:
    """What an erasure removed, in counts (the audit row keeps the same)."""

    trials: int
    sample_chunks: int
    videos: int
    ratings: int
    campaign_ratings: int
    pending_statements: int
    account: bool
    audit_rows_scrubbed: int
    texts_scrubbed: int


@dataclass(frozen=True)
class Concerned:
    """The ids of the subject's rows that audit rows name as their entity."""

    subject_id: int
    trials: frozenset[int]
    entities: dict[str, frozenset[int]]

    def about(self, row: AuditEntry) -> bool:
        """Whether an audit row is about the subject: its entity, or an id in its details."""
        if row.entity_id is not None and row.entity_id in self.entities.get(row.entity, ()):
            return True
        ids = {"subject": {self.subject_id}, "trial": self.trials}
        for key, kind in ID_KEYS.items():
            value = row.details.get(key) if isinstance(row.details, dict) else None
            values = value if isinstance(value, list) else [value]
            if any(isinstance(v, int) and v in ids[kind] for v in values):
                return True
        return False


def _ids(session: Session, stmt: Select[tuple[int]]) -> frozenset[int]:
    return frozenset(session.scalars(stmt))


def _concerned(session: Session, subject: Subject) -> Concerned:
    trials = select(Trial.id).where(Trial.subject_id == subject.id)
    items = select(CampaignItem.id).where(CampaignItem.trial_id.in_(trials))
    user_id = subject.user_id
    entities = {
        "subject": frozenset({subject.id}),
        "trial": _ids(session, trials),
        "rating": _ids(session, select(Rating.id).where(Rating.trial_id.in_(trials))),
        "campaign_rating": _ids(
            session, select(CampaignRating.id).where(CampaignRating.item_id.in_(items))
        ),
        "ingest_stream": _ids(
            session, select(IngestStream.id).where(IngestStream.trial_id.in_(trials))
        ),
        "user": frozenset({user_id} if user_id is not None else ()),
        "api_token": _ids(session, select(ApiToken.id).where(ApiToken.user_id == user_id))
        if user_id is not None
        else frozenset(),
    }
    return Concerned(subject.id, entities["trial"], entities)


def _scrub_audit(session: Session, concerned: Concerned, names: scrub.Names) -> int:
    """Empty the audit rows about the subject (their action, actor and time stay); the count."""
    by_entity = [
        and_(AuditEntry.entity == entity, AuditEntry.entity_id.in_(sorted(ids)))
        for entity, ids in concerned.entities.items()
        if ids
    ]
    id_keys = [func.lower(cast(AuditEntry.details, Text)).like(f'%"{key}"%') for key in ID_KEYS]
    mentions = scrub.candidates(AuditEntry.details, names)
    rows = session.scalars(select(AuditEntry).where(or_(*by_entity, *id_keys, mentions)))
    count = 0
    for row in rows:
        if concerned.about(row):
            row.details, row.entity_id = dict(ERASED), None
            count += 1
    session.flush()
    return count


def _names(subject: Subject, account: User | None) -> scrub.Names:
    needles = [subject.code]
    if account is not None:
        needles += [account.email, account.display_name]
    return scrub.Names(tuple(n for n in needles if n), f"erased-{secrets.token_hex(4)}")


def erase_subject(
    session: Session, principal: Principal, store: MediaStore, subject_id: int, *, confirm: str
) -> Erased:
    """Erase a subject (admins) once `confirm` repeats their code; audited as ``erase_subject``
    with the counts, naming nobody."""
    principal.require_role(UserRole.ADMIN)
    subject = session.get(Subject, subject_id)
    if subject is None:
        raise missing("subject", subject_id)
    if confirm != subject.code:
        raise ConfirmationMismatch(
            "to erase this subject, repeat their code exactly in `confirm_code`"
        )
    ensure_not_held(session, subject.id)
    trials = select(Trial.id).where(Trial.subject_id == subject.id)
    running = select(IngestStream.id).where(
        IngestStream.trial_id.in_(trials), IngestStream.state == IngestState.RUNNING
    )
    if session.scalar(select(func.count()).select_from(running.subquery())):
        raise Conflict("an ingest session is recording into this subject's trial; stop it first")
    account = session.get(User, subject.user_id) if subject.user_id is not None else None
    if account is not None and account.role is not UserRole.TRAINEE:
        account = None  # only a trainee's own account is theirs alone
    names = _names(subject, account)
    concerned = _concerned(session, subject)

    def count(stmt: Select[tuple[int]]) -> int:
        return session.scalar(select(func.count()).select_from(stmt.subquery())) or 0

    counts = {
        "trials": len(concerned.trials),
        "sample_chunks": count(select(StreamChunk.id).where(StreamChunk.trial_id.in_(trials))),
        "ratings": len(concerned.entities["rating"]),
        "campaign_ratings": len(concerned.entities["campaign_rating"]),
        "pending_statements": count(select(XapiStatement.id).where(
            XapiStatement.subject_id == subject.id, XapiStatement.state == OutboxState.PENDING)),
    }  # fmt: skip
    rows = list(session.scalars(select(TrialVideo).where(TrialVideo.trial_id.in_(trials))))
    videos.forget_rows(session, store, rows)
    for upload in session.scalars(select(MediaUpload).where(MediaUpload.trial_id.in_(trials))):
        videos.drop_upload_after_commit(session, store, upload)
    scrubbed_audit = _scrub_audit(session, concerned, names)
    session.execute(delete(Subject).where(Subject.id == subject.id))  # the rest cascades
    if account is not None:
        session.execute(delete(User).where(User.id == account.id))
    session.expire_all()
    texts = scrub.scrub_columns(session, names)
    erased = Erased(
        **counts,
        videos=len(rows),
        account=account is not None,
        audit_rows_scrubbed=scrubbed_audit,
        texts_scrubbed=texts,
    )
    audit.record(session, principal.user, "erase_subject", "subject", None, **asdict(erased))
    return erased
