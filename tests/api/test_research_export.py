"""GET /api/v1/exports/research: a valid Frictionless Data Package (`frictionless validate`) of
the consented subjects only, with no name, code, e-mail, label, free text or calendar date in
any file, whose round trip through `forceskill reference build` gives the source trials'
parameters and features; refused (403) without the research scope, nothing written."""

from __future__ import annotations

import csv
import io
import json
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import func, select
from tests import research_site
from tests.research_site import assert_deidentified, frictionless_validate

from forceskill.analysis.features import FEATURE_NAMES, PARAMETER_NAMES
from forceskill.services.assessment import fitting
from forceskill.services.assessment.reference_cohort import REFERENCE_COHORT
from forceskill.services.errors import PayloadTooLarge
from forceskill.services.exports import research
from forceskill.storage.models import AuditEntry, Trial
from forceskill.storage.models_media import SubjectConsent

URL = "/api/v1/exports/research"


@pytest.fixture
def site(session, world) -> research_site.ResearchSite:  # type: ignore[no-untyped-def]
    """The research site on the world the logged-in clients use, committed."""
    built = research_site.build_site(session, world)
    session.commit()
    return built


def files_of(content: bytes) -> dict[str, str]:
    with zipfile.ZipFile(io.BytesIO(content)) as archive:
        return {name: archive.read(name).decode("utf-8") for name in archive.namelist()}


def table(files: dict[str, str], name: str) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(files[f"{name}.csv"])))


def reference_build(source: Path, out: Path) -> dict:
    result = subprocess.run(
        [sys.executable, "-m", "forceskill.cli", "reference", "build", str(source),
         "--out", str(out)],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    return json.loads(out.read_text())


def consent(client, subject_id: int, research_: bool) -> None:  # type: ignore[no-untyped-def]
    answer = client.put(
        f"/api/v1/subjects/{subject_id}/consent", json={"video": False, "research": research_}
    )
    assert answer.status_code == 200, answer.text


def test_the_package_validates_names_no_one_and_round_trips(as_admin, site, session, tmp_path):
    consent(as_admin, site.subject.id, True)
    consent(as_admin, site.world.other_subject.id, False)  # recorded, without research
    answer = as_admin.get(URL)
    assert answer.status_code == 200, answer.text
    assert answer.headers["content-type"] == "application/zip"
    assert answer.headers["content-disposition"] == 'attachment; filename="forceskill-research.zip"'
    files = files_of(answer.content)
    tables = sorted(f"{name}.csv" for name in research.schema.TABLES)
    assert sorted(files) == ["LICENSE-reference-cohort.txt", "datapackage.json", *tables]
    folder = tmp_path / "package"
    folder.mkdir()
    for name, text in files.items():
        (folder / name).write_text(text, encoding="utf-8")
    report = frictionless_validate(folder)
    assert sorted(t["name"] for t in report["tasks"]) == sorted(research.schema.TABLES)
    assert_deidentified(files)

    # the shipped cohort's 15 subjects and the consenting trainee; S01 (no consent) and S02
    # (research refused) are absent, and so are their 3-incision, 40-sample trials
    subjects, trials = table(files, "subjects"), table(files, "trials")
    assert len(subjects) == 16 and len(trials) == 18 + 2
    assert {i["samples"] for i in table(files, "incisions")} == {"180"}
    theirs = {s["subject"] for s in subjects if s["cohort"] != subjects[0]["cohort"]}
    [key] = theirs
    mine = sorted((t for t in trials if t["subject"] == key), key=lambda t: t["attempt"])
    assert [t["day_offset"] for t in mine] == ["0", "49"]
    assert [t["calibrated"] for t in mine] == ["true", "true"]
    assert len({t["trial"] for t in trials} | {s["subject"] for s in subjects}) == 36
    ratings = table(files, "ratings")
    assert len(ratings) == 60 + 2 and "comment" not in ratings[0]
    descriptor = json.loads(files["datapackage.json"])
    active = fitting.active_reference(session)
    assert descriptor["forceskill:reference_version"] == active.version

    # exported parameters and features are the stored ones, to the bit
    ids = list(session.scalars(select(Trial.id).where(Trial.subject_id.in_(
        [site.subject.id, *(s.id for s in site.reference_cohort.subjects)]))))  # fmt: skip
    stored = research_site.stored_parameters_and_features(session, ids)
    exported = sorted(
        (tuple(float(t[n]) for n in PARAMETER_NAMES), tuple(float(t[n]) for n in FEATURE_NAMES))
        for t in trials
    )
    assert exported == stored

    # the round trip: `reference build` on the zip refits every trial to the same parameters,
    # so the same features on the source's reference
    archive = tmp_path / "research.zip"
    archive.write_bytes(answer.content)
    rebuilt = reference_build(archive, tmp_path / "REF.json")
    assert sorted(rebuilt["labels"]) == sorted(t["trial"] for t in trials)
    reference = fitting.reference_of(active)
    refitted = []
    for parameters in rebuilt["parameters"]:
        place = reference.coordinates(np.array(parameters))
        refitted.append((tuple(parameters), tuple(place[n] for n in FEATURE_NAMES)))
    assert sorted(refitted) == stored
    assert sorted(rebuilt["scores"]) == sorted(
        k.removeprefix("expert_").upper() for k in trials[0] if k.startswith("expert_")
    )


def test_keys_are_drawn_anew_for_each_export(as_admin, site):
    consent(as_admin, site.subject.id, True)
    one, two = (table(files_of(as_admin.get(URL).content), "subjects") for _ in range(2))
    assert {s["subject"] for s in one}.isdisjoint({s["subject"] for s in two})


def test_an_instructor_exports_the_consented_subjects_of_their_cohorts_only(
    as_admin, as_instructor, site
):
    assert len(table(files_of(as_instructor.get(URL).content), "subjects")) == 0
    consent(as_admin, site.subject.id, True)
    for query in ("", "?cohort=Cohort%20one"):
        answer = as_instructor.get(URL + query)
        assert answer.status_code == 200, answer.text
        files = files_of(answer.content)
        assert len(table(files, "subjects")) == 1 and len(table(files, "trials")) == 2
        assert "LICENSE-reference-cohort.txt" not in files
        assert_deidentified(files)
    consent(as_admin, site.subject.id, False)  # withdrawn: gone from the next export
    assert table(files_of(as_instructor.get(URL).content), "subjects") == []
    for hidden in ("Cohort two", REFERENCE_COHORT, "No such cohort"):
        answer = as_instructor.get(URL, params={"cohort": hidden})
        assert answer.status_code == 404, hidden
        assert answer.json()["error"]["message"] == f"no cohort named {hidden!r}"
    published = as_admin.get(URL, params={"cohort": REFERENCE_COHORT})
    assert len(table(files_of(published.content), "subjects")) == 15
    consent(as_admin, site.reference_cohort.subjects[0].id, False)  # published, yet refused
    published = as_admin.get(URL, params={"cohort": REFERENCE_COHORT})
    assert len(table(files_of(published.content), "subjects")) == 14
    assert as_admin.get(URL, params={"cohort": "x" * 121}).status_code == 422


def test_a_trainee_and_a_token_without_the_scope_are_refused_and_nothing_is_written(
    as_admin, as_trainee, client, site, session
):
    consent(as_admin, site.subject.id, True)
    token = as_admin.post("/api/v1/tokens", json={"name": "reader", "scopes": ["read"]})
    audits = session.scalar(select(func.count(AuditEntry.id)))
    scratch = set(Path(tempfile.gettempdir()).glob("forceskill-research-*"))
    refusals = [
        as_trainee.get(URL),
        client.get(URL, headers={"Authorization": f"Bearer {token.json()['token']}"}),
    ]
    for answer in refusals:
        assert answer.status_code == 403
        assert answer.json()["error"]["code"] == "forbidden"
        assert "'research' scope" in answer.json()["error"]["message"]
        assert answer.headers["content-type"] == "application/json"
    session.expire_all()
    assert session.scalar(select(func.count(AuditEntry.id))) == audits
    assert set(Path(tempfile.gettempdir()).glob("forceskill-research-*")) == scratch
    assert session.get(SubjectConsent, site.subject.id).research is True


def test_an_export_too_large_for_a_request_is_refused_before_it_is_read(as_admin, site, session):
    selection = research.select_research(session, None, None)
    research.check_api_size(session, selection)
    with pytest.raises(PayloadTooLarge, match="forceskill export research"):
        research.check_api_size(session, selection, limit=1000)
