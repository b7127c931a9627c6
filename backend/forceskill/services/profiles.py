"""Parsing and validating uploaded incision force profiles (JSON arrays or CSV text)."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass

from forceskill.services.errors import InvalidInput

MAX_INCISIONS = 64
MAX_SAMPLES = 200_000
CSV_COLUMNS = ("incision", "sample", "force")


@dataclass(frozen=True)
class UploadedProfiles:
    """Incision profiles in upload order, each a list of force samples in `unit`."""

    profiles: list[list[float]]
    unit: str  # "newton" or "normalised"


def validate_profiles(profiles: Sequence[Sequence[float]], unit: str) -> UploadedProfiles:
    """Refuse empty, oversized or non-finite uploads with a message naming the incision."""
    if unit not in ("newton", "normalised"):
        raise InvalidInput("unit must be 'newton' or 'normalised'")
    if not profiles:
        raise InvalidInput("the upload holds no incision profiles")
    if len(profiles) > MAX_INCISIONS:
        raise InvalidInput(f"at most {MAX_INCISIONS} incisions per trial, got {len(profiles)}")
    clean: list[list[float]] = []
    for number, profile in enumerate(profiles, start=1):
        if len(profile) < 2:
            raise InvalidInput(f"incision {number} has fewer than 2 samples")
        if len(profile) > MAX_SAMPLES:
            raise InvalidInput(f"incision {number} has more than {MAX_SAMPLES} samples")
        values = [float(v) for v in profile]
        bad = next((i for i, v in enumerate(values) if not math.isfinite(v)), None)
        if bad is not None:
            raise InvalidInput(f"incision {number}, sample {bad} is not a finite number")
        clean.append(values)
    return UploadedProfiles(profiles=clean, unit=unit)


def parse_profiles_csv(text: str, unit: str) -> UploadedProfiles:
    """CSV with columns incision, sample, force: one row per sample, any row order."""
    reader = csv.DictReader(io.StringIO(text))
    if reader.fieldnames is None or any(c not in reader.fieldnames for c in CSV_COLUMNS):
        raise InvalidInput(
            f"the CSV needs a header with the columns {', '.join(CSV_COLUMNS)}",
            details={"found": reader.fieldnames},
        )
    samples: dict[int, dict[int, float]] = {}
    for line, row in enumerate(reader, start=2):
        try:
            incision, sample = int(row["incision"]), int(row["sample"])
            force = float(row["force"])
        except (TypeError, ValueError):
            raise InvalidInput(
                f"CSV line {line}: incision and sample must be integers and force a number",
                details={"line": line},
            ) from None
        if sample < 0:
            raise InvalidInput(f"CSV line {line}: sample numbers start at 0")
        if sample in samples.setdefault(incision, {}):
            raise InvalidInput(f"CSV line {line}: incision {incision} sample {sample} repeated")
        samples[incision][sample] = force
    profiles = []
    for incision in sorted(samples):
        indices = sorted(samples[incision])
        if indices != list(range(len(indices))):
            raise InvalidInput(f"incision {incision} has missing sample numbers")
        profiles.append([samples[incision][i] for i in indices])
    return validate_profiles(profiles, unit)
