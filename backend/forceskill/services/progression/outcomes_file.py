"""A researcher's OUTCOMES.csv (a column ``outcome``: 1 a failure, 0 a success, in order) read
into the 0/1 sequence a CUSUM takes, refused with the reason when it cannot be."""

from __future__ import annotations

import csv
import io
from pathlib import Path

from forceskill.services.errors import InvalidInput

MAX_BYTES = 10 * 1024 * 1024
"""Largest outcomes file read (10 MiB: far beyond any trainee's trials)."""

MAX_OUTCOMES = 100_000
"""Most outcomes one chart takes."""


def parse_outcomes(text: str) -> list[int]:
    """The ``outcome`` column of CSV text as 0/1, in row order (other columns are ignored)."""
    reader = csv.DictReader(io.StringIO(text.removeprefix("\ufeff")))
    try:
        header = [name.strip() for name in reader.fieldnames or []]
        if "outcome" not in header:
            raise InvalidInput(
                "the CSV has no column 'outcome' (1 for a failure, 0 for a success)",
                details={"found": header[:50]},
            )
        reader.fieldnames = header
        outcomes: list[int] = []
        for row in reader:
            cell = (row.get("outcome") or "").strip()
            if cell not in ("0", "1"):
                raise InvalidInput(
                    f"CSV line {reader.line_num}: outcome {cell[:20]!r} is not 1 (failure) "
                    "or 0 (success)",
                    details={"line": reader.line_num},
                )
            if len(outcomes) == MAX_OUTCOMES:
                raise InvalidInput(f"the CSV has more than {MAX_OUTCOMES} outcomes")
            outcomes.append(int(cell))
    except csv.Error as exc:
        raise InvalidInput(f"CSV line {reader.line_num} cannot be read: {exc}") from None
    if not outcomes:
        raise InvalidInput("the CSV has no outcomes: it needs at least one row")
    return outcomes


def read_outcomes(path: Path) -> list[int]:
    """:func:`parse_outcomes` of a UTF-8 file of at most :data:`MAX_BYTES`."""
    try:
        with path.open("rb") as handle:
            data = handle.read(MAX_BYTES + 1)
    except OSError as exc:
        raise InvalidInput(f"cannot read {path}: {exc.strerror or exc}") from None
    if len(data) > MAX_BYTES:
        raise InvalidInput(f"{path} is larger than {MAX_BYTES // (1024 * 1024)} MiB")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InvalidInput(f"{path} is not UTF-8 text (byte {exc.start})") from None
    return parse_outcomes(text)
