"""Export of trials and cohorts as JSON (re-importable unchanged) and CSV, and their import.

The JSON document uses natural keys (cohort name, subject code, trial label, expert code), never
database ids, so an export imported into another database exports back identically. Derived data
(fits, features) is not exported: it is recomputed from the forces.
"""

from __future__ import annotations

import csv
import io
from datetime import date
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from forceskill.services import audit
from forceskill.services.access import Principal, ensure_can_manage_cohort
from forceskill.services.errors import Conflict, InvalidInput
from forceskill.services.trials import excision_of, side_of
from forceskill.storage.models import (
    Cohort,
    Expert,
    Incision,
    Rating,
    Side,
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
        "experts": [{"code": e.code, "name": e.name} for e in experts],
        "trials": [_trial_doc(t) for t in sorted(trials, key=lambda t: t.label)],
    }


def export_csv(trials: list[Trial]) -> str:
    """One row per force sample of every incision of `trials`."""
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
                    (
                        trial.label,
                        trial.subject.code,
                        incision.index,
                        incision.excision_number,
                        incision.side.value,
                        sample,
                        f"{sample / incision.sample_rate_hz:.6f}",
                        "" if fn is None else repr(fn),
                        repr(fnorm),
                    )
                )
    return out.getvalue()


def _require(doc: dict[str, Any], key: str, kind: type) -> Any:
    value = doc.get(key)
    if not isinstance(value, kind):
        raise InvalidInput(f"the export document needs '{key}' as {kind.__name__}")
    return value


def _validate_trial(doc: dict[str, Any], subject_codes: set[str], expert_codes: set[str]) -> None:
    label = doc.get("label")
    if doc.get("subject") not in subject_codes:
        raise InvalidInput(f"trial {label}: subject {doc.get('subject')!r} is not listed")
    for incision in doc.get("incisions", []):
        profile = incision.get("force_normalised")
        if not isinstance(profile, list) or len(profile) < 2:
            raise InvalidInput(f"trial {label}: incision {incision.get('index')} has no profile")
    for rating in doc.get("ratings", []):
        if rating.get("expert") not in expert_codes:
            raise InvalidInput(f"trial {label}: expert {rating.get('expert')!r} is not listed")


def import_document(session: Session, principal: Principal, doc: dict[str, Any]) -> list[Trial]:
    """Create the document's cohort (or reuse one the caller manages), subjects and trials.

    Every trial label must be new (409 otherwise); nothing is written unless all of it is valid.
    """
    principal.require_scope("write")
    principal.require_role(UserRole.ADMIN, UserRole.INSTRUCTOR)
    if doc.get("format") != FORMAT:
        raise InvalidInput(f"not a forceskill export: 'format' must be {FORMAT!r}")
    cohort_doc = _require(doc, "cohort", dict)
    subjects_doc = _require(doc, "subjects", list)
    experts_doc = _require(doc, "experts", list)
    trials_doc = _require(doc, "trials", list)
    subject_codes = {s.get("code") for s in subjects_doc}
    expert_codes = {e.get("code") for e in experts_doc}
    for trial_doc in trials_doc:
        _validate_trial(trial_doc, subject_codes, expert_codes)
        if session.scalar(select(Trial.id).where(Trial.label == trial_doc["label"])):
            raise Conflict(f"a trial labelled {trial_doc['label']!r} already exists")

    cohort = session.scalar(select(Cohort).where(Cohort.name == cohort_doc.get("name")))
    if cohort is None:
        cohort = Cohort(
            name=str(cohort_doc.get("name")),
            description=str(cohort_doc.get("description", "")),
            is_reference=bool(cohort_doc.get("is_reference", False)),
        )
        session.add(cohort)
        session.flush()
        if principal.role is UserRole.INSTRUCTOR:
            from forceskill.services.cohorts import assign_instructor

            assign_instructor(session, principal.user, cohort, principal.user)
    else:
        ensure_can_manage_cohort(session, principal, cohort.id)

    subjects: dict[str, Subject] = {}
    for s in subjects_doc:
        subject = session.scalar(select(Subject).where(Subject.code == s["code"]))
        if subject is None:
            subject = Subject(code=s["code"], cohort_id=cohort.id, role=SubjectRole(s["role"]))
            session.add(subject)
        elif subject.cohort_id != cohort.id:
            raise Conflict(f"subject {s['code']} exists in another cohort")
        subjects[s["code"]] = subject
    experts: dict[str, Expert] = {}
    for e in experts_doc:
        expert = session.scalar(select(Expert).where(Expert.code == e["code"]))
        if expert is None:
            expert = Expert(code=e["code"], name=e.get("name", e["code"]))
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
    """A Trial (with incisions and ratings) from one trial of an export document."""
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
    for position, i in enumerate(incisions, start=1):
        index = int(i.get("index", position))
        trial.incisions.append(
            Incision(
                index=index,
                excision_number=int(i.get("excision_number", excision_of(index))),
                side=Side(i.get("side", side_of(index).value)),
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
