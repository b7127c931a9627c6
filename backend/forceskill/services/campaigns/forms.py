"""Rating forms: OSATS, the thesis' scales, and site-defined forms, each versioned.

A form is items scored on whole points ``min..max`` with anchors (the text of some points). The
built-in forms live here in code, version 1 each; a change to one would be a new version beside
the old, never an edit. A site form is stored (``rating_form``); saving a key again stores the
next version. A campaign and every rating keep the key and version they were given on.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from forceskill import reference_data
from forceskill.services.accounts import audit
from forceskill.services.accounts.access import Principal
from forceskill.services.errors import Conflict, InvalidInput, NotFound
from forceskill.services.validation import check_int, check_text
from forceskill.storage.models import UserRole
from forceskill.storage.models_campaigns import RatingForm

MAX_ITEMS = 30
MAX_SCORE = 9
"""Points run within 0-9, so every point has its digit key on the rater's page."""
MAX_ANCHOR = 300
KEY_PATTERN = re.compile(r"[a-z][a-z0-9_]{0,31}")
BUILT_IN = ("osats", "thesis", "thesis_rubric")


@dataclass(frozen=True)
class FormItem:
    """One scored item: whole points ``low..high``; ``anchors`` maps some points to their text."""

    key: str
    label: str
    low: int
    high: int
    anchors: tuple[tuple[int, str], ...]

    def to_dict(self) -> dict[str, Any]:
        return {
            "key": self.key,
            "label": self.label,
            "min": self.low,
            "max": self.high,
            "anchors": [{"value": v, "text": t} for v, t in self.anchors],
        }


@dataclass(frozen=True)
class Form:
    """One version of a form."""

    key: str
    version: int
    name: str
    description: str
    items: tuple[FormItem, ...]
    built_in: bool

    def item(self, key: str) -> FormItem | None:
        return next((i for i in self.items if i.key == key), None)

    @property
    def total_range(self) -> tuple[int, int]:
        """Lowest and highest total score (the sum of every item)."""
        return sum(i.low for i in self.items), sum(i.high for i in self.items)

    def to_dict(self) -> dict[str, Any]:
        low, high = self.total_range
        return {
            "key": self.key,
            "version": self.version,
            "name": self.name,
            "description": self.description,
            "built_in": self.built_in,
            "items": [i.to_dict() for i in self.items],
            "total_min": low,
            "total_max": high,
        }


def _osats(key: str, label: str, one: str, three: str, five: str) -> FormItem:
    return FormItem(key, label, 1, 5, ((1, one), (3, three), (5, five)))


OSATS = Form(
    key="osats",
    version=1,
    name="OSATS global rating scale",
    description=(
        "Objective Structured Assessment of Technical Skill, the global rating scale of Martin "
        "et al. (1997, Br J Surg 84:273-278): 7 items scored 1-5, anchored at 1, 3 and 5."
    ),
    items=(
        _osats(
            "respect_for_tissue",
            "Respect for tissue",
            "Frequently used unnecessary force on tissue or caused damage by inappropriate use "
            "of instruments",
            "Careful handling of tissue but occasionally caused inadvertent damage",
            "Consistently handled tissues appropriately with minimal damage",
        ),
        _osats(
            "time_and_motion",
            "Time and motion",
            "Many unnecessary moves",
            "Efficient time/motion but some unnecessary moves",
            "Economy of movement and maximum efficiency",
        ),
        _osats(
            "instrument_handling",
            "Instrument handling",
            "Repeatedly makes tentative or awkward moves with instruments",
            "Competent use of instruments although occasionally appeared stiff or awkward",
            "Fluid moves with instruments and no awkwardness",
        ),
        _osats(
            "knowledge_of_instruments",
            "Knowledge of instruments",
            "Frequently asked for the wrong instrument or used an inappropriate instrument",
            "Knew the names of most instruments and used appropriate instrument for the task",
            "Obviously familiar with the instruments required and their names",
        ),
        _osats(
            "use_of_assistants",
            "Use of assistants",
            "Consistently placed assistants poorly or failed to use assistants",
            "Good use of assistants most of the time",
            "Strategically used assistant to the best advantage at all times",
        ),
        _osats(
            "flow_of_operation",
            "Flow of operation and forward planning",
            "Frequently stopped operating or needed to discuss next move",
            "Demonstrated ability for forward planning with steady progression of operative "
            "procedure",
            "Obviously planned course of operation with effortless flow from one move to the next",
        ),
        _osats(
            "knowledge_of_procedure",
            "Knowledge of specific procedure",
            "Deficient knowledge. Needed specific instruction at most operative steps",
            "Knew all important aspects of the operation",
            "Demonstrated familiarity with all aspects of the operation",
        ),
    ),
    built_in=True,
)

THESIS = Form(
    key="thesis",
    version=1,
    name="Thesis proficiency score (0-3)",
    description=(
        "The reference cohort's scale (thesis 5.5, Table A.1): overall proficiency of the "
        "excision from 0, the poorest performance, to 3, the best; criteria the rater's own."
    ),
    items=(
        FormItem(
            "proficiency",
            "Overall proficiency",
            0,
            3,
            ((0, "Poorest performance"), (3, "Best performance")),
        ),
    ),
    built_in=True,
)

THESIS_RUBRIC = Form(
    key="thesis_rubric",
    version=1,
    name="Thesis rubric of expert B (0-5)",
    description="The 0-5 rubric one expert of the reference cohort scored on (thesis Table A.3).",
    items=(FormItem("rubric", "Scalpel technique", 0, 5, reference_data.load_rubric()),),
    built_in=True,
)

BUILT_IN_FORMS = {f.key: f for f in (OSATS, THESIS, THESIS_RUBRIC)}


def _stored(row: RatingForm) -> Form:
    items = tuple(
        FormItem(
            i["key"],
            i["label"],
            int(i["min"]),
            int(i["max"]),
            tuple((int(a["value"]), str(a["text"])) for a in i["anchors"]),
        )
        for i in row.items
    )
    return Form(row.key, row.version, row.name, row.description, items, built_in=False)


def get_form(session: Session, key: str, version: int | None = None) -> Form:
    """A form by key, its newest version unless ``version`` is given; 404 when there is none."""
    if key in BUILT_IN_FORMS:
        form = BUILT_IN_FORMS[key]
        if version not in (None, form.version):
            raise NotFound(f"no version {version} of form {key!r}")
        return form
    stmt = select(RatingForm).where(RatingForm.key == key)
    stmt = stmt.where(RatingForm.version == version) if version is not None else stmt
    row = session.scalar(stmt.order_by(RatingForm.version.desc()).limit(1))
    if row is None:
        raise NotFound(f"no form {key!r}" + (f" version {version}" if version else ""))
    return _stored(row)


def list_forms(session: Session, principal: Principal) -> list[Form]:
    """The built-in forms, then the newest version of every site form, by key (instructors
    and admins, who make campaigns)."""
    principal.require_role(UserRole.ADMIN, UserRole.INSTRUCTOR)
    newest = (
        select(RatingForm.key, func.max(RatingForm.version).label("version"))
        .group_by(RatingForm.key)
        .subquery()
    )
    rows = session.scalars(
        select(RatingForm)
        .join(newest, (RatingForm.key == newest.c.key) & (RatingForm.version == newest.c.version))
        .order_by(RatingForm.key)
    )
    return [*BUILT_IN_FORMS.values(), *(_stored(r) for r in rows)]


def _check_item(index: int, raw: dict[str, Any]) -> dict[str, Any]:
    """A site form's item, checked: key, label, a whole scale of 2+ points within 0-9, anchors
    on it."""
    where = f"items[{index}]"
    key = raw.get("key")
    if not isinstance(key, str) or not KEY_PATTERN.fullmatch(key):
        raise InvalidInput(f"{where}.key must be 1-32 lower-case letters, digits or '_'")
    check_text(f"{where}.label", raw.get("label"), 120, min_length=1)
    low = check_int(f"{where}.min", raw.get("min"), 0, MAX_SCORE - 1)
    high = check_int(f"{where}.max", raw.get("max"), low + 1, MAX_SCORE)
    anchors = []
    for a in raw.get("anchors", []):
        value = check_int(f"{where} anchor value", a.get("value"), low, high)
        text = check_text(f"{where} anchor text", a.get("text"), MAX_ANCHOR, min_length=1)
        anchors.append({"value": value, "text": text})
    if len({a["value"] for a in anchors}) != len(anchors):
        raise InvalidInput(f"{where} anchors each point at most once")
    anchors.sort(key=lambda a: a["value"])
    return {"key": key, "label": raw["label"], "min": low, "max": high, "anchors": anchors}


def create_form(
    session: Session,
    principal: Principal,
    *,
    key: str,
    name: str,
    description: str,
    items: list[dict[str, Any]],
) -> Form:
    """Store a site form, or the next version of one (instructors and admins); audited."""
    principal.require_role(UserRole.ADMIN, UserRole.INSTRUCTOR)
    if not KEY_PATTERN.fullmatch(key):
        raise InvalidInput("key must be 1-32 lower-case letters, digits or '_', from a letter")
    if key in BUILT_IN_FORMS:
        raise Conflict(f"{key!r} is a built-in form; choose another key")
    if not 1 <= len(items) <= MAX_ITEMS:
        raise InvalidInput(f"a form has 1 to {MAX_ITEMS} items")
    checked = [_check_item(i, item) for i, item in enumerate(items)]
    if len({i["key"] for i in checked}) != len(checked):
        raise InvalidInput("item keys must differ")
    latest = session.scalar(select(func.max(RatingForm.version)).where(RatingForm.key == key))
    row = RatingForm(
        key=key,
        version=(latest or 0) + 1,
        name=name,
        description=description,
        items=checked,
        created_by_id=principal.user.id,
    )
    session.add(row)
    session.flush()
    audit.record(session, principal.user, "create", "rating_form", row.id, key=key,
                 version=row.version, items=[i["key"] for i in checked])  # fmt: skip
    return _stored(row)


def check_scores(form: Form, scores: dict[str, object], *, final: bool) -> dict[str, int]:
    """Scores named by the form's item keys, each a whole point on its item's scale; a final
    rating scores every item (422 naming what is wrong)."""
    checked: dict[str, int] = {}
    for key, value in scores.items():
        item = form.item(key)
        if item is None:
            raise InvalidInput(f"{key[:40]!r} is not an item of form {form.key} v{form.version}")
        if value is None:
            continue
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
            or not float(value).is_integer()
        ):
            raise InvalidInput(f"{key} must be a whole point from {item.low} to {item.high}")
        if not item.low <= value <= item.high:
            raise InvalidInput(
                f"{key} = {value:g} is off the scale {item.low}-{item.high}",
                details={"item": key, "min": item.low, "max": item.high},
            )
        checked[key] = int(value)
    missing_items = [i.key for i in form.items if i.key not in checked]
    if final and missing_items:
        raise InvalidInput(
            f"a final rating scores every item; missing: {', '.join(missing_items)}",
            details={"missing": missing_items},
        )
    return checked
