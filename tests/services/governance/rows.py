"""Rows of every kind a subject's data reaches, built for the erasure and retention tests."""

from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy.orm import Session

from forceskill.instrument.sample_block import block_from_rows, encode_block
from forceskill.storage.models import (
    ModelFit,
    Rating,
    ReferenceModel,
    StreamChunk,
    Trial,
    TrialFeatures,
    User,
)
from forceskill.storage.models_campaigns import (
    Campaign,
    CampaignAssignment,
    CampaignItem,
    CampaignRater,
    CampaignRating,
    CampaignRatingRevision,
    CampaignState,
)
from forceskill.storage.models_criteria import (
    ProgressionCriterion,
    ProgressionEvent,
    TrialGoal,
    TrialOutcome,
)
from forceskill.storage.models_ingest import (
    IngestGap,
    IngestLease,
    IngestSource,
    IngestState,
    IngestStream,
)
from forceskill.storage.models_jobs import Job, JobState
from forceskill.storage.models_progression import (
    FeedbackKind,
    ScheduleSource,
    SubjectFeedbackSchedule,
    TrialFeedback,
)
from forceskill.storage.models_robot import RobotStudy, StudyMode, StudyStatus
from forceskill.storage.models_xapi import OutboxState, XapiStatement


@dataclass
class Shared:
    """Rows several subjects' data hang on: a reference version, a criterion, a campaign."""

    reference: ReferenceModel
    criterion: ProgressionCriterion
    campaign: Campaign


def shared(session: Session, cohort_id: int, rater: User, codes: list[str]) -> Shared:
    reference = ReferenceModel(
        version="site-test",
        settings={},
        data={"labels": [f"{c}-1" for c in codes], "subjects": codes, "features": [[0.1]] * 2},
        code_version="test",
        name="site version",
        provenance={"source": "site", "left_out": {f"{codes[0]}/extra": "fewer than 2"}},
    )
    criterion = ProgressionCriterion(
        cohort_id=cohort_id, version=1, rule={"score": 2}, streak=2, acceptable=0.1,
        unacceptable=0.3, limits={}, gaussian=None, stuck_window=5,
    )  # fmt: skip
    campaign = Campaign(
        name="blinded", form_key="osats", form_version=1, ratings_per_trial=1, seed=7,
        state=CampaignState.OPEN,
    )  # fmt: skip
    session.add_all([reference, criterion, campaign])
    session.flush()
    session.add(CampaignRater(campaign_id=campaign.id, user_id=rater.id))
    session.flush()
    return Shared(reference, criterion, campaign)


def trial_data(
    session: Session, trial: Trial, expert_id: int, rater: User, made: Shared, position: int
) -> None:
    """A trial's samples, stream, fit, outcome, rating, campaign rating, goal and feedback."""
    stream = IngestStream(
        stream_id=f"stream-{trial.id}", trial_id=trial.id, source=IngestSource.BRIDGE,
        state=IngestState.COMPLETE, sensitivity_counts_per_n=1.0, offset_counts=0.0,
        nominal_calibration=True, device_serial="SCALPEL-1",
    )  # fmt: skip
    session.add(stream)
    session.flush()
    session.add_all([
        IngestGap(stream_pk=stream.id, first_missing=5, count=2, reason="crc"),
        IngestLease(stream_pk=stream.id, owner="proc"),
        StreamChunk(trial_id=trial.id, stream_id=stream.stream_id, first_seq=0, last_seq=2,
                    n_samples=3, block=encode_block(block_from_rows(
                        [[k, 1000 * k, 100 + k, 200, 0] for k in range(3)]))),
    ])  # fmt: skip
    fit = ModelFit(
        trial_id=trial.id, settings={}, parameters={"k": 1.0}, log_likelihood=-1.0, n_starts=1,
        n_best=1, converged=True, code_version="test",
    )  # fmt: skip
    session.add(fit)
    session.flush()
    session.add_all([
        TrialFeatures(model_fit_id=fit.id, reference_model_id=made.reference.id,
                      features={"Energy": 0.1}, predictions={}),
        TrialOutcome(trial_id=trial.id, model_fit_id=fit.id, criterion_id=made.criterion.id,
                     success=True, score=2.0, score_low=1.5, detail={}),
        ProgressionEvent(subject_id=trial.subject_id, trial_id=trial.id,
                         criterion_id=made.criterion.id, kind="proficient", number=1,
                         cause="outcome"),
        Rating(expert_id=expert_id, trial_id=trial.id, score=2.0, comment="steady"),
        TrialGoal(trial_id=trial.id, text="keep it under 3 N", self_score=2,
                  self_comment="felt fine"),
        TrialFeedback(trial_id=trial.id, kind=FeedbackKind.CONTINUOUS,
                      source=ScheduleSource.DEFAULT),
    ])  # fmt: skip
    item = CampaignItem(campaign_id=made.campaign.id, trial_id=trial.id, alias=f"A{position}")
    session.add(item)
    session.flush()
    session.add(
        CampaignAssignment(
            item_id=item.id, rater_id=rater.id, campaign_id=made.campaign.id, position=position
        )
    )
    rating = CampaignRating(
        campaign_id=made.campaign.id, item_id=item.id, rater_id=rater.id, form_key="osats",
        form_version=1, scores={"flow": 3}, comment="clean", final=True, revision=1,
    )  # fmt: skip
    session.add(rating)
    session.flush()
    session.add(CampaignRatingRevision(rating_id=rating.id, revision=1, scores={"flow": 3}))
    session.flush()


def subject_data(session: Session, subject_id: int, code: str, made: Shared) -> None:
    """A subject's own rows: feedback schedule, statements (pending, sent), a job, a study."""
    session.add_all([
        SubjectFeedbackSchedule(subject_id=subject_id, kind=FeedbackKind.FADED),
        XapiStatement(statement_id=f"00000000-0000-4000-8000-{subject_id:012d}", verb="completed",
                      statement={"actor": {"name": code}}, subject_id=subject_id,
                      state=OutboxState.PENDING),
        XapiStatement(statement_id=f"00000000-0000-4000-9000-{subject_id:012d}", verb="rated",
                      statement={"actor": {"name": code}}, subject_id=subject_id,
                      state=OutboxState.SENT),
        Job(kind="fit.subject", key=f"fit:subject:{subject_id}", state=JobState.SUCCEEDED,
            params={"subject_id": subject_id}, max_attempts=3, subject_id=subject_id),
        RobotStudy(name=f"like {code}", mode=StudyMode.SIMULATED, status=StudyStatus.ACTIVE,
                   objective="similarity", target=code, settings={}, state={}, seed=1,
                   subject_id=subject_id, reference_model_id=made.reference.id),
    ])  # fmt: skip
    session.flush()
