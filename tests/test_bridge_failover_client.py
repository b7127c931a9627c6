"""`forceskill bridge --server URL1,URL2`: the server list is bounded and checked, and the
back-off between servers waits only after a whole round failed (the fail-over itself, with real
servers, is tests/scaleout/test_bridge_failover.py)."""

from __future__ import annotations

import pytest

from forceskill.bridge import (
    MAX_SERVERS,
    BridgeClient,
    BridgeOptionsError,
    failover_delay,
    recording_trial,
    server_list,
)
from forceskill.cli import main


def test_a_server_list_names_one_to_eight_distinct_servers() -> None:
    assert server_list("http://a:8000, http://b:8000/") == ["http://a:8000", "http://b:8000/"]
    assert server_list(["https://a"]) == ["https://a"]
    eight = ",".join(f"http://h{k}:8000" for k in range(MAX_SERVERS))
    assert len(server_list(eight)) == MAX_SERVERS
    for bad, message in (
        ("", "one or more"),
        ("http://a:8000,", "one or more"),
        (eight + ",http://h9:8000", "at most 8"),
        ("http://a:8000,http://a:8000/", "twice"),
        ("http://a:8000,b:8000", "--server must look like"),
        ("ftp://a", "--server must look like"),
    ):
        with pytest.raises(BridgeOptionsError, match=message):
            server_list(bad)


def test_the_client_streams_to_the_first_server_and_knows_the_others() -> None:
    client = BridgeClient(
        port="loop://", server="http://a:8000,https://b", token="fsk_x", trial_id=1
    )
    assert client.urls == ["ws://a:8000/api/v1/ingest/bridge", "wss://b/api/v1/ingest/bridge"]
    assert client.url == client.urls[0]
    with pytest.raises(BridgeOptionsError, match="at most 8"):
        BridgeClient(port="loop://", server=",".join(["http://a"] * 9), token="t", trial_id=1)


def test_the_back_off_waits_only_after_every_server_failed_once_in_a_row() -> None:
    two = [failover_delay(failures, 2) for failures in range(1, 9)]
    assert two == [0.0, 0.1, 0.0, 0.2, 0.0, 0.4, 0.0, 0.8]
    one = [failover_delay(failures, 1) for failures in range(1, 9)]
    assert one == [0.1, 0.2, 0.4, 0.8, 1.6, 3.2, 5.0, 5.0]  # one server: the old back-off


def test_without_a_trial_the_first_server_that_answers_is_asked_and_all_failures_named() -> None:
    with pytest.raises(BridgeOptionsError) as refused:
        recording_trial("http://127.0.0.1:9,http://127.0.0.1:1", "fsk_x", timeout=2.0)
    assert "127.0.0.1:9" in str(refused.value) and "127.0.0.1:1" in str(refused.value)


def test_the_command_refuses_a_bad_server_list_before_opening_anything(capsys) -> None:
    code = main(
        ["bridge", "--port", "/dev/null", "--server", "http://a,http://a", "--token", "t",
         "--trial", "1"]
    )  # fmt: skip
    assert code == 1
    assert "the same server twice" in capsys.readouterr().err
