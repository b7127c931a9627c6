"""Trial videos: their rows, their view in the trial JSON, and their deletion from the store.

Deleting a video deletes its row in the caller's transaction and its bytes (video and poster)
once that transaction commits, unless another trial's row holds the same content (keys are
content-addressed). A rollback deletes nothing.
"""

from __future__ import annotations

import logging
from typing import Any

from sqlalchemy import delete, event, func, select
from sqlalchemy.orm import Session

from forceskill.services.accounts import audit
from forceskill.services.accounts.access import Principal, ensure_can_write_subject, missing
from forceskill.services.assessment import regime_path
from forceskill.services.catalog.trials import get_trial
from forceskill.services.media.store import MediaStore
from forceskill.storage.models import Trial, User
from forceskill.storage.models_media import MediaUpload, TrialVideo

log = logging.getLogger(__name__)
_DOOMED = "media_keys_to_delete"
_DOOMED_UPLOADS = "media_uploads_to_drop"


def video_key(sha256: str, extension: str) -> str:
    """The content-addressed key of a video."""
    return f"videos/{sha256[:2]}/{sha256}.{extension}"


def poster_key(sha256: str) -> str:
    """The key of a video's poster frame (JPEG)."""
    return f"posters/{sha256[:2]}/{sha256}.jpg"


def video_url(trial_id: int) -> str:
    return f"/api/v1/media/trials/{trial_id}/video"


def poster_url(trial_id: int) -> str:
    return f"/api/v1/media/trials/{trial_id}/poster"


def poster_urls(session: Session, trial_ids: list[int]) -> dict[int, str]:
    """The poster URL of each of these trials that has a video with a poster (one query)."""
    if not trial_ids:
        return {}
    stmt = select(TrialVideo.trial_id).where(
        TrialVideo.trial_id.in_(trial_ids), TrialVideo.poster_key.is_not(None)
    )
    return {trial_id: poster_url(trial_id) for trial_id in session.scalars(stmt)}


def video_of(session: Session, trial_id: int) -> TrialVideo | None:
    return session.get(TrialVideo, trial_id)


def video_view(row: TrialVideo | None) -> dict[str, Any] | None:
    """The ``video`` member of a trial's JSON (None without a video)."""
    if row is None:
        return None
    return {
        "url": video_url(row.trial_id),
        "poster_url": poster_url(row.trial_id) if row.poster_key else None,
        "content_type": row.content_type,
        "duration_s": row.duration_s,
        "frame_count": row.frame_count,
        "offset_s": row.offset_s,
        "sync_error_s": row.sync_error_s,
        "bytes": row.bytes,
    }


def _delete_after_commit(session: Session, store: MediaStore) -> None:
    """Delete the keys and staged uploads the committed transaction let go of."""
    keys: set[str] = session.info.pop(_DOOMED, set())
    uploads: set[str] = session.info.pop(_DOOMED_UPLOADS, set())
    for key in sorted(keys):
        try:
            store.delete(key)
        except Exception:  # the row is gone; the retention sweep removes the orphan later
            log.exception("could not delete %s from the %s media store", key, store.name)
    for upload_id in sorted(uploads):
        try:
            store.drop_staged(upload_id)
        except Exception:
            log.exception("could not drop staged upload %s", upload_id)


def _forget_after_rollback(session: Session, _previous: object) -> None:
    if not session.in_transaction():
        session.info.pop(_DOOMED, None)
        session.info.pop(_DOOMED_UPLOADS, None)


def _arm(session: Session, store: MediaStore) -> None:
    if not event.contains(session, "after_soft_rollback", _forget_after_rollback):
        event.listen(session, "after_soft_rollback", _forget_after_rollback)

    def run(committed: Session) -> None:
        _delete_after_commit(committed, store)

    if not session.info.get("media_armed"):
        session.info["media_armed"] = True
        event.listen(session, "after_commit", run)


def drop_upload_after_commit(session: Session, store: MediaStore, upload: MediaUpload) -> None:
    """Delete an upload's row now and its staged parts once the transaction commits."""
    session.info.setdefault(_DOOMED_UPLOADS, set()).add(upload.id)
    _arm(session, store)
    session.delete(upload)


def _still_used(session: Session, key: str) -> bool:
    used = select(func.count()).where((TrialVideo.key == key) | (TrialVideo.poster_key == key))
    return bool(session.scalar(used))


def forget_rows(session: Session, store: MediaStore, rows: list[TrialVideo]) -> list[str]:
    """Delete video rows now and their bytes after commit (keys no other row holds)."""
    keys = {k for row in rows for k in (row.key, row.poster_key) if k}
    if not rows:
        return []
    trial_ids = [row.trial_id for row in rows]
    session.execute(delete(TrialVideo).where(TrialVideo.trial_id.in_(trial_ids)))
    for row in rows:
        session.expunge(row)
    doomed = sorted(key for key in keys if not _still_used(session, key))
    session.info.setdefault(_DOOMED, set()).update(doomed)
    _arm(session, store)
    return doomed


def audit_deletion(
    session: Session,
    actor: User | None,
    subject_id: int,
    rows: list[TrialVideo],
    uploads: list[MediaUpload],
    keys: list[str],
    *,
    reason: str,
) -> None:
    """The audit row of a deletion of a subject's videos (and uploads in progress)."""
    audit.record(
        session,
        actor,
        "delete_videos",
        "subject",
        subject_id,
        reason=reason,
        videos=len(rows),
        uploads=len(uploads),
        trial_ids=sorted(row.trial_id for row in rows),
        keys=keys,
    )


def delete_subject_videos(
    session: Session, actor: User | None, store: MediaStore, subject_id: int, *, reason: str
) -> int:
    """Delete every video and upload in progress of a subject's trials; audited with the count."""
    trials = select(Trial.id).where(Trial.subject_id == subject_id)
    rows = list(session.scalars(select(TrialVideo).where(TrialVideo.trial_id.in_(trials))))
    uploads = list(session.scalars(select(MediaUpload).where(MediaUpload.trial_id.in_(trials))))
    for upload in uploads:
        drop_upload_after_commit(session, store, upload)
    keys = forget_rows(session, store, rows)
    if rows or uploads:
        audit_deletion(session, actor, subject_id, rows, uploads, keys, reason=reason)
    return len(rows)


def set_sync(
    session: Session,
    principal: Principal,
    trial_id: int,
    *,
    offset_s: float,
    sync_error_s: float | None,
) -> TrialVideo:
    """Set how the trial's video maps to its force time (a live page's measured sync, or a
    correction); the caller must be able to write the trial; audited."""
    trial = get_trial(session, principal, trial_id)
    ensure_can_write_subject(
        session, principal, trial.subject, as_missing=missing("trial", trial_id)
    )
    row = session.get(TrialVideo, trial_id)
    if row is None:
        raise missing("video of trial", trial_id)
    before = (row.offset_s, row.sync_error_s)
    row.offset_s, row.sync_error_s = offset_s, sync_error_s
    session.flush()
    audit.record(
        session,
        principal.user,
        "set_video_sync",
        "trial",
        trial_id,
        offset_s=offset_s,
        sync_error_s=sync_error_s,
        before=list(before),
    )
    return row


def placed_incisions(
    session: Session, principal: Principal, trial_id: int
) -> tuple[list[dict[str, Any]], int, bool]:
    """The trial's incisions recorded live, each with its first sample's trial time (its
    sequence number over the rate) and its regime switches (sample, regime entered); how many
    have no place in time (uploaded profiles); whether the trial is fitted (no switches else)."""
    trial = get_trial(session, principal, trial_id)
    switches = regime_path.switches_by_incision(session, trial)
    placed = [
        {
            "index": i.index,
            "start_s": i.first_seq / i.sample_rate_hz,
            "sample_rate_hz": i.sample_rate_hz,
            "force_n": list(i.force_n),
            "switches": (switches or {}).get(i.index, []),
        }
        for i in trial.incisions
        if i.first_seq is not None and i.force_n and len(i.force_n) >= 2
    ]
    return placed, len(trial.incisions) - len(placed), switches is not None
