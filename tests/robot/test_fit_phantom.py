"""The cost terms of scripts/fit_phantom.py: r distances and the soft 1-NN optimum stand-in."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from forceskill.analysis.experts import NEAREST
from forceskill.services.assessment.fitting import shipped_reference
from forceskill.services.robot import phantom_report

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "fit_phantom.py"


@pytest.fixture(scope="module")
def fit() -> ModuleType:
    spec = importlib.util.spec_from_file_location("fit_phantom", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def report_with(rs: dict[str, float]) -> dict:
    return {"features": {name: {"r": r} for name, r in rs.items()}}


def test_r_cost_is_zero_at_the_thesis_values_and_steeper_past_the_hinge(fit: ModuleType) -> None:
    thesis = {
        n: (r if r is not None else 0.0) for n, r in fit.phantom_report.THESIS_CORRELATIONS.items()
    }
    assert fit.r_cost(report_with(thesis)) == 0.0
    near = fit.r_cost(report_with(thesis | {"energy": 0.58 + 0.1}))
    far = fit.r_cost(report_with(thesis | {"energy": 0.58 + 0.3}))
    assert near == pytest.approx(0.1**2)
    assert far == pytest.approx(0.3**2 + fit.HINGE_WEIGHT * (0.3 - fit.HINGE_R) ** 2)


def test_soft_scores_follow_the_nearest_neighbour_near_the_reference_trials(
    fit: ModuleType,
) -> None:
    reference = shipped_reference()
    nearest = next(p for p in reference.predictors["A"] if p.method == NEAREST)
    points, scores = np.array(nearest.points), np.array(nearest.scores)
    path = points + 0.01  # next to each reference trial: 1-NN gives that trial's score
    expected = [nearest.predict({"amplitude": a, "consistency": c}).value for a, c in path]
    np.testing.assert_allclose(fit.soft_scores(points, scores, path, 1e-4), expected, atol=1e-6)
    smooth = fit.soft_scores(points, scores, path)  # the fit's scale blends close neighbours
    assert np.all((smooth >= scores.min()) & (smooth <= scores.max()))
    assert np.mean(np.abs(smooth - expected)) < 0.5


def test_optimum_cost_prefers_a_path_that_rises_into_the_high_scores(fit: ModuleType) -> None:
    """A path ending where A, C and D score high costs less than the same path reversed."""
    reference = shipped_reference()
    rhos = phantom_report.rho_grid(7)
    rising = np.linspace([0.8, -1.6], [0.8, -0.5], len(rhos))

    def measurements(path: np.ndarray) -> phantom_report.Measurements:
        runs = tuple(({"amplitude": a, "consistency": c},) for a, c in path)
        return phantom_report.Measurements("thesis", rhos, (0,), runs)

    upward = fit.optimum_cost(measurements(rising), reference)
    assert upward < fit.optimum_cost(measurements(rising[::-1]), reference)


def test_the_judge_keeps_the_stored_values_when_the_fit_is_no_better(fit: ModuleType) -> None:
    """On fresh seeds a tie is not an improvement, so ``--write`` leaves FITTED alone."""
    assert fit.judge(dict(fit.FITTED), count=2, workers=1) is False
