"""Reusable query helpers: pages of a select with a total count, by offset or by keyset.

Keyset pages continue after the sort key of the previous page's last row (an opaque cursor,
``next_after``), so page 200 of a 10,000-row list costs what page 1 does and rows added
meanwhile neither repeat nor vanish; numbered pages (``page``) keep working beside them.
"""

from __future__ import annotations

import base64
import binascii
import json
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import date
from typing import Any, Generic, TypeVar

from sqlalchemy import ColumnElement, Select, func, select, tuple_
from sqlalchemy.orm import Session

T = TypeVar("T")


class BadCursor(ValueError):
    """An ``after`` cursor that no page of this list gave out."""


@dataclass(frozen=True)
class Page(Generic[T]):
    """One page of rows, the count of all rows, and the cursor of the next keyset page."""

    items: list[T]
    total: int
    page: int
    page_size: int
    next_after: str | None = None


def _encode(values: Sequence[Any]) -> str:
    """The opaque cursor of a row's sort key values."""
    plain = [v.isoformat() if isinstance(v, date) else v for v in values]
    return base64.urlsafe_b64encode(json.dumps(plain).encode()).decode().rstrip("=")


def _decode(cursor: str, keys: Sequence[ColumnElement[Any]]) -> list[Any]:
    """The key values a cursor holds, typed like the keys; BadCursor for anything else."""
    try:
        raw = json.loads(base64.urlsafe_b64decode(cursor + "=" * (-len(cursor) % 4)))
        if not isinstance(raw, list) or len(raw) != len(keys):
            raise ValueError("wrong length")
        types = [key.type.python_type for key in keys]
        values = [
            date.fromisoformat(v) if t is date else t(v) for v, t in zip(raw, types, strict=True)
        ]
        if any(isinstance(v, str) and "\x00" in v for v in values):
            raise ValueError("a NUL, which no stored text holds")  # PostgreSQL would refuse it
        return values
    except (ValueError, TypeError, binascii.Error, UnicodeDecodeError):
        raise BadCursor("'after' is not a cursor of this list (use a page's next_after)") from None


def paginate(
    session: Session,
    stmt: Select[Any],
    page: int,
    page_size: int,
    *,
    keys: Sequence[ColumnElement[Any]] | None = None,
    after: str | None = None,
    descending: bool = False,
) -> Page[Any]:
    """Run `stmt` for one page and count all its rows.

    Without `keys`, page `page` (1-based) in the statement's order. With `keys` (the sort key,
    unique together, e.g. ``(date, id)``), the rows are ordered by them (all ascending, or all
    `descending`), ``next_after`` names the next page, and `after` (a previous ``next_after``)
    continues there instead of `page`.
    """
    total = session.scalar(select(func.count()).select_from(stmt.order_by(None).subquery())) or 0
    if keys is None:
        items = list(session.scalars(stmt.limit(page_size).offset((page - 1) * page_size)))
        return Page(items=items, total=total, page=page, page_size=page_size)
    order = [key.desc() for key in keys] if descending else list(keys)
    ordered = stmt.order_by(None).order_by(*order).add_columns(*keys)
    if after is not None:
        last, seen = tuple_(*keys), tuple_(*_decode(after, keys))
        ordered = ordered.where(last < seen if descending else last > seen)
    else:
        ordered = ordered.offset((page - 1) * page_size)
    rows = list(session.execute(ordered.limit(page_size + 1)))
    more = len(rows) > page_size
    rows = rows[:page_size]
    cursor = _encode(list(rows[-1][1:])) if more else None
    return Page(
        items=[row[0] for row in rows],
        total=total,
        page=page,
        page_size=page_size,
        next_after=cursor,
    )
