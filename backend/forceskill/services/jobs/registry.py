"""The job handler registry: each domain registers the work function of a job kind by name.

A handler runs outside any request: it opens its own transactions from ``session_factory``,
reports ``progress(fraction, message)`` and returns a JSON-able result (a ``result_url`` entry
becomes the job's result link).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

Progress = Callable[[float, str], None]
JobHandler = Callable[[sessionmaker[Session], dict[str, Any], Progress], dict[str, Any]]

HANDLER_MODULES: tuple[str, ...] = (
    "forceskill.services.jobs.fit_jobs",
    "forceskill.services.assessment.reference_versions",
    "forceskill.services.assessment.reference_evidence",
    "forceskill.services.assessment.reanalysis",
    "forceskill.services.campaigns.to_reference",
    "forceskill.services.media.retention",
)
"""The modules whose import registers every handler (a worker imports them all at start)."""

_HANDLERS: dict[str, JobHandler] = {}


class UnknownJobKind(LookupError):
    """No handler is registered for a job's kind (a worker of another version, or a typo)."""


def job_handler(kind: str) -> Callable[[JobHandler], JobHandler]:
    """Register the decorated function as the handler of jobs of `kind` (one per kind)."""

    def register(handler: JobHandler) -> JobHandler:
        existing = _HANDLERS.get(kind)
        if existing is not None and existing is not handler:
            raise ValueError(f"job kind {kind!r} already has a handler")
        _HANDLERS[kind] = handler
        return handler

    return register


def load_handlers() -> None:
    """Import every module of `HANDLER_MODULES`, so each registers its handlers."""
    for module in HANDLER_MODULES:
        importlib.import_module(module)


def handler_for(kind: str) -> JobHandler:
    """The handler registered for `kind`."""
    load_handlers()
    try:
        return _HANDLERS[kind]
    except KeyError:
        raise UnknownJobKind(f"no handler for job kind {kind!r}") from None
