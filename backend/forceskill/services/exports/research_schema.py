"""The research export's Table Schemas and its ``datapackage.json`` (Frictionless Data Package
v1, tabular profile): field types, units, constraints, primary and foreign keys.

Units are in each field's ``description`` and in a ``unit`` property (a custom property, which
Table Schema allows): ``s``, ``Hz``, ``N``, ``d`` (days), ``1`` for a dimensionless number.
Nothing here comes from the database but the rater keys naming the score columns; what the
rows hold is :mod:`forceskill.services.exports.research`'s.
"""

from __future__ import annotations

from typing import Any

from forceskill.analysis.experts import SCORE_RANGE
from forceskill.analysis.features import FEATURE_NAMES, PARAMETER_NAMES
from forceskill.services.catalog.profiles import MAX_INCISIONS
from forceskill.services.validation import (
    MAX_RATE_HZ,
    MAX_REFERENCE_FORCE_N,
    MIN_RATE_HZ,
    MIN_REFERENCE_FORCE_N,
)
from forceskill.storage.models import Side, SubjectRole

PROFILE_VERSION = "forceskill.research/1"
KEY_PATTERN = {"subject": "s-[a-z]{10}", "trial": "t-[a-z]{10}", "cohort": "c-[a-z]{10}"}
RATER_PATTERN = "r[a-z]{10}"
"""A rater key: letters only, so ``expert_<key>`` is a score column `reference build` reads."""
SCORE_COLUMN = "expert_{}"

_VIRTUAL = "virtual velocity (thesis 5.2), cm/s per reference force"
PARAMETER_DESCRIPTIONS = {
    "v_L": ("mean " + _VIRTUAL + " of the lower regime", "cm/s"),
    "v_U": ("mean " + _VIRTUAL + " of the upper regime", "cm/s"),
    "sigma2_L": ("variance of the " + _VIRTUAL + " in the lower regime", "cm2/s2"),
    "sigma2_U": ("variance of the " + _VIRTUAL + " in the upper regime", "cm2/s2"),
    "q11": ("per-sample probability of staying in the lower regime", "1"),
    "q12": ("per-sample probability of moving from the lower to the upper regime", "1"),
    "q21": ("per-sample probability of moving from the upper to the lower regime", "1"),
    "q22": ("per-sample probability of staying in the upper regime", "1"),
}
RATE = {"minimum": MIN_RATE_HZ, "maximum": MAX_RATE_HZ}
PROBABILITIES = frozenset({"q11", "q12", "q21", "q22"})
VARIANCES = frozenset({"sigma2_L", "sigma2_U"})


def _field(
    name: str,
    kind: str,
    description: str,
    unit: str | None = None,
    **constraints: Any,
) -> dict[str, Any]:
    field: dict[str, Any] = {"name": name, "type": kind, "description": description}
    if unit is not None:
        field["unit"] = unit
    if constraints:
        field["constraints"] = constraints
    return field


def _key(kind: str, description: str, *, primary: bool = False) -> dict[str, Any]:
    unique = {"unique": True} if primary else {}
    return _field(kind, "string", description, required=True, pattern=KEY_PATTERN[kind], **unique)


def _score(name: str, description: str, *, required: bool = False) -> dict[str, Any]:
    low, high = SCORE_RANGE
    return _field(name, "number", description, "1", required=required, minimum=low, maximum=high)


def subjects_schema() -> dict[str, Any]:
    roles = [r.value for r in SubjectRole]
    return {
        "fields": [
            _key("subject", "the subject's key, drawn at random for this export", primary=True),
            _key("cohort", "the subject's cohort's key, drawn at random for this export"),
            _field("role", "string", "the subject's group", required=True, enum=roles),
        ],
        "primaryKey": ["subject"],
    }


def trials_schema(raters: list[str]) -> dict[str, Any]:
    """The trials table; one ``expert_<rater>`` column per rater, the 0-3 score (as in the
    shipped cohort's trials.csv) so `forceskill reference build` learns the predictors."""
    parameters = [
        _field(
            name,
            "number",
            f"fitted force model parameter {name}: {text} (blank: no stored fit)",
            unit,
            **({"minimum": 0, "maximum": 1} if name in PROBABILITIES else {}),
            **({"minimum": 0} if name in VARIANCES else {}),
        )
        for name, (text, unit) in ((n, PARAMETER_DESCRIPTIONS[n]) for n in PARAMETER_NAMES)
    ]
    features = [
        _field(
            name,
            "number",
            f"skill feature {name} on the reference named by the package's "
            "forceskill:reference_version, in reference standard deviations (blank: no stored fit)",
            "1",
        )
        for name in FEATURE_NAMES
    ]
    scores = [
        _score(SCORE_COLUMN.format(r), f"rater {r}'s score on the 0-3 scale (blank: not rated)")
        for r in raters
    ]
    return {
        "fields": [
            _key("trial", "the trial's key, drawn at random for this export", primary=True),
            _key("subject", "who cut it (subjects.subject)"),
            _field(
                "role",
                "string",
                "the subject's group (subjects.role), as reference build reads it",
                required=True,
                enum=[r.value for r in SubjectRole],
            ),
            _field("attempt", "integer", "the subject's attempt number", required=True, minimum=1),
            _field(
                "day_offset",
                "integer",
                "days after the subject's first exported trial "
                "(the day it was performed, else recorded)",
                "d",
                required=True,
                minimum=0,
            ),
            _field(
                "sample_rate_hz",
                "number",
                "sampling rate of the trial's forces",
                "Hz",
                required=True,
                **RATE,
            ),
            _field(
                "reference_force_n",
                "number",
                "the fixed force the trial's forces are normalised by",
                "N",
                required=True,
                minimum=MIN_REFERENCE_FORCE_N,
                maximum=MAX_REFERENCE_FORCE_N,
            ),
            _field(
                "calibrated",
                "boolean",
                "whether forces.force_n holds calibrated newtons",
                required=True,
            ),
            _field(
                "incisions",
                "integer",
                "number of incisions (incisions table)",
                required=True,
                minimum=2,
                maximum=MAX_INCISIONS,
            ),
            *parameters,
            *features,
            *scores,
        ],
        "primaryKey": ["trial"],
        "foreignKeys": [
            {"fields": ["subject"], "reference": {"resource": "subjects", "fields": ["subject"]}}
        ],
    }


def incisions_schema() -> dict[str, Any]:
    return {
        "fields": [
            _key("trial", "the trial (trials.trial)"),
            _field(
                "incision",
                "integer",
                "the incision's number in its trial",
                required=True,
                minimum=1,
                maximum=MAX_INCISIONS,
            ),
            _field(
                "excision",
                "integer",
                "the excision it belongs to (an upper and a lower cut each)",
                required=True,
                minimum=1,
            ),
            _field(
                "side",
                "string",
                "which cut of the excision",
                required=True,
                enum=[s.value for s in Side],
            ),
            _field(
                "samples",
                "integer",
                "number of force samples (forces table)",
                required=True,
                minimum=1,
            ),
            _field("sample_rate_hz", "number", "sampling rate", "Hz", required=True, **RATE),
        ],
        "primaryKey": ["trial", "incision"],
        "foreignKeys": [
            {"fields": ["trial"], "reference": {"resource": "trials", "fields": ["trial"]}}
        ],
    }


def forces_schema() -> dict[str, Any]:
    return {
        "fields": [
            _key("trial", "the trial (trials.trial)"),
            _field(
                "incision",
                "integer",
                "the incision (incisions.incision)",
                required=True,
                minimum=1,
                maximum=MAX_INCISIONS,
            ),
            _field(
                "sample",
                "integer",
                "the sample's index from the incision's onset",
                required=True,
                minimum=0,
            ),
            _field(
                "time_s",
                "number",
                "time from the incision's onset (sample / rate)",
                "s",
                required=True,
                minimum=0,
            ),
            _field(
                "force",
                "number",
                "force normalised by the trial's reference_force_n "
                "(what the force model is fitted to)",
                "1",
                required=True,
            ),
            _field(
                "force_n",
                "number",
                "calibrated force (blank where the trial holds normalised forces only)",
                "N",
            ),
        ],
        "primaryKey": ["trial", "incision", "sample"],
        "foreignKeys": [
            {
                "fields": ["trial", "incision"],
                "reference": {"resource": "incisions", "fields": ["trial", "incision"]},
            }
        ],
    }


def ratings_schema() -> dict[str, Any]:
    return {
        "fields": [
            _key("trial", "the rated trial (trials.trial)"),
            _field(
                "rater",
                "string",
                "the rater's key, drawn at random for this export",
                required=True,
                pattern=RATER_PATTERN,
            ),
            _score("score", "the score on the 0-3 scale (blank: given on the rater's scale only)"),
            _field(
                "scale_min", "number", "bottom of the scale the score is on", "1", required=True
            ),
            _field("scale_max", "number", "top of the scale the score is on", "1", required=True),
            _field(
                "raw_score",
                "number",
                "the score on the rater's own scale, where it differs",
                "1",
                minimum=0,
            ),
            _field("raw_scale_max", "number", "top of the rater's own scale", "1", minimum=0),
        ],
        "primaryKey": ["trial", "rater"],
        "foreignKeys": [
            {"fields": ["trial"], "reference": {"resource": "trials", "fields": ["trial"]}}
        ],
    }


TABLES = ("subjects", "trials", "incisions", "forces", "ratings")
"""The resources in order; each is ``<name>.csv`` (``trials.csv`` and ``forces.csv`` are the
two files `forceskill reference build` reads, as in the shipped cohort)."""
HEADERS = {
    "subjects": [f["name"] for f in subjects_schema()["fields"]],
    "incisions": [f["name"] for f in incisions_schema()["fields"]],
    "forces": [f["name"] for f in forces_schema()["fields"]],
    "ratings": [f["name"] for f in ratings_schema()["fields"]],
}


def trials_header(raters: list[str]) -> list[str]:
    return [f["name"] for f in trials_schema(raters)["fields"]]


def descriptor(
    raters: list[str], reference_version: str | None, *, published: bool
) -> dict[str, Any]:
    """``datapackage.json``: the package and its five resources; ``published`` adds the
    shipped cohort's source and licence (its LICENSE travels in the package)."""
    schemas = {
        "subjects": subjects_schema(),
        "trials": trials_schema(raters),
        "incisions": incisions_schema(),
        "forces": forces_schema(),
        "ratings": ratings_schema(),
    }
    package: dict[str, Any] = {
        "profile": "tabular-data-package",
        "name": "forceskill-research-export",
        "title": "forceskill research export: de-identified scalpel force trials",
        "description": (
            "Subjects with research consent only, re-keyed at random for this export (no name, "
            "code or e-mail); dates as day offsets from each subject's first trial; free text "
            "and video left out. trials.csv and forces.csv are what `forceskill reference "
            "build` reads."
        ),
        "forceskill:format": PROFILE_VERSION,
        "forceskill:reference_version": reference_version,
        "resources": [
            {
                "name": name,
                "path": f"{name}.csv",
                "profile": "tabular-data-resource",
                "format": "csv",
                "mediatype": "text/csv",
                "encoding": "utf-8",
                "schema": schemas[name],
            }
            for name in TABLES
        ],
    }
    if published:
        package["sources"] = [
            {
                "title": "Elliptical excision force dataset (Straizys 2022)",
                "path": "https://github.com/straizys/elliptical-excision-force-model",
            }
        ]
        package["licenses"] = [
            {
                "name": "MIT",
                "path": "LICENSE-reference-cohort.txt",
                "title": "the published cohort's licence",
            }
        ]
    return package
