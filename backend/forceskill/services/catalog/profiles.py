"""Parsing and validating uploaded incision force profiles (JSON arrays or CSV text)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from forceskill.services.csv_tables import csv_rows
from forceskill.services.errors import InvalidInput
from forceskill.services.validation import finite

MAX_INCISIONS = 64
MAX_SAMPLES = 200_000
# Far above any scalpel force (N) or normalised force, and small enough that every number
# derived from a profile (normalising, fitting) stays finite.
MAX_ABS_FORCE = 1e4
CSV_COLUMNS = ("incision", "sample", "force")


@dataclass(frozen=True)
class UploadedProfiles:
    """Incision profiles in upload order, each a list of force samples in `unit`."""

    profiles: list[list[float]]
    unit: str  # "newton" or "normalised"


def check_profile(what: str, profile: Sequence[object]) -> list[float]:
    """One force profile as floats: 2..MAX_SAMPLES finite samples of at most MAX_ABS_FORCE.

    `what` names the profile in the message ("incision 3", "trial T-1 incision 2 force_n").
    """
    if not isinstance(profile, Sequence) or isinstance(profile, str):
        raise InvalidInput(f"{what} must be a list of numbers")
    if len(profile) < 2:
        raise InvalidInput(f"{what} has fewer than 2 samples")
    if len(profile) > MAX_SAMPLES:
        raise InvalidInput(f"{what} has more than {MAX_SAMPLES} samples")
    values = [finite(v) for v in profile]
    bad = next((i for i, v in enumerate(values) if v is None or abs(v) > MAX_ABS_FORCE), None)
    if bad is not None:
        raise InvalidInput(
            f"{what}, sample {bad} is not a finite number of magnitude at most {MAX_ABS_FORCE:g}"
        )
    return values  # type: ignore[return-value]


def validate_profiles(profiles: Sequence[Sequence[float]], unit: str) -> UploadedProfiles:
    """Refuse empty, oversized or non-finite uploads with a message naming the incision."""
    if unit not in ("newton", "normalised"):
        raise InvalidInput("unit must be 'newton' or 'normalised'")
    if not profiles:
        raise InvalidInput("the upload holds no incision profiles")
    if len(profiles) > MAX_INCISIONS:
        raise InvalidInput(f"at most {MAX_INCISIONS} incisions per trial, got {len(profiles)}")
    clean = [check_profile(f"incision {n}", p) for n, p in enumerate(profiles, start=1)]
    return UploadedProfiles(profiles=clean, unit=unit)


def parse_profiles_csv(text: str, unit: str) -> UploadedProfiles:
    """CSV with columns incision, sample, force: one row per sample, any row order."""
    samples: dict[int, dict[int, float]] = {}
    for line, row in csv_rows(text, CSV_COLUMNS):
        try:
            incision, sample = int(row["incision"]), int(row["sample"])
            force = float(row["force"])
        except ValueError:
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
