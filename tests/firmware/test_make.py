"""The firmware build: `make -C firmware test` (cmocka) and `make -C firmware target`."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

FIRMWARE = Path(__file__).resolve().parents[2] / "firmware"

pytestmark = [
    pytest.mark.timeout(300),
    pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed"),
]


def make(*targets: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        ["make", "-C", str(FIRMWARE), *targets],
        capture_output=True,
        text=True,
        timeout=280,
        check=False,
    )


def test_core_unit_tests_pass_with_warnings_as_errors() -> None:
    result = make("-B", "test")  # -B: rebuild, so the compiler flags are visible
    output = result.stdout + result.stderr
    assert result.returncode == 0, output
    assert "-std=c99 -Wall -Wextra -Werror" in result.stdout
    assert "FAILED" not in output
    assert output.count("PASSED") == len(list((FIRMWARE / "tests").glob("test_*.c")))


@pytest.mark.skipif(shutil.which("msp430-elf-gcc") is not None, reason="toolchain present")
def test_target_says_plainly_that_the_toolchain_is_missing() -> None:
    result = make("target")
    assert result.returncode == 0
    assert "msp430-elf-gcc is missing" in result.stdout
