"""A site for the research export tests: the shipped cohort fitted on its reference, and one
trainee whose name, code, e-mail, labels, notes and comment are distinctive enough to search
every exported file for, with two fitted, rated trials on set calendar dates.

Fits are computed once per process per distinct profiles (`fitting.profiles_digest`) and stored
through `fitting.store_fit`, as every fit is; each test's rows are its own.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from dataclasses import dataclass
from datetime import date
from pathlib import Path
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from forceskill import reference_data
from forceskill.services.assessment import fitting
from forceskill.services.assessment.reference_cohort import import_reference
from forceskill.services.catalog.trials import excision_of, side_of
from forceskill.storage.models import (
    Cohort,
    Incision,
    Rating,
    Subject,
    SubjectRole,
    Trial,
    TrialStatus,
    UserRole,
)
from tests import factories

NAME = "=Quillon Vexmoor-Thistlewaite"
CODE = "QVX-7731-ZEBRINE"
EMAIL = "quillon.vexmoor@research-export.test"
LABELS = ("QVX-FIRST-SITTING", "QVX-SECOND-SITTING")
NOTES = "Vexmoor's private note about the sitting"
COMMENT = "Thistlewaite cut with a steady hand"
DAYS = (date(2026, 3, 14), date(2026, 5, 2))
"""The two trials' days: 49 days apart."""
FORBIDDEN = (NAME, NAME[1:], "Quillon", "Vexmoor", "Thistlewaite", CODE, "ZEBRINE", EMAIL,
             "research-export.test", *LABELS, NOTES, COMMENT, "Cohort one", "Cohort two",
             "S01", "S02")  # fmt: skip
"""Text that must appear in no exported file (names, codes, e-mails, labels, free text)."""
FORCE_SCALE = 10.0
DATES = (
    re.compile(r"\b(19|20)\d\d-[01]\d-[0-3]\d"),  # ISO 8601, also inside a timestamp
    re.compile(r"\b[0-3]?\d[./][01]?\d[./](19|20)\d\d\b"),  # 14/03/2026, 14.3.2026
    re.compile(r"(?<![\d.])20260314|20260502(?!\d)"),  # the trials' days, compact
    re.compile(r"\b\d\d:\d\d:\d\d"),  # a time of day
)

_ANALYSES: dict[str, Any] = {}


def fit(session: Session, trial: Trial) -> None:
    """Store the trial's fit on the active reference (computed once per process per profiles)."""
    row = fitting.active_reference(session)
    digest = fitting.profiles_digest(trial) + row.version
    if digest not in _ANALYSES:
        _ANALYSES[digest] = fitting.analyse_trial(trial, fitting.reference_of(row))
    fitting.store_fit(session, trial, row, _ANALYSES[digest])


@dataclass
class ResearchSite:
    world: factories.World
    subject: Subject
    trials: list[Trial]
    reference_cohort: Cohort


def build_site(session: Session, world: factories.World) -> ResearchSite:
    """On the factories' world: the shipped cohort (fitted) and the distinctive trainee's
    subject in cohort one (no consent recorded yet: the tests record it), flushed."""
    summary = import_reference(session, None, FORCE_SCALE)
    fitting.build_reference_model(session, None)
    for trial in session.scalars(
        select(Trial).join(Subject).where(Subject.cohort_id == summary.cohort_id)
    ):
        fit(session, trial)
    trainee = factories.user(session, EMAIL, UserRole.TRAINEE)
    trainee.display_name = NAME
    subject = Subject(code=CODE, cohort_id=world.cohort.id, role=SubjectRole.STUDENT,
                      user_id=trainee.id)  # fmt: skip
    session.add(subject)
    session.flush()
    shipped = reference_data.load_trials()
    trials = []
    for attempt, (label, day, source) in enumerate(
        zip(LABELS, DAYS, (shipped[1], shipped[4]), strict=True), start=1
    ):
        trial = Trial(label=label, subject_id=subject.id, attempt=attempt, performed_on=day,
                      status=TrialStatus.COMPLETE, sample_rate_hz=30.0,
                      reference_force_n=FORCE_SCALE, calibrated=True, notes=NOTES)  # fmt: skip
        for index, profile in enumerate(source.profiles, start=1):
            force = [FORCE_SCALE * float(f) for f in profile]
            trial.incisions.append(
                Incision(index=index, excision_number=excision_of(index), side=side_of(index),
                         sample_rate_hz=30.0, force_n=force,
                         force_normalised=[f / FORCE_SCALE for f in force])
            )  # fmt: skip
        session.add(trial)
        session.flush()
        fit(session, trial)
        session.add(Rating(expert_id=world.expert.id, trial_id=trial.id, score=float(attempt),
                           comment=COMMENT))  # fmt: skip
        trials.append(trial)
    session.flush()
    cohort = session.get(Cohort, summary.cohort_id)
    assert cohort is not None
    return ResearchSite(world, subject, trials, cohort)


def stored_parameters_and_features(
    session: Session, trial_ids: list[int]
) -> list[tuple[tuple[float, ...], tuple[float, ...]]]:
    """Each trial's stored (parameters, features) on the active reference, sorted."""
    from forceskill.analysis.features import FEATURE_NAMES, PARAMETER_NAMES
    from forceskill.services.assessment.stored import stored_analyses

    reference = fitting.active_reference(session)
    analyses = stored_analyses(session, trial_ids, reference)
    assert set(analyses) == set(trial_ids)
    return sorted(
        (
            tuple(a["parameters"][n] for n in PARAMETER_NAMES),
            tuple(a["features"][n] for n in FEATURE_NAMES),
        )
        for a in analyses.values()
    )


def assert_deidentified(files: dict[str, str]) -> None:
    """No forbidden text and no calendar date, in any file, in any case."""
    for name, text in files.items():
        lowered = text.lower()
        for word in FORBIDDEN:
            assert word.lower() not in lowered, (name, word)
        for pattern in DATES:
            assert pattern.search(text) is None, (name, pattern.pattern, pattern.search(text))


def frictionless_validate(folder: Path) -> dict:
    result = subprocess.run(
        [sys.executable, "-m", "frictionless", "validate", "--json", "datapackage.json"],
        cwd=folder, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    report = json.loads(result.stdout)
    assert result.returncode == 0 and report["valid"], result.stdout[-3000:]
    return report
