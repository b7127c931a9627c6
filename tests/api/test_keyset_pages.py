"""Every paged list pages by keyset too (issue 13 item 5): following ``next_after`` gives each row
once, in the list's order, even while rows are added; numbered pages agree; a forged cursor is
a 422 that changes nothing."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

PAGE = 3


def _subject(client: TestClient, world: Any, i: int) -> None:
    body = {"code": f"K{i:03d}", "cohort_id": world.cohort.id}
    assert client.post("/api/v1/subjects", json=body).status_code == 201


def _study(client: TestClient, world: Any, i: int) -> None:
    body = {"name": f"s{i}", "mode": "robot", "objective": "feature", "target": "smoothness"}
    assert client.post("/api/v1/robot/studies", json=body).status_code == 201


def _demonstration(client: TestClient, world: Any, i: int) -> None:
    t = np.linspace(0.0, 1.0, 20)
    body = {
        "name": f"d{i}",
        "t": t.tolist(),
        "positions": np.column_stack([t, t**2, np.zeros_like(t)]).tolist(),
        "quaternions": np.tile([0.0, 0.0, math.sin(0.1), math.cos(0.1)], (20, 1)).tolist(),
    }
    assert client.post("/api/v1/robot/demonstrations", json=body).status_code == 201


def _audited(client: TestClient, world: Any, i: int) -> None:
    _subject(client, world, 500 + i)  # each creation writes one audit row


def _by_code(item: dict[str, Any]) -> tuple[str, int]:
    return (item["code"], item["id"])


def _newest_first(item: dict[str, Any]) -> int:
    return -item["id"]


LISTS: dict[str, tuple[str, Callable[..., None], Callable[[dict[str, Any]], Any]]] = {
    "subjects": ("/api/v1/subjects", _subject, _by_code),
    "studies": ("/api/v1/robot/studies", _study, _newest_first),
    "demonstrations": ("/api/v1/robot/demonstrations", _demonstration, _newest_first),
    "audit": ("/api/v1/audit", _audited, _newest_first),
}


def _walk(client: TestClient, url: str, during: Callable[[], None]) -> list[dict[str, Any]]:
    """All rows by following next_after; `during` adds a row after the first page."""
    page = client.get(f"{url}?page_size={PAGE}").json()
    seen = list(page["items"])
    during()
    while page["next_after"] is not None:
        page = client.get(f"{url}?page_size={PAGE}&after={page['next_after']}").json()
        seen += page["items"]
    return seen


@pytest.mark.parametrize("name", sorted(LISTS))
def test_each_list_pages_by_keyset_each_row_once_in_order(
    name: str, as_admin: TestClient, world: Any
) -> None:
    url, add, order = LISTS[name]
    for i in range(8):
        add(as_admin, world, i)
    before = as_admin.get(f"{url}?page_size=500").json()
    assert before["total"] >= 8 and before["next_after"] is None  # one page holds them all

    seen = _walk(as_admin, url, lambda: add(as_admin, world, 99))
    ids = [item["id"] for item in seen]
    assert len(ids) == len(set(ids)), "a row came twice"
    assert seen == sorted(seen, key=order)
    assert {item["id"] for item in before["items"]} <= set(ids), "a row vanished"

    numbered = as_admin.get(f"{url}?page_size={PAGE}&page=2").json()["items"]
    first = as_admin.get(f"{url}?page_size={PAGE}").json()
    keyset = as_admin.get(f"{url}?page_size={PAGE}&after={first['next_after']}").json()["items"]
    assert [i["id"] for i in numbered] == [i["id"] for i in keyset]


@pytest.mark.parametrize("name", sorted(LISTS))
@pytest.mark.parametrize(
    "cursor", ["not-a-cursor", "WyJ4Il0", "x" * 201], ids=["garbage", "wrong-type", "too-long"]
)
def test_a_forged_cursor_is_refused(name: str, cursor: str, as_admin: TestClient) -> None:
    url = LISTS[name][0]
    total = as_admin.get(url).json()["total"]
    refused = as_admin.get(f"{url}?after={cursor}")
    assert refused.status_code == 422, refused.text
    assert refused.json()["error"]["code"] in {"invalid_input", "validation_error"}
    assert as_admin.get(url).json()["total"] == total
