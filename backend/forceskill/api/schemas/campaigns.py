"""Rating campaigns: forms, campaigns, a rater's queue items and ratings, reliability."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any

from pydantic import AwareDatetime, BaseModel, Field, StringConstraints

from forceskill.api.schemas.common import Boolean, Integer, Number, StrictInput
from forceskill.services.campaigns.campaigns import MAX_RATERS, MAX_SEED, MAX_TRIALS
from forceskill.services.campaigns.forms import MAX_ANCHOR, MAX_ITEMS, MAX_SCORE
from forceskill.services.campaigns.ratings import MAX_REASON
from forceskill.services.validation import MAX_TEXT
from forceskill.storage.models_campaigns import CampaignState

MAX_ID = 2**31 - 1
Id = Annotated[Integer, Field(ge=1, le=MAX_ID)]
ItemKey = Annotated[str, StringConstraints(min_length=1, max_length=32)]
FormKey = Annotated[str, StringConstraints(min_length=1, max_length=32)]


class AnchorIO(StrictInput):
    value: Integer = Field(ge=0, le=MAX_SCORE)
    text: str = Field(min_length=1, max_length=MAX_ANCHOR)


class FormItemIO(StrictInput):
    """One item: whole points ``min..max`` within 0-9 (a digit key each) and anchors on some."""

    key: ItemKey
    label: str = Field(min_length=1, max_length=120)
    min: Integer = Field(ge=0, le=MAX_SCORE - 1)
    max: Integer = Field(ge=1, le=MAX_SCORE)
    anchors: list[AnchorIO] = Field(default_factory=list, max_length=MAX_SCORE + 1)


class FormCreate(StrictInput):
    """A site form; a key already used stores its next version."""

    MULTILINE = frozenset({"description"})

    key: FormKey
    name: str = Field(min_length=1, max_length=120)
    description: str = Field(default="", max_length=MAX_TEXT)
    items: list[FormItemIO] = Field(min_length=1, max_length=MAX_ITEMS)


class FormRead(BaseModel):
    key: str
    version: int
    name: str
    description: str
    built_in: bool
    items: list[FormItemIO]
    total_min: int
    total_max: int


class CampaignCreate(StrictInput):
    """``form`` names a form by key (``osats``, ``thesis``, ``thesis_rubric`` or a site form's);
    its newest version unless ``form_version`` is given."""

    name: str = Field(min_length=1, max_length=120)
    form: FormKey
    form_version: Id | None = None
    trial_ids: list[Id] = Field(min_length=1, max_length=MAX_TRIALS)
    rater_ids: list[Id] = Field(min_length=1, max_length=MAX_RATERS)
    ratings_per_trial: Integer = Field(ge=1, le=MAX_RATERS)
    deadline: AwareDatetime | None = None
    seed: Integer | None = Field(default=None, ge=0, le=MAX_SEED, description="recorded")


class CampaignStateSet(StrictInput):
    state: CampaignState


class CampaignToReference(StrictInput):
    """The name of the reference version to build from a closed campaign."""

    name: str = Field(min_length=1, max_length=120)


class ProgressRead(BaseModel):
    done: int = Field(description="final ratings")
    total: int = Field(description="assigned items")


class RaterProgressRead(ProgressRead):
    id: int
    display_name: str


class ManagerPartRead(BaseModel):
    """What only the campaign's managers read."""

    seed: int
    created_at: datetime
    closed_at: datetime | None
    trial_ids: list[int]
    raters: list[RaterProgressRead]
    ratings_final: int
    ratings_needed: int


class CampaignRead(BaseModel):
    id: int
    name: str
    state: CampaignState = Field(description="closed once closed or past the deadline")
    deadline: datetime | None
    ratings_per_trial: int
    form: FormRead
    n_items: int
    my_progress: ProgressRead | None = Field(description="the caller's queue, if a rater")
    manager: ManagerPartRead | None = Field(description="null unless the caller manages it")


class CampaignSummaryRead(BaseModel):
    id: int
    name: str
    state: CampaignState
    deadline: datetime | None
    form: str
    n_items: int
    my_progress: ProgressRead | None
    manages: bool


class RaterRead(BaseModel):
    id: int
    display_name: str
    role: str


class RevisionRead(BaseModel):
    revision: int
    scores: dict[str, int]
    comment: str
    reason: str
    saved_at: datetime


class OwnRatingRead(BaseModel):
    """The caller's own rating of an item; nobody else's is ever sent to a rater."""

    scores: dict[str, int]
    comment: str
    final: bool
    revision: int = Field(description="finals kept (0 for a draft never made final)")
    form_key: str
    form_version: int
    updated_at: datetime
    history: list[RevisionRead]


class QueueItemRead(BaseModel):
    """One item of the caller's queue, named by its alias only."""

    item: int
    alias: str
    position: int = Field(description="1-based place in the caller's order")
    done: int
    total: int
    force_url: str
    video_url: str | None = Field(
        description="the item's video (campaign-scoped, Range served), null when its trial has none"
    )
    rating: OwnRatingRead | None


class QueueEntryRead(BaseModel):
    """One item of the caller's queue in their order, without any score."""

    item: int
    alias: str
    position: int
    final: bool
    revision: int


class ForceViewRead(BaseModel):
    item: int
    alias: str
    force: dict[str, Any] = Field(description="plotly figure: force profiles, no model output")


class RatingSave(StrictInput):
    """A draft (``final: false``, any items), a final rating (every item), or the amendment of
    a final one (``final: true`` with a ``reason``)."""

    MULTILINE = frozenset({"comment", "reason"})

    item: Id
    scores: dict[ItemKey, Number | None] = Field(max_length=MAX_ITEMS)
    final: Boolean = False
    comment: str = Field(default="", max_length=MAX_TEXT)
    reason: str | None = Field(default=None, min_length=1, max_length=MAX_REASON)


class SavedRatingRead(OwnRatingRead):
    item: int
    alias: str


class EstimateRead(BaseModel):
    value: float
    low: float | None
    high: float | None
    n_items: int
    method: str


class IccRead(BaseModel):
    design: str = Field(description="crossed: ICC(2,1) and ICC(2,k); one_way: ICC(1,1)")
    k: int
    single: EstimateRead
    average: EstimateRead | None


class CoefficientsRead(BaseModel):
    key: str
    label: str
    icc: IccRead | None
    icc_reason: str | None
    alpha: EstimateRead | None
    alpha_reason: str | None


class BiasRead(BaseModel):
    rater: int
    display_name: str
    bias: float = Field(description="mean total minus the others' mean, points")
    low: float | None
    high: float | None
    n_items: int
    flagged: bool = Field(description="the 95 % interval excludes 0")


class AgreementRead(BaseModel):
    n_items: int
    mae: float
    baseline_mae: float
    beats_baseline: bool
    spearman: EstimateRead | None


class ModelRead(BaseModel):
    n_rated_items: int
    n_predicted: int
    scale: str
    result: AgreementRead | None
    reason: str | None


class ReliabilityRead(BaseModel):
    campaign_id: int
    computed_at: datetime
    n_final: int
    n_items: int
    n_raters: int
    ratings_per_trial: int
    design: str
    seed: int = Field(description="the bootstrap's seed (the campaign's)")
    items: list[CoefficientsRead]
    total: CoefficientsRead
    raters: list[BiasRead]
    model: ModelRead
