"""Whether and where this process sends xAPI statements (FORCESKILL_XAPI_*).

The composition roots (the app, the CLI) install the settings they run on; a process that
installs none reads the environment on first use. ``None`` means xAPI is off: nothing is written.
"""

from __future__ import annotations

from dataclasses import dataclass

from forceskill.settings import Settings, get_settings

MAX_BACKOFF_S = 600.0


@dataclass(frozen=True)
class XapiConfig:
    """The LRS to send to, this site's identity in the statements, and the sender's timing."""

    endpoint: str
    username: str
    password: str
    site_url: str
    timeout_s: float
    backoff_s: float

    @property
    def lease_s(self) -> float:
        """How long a sender holds a statement it is sending: past its request's timeout."""
        return 3 * self.timeout_s

    def backoff_after(self, attempts: int) -> float:
        """Seconds before the next try of a statement that failed ``attempts`` times."""
        return min(self.backoff_s * 2 ** max(attempts - 1, 0), MAX_BACKOFF_S)


def from_settings(settings: Settings) -> XapiConfig | None:
    """The xAPI configuration of ``settings``, or None when no endpoint is set."""
    if settings.xapi_endpoint is None:
        return None
    site = settings.xapi_site_url or f"http://{settings.host}:{settings.port}/"
    return XapiConfig(
        endpoint=settings.xapi_endpoint,
        username=settings.xapi_username,
        password=settings.xapi_password,
        site_url=site,
        timeout_s=settings.xapi_timeout_s,
        backoff_s=settings.xapi_retry_backoff_s,
    )


_installed: list[XapiConfig | None] = []


def install(config: XapiConfig | None) -> None:
    """Make ``config`` this process's xAPI configuration (the app and CLI do, from settings)."""
    _installed[:] = [config]


def current() -> XapiConfig | None:
    """This process's xAPI configuration: the installed one, else the environment's."""
    if not _installed:
        install(from_settings(get_settings()))
    return _installed[0]
