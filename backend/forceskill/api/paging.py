"""The list endpoints' paging: one set of bounded query parameters and one response shape."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Any, TypeVar

from fastapi import Depends, Query

from forceskill.api.schemas.common import Page
from forceskill.storage import queries

T = TypeVar("T")


@dataclass(frozen=True)
class PageQuery:
    """Which page a list request asks for: numbered (``page``) or keyset (``after``)."""

    page: int
    page_size: int
    after: str | None


def page_query(
    page: int = Query(1, ge=1, le=10**6, description="numbered page (1-based)"),
    page_size: int = Query(50, ge=1, le=500),
    after: str | None = Query(
        None, max_length=200, description="a page's next_after: continue there (keyset)"
    ),
) -> PageQuery:
    """The bounded paging parameters every list endpoint takes."""
    return PageQuery(page=page, page_size=page_size, after=after)


PageParams = Annotated[PageQuery, Depends(page_query)]


def page_response(result: queries.Page[Any], read: Callable[[Any], T]) -> Page[T]:
    """The response page of a stored page, each row turned into its schema by `read`."""
    return Page(
        items=[read(row) for row in result.items],
        total=result.total,
        page=result.page,
        page_size=result.page_size,
        next_after=result.next_after,
    )
