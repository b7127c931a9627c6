"""Runtime configuration from the environment (prefix FORCESKILL_), validated once at start."""

from __future__ import annotations

import logging
import os
import secrets
from functools import lru_cache
from pathlib import Path
from typing import Literal
from urllib.parse import urlsplit

from pydantic import Field, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from forceskill.services.validation import (
    MAX_RATE_HZ,
    MAX_REFERENCE_FORCE_N,
    MIN_RATE_HZ,
    MIN_REFERENCE_FORCE_N,
)

INSECURE_DEFAULT_KEY = "change-me"
log = logging.getLogger(__name__)


class Settings(BaseSettings):
    """Every FORCESKILL_ variable; the README's configuration table lists the same names."""

    model_config = SettingsConfigDict(env_prefix="FORCESKILL_", extra="ignore")

    mode: Literal["local", "production"] = "local"
    database_url: str = "sqlite:///./forceskill.db"
    secret_key: str = ""
    secret_key_file: Path = Path("forceskill-secret.key")
    host: str = "127.0.0.1"
    port: int = Field(default=8000, ge=1, le=65535)
    reference_force_n: float = Field(
        default=10.0,
        ge=MIN_REFERENCE_FORCE_N,
        le=MAX_REFERENCE_FORCE_N,
        description="Fixed force (N) that new trials are normalised against.",
    )
    sample_rate_hz: float = Field(
        default=30.0,
        ge=MIN_RATE_HZ,
        le=MAX_RATE_HZ,
        description="Default scalpel sample rate (Hz), in the range every trial's rate must be.",
    )
    max_upload_bytes: int = Field(default=5_000_000, gt=0)
    login_attempts_per_minute: int = Field(
        default=10,
        gt=0,
        description="Failed logins per account and address before exponential back-off starts.",
    )
    trusted_proxies: str = Field(
        default="",
        description="Comma-separated addresses of reverse proxies whose X-Forwarded-For and "
        "X-Forwarded-Proto are believed; empty (the default): no proxy header is trusted.",
    )
    session_hours: float = Field(default=12.0, gt=0)
    cookie_secure: bool = Field(
        default=False,
        description="Send the session cookie only over HTTPS; in production mode true unless "
        "set false explicitly (which is logged as a warning).",
    )
    serial_ports: str = Field(
        default="",
        description="Comma-separated serial device paths (glob patterns allowed) that ingest "
        "sessions may open besides the emulator and this machine's USB serial devices (a "
        "built-in UART such as /dev/ttyS0 only when listed here).",
    )
    max_emulators: int = Field(
        default=4,
        ge=1,
        le=64,
        description="Emulated scalpels (a process each) one server process runs at once; a "
        "further start is refused with 429.",
    )
    max_emulators_per_user: int = Field(
        default=1,
        ge=1,
        le=16,
        description="Emulated scalpels one account runs at once; a further start is refused "
        "with 409 naming the running session to stop.",
    )
    emulator_speed: float = Field(
        default=1.0,
        ge=1.0,
        le=20.0,
        description="Times faster than real time the emulated scalpel streams its trial (1-20; "
        "1, real time, is what a trainee practises at): the same samples and sample times, "
        "sooner, for a quick demo or a test that records whole trials; the live page's "
        "measured rate shows the faster arrival.",
    )
    abandoned_after_s: float = Field(
        default=600.0,
        ge=5.0,
        le=86_400.0,
        description="Seconds a serial session (a port or an emulator) may go without a live "
        "viewer and without cutting (force beyond the rest band, an incision, a tare) before "
        "the server stops it, keeping its samples and ending its emulator.",
    )
    broker_url: str | None = Field(
        default=None,
        max_length=512,
        description="Redis URL (redis:// or rediss://) carrying live fan-out, shared counters "
        "and jobs between processes; unset (the default): everything stays in this process.",
    )
    broker_prefix: str = Field(
        default="forceskill",
        pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,39}$",
        description="Prefix of every Redis key and channel, so several sites (or tests) can "
        "share one Redis.",
    )
    job_heartbeat_s: float = Field(
        default=5.0,
        ge=0.2,
        le=300.0,
        description="Seconds between heartbeats of a running job; a job (or a Dramatiq worker) "
        "silent for three heartbeats is taken as dead and its job is run again.",
    )
    job_retry_backoff_s: float = Field(
        default=2.0,
        ge=0.1,
        le=600.0,
        description="Delay before a failed job's first retry; each further retry waits twice "
        "as long (at most 10 minutes).",
    )
    heavy_reads: int = Field(
        default_factory=lambda: min(max(1, (os.cpu_count() or 2) - 1), 32),
        ge=1,
        le=32,
        description="Heavy reports (the cohort figures and analytics) one server process "
        "computes at once, each in a worker process of its own; by default one less than the "
        "machine's cores, so one core stays for light requests.",
    )
    heavy_read_queue: int = Field(
        default=8,
        ge=0,
        le=256,
        description="Heavy reports that may wait for a free worker; a further one is refused "
        "with 503 and Retry-After.",
    )
    proficiency_standard: Literal["contrasting_groups", "tolerance_interval"] = Field(
        default="contrasting_groups",
        description="How this site sets its proficiency standard on the active reference: "
        "contrasting groups (the cut where the students' and surgeons' distributions cross) or "
        "a tolerance interval of the surgeons' trials.",
    )
    standard_coverage: float = Field(
        default=0.9,
        ge=0.5,
        lt=1.0,
        description="The tolerance interval's coverage of the surgeons' population.",
    )
    standard_confidence: float = Field(
        default=0.95,
        ge=0.5,
        lt=1.0,
        description="The tolerance interval's confidence.",
    )

    xapi_endpoint: str | None = Field(
        default=None,
        max_length=512,
        description="Base URL of the xAPI learning record store (ending in /xAPI/ or as the "
        "LRS names it); unset (the default): no statement is written or sent.",
    )
    xapi_username: str = Field(default="", max_length=256, description="LRS basic-auth user.")
    xapi_password: str = Field(default="", max_length=256, description="LRS basic-auth password.")
    xapi_site_url: str | None = Field(
        default=None,
        max_length=512,
        description="This site's public URL, the home page of learners' xAPI accounts and the "
        "base of activity ids; unset: http://<host>:<port>/.",
    )
    xapi_timeout_s: float = Field(
        default=10.0,
        ge=0.5,
        le=120.0,
        description="Seconds the xAPI sender waits for the LRS to answer one statement.",
    )
    xapi_retry_backoff_s: float = Field(
        default=2.0,
        ge=0.05,
        le=600.0,
        description="Delay before a statement's first resend after a failure; each further "
        "resend waits twice as long (at most 10 minutes).",
    )

    media_store: Literal["folder", "s3"] = Field(
        default="folder",
        description="Where videos are kept: a folder (embedded) or an S3-compatible bucket "
        "(scale-out: every server process serves every video).",
    )
    media_dir: Path | None = Field(
        default=None,
        description="The folder store's directory; unset: a folder named after the SQLite "
        "database beside it (<name>-media), or ./forceskill-media on PostgreSQL.",
    )
    media_s3_bucket: str = Field(default="", max_length=63)
    media_s3_endpoint_url: str | None = Field(
        default=None,
        max_length=512,
        description="The S3 endpoint (MinIO, Ceph, a cloud); unset: boto3's default for the "
        "region. Credentials come from boto3's usual chain (AWS_ACCESS_KEY_ID, ...).",
    )
    media_s3_region: str = Field(default="us-east-1", max_length=32)
    media_s3_prefix: str = Field(
        default="forceskill/",
        pattern=r"^([A-Za-z0-9][A-Za-z0-9_.-]{0,39}/)?$",
        description="Key prefix of every object this site stores in the bucket.",
    )
    media_max_file_bytes: int = Field(
        default=2_000_000_000,
        gt=0,
        description="Largest video one upload may declare (Upload-Length); larger is 413.",
    )
    media_quota_bytes: int = Field(
        default=50_000_000_000,
        gt=0,
        description="Bytes of video (stored and being uploaded) the whole site may hold; an "
        "upload that would pass it is 413.",
    )
    media_upload_expiry_s: float = Field(
        default=86_400.0,
        ge=10.0,
        le=30 * 86_400.0,
        description="Seconds an unfinished upload is kept after its last PATCH (Upload-Expires); "
        "then it is removed.",
    )
    video_retention_days: int | None = Field(
        default=None,
        ge=1,
        le=36_500,
        description="Days a video is kept after its trial was created, until an admin stores "
        "the site's retention policy (docs/governance.md), which then rules; unset: kept until "
        "its consent is withdrawn or its trial deleted.",
    )

    def trusted_proxy_list(self) -> list[str]:
        """The entries of ``trusted_proxies``."""
        return [p.strip() for p in self.trusted_proxies.split(",") if p.strip()]

    def serial_port_patterns(self) -> list[str]:
        """The entries of ``serial_ports``."""
        return [p.strip() for p in self.serial_ports.split(",") if p.strip()]

    def media_folder(self) -> Path:
        """The folder store's directory (``media_dir``, else beside the SQLite database)."""
        if self.media_dir is not None:
            return self.media_dir
        prefix = "sqlite:///"
        if self.database_url.startswith(prefix) and ":memory:" not in self.database_url:
            database = Path(self.database_url.removeprefix(prefix).split("?", 1)[0])
            return database.with_name(database.stem + "-media")
        return Path("forceskill-media")

    @model_validator(mode="after")
    def _s3_needs_a_bucket(self) -> Settings:
        if self.media_store == "s3" and not self.media_s3_bucket:
            raise ValueError("FORCESKILL_MEDIA_STORE=s3 needs FORCESKILL_MEDIA_S3_BUCKET")
        return self

    @field_validator("broker_url")
    @classmethod
    def _redis_url_only(cls, value: str | None) -> str | None:
        """An empty value means embedded; anything else must be a redis:// or rediss:// URL."""
        if value is None or not value.strip():
            return None
        parsed = urlsplit(value.strip())
        if parsed.scheme not in ("redis", "rediss") or not parsed.hostname:
            raise ValueError("FORCESKILL_BROKER_URL must be a redis:// or rediss:// URL")
        return value.strip()

    @field_validator("xapi_endpoint", "xapi_site_url")
    @classmethod
    def _http_url(cls, value: str | None) -> str | None:
        """Empty means unset; else an http(s) URL, kept with one trailing slash."""
        if value is None or not value.strip():
            return None
        parsed = urlsplit(value.strip())
        if parsed.scheme not in ("http", "https") or not parsed.hostname:
            raise ValueError("the xAPI endpoint and site URL must be http:// or https:// URLs")
        return value.strip().rstrip("/") + "/"

    @model_validator(mode="after")
    def _require_secret_in_production(self) -> Settings:
        if self.mode == "production" and self.secret_key in ("", INSECURE_DEFAULT_KEY):
            raise ValueError(
                "FORCESKILL_SECRET_KEY must be set to a long random value in production mode"
            )
        return self

    @model_validator(mode="after")
    def _secure_cookies_in_production(self) -> Settings:
        """Production sends the session cookie only over HTTPS unless explicitly told not to."""
        if self.mode != "production":
            return self
        if "cookie_secure" not in self.model_fields_set:
            self.cookie_secure = True
        elif not self.cookie_secure:
            log.warning(
                "FORCESKILL_COOKIE_SECURE is false in production mode: the session cookie "
                "is also sent over plain HTTP"
            )
        return self

    def resolved_secret_key(self) -> str:
        """The secret key; in local mode generated once and kept in `secret_key_file`."""
        if self.secret_key:
            return self.secret_key
        path = self.secret_key_file
        if path.exists():
            return path.read_text(encoding="utf-8").strip()
        key = secrets.token_urlsafe(48)
        path.write_text(key, encoding="utf-8")
        path.chmod(0o600)
        return key


@lru_cache
def get_settings() -> Settings:
    """Process-wide settings, read from the environment on first use."""
    return Settings()
