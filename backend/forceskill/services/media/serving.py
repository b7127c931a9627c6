"""Serving a trial's video or poster: the same access as the trial, byte ranges for seeking."""

from __future__ import annotations

import re
from dataclasses import dataclass

from sqlalchemy.orm import Session

from forceskill.services.accounts.access import Principal, missing
from forceskill.services.catalog.trials import get_trial
from forceskill.services.errors import DomainError
from forceskill.services.media.store import MediaStore
from forceskill.storage.models_media import TrialVideo

_RANGE = re.compile(r"^bytes=(\d{0,19})-(\d{0,19})$")


class RangeNotSatisfiable(DomainError):
    """A Range the object cannot serve (416, with ``Content-Range: bytes */size``)."""

    status_code = 416
    code = "range_not_satisfiable"

    def __init__(self, size: int) -> None:
        super().__init__(f"the range is outside the {size} bytes of the video")
        self.size = size


@dataclass(frozen=True)
class Served:
    """What to send: the object's key, type, size, hash and the byte range (inclusive)."""

    key: str
    content_type: str
    size: int
    sha256: str
    start: int
    end: int
    partial: bool


def parse_range(header: str | None, size: int) -> tuple[int, int, bool]:
    """``(start, end, partial)`` of a single-range ``Range`` header (RFC 9110 14.1.2).

    No header, another unit, several ranges or a malformed one: the whole object (the RFC lets
    a server ignore a Range it does not support); a range that starts past the end: 416.
    """
    match = _RANGE.match(header.strip()) if header else None
    if match is None or size == 0 or match.group(1) == match.group(2) == "":
        return 0, size - 1, False
    first, last = match.group(1), match.group(2)
    if first == "":  # the last N bytes
        length = int(last)
        if length == 0:
            raise RangeNotSatisfiable(size)
        return max(0, size - length), size - 1, True
    start = int(first)
    end = min(int(last), size - 1) if last else size - 1
    if start >= size or (last and int(last) < start):
        raise RangeNotSatisfiable(size)
    return start, end, True


def _row(session: Session, principal: Principal, trial_id: int) -> TrialVideo:
    get_trial(session, principal, trial_id)  # 404 for a trial the caller cannot see
    row = session.get(TrialVideo, trial_id)
    if row is None:
        raise missing("video of trial", trial_id)
    return row


def video(
    session: Session, principal: Principal, store: MediaStore, trial_id: int, range_: str | None
) -> Served:
    """The trial's video (or the range asked for) if the caller may read the trial."""
    return served(_row(session, principal, trial_id), range_)


def served(row: TrialVideo, range_: str | None) -> Served:
    """What to send of a stored video for a Range header (416 when it cannot be served); the
    caller has decided who may read it (the trial's access, or a campaign's assignment)."""
    start, end, partial = parse_range(range_, row.bytes)
    return Served(row.key, row.content_type, row.bytes, row.sha256, start, end, partial)


def poster(session: Session, principal: Principal, trial_id: int) -> str:
    """The store key of the trial's poster frame (JPEG)."""
    row = _row(session, principal, trial_id)
    if row.poster_key is None:
        raise missing("poster of trial", trial_id)
    return row.poster_key
