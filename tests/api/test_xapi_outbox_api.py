"""GET /api/v1/xapi/outbox: the outbox's counts for admins only."""

from __future__ import annotations

from forceskill.services.xapi import config as xapi_config
from forceskill.services.xapi.config import XapiConfig


def test_admins_see_the_outbox_others_are_refused(as_admin, as_instructor, world):
    off = as_admin.get("/api/v1/xapi/outbox")
    assert off.status_code == 200, off.text
    assert off.json() == {
        "enabled": False,
        "counts": {"pending": 0, "sent": 0, "rejected": 0},
        "oldest_pending_at": None,
        "oldest_pending_error": None,
    }
    xapi_config.install(XapiConfig("http://127.0.0.1:9/xAPI/", "u", "p", "http://s/", 1.0, 1.0))
    try:
        rating = {"expert_id": world.expert.id, "trial_id": world.trial.id, "score": 1}
        rated = as_admin.post("/api/v1/ratings", json=rating)
        assert rated.status_code == 201, rated.text
        body = as_admin.get("/api/v1/xapi/outbox").json()
    finally:
        xapi_config.install(None)
    assert body["enabled"] is True and body["counts"]["pending"] == 1
    assert body["oldest_pending_at"] is not None
    refused = as_instructor.get("/api/v1/xapi/outbox")
    assert refused.status_code == 403
    assert refused.json()["error"]["code"]
