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


EM_MSP430 = 105
"""ELF e_machine of the TI MSP430."""


def test_core_compiles_for_the_msp430_with_conversion_warnings_as_errors(tmp_path: Path) -> None:
    build = tmp_path / "build"
    result = make("core-msp430", f"BUILD={build}")
    assert result.returncode == 0, result.stdout + result.stderr
    objects = sorted((build / "msp430-core").glob("*.o"))
    assert [o.stem for o in objects] == sorted(p.stem for p in (FIRMWARE / "src/core").glob("*.c"))
    for path in objects:
        header = path.read_bytes()[:20]
        assert header[:4] == b"\x7fELF" and int.from_bytes(header[18:20], "little") == EM_MSP430


def test_core_that_assumes_a_32_bit_int_fails_the_msp430_build(tmp_path: Path) -> None:
    core = tmp_path / "core"
    shutil.copytree(FIRMWARE / "src/core", core)
    probe = core / "crc16.c"
    probe.write_text(
        probe.read_text() + "\nint crc16_probe(void);\nint crc16_probe(void) { return 40000; }\n"
    )
    result = make("core-msp430", f"BUILD={tmp_path / 'build'}", f"CORE_DIR={core}")
    assert result.returncode != 0
    assert "40000 to -25536" in result.stderr
