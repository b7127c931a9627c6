"""`forceskill robot phantom-report`: the SIMULATED phantom against the thesis' chapter 6."""

from __future__ import annotations

import json
import re
import subprocess
import sys


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "forceskill.cli", *args], capture_output=True, text=True, timeout=600
    )


def test_phantom_report_json_structure_with_the_thesis_values() -> None:
    args = ("robot", "phantom-report", "--json", "--settings", "thesis", "--rhos", "3")
    result = run(*args, "--seeds", "1")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["simulated"] is True and "SIMULATED" in report["label"]
    assert report["thesis"]["correlations"] == {
        "smoothness": 0.74,
        "consistency": 0.82,
        "confidence": 0.78,
        "energy": 0.58,
        "amplitude": None,
    }
    assert list(report["modes"]) == ["thesis"]
    mode = report["modes"]["thesis"]
    assert mode["rhos"] == [1.0, 4.0, 7.0] and mode["phantom_seeds"] == [0] and mode["trials"] == 3
    assert set(mode["features"]) == set(report["thesis"]["correlations"])
    for name, feature in mode["features"].items():
        assert -1.0 <= feature["r"] <= 1.0 and 0.0 <= feature["p"] <= 1.0
        assert feature["thesis_r"] == report["thesis"]["correlations"][name]
    assert set(mode["experts"]) == {"A", "B", "C", "D"}
    for expert in mode["experts"].values():
        assert len(expert["scores"]) == 3 and 1.0 <= expert["optimum_rho"] <= 7.0
        assert expert["plateau"] and all(low <= high for low, high in expert["plateau"])
    assert "smoothness_sign" in mode["checks"] and "expert_A_near_6" in mode["checks"]


def test_phantom_report_text_gives_each_r_its_seed_interval() -> None:
    args = ("robot", "phantom-report", "--settings", "forceskill", "--rhos", "3")
    result = run(*args, "--seeds", "2")
    assert result.returncode == 0, result.stderr
    smoothness = next(line for line in result.stdout.splitlines() if "smoothness" in line)
    assert re.search(r"r [+-]\d\.\d\d \[[+-]\d\.\d\d, [+-]\d\.\d\d\] \(p ", smoothness)
    assert "share of seed resamples in which it holds" in result.stdout
    assert "[r intervals: 90 % over resamples of the phantom seeds]" in result.stdout


def test_phantom_report_refuses_a_grid_out_of_range() -> None:
    result = run("robot", "phantom-report", "--rhos", "2")
    assert result.returncode == 1
    assert "rho points must be between 3" in result.stderr and "Traceback" not in result.stderr


def test_robot_study_in_thesis_settings_starts_at_rho_one() -> None:
    args = ("robot", "study", "--simulated", "--iterations", "2", "--phantom-seeds", "1")
    result = run(*args, "--settings", "thesis", "--json")
    assert result.returncode == 0, result.stderr
    study = json.loads(result.stdout)
    assert study["settings_mode"] == "thesis"
    assert study["observations"][0]["rho"] == 1.0
    assert study["state"]["settings"]["epsilon"] == 2.0
    assert study["state"]["settings"]["epsilon_units"] == "raw"
