"""tus 1.0 uploads of trial videos: creation, PATCH in parts, offset, expiry, completion.

An upload names its trial in ``Upload-Metadata`` (``trial_id``, ``filetype``, optional
``offset_s`` and ``sync_error_s``). Its bytes are staged in the media store part by part (so
any server process takes the next PATCH), and a PATCH counts only through one conditional
update of ``received`` (two PATCHes at one offset: one wins, the other is 409). The last part
assembles the file, remuxes and probes it (`probe.remux`), stores it content-addressed with a
poster frame and attaches it to the trial, replacing an earlier video. Nothing of a refused
upload is kept. No PATCH holds a database transaction while its body streams in.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import math
import re
import uuid
from dataclasses import dataclass
from datetime import datetime, timedelta
from pathlib import Path

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session, sessionmaker

from forceskill.services.accounts import audit
from forceskill.services.accounts.access import Principal, ensure_can_write_subject, missing
from forceskill.services.catalog.trials import get_trial
from forceskill.services.consent.consent import require_video_consent
from forceskill.services.errors import Conflict, InvalidInput, NotFound, PayloadTooLarge
from forceskill.services.media import probe, videos
from forceskill.services.media.store import MediaStore
from forceskill.settings import Settings
from forceskill.storage import site_lock
from forceskill.storage.base import utcnow
from forceskill.storage.engine import read_transaction, transaction
from forceskill.storage.models import Trial, User
from forceskill.storage.models_media import MediaUpload, TrialVideo

TUS_VERSION = "1.0.0"
TUS_EXTENSIONS = "creation,creation-defer-length,expiration,termination"
QUOTA_LOCK = "media-quota"
MAX_METADATA_CHARS = 4096
MAX_METADATA_PAIRS = 16
FILETYPES = frozenset({"video/webm", "video/mp4", "video/ogg", "video/x-matroska"})
MAX_OFFSET_S = 86_400.0
MAX_SYNC_ERROR_S = 60.0
_KEY = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


class OffsetMismatch(Conflict):
    """A PATCH's Upload-Offset is not the bytes received so far."""

    code = "offset_mismatch"


@dataclass(frozen=True)
class UploadMetadata:
    """What an upload's Upload-Metadata says of its video."""

    trial_id: int
    filetype: str
    offset_s: float | None
    sync_error_s: float | None


def parse_metadata(header: str) -> dict[str, str]:
    """tus ``Upload-Metadata``: comma-separated ``key base64(value)`` pairs (value optional)."""
    if len(header) > MAX_METADATA_CHARS:
        raise InvalidInput(f"Upload-Metadata is longer than {MAX_METADATA_CHARS} characters")
    pairs: dict[str, str] = {}
    for item in filter(None, (part.strip() for part in header.split(","))):
        key, _, encoded = item.partition(" ")
        if not _KEY.match(key) or key in pairs:
            raise InvalidInput(f"Upload-Metadata has a bad or repeated key {key[:64]!r}")
        try:
            pairs[key] = base64.b64decode(encoded.strip(), validate=True).decode("utf-8")
        except (binascii.Error, UnicodeDecodeError):
            raise InvalidInput(f"Upload-Metadata {key}: not base64 of UTF-8 text") from None
        if len(pairs) > MAX_METADATA_PAIRS:
            raise InvalidInput(f"Upload-Metadata has more than {MAX_METADATA_PAIRS} pairs")
    return pairs


def _number(pairs: dict[str, str], key: str, low: float, high: float) -> float | None:
    if key not in pairs:
        return None
    try:
        value = float(pairs[key])
    except ValueError:
        raise InvalidInput(f"Upload-Metadata {key} must be a number (seconds)") from None
    if not math.isfinite(value) or not low <= value <= high:
        raise InvalidInput(f"Upload-Metadata {key} must be between {low:g} and {high:g} s")
    return value


def upload_metadata(pairs: dict[str, str]) -> UploadMetadata:
    """The video's metadata from the parsed pairs, each bounded."""
    trial = pairs.get("trial_id", "")
    if not trial.isascii() or not trial.isdigit() or len(trial) > 12:
        raise InvalidInput("Upload-Metadata must name the trial: trial_id <base64 of its id>")
    filetype = pairs.get("filetype", "").split(";", 1)[0].strip().lower()
    if filetype not in FILETYPES:
        raise InvalidInput(
            f"Upload-Metadata filetype must be one of {', '.join(sorted(FILETYPES))}"
        )
    return UploadMetadata(
        trial_id=int(trial),
        filetype=filetype,
        offset_s=_number(pairs, "offset_s", -MAX_OFFSET_S, MAX_OFFSET_S),
        sync_error_s=_number(pairs, "sync_error_s", 0.0, MAX_SYNC_ERROR_S),
    )


def used_bytes(session: Session, settings: Settings) -> int:
    """Bytes the site holds: stored videos (each content once) and uploads in progress (their
    declared length, or the per-file limit while it is deferred)."""
    per_key = select(func.max(TrialVideo.bytes).label("bytes")).group_by(TrialVideo.key)
    stored = session.scalar(select(func.coalesce(func.sum(per_key.subquery().c.bytes), 0)))
    reserved = func.coalesce(MediaUpload.length, settings.media_max_file_bytes)
    pending = session.scalar(select(func.coalesce(func.sum(reserved), 0)))
    return int(stored or 0) + int(pending or 0)


def _writable_trial(session: Session, principal: Principal, trial_id: int) -> Trial:
    trial = get_trial(session, principal, trial_id)
    ensure_can_write_subject(
        session, principal, trial.subject, as_missing=missing("trial", trial_id)
    )
    return trial


def create_upload(
    session: Session,
    principal: Principal,
    settings: Settings,
    *,
    length: int | None,
    metadata: UploadMetadata,
) -> MediaUpload:
    """A new upload of `length` bytes (None: declared by a later PATCH) for a trial the caller
    may write; audited.

    404 for a trial the caller cannot see, 403 without the subject's video consent, 413 over
    the per-file limit or the site's quota (a deferred length reserves the per-file limit);
    creations are serialised across processes, so simultaneous ones cannot pass the quota.
    """
    trial = _writable_trial(session, principal, metadata.trial_id)
    require_video_consent(session, trial.subject_id)
    check_length(settings, length)
    reserve = settings.media_max_file_bytes if length is None else length
    site_lock.hold(session, QUOTA_LOCK)  # another process's create cannot pass the same check
    if used_bytes(session, settings) + reserve > settings.media_quota_bytes:
        raise PayloadTooLarge(
            f"the site's video quota of {settings.media_quota_bytes} bytes would be passed"
        )
    upload = MediaUpload(
        id=uuid.uuid4().hex,
        trial_id=trial.id,
        created_by_id=principal.user.id,
        length=length,
        received=0,
        parts=[],
        filetype=metadata.filetype,
        offset_s=metadata.offset_s,
        sync_error_s=metadata.sync_error_s,
        expires_at=utcnow() + timedelta(seconds=settings.media_upload_expiry_s),
    )
    session.add(upload)
    session.flush()
    audit.record(
        session, principal.user, "create_upload", "trial", trial.id, upload=upload.id, bytes=length
    )
    return upload


def check_length(settings: Settings, length: int | None) -> None:
    """413 for a declared length over the per-file limit."""
    if length is not None and length > settings.media_max_file_bytes:
        raise PayloadTooLarge(
            f"the video's {length} bytes exceed the limit of {settings.media_max_file_bytes}"
        )


def room(settings: Settings, upload: MediaUpload, declared: int | None) -> int:
    """The bytes a PATCH at the upload's offset may carry (declaring `declared`, if any)."""
    length = upload.length if upload.length is not None else declared
    if length is None:
        return settings.media_max_file_bytes - upload.received
    return length - upload.received


def _expired(upload: MediaUpload, now: datetime) -> bool:
    return upload.expires_at <= now


def get_upload(session: Session, principal: Principal, upload_id: str) -> MediaUpload:
    """An unexpired upload of a trial the caller may write (404 otherwise, expired included)."""
    upload = session.get(MediaUpload, upload_id) if len(upload_id) == 32 else None
    if upload is None or _expired(upload, utcnow()):
        raise missing("upload", upload_id)
    _writable_trial(session, principal, upload.trial_id)
    return upload


def check_patch(
    factory: sessionmaker[Session],
    principal: Principal,
    settings: Settings,
    upload_id: str,
    offset: int,
    declared: int | None,
) -> MediaUpload:
    """The upload a PATCH at `offset` continues, checked in a read transaction (409 if the
    offset is not the bytes received or `declared` changes a length; 403 if video consent was
    withdrawn meanwhile; 413 for a declared length over the limit)."""
    check_length(settings, declared)
    with read_transaction(factory) as session:
        upload = get_upload(session, principal, upload_id)
        require_video_consent(session, session.get_one(Trial, upload.trial_id).subject_id)
        if offset != upload.received:
            raise OffsetMismatch(
                f"Upload-Offset {offset} is not the {upload.received} bytes received; "
                "ask HEAD for the offset"
            )
        if declared is not None:
            if upload.length is not None and declared != upload.length:
                raise Conflict(f"the upload's length is {upload.length}; it cannot change")
            if declared < upload.received:
                raise Conflict(f"Upload-Length {declared} is less than the bytes received")
        return upload


def accept_part(
    factory: sessionmaker[Session],
    store: MediaStore,
    settings: Settings,
    upload: MediaUpload,
    offset: int,
    part: Path,
    size: int,
    declared: int | None,
) -> int | None:
    """Stage `size` bytes received at `offset` and count them (with the length `declared`, if
    the upload's was deferred); the upload's length, as now known.

    The count moves only if no other PATCH moved it first (409 then, and the part is dropped).
    """
    name = f"{offset:016d}-{uuid.uuid4().hex[:8]}"
    if size:
        store.stage(upload.id, name, part)
    length = upload.length if upload.length is not None else declared
    with transaction(factory) as session:
        moved = session.execute(
            update(MediaUpload)
            .where(MediaUpload.id == upload.id, MediaUpload.received == offset)
            .values(
                received=offset + size,
                length=length,
                parts=[*upload.parts, name] if size else upload.parts,
                expires_at=utcnow() + timedelta(seconds=settings.media_upload_expiry_s),
            )
        ).rowcount
    if moved != 1:
        if size:
            store.drop_staged(upload.id, [name])
        raise OffsetMismatch("another PATCH of this upload was counted first; ask HEAD")
    return length


def expires_at(factory: sessionmaker[Session], upload_id: str) -> datetime | None:
    """When the upload expires (None once it is gone)."""
    with read_transaction(factory) as session:
        row = session.get(MediaUpload, upload_id)
        return row.expires_at if row is not None else None


def _refuse(
    factory: sessionmaker[Session], store: MediaStore, actor_id: int, upload_id: str, reason: str
) -> None:
    """Remove a refused upload (row and staged parts), audited."""
    with transaction(factory) as session:
        upload = session.get(MediaUpload, upload_id)
        if upload is not None:
            audit.record(
                session,
                session.get(User, actor_id),
                "refuse_upload",
                "trial",
                upload.trial_id,
                upload=upload_id,
                reason=reason[:200],
            )
            videos.drop_upload_after_commit(session, store, upload)


def finish(
    factory: sessionmaker[Session], store: MediaStore, principal: Principal, upload_id: str
) -> TrialVideo:
    """Assemble, remux, probe and store a complete upload; attach it to its trial; audited.

    A file that does not decode is refused (422 ``not_a_video``) and removed with its parts.
    """
    with read_transaction(factory) as session:
        upload = session.get_one(MediaUpload, upload_id)
    scratch = store.scratch_dir()
    given, remuxed, poster = (scratch / f"{upload_id}.{n}" for n in ("in", "out", "jpg"))
    try:
        with given.open("wb") as into:
            store.assemble(upload_id, upload.parts, into)
        try:
            found = probe.remux(given, remuxed)
        except probe.NotAVideo as exc:
            _refuse(factory, store, principal.user.id, upload_id, exc.message)
            raise
        digest = _sha256(remuxed)
        size = remuxed.stat().st_size
        key = videos.video_key(digest, found.extension)
        has_poster = probe.poster(remuxed, poster)
        store.put(key, remuxed, found.content_type)
        if has_poster:
            store.put(videos.poster_key(digest), poster, "image/jpeg")
        return _attach(factory, store, principal, upload_id, key, digest, size, found, has_poster)
    finally:
        for path in (given, remuxed, poster):
            path.unlink(missing_ok=True)


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as file:
        while piece := file.read(1 << 20):
            digest.update(piece)
    return digest.hexdigest()


def _attach(
    factory: sessionmaker[Session],
    store: MediaStore,
    principal: Principal,
    upload_id: str,
    key: str,
    digest: str,
    size: int,
    found: probe.Probe,
    has_poster: bool,
) -> TrialVideo:
    """Replace the trial's video by the stored file and forget the upload, in one transaction."""
    with transaction(factory) as session:
        upload = session.get(MediaUpload, upload_id)
        if upload is None:  # consent withdrawn (or the trial deleted) while it was probed
            raise NotFound(f"no upload with id {upload_id}")
        trial = session.get_one(Trial, upload.trial_id)
        require_video_consent(session, trial.subject_id)
        old = session.get(TrialVideo, trial.id)
        if old is not None:
            videos.forget_rows(session, store, [old])
        row = TrialVideo(
            trial_id=trial.id,
            key=key,
            poster_key=videos.poster_key(digest) if has_poster else None,
            sha256=digest,
            bytes=size,
            content_type=found.content_type,
            container=found.container,
            codec=found.codec,
            duration_s=found.duration_s,
            frame_count=found.frame_count,
            offset_s=upload.offset_s or 0.0,
            sync_error_s=upload.sync_error_s,
            created_by_id=principal.user.id,
        )
        session.add(row)
        videos.drop_upload_after_commit(session, store, upload)
        session.flush()
        audit.record(
            session,
            session.get(User, principal.user.id),
            "attach_video",
            "trial",
            trial.id,
            upload=upload_id,
            sha256=digest,
            bytes=size,
            codec=found.codec,
            duration_s=found.duration_s,
            replaced=old is not None,
        )
        return row


def terminate(session: Session, principal: Principal, store: MediaStore, upload_id: str) -> None:
    """Remove an upload the caller gives up (tus termination); audited."""
    upload = get_upload(session, principal, upload_id)
    audit.record(
        session, principal.user, "terminate_upload", "trial", upload.trial_id, upload=upload.id
    )
    videos.drop_upload_after_commit(session, store, upload)


def remove_expired(session: Session, store: MediaStore, now: datetime | None = None) -> int:
    """Remove every upload past its expiry (rows now, parts after commit); audited; the count."""
    now = now or utcnow()
    expired = list(session.scalars(select(MediaUpload).where(MediaUpload.expires_at <= now)))
    for upload in expired:
        audit.record(
            session,
            None,
            "expire_upload",
            "trial",
            upload.trial_id,
            upload=upload.id,
            received=upload.received,
            length=upload.length,
        )
        videos.drop_upload_after_commit(session, store, upload)
    return len(expired)
