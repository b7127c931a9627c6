# ruff: noqa: E501 - the case table reads best one case per line
"""Finding 14 (issue 10): malformed profile and demonstration uploads get a 422 with the error
body, never a 500, and change nothing; a UTF-8 BOM is accepted and unknown CSV columns named."""

from __future__ import annotations

import math

import pytest
from tests.api.test_bad_input import assert_error, snapshot

DEMOS = "/api/v1/robot/demonstrations"
TARGETS = ["profiles", "demonstrations"]
VALID_CSV = {
    "profiles": "incision,sample,force\n" + "".join(f"1,{k},{0.1 * k}\n" for k in range(40)),
    "demonstrations": "t,x,y,z,qx,qy,qz,qw\n"
    + "".join(
        f"{k / 49},{k / 49},{(k / 49) ** 2},0,0,0,{math.sin(0.1)},{math.cos(0.1)}\n"
        for k in range(50)
    ),
}
HEADER = {"profiles": b"incision,sample,force\n", "demonstrations": b"t,x,y,z,qx,qy,qz,qw\n"}
ROW = {"profiles": b"1,0,", "demonstrations": b"0,0,0,0,0,0,0,"}


def _send(client, world, target: str, body: bytes, media: str):  # type: ignore[no-untyped-def]
    if target == "profiles":
        url = f"/api/v1/trials/{world.trial.id}/incisions"
        return client.put(url, content=body, headers={"Content-Type": media})
    return client.post(DEMOS, content=body, headers={"Content-Type": media})


def _csv(target: str, last_cell: bytes) -> bytes:
    """The target's CSV header and one row whose last cell is `last_cell`."""
    return HEADER[target] + ROW[target] + last_cell + b"\n"


# (name, body for a target, media type, a fragment the message must contain)
MALFORMED = [
    ("non-UTF-8 JSON", lambda t: b'{"name": "demo\xff\xfe"}', "application/json", "UTF-8"),
    ("UTF-16 JSON", lambda t: '{"name": "demo"}'.encode("utf-16"), "application/json", "UTF-8"),
    ("deeply nested array", lambda t: b"[" * 100_000 + b"]" * 100_000, "application/json", "nested"),
    ("deeply nested object", lambda t: b'{"a":' * 50_000 + b"1" + b"}" * 50_000, "application/json", "nested"),
    ("non-UTF-8 CSV", lambda t: _csv(t, b"\xff"), "text/csv", "UTF-8"),
    ("a CSV field over 128 KiB", lambda t: _csv(t, b"9" * 200_000), "text/csv", "field"),
    ("a quoted CSV field over 128 KiB", lambda t: _csv(t, b'"' + b"x" * 200_000 + b'"'), "text/csv", "field"),
    ("a NUL byte in the CSV", lambda t: _csv(t, b"1\x00"), "text/csv", None),
]  # fmt: skip


@pytest.mark.parametrize("target", TARGETS)
@pytest.mark.parametrize(
    ("name", "body", "media", "fragment"), MALFORMED, ids=[c[0] for c in MALFORMED]
)
def test_finding_14_malformed_upload_is_422_not_500(
    as_admin, world, session, target, name, body, media, fragment
):
    before = snapshot(session)
    error = assert_error(_send(as_admin, world, target, body(target), media), 422)
    if fragment:
        assert fragment in error["message"], error
    assert snapshot(session) == before


@pytest.mark.parametrize("target", TARGETS)
def test_finding_14_csv_with_utf8_bom_is_accepted(as_admin, world, target):
    body = b"\xef\xbb\xbf" + VALID_CSV[target].encode()
    response = _send(as_admin, world, target, body, "text/csv")
    assert response.status_code in (200, 201), response.text


@pytest.mark.parametrize("target", TARGETS)
def test_finding_14_unknown_csv_columns_are_refused_by_name(as_admin, world, session, target):
    header, *rows = VALID_CSV[target].splitlines()
    widened = "\n".join([header + ",colour,Force", *(r + ",red,1" for r in rows)]) + "\n"
    before = snapshot(session)
    error = assert_error(_send(as_admin, world, target, widened.encode(), "text/csv"), 422)
    assert "colour" in error["message"] and "Force" in error["message"], error
    assert snapshot(session) == before
