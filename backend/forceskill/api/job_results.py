"""How the API shows a succeeded job's result: each domain router registers the reader of its
job kinds, so jobs store plain data and the representation stays in the API layer."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from pydantic import BaseModel
from sqlalchemy.orm import Session

from forceskill.services.accounts.access import Principal

ResultReader = Callable[[Session, Principal, dict[str, Any]], BaseModel]

_READERS: dict[str, ResultReader] = {}


def result_reader(kind: str) -> Callable[[ResultReader], ResultReader]:
    """Register the decorated function as the reader of the results of jobs of `kind`."""

    def register(reader: ResultReader) -> ResultReader:
        _READERS[kind] = reader
        return reader

    return register


def read_result(
    session: Session, principal: Principal, kind: str, result: dict[str, Any]
) -> dict[str, Any]:
    """The REST representation (JSON) of a result of a job of `kind`; as stored without a
    reader."""
    reader = _READERS.get(kind)
    return result if reader is None else reader(session, principal, result).model_dump(mode="json")
