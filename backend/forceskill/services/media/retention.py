"""The sweep, run as a job: the site's retention policy, expired uploads, orphans.

It applies the retention policy (`services/governance/retention.py`: trials, raw samples,
videos and audit rows past their days, held subjects spared; until an admin stores a policy,
videos follow ``FORCESKILL_VIDEO_RETENTION_DAYS``); an upload past its ``Upload-Expires`` is
removed; staged parts whose upload row is gone (a drop that failed) are dropped, and so are
videos and posters no row refers to (a deleted trial's: its row cascades, its bytes stay until
here). Each server process submits the sweep once per `SWEEP_PERIOD_S` under a key of that
period, so a site of many processes runs it once.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from forceskill.services.accounts.access import Principal
from forceskill.services.governance.policy import effective_policy
from forceskill.services.governance.retention import apply_policy
from forceskill.services.jobs.registry import Progress, job_handler
from forceskill.services.jobs.submit import submit_job
from forceskill.services.media import uploads
from forceskill.services.media.store import MediaStore, store_for
from forceskill.settings import Settings, get_settings
from forceskill.storage.base import utcnow
from forceskill.storage.engine import read_transaction, transaction
from forceskill.storage.models_jobs import Job
from forceskill.storage.models_media import MediaUpload, TrialVideo

MEDIA_SWEEP = "media_sweep"
SWEEP_PERIOD_S = 3600
ORPHAN_AGE_S = 3600


def sweep(
    factory: sessionmaker[Session], store: MediaStore, settings: Settings, now: datetime
) -> dict[str, int]:
    """Delete what the site no longer keeps (one transaction for the policy and expired
    uploads; the store's orphans after it); the counts of each kind."""
    with transaction(factory) as session:
        expired = uploads.remove_expired(session, store, now)
        policy = effective_policy(session, settings)
        applied = apply_policy(session, store, policy, now)
    with read_transaction(factory) as session:
        live = set(session.scalars(select(MediaUpload.id)))
    orphans = sorted(store.staged_uploads() - live)
    for upload_id in orphans:
        store.drop_staged(upload_id)
    return applied | {
        "uploads_expired": expired,
        "orphans_dropped": len(orphans),
        "objects_dropped": drop_unreferenced(factory, store, now),
    }


def drop_unreferenced(factory: sessionmaker[Session], store: MediaStore, now: datetime) -> int:
    """Delete videos and posters no row refers to (a deleted trial's, a failed deletion's) and
    older than `ORPHAN_AGE_S` (an upload stores its file just before its row); the count."""
    cutoff = now.timestamp() - ORPHAN_AGE_S
    old = [key for folder in ("videos/", "posters/") for key, at in store.listing(folder)
           if at <= cutoff]  # fmt: skip
    with read_transaction(factory) as session:
        rows = session.execute(select(TrialVideo.key, TrialVideo.poster_key)).all()
    held = {key for row in rows for key in row if key is not None}
    dropped = [key for key in old if key not in held]
    for key in dropped:
        store.delete(key)
    return len(dropped)


@job_handler(MEDIA_SWEEP)
def run_sweep(
    session_factory: sessionmaker[Session], params: dict[str, Any], progress: Progress
) -> dict[str, Any]:
    """The sweep on this process's settings (every process of a site has the same)."""
    settings = get_settings()
    progress(0.1, "applying the retention policy, sweeping the media store")
    return sweep(session_factory, store_for(settings), settings, utcnow())


def submit_sweep(session: Session, now: datetime, principal: Principal | None = None) -> Job:
    """The sweep of the current period (one per period, whichever process asks first), or,
    asked by an admin (`principal`), one of that second."""
    if principal is None:
        key = f"{MEDIA_SWEEP}:period:{int(now.timestamp()) // SWEEP_PERIOD_S}"
    else:
        key = f"{MEDIA_SWEEP}:asked:{int(now.timestamp())}"
    return submit_job(session, kind=MEDIA_SWEEP, key=key, params={}, principal=principal)
