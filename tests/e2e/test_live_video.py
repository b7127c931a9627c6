"""Video beside the force in a real browser (issue 25 acceptance): a consenting trainee records a
trial with the emulated scalpel and chromium's fake camera (a clip this test makes); the upload
is cut off for a few seconds mid-trial and still ends as one whole video; the report plays it,
its cursor follows the video, and clicking an incision's start seeks to within one frame of the
time the stored sync gives."""

from __future__ import annotations

import io

import av
import pytest
from playwright.sync_api import TimeoutError as PlaywrightTimeout
from tests.e2e.conftest import screenshot
from tests.e2e.live_support import api, stop_live_sessions
from tests.e2e.test_shell import login

pytestmark = pytest.mark.e2e

TRAINEE = "trainee@forceskill.local"
CAMERA = "window.forceskillCamera"
CLICK_ATTEMPTS = 5
CAMERA_FPS = 25  # the fake camera's clip; a loaded machine records fewer, never more


def _consent(page, video: bool) -> int:  # type: ignore[no-untyped-def]
    subject = page.request.get(
        page.url.split("/", 3)[:3][-1] and f"{_origin(page)}/api/v1/auth/status"
    )
    subject_id = subject.json()["user"]["subject_id"]
    response = api(
        page, "PUT", f"/subjects/{subject_id}/consent", {"video": video, "research": False}
    )
    assert response.ok, response.text()
    return subject_id


def _origin(page) -> str:  # type: ignore[no-untyped-def]
    return page.evaluate("() => location.origin")


def _click_event(page, index: int) -> None:  # type: ignore[no-untyped-def]
    """Click the timeline's event marker `index` where plotly drew it."""
    x, y = page.evaluate(
        """(index) => {
          const plot = document.getElementById('fig-timeline');
          plot.scrollIntoView({ block: 'center' });
          const trace = plot.data[plot.data.length - 1];
          const xa = plot._fullLayout.xaxis, ya = plot._fullLayout.yaxis;
          const box = plot.getBoundingClientRect();
          return [box.left + xa._offset + xa.l2p(trace.x[index]),
                  box.top + ya._offset + ya.l2p(trace.y[index])];
        }""",
        index,
    )
    page.mouse.move(x, y)
    page.mouse.click(x, y)


def _frame_times(page, video: dict) -> list[float]:  # type: ignore[no-untyped-def]
    """The stored video's frame presentation times (s), read from its bytes with PyAV."""
    data = page.request.get(_origin(page) + video["url"]).body()
    with av.open(io.BytesIO(data)) as container:
        stream = container.streams.video[0]
        return sorted(
            float(f.pts * f.time_base) for f in container.decode(stream) if f.pts is not None
        )


def _watch_seeks(page) -> None:  # type: ignore[no-untyped-def]
    """Count the video's seeks and keep every frame it presents, from before the click: a frame
    callback asked for after `seeked` can miss the seek's frame (it may be shown first)."""
    page.evaluate(
        """() => { const v = document.getElementById('trial-video');
                   if (!window.seekState) {
                     v.addEventListener('seeking', () => { window.seekState.seeking += 1; });
                     v.addEventListener('seeked', () => { window.seekState.seeked += 1; });
                     const watch = (now, m) => { window.seekState.shown.push(m.mediaTime);
                                                  v.requestVideoFrameCallback(watch); };
                     v.requestVideoFrameCallback(watch);
                   }
                   window.seekState = { seeking: 0, seeked: 0, shown: [] }; }"""
    )


def _click_lands_within_a_frame(  # type: ignore[no-untyped-def]
    page, target: float, index: int, video: dict, frames: list[float]
) -> None:
    """Click event `index`: the video seeks to `target` (s) and shows one of the two frames
    around it (the recording's own frames: a loaded machine records them further apart)."""
    assert 0 <= target <= video["duration_s"]
    _watch_seeks(page)
    for _ in range(CLICK_ATTEMPTS):  # the report's other figures may still move the plot
        _click_event(page, index)
        try:
            page.wait_for_function("() => window.seekState.seeking > 0", timeout=10_000)
            break
        except PlaywrightTimeout:
            continue
    else:
        raise AssertionError(f"no click on event {index} seeked the video")
    before = max((t for t in frames if t <= target + 1e-3), default=frames[0])
    after = min((t for t in frames if t >= target - 1e-3), default=frames[-1])
    try:  # the seek ends, and the last frame shown is one of the two around the target
        page.wait_for_function(
            """([before, after]) => { const s = window.seekState;
                 const last = s.shown[s.shown.length - 1];
                 return s.seeked > 0 && last !== undefined
                   && Math.min(Math.abs(last - before), Math.abs(last - after)) <= 2e-3; }""",
            arg=[before, after],
            timeout=60_000,
        )
    except PlaywrightTimeout:
        state = page.evaluate("() => window.seekState")
        raise AssertionError((state, target, before, after)) from None
    assert page.evaluate("() => document.getElementById('trial-video').currentTime") == (
        pytest.approx(target, abs=1e-3)
    )


@pytest.mark.timeout(900)
def test_a_consenting_trainee_records_video_with_the_trial_and_reviews_it(camera_page, demo_server):
    page = camera_page
    page.expected_errors = ["net::ERR_FAILED"]  # the uploads cut off on purpose below
    login(page, demo_server, TRAINEE)
    _consent(page, False)
    page.goto(demo_server.url + "/live")
    page.wait_for_selector("#camera-note:has-text('not consented')")
    assert page.locator("#camera-toggle").is_disabled()  # no consent: the camera cannot start
    _consent(page, True)
    page.reload()
    page.wait_for_selector("#camera-toggle:enabled")
    page.click("#camera-toggle")
    page.wait_for_function("() => document.getElementById('camera-preview').readyState >= 2")
    page.wait_for_selector("#port option[value='emulator']", state="attached")
    page.select_option("#port", "emulator")
    page.get_by_role("button", name="Start trial").click()
    page.wait_for_function("() => window.forceskillLive.trial !== null", timeout=60_000)
    trial_id = page.evaluate("() => window.forceskillLive.trial.id")
    try:
        page.wait_for_function(
            f"() => {CAMERA}.upload && {CAMERA}.upload.offset > 0", timeout=60_000
        )
        page.route("**/api/v1/uploads**", lambda route: route.abort())  # the network drops
        page.wait_for_function(f"() => {CAMERA}.upload.retries >= 3", timeout=60_000)
        held = page.evaluate(f"() => {CAMERA}.upload.bytesPending()")
        assert held > 0  # what was recorded meanwhile waits in the page
        page.unroute("**/api/v1/uploads**")  # and comes back
        page.wait_for_selector(".incision[data-index='3']", timeout=180_000)
        screenshot(page, "live-video")
        page.wait_for_url("**/trial?id=*", timeout=300_000)
    finally:
        stop_live_sessions(page, trial_id)

    page.wait_for_selector("#video-card", state="visible", timeout=60_000)
    trial = api(page, "GET", f"/trials/{trial_id}").json()
    video = trial["video"]
    assert video["content_type"] == "video/webm" and video["sync_error_s"] is not None
    assert 0 < video["frame_count"] / video["duration_s"] <= CAMERA_FPS + 1
    frames = _frame_times(page, video)
    assert len(frames) == video["frame_count"]
    page.wait_for_function("() => document.getElementById('fig-timeline').data")
    page.evaluate("() => document.getElementById('trial-video').play()")
    page.wait_for_function("() => document.getElementById('trial-video').currentTime > 1.0")
    page.evaluate("() => document.getElementById('trial-video').pause()")
    cursor = page.evaluate(
        "() => [Number(document.getElementById('fig-timeline').dataset.cursor),"
        " document.getElementById('trial-video').currentTime]"
    )
    page.wait_for_function(
        "(offset) => Math.abs(Number(document.getElementById('fig-timeline').dataset.cursor)"
        " - (document.getElementById('trial-video').currentTime - offset)) < 1e-6",
        arg=video["offset_s"],
    )
    assert cursor[0] == pytest.approx(cursor[1] - video["offset_s"], abs=0.5)

    events = api(page, "GET", f"/media/trials/{trial_id}/timeline").json()["events"]
    # one whole video: every incision, from the first start to the last end, is in it
    assert events[0]["t_s"] + video["offset_s"] >= 0
    assert events[-1]["t_s"] + video["offset_s"] <= video["duration_s"]
    first = next(i for i, e in enumerate(events) if e["kind"] == "start" and e["incision"] == 1)
    _click_lands_within_a_frame(
        page, events[first]["t_s"] + video["offset_s"], first, video, frames
    )

    # once the trial is analysed its regime switches are events too: one seeks the video there
    page.wait_for_function(
        f"""async () => (await (await fetch('/api/v1/trials/{trial_id}')).json()).status
             === 'fitted'""",
        timeout=180_000,
        polling=1000,
    )
    page.reload()
    page.wait_for_function("() => document.getElementById('fig-timeline').data")
    # the click handler snaps a click on the force line near a marker to the marker's event by
    # the drawn x range: plotly fills it in (a click on a switch landed a sample early without)
    assert page.evaluate("() => document.getElementById('fig-timeline').layout.xaxis.range.length")
    assert page.locator("#video-unfitted-note").is_hidden()
    timeline = api(page, "GET", f"/media/trials/{trial_id}/timeline").json()
    assert timeline["fitted"] is True
    events = timeline["events"]
    apart = [  # a switch no other event crowds (so the click lands on it)
        i
        for i, e in enumerate(events)
        if e["kind"] == "switch"
        and all(abs(o["t_s"] - e["t_s"]) > 0.3 for j, o in enumerate(events) if j != i)
    ]
    assert apart, [e["kind"] for e in events]
    switch = apart[len(apart) // 2]
    _click_lands_within_a_frame(
        page, events[switch]["t_s"] + video["offset_s"], switch, video, frames
    )
    screenshot(page, "trial-video")


@pytest.mark.timeout(300)
def test_a_reload_mid_recording_still_stores_what_was_recorded(camera_page, demo_server):
    page = camera_page
    page.expected_errors = ["net::ERR_FAILED"]  # the uploads cut off on purpose below
    login(page, demo_server, TRAINEE)
    _consent(page, True)
    page.goto(demo_server.url + "/live")
    page.wait_for_selector("#camera-toggle:enabled")
    page.click("#camera-toggle")
    page.wait_for_function("() => document.getElementById('camera-preview').readyState >= 2")
    page.wait_for_selector("#port option[value='emulator']", state="attached")
    page.select_option("#port", "emulator")
    page.get_by_role("button", name="Start trial").click()
    page.wait_for_function("() => window.forceskillLive.trial !== null", timeout=60_000)
    trial_id = page.evaluate("() => window.forceskillLive.trial.id")
    try:
        sending = f"() => {CAMERA}.upload && {CAMERA}.upload.offset > 0"
        page.wait_for_function(sending, timeout=60_000)
        page.route("**/api/v1/uploads**", lambda route: route.abort())
        # a few seconds recorded and kept in the page (IndexedDB), none of it counted
        page.wait_for_function(f"() => {CAMERA}.upload.bytesPending() > 0", timeout=60_000)
        page.wait_for_function(f"() => {CAMERA}.upload.retries >= 3", timeout=60_000)
        page.unroute("**/api/v1/uploads**")
        page.reload()
        page.wait_for_function("() => window.forceskillResumed === 1", timeout=120_000)
        video = api(page, "GET", f"/trials/{trial_id}").json()["video"]
        assert video is not None and video["frame_count"] > 0
        assert video["duration_s"] > 1.0
        left = page.evaluate(
            """() => new Promise((done) => {
                 const open = indexedDB.open('forceskill-uploads');
                 open.onsuccess = () => {
                   const req = open.result.transaction('uploads').objectStore('uploads').count();
                   req.onsuccess = () => done(req.result);
                 };
               })"""
        )
        assert left == 0  # nothing left to resume
    finally:
        stop_live_sessions(page, trial_id)
