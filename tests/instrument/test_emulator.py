"""Locating, building and running the emulator (forceskill.instrument.emulator)."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from forceskill.instrument.emulator import (
    EmulatorOptions,
    EmulatorOptionsError,
    build_emulator,
    firmware_dir,
    run_emulator,
)

pytestmark = pytest.mark.timeout(120)


def test_firmware_dir_is_the_checkout_folder() -> None:
    assert (firmware_dir() / "Makefile").is_file()
    assert (firmware_dir() / "src" / "core" / "scalpel.c").is_file()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"protocol": "binary"}, "protocol"),
        ({"rate_hz": 0}, "rate_hz"),
        ({"garbage_rate": 1.5}, "garbage_rate"),
        ({"script": Path("/no/such/script.csv")}, "does not exist"),
        ({"serial_number": "x" * 25}, "serial_number"),
    ],
)
def test_invalid_options_are_rejected(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(EmulatorOptionsError, match=message):
        EmulatorOptions(**kwargs)  # type: ignore[arg-type]


def test_options_become_command_line_flags(tmp_path: Path) -> None:
    args = EmulatorOptions(protocol="text", rate_hz=1000, link=tmp_path / "l", seed=7).to_args()
    assert "--protocol=text" in args
    assert "--rate=1000" in args
    assert "--seed=7" in args
    assert f"--link={tmp_path / 'l'}" in args


def test_running_emulator_exposes_a_terminal() -> None:
    with run_emulator(EmulatorOptions()) as emu:
        fd = os.open(emu.path, os.O_RDWR | os.O_NOCTTY)
        try:
            assert os.isatty(fd)
        finally:
            os.close(fd)
        assert emu.process.poll() is None
    assert emu.process.returncode == 0  # SIGTERM is a clean shutdown


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--rate=0"], "--rate"),
        (["--protocol=binary"], "--protocol"),
        (["--script=/no/such.csv"], "cannot open force script"),
        (["--noise=abc"], "not a number"),
    ],
)
def test_binary_rejects_bad_arguments_clearly(argv: list[str], message: str) -> None:
    result = subprocess.run(
        [str(build_emulator()), *argv], capture_output=True, text=True, timeout=10, check=False
    )
    assert result.returncode == 2
    assert message in result.stderr


def test_script_without_required_columns_is_rejected(tmp_path: Path) -> None:
    script = tmp_path / "bad.csv"
    script.write_text("incision,force\n1,0.5\n")
    result = subprocess.run(
        [str(build_emulator()), f"--script={script}"],
        capture_output=True,
        text=True,
        timeout=10,
        check=False,
    )
    assert result.returncode == 2
    assert "incision,sample,force" in result.stderr
