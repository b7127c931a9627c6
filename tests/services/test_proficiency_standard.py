"""The site's proficiency standard (issue 23 item 4): on the shipped reference (two surgeons)
it cannot be set and says why; with enough trials per group it is the contrasting-groups cut or
the surgeons' tolerance interval, and a value meets it on the surgeons' side only."""

from __future__ import annotations

import numpy as np
import pytest

from forceskill.analysis.features import FEATURE_NAMES
from forceskill.analysis.standard import MIN_GROUP, tolerance_interval
from forceskill.services.assessment import fitting
from forceskill.services.assessment.proficiency_standard import (
    StandardMethod,
    judged,
    meets,
    proficiency_standard,
    standard_of,
)
from forceskill.settings import Settings


def _groups(n: int = 20, seed: int = 1) -> tuple[np.ndarray, list[str]]:
    """Students around 0, surgeons around 2 (SD 1) on every feature."""
    rng = np.random.default_rng(seed)
    features = np.vstack([rng.normal(0, 1, (n, 6)), rng.normal(2, 1, (n, 6))])
    return features, ["student"] * n + ["surgeon"] * n


def test_the_shipped_reference_cannot_set_a_standard_and_shows_distances_only(session):
    row = fitting.build_reference_model(session, None)
    result = proficiency_standard(session, StandardMethod(), row)
    assert (result["n_expert"], result["n_novice"], result["min_group"]) == (2, 15, MIN_GROUP)
    assert result["reference"] == {"id": row.id, "version": row.version, "name": row.name}
    for name in FEATURE_NAMES:
        entry = result["features"][name]
        assert entry["set"] is False, name
        assert entry["reason"].endswith(f"at least {MIN_GROUP} expert trials, there are 2")
    assert result["statement"].startswith(
        "The proficiency standard (contrasting groups of the reference's students and surgeons) "
        f"cannot be set yet: it needs at least {MIN_GROUP} expert trials, there are 2."
    )
    model = fitting.reference_of(row)
    trial = dict(zip(FEATURE_NAMES, model.features[0], strict=True))
    verdicts = judged(result, trial)
    surgeons = np.array(model.features)[[r == "surgeon" for r in model.roles]]
    assert [v["meets"] for v in verdicts] == [None] * 6
    assert verdicts[0]["distance"] == pytest.approx(model.features[0][0] - surgeons[:, 0].mean())


def test_contrasting_groups_cut_where_the_groups_cross_and_judge_by_the_surgeons_side():
    features, roles = _groups()
    result = standard_of(StandardMethod("contrasting_groups"), features, roles)
    entry = result["features"]["energy"]
    assert entry["set"] is True and entry["expert_side"] == "above"
    assert entry["low"] <= entry["cut"] <= entry["high"] and 0.0 < entry["cut"] < 2.0
    assert meets(entry, entry["cut"] + 0.01) is True and meets(entry, entry["cut"] - 0.01) is False
    assert result["coverage"] is None and result["statement"].startswith(
        "Proficiency standard (contrasting groups"
    )


def test_a_tolerance_interval_holds_the_surgeons_with_its_coverage_and_confidence():
    features, roles = _groups()
    method = StandardMethod("tolerance_interval", coverage=0.9, confidence=0.95)
    result = standard_of(method, features, roles)
    entry = result["features"]["amplitude"]
    surgeons = features[20:, FEATURE_NAMES.index("amplitude")]
    howe = tolerance_interval(surgeons, coverage=0.9, confidence=0.95)
    assert entry["set"] is True and (entry["low"], entry["high"]) == (howe.low, howe.high)
    assert meets(entry, float(surgeons.mean())) is True and meets(entry, entry["high"] + 1) is False
    assert "90 % of surgeons' trials with 95 % confidence, from 20" in result["statement"]


def test_the_site_setting_chooses_the_method():
    settings = Settings(proficiency_standard="tolerance_interval", standard_coverage=0.8)
    assert StandardMethod.of(settings) == StandardMethod("tolerance_interval", 0.8, 0.95)
    with pytest.raises(ValueError):
        Settings(proficiency_standard="mean_2sd")
    with pytest.raises(ValueError):
        Settings(standard_coverage=1.0)
