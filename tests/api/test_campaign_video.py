"""A campaign item's video (issue 26 with issue 25's videos) on SQLite and PostgreSQL: its rater
gets it at a campaign-scoped URL with byte ranges; an item without video says so; nobody else
reaches it."""

from __future__ import annotations

from pathlib import Path

import pytest
from sqlalchemy import select
from tests import factories
from tests import tus_client as tus
from tests.conftest import login_client
from tests.media_clips import make_webm

from forceskill.settings import Settings
from forceskill.storage.models import UserRole
from forceskill.storage.models_campaigns import CampaignItem

BASE = "/api/v1/campaigns"
CONSENT = "/api/v1/subjects/{}/consent"


@pytest.fixture
def settings(database_url: str, tmp_path: Path) -> Settings:
    return Settings(
        database_url=database_url,
        secret_key="test-secret-key-" + "x" * 32,
        media_dir=tmp_path / "media",
    )


@pytest.fixture(scope="module")
def clip(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    return make_webm(tmp_path_factory.mktemp("clips") / "clip.webm", seconds=1.0).read_bytes()


def test_a_rater_gets_the_items_video_at_a_campaign_url_and_nobody_else(
    app, as_trainee, as_instructor, world, session, clip
):
    consent = as_trainee.put(
        CONSENT.format(world.subject.id), json={"video": True, "research": False}
    )
    assert consent.status_code == 200
    sent = tus.upload(as_trainee, clip, trial_id=world.trial.id, filetype="video/webm")
    assert sent.status_code == 204, sent.text
    plain = factories.trial(session, world.subject, 2)  # a trial without video
    raters = [factories.user(session, f"rater{i}@test.local", UserRole.RATER) for i in (1, 2)]
    session.commit()
    created = as_instructor.post(
        BASE,
        json={
            "name": "Video review",
            "form": "osats",
            "trial_ids": [world.trial.id, plain.id],
            "rater_ids": [raters[0].id],
            "ratings_per_trial": 1,
            "seed": 7,
        },
    )
    assert created.status_code == 201, created.text
    campaign = created.json()["id"]
    items = {
        i.trial_id: i.id
        for i in session.scalars(select(CampaignItem).where(CampaignItem.campaign_id == campaign))
    }
    rater = login_client(app, raters[0].email)
    with_video = rater.get(f"{BASE}/{campaign}/items/{items[world.trial.id]}").json()
    url = with_video["video_url"]
    assert url == f"{BASE}/{campaign}/items/{items[world.trial.id]}/video"
    assert rater.get(f"{BASE}/{campaign}/items/{items[plain.id]}").json()["video_url"] is None

    whole = rater.get(url)
    assert whole.status_code == 200 and whole.headers["content-type"].startswith("video/")
    stored = as_trainee.get(f"/api/v1/media/trials/{world.trial.id}/video").content
    assert whole.content == stored and whole.headers["cache-control"].startswith("private")
    part = rater.get(url, headers={"Range": "bytes=0-9"})
    assert part.status_code == 206 and part.content == stored[:10]
    assert part.headers["content-range"] == f"bytes 0-9/{len(stored)}"
    past = rater.get(url, headers={"Range": f"bytes={len(stored)}-"})
    assert past.status_code == 416 and past.json()["error"]["code"] == "range_not_satisfiable"
    assert rater.get(f"{BASE}/{campaign}/items/{items[plain.id]}/video").status_code == 404

    outsider = login_client(app, raters[1].email)  # a rater of no campaign of these
    assert outsider.get(url).status_code == 404
    assert as_trainee.get(url).status_code == 403
