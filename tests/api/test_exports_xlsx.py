"""GET .../export?format=xlsx for a trial, a subject and a cohort: the workbook opens with
openpyxl, its numbers are the API's, text that would start a formula stays text (CSV too)."""

from __future__ import annotations

import csv
import io

from openpyxl import load_workbook
from tests import factories

from forceskill import reference_data
from forceskill.analysis.features import FEATURE_NAMES
from forceskill.services.assessment import fitting
from forceskill.services.catalog.trials import excision_of, side_of
from forceskill.storage.models import Expert, Incision, Rating

XLSX = "application/vnd.openxmlformats-officedocument.spreadsheetml.sheet"
FORMULA = '=HYPERLINK("http://evil.test","x")'


def fitted_world(session, world: factories.World) -> None:
    """World's first trial on a reference trial's forces, fitted, rated twice; a cohort name,
    a label and a comment that a spreadsheet would run as formulas."""
    trial = world.trial
    trial.incisions.clear()
    session.flush()
    for index, row in enumerate(reference_data.load_trials()[1].profiles, start=1):
        force = [10.0 * float(f) for f in row]
        trial.incisions.append(
            Incision(index=index, excision_number=excision_of(index), side=side_of(index),
                     sample_rate_hz=30.0, force_n=force, force_normalised=[f / 10 for f in force])
        )  # fmt: skip
    session.flush()
    fitting.fit_trial(session, trial)
    wide = Expert(code="W", name="Expert W", scale_max=5)
    session.add(wide)
    session.flush()
    session.add_all([
        Rating(expert_id=world.expert.id, trial_id=trial.id, score=2.0, comment="+SUM(A1:A9)"),
        Rating(expert_id=wide.id, trial_id=trial.id, score=2.4, raw_score=4.0, raw_scale_max=5.0),
    ])  # fmt: skip
    world.cohort.name = FORMULA
    trial.label = "=1+2"  # as an older version or a direct database edit could have stored it
    session.commit()


def sheet_rows(book, name: str) -> list[tuple]:
    return list(book[name].iter_rows(values_only=True))


def test_trial_workbook_numbers_equal_the_api_and_formulas_stay_text(as_admin, session, world):
    fitted_world(session, world)
    trial_id = world.trial.id
    answer = as_admin.get(f"/api/v1/trials/{trial_id}/export?format=xlsx")
    assert answer.status_code == 200, answer.text
    assert answer.headers["content-type"] == XLSX
    assert answer.headers["content-disposition"] == 'attachment; filename="trial-S01-_1_2.xlsx"'
    book = load_workbook(io.BytesIO(answer.content))
    assert book.sheetnames == ["trials", "incisions", "features", "predictions", "ratings"]

    [header, row] = sheet_rows(book, "trials")
    trial = dict(zip(header, row, strict=True))
    assert (trial["trial"], trial["subject"], trial["cohort"]) == ("=1+2", "S01", FORMULA)
    cells = book["trials"][2]
    assert all(c.data_type == "s" and c.quotePrefix for c in cells[:3] if c.value != "S01")
    assert (trial["sample rate (Hz)"], trial["reference force (N)"]) == (30.0, 10.0)

    features = as_admin.get(f"/api/v1/trials/{trial_id}/features").json()
    [header, row] = sheet_rows(book, "features")
    values = dict(zip(header, row, strict=True))
    assert values["reference version"] == features["reference_version"]
    for name in FEATURE_NAMES:
        assert values[f"{name} (dimensionless, reference SD units)"] == features["features"][name]

    predictions = as_admin.get(f"/api/v1/trials/{trial_id}/predictions").json()["predictions"]
    [header, *rows] = sheet_rows(book, "predictions")
    by_target = {r[3]: dict(zip(header, r, strict=True)) for r in rows}
    assert set(by_target) == set(predictions)
    for target, answer_ in predictions.items():
        got = by_target[target]
        assert got["predicted score (0-3)"] == answer_["score"]
        assert (got["interval low (0-3)"], got["interval high (0-3)"]) == (
            answer_["low"], answer_["high"])  # fmt: skip
        assert got["reliable"] == answer_["reliable"]

    ratings = as_admin.get(f"/api/v1/ratings?trial_id={trial_id}").json()
    [header, *rows] = sheet_rows(book, "ratings")
    assert len(rows) == len(ratings) == 2
    sheet = {r[2]: dict(zip(header, r, strict=True)) for r in rows}
    assert sheet["W"]["raw score (expert's own scale)"] == 4.0
    assert sheet["X"]["comment"] == "+SUM(A1:A9)"
    comment = book["ratings"][f"I{[r[2] for r in rows].index('X') + 2}"]
    assert comment.data_type == "s" and comment.quotePrefix
    assert sorted(r[3] for r in rows) == sorted(r["score"] for r in ratings)

    exported = as_admin.get(f"/api/v1/trials/{trial_id}/export").json()["trials"][0]
    [header, *rows] = sheet_rows(book, "incisions")
    expected = [(i["index"], n, f) for i in exported["incisions"]
                for n, f in enumerate(i["force_n"])]  # fmt: skip
    assert [(r[2], r[5], r[7]) for r in rows] == expected
    assert header[6:8] == ("time (s)", "force (N)")

    text = as_admin.get(f"/api/v1/trials/{trial_id}/export?format=csv").text
    first = next(iter(csv.DictReader(io.StringIO(text))))
    assert first["trial"] == "'=1+2"  # CSV: the apostrophe OWASP advises


def test_subject_and_cohort_workbooks_hold_their_visible_trials(
    as_admin, as_trainee, session, world
):
    fitted_world(session, world)
    subject = as_trainee.get(f"/api/v1/subjects/{world.subject.id}/export?format=xlsx")
    assert subject.status_code == 200, subject.text
    assert subject.headers["content-disposition"] == 'attachment; filename="subject-S01.xlsx"'
    trials = sheet_rows(load_workbook(io.BytesIO(subject.content)), "trials")
    assert [r[0] for r in trials[1:]] == ["=1+2"]
    assert as_trainee.get(f"/api/v1/subjects/{world.other_subject.id}/export").status_code == 404

    cohort = as_admin.get(f"/api/v1/cohorts/{world.cohort.id}/export?format=xlsx")
    assert cohort.status_code == 200, cohort.text
    # the cohort's name is reduced to safe characters in the file name
    assert cohort.headers["content-disposition"] == (
        'attachment; filename="cohort-_HYPERLINK_http_evil.test_x.xlsx"')  # fmt: skip
    book = load_workbook(io.BytesIO(cohort.content))
    assert [r[1] for r in sheet_rows(book, "trials")[1:]] == ["S01"]
    assert len(sheet_rows(book, "ratings")) == 3
    json_doc = as_admin.get(f"/api/v1/subjects/{world.subject.id}/export").json()
    assert [t["label"] for t in json_doc["trials"]] == ["=1+2"]
    refused = as_admin.get(f"/api/v1/cohorts/{world.cohort.id}/export?format=pdf")
    assert refused.status_code == 422 and refused.json()["error"]["code"]
