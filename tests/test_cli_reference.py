"""`forceskill reference build | report` and `analyse --reference-model` on real files."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest

from forceskill import reference_data


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "forceskill.cli", *args], capture_output=True, text=True, timeout=600
    )


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    cohort = tmp_path_factory.mktemp("cohort")
    for name in ("forces.csv", "trials.csv"):
        shutil.copy(reference_data.data_dir() / name, cohort / name)
    out = cohort / "REF.json"
    result = run("reference", "build", str(cohort), "--out", str(out))
    assert result.returncode == 0, result.stderr
    return out, result


def test_build_shows_progress_and_writes_a_loadable_model(built):
    out, result = built
    assert "18 trials, experts A, B, C, D" in result.stderr
    assert "fitted trial T (18/18)" in result.stderr
    assert "leave-one-out fold 18/18" in result.stderr
    model = json.loads(out.read_text())
    assert sorted(model["labels"]) == sorted(t.label for t in reference_data.load_trials())
    assert set(model["assessment"]["records"]) == {"A", "B", "C", "D", "consensus"}
    subjects = {t.label: t.subject for t in reference_data.load_trials()}
    assert model["subjects"] == [subjects[label] for label in model["labels"]]  # trials.csv's


def test_report_json_has_exactly_the_agreed_structure(built):
    out, _ = built
    result = run("reference", "report", str(out), "--json")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert set(report) == {"experts", "trials", "evidence", "yardstick", "learning_curve"}
    assert [p["n"] for p in report["learning_curve"]] == [10, 15]
    keys = {
        "predictor",
        "loo_mae",
        "baseline_mae",
        "beats_baseline",
        "spearman",
        "interval_coverage",
    }
    assert set(report["experts"]) == {"A", "B", "C", "D", "consensus"}
    for record in report["experts"].values():
        assert set(record) == keys
        assert record["beats_baseline"] == (record["loo_mae"] < record["baseline_mae"])
    stored = json.loads(out.read_text())["assessment"]["loo"]
    for label, row in report["trials"].items():
        assert row["loo_predictions"] == {t: i["score"] for t, i in stored[label].items()}


def test_report_json_gives_each_targets_evidence_and_the_yardstick(built):
    out, _ = built
    result = run("reference", "report", str(out), "--json")
    assert result.returncode == 0, result.stderr
    assert "evidence: axes refit 120/120" in result.stderr  # 15 subjects: 15 + 15 * 14 / 2
    found = json.loads(result.stdout)["evidence"]
    assert (found["unit"], found["folds"], found["permutations"]) == ("subject", 15, 10_000)
    assert set(found["targets"]) == {"A", "B", "C", "D", "consensus"}
    for record in found["targets"].values():
        assert record["unit"] == "subject"
        assert record["prespecified"] == {
            "family": "nearest_neighbour",
            "features": ["amplitude", "consistency"],
            "settings": {"k": 1, "distance": "euclidean", "ties": "the first trial in label order"},
            "source": record["prespecified"]["source"],
        }
        assert 0 < record["permutation_p"] <= record["permutation_p_holm"] <= 1
        assert record["reliable"] == (
            record["permutation_p_holm"] < 0.05 and record["held_out_mae"] < record["baseline_mae"]
        )
        assert {"method", "level", "mean_width", "constant_mean_width", "coverage"} <= set(
            record["interval"]
        )
        assert {"guarantee", "guarantee_note"} <= set(record["interval"])
        assert record["exploratory"]["note"].startswith("exploratory")
    assert set(found["trials"]) == set(json.loads(out.read_text())["labels"])
    yardstick = json.loads(result.stdout)["yardstick"]
    assert set(yardstick["raters"]) == {"A", "B", "C", "D"} and yardstick["reason"] is None
    for rater in yardstick["raters"].values():
        assert rater["n"] == 15 and 0 < rater["mae"] < 3


def test_report_text_names_the_verdicts_and_the_trial_level_unit_is_an_option(built):
    out, _ = built
    text = run("reference", "report", str(out), "--unit", "trial", "--permutations", "1000")
    assert text.returncode == 0, text.stderr
    assert "Evidence (trial-level folds: 18; pre-specified nearest_neighbour" in text.stdout
    assert "force does not predict expert A's scores better than their average yet" in text.stdout
    assert "jackknife+" in text.stdout and "Yardstick C: against the other" in text.stdout
    for bad in (["--unit", "cohort"], ["--permutations", "999"], ["--seed", "-1"]):
        refused = run("reference", "report", str(out), *bad)
        assert refused.returncode == 2 and "error: argument" in refused.stderr, bad


def test_a_model_without_subjects_is_refused_leave_subject_out_and_allowed_trial_level(
    built, tmp_path
):
    out, _ = built
    older = json.loads(out.read_text())
    del older["subjects"]
    path = tmp_path / "OLD.json"
    path.write_text(json.dumps(older))
    refused = run("reference", "report", str(path), "--json")
    assert refused.returncode == 1 and refused.stdout == ""
    assert "keeps no subjects" in refused.stderr and "--unit trial" in refused.stderr
    allowed = run("reference", "report", str(path), "--json", "--unit", "trial")
    assert allowed.returncode == 0, allowed.stderr
    assert json.loads(allowed.stdout)["evidence"]["unit"] == "trial"


def test_analyse_with_the_built_model_gives_one_answer_per_expert(built, tmp_path):
    out, _ = built
    trial = reference_data.load_trials()[4]
    lines = ["incision,sample,force"]
    for number, profile in enumerate(trial.profiles, start=1):
        lines += [f"{number},{k},{float(v)!r}" for k, v in enumerate(profile)]
    path = tmp_path / "E.csv"
    path.write_text("\n".join(lines) + "\n")
    result = run("analyse", str(path), "--reference-model", str(out), "--json")
    assert result.returncode == 0, result.stderr
    analysis = json.loads(result.stdout)
    assert analysis["reference_version"] == json.loads(out.read_text())["version"]
    assert set(analysis["predictions"]) == {"A", "B", "C", "D", "consensus"}
    for answer in analysis["predictions"].values():
        assert {"score", "low", "high", "reliable"} <= set(answer)
        assert 0 <= answer["low"] <= answer["score"] <= answer["high"] <= 3


def test_a_bad_cohort_directory_is_a_clear_error(tmp_path):
    (tmp_path / "trials.csv").write_text("trial,role,expert_a\nX,student,7\n")
    (tmp_path / "forces.csv").write_text("trial,incision,sample,force\nX,1,0,0.1\n")
    result = run("reference", "build", str(tmp_path), "--out", str(tmp_path / "R.json"))
    assert result.returncode == 1
    assert "expert_a must be a score from 0 to 3 or blank, got '7'" in result.stderr
    assert "Traceback" not in result.stderr
    (tmp_path / "trials.csv").write_text("trial,role,subject,expert_a\nX,student,a/b,1\n")
    result = run("reference", "build", str(tmp_path), "--out", str(tmp_path / "R.json"))
    assert result.returncode == 1 and "subject 'a/b' is not valid" in result.stderr
    missing = run("reference", "build", str(tmp_path / "nowhere"), "--out", "x.json")
    assert missing.returncode == 1 and "does not exist" in missing.stderr
    not_a_model = tmp_path / "R.json"
    not_a_model.write_text("{}")
    result = run("reference", "report", str(not_a_model), "--json")
    assert result.returncode == 1 and "not a forceskill reference model" in result.stderr
