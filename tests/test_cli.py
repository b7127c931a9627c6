"""The researcher CLI: `forceskill analyse` on a CSV of one trial and on the reference cohort."""

from __future__ import annotations

import json
import subprocess
import sys

from forceskill.reference_data import load_trials


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "forceskill.cli", *args], capture_output=True, text=True, timeout=300
    )


def test_analyse_csv_in_newtons_matches_the_reference_trial(tmp_path):
    trial = load_trials()[1]
    lines = ["incision,sample,force"]
    for number, profile in enumerate(trial.profiles, start=1):
        lines += [f"{number},{k},{4.0 * float(v)!r}" for k, v in enumerate(profile)]
    path = tmp_path / "B.csv"
    path.write_text("\n".join(lines) + "\n")
    result = run("analyse", str(path), "--reference-force", "4", "--json")
    assert result.returncode == 0, result.stderr
    in_newtons = json.loads(result.stdout)
    assert in_newtons["metrics"]["peak_force"] > 1.0  # metrics stay in newtons
    report = json.loads(run("analyse", "--reference", "--json").stdout)
    reference_b = next(r for r in report if r["label"] == "B")
    for name, value in reference_b["features"].items():
        assert abs(in_newtons["features"][name] - value) < 1e-9


def test_analyse_reference_lists_every_trial():
    result = run("analyse", "--reference", "--json")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert sorted(r["label"] for r in report) == sorted(t.label for t in load_trials())
    assert all(r["n_starts"] >= 8 and r["predictions"] for r in report)


def test_analyse_bad_csv_is_a_clear_error(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("incision,sample,force\n1,0,nan\n1,1,2\n")
    result = run("analyse", str(path))
    assert result.returncode == 1
    assert "not a finite number" in result.stderr
    assert "Traceback" not in result.stderr


def test_robot_dmp_on_the_numerical_example(tmp_path):
    from forceskill.services.robot.dmp import write_numerical_example_csv

    demo = tmp_path / "DEMO.csv"
    write_numerical_example_csv(demo)
    result = run("robot", "dmp", str(demo), "--constraint", "nonholonomic", "--optimise", "--json")
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["position_rmse"] <= 0.002
    assert summary["max_constraint_residual"] <= 1e-9
    assert summary["rollout_seconds"] > 0


def test_robot_dmp_bad_file_is_a_clear_error(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x\n0,1\n")
    result = run("robot", "dmp", str(bad), "--json")
    assert result.returncode != 0
    assert "lacks the column" in result.stderr
    assert "Traceback" not in result.stderr


def test_robot_study_simulated_is_seeded_and_labelled():
    args = ("robot", "study", "--simulated", "--objective", "smoothness", "--iterations", "4")
    first = json.loads(run(*args, "--seed", "1", "--json").stdout)
    again = json.loads(run(*args, "--seed", "1", "--json").stdout)
    assert first["simulated"] is True
    assert "SIMULATED" in first["label"]
    assert len(first["observations"]) == 4
    assert 1.0 <= first["best_rho"] <= 10.0
    assert first["observations"] == again["observations"]


def test_help_names_every_command_and_no_placeholder():
    """`forceskill --help` once ended "(and the later issues' commands)" (issue 22 item 9)."""
    import re

    from forceskill.cli import build_parser

    parser = build_parser()
    commands = next(a for a in parser._actions if a.dest == "command").choices
    assert set(commands) <= set(re.findall(r"[a-z]+", parser.description or ""))
    assert "later" not in (parser.description or "")
