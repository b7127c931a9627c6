"""`forceskill progression OUTCOMES.csv` on real files: the chart, the chosen limit, refusals."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "forceskill.cli", "progression", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.fixture
def outcomes(tmp_path: Path) -> Path:
    path = tmp_path / "outcomes.csv"
    path.write_text("trial,outcome\n1,1\n2,1\n3,0\n4,1\n5,0\n")
    return path


def test_cusum_at_a_given_limit(outcomes: Path) -> None:
    result = run(
        str(outcomes),
        "--method",
        "cusum",
        "--acceptable",
        "0.1",
        "--unacceptable",
        "0.3",
        "--limit",
        "3",
        "--json",
    )
    assert result.returncode == 0, result.stderr
    chart = json.loads(result.stdout)
    f, s = math.log(3), math.log(7 / 9)
    assert chart["score"] == pytest.approx([f, 2 * f, 2 * f + s, 3 * f + s, 3 * f + 2 * s])
    assert chart["limit"] == 3.0 and chart["signal"] == 4
    assert "limit_choice" not in chart


def test_lc_cusum_with_a_chosen_limit(tmp_path: Path) -> None:
    path = tmp_path / "learning.csv"
    path.write_text("outcome\n" + "0\n" * 30)
    result = run(
        str(path),
        "--method",
        "lc-cusum",
        "--acceptable",
        "0.1",
        "--unacceptable",
        "0.3",
        "--alpha",
        "0.05",
        "--horizon",
        "40",
        "--json",
    )
    assert result.returncode == 0, result.stderr
    chart = json.loads(result.stdout)
    choice = chart["limit_choice"]
    assert choice["alpha"] == 0.05 and choice["horizon"] == 40
    assert 0 < choice["false_signal_probability"] <= 0.05
    assert choice["method"] == "exact (Markov chain)"
    step = math.log(0.9 / 0.7)  # 30 successes in a row: the score climbs by one step each
    assert chart["signal"] == math.ceil(chart["limit"] / step)


@pytest.mark.parametrize(
    ("content", "extra", "reason"),
    [
        ("trial,result\n1,1\n", [], "no column 'outcome'"),
        ("outcome\n1\nyes\n", [], "line 3: outcome 'yes' is not 1"),
        ("outcome\n", [], "no outcomes"),
        ("outcome\n1\n", ["--horizon", "10"], "--horizon goes with --alpha"),
    ],
)
def test_bad_files_exit_non_zero_with_the_reason(
    tmp_path: Path, content: str, extra: list[str], reason: str
) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(content)
    result = run(
        str(path),
        "--method",
        "cusum",
        "--acceptable",
        "0.1",
        "--unacceptable",
        "0.3",
        "--limit",
        "2",
        *extra,
    )
    assert result.returncode != 0
    assert reason in result.stderr


def test_alpha_needs_a_horizon_and_rates_in_order(outcomes: Path) -> None:
    no_horizon = run(
        str(outcomes),
        "--method",
        "cusum",
        "--acceptable",
        "0.1",
        "--unacceptable",
        "0.3",
        "--alpha",
        "0.05",
    )
    assert no_horizon.returncode == 1 and "--alpha needs --horizon" in no_horizon.stderr
    reversed_rates = run(
        str(outcomes),
        "--method",
        "cusum",
        "--acceptable",
        "0.3",
        "--unacceptable",
        "0.1",
        "--limit",
        "2",
    )
    assert reversed_rates.returncode == 1 and "must be below" in reversed_rates.stderr
    missing = run(
        str(outcomes.with_name("absent.csv")),
        "--method",
        "cusum",
        "--acceptable",
        "0.1",
        "--unacceptable",
        "0.3",
        "--limit",
        "2",
    )
    assert missing.returncode == 1 and "cannot read" in missing.stderr
