"""An Excel workbook of trials: one sheet each for trials, incisions (one row per sample),
features, predictions with their intervals and ratings; units in the headers.

Numbers are written as numbers, as stored; features and predictions are those of each trial's
newest stored fit on the active reference (a trial without one has no rows there, and the
trials sheet says so). Text that a spreadsheet would read as a formula is written as a string
cell with Excel's quote prefix: shown as the text it is, never evaluated, not even on editing.
"""

from __future__ import annotations

import io
import math
from collections.abc import Iterable, Iterator
from typing import Any

from openpyxl import Workbook
from openpyxl.cell import WriteOnlyCell
from openpyxl.worksheet._write_only import WriteOnlyWorksheet
from sqlalchemy import select
from sqlalchemy.orm import Session

from forceskill.analysis.features import FEATURE_NAMES
from forceskill.services.assessment.stored import stored_analyses
from forceskill.services.errors import PayloadTooLarge
from forceskill.services.text_out import starts_formula
from forceskill.storage.models import ReferenceModel, Trial

MEDIA_TYPE = "application/vnd.openxmlformats-officedocument.spreadsheetml.sheet"
MAX_ROWS = 1_048_576  # an Excel sheet's rows, the header's included
TRIALS_HEADER = (
    "trial", "subject", "cohort", "attempt", "performed on (date)", "status",
    "sample rate (Hz)", "reference force (N)", "calibrated", "incisions",
    "analysed on reference", "notes",
)  # fmt: skip
INCISIONS_HEADER = (
    "trial", "subject", "incision", "excision number", "side", "sample", "time (s)",
    "force (N)", "force (normalised: / reference force)",
)  # fmt: skip
FEATURES_HEADER = (
    "trial", "subject", "reference version",
    *(f"{name} (dimensionless, reference SD units)" for name in FEATURE_NAMES),
)  # fmt: skip
PREDICTIONS_HEADER = (
    "trial", "subject", "reference version", "target", "predicted score (0-3)",
    "interval low (0-3)", "interval high (0-3)", "interval level (coverage, 0-1)",
    "reliable", "predictor", "leave-one-out MAE (score points, 0-3)",
)  # fmt: skip
RATINGS_HEADER = (
    "trial", "subject", "expert", "score (0-3)", "scale min", "scale max",
    "raw score (expert's own scale)", "raw scale max", "comment", "rated at (UTC)",
)  # fmt: skip


def _cells(sheet: WriteOnlyWorksheet, values: Iterable[object]) -> list[object]:
    """A row's cells; text that would start a formula becomes a quote-prefixed string.

    A float is written with the shortest digits that read back as the same double (Python's
    repr): openpyxl writes ``%.16g``, which changes the last bit of some values, and the
    exports hold the API's numbers exactly. It is a number cell whose text is those digits.
    """
    row: list[object] = []
    for value in values:
        if starts_formula(value):
            cell = WriteOnlyCell(sheet, value=value)
            cell.data_type = "s"  # openpyxl took it for a formula
            cell.quotePrefix = True
            row.append(cell)
        elif isinstance(value, float) and math.isfinite(value):
            cell = WriteOnlyCell(sheet, value=repr(value))
            cell.data_type = "n"
            row.append(cell)
        else:
            row.append(value)
    return row


def _sheet(book: Workbook, title: str, header: tuple[str, ...], rows: Iterable[Iterable[object]]):
    sheet = book.create_sheet(title)
    sheet.append(list(header))
    for values in rows:
        sheet.append(_cells(sheet, values))


def _trial_rows(trials: list[Trial], analyses: dict[int, dict[str, Any]]) -> Iterator[tuple]:
    for t in trials:
        analysis = analyses.get(t.id)
        yield (
            t.label, t.subject.code, t.subject.cohort.name, t.attempt, t.performed_on,
            t.status.value, t.sample_rate_hz, t.reference_force_n, t.calibrated,
            len(t.incisions), analysis["reference_version"] if analysis else None, t.notes,
        )  # fmt: skip


def _incision_rows(trials: list[Trial]) -> Iterator[tuple]:
    for t in trials:
        for incision in t.incisions:
            force_n = incision.force_n or [None] * len(incision.force_normalised)
            for sample, (fn, fnorm) in enumerate(
                zip(force_n, incision.force_normalised, strict=True)
            ):
                yield (
                    t.label, t.subject.code, incision.index, incision.excision_number,
                    incision.side.value, sample, sample / incision.sample_rate_hz,
                    None if fn is None else float(fn), float(fnorm),
                )  # fmt: skip


def _feature_rows(trials: list[Trial], analyses: dict[int, dict[str, Any]]) -> Iterator[tuple]:
    for t in trials:
        if (analysis := analyses.get(t.id)) is not None:
            features = analysis["features"]
            yield (t.label, t.subject.code, analysis["reference_version"],
                   *(features[name] for name in FEATURE_NAMES))  # fmt: skip


def _prediction_rows(trials: list[Trial], analyses: dict[int, dict[str, Any]]) -> Iterator[tuple]:
    for t in trials:
        if (analysis := analyses.get(t.id)) is None:
            continue
        for target, answer in sorted(analysis["predictions"].items()):
            yield (
                t.label, t.subject.code, analysis["reference_version"], target,
                answer.get("score"), answer.get("low"), answer.get("high"),
                answer.get("level"), answer.get("reliable"), answer.get("predictor"),
                answer.get("loo_mae"),
            )  # fmt: skip


def _rating_rows(trials: list[Trial]) -> Iterator[tuple]:
    for t in trials:
        for r in sorted(t.ratings, key=lambda r: r.expert.code):
            at = r.created_at.replace(tzinfo=None)  # Excel keeps no offset: stated UTC in header
            yield (t.label, t.subject.code, r.expert.code, r.score, r.scale_min, r.scale_max,
                   r.raw_score, r.raw_scale_max, r.comment, at)  # fmt: skip


def trials_workbook(session: Session, trials: list[Trial]) -> bytes:
    """The workbook of ``trials`` (ordered by subject and label); 413 when its samples would
    not fit in one sheet (the CSV export has no such limit)."""
    ordered = sorted(trials, key=lambda t: (t.subject.code, t.label))
    samples = sum(len(i.force_normalised) for t in ordered for i in t.incisions)
    if samples + 1 > MAX_ROWS:
        raise PayloadTooLarge(
            f"{samples} samples do not fit in one Excel sheet ({MAX_ROWS - 1} rows): "
            "export them with format=csv"
        )
    reference = session.scalar(select(ReferenceModel).where(ReferenceModel.is_active.is_(True)))
    analyses = {} if reference is None else stored_analyses(session, [t.id for t in ordered],
                                                            reference)  # fmt: skip
    book = Workbook(write_only=True)
    _sheet(book, "trials", TRIALS_HEADER, _trial_rows(ordered, analyses))
    _sheet(book, "incisions", INCISIONS_HEADER, _incision_rows(ordered))
    _sheet(book, "features", FEATURES_HEADER, _feature_rows(ordered, analyses))
    _sheet(book, "predictions", PREDICTIONS_HEADER, _prediction_rows(ordered, analyses))
    _sheet(book, "ratings", RATINGS_HEADER, _rating_rows(ordered))
    out = io.BytesIO()
    book.save(out)
    return out.getvalue()
