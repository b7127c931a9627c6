"""Uploaded CSV text as rows of named cells, with one set of refusals for every CSV upload:
a UTF-8 byte-order mark is dropped, the header must hold exactly the expected columns (missing
and unknown ones are named), and a malformed row or an over-long field is an InvalidInput."""

from __future__ import annotations

import csv
import io
from collections.abc import Iterator, Sequence

from forceskill.services.errors import InvalidInput


def csv_rows(text: str, columns: Sequence[str]) -> Iterator[tuple[int, dict[str, str]]]:
    """Yield (line number, {column: cell}) for each non-blank data row of `text`.

    Raises InvalidInput for a missing, unknown or repeated column, a row with another number of
    cells than the header, or text the csv module refuses (a field over its 128 KiB limit, a
    NUL byte, an unterminated quote), naming the line.
    """
    reader = csv.reader(io.StringIO(text.removeprefix("\ufeff")))
    try:
        header = [name.strip() for name in next(reader, [])]
        missing = [name for name in columns if name not in header]
        unknown = [name for name in header if name not in columns]
        repeated = sorted({name for name in header if header.count(name) > 1})
        if missing or unknown or repeated:
            problems = [
                f"lacks the column(s) {', '.join(missing)}" if missing else "",
                f"has unknown column(s) {', '.join(unknown)}" if unknown else "",
                f"repeats the column(s) {', '.join(repeated)}" if repeated else "",
            ]
            raise InvalidInput(
                f"the CSV {'; '.join(p for p in problems if p)}; expected {','.join(columns)}",
                details={"found": header},
            )
        for cells in reader:
            if not cells:
                continue
            if len(cells) != len(header):
                raise InvalidInput(
                    f"CSV line {reader.line_num} has {len(cells)} cells; the header has "
                    f"{len(header)}",
                    details={"line": reader.line_num},
                )
            yield reader.line_num, dict(zip(header, cells, strict=True))
    except csv.Error as exc:
        raise InvalidInput(
            f"CSV line {reader.line_num} cannot be read: {exc}", details={"line": reader.line_num}
        ) from None
