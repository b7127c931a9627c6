"""A real S3-compatible server for the tests: moto's standalone server in a subprocess on a free
port, waited for until it answers, ended at teardown (nothing patched in process)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass

import httpx
import pytest

CREDENTIALS = {
    "AWS_ACCESS_KEY_ID": "forceskill-test",
    "AWS_SECRET_ACCESS_KEY": "forceskill-test-secret",
    "AWS_DEFAULT_REGION": "us-east-1",
}
START_WITHIN_S = 60.0


@dataclass(frozen=True)
class S3Server:
    endpoint_url: str

    def new_bucket(self) -> str:
        """A fresh bucket (one per test, so tests share nothing)."""
        import boto3

        name = f"forceskill-{uuid.uuid4().hex[:12]}"
        client = boto3.client("s3", endpoint_url=self.endpoint_url, region_name="us-east-1")
        client.create_bucket(Bucket=name)
        return name


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


@pytest.fixture(scope="session")
def s3_server() -> Iterator[S3Server]:
    """moto's S3 server, started once per test session (worker)."""
    saved = {name: os.environ.get(name) for name in CREDENTIALS}
    os.environ.update(CREDENTIALS)  # boto3's usual chain, as a site's would be
    port = _free_port()
    process = subprocess.Popen(
        [sys.executable, "-m", "moto.server", "-H", "127.0.0.1", "-p", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    endpoint = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + START_WITHIN_S
    try:
        while True:
            if process.poll() is not None:
                raise RuntimeError("moto.server exited at start")
            try:
                httpx.get(endpoint + "/", timeout=1.0)
                break
            except httpx.TransportError:
                if time.monotonic() > deadline:
                    raise RuntimeError("moto.server did not answer") from None
                time.sleep(0.1)  # polling a subprocess's start-up, not synchronising a test
        yield S3Server(endpoint)
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
        process.terminate()
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
