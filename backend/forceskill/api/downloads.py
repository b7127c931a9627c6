"""The response of an Excel export: its media type and a download name made safe."""

from __future__ import annotations

from fastapi import Response

from forceskill.services.exports.workbook import MEDIA_TYPE
from forceskill.services.text_out import attachment

XLSX_RESPONSE = {200: {"content": {"text/csv": {}, MEDIA_TYPE: {}}}}
"""The OpenAPI note of an export route answering JSON, CSV or a workbook."""


def workbook_response(content: bytes, stem: str) -> Response:
    """``content`` as an .xlsx download named after ``stem`` (neutralised: text_out)."""
    return Response(
        content, media_type=MEDIA_TYPE, headers={"Content-Disposition": attachment(stem, "xlsx")}
    )
