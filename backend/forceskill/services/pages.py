"""Keyset pages for the use cases' lists: a cursor that no page gave out is the caller's 422."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from sqlalchemy import ColumnElement, Select
from sqlalchemy.orm import Session

from forceskill.services.errors import InvalidInput
from forceskill.storage.queries import BadCursor, Page, paginate


def keyset_page(
    session: Session,
    stmt: Select[Any],
    keys: Sequence[ColumnElement[Any]],
    *,
    page: int,
    page_size: int,
    after: str | None,
    descending: bool = False,
) -> Page[Any]:
    """One page of `stmt` ordered by its unique sort `keys`, continuing `after` when given."""
    try:
        return paginate(
            session, stmt, page, page_size, keys=keys, after=after, descending=descending
        )
    except BadCursor as exc:
        raise InvalidInput(str(exc)) from None
