"""The site's retention policy: how many days trials, raw samples, videos and audit rows are
kept (each optional), stored in the database and set by admins.

Until an admin stores a policy, videos follow ``FORCESKILL_VIDEO_RETENTION_DAYS`` (the setting
that came first) and nothing else is deleted for age; a stored policy is the one rule, its
``videos_days`` included (null there: videos are kept).
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime

from sqlalchemy.orm import Session

from forceskill.services.accounts import audit
from forceskill.services.accounts.access import Principal
from forceskill.services.errors import InvalidInput
from forceskill.settings import Settings
from forceskill.storage.base import utcnow
from forceskill.storage.models import UserRole
from forceskill.storage.models_governance import MAX_DAYS, RetentionPolicy

POLICY_ID = 1


@dataclass(frozen=True)
class Policy:
    """Days each kind is kept (None: kept); ``stored`` False: no admin has set one yet."""

    trials_days: int | None
    samples_days: int | None
    videos_days: int | None
    audit_days: int | None
    stored: bool
    updated_by_id: int | None = None
    updated_at: datetime | None = None


def effective_policy(session: Session, settings: Settings) -> Policy:
    """The policy the sweep applies: the stored one, or the settings' video days alone."""
    row = session.get(RetentionPolicy, POLICY_ID)
    if row is None:
        return Policy(None, None, settings.video_retention_days, None, stored=False)
    return Policy(
        row.trials_days,
        row.samples_days,
        row.videos_days,
        row.audit_days,
        stored=True,
        updated_by_id=row.updated_by_id,
        updated_at=row.updated_at,
    )


def read_policy(session: Session, principal: Principal, settings: Settings) -> Policy:
    """The policy in force (admins)."""
    principal.require_role(UserRole.ADMIN)
    return effective_policy(session, settings)


def set_policy(
    session: Session,
    principal: Principal,
    settings: Settings,
    *,
    trials_days: int | None,
    samples_days: int | None,
    videos_days: int | None,
    audit_days: int | None,
) -> Policy:
    """Store the whole policy (admins); audited with the values before. Days are 1-36,500
    or null (kept)."""
    principal.require_role(UserRole.ADMIN)
    values = {
        "trials_days": trials_days,
        "samples_days": samples_days,
        "videos_days": videos_days,
        "audit_days": audit_days,
    }
    for name, days in values.items():
        if days is not None and not 1 <= days <= MAX_DAYS:
            raise InvalidInput(f"{name} must be 1-{MAX_DAYS} days or null, got {days}")
    before = effective_policy(session, settings)
    row = session.get(RetentionPolicy, POLICY_ID) or RetentionPolicy(id=POLICY_ID)
    for name, days in values.items():
        setattr(row, name, days)
    row.updated_by_id, row.updated_at = principal.user.id, utcnow()
    session.add(row)
    session.flush()
    old = {name: getattr(before, name) for name in values}
    audit.record(
        session, principal.user, "set_retention", "retention_policy", POLICY_ID, old=old, new=values
    )
    return effective_policy(session, settings)
