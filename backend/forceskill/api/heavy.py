"""Heavy reads (the cohort figures and the cohort analytics, over every visible trial): at most
`FORCESKILL_HEAVY_READS` computed at once per server process, in worker processes of their own.

Measured (benchmarks/heavy_reads.py): five cohort figures computed in request threads made
`/auth/me` wait for the GIL (p99 36-76x its time alone), and even one at a time in a thread
7x, so a limit in threads is not enough. Here a heavy read takes a slot (at most `limit` run;
at most `queue` more wait in their request threads, the rest get 503 with ``Retry-After``) and
computes in a spawned worker process at a lower CPU priority, on its own connection and read
transaction, so light requests keep the server's interpreter and CPU share. Where no other
process can see the request's data (a test's session joined to its connection, in-memory
SQLite) it computes in the request's thread and session, under the same slots.
"""

from __future__ import annotations

import gc
import multiprocessing
import multiprocessing.connection
import os
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from typing import Any, TypeVar

from fastapi import Request, Response
from pydantic import BaseModel
from sqlalchemy import Engine
from sqlalchemy.orm import Session, sessionmaker

from forceskill.services.accounts.access import Principal
from forceskill.services.errors import NotAuthenticated, ServiceUnavailable
from forceskill.storage.engine import make_engine, make_session_factory, read_transaction
from forceskill.storage.models import User

T = TypeVar("T", bound=BaseModel)

RETRY_AFTER_S = 2
"""The ``Retry-After`` of a refusal: about two cohort figures' time alone (measured 0.5-1.2 s)."""
WORKER_NICENESS = 10
"""How much lower the workers' CPU priority is: a light request's thread wins a busy core."""
AUTOGROUP = "/proc/self/autogroup"
"""Linux's per-session scheduling group, whose nice value weighs it against other sessions."""

_worker_sessions: sessionmaker[Session] | None = None
"""In a worker process: sessions on the server's database (set by `_start_worker`)."""


class HeavyReadsBusy(ServiceUnavailable):
    """Every heavy-read slot is taken and the queue is full; the same request may come later."""

    code = "heavy_reads_busy"


class HeavyReads:
    """A process's heavy-read slots and the worker processes that compute them."""

    def __init__(self, limit: int, queue: int, retry_after_s: int = RETRY_AFTER_S) -> None:
        self.limit, self.queue, self.retry_after_s = limit, queue, retry_after_s
        self._state = threading.Condition()
        self._running = 0
        self._waiting = 0
        self._pool: ProcessPoolExecutor | None = None

    @contextmanager
    def slot(self) -> Iterator[None]:
        """Hold one of the `limit` slots, waiting in line if `queue` has room, else refused."""
        with self._state:
            if self._running >= self.limit and self._waiting >= self.queue:
                busy = HeavyReadsBusy(
                    f"the server is computing {self._running} reports and {self._waiting} more "
                    f"wait; ask again in {self.retry_after_s} s",
                    {"retry_after_s": self.retry_after_s},
                )
                busy.retry_after_s = self.retry_after_s
                raise busy
            self._waiting += 1
            try:
                self._state.wait_for(lambda: self._running < self.limit)
            finally:
                self._waiting -= 1
            self._running += 1
        try:
            yield
        finally:
            with self._state:
                self._running -= 1
                self._state.notify()

    def compute(
        self,
        factory: sessionmaker[Session],
        session: Session,
        principal: Principal,
        compute: Callable[..., T],
        **params: Any,
    ) -> bytes:
        """``compute(session, principal, **params)`` in a slot, as its JSON: in a worker
        process when the database is one other processes can open, else here on `session`."""
        url = _shared_database_url(factory)
        with self.slot():
            if url is None:
                return _json(compute(session, principal, **params))
            caller = (principal.user.id, sorted(principal.scopes), principal.via)
            future = self._workers(url).submit(_compute, caller, compute, params)
            try:
                return future.result()
            except BrokenProcessPool:
                self._discard_pool()
                raise ServiceUnavailable("a report worker stopped; ask again") from None

    def warm(self, factory: sessionmaker[Session]) -> None:
        """Start the worker processes now, without waiting for them, so the first heavy read
        after a start does not pay for one (5.9 s measured for the first cohort figure, 0.57 s
        for the next); nothing to start where no other process can open the database."""
        url = _shared_database_url(factory)
        if url is not None:
            pool = self._workers(url)
            for _ in range(self.limit):
                pool.submit(os.getpid)

    def _workers(self, url: str) -> ProcessPoolExecutor:
        """The worker processes on the database at `url` (one app has one), made on first use."""
        with self._state:
            if self._pool is None:
                self._pool = ProcessPoolExecutor(
                    max_workers=self.limit,
                    mp_context=multiprocessing.get_context("spawn"),
                    initializer=_start_worker,
                    initargs=(url,),
                )
            return self._pool

    def _discard_pool(self) -> None:
        """Forget a broken pool (a worker died); the next heavy read starts new workers."""
        with self._state:
            pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=False)

    def close(self) -> None:
        """Stop the worker processes (when the server stops) without waiting for their work.

        Once the server stops, a report still computing is nobody's, and a worker still
        starting (importing the app at a low priority) would hold the stop until its start
        ends: 20-30 s measured per stop in the test suite on a loaded machine, whose apps
        stop a second after they start. So the workers are ended (SIGTERM) and reaped.
        """
        with self._state:
            pool, self._pool = self._pool, None
        if pool is None:
            return
        # ProcessPoolExecutor has no public way to end its workers before Python 3.14; its
        # table of them is dropped by shutdown, so it is taken first
        processes = list((pool._processes or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            process.terminate()
        for process in processes:
            process.join()


def heavy_read(
    request: Request,
    session: Session,
    principal: Principal,
    compute: Callable[..., T],
    **params: Any,
) -> Response:
    """A route's heavy computation under the app's `HeavyReads`, answered as the JSON the
    worker wrote (the route's `response_model` documents it); `compute` must be a module-level
    function (a worker process imports it by name)."""
    reads: HeavyReads = request.app.state.heavy_reads
    factory = request.app.state.session_factory
    body = reads.compute(factory, session, principal, compute, **params)
    return Response(content=body, media_type="application/json")


def _json(result: BaseModel) -> bytes:
    """A report's JSON, written where it was computed: validating and encoding a figure in
    the server's interpreter held its GIL from light requests (p99 2.3-2.8x their time alone
    measured with the server doing it)."""
    return result.model_dump_json().encode()


def _shared_database_url(factory: sessionmaker[Session]) -> str | None:
    """The URL of the factory's database if another process can open it (not a test's joined
    connection, not in-memory SQLite)."""
    bind = factory.kw.get("bind")
    if not isinstance(bind, Engine):
        return None
    if bind.url.get_backend_name() == "sqlite" and bind.url.database in (None, "", ":memory:"):
        return None
    return bind.url.render_as_string(hide_password=False)


def _start_worker(url: str) -> None:
    """A worker process's start: a lower CPU priority and its own engine on the database.

    With Linux's autogroup scheduling (the default) a nice value only ranks the processes of
    one session, which then share one CPU share: a worker in the server's session would spend
    the server's share. So the worker starts a session of its own and lowers that session's
    weight (its autogroup), besides its own nice value where there is no autogroup.
    """
    global _worker_sessions
    threading.Thread(target=_exit_with_server, daemon=True, name="heavy-read-parent").start()
    os.setsid()
    os.nice(WORKER_NICENESS)
    if os.path.exists(AUTOGROUP):
        with open(AUTOGROUP, "w") as autogroup:
            autogroup.write(str(WORKER_NICENESS))
    _worker_sessions = make_session_factory(make_engine(url))


def _exit_with_server() -> None:
    """In a worker: end the process when the server's ends, even by SIGKILL (in a session of
    its own it gets no signal from the server's terminal)."""
    parent = multiprocessing.parent_process()
    if parent is None:
        return
    multiprocessing.connection.wait([parent.sentinel])
    os._exit(1)


def _compute(
    caller: tuple[int, list[str], Any],
    compute: Callable[..., T],
    params: dict[str, Any],
) -> bytes:
    """In a worker: the caller's principal read again and `compute` in a read transaction,
    its result as JSON."""
    assert _worker_sessions is not None, "_start_worker did not run"
    user_id, scopes, via = caller
    with _no_cycle_collection(), read_transaction(_worker_sessions) as session:
        user = session.get(User, user_id)
        if user is None or not user.is_active:
            raise NotAuthenticated("the account is no longer active")
        return _json(compute(session, Principal(user, frozenset(scopes), via), **params))


@contextmanager
def _no_cycle_collection() -> Iterator[None]:
    """In a worker (one read at a time, no other thread allocating): the cyclic collector off
    while a read computes. A read of 10,000 trials makes a few hundred thousand objects that
    live until it returns, so the collector scanned the whole heap for them to free nothing
    (a fifth of the read's time measured); what the read leaves in cycles is collected later."""
    gc.disable()
    try:
        yield
    finally:
        gc.enable()
