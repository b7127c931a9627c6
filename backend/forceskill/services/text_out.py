"""Text leaving the system, neutralised for where it goes: spreadsheet cells (CSV now, any
Excel writer later) cannot start a formula, so opening an export never runs stored text."""

from __future__ import annotations

# OWASP "CSV Injection": a cell starting with one of these is read as a formula (or, for tab
# and CR, can make the next character start one) by Excel, LibreOffice and Google Sheets.
FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r")


def spreadsheet_cell(value: object) -> object:
    """`value` for a spreadsheet cell: text starting a formula gets a leading apostrophe (shown
    as text, as OWASP recommends); numbers and None pass unchanged, so they stay numbers."""
    if isinstance(value, str) and value.startswith(FORMULA_STARTS):
        return "'" + value
    return value


def spreadsheet_row(values: tuple[object, ...] | list[object]) -> list[object]:
    """Every cell of a row through :func:`spreadsheet_cell`."""
    return [spreadsheet_cell(v) for v in values]
