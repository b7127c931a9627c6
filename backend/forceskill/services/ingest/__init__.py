"""Live ingest use cases, one import for the routers and the CLI.

Two paths feed the same :class:`~forceskill.services.ingest.pipeline.StreamPipeline`:

* **serial** (:mod:`~forceskill.services.ingest.sessions`): the server opens one of its own
  listed serial ports (or starts the emulator) and a background thread reads it
  (:mod:`~forceskill.services.ingest.serial`, watched by
  :mod:`~forceskill.services.ingest.watchdog`);
* **bridge** (:mod:`~forceskill.services.ingest.bridge`): ``forceskill bridge`` next to the
  scalpel posts batches over a WebSocket, each stored exactly once and acknowledged only
  after the commit.

The :class:`~forceskill.services.ingest.registry.IngestRegistry` (one per server process)
holds the running sessions and pipelines. Each stream's instrument and calibration follow the
connected device (:mod:`~forceskill.services.ingest.devices`); :mod:`ingest_live` builds the
live socket's ``hello``. Access: the ``ingest`` scope, and the subject must be visible to the
caller (a trainee ingests only into their own subject's trials); an open socket re-decides it
for its trials at every re-check (:func:`~forceskill.services.ingest.streams.ensure_still_visible`).
"""

from __future__ import annotations

from forceskill.services.ingest.bridge import BatchAck, accept_batch
from forceskill.services.ingest.hello import live_snapshot
from forceskill.services.ingest.registry import IngestRegistry, fit_completed_trial
from forceskill.services.ingest.sessions import (
    get_status,
    list_ports,
    list_streams,
    start_serial,
    stop,
    tare,
)
from forceskill.services.ingest.streams import EMULATOR_PORT, StreamStatus, ensure_still_visible

__all__ = [
    "EMULATOR_PORT",
    "BatchAck",
    "IngestRegistry",
    "StreamStatus",
    "accept_batch",
    "ensure_still_visible",
    "fit_completed_trial",
    "get_status",
    "list_ports",
    "list_streams",
    "live_snapshot",
    "start_serial",
    "stop",
    "tare",
]
