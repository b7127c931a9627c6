"""The retention policy applied: what is older than the site keeps is deleted, except the data
of subjects under a legal hold. Run by the sweep job (`services/media/retention.py`).

Ages count from a trial's creation (trials, their raw samples, their videos) and from an audit
row's time. A trial still recording is never deleted, nor are its samples. Each deletion is
audited per subject (reason ``retention_period``); the audit rows deleted are counted in one
row written after them.
"""

from __future__ import annotations

from datetime import datetime, timedelta

from sqlalchemy import Select, and_, delete, func, not_, or_, select
from sqlalchemy.orm import Session

from forceskill.services.accounts import audit
from forceskill.services.governance.holds import held_subjects, held_trials
from forceskill.services.governance.policy import Policy
from forceskill.services.media import videos
from forceskill.services.media.store import MediaStore
from forceskill.storage.models import AuditEntry, StreamChunk, Trial, TrialStatus
from forceskill.storage.models_media import MediaUpload, TrialVideo

REASON = "retention_period"


def _old_trials(days: int, now: datetime) -> Select[tuple[int, int]]:
    """Trials created `days` or more before `now`, not recording, of subjects not held."""
    return select(Trial.id, Trial.subject_id).where(
        Trial.created_at <= now - timedelta(days=days),
        Trial.status != TrialStatus.RECORDING,
        Trial.subject_id.not_in(held_subjects()),
    )


def _by_subject(pairs: list[tuple[int, int]]) -> dict[int, list[int]]:
    grouped: dict[int, list[int]] = {}
    for trial_id, subject_id in pairs:
        grouped.setdefault(subject_id, []).append(trial_id)
    return grouped


def delete_videos(session: Session, store: MediaStore, days: int, now: datetime) -> int:
    """Videos of trials past `days` (rows now, bytes after commit); audited per subject."""
    pairs = session.execute(
        select(Trial.id, Trial.subject_id)
        .join(TrialVideo, TrialVideo.trial_id == Trial.id)
        .where(
            Trial.created_at <= now - timedelta(days=days),
            Trial.subject_id.not_in(held_subjects()),
        )
    ).all()
    deleted = 0
    for subject_id, trial_ids in sorted(_by_subject([tuple(p) for p in pairs]).items()):
        rows = list(session.scalars(select(TrialVideo).where(TrialVideo.trial_id.in_(trial_ids))))
        keys = videos.forget_rows(session, store, rows)
        videos.audit_deletion(session, None, subject_id, rows, [], keys, reason=REASON)
        deleted += len(rows)
    return deleted


def delete_trials(session: Session, store: MediaStore, days: int, now: datetime) -> int:
    """Trials past `days` with everything of theirs (the database cascades; videos' bytes and
    uploads' parts go after commit); audited per subject with the labels."""
    pairs = [tuple(p) for p in session.execute(_old_trials(days, now)).all()]
    for subject_id, trial_ids in sorted(_by_subject(pairs).items()):
        rows = list(session.scalars(select(TrialVideo).where(TrialVideo.trial_id.in_(trial_ids))))
        videos.forget_rows(session, store, rows)
        pending = select(MediaUpload).where(MediaUpload.trial_id.in_(trial_ids))
        for upload in session.scalars(pending):
            videos.drop_upload_after_commit(session, store, upload)
        labels = sorted(session.scalars(select(Trial.label).where(Trial.id.in_(trial_ids))))
        session.execute(delete(Trial).where(Trial.id.in_(trial_ids)))
        audit.record(session, None, "retention_delete_trials", "subject", subject_id,
                     reason=REASON, trials=len(trial_ids), labels=labels)  # fmt: skip
    session.expire_all()
    return len(pairs)


def delete_samples(session: Session, days: int, now: datetime) -> int:
    """Raw stream chunks of trials past `days` (the incisions cut from them stay); audited per
    subject with the chunk count."""
    old = _old_trials(days, now).subquery()
    counts = session.execute(
        select(old.c.subject_id, func.count(StreamChunk.id))
        .join(StreamChunk, StreamChunk.trial_id == old.c.id)
        .group_by(old.c.subject_id)
        .order_by(old.c.subject_id)
    ).all()
    if not counts:
        return 0
    session.execute(delete(StreamChunk).where(StreamChunk.trial_id.in_(select(old.c.id))))
    for subject_id, chunks in counts:
        audit.record(session, None, "retention_delete_samples", "subject", subject_id,
                     reason=REASON, chunks=chunks)  # fmt: skip
    return sum(chunks for _, chunks in counts)


def delete_audit(session: Session, days: int, now: datetime) -> int:
    """Audit rows older than `days`, except those about a held subject or their trials; the
    count is audited in a row written after them."""
    about_held = or_(
        and_(AuditEntry.entity == "subject", AuditEntry.entity_id.in_(held_subjects())),
        and_(AuditEntry.entity == "trial", AuditEntry.entity_id.in_(held_trials())),
    )
    doomed = and_(AuditEntry.at <= now - timedelta(days=days), not_(about_held))
    count = session.scalar(select(func.count()).select_from(AuditEntry).where(doomed)) or 0
    if count:
        session.execute(delete(AuditEntry).where(doomed))
        audit.record(session, None, "retention_delete_audit", "audit_log", None,
                     reason=REASON, rows=count, days=days)  # fmt: skip
    return count


def apply_policy(
    session: Session, store: MediaStore, policy: Policy, now: datetime
) -> dict[str, int]:
    """Everything the policy no longer keeps, in the caller's transaction; counts per kind.

    Trials go first (their samples and videos with them), then the remaining trials' samples
    and videos by their own periods, then the audit rows."""
    done = {"trials_deleted": 0, "sample_chunks_deleted": 0, "videos_deleted": 0,
            "audit_rows_deleted": 0}  # fmt: skip
    if policy.trials_days is not None:
        done["trials_deleted"] = delete_trials(session, store, policy.trials_days, now)
    if policy.samples_days is not None:
        done["sample_chunks_deleted"] = delete_samples(session, policy.samples_days, now)
    if policy.videos_days is not None:
        done["videos_deleted"] = delete_videos(session, store, policy.videos_days, now)
    if policy.audit_days is not None:
        done["audit_rows_deleted"] = delete_audit(session, policy.audit_days, now)
    return done
