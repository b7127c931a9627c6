"""The model's learning curve on the shipped reference: its last point is the reference's own
nested leave-one-out record of the consensus, smaller subsamples vary, and the draw is seeded."""

import numpy as np
import pytest

from forceskill.analysis.evidence import score_targets
from forceskill.analysis.ratings_curve import curve_sizes, learning_curve
from forceskill.services.assessment.fitting import shipped_reference


@pytest.fixture(scope="module")
def reference():  # type: ignore[no-untyped-def]
    model = shipped_reference()
    return model, np.array(model.parameters), score_targets(model.scores)["consensus"]


def test_sizes_double_from_ten_and_end_at_every_rated_trial():
    assert curve_sizes(15) == [10, 15]
    assert curve_sizes(100) == [10, 20, 40, 80, 100]
    assert curve_sizes(40) == [10, 20, 40]
    assert curve_sizes(7) == [7]


def test_the_full_point_is_the_references_own_consensus_record(reference):
    model, parameters, consensus = reference
    curve = learning_curve(parameters, consensus, repeats=4, seed=3)
    assert [p.n for p in curve] == [10, 15]
    full = curve[-1]
    record = model.assessment.records["consensus"]
    assert (full.repeats, full.mae_sd) == (1, 0.0)
    assert full.mae_mean == pytest.approx(record.loo_mae, abs=1e-12)
    assert full.baseline_mae_mean == pytest.approx(record.baseline_mae, abs=1e-12)
    small = curve[0]
    assert small.repeats == 4 and small.mae_sd > 0
    assert small.mae_min <= small.mae_mean <= small.mae_max
    assert learning_curve(parameters, consensus, repeats=4, seed=3) == curve
    assert learning_curve(parameters, consensus, repeats=4, seed=4)[0] != small


def test_too_few_rated_trials_are_refused(reference):
    _, parameters, consensus = reference
    few = consensus.copy()
    few[np.flatnonzero(np.isfinite(few))[4:]] = np.nan
    with pytest.raises(ValueError, match="more than 4 rated"):
        learning_curve(parameters, few)
