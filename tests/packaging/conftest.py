"""A wheel of this checkout installed into a fresh venv made from the plain interpreter, and
its ``forceskill demo`` served from another folder, as a new user runs it."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from tests.e2e.conftest import DemoServer, serving_demo

ROOT = Path(__file__).resolve().parents[2]
LOCK = ROOT / "requirements" / "test.lock"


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


@pytest.fixture(scope="session")
def wheel_venv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A venv (no system site packages) holding the wheel and its dependencies at the lock's
    versions, installed with pip from the registry or its cache. The wheel is built with the
    locked hatchling (``--no-build-isolation``); nothing is byte-compiled ahead, which is most
    of an install's time on two cores."""
    folder = tmp_path_factory.mktemp("wheel")
    build = ["wheel", "--no-deps", "--no-build-isolation", "-q", "-w", folder, ROOT]
    run([sys.executable, "-m", "pip", *build])
    wheel = next(folder.glob("forceskill-*.whl"))
    venv = folder / "venv"
    run([base_python(), "-m", "venv", venv], env=clean_env())
    install = ["install", "-q", "--no-compile", "-c", LOCK, wheel]
    run([venv / "bin" / "python", "-m", "pip", *install], env=clean_env())
    return venv


@pytest.fixture(scope="session")
def elsewhere(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder that is neither the checkout nor the venv: where the user runs the demo."""
    return tmp_path_factory.mktemp("elsewhere")


@pytest.fixture(scope="session")
def user_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An empty ``XDG_CACHE_HOME``: the emulator is built on first use as for a new user."""
    return tmp_path_factory.mktemp("cache")


@pytest.fixture(scope="session")
def wheel_demo(wheel_venv: Path, elsewhere: Path, user_cache: Path) -> Iterator[DemoServer]:
    """The installed ``forceskill demo``, started in ``elsewhere``."""
    env = clean_env(XDG_CACHE_HOME=str(user_cache))
    with serving_demo([str(wheel_venv / "bin" / "forceskill")], elsewhere, env) as server:
        yield server
