"""Text leaving the system, neutralised for where it goes: spreadsheet cells (CSV and the Excel
workbooks) cannot start a formula, so opening an export never runs stored text, and a download's
file name carries nothing but safe characters."""

from __future__ import annotations

import re

# OWASP "CSV Injection": a cell starting with one of these is read as a formula (or, for tab
# and CR, can make the next character start one) by Excel, LibreOffice and Google Sheets.
FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r")


UNSAFE_IN_FILENAME = re.compile(r"[^A-Za-z0-9._-]+")
MAX_FILENAME = 80


def starts_formula(value: object) -> bool:
    """Whether ``value`` is text a spreadsheet would read as (or turn into) a formula."""
    return isinstance(value, str) and value.startswith(FORMULA_STARTS)


def spreadsheet_cell(value: object) -> object:
    """`value` for a CSV cell: text starting a formula gets a leading apostrophe (shown
    as text, as OWASP recommends); numbers and None pass unchanged, so they stay numbers."""
    if starts_formula(value):
        return "'" + str(value)
    return value


def attachment(stem: str, extension: str) -> str:
    """A Content-Disposition offering ``<stem>.<extension>`` for download, the stem (from data)
    cut to letters, digits, ``._-`` (every other run one ``_``) and 80 characters."""
    safe = UNSAFE_IN_FILENAME.sub("_", stem).strip("._")[:MAX_FILENAME] or "export"
    return f'attachment; filename="{safe}.{extension}"'


def spreadsheet_row(values: tuple[object, ...] | list[object]) -> list[object]:
    """Every cell of a row through :func:`spreadsheet_cell`."""
    return [spreadsheet_cell(v) for v in values]
