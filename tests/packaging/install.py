"""Build this checkout's wheel and install it, with the lock's dependency versions, into a fresh
venv made from the plain interpreter: the steps of tests/packaging and of its benchmark."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import Literal

import pytest

ROOT = Path(__file__).resolve().parents[2]
LOCK = ROOT / "requirements" / "test.lock"
Installer = Literal["uv", "pip"]


def base_python() -> Path:
    """The interpreter this one was made from: never a venv's, whose site packages would leak."""
    version = f"python{sys.version_info.major}.{sys.version_info.minor}"
    return Path(sys.base_prefix) / "bin" / version


def run(command: list[str | Path], **kwargs: object) -> subprocess.CompletedProcess[str]:
    """Run a setup step; fail the test with its output if it fails."""
    result = subprocess.run(
        [str(part) for part in command], capture_output=True, text=True, check=False, **kwargs
    )
    if result.returncode != 0:
        pytest.fail(f"{' '.join(map(str, command))} failed:\n{result.stdout}{result.stderr}")
    return result


def clean_env(**extra: str) -> dict[str, str]:
    """This environment without anything that points Python at the checkout or another venv."""
    dropped = ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV", "PYTHONSTARTUP")
    env = {
        key: value
        for key, value in os.environ.items()
        if not key.startswith("FORCESKILL_") and key not in dropped
    }
    return {**env, **extra}


def build_wheel(folder: Path) -> Path:
    """The checkout's wheel, built by the locked hatchling (no build isolation) into ``folder``."""
    build = ["wheel", "--no-deps", "--no-build-isolation", "-q", "-w", folder, ROOT]
    run([sys.executable, "-m", "pip", *build])
    return next(folder.glob("forceskill-*.whl"))


def install_in_fresh_venv(wheel: Path, venv: Path, installer: Installer = "uv", **env: str) -> Path:
    """A venv of the base interpreter (no system site packages) holding ``wheel`` and its
    dependencies at the lock's versions; ``env`` is added to the installer's environment.

    ``uv`` (the locked one, run by this interpreter) installs from its download cache by links,
    in seconds once the cache holds the lock's wheels; ``pip`` is the slower path a user takes.
    Nothing is byte-compiled ahead, which would be most of an install's time on two cores.
    """
    if installer == "uv":
        run([base_python(), "-m", "venv", "--without-pip", venv], env=clean_env())
        python = venv / "bin" / "python"
        install = [sys.executable, "-m", "uv", "pip", "install", "--python", python]
    else:
        run([base_python(), "-m", "venv", venv], env=clean_env())
        install = [venv / "bin" / "python", "-m", "pip", "install", "--no-compile"]
    run([*install, "-q", "-c", LOCK, wheel], env=clean_env(**env))
    return venv
