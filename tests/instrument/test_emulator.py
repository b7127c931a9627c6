"""Locating, building and running the emulator (forceskill.instrument.emulator)."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

from forceskill.instrument.emulator import (
    EmulatorBuildError,
    EmulatorOptions,
    EmulatorOptionsError,
    build_emulator,
    emulator_binary,
    firmware_dir,
    run_emulator,
)

pytestmark = pytest.mark.timeout(120)


def test_firmware_dir_is_the_checkout_folder() -> None:
    assert (firmware_dir() / "Makefile").is_file()
    assert (firmware_dir() / "src" / "core" / "scalpel.c").is_file()
    assert emulator_binary() == firmware_dir() / "build" / "scalpel-emu"


def _packaged_copy(folder: Path) -> Path:
    """The firmware files the wheel ships (pyproject's force-include), copied to ``folder``."""
    for part in ("Makefile", "src/core", "host"):
        source, target = firmware_dir() / part, folder / part
        if source.is_dir():
            shutil.copytree(source, target)
        else:
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, target)
    return folder


def test_installed_sources_build_once_into_the_cache_keyed_by_their_hash(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    sources = _packaged_copy(tmp_path / "site-packages" / "_firmware")

    binary = build_emulator(sources)
    assert binary.parent.parent == tmp_path / "cache" / "forceskill"
    assert binary.parent.name.startswith("scalpel-emu-")
    assert os.access(binary, os.X_OK)
    built = binary.stat().st_mtime_ns
    assert build_emulator(sources) == binary
    assert binary.stat().st_mtime_ns == built  # the second call reuses it
    assert list(binary.parent.iterdir()) == [binary]  # no scratch folder left behind
    assert not (sources / "build").exists()  # the installed package is never written to
    result = subprocess.run([str(binary), "--rate=0"], capture_output=True, text=True, timeout=10)
    assert result.returncode == 2  # a real scalpel-emu answering its own argument check

    with (sources / "host" / "emu_main.c").open("a") as source:
        source.write("/* a new release */\n")
    assert emulator_binary(sources) != binary  # an upgrade builds anew


def test_missing_compiler_is_named(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.delenv("CC", raising=False)
    tools = tmp_path / "bin"
    tools.mkdir()
    (tools / "make").symlink_to(shutil.which("make") or "/usr/bin/make")
    monkeypatch.setenv("PATH", str(tools))
    sources = _packaged_copy(tmp_path / "_firmware")
    with pytest.raises(EmulatorBuildError, match=r"cc or gcc \(a C compiler\) is not installed"):
        build_emulator(sources)
    (tools / "make").unlink()
    with pytest.raises(EmulatorBuildError, match=r"cc or gcc .* and make are not installed"):
        build_emulator(sources)
    assert not (tmp_path / "cache").exists()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"protocol": "binary"}, "protocol"),
        ({"rate_hz": 0}, "rate_hz"),
        ({"garbage_rate": 1.5}, "garbage_rate"),
        ({"script": Path("/no/such/script.csv")}, "does not exist"),
        ({"serial_number": "x" * 25}, "serial_number"),
        ({"speed": 0.5}, "speed"),
        ({"speed": 21.0}, "speed"),
        ({"speed": float("nan")}, "speed"),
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
    assert "--wait-for-tare" not in args
    assert "--speed=1.0" in args
    assert "--speed=8.0" in EmulatorOptions(speed=8.0).to_args()
    assert "--wait-for-tare" in EmulatorOptions(wait_for_tare=True).to_args()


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
        (["--speed=0.5"], "--speed"),
        (["--speed=25"], "--speed"),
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
