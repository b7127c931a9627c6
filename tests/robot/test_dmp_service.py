import numpy as np
import pytest

from forceskill.services.errors import InvalidInput
from forceskill.services.robot.dmp import run_dmp_file, write_numerical_example_csv


@pytest.fixture(scope="module")
def demo_csv(tmp_path_factory):
    return write_numerical_example_csv(tmp_path_factory.mktemp("demo") / "DEMO.csv")


def test_numerical_example_csv_round_trip(demo_csv):
    optimised = run_dmp_file(demo_csv, "nonholonomic", optimise=True)
    assert optimised["mode"] == "optimised"
    assert optimised["samples"] == 1001
    assert optimised["position_rmse"] <= 0.002
    assert optimised["max_constraint_residual"] <= 1e-9
    assert optimised["rollout_seconds"] > 0.0
    regular = run_dmp_file(demo_csv, None, optimise=False)
    assert regular["max_constraint_residual"] > 1.0
    constrained = run_dmp_file(demo_csv, "nonholonomic", optimise=False)
    assert constrained["position_rmse"] > 0.1


def test_bad_files_raise_invalid_input(tmp_path, demo_csv):
    with pytest.raises(InvalidInput, match="optimise"):
        run_dmp_file(demo_csv, None, optimise=True)
    with pytest.raises(InvalidInput, match="unknown constraint"):
        run_dmp_file(demo_csv, "holonomic", optimise=False)
    missing = tmp_path / "missing.csv"
    missing.write_text("t,x,y,z,qx,qy,qz\n0,0,0,0,0,0,0\n")
    with pytest.raises(InvalidInput, match=r"lacks the column.*qw"):
        run_dmp_file(missing, None, optimise=False)
    lines = demo_csv.read_text().splitlines()
    nan = tmp_path / "nan.csv"
    nan.write_text("\n".join([lines[0], *lines[1:20], "0.5,nan,0,0,0,0,0,1", *lines[21:40]]))
    with pytest.raises(InvalidInput, match="NaN"):
        run_dmp_file(nan, None, optimise=False)
    text = tmp_path / "text.csv"
    text.write_text(lines[0] + "\n0,a,0,0,0,0,0,1\n")
    with pytest.raises(InvalidInput, match="number"):
        run_dmp_file(text, None, optimise=False)
    assert np.isfinite(run_dmp_file(demo_csv, None, optimise=False)["position_rmse"])
