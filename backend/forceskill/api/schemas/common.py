"""Shared schema pieces: the error body and pagination."""

from __future__ import annotations

from typing import Any, ClassVar, Generic, TypeVar

from pydantic import BaseModel, ConfigDict, model_validator

T = TypeVar("T")


class ErrorDetail(BaseModel):
    code: str
    message: str
    details: Any = None


class ErrorBody(BaseModel):
    """The one error body of every failure."""

    error: ErrorDetail


class Page(BaseModel, Generic[T]):
    """One page of a list; ``next_after`` (where a list offers it) is the cursor of the next
    page, to pass as ``after`` (null on the last page)."""

    items: list[T]
    total: int
    page: int
    page_size: int
    next_after: str | None = None


class ORMModel(BaseModel):
    model_config = ConfigDict(from_attributes=True)


class StrictInput(BaseModel):
    """Request bodies refuse unknown fields, so a typo is an error, not a silent no-op."""

    model_config = ConfigDict(extra="forbid")


class PartialUpdate(StrictInput):
    """A PATCH body: only the fields sent change; null is refused where the column needs a value."""

    NULLABLE: ClassVar[frozenset[str]] = frozenset()

    @model_validator(mode="after")
    def _refuse_nulls(self) -> PartialUpdate:
        for name in self.model_fields_set:
            if getattr(self, name) is None and name not in self.NULLABLE:
                raise ValueError(f"{name} cannot be null; leave it out to keep its value")
        return self
