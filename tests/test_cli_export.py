"""`forceskill export research OUT [--cohort NAME] [--database URL]` on a real SQLite site: a
folder or a zip that `frictionless validate` passes and `forceskill reference build` reads back
to the source trials' features; refusals leave nothing behind."""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile

import numpy as np
import pytest
from sqlalchemy import select

from forceskill.analysis.features import FEATURE_NAMES, PARAMETER_NAMES
from forceskill.services.assessment import fitting
from forceskill.services.assessment.reference_cohort import REFERENCE_COHORT
from forceskill.storage.engine import make_engine, make_session_factory
from forceskill.storage.migrate import upgrade
from forceskill.storage.models import Subject, Trial
from forceskill.storage.models_media import SubjectConsent
from tests import factories, research_site
from tests.research_site import assert_deidentified, frictionless_validate


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "forceskill.cli", *args], capture_output=True, text=True, timeout=600
    )


@pytest.fixture(scope="module")
def site(tmp_path_factory):  # type: ignore[no-untyped-def]
    """A site database file: the research site, the trainee's research consent recorded; the
    stored (parameters, features) of the shipped cohort's trials and of every exported one."""
    path = tmp_path_factory.mktemp("site") / "site.db"
    url = f"sqlite:///{path}"
    upgrade(url)
    engine = make_engine(url)
    with make_session_factory(engine)() as session:
        built = research_site.build_site(session, factories.build_world(session))
        session.add(SubjectConsent(subject_id=built.subject.id, video=False, research=True))
        session.commit()
        shipped = list(session.scalars(select(Trial.id).join(Subject).where(
            Subject.cohort_id == built.reference_cohort.id)))  # fmt: skip
        everyone = [*shipped, *(t.id for t in built.trials)]
        stored = {
            "shipped": research_site.stored_parameters_and_features(session, shipped),
            "all": research_site.stored_parameters_and_features(session, everyone),
        }
        reference = fitting.reference_of(fitting.active_reference(session))
    engine.dispose()
    return str(path), stored, reference


def test_the_shipped_cohort_round_trips_to_its_own_reference(site, tmp_path):
    database, stored, reference = site
    out = tmp_path / "published"
    result = run("export", "research", str(out), "--cohort", REFERENCE_COHORT,
                 "--database", database)  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert "wrote" in result.stderr and "15 subjects, 18 trials" in result.stderr
    frictionless_validate(out)
    assert_deidentified({p.name: p.read_text(encoding="utf-8") for p in out.iterdir()})
    built = run("reference", "build", str(out), "--out", str(tmp_path / "REF.json"))
    assert built.returncode == 0, built.stderr
    model = json.loads((tmp_path / "REF.json").read_text())
    # the same parameters to the bit; features on the rebuilt axes equal the shipped
    # reference's up to the rounding of its trial order (the keys sort differently)
    pairs = sorted(zip(map(tuple, model["parameters"]), map(tuple, model["features"]),
                       strict=True))  # fmt: skip
    assert [p for p, _ in pairs] == [p for p, _ in stored["shipped"]]
    np.testing.assert_allclose(
        [f for _, f in pairs], [f for _, f in stored["shipped"]], rtol=0, atol=1e-12
    )
    assert model["transform"]["parameter_names"] == list(PARAMETER_NAMES)
    np.testing.assert_allclose(
        model["transform"]["components"], reference.transform.components, rtol=0, atol=1e-12
    )


def test_a_zip_of_every_consented_subject_round_trips_and_refusals_write_nothing(site, tmp_path):
    database, stored, reference = site
    out = tmp_path / "research.zip"
    result = run("export", "research", str(out), "--database", database)
    assert result.returncode == 0, result.stderr
    assert "16 subjects, 20 trials" in result.stderr
    with zipfile.ZipFile(out) as archive:
        names = archive.namelist()
        assert_deidentified({n: archive.read(n).decode("utf-8") for n in names})
    assert "datapackage.json" in names and "forces.csv" in names
    built = run("reference", "build", str(out), "--out", str(tmp_path / "REF.json"))
    assert built.returncode == 0, built.stderr
    model = json.loads((tmp_path / "REF.json").read_text())
    refitted = sorted(
        (tuple(p), tuple(reference.coordinates(np.array(p))[n] for n in FEATURE_NAMES))
        for p in model["parameters"]
    )
    assert refitted == stored["all"]

    again = run("export", "research", str(out), "--database", database)
    assert again.returncode == 1 and "exists" in again.stderr
    missing = run("export", "research", str(tmp_path / "x"), "--cohort", "Nobody's",
                  "--database", database)  # fmt: skip
    assert missing.returncode == 1 and 'no cohort named "Nobody\'s"' in missing.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["REF.json", "research.zip"]
