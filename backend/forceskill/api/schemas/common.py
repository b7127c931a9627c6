"""Shared schema pieces: the error body and pagination."""

from __future__ import annotations

import re
from collections.abc import Iterator
from datetime import date
from typing import Annotated, Any, ClassVar, Generic, Literal, TypeVar, get_args, get_origin

from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    Strict,
    ValidationInfo,
    field_validator,
    model_validator,
)

from forceskill.services.validation import (
    MAX_RATE_HZ,
    MAX_REFERENCE_FORCE_N,
    MIN_RATE_HZ,
    MIN_REFERENCE_FORCE_N,
    control_character,
)

T = TypeVar("T")
_ISO_DATE = re.compile(r"^\d{4}-\d{2}-\d{2}$")


def _iso_date(value: object) -> object:
    """Only a YYYY-MM-DD string (or a date) is a date: pydantic would read 0 as 1970-01-01."""
    if isinstance(value, date):
        return value
    if isinstance(value, str) and _ISO_DATE.match(value):
        return date.fromisoformat(value)
    raise ValueError("a date must be a string YYYY-MM-DD")


Number = Annotated[float, Strict(), Field(allow_inf_nan=False)]
"""A finite JSON number in a request: a bool or a string is refused, never read as 0, 1 or 2."""
Integer = Annotated[int, Strict()]
"""A JSON integer in a request: a bool, a string or 2.0 is refused."""
Boolean = Annotated[bool, Strict()]
"""A JSON boolean in a request: "true", "yes", 1 or 0 is refused, never read as true or false."""
IsoDate = Annotated[date, BeforeValidator(_iso_date)]
"""A date in a request or query: a YYYY-MM-DD string only, never a number of seconds."""
SampleRate = Annotated[Number, Field(ge=MIN_RATE_HZ, le=MAX_RATE_HZ, description="Hz")]
"""A sample rate in the range every way in shares (``services.validation``)."""
ReferenceForce = Annotated[
    Number, Field(ge=MIN_REFERENCE_FORCE_N, le=MAX_REFERENCE_FORCE_N, description="N")
]
"""A reference force in the range every way in shares (``services.validation``)."""


class ErrorDetail(BaseModel):
    """What failed: a stable code, a sentence, and structured details where there are any."""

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


def _holds_text(annotation: object) -> bool:
    """Whether a field of this type can hold a string: str, Any, or a union or container of
    them (Literal choices are fixed by the schema, so they are not text)."""
    if annotation is Any or (isinstance(annotation, type) and issubclass(annotation, str)):
        return True
    return get_origin(annotation) is not Literal and any(map(_holds_text, get_args(annotation)))


def _texts(value: object) -> Iterator[str]:
    """Every string in a field's value: the value itself, or inside its lists and dicts."""
    if isinstance(value, str):
        yield value
    elif isinstance(value, list | tuple):
        for item in value:
            if not isinstance(item, int | float):  # numbers hold no text: skip them fast
                yield from _texts(item)
    elif isinstance(value, dict):
        for key, item in value.items():
            yield from _texts(key)
            yield from _texts(item)


def _refuse_controls(value: Any, multiline: bool = False) -> Any:
    """`value` unchanged, or a ValueError saying which control character it holds."""
    for text in _texts(value):
        if (problem := control_character(text, multiline=multiline)) is not None:
            raise ValueError(problem)
    return value


PlainText = Annotated[str, AfterValidator(_refuse_controls)]
"""A single-line string outside a body (a query parameter): no control characters either."""


class StrictInput(BaseModel):
    """Request bodies refuse unknown fields, so a typo is an error, not a silent no-op, and
    control characters in any text field (``services.validation.control_character``): none in
    single-line text, only tab and newline in the fields named in MULTILINE."""

    model_config = ConfigDict(extra="forbid")
    MULTILINE: ClassVar[frozenset[str]] = frozenset()

    @field_validator("*", mode="after")
    @classmethod
    def _no_control_characters(cls, value: Any, info: ValidationInfo) -> Any:
        if info.field_name is None or not _holds_text(cls.model_fields[info.field_name].annotation):
            return value  # numbers, ids, sample rows: nothing to walk
        return _refuse_controls(value, multiline=info.field_name in cls.MULTILINE)


class PartialUpdate(StrictInput):
    """A PATCH body: only the fields sent change; null is refused where the column needs a value."""

    NULLABLE: ClassVar[frozenset[str]] = frozenset()

    @model_validator(mode="after")
    def _refuse_nulls(self) -> PartialUpdate:
        for name in self.model_fields_set:
            if getattr(self, name) is None and name not in self.NULLABLE:
                raise ValueError(f"{name} cannot be null; leave it out to keep its value")
        return self
