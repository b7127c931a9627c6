"""The number rules of ``services.validation`` that every way in and the fit write share."""

from __future__ import annotations

import math

import pytest

from forceskill.services.errors import InvalidInput
from forceskill.services.validation import (
    check_finite_tree,
    check_rate,
    check_reference_force,
    coordinates_problem,
    non_finite_at,
)


@pytest.mark.parametrize("rate", [1e-300, 0.999, 0, -1, 100_000.5, math.inf, math.nan, True, "30"])
def test_a_rate_outside_1_to_100000_hz_is_refused(rate):
    with pytest.raises(InvalidInput, match="sample_rate_hz"):
        check_rate("sample_rate_hz", rate)


@pytest.mark.parametrize("rate", [1, 30.0, 2000, 100_000])
def test_a_scalpels_rates_pass(rate):
    assert check_rate("sample_rate_hz", rate) == rate


@pytest.mark.parametrize("force", [1e-300, 0.001, 1000.5, True])
def test_a_reference_force_outside_0_01_to_1000_n_is_refused(force):
    with pytest.raises(InvalidInput, match="reference_force_n"):
        check_reference_force("reference_force_n", force)


def test_the_first_non_finite_number_is_named_by_its_path():
    value = {"fit": {"means": [1.0, 2.0, math.inf]}, "features": {"energy": 0.5}}
    assert non_finite_at(value) == "fit.means[2]"
    assert non_finite_at({"a": [{"b": math.nan}]}) == "a[0].b"
    assert non_finite_at({"a": [1, "x", None, True, 1e308]}) is None
    with pytest.raises(InvalidInput, match=r"the fit holds a non-finite number at fit\.means\[2\]"):
        check_finite_tree("the fit", value)


def _coordinates() -> dict[str, dict[str, object]]:
    return {
        "parameters": dict.fromkeys(("v_L", "v_U", "sigma2_L", "sigma2_U"), 1.0)
        | dict.fromkeys(("q11", "q12", "q21", "q22"), 0.5),
        "principal_components": {"pc1": 0.1, "pc2": -0.2, "pc3": 0.3},
        "features": dict.fromkeys(
            ("abruptness", "smoothness", "energy", "confidence", "amplitude", "consistency"), 1.0
        ),
    }


@pytest.mark.parametrize(
    ("group", "name", "value", "said"),
    [
        ("features", "energy", None, "features.energy is None"),
        ("features", "energy", True, "features.energy is True"),
        ("features", "energy", "1", "features.energy is '1'"),
        ("features", "energy", 2e6, "beyond"),
        ("principal_components", "pc3", math.inf, "principal_components.pc3 is inf"),
        ("parameters", "v_L", math.nan, "parameters.v_L is nan"),
    ],
)
def test_coordinates_a_view_cannot_place_are_named(group, name, value, said):
    coordinates = _coordinates()
    assert coordinates_problem(coordinates) is None
    coordinates[group][name] = value
    assert said in (coordinates_problem(coordinates) or "")


def test_missing_coordinates_are_named():
    coordinates = _coordinates()
    del coordinates["features"]["consistency"]
    assert "features.consistency" in (coordinates_problem(coordinates) or "")
    del coordinates["features"]
    assert coordinates_problem(coordinates) == "features are missing"
