"""The input rules every way in shares: the REST schemas, the profile uploads and the import of
an export document check codes, numbers, scores and text with these, so they cannot drift apart."""

from __future__ import annotations

import math
import re
from collections.abc import Mapping

from forceskill.analysis.features import FEATURE_NAMES, PARAMETER_NAMES
from forceskill.services.errors import InvalidInput

CODE_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.-]*$"
# A scalpel streams at tens to thousands of Hz: below 1 Hz no incision has a shape to fit, and
# 1e-300 Hz made every fitted velocity and feature overflow to Infinity (issue 21 row 1).
MIN_RATE_HZ = 1.0
MAX_RATE_HZ = 100_000.0
# The fixed force trials are normalised against: from a gram-force (0.01 N) to 1 kN.
MIN_REFERENCE_FORCE_N = 0.01
MAX_REFERENCE_FORCE_N = 1_000.0
# A feature or principal component is in standard deviations of the reference cohort: a value
# a million of them away is a broken input or fit, not a measurement.
MAX_ABS_FEATURE = 1e6
MAX_ATTEMPT = 10_000
MAX_TEXT = 10_000
MAX_EXPERT_SCALE = 10  # an expert scores whole points 0..scale_max, scale_max <= this
_CODE = re.compile(CODE_PATTERN)


def check_code(what: str, value: object, max_length: int) -> str:
    """A subject/expert/instrument code: 1..max_length characters matching CODE_PATTERN."""
    if (
        not isinstance(value, str)
        or not 1 <= len(value) <= max_length
        or not _CODE.fullmatch(value)  # fullmatch: "$" alone lets a trailing newline through
    ):
        raise InvalidInput(
            f"{what} must be 1-{max_length} letters, digits, '_', '.' or '-', "
            f"starting with a letter or digit; got {str(value)[:80]!r}"
        )
    return value


def check_text(
    what: str, value: object, max_length: int, *, min_length: int = 0, multiline: bool = False
) -> str:
    """Free text of min_length..max_length characters without control characters (tab and
    newline allowed where `multiline`, as in notes)."""
    if not isinstance(value, str) or not min_length <= len(value) <= max_length:
        raise InvalidInput(f"{what} must be text of {min_length}-{max_length} characters")
    if (problem := control_character(value, multiline=multiline)) is not None:
        raise InvalidInput(f"{what} {problem}")
    return value


# C0 controls, DEL and C1 controls: a CR/LF splits a header or a log line, an ESC drives a
# terminal, a NUL is refused by PostgreSQL; none belongs in a name, a label or a code.
_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f]")
_CONTROL_BUT_LINES = re.compile(r"[\x00-\x08\x0b-\x1f\x7f-\x9f]")


def control_character(value: str, *, multiline: bool = False) -> str | None:
    """Why `value` is refused ("must not contain the control character U+000D ...") or None:
    single-line text (names, labels, codes) has no control character, multi-line text (notes,
    descriptions, comments) only tab and newline."""
    found = (_CONTROL_BUT_LINES if multiline else _CONTROL).search(value)
    if found is None:
        return None
    allowed = " (tab and newline are allowed)" if multiline else ""
    return (
        f"must not contain the control character U+{ord(found.group()):04X} "
        f"(at position {found.start() + 1}){allowed}"
    )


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


def check_rate(what: str, value: object) -> float:
    """A sample rate in MIN_RATE_HZ..MAX_RATE_HZ (every way a rate enters uses this range)."""
    rate = check_number(what, value, le=MAX_RATE_HZ)
    if rate < MIN_RATE_HZ:
        raise InvalidInput(f"{what} must be at least {MIN_RATE_HZ:g} Hz, got {rate:g}")
    return rate


def check_reference_force(what: str, value: object) -> float:
    """A reference force in MIN_REFERENCE_FORCE_N..MAX_REFERENCE_FORCE_N newtons."""
    force = check_number(what, value, le=MAX_REFERENCE_FORCE_N)
    if force < MIN_REFERENCE_FORCE_N:
        raise InvalidInput(f"{what} must be at least {MIN_REFERENCE_FORCE_N:g} N, got {force:g}")
    return force


def non_finite_at(value: object, path: str = "") -> str | None:
    """The path ("features.energy", "fit.means[2]") of the first number in a JSON-like value
    that is not finite (NaN, Infinity); None when all are."""
    if isinstance(value, float):
        return None if math.isfinite(value) else path or "the value"
    if isinstance(value, dict):
        items = ((f"{path}.{k}" if path else str(k), v) for k, v in value.items())
    elif isinstance(value, list | tuple):
        items = ((f"{path}[{i}]", v) for i, v in enumerate(value))
    else:
        return None  # ints, strings, bools, None: nothing non-finite
    return next((found for p, v in items if (found := non_finite_at(v, p)) is not None), None)


def check_finite_tree(what: str, value: object) -> None:
    """Refuse a value to be stored that holds a NaN or an Infinity anywhere, naming where."""
    if (path := non_finite_at(value)) is not None:
        raise InvalidInput(f"{what} holds a non-finite number at {path}")


COORDINATE_NAMES = {
    "parameters": PARAMETER_NAMES,
    "principal_components": ("pc1", "pc2", "pc3"),
    "features": FEATURE_NAMES,
}
"""The numbers of a fit a cohort view places a trial by, per group, each of which it needs."""


def coordinates_problem(coordinates: Mapping[str, object]) -> str | None:
    """What makes a fit's parameters, principal components or features unusable (missing, not
    a finite number, a component or feature beyond MAX_ABS_FEATURE), or None: the rule fits
    are stored by and stored fits are read by, so a row stored before it is caught on reading."""
    for group, names in COORDINATE_NAMES.items():
        values = coordinates.get(group)
        if not isinstance(values, Mapping):
            return f"{group} are missing"
        for name in names:
            number = finite(values.get(name))
            if number is None:
                return f"{group}.{name} is {values.get(name)!r}, not a finite number"
            if group != "parameters" and abs(number) > MAX_ABS_FEATURE:
                return f"{group}.{name} = {number:g} is beyond +-{MAX_ABS_FEATURE:g}"
    return None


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
