"""Fixtures of the xAPI tests: a real ralph LRS (tests/lrs.py) and this process's xAPI
configuration pointing at it, put back to off after each test."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from tests.lrs import PASSWORD, USERNAME, Ralph, install_ralph

from forceskill.services.xapi import config as xapi_config
from forceskill.services.xapi.config import XapiConfig

SITE = "http://site.test/"


@pytest.fixture(scope="session")
def ralph_python(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """ralph's interpreter, in a venv of its own made once per session."""
    return install_ralph(tmp_path_factory.mktemp("ralph") / "venv")


@pytest.fixture
def ralph(ralph_python: Path, tmp_path: Path) -> Iterator[Ralph]:
    """A fresh, running ralph LRS (empty store) for one test; stopped afterwards."""
    folder = tmp_path / "lrs"
    folder.mkdir()
    lrs = Ralph(ralph_python, folder)
    lrs.start()
    yield lrs
    lrs.stop()


def lrs_config(endpoint: str, *, timeout_s: float = 5.0, backoff_s: float = 0.05) -> XapiConfig:
    """A configuration sending to ``endpoint`` with the test LRS's credentials."""
    return XapiConfig(endpoint, USERNAME, PASSWORD, SITE, timeout_s, backoff_s)


@pytest.fixture
def xapi_on(ralph: Ralph) -> Iterator[XapiConfig]:
    """xAPI on in this process, sending to ``ralph``; off again after the test."""
    config = lrs_config(ralph.endpoint)
    xapi_config.install(config)
    yield config
    xapi_config.install(None)
