"""A wheel of this checkout installed into a fresh venv made from the plain interpreter, and
its ``forceskill demo`` served from another folder, as a new user runs it."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from tests.e2e.conftest import DemoServer, serving_demo
from tests.packaging.install import build_wheel, clean_env, install_in_fresh_venv, run

__all__ = ["clean_env", "run"]  # the packaging tests import them from here


@pytest.fixture(scope="session")
def wheel_venv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A venv (no system site packages) holding the wheel and its dependencies at the lock's
    versions, installed by the locked uv from PyPI or its cache (tests/packaging/install.py)."""
    folder = tmp_path_factory.mktemp("wheel")
    return install_in_fresh_venv(build_wheel(folder), folder / "venv")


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
    """The installed ``forceskill demo``, started in ``elsewhere``; its emulated scalpel streams
    8 times faster than real time (the same trial, sooner): the tests here record whole
    trials to check the install, not the pace (tests/e2e checks the live page at human speed)."""
    env = clean_env(XDG_CACHE_HOME=str(user_cache), FORCESKILL_EMULATOR_SPEED="8")
    with serving_demo([str(wheel_venv / "bin" / "forceskill")], elsewhere, env) as server:
        yield server
