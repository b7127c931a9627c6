"""Run a coroutine from a synchronous test on an event loop of its own, in a thread of its own.

The session's sync Playwright (tests/browser.py) keeps an event loop running in the main thread
of any pytest process that opened the browser, and there `asyncio.run` refuses to start; under
xdist any test file may follow the browser tests in the same worker.
"""

from __future__ import annotations

import asyncio
from collections.abc import Coroutine
from concurrent.futures import ThreadPoolExecutor
from typing import Any, TypeVar

T = TypeVar("T")


def run_coroutine(coroutine: Coroutine[Any, Any, T]) -> T:
    """`asyncio.run(coroutine)` in a fresh thread, where no running loop is in the way."""
    with ThreadPoolExecutor(max_workers=1) as pool:
        return pool.submit(asyncio.run, coroutine).result()
