"""Where a fitted trial's incisions switch velocity regime, decoded from its stored fit.

Nothing is stored: the switches follow from the stored fit and the profiles it read, so they
are decoded when asked for (Viterbi per incision) and always match the fit shown.
"""

from __future__ import annotations

from sqlalchemy.orm import Session

from forceskill.analysis.force_model import ForceModelFit, regime_switches
from forceskill.services.assessment.fitting import trial_profiles
from forceskill.services.assessment.stored import FitNeeded, FitUnusable, stored_fit
from forceskill.storage.models import Trial


def switches_by_incision(session: Session, trial: Trial) -> dict[int, list[tuple[int, str]]] | None:
    """Incision index -> [(sample, regime entered)] under the trial's fit on the active
    reference; None while the trial has no usable fit there (a read: nothing is fitted)."""
    try:
        outcome = stored_fit(session, trial)
    except (FitNeeded, FitUnusable):
        return None
    fit = ForceModelFit.from_dict(outcome.fit.parameters)
    profiles, scale = trial_profiles(trial)
    found: dict[int, list[tuple[int, str]]] = {i.index: [] for i in trial.incisions}
    for switch in regime_switches(fit, profiles / scale):
        found[trial.incisions[switch.incision_row].index].append((switch.sample, switch.regime))
    return found
