"""Finding 1 (issue 10), acceptance: script-bearing values in every free-text field a trainee, an
instructor or an import can set, then every page opened as admin in real chromium. No dialog,
no console error (the CSP reports a blocked script as one), no injected element.

Runs on its own demo server so the hostile data never reaches the other browser tests.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from itertools import cycle

import httpx
import pytest
from tests.e2e.conftest import DemoServer, demo_env, screenshot, serving_own_demo

pytestmark = pytest.mark.e2e

ADMIN = "admin@forceskill.local"
INSTRUCTOR = "instructor@forceskill.local"
TRAINEE = "trainee@forceskill.local"

# Each breaks out of a different context: an attribute value, element content, an <option>,
# a template literal, a URL. Every one would run code (alert / a global) if parsed as HTML.
PAYLOADS = (
    'x" autofocus onfocus="window.__pwned=1;alert(1)" y="',
    "<img src=x onerror=window.__pwned=2;alert(2)>",
    "</option></select><svg onload=alert(3)>",
    "`${alert(4)}` ${window.__pwned=4}",
    "javascript:alert(5)",
    "'><img src=x onerror=alert(6) a='",
    '"><a href="javascript:alert(7)" onmouseover="alert(7)">x</a>',
    '"><svg/onload=alert(10)>',  # short ones fit the 32-character expert codes
    '" autofocus onfocus=alert(11) x="',
)
INJECTED = """() => [...document.querySelectorAll(
  '[onfocus],[onerror],[onload],[onmouseover],[onclick],img[src="x"],svg[onload],'
  + 'a[href^="javascript:" i],script:not([src])')].map((e) => e.outerHTML.slice(0, 160))"""
# The imported cohort is on the page (its first trial's label ends in "#T0") and settled.
COHORT_SHOWN = """() => {
  const status = document.querySelector('#report-status');
  const settled = status.hidden || status.classList.contains('error');
  return settled && document.querySelector('#report-body').textContent.includes('#T0');
}"""


def hostile(tag: str, limit: int, payloads: Iterator[str]) -> str:
    """The next whole payload that fits the field's length limit, with a tag making it unique."""
    return next(f"{p}{tag}" for p in payloads if len(p) + len(tag) <= limit)


@dataclass
class Planted:
    """Ids of what the test created, to open on the pages."""

    cohort_id: int = 0
    trial_ids: list[int] = field(default_factory=list)
    subject_ids: list[int] = field(default_factory=list)
    study_id: int = 0


def client(server: DemoServer, email: str) -> httpx.Client:
    http = httpx.Client(base_url=server.url + "/api/v1", timeout=300)
    response = http.post("/auth/login", json={"email": email, "password": server.passwords[email]})
    assert response.status_code == 200, response.text
    http.headers["X-CSRF-Token"] = response.json()["csrf_token"]
    return http


def created(response: httpx.Response) -> dict:  # type: ignore[type-arg]
    assert response.status_code in (200, 201), response.text
    return response.json()


def demonstration_csv() -> str:
    rows = ["t,x,y,z,qx,qy,qz,qw"]
    rows += [f"{i / 50:.3f},{0.1 * i / 50:.5f},0,0,0,0,0,1" for i in range(51)]
    return "\n".join(rows) + "\n"


def reference_document(instructor: httpx.Client, n_trials: int) -> dict:  # type: ignore[type-arg]
    reference = next(c for c in created(instructor.get("/cohorts")) if c["is_reference"])
    document = created(instructor.get(f"/cohorts/{reference['id']}/export"))
    document["trials"] = document["trials"][:n_trials]
    used = {t["subject"] for t in document["trials"]}
    document["subjects"] = [s for s in document["subjects"] if s["code"] in used]
    return document


def hostile_import(
    document: dict,  # type: ignore[type-arg]
    payloads: Iterator[str],
    hostile_codes: bool,
) -> dict:  # type: ignore[type-arg]
    """The reference trials renamed: cohort, subject and expert codes, names, labels, notes."""
    subjects = {
        s["code"]: hostile(f"#S{i}", 64, payloads) if hostile_codes else f"XSS-S{i}"
        for i, s in enumerate(document["subjects"])
    }
    experts = {
        e["code"]: hostile(f"#E{i}", 32, payloads) if hostile_codes else f"XSS-E{i}"
        for i, e in enumerate(document["experts"])
    }
    document["cohort"] = {
        "name": hostile("#cohort-import", 120, payloads),
        "description": hostile("#description", 5000, payloads),
        "is_reference": False,
    }
    for s in document["subjects"]:
        s["code"] = subjects[s["code"]]
    for i, e in enumerate(document["experts"]):
        e["code"] = experts[e["code"]]
        e["name"] = hostile(f"#expert{i}", 120, payloads)
    for i, t in enumerate(document["trials"]):
        t["label"] = hostile(f"#T{i}", 64, payloads)
        t["subject"] = subjects[t["subject"]]
        t["notes"] = hostile(f"#notes{i}", 10000, payloads)
        for r in t["ratings"]:
            r["expert"] = experts[r["expert"]]
            r["comment"] = hostile(f"#comment{i}", 10000, payloads)
    return document


def plant(server: DemoServer) -> Planted:
    """Every free-text field, through the API as the role that may set it."""
    payloads = cycle(PAYLOADS)
    planted = Planted()
    admin, instructor, trainee = (client(server, e) for e in (ADMIN, INSTRUCTOR, TRAINEE))

    # the trainee: a token, a trial (label, notes) with incisions
    created(
        trainee.post("/tokens", json={"name": hostile("#tk", 120, payloads), "scopes": ["read"]})
    )
    me = created(trainee.get("/auth/status"))["user"]
    document = reference_document(instructor, 6)
    trial = created(
        trainee.post(
            "/trials",
            json={
                "subject_id": me["subject_id"],
                "label": hostile("#trainee", 64, payloads),
                "notes": hostile("#notes", 10000, payloads),
            },
        )
    )
    incisions = document["trials"][0]["incisions"]
    upload = {
        "unit": "normalised",
        "sample_rate_hz": incisions[0]["sample_rate_hz"],
        "profiles": [i["force_normalised"] for i in incisions],
    }
    created(trainee.put(f"/trials/{trial['id']}/incisions", json=upload))
    planted.trial_ids.append(trial["id"])
    planted.subject_ids.append(me["subject_id"])

    # an import: cohort, subject and expert codes (if the API accepts them), names, comments
    response = instructor.post(
        "/import", json=hostile_import(reference_document(instructor, 6), payloads, True)
    )
    if response.status_code == 422:  # codes outside CODE_PATTERN are refused: the safe spelling
        response = instructor.post("/import", json=hostile_import(document, payloads, False))
    imported = created(response)["trials"]
    planted.trial_ids += [t["id"] for t in imported]
    planted.subject_ids.append(imported[0]["subject_id"])
    planted.cohort_id = created(instructor.get(f"/subjects/{imported[0]['subject_id']}"))[
        "cohort_id"
    ]

    # the instructor: a cohort, an instrument, an expert and a rating, a study, a demonstration
    cohort = {"name": hostile("#cohort", 120, payloads), "description": "javascript:alert(8)"}
    created(admin.post("/cohorts", json=cohort))
    created(
        instructor.post(
            "/instruments",
            json={
                "serial": "XSS-1",
                "name": hostile("#instrument", 120, payloads),
                "description": hostile("#description", 5000, payloads),
            },
        )
    )
    expert = created(
        instructor.post(
            "/experts", json={"code": "XSS-RATER", "name": hostile("#rater", 120, payloads)}
        )
    )
    rater = created(instructor.get("/auth/status"))["user"]["id"]
    own = next(e for e in created(admin.get("/experts")) if e["code"] == "DEMO")  # the demo's
    assert admin.delete(f"/experts/{own['id']}/link").status_code == 204
    created(admin.put(f"/experts/{expert['id']}/link", json={"user_id": rater}))
    created(
        instructor.post(
            "/ratings",
            json={
                "expert_id": expert["id"],
                "trial_id": imported[0]["id"],
                "score": 2,
                "comment": hostile("#rating", 10000, payloads),
            },
        )
    )
    study = {
        "name": hostile("#study", 120, payloads),
        "mode": "simulated",
        "objective": "feature",
        "target": "smoothness",
    }
    planted.study_id = created(instructor.post("/robot/studies", json=study))["id"]
    created(
        instructor.post(
            "/robot/demonstrations",
            params={"name": hostile("#demo", 120, payloads)},
            content=demonstration_csv(),
            headers={"Content-Type": "text/csv"},
        )
    )

    # the admin: a user whose display name and email carry script
    user = {
        "email": "<img/src=x/onerror=alert(9)>@x.test",
        "display_name": hostile("#user", 120, payloads),
        "role": "trainee",
        "password": "a long enough password 1",
    }
    response = admin.post("/users", json=user)
    if (
        response.status_code == 422
    ):  # the email pattern refuses it: the display name still carries it
        user["email"] = "xss@x.test"
        response = admin.post("/users", json=user)
    created(response)
    return planted


@pytest.fixture(scope="module")
def hostile_server(
    tmp_path_factory: pytest.TempPathFactory,
    demo_server: DemoServer,
) -> Iterator[tuple[DemoServer, Planted]]:
    with serving_own_demo(
        demo_server, tmp_path_factory.mktemp("hostile-demo"), demo_env()
    ) as server:
        yield server, plant(server)


def report_settled(page) -> None:  # type: ignore[no-untyped-def]
    page.wait_for_function(
        "() => document.querySelector('#report-status').hidden"
        " || document.querySelector('#report-status').classList.contains('error')",
        timeout=240_000,
    )


def assert_nothing_injected(page, dialogs: list[str], where: str) -> None:  # type: ignore[no-untyped-def]
    page.wait_for_load_state("networkidle")
    assert dialogs == [], f"{where}: a dialog opened: {dialogs}"
    assert page.evaluate(INJECTED) == [], f"{where}: injected elements"
    assert page.evaluate("() => window.__pwned") is None, f"{where}: a payload ran"


def test_finding_1_stored_script_runs_on_no_page(page, hostile_server) -> None:  # type: ignore[no-untyped-def]
    server, planted = hostile_server
    dialogs: list[str] = []
    page.on("dialog", lambda d: (dialogs.append(d.message), d.dismiss()))
    page.set_default_timeout(120_000)
    page.goto(server.url + "/login")
    page.get_by_label("Email").fill(ADMIN)
    page.get_by_label("Password").fill(server.passwords[ADMIN])
    page.get_by_role("button", name="Log in").click()
    page.wait_for_url("**/trials")
    page.wait_for_selector("#trials-table tbody tr")
    page.select_option("#filter-cohort", value=str(planted.cohort_id))
    page.wait_for_selector("#trials-table tbody tr[data-trial]")
    assert_nothing_injected(page, dialogs, "/trials")

    for trial_id in planted.trial_ids[:2]:
        page.goto(f"{server.url}/trial?id={trial_id}")
        report_settled(page)
        assert_nothing_injected(page, dialogs, f"/trial?id={trial_id}")
    for subject_id in planted.subject_ids:
        page.goto(f"{server.url}/subject?id={subject_id}")
        report_settled(page)
        assert_nothing_injected(page, dialogs, f"/subject?id={subject_id}")

    page.goto(server.url + "/cohort")
    report_settled(page)
    page.select_option("#filter-cohort", value=str(planted.cohort_id))
    page.wait_for_function(COHORT_SHOWN, timeout=240_000)
    assert_nothing_injected(page, dialogs, "/cohort")
    screenshot(page, "stored-script-cohort")

    page.goto(server.url + "/instruments")
    page.wait_for_selector("#instrument-list article")
    assert_nothing_injected(page, dialogs, "/instruments")

    page.goto(server.url + "/admin")
    page.wait_for_selector("#tokens-table tbody tr")
    page.wait_for_selector("#audit-table tbody tr")
    assert_nothing_injected(page, dialogs, "/admin")
    screenshot(page, "stored-script-admin")

    page.goto(server.url + "/robot")
    page.wait_for_selector("#study-section:not([hidden])")
    page.click(f'#studies-table button[data-study="{planted.study_id}"]')
    page.wait_for_selector("#study-view:not([hidden])")
    assert_nothing_injected(page, dialogs, "/robot")

    page.goto(server.url + "/live")
    page.wait_for_selector("#subject option", state="attached")
    assert_nothing_injected(page, dialogs, "/live")

    page.goto(server.url + "/login")
    assert_nothing_injected(page, dialogs, "/login")
