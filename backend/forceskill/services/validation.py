"""The input rules every way in shares: the REST schemas, the profile uploads and the import of
an export document check codes, numbers, scores and text with these, so they cannot drift apart."""

from __future__ import annotations

import math
import re

from forceskill.services.errors import InvalidInput

CODE_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.-]*$"
MAX_RATE_HZ = 100_000.0
MAX_REFERENCE_FORCE_N = 1_000.0
MAX_ATTEMPT = 10_000
MAX_TEXT = 10_000
MAX_EXPERT_SCALE = 10  # an expert scores whole points 0..scale_max, scale_max <= this
_CODE = re.compile(CODE_PATTERN)


def check_code(what: str, value: object, max_length: int) -> str:
    """A subject/expert/instrument code: 1..max_length characters matching CODE_PATTERN."""
    if not isinstance(value, str) or not 1 <= len(value) <= max_length or not _CODE.match(value):
        raise InvalidInput(
            f"{what} must be 1-{max_length} letters, digits, '_', '.' or '-', "
            f"starting with a letter or digit; got {str(value)[:80]!r}"
        )
    return value


def check_text(what: str, value: object, max_length: int, *, min_length: int = 0) -> str:
    """Free text of min_length..max_length characters."""
    if not isinstance(value, str) or not min_length <= len(value) <= max_length:
        raise InvalidInput(f"{what} must be text of {min_length}-{max_length} characters")
    return value


def finite(value: object) -> float | None:
    """`value` as a float if it is a finite real number (not a bool), else None."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    number = float(value)
    return number if math.isfinite(number) else None


def check_number(
    what: str, value: object, *, gt: float | None = None, le: float | None = None
) -> float:
    """A finite number, greater than `gt` and at most `le` where given."""
    number = finite(value)
    if number is None:
        raise InvalidInput(f"{what} must be a finite number")
    if gt is not None and number <= gt:
        raise InvalidInput(f"{what} must be greater than {gt:g}, got {number:g}")
    if le is not None and number > le:
        raise InvalidInput(f"{what} must be at most {le:g}, got {number:g}")
    return number


def check_int(what: str, value: object, low: int, high: int) -> int:
    """An integer (not a bool) in low..high."""
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise InvalidInput(f"{what} must be an integer from {low} to {high}")
    return value


def check_score(score: float | None, scale_min: float, scale_max: float) -> None:
    """A rating's score lies on its scale, and the scale is a finite, non-empty interval."""
    if finite(scale_min) is None or finite(scale_max) is None:
        raise InvalidInput("scale_min and scale_max must be finite numbers")
    if scale_max <= scale_min:
        raise InvalidInput("scale_max must be greater than scale_min")
    if score is not None and (finite(score) is None or not scale_min <= score <= scale_max):
        raise InvalidInput(f"score {score} is outside the scale {scale_min:g}-{scale_max:g}")
