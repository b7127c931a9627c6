"""The published elliptical-excision reference cohort shipped with forceskill.

Loads the CSV copy in this folder (see SOURCE.md and LICENSE) into plain arrays and records.
Forces are normalised to the largest force in the dataset (max 1.0), sampled at 30 Hz, 180
samples per incision, aligned at onset; expert scores are on the thesis' 0-3 scale.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from functools import cache
from importlib import resources
from pathlib import Path

import numpy as np

SAMPLE_RATE_HZ = 30.0
EXPERTS = ("A", "B", "C", "D")
SCORE_SCALE = (0, 3)


@dataclass(frozen=True)
class ReferenceTrial:
    """One trial of the reference cohort: its incision profiles and expert scores."""

    label: str
    subject: str
    attempt: int
    role: str
    profiles: np.ndarray = field(repr=False)  # (n_incisions, 180), normalised force
    incision_numbers: tuple[int, ...]
    scores: dict[str, int | None]  # expert letter -> 0-3 score, None where not rated
    expert_b_raw: int | None


@dataclass(frozen=True)
class ExpertComment:
    """A free-text comment by one expert on one trial (thesis Tables A.2, A.4)."""

    expert: str
    trial: str
    comment: str


def data_dir() -> Path:
    """Folder holding the shipped CSV files."""
    return Path(str(resources.files(__name__)))


def _rows(name: str) -> list[dict[str, str]]:
    with (data_dir() / name).open(newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


def _optional_int(text: str) -> int | None:
    return int(text) if text.strip() else None


@cache
def load_trials() -> tuple[ReferenceTrial, ...]:
    """All 18 reference trials in the order of the original files."""
    forces: dict[str, dict[int, list[tuple[int, float]]]] = {}
    for row in _rows("forces.csv"):
        by_incision = forces.setdefault(row["trial"], {})
        by_incision.setdefault(int(row["incision"]), []).append(
            (int(row["sample"]), float(row["force"]))
        )
    trials = []
    for row in _rows("trials.csv"):
        label = row["trial"]
        incisions = sorted(forces[label])
        profiles = np.array(
            [[f for _, f in sorted(forces[label][i])] for i in incisions], dtype=float
        )
        profiles.setflags(write=False)
        trials.append(
            ReferenceTrial(
                label=label,
                subject=row["subject"],
                attempt=int(row["attempt"]),
                role=row["role"],
                profiles=profiles,
                incision_numbers=tuple(incisions),
                scores={e: _optional_int(row[f"expert_{e.lower()}"]) for e in EXPERTS},
                expert_b_raw=_optional_int(row["expert_b_raw"]),
            )
        )
    return tuple(trials)


@cache
def load_comments() -> tuple[ExpertComment, ...]:
    """Experts' free-text comments on reference trials."""
    return tuple(
        ExpertComment(expert=r["expert"], trial=r["trial"], comment=r["comment"])
        for r in _rows("expert_comments.csv")
    )


@cache
def load_rubric() -> tuple[tuple[int, str], ...]:
    """Expert B's 0-5 rubric (thesis Table A.3)."""
    return tuple((int(r["raw_score"]), r["criterion"]) for r in _rows("expert_b_rubric.csv"))
