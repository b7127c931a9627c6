"""Export of trials and cohorts as JSON (re-importable unchanged) and CSV, and their import.

The JSON document uses natural keys (cohort name, subject code, the trial's label within its
subject, expert code), never database ids, so an export imported into another database exports
back identically. Derived data (fits, features) is not exported: it is recomputed from the forces.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable
from datetime import date
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from forceskill.services.accounts import audit
from forceskill.services.accounts.access import Principal, can_see_cohort, ensure_can_manage_cohort
from forceskill.services.catalog.cohorts import assign_instructor, name_taken
from forceskill.services.catalog.profiles import MAX_INCISIONS, check_profile
from forceskill.services.catalog.subjects import code_taken
from forceskill.services.catalog.trials import (
    excision_of,
    label_taken,
    side_of,
    subject_has_label,
)
from forceskill.services.errors import Conflict, Forbidden, InvalidInput
from forceskill.services.text_out import spreadsheet_row
from forceskill.services.validation import (
    MAX_ATTEMPT,
    MAX_EXPERT_SCALE,
    MAX_TEXT,
    check_code,
    check_int,
    check_number,
    check_rate,
    check_reference_force,
    check_score,
    check_text,
)
from forceskill.storage.models import (
    Cohort,
    Expert,
    Incision,
    Rating,
    Subject,
    SubjectRole,
    Trial,
    TrialStatus,
    UserRole,
)

FORMAT = "forceskill.export/1"
CSV_HEADER = (
    "trial", "subject", "incision", "excision_number", "side", "sample", "time_s",
    "force_n", "force_normalised",
)  # fmt: skip


def _trial_doc(trial: Trial) -> dict[str, Any]:
    return {
        "label": trial.label,
        "subject": trial.subject.code,
        "attempt": trial.attempt,
        "performed_on": trial.performed_on.isoformat() if trial.performed_on else None,
        "sample_rate_hz": trial.sample_rate_hz,
        "reference_force_n": trial.reference_force_n,
        "calibrated": trial.calibrated,
        "notes": trial.notes,
        "incisions": [
            {
                "index": i.index,
                "excision_number": i.excision_number,
                "side": i.side.value,
                "sample_rate_hz": i.sample_rate_hz,
                "force_n": i.force_n,
                "force_normalised": i.force_normalised,
            }
            for i in trial.incisions
        ],
        "ratings": [
            {
                "expert": r.expert.code,
                "score": r.score,
                "scale_min": r.scale_min,
                "scale_max": r.scale_max,
                "raw_score": r.raw_score,
                "raw_scale_max": r.raw_scale_max,
                "comment": r.comment,
            }
            for r in sorted(trial.ratings, key=lambda r: r.expert.code)
        ],
    }


def export_document(cohort: Cohort, trials: list[Trial]) -> dict[str, Any]:
    """The JSON export of `trials` (all of one cohort) with what is needed to import them."""
    subjects = sorted({t.subject.code: t.subject for t in trials}.values(), key=lambda s: s.code)
    experts = sorted(
        {r.expert.code: r.expert for t in trials for r in t.ratings}.values(),
        key=lambda e: e.code,
    )
    return {
        "format": FORMAT,
        "cohort": {
            "name": cohort.name,
            "description": cohort.description,
            "is_reference": cohort.is_reference,
        },
        "subjects": [{"code": s.code, "role": s.role.value} for s in subjects],
        "experts": [{"code": e.code, "name": e.name, "scale_max": e.scale_max} for e in experts],
        "trials": [_trial_doc(t) for t in sorted(trials, key=lambda t: t.label)],
    }


def export_csv(trials: list[Trial]) -> str:
    """One row per force sample of every incision of `trials`; text cells cannot start a
    formula (`services.text_out`), numbers are written as numbers."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(CSV_HEADER)
    for trial in sorted(trials, key=lambda t: t.label):
        for incision in trial.incisions:
            force_n = incision.force_n or [None] * len(incision.force_normalised)
            for sample, (fn, fnorm) in enumerate(
                zip(force_n, incision.force_normalised, strict=True)
            ):
                writer.writerow(
                    spreadsheet_row(
                        (
                            trial.label,
                            trial.subject.code,
                            incision.index,
                            incision.excision_number,
                            incision.side.value,
                            sample,
                            f"{sample / incision.sample_rate_hz:.6f}",
                            "" if fn is None else float(fn),
                            float(fnorm),
                        )
                    )
                )
    return out.getvalue()


def _require(doc: dict[str, Any], key: str, kind: type) -> Any:
    value = doc.get(key)
    if not isinstance(value, kind):
        raise InvalidInput(f"the export document needs '{key}' as {kind.__name__}")
    return value


def _objects(where: str, value: object) -> list[dict[str, Any]]:
    """`value` as a list of JSON objects, else a 422 naming `where` (never a crash on a list)."""
    if not isinstance(value, list) or not all(isinstance(item, dict) for item in value):
        raise InvalidInput(f"{where} must be a list of objects")
    return value


def _unique(what: str, keys: Iterable[object]) -> None:
    """Refuse a document that lists one thing twice (409, as a second create would get)."""
    seen: set[object] = set()
    for key in keys:
        if key in seen:
            raise Conflict(f"the document lists {what} {key!r} twice")
        seen.add(key)


def _check_incision(where: str, doc: dict[str, Any]) -> None:
    index = check_int(f"{where}: an incision index", doc.get("index"), 1, MAX_INCISIONS)
    where = f"{where} incision {index}"
    excision, side = excision_of(index), side_of(index).value
    if doc.get("excision_number", excision) != excision or doc.get("side", side) != side:
        raise InvalidInput(f"{where}: incision {index} is excision {excision}, {side} side")
    if "sample_rate_hz" in doc:
        check_rate(f"{where}: sample_rate_hz", doc["sample_rate_hz"])
    normalised = check_profile(f"{where} force_normalised", doc.get("force_normalised"))
    if doc.get("force_n") is not None:
        force_n = check_profile(f"{where} force_n", doc["force_n"])
        if len(force_n) != len(normalised):
            raise InvalidInput(
                f"{where}: force_n has {len(force_n)} samples, force_normalised {len(normalised)}"
            )


def _check_rating(where: str, doc: dict[str, Any], expert_codes: set[str]) -> None:
    if not isinstance(doc.get("expert"), str) or doc["expert"] not in expert_codes:
        raise InvalidInput(f"{where}: expert {doc.get('expert')!r} is not listed")
    where = f"{where} rating by {doc['expert']}"
    for key in ("score", "scale_min", "scale_max", "raw_score", "raw_scale_max"):
        if doc.get(key) is not None:
            check_number(f"{where}: {key}", doc[key])
    try:
        check_score(doc.get("score"), doc.get("scale_min", 0.0), doc.get("scale_max", 3.0))
    except InvalidInput as exc:
        raise InvalidInput(f"{where}: {exc.message}") from None
    check_text(f"{where}: comment", doc.get("comment", ""), MAX_TEXT, multiline=True)


def _check_trial(doc: dict[str, Any], subject_codes: set[str], expert_codes: set[str]) -> None:
    where = f"trial {check_text('a trial label', doc.get('label'), 64, min_length=1)}"
    if not isinstance(doc.get("subject"), str) or doc["subject"] not in subject_codes:
        raise InvalidInput(f"{where}: subject {doc.get('subject')!r} is not listed")
    check_int(f"{where}: attempt", doc.get("attempt", 1), 1, MAX_ATTEMPT)
    try:
        if doc.get("performed_on") is not None:
            date.fromisoformat(doc["performed_on"])
    except (TypeError, ValueError):
        raise InvalidInput(f"{where}: performed_on must be a date YYYY-MM-DD or null") from None
    check_rate(f"{where}: sample_rate_hz", doc.get("sample_rate_hz"))
    check_reference_force(f"{where}: reference_force_n", doc.get("reference_force_n"))
    check_text(f"{where}: notes", doc.get("notes", ""), MAX_TEXT, multiline=True)
    incisions = _objects(f"{where}: 'incisions'", doc.get("incisions", []))
    ratings = _objects(f"{where}: 'ratings'", doc.get("ratings", []))
    if len(incisions) > MAX_INCISIONS:
        raise InvalidInput(f"{where}: 'incisions' must be a list of at most {MAX_INCISIONS}")
    for incision in incisions:
        _check_incision(where, incision)
    for rating in ratings:
        _check_rating(where, rating, expert_codes)
    _unique(f"in {where} incision", (i["index"] for i in incisions))
    _unique(f"in {where} a rating by", (r["expert"] for r in ratings))


def validate_document(doc: dict[str, Any]) -> None:
    """Refuse, before anything is written, what the REST routes and uploads would refuse.

    The checks are the ones subject, expert and rating creation and the profile upload use
    (services.validation, services.profiles): codes, finite numbers within range, scores on
    their scale, profile lengths. Listing a code, a subject's label, incision or rating twice
    is a 409.
    """
    if doc.get("format") != FORMAT:
        raise InvalidInput(f"not a forceskill export: 'format' must be {FORMAT!r}")
    cohort = _require(doc, "cohort", dict)
    check_text("the cohort name", cohort.get("name"), 120, min_length=1)
    check_text("the cohort description", cohort.get("description", ""), 5000, multiline=True)
    subjects = _objects("'subjects'", doc.get("subjects"))
    roles = {r.value for r in SubjectRole}
    for subject in subjects:
        code = check_code("a subject code", subject.get("code"), 64)
        if subject.get("role") not in roles:
            raise InvalidInput(f"subject {code}: role must be one of {sorted(roles)}")
    experts = _objects("'experts'", doc.get("experts"))
    for expert in experts:
        code = check_code("an expert code", expert.get("code"), 32)
        check_text(f"expert {code}: name", expert.get("name", code), 120, min_length=1)
        check_int(f"expert {code}: scale_max", expert.get("scale_max", 3), 1, MAX_EXPERT_SCALE)
    trials = _objects("'trials'", doc.get("trials"))
    _unique("subject", (s["code"] for s in subjects))
    _unique("expert", (e["code"] for e in experts))
    subject_codes = {s["code"] for s in subjects}
    expert_codes = {e["code"] for e in experts}
    for trial in trials:
        _check_trial(trial, subject_codes, expert_codes)
    _unique("subject and trial label", ((t["subject"], t["label"]) for t in trials))
    _unique("subject and attempt", ((t["subject"], t.get("attempt", 1)) for t in trials))


def _stored_rows(
    session: Session,
    principal: Principal,
    cohort_doc: dict[str, Any],
    subjects_doc: list[dict[str, Any]],
) -> tuple[Cohort | None, dict[str, Subject]]:
    """The stored cohort the document names (None: new) and its stored subjects by code.

    A name or code held by a cohort the caller may not see, or by a subject of another cohort,
    is refused as creating it would be (the same 409 whoever holds it), never with an id.
    """
    name = str(cohort_doc.get("name"))
    cohort = session.scalar(select(Cohort).where(Cohort.name == name))
    if cohort is not None:
        if not can_see_cohort(session, principal, cohort.id):
            raise name_taken(name)
        ensure_can_manage_cohort(session, principal, cohort.id)
    stored: dict[str, Subject] = {}
    for s in subjects_doc:
        subject = session.scalar(select(Subject).where(Subject.code == s["code"]))
        if subject is not None:
            if cohort is None or subject.cohort_id != cohort.id:
                raise code_taken(s["code"])
            stored[s["code"]] = subject
    return cohort, stored


def _check_against_database(
    session: Session, trials_doc: list[dict[str, Any]], stored: dict[str, Subject]
) -> None:
    """409 for a label or an attempt a `stored` subject already has (a new subject has none)."""
    for doc in trials_doc:
        subject, attempt = stored.get(doc["subject"]), doc.get("attempt", 1)
        if subject is not None and subject_has_label(session, subject.id, doc["label"]):
            raise label_taken(doc["label"])
        if subject is not None and session.scalar(
            select(Trial.id).where(Trial.subject_id == subject.id, Trial.attempt == attempt)
        ):
            raise Conflict(f"subject {subject.code} already has attempt {attempt}")


def import_document(session: Session, principal: Principal, doc: dict[str, Any]) -> list[Trial]:
    """Create the document's cohort (or reuse one the caller manages), subjects and trials.

    The document is validated whole first (`validate_document`); a cohort name the caller does
    not manage, a subject code of another cohort, and a trial label or an attempt an existing
    subject already has are refused (409, as creating that row would answer); nothing is
    written unless all of it is valid.
    """
    principal.require_scope("write")
    principal.require_role(UserRole.ADMIN, UserRole.INSTRUCTOR)
    validate_document(doc)
    cohort_doc, subjects_doc, experts_doc, trials_doc = (
        doc["cohort"], doc["subjects"], doc["experts"], doc["trials"]
    )  # fmt: skip
    if cohort_doc.get("is_reference") and principal.role is not UserRole.ADMIN:
        # a reference cohort is the site's own data (no learner statements are sent for it)
        raise Forbidden(
            "only an admin may import a cohort marked is_reference (the site's reference "
            "data); import it with is_reference false"
        )
    cohort, stored = _stored_rows(session, principal, cohort_doc, subjects_doc)
    _check_against_database(session, trials_doc, stored)

    if cohort is None:
        cohort = Cohort(
            name=str(cohort_doc.get("name")),
            description=str(cohort_doc.get("description", "")),
            is_reference=bool(cohort_doc.get("is_reference", False)),
        )
        session.add(cohort)
        session.flush()
        if principal.role is UserRole.INSTRUCTOR:
            assign_instructor(session, principal.user, cohort, principal.user)

    subjects: dict[str, Subject] = {}
    for s in subjects_doc:
        subject = stored.get(s["code"])
        if subject is None:
            subject = Subject(code=s["code"], cohort_id=cohort.id, role=SubjectRole(s["role"]))
            session.add(subject)
        subjects[s["code"]] = subject
    experts: dict[str, Expert] = {}
    for e in experts_doc:
        expert = session.scalar(select(Expert).where(Expert.code == e["code"]))
        if expert is None:
            expert = Expert(
                code=e["code"], name=e.get("name", e["code"]), scale_max=e.get("scale_max", 3)
            )
            session.add(expert)
        experts[e["code"]] = expert
    session.flush()

    created = []
    for t in trials_doc:
        trial = build_trial(t, subjects[t["subject"]], experts)
        session.add(trial)
        created.append(trial)
    session.flush()
    audit.record(session, principal.user, "import", "cohort", cohort.id, trials=len(created))
    return created


def build_trial(doc: dict[str, Any], subject: Subject, experts: dict[str, Expert]) -> Trial:
    """A Trial (with incisions and ratings) from one trial of a validated export document."""
    performed = doc.get("performed_on")
    incisions = doc.get("incisions", [])
    trial = Trial(
        label=doc["label"],
        subject=subject,
        attempt=int(doc.get("attempt", 1)),
        performed_on=date.fromisoformat(performed) if performed else None,
        status=TrialStatus.COMPLETE if incisions else TrialStatus.RECORDING,
        sample_rate_hz=float(doc["sample_rate_hz"]),
        reference_force_n=float(doc["reference_force_n"]),
        calibrated=bool(doc.get("calibrated", True)),
        notes=str(doc.get("notes", "")),
    )
    for i in incisions:
        index = i["index"]
        trial.incisions.append(
            Incision(
                index=index,
                excision_number=excision_of(index),
                side=side_of(index),
                sample_rate_hz=float(i.get("sample_rate_hz", trial.sample_rate_hz)),
                force_n=i.get("force_n"),
                force_normalised=[float(v) for v in i["force_normalised"]],
            )
        )
    for r in doc.get("ratings", []):
        trial.ratings.append(
            Rating(
                expert=experts[r["expert"]],
                score=r.get("score"),
                scale_min=float(r.get("scale_min", 0.0)),
                scale_max=float(r.get("scale_max", 3.0)),
                raw_score=r.get("raw_score"),
                raw_scale_max=r.get("raw_scale_max"),
                comment=str(r.get("comment", "")),
            )
        )
    return trial
