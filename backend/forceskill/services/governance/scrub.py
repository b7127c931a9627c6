"""Finding and removing an erased person's identifiers (subject code, account email and name)
in free text and JSON that outlive them: other rows' comments, audit details, job messages,
the provenance and data of reference versions.

A name matches whole, not inside a longer word or code, without regard to ASCII case
("S1" is found in "S1-3" and "s1 cut well", not in "S10"); each match is replaced by the
erasure's placeholder.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from sqlalchemy import ColumnElement, Text, cast, func, or_, select
from sqlalchemy.orm import InstrumentedAttribute, Session

from forceskill.storage.models import (
    AuditEntry,
    Rating,
    ReferenceModel,
    ReferenceReanalysis,
    Trial,
)
from forceskill.storage.models_campaigns import CampaignRating, CampaignRatingRevision
from forceskill.storage.models_criteria import TrialGoal
from forceskill.storage.models_jobs import Job
from forceskill.storage.models_robot import RobotStudy

FREE_TEXT: tuple[InstrumentedAttribute[Any], ...] = (
    AuditEntry.details,
    Job.params,
    Job.result,
    Job.message,
    Job.error,
    ReferenceModel.name,
    ReferenceModel.provenance,
    ReferenceModel.data,
    ReferenceModel.evidence,
    ReferenceReanalysis.failures,
    RobotStudy.name,
    RobotStudy.target,
    RobotStudy.objective_spec,
    Rating.comment,
    CampaignRating.comment,
    CampaignRatingRevision.comment,
    CampaignRatingRevision.reason,
    Trial.notes,
    TrialGoal.text,
    TrialGoal.self_comment,
)
"""The columns where others' rows may name an erased person in text. Keys and names of other
people and things (emails, codes, cohort names) are never rewritten."""


@dataclass(frozen=True)
class Names:
    """What identifies the erased person, and what replaces it."""

    needles: tuple[str, ...]
    placeholder: str

    def patterns(self) -> list[re.Pattern[str]]:
        return [
            re.compile(rf"(?<![0-9A-Za-z]){re.escape(n)}(?![0-9A-Za-z])", re.IGNORECASE)
            for n in self.needles
        ]

    def like_terms(self) -> set[str]:
        """Lower-case LIKE patterns finding candidate rows: each name as typed and as JSON
        escapes it (non-ASCII as \\uXXXX), its LIKE wildcards escaped."""
        terms = set()
        for needle in self.needles:
            for form in (needle, json.dumps(needle)[1:-1]):
                escaped = form.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_")
                terms.add(f"%{escaped.lower()}%")
        return terms


def scrub_text(text: str, patterns: Iterable[re.Pattern[str]], placeholder: str) -> str:
    for pattern in patterns:
        text = pattern.sub(placeholder, text)
    return text


def scrub_value(value: Any, patterns: list[re.Pattern[str]], placeholder: str) -> Any:
    """A JSON value with every string (dict keys included) scrubbed."""
    if isinstance(value, str):
        return scrub_text(value, patterns, placeholder)
    if isinstance(value, list):
        return [scrub_value(v, patterns, placeholder) for v in value]
    if isinstance(value, dict):
        return {
            scrub_text(k, patterns, placeholder): scrub_value(v, patterns, placeholder)
            for k, v in value.items()
        }
    return value


def candidates(column: InstrumentedAttribute[Any], names: Names) -> ColumnElement[bool]:
    """The SQL condition selecting rows whose `column` may name the person (a superset)."""
    text = func.lower(cast(column, Text))
    return or_(*(text.like(term, escape="\\") for term in sorted(names.like_terms())))


def scrub_columns(session: Session, names: Names) -> int:
    """Rewrite every `FREE_TEXT` value that names the person; the number of values changed."""
    if not names.needles:
        return 0
    patterns = names.patterns()
    changed = 0
    for column in FREE_TEXT:
        model = column.class_
        for row in session.scalars(select(model).where(candidates(column, names))):
            value = getattr(row, column.key)
            scrubbed = scrub_value(value, patterns, names.placeholder)
            if scrubbed != value:
                setattr(row, column.key, scrubbed)
                changed += 1
    session.flush()
    return changed
