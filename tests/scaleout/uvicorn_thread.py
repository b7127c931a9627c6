"""A real uvicorn server for an app object, in a thread of the test process (real sockets, real
threadpool, responses sent before background tasks run)."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import uvicorn
from tests.scaleout.servers import free_port

DEADLINE_S = 60.0  # to start and to stop; generous for a loaded machine


@contextmanager
def serve(app: Any) -> Iterator[str]:
    """Serve `app` on a free local port until the block ends; yields its base URL."""
    config = uvicorn.Config(app, host="127.0.0.1", port=free_port(), log_level="warning")
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, name="uvicorn", daemon=True)
    thread.start()
    deadline = time.monotonic() + DEADLINE_S
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            raise RuntimeError("uvicorn did not start")
        time.sleep(0.05)
    try:
        yield f"http://127.0.0.1:{config.port}"
    finally:
        server.should_exit = True
        thread.join(DEADLINE_S)
