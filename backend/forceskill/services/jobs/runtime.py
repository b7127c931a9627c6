"""What runs a server process's jobs: the embedded worker, or (with FORCESKILL_BROKER_URL)
only the sending side of the Dramatiq queue, the work being done by ``forceskill worker``."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from sqlalchemy import Engine
from sqlalchemy.orm import Session, sessionmaker

from forceskill.services.jobs.embedded import EmbeddedWorker
from forceskill.services.jobs.states import JobTiming
from forceskill.services.jobs.submit import install_dispatcher
from forceskill.settings import Settings
from forceskill.storage.engine import make_session_factory


@dataclass(frozen=True)
class JobRuntime:
    """A started job runtime and how to stop it."""

    stop: Callable[[float], None]


def start_job_runtime(
    settings: Settings, engine: Engine, request_factory: sessionmaker[Session]
) -> JobRuntime:
    """Start this process's side of the jobs; sessions of `request_factory` announce theirs."""
    worker_factory = make_session_factory(engine)
    if settings.broker_url is not None:
        from forceskill.services.jobs.dramatiq_queue import job_queue  # the 'scale' extra

        queue = job_queue(settings, worker_factory)
        install_dispatcher(request_factory, queue.announce)
        return JobRuntime(stop=lambda _timeout: queue.broker.close())
    worker = EmbeddedWorker(worker_factory, JobTiming.from_settings(settings))
    install_dispatcher(request_factory, worker.wake)
    worker.start()
    return JobRuntime(stop=worker.stop)
