"""The research export: a Frictionless Data Package of the subjects who consented to research.

Who is in it: subjects whose recorded consent (`services.consent.consent`) includes research,
and the shipped cohort's published subjects (published, so consented), among the subjects the
caller may see (every subject for the command line's operator), of one cohort or all. Of their
trials, those with at least two incisions that are no longer recording (a fit needs two).

What it holds (`research_schema`): subjects, trials (day offset, fitted parameters and
features of each trial's newest fit on the active reference, one score column per rater),
incisions, forces (the samples the fit reads, normalised and in newtons) and ratings. Subjects,
trials, cohorts and raters get keys drawn at random for each export, so two exports cannot be
joined on them; names, codes, e-mails, labels, notes, comments, goals and any other free text
are left out, and so is video. Calendar dates become days from the subject's first exported
trial. ``trials.csv`` and ``forces.csv`` are laid out as the shipped cohort's, so
`forceskill reference build` reads the package folder (or its zip) as a cohort.

Every cell is written by this module from numbers, enums and its own keys: no stored text
reaches the files, so none needs neutralising for spreadsheets.
"""

from __future__ import annotations

import csv
import io
import json
import math
import secrets
import shutil
import tempfile
import zipfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from datetime import date
from pathlib import Path
from typing import Any, TextIO

from sqlalchemy import ColumnElement, String, and_, cast, func, or_, select
from sqlalchemy.orm import Session

from forceskill import reference_data
from forceskill.analysis.features import FEATURE_NAMES, PARAMETER_NAMES
from forceskill.services.accounts.access import Principal, can_see_cohort, subject_visibility
from forceskill.services.assessment.reference_cohort import REFERENCE_COHORT
from forceskill.services.assessment.stored import stored_analyses, unusable_reason
from forceskill.services.consent.consent import research_consented
from forceskill.services.errors import NotFound, PayloadTooLarge
from forceskill.services.exports import research_schema as schema
from forceskill.storage.models import (
    Cohort,
    Incision,
    Rating,
    ReferenceModel,
    Subject,
    Trial,
    TrialStatus,
)
from forceskill.storage.models_media import SubjectConsent

MAX_API_FORCE_TEXT = 64 * 2**20
"""Most stored force text (JSON characters, about 20 a sample) one API export reads: some
three million samples, a zip of tens of MB built in the request. Larger: the command line."""
BATCH = 200
"""Trials whose incisions are loaded at once (the command line's memory stays bounded)."""
MEDIA_TYPE = "application/zip"
LICENSE_FILE = "LICENSE-reference-cohort.txt"
_KEY_LETTERS = "bcdfghjkmnpqrstvwxz"
"""Consonants: a key spells no word and holds no digit, so it never reads as a date."""


def _draw(prefix: str, taken: set[str]) -> str:
    while True:
        key = prefix + "".join(secrets.choice(_KEY_LETTERS) for _ in range(10))
        if key not in taken:
            taken.add(key)
            return key


class Keys:
    """This export's random keys, one per database row and kind, never reused across kinds."""

    def __init__(self) -> None:
        self._taken: set[str] = set()
        self._keys: dict[tuple[str, int], str] = {}

    def of(self, kind: str, ident: int) -> str:
        prefix = "r" if kind == "rater" else f"{kind[0]}-"
        if (kind, ident) not in self._keys:
            self._keys[kind, ident] = _draw(prefix, self._taken)
        return self._keys[kind, ident]


def _published_codes() -> frozenset[str]:
    return frozenset(t.subject for t in reference_data.load_trials())


def _consented() -> ColumnElement[bool]:
    """SQL condition on `Subject`: research consent recorded, or a published subject of the
    shipped cohort whose consent no one recorded as refused (a subject a site added to that
    cohort needs its own consent)."""
    shipped = select(Cohort.id).where(Cohort.name == REFERENCE_COHORT, Cohort.is_reference)
    refused = select(SubjectConsent.subject_id).where(SubjectConsent.research.is_(False))
    published = and_(
        Subject.cohort_id.in_(shipped),
        Subject.code.in_(sorted(_published_codes())),
        Subject.id.not_in(refused),
    )
    return or_(research_consented(), published)


@dataclass(frozen=True)
class Selection:
    """What an export holds: its subjects' ids and their exportable trials' ids, in order."""

    subject_ids: list[int]
    trial_ids: list[int]
    published: bool


def select_research(session: Session, principal: Principal | None, cohort: str | None) -> Selection:
    """The consented subjects (of `cohort`, by name) `principal` may see, None: every one.

    A cohort that does not exist or that the caller may not see is the same 404."""
    condition = _consented()
    if principal is not None:
        condition = and_(condition, subject_visibility(principal))
    if cohort is not None:
        found = session.scalar(select(Cohort.id).where(Cohort.name == cohort))
        hidden = principal is not None and not can_see_cohort(session, principal, found or 0)
        if found is None or hidden:
            raise NotFound(f"no cohort named {cohort!r}")
        condition = and_(condition, Subject.cohort_id == found)
    subjects = select(Subject.id).where(condition)
    subject_ids = list(session.scalars(subjects.order_by(Subject.id)))
    incisions = (
        select(func.count(Incision.id)).where(Incision.trial_id == Trial.id).scalar_subquery()
    )
    trial_ids = list(
        session.scalars(
            select(Trial.id)
            .where(
                Trial.subject_id.in_(subjects),
                Trial.status != TrialStatus.RECORDING,
                incisions >= 2,
            )
            .order_by(Trial.id)
        )
    )
    shipped = select(Cohort.id).where(Cohort.name == REFERENCE_COHORT, Cohort.is_reference)
    published = bool(
        subject_ids
        and session.scalar(
            select(func.count(Subject.id)).where(condition, Subject.cohort_id.in_(shipped))
        )
    )
    return Selection(subject_ids, trial_ids, published)


def check_api_size(session: Session, selection: Selection, limit: int = MAX_API_FORCE_TEXT) -> None:
    """413 before anything is read when the export's stored forces exceed `limit` characters
    (one request's worth), counted a batch of trials at a time."""
    length = func.coalesce(func.sum(func.length(cast(Incision.force_normalised, String))), 0)
    stored = 0
    for batch in _batches(selection.trial_ids):
        stored += session.scalar(select(length).where(Incision.trial_id.in_(batch))) or 0
        if stored > limit:
            break
    if stored > limit:
        raise PayloadTooLarge(
            f"the export's stored forces exceed the {limit} characters one request builds: "
            "run `forceskill export research OUT` on the server"
        )


def _number(value: Any) -> float | None:
    return float(value) if isinstance(value, int | float) and math.isfinite(value) else None


def _cell(value: Any) -> Any:
    """A CSV cell: blank for None, ``true``/``false``, floats as their shortest repr."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value) if isinstance(value, float) else value


class _Tables:
    """The five CSV files of a package folder, open for writing."""

    def __init__(self, folder: Path, raters: list[str]) -> None:
        self._handles: dict[str, TextIO] = {}
        self.writers: dict[str, Any] = {}
        for name in schema.TABLES:
            handle = (folder / f"{name}.csv").open("w", encoding="utf-8", newline="")
            self._handles[name] = handle
            self.writers[name] = csv.writer(handle, lineterminator="\n")
        headers = schema.HEADERS | {"trials": schema.trials_header(raters)}
        for name, header in headers.items():
            self.writers[name].writerow(header)

    def row(self, table: str, values: list[Any]) -> None:
        self.writers[table].writerow([_cell(v) for v in values])

    def close(self) -> None:
        for handle in self._handles.values():
            handle.close()


def _trial_day(trial: Trial) -> date:
    return trial.performed_on or trial.created_at.date()


def _batches(ids: list[int]) -> Iterator[list[int]]:
    for start in range(0, len(ids), BATCH):
        yield ids[start : start + BATCH]


def write_folder(
    session: Session, selection: Selection, folder: Path, progress: Callable[[str], None] | None
) -> dict[str, Any]:
    """Write the package into `folder` (existing, empty); returns its descriptor."""
    keys = Keys()
    reference = session.scalar(select(ReferenceModel).where(ReferenceModel.is_active.is_(True)))
    expert_ids: set[int] = set()
    for batch in _batches(selection.trial_ids):
        rated = select(Rating.expert_id).where(Rating.trial_id.in_(batch)).distinct()
        expert_ids.update(session.scalars(rated))
    raters = sorted(keys.of("rater", e) for e in sorted(expert_ids))
    tables = _Tables(folder, raters)
    try:
        for batch in _batches(selection.subject_ids):
            subjects = session.execute(
                select(Subject.id, Subject.cohort_id, Subject.role)
                .where(Subject.id.in_(batch))
                .order_by(Subject.id)
            )
            for subject_id, cohort_id, role in subjects:
                cohort = keys.of("cohort", cohort_id)
                tables.row("subjects", [keys.of("subject", subject_id), cohort, role.value])
        firsts = _first_days(session, selection.trial_ids)
        done = 0
        for batch in _batches(selection.trial_ids):
            _write_batch(session, tables, keys, batch, firsts, reference, raters)
            done += len(batch)
            if progress is not None:
                progress(f"{done}/{len(selection.trial_ids)} trials written")
    finally:
        tables.close()
    package = schema.descriptor(
        raters, reference.version if reference else None, published=selection.published
    )
    if selection.published:
        shutil.copyfile(reference_data.data_dir() / "LICENSE", folder / LICENSE_FILE)
    (folder / "datapackage.json").write_text(
        json.dumps(package, indent=2, allow_nan=False) + "\n", encoding="utf-8"
    )
    return package


def _first_days(session: Session, trial_ids: list[int]) -> dict[int, date]:
    """Each subject's first day among the exported trials (performed, else recorded)."""
    firsts: dict[int, date] = {}
    for batch in _batches(trial_ids):
        rows = session.execute(
            select(Trial.subject_id, Trial.performed_on, Trial.created_at).where(
                Trial.id.in_(batch)
            )
        )
        for subject_id, performed, created in rows:
            day = performed or created.date()
            firsts[subject_id] = min(firsts.get(subject_id, day), day)
    return firsts


def _write_batch(
    session: Session,
    tables: _Tables,
    keys: Keys,
    batch: list[int],
    firsts: dict[int, date],
    reference: ReferenceModel | None,
    raters: list[str],
) -> None:
    """The rows of one batch of trials in every table but subjects; incisions and ratings are
    read as plain rows (no objects kept in the caller's session)."""
    trials = session.execute(
        select(Trial, Subject.role).join(Subject).where(Trial.id.in_(batch)).order_by(Trial.id)
    ).all()
    incisions: dict[int, list[Any]] = {}
    for row in session.execute(
        select(Incision.trial_id, Incision.index, Incision.excision_number, Incision.side,
               Incision.sample_rate_hz, Incision.force_n, Incision.force_normalised)
        .where(Incision.trial_id.in_(batch)).order_by(Incision.trial_id, Incision.index)
    ):  # fmt: skip
        incisions.setdefault(row.trial_id, []).append(row)
    ratings: dict[int, list[Any]] = {}
    for row in session.execute(
        select(Rating.trial_id, Rating.expert_id, Rating.score, Rating.scale_min,
               Rating.scale_max, Rating.raw_score, Rating.raw_scale_max)
        .where(Rating.trial_id.in_(batch))
    ):  # fmt: skip
        ratings.setdefault(row.trial_id, []).append(row)
    analyses = {} if reference is None else stored_analyses(session, batch, reference)
    for trial, role in trials:
        key = keys.of("trial", trial.id)
        analysis = analyses.get(trial.id)
        if analysis is not None and unusable_reason(analysis) is not None:
            analysis = None
        parameters = (analysis or {}).get("parameters", {})
        features = (analysis or {}).get("features", {})
        rated = sorted(ratings.get(trial.id, []), key=lambda r: keys.of("rater", r.expert_id))
        scores = {keys.of("rater", r.expert_id): _number(r.score) for r in rated}
        cuts = incisions.get(trial.id, [])
        tables.row("trials", [
            key, keys.of("subject", trial.subject_id), role.value, trial.attempt,
            (_trial_day(trial) - firsts[trial.subject_id]).days, float(trial.sample_rate_hz),
            float(trial.reference_force_n), bool(trial.calibrated), len(cuts),
            *(_number(parameters.get(name)) for name in PARAMETER_NAMES),
            *(_number(features.get(name)) for name in FEATURE_NAMES),
            *(scores.get(r) for r in raters),
        ])  # fmt: skip
        for cut in cuts:
            rate, n = float(cut.sample_rate_hz), len(cut.force_normalised)
            tables.row("incisions", [key, cut.index, cut.excision_number, cut.side.value, n,
                                     rate])  # fmt: skip
            newtons = cut.force_n if trial.calibrated and cut.force_n else [None] * n
            for sample, (force, force_n) in enumerate(
                zip(cut.force_normalised, newtons, strict=True)
            ):
                tables.row("forces", [key, cut.index, sample, sample / rate, float(force),
                                      None if force_n is None else float(force_n)])  # fmt: skip
        for r in rated:
            tables.row("ratings", [
                key, keys.of("rater", r.expert_id), _number(r.score), float(r.scale_min),
                float(r.scale_max), _number(r.raw_score), _number(r.raw_scale_max),
            ])  # fmt: skip


def write_zip(folder: Path, out: io.BufferedIOBase | Path) -> None:
    """The package folder's files at the root of a zip archive (deflated)."""
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for path in sorted(folder.iterdir()):
            archive.write(path, path.name)


def export_research(
    session: Session,
    selection: Selection,
    out: Path,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Write the package to `out`, a new folder or a ``.zip`` archive of the same files; it is
    made beside `out` and renamed into place, so `out` never holds half a package."""
    partial = out.with_name(out.name + ".partial")
    with tempfile.TemporaryDirectory(prefix="forceskill-research-") as scratch:
        folder = Path(scratch) / "package"
        folder.mkdir()
        package = write_folder(session, selection, folder, progress)
        if out.suffix.lower() == ".zip":
            write_zip(folder, partial)
        else:
            shutil.copytree(folder, partial)
        partial.rename(out)
    return package


def research_zip(session: Session, principal: Principal, cohort: str | None) -> bytes:
    """The API's export: the zip's bytes, for what `principal` may see (413 when too big)."""
    selection = select_research(session, principal, cohort)
    check_api_size(session, selection)
    with tempfile.TemporaryDirectory(prefix="forceskill-research-") as scratch:
        write_folder(session, selection, Path(scratch), None)
        buffer = io.BytesIO()
        write_zip(Path(scratch), buffer)
    return buffer.getvalue()
