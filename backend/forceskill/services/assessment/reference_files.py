"""A reference cohort on disk, in the shipped cohort's format, and reference models as JSON.

A cohort directory (or a zip holding the same files at its root, as a research export is)
holds ``forces.csv`` (``trial,incision,sample,force``: one row per sample)
and ``trials.csv`` (``trial,role`` and optionally ``subject,attempt`` and any other columns, plus
one ``expert_<code>`` column per expert: a score on the 0-3 scale or blank). A ``subject``
column names who cut each trial (every row, same rule as a label): the evidence's
leave-subject-out folds need it. Everything is
bounded and checked before any fit starts; a problem is an :class:`InvalidInput` naming the
file and line.
"""

from __future__ import annotations

import csv
import io
import json
import re
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from forceskill.analysis.experts import SCORE_RANGE
from forceskill.analysis.pipeline import CohortTrial, ReferenceModel
from forceskill.services.catalog.profiles import MAX_INCISIONS, check_profile
from forceskill.services.errors import InvalidInput

MAX_FORCES_BYTES = 256 * 2**20
MAX_TRIALS_BYTES = 2**20
MAX_MODEL_BYTES = 64 * 2**20
MAX_TRIALS = 1000
EXPERT_COLUMN = re.compile(r"^expert_([A-Za-z0-9]{1,16})$")
LABEL = re.compile(r"^[A-Za-z0-9][A-Za-z0-9 ._-]{0,63}$")


def _read(path: Path, limit: int) -> str:
    try:
        size = path.stat().st_size
        if size > limit:
            raise InvalidInput(f"{path} is {size} bytes; at most {limit} are read")
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InvalidInput(f"{path} does not exist") from None
    except UnicodeDecodeError:
        raise InvalidInput(f"{path} is not UTF-8 text") from None
    except OSError as exc:
        raise InvalidInput(f"{path} cannot be read: {exc.strerror}") from None


def _read_member(archive: zipfile.ZipFile, path: Path, limit: int) -> str:
    """A file at the root of a zip, by its name, at most `limit` bytes once inflated."""
    try:
        info = archive.getinfo(path.name)
    except KeyError:
        raise InvalidInput(f"{path} does not exist") from None
    if info.file_size > limit:
        raise InvalidInput(f"{path} is {info.file_size} bytes; at most {limit} are read")
    with archive.open(info) as member:
        data = member.read(limit + 1)
    if len(data) > limit:
        raise InvalidInput(f"{path} is larger than {limit} bytes")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise InvalidInput(f"{path} is not UTF-8 text") from None


def _rows(path: Path, text: str, required: tuple[str, ...]) -> tuple[list[str], list]:
    reader = csv.reader(io.StringIO(text.removeprefix("\ufeff")))
    try:
        header = [name.strip() for name in next(reader, [])]
        missing = [name for name in required if name not in header]
        if missing:
            raise InvalidInput(f"{path} lacks the column(s) {', '.join(missing)}")
        if len(set(header)) != len(header):
            raise InvalidInput(f"{path} repeats a column name")
        rows = []
        for cells in reader:
            if not cells:
                continue
            if len(cells) != len(header):
                raise InvalidInput(
                    f"{path} line {reader.line_num}: {len(cells)} cells, expected {len(header)}"
                )
            rows.append((reader.line_num, dict(zip(header, cells, strict=True))))
    except csv.Error as exc:
        raise InvalidInput(f"{path} line {reader.line_num} cannot be read: {exc}") from None
    return header, rows


def _score(path: Path, line: int, column: str, text: str) -> float | None:
    """A cell's 0-3 score (2.4 as given, a whole point as an int) or None for a blank cell."""
    if not text.strip():
        return None
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not SCORE_RANGE[0] <= value <= SCORE_RANGE[1]:  # NaN fails too
        raise InvalidInput(
            f"{path} line {line}: {column} must be a score from {SCORE_RANGE[0]:g} to "
            f"{SCORE_RANGE[1]:g} or blank, got {text!r}"
        )
    return int(value) if value.is_integer() else value


@dataclass(frozen=True)
class CohortFiles:
    """A parsed cohort directory: trials ready for :func:`pipeline.build_reference`."""

    trials: list[CohortTrial]
    experts: list[str]


def _texts(root: Path) -> tuple[str, str]:
    """``trials.csv`` and ``forces.csv`` of a cohort folder or of a ``.zip`` of one."""
    if not (root.suffix.lower() == ".zip" and root.is_file()):
        return (
            _read(root / "trials.csv", MAX_TRIALS_BYTES),
            _read(root / "forces.csv", MAX_FORCES_BYTES),
        )
    try:
        with zipfile.ZipFile(root) as archive:
            return (
                _read_member(archive, root / "trials.csv", MAX_TRIALS_BYTES),
                _read_member(archive, root / "forces.csv", MAX_FORCES_BYTES),
            )
    except (zipfile.BadZipFile, NotImplementedError, OSError) as exc:
        raise InvalidInput(f"{root} cannot be read as a zip archive: {exc}") from None


def read_cohort(directory: str | Path) -> CohortFiles:
    """Parse and check ``forces.csv`` and ``trials.csv`` of a cohort directory or zip."""
    root = Path(directory)
    trials_path, forces_path = root / "trials.csv", root / "forces.csv"
    trials_text, forces_text = _texts(root)
    header, trial_rows = _rows(trials_path, trials_text, ("trial", "role"))
    experts = {m.group(1).upper(): name for name in header if (m := EXPERT_COLUMN.match(name))}
    if len(trial_rows) > MAX_TRIALS:
        raise InvalidInput(f"{trials_path} lists more than {MAX_TRIALS} trials")
    meta: dict[str, tuple[str, dict[str, float | None], str | None]] = {}
    for line, row in trial_rows:
        label = row["trial"].strip()
        if not LABEL.match(label):
            raise InvalidInput(f"{trials_path} line {line}: trial label {label!r} is not valid")
        if label in meta:
            raise InvalidInput(f"{trials_path} line {line}: trial {label} appears twice")
        subject = row["subject"].strip() if "subject" in row else None
        if subject is not None and not LABEL.match(subject):
            raise InvalidInput(f"{trials_path} line {line}: subject {subject!r} is not valid")
        scores = {e: _score(trials_path, line, c, row[c]) for e, c in experts.items()}
        meta[label] = (row["role"].strip().lower()[:32], scores, subject)
    _, force_rows = _rows(forces_path, forces_text, ("trial", "incision", "sample", "force"))
    samples: dict[str, dict[int, dict[int, float]]] = {}
    for line, row in force_rows:
        label = row["trial"].strip()
        if label not in meta:
            raise InvalidInput(f"{forces_path} line {line}: trial {label!r} is not in trials.csv")
        try:
            incision, sample, force = int(row["incision"]), int(row["sample"]), float(row["force"])
        except ValueError:
            raise InvalidInput(
                f"{forces_path} line {line}: incision and sample must be integers, force a number"
            ) from None
        by_incision = samples.setdefault(label, {})
        if incision not in by_incision and len(by_incision) >= MAX_INCISIONS:
            raise InvalidInput(
                f"{forces_path}: trial {label} has more than {MAX_INCISIONS} incisions"
            )
        cut = by_incision.setdefault(incision, {})
        if sample in cut or sample < 0:
            raise InvalidInput(f"{forces_path} line {line}: sample {sample} repeated or negative")
        cut[sample] = force
    trials = []
    for label, (role, scores, subject) in meta.items():
        cuts = samples.get(label)
        if not cuts or len(cuts) < 2:
            raise InvalidInput(f"{forces_path}: trial {label} needs at least 2 incisions")
        profiles = []
        for incision in sorted(cuts):
            indices = sorted(cuts[incision])
            if indices != list(range(len(indices))):
                raise InvalidInput(f"{forces_path}: trial {label} incision {incision} has gaps")
            what = f"{forces_path}: trial {label} incision {incision}"
            profiles.append(check_profile(what, [cuts[incision][i] for i in indices]))
        shortest = min(len(p) for p in profiles)
        array = np.array([p[:shortest] for p in profiles], dtype=float)
        trials.append(CohortTrial(label, role, array, scores, subject))
    return CohortFiles(trials=trials, experts=sorted(experts))


def write_model(model: ReferenceModel, path: str | Path) -> None:
    """Store a reference model as JSON (no NaN: every number is finite)."""
    Path(path).write_text(json.dumps(model.to_dict(), allow_nan=False), encoding="utf-8")


def read_model(path: str | Path) -> ReferenceModel:
    """Load a reference model written by :func:`write_model`."""
    text = _read(Path(path), MAX_MODEL_BYTES)
    try:
        data: Any = json.loads(text)
        return ReferenceModel.from_dict(data)
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise InvalidInput(f"{path} is not a forceskill reference model: {exc}") from None
