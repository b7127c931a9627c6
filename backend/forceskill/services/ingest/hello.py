"""The ``hello`` snapshot a live socket starts with: the trial, its cuts, targets and device."""

from __future__ import annotations

from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from forceskill.services.accounts.access import Principal
from forceskill.services.assessment.feedback import decimate, target_band_n
from forceskill.services.catalog.trials import get_trial
from forceskill.services.ingest.devices import stream_calibration
from forceskill.services.ingest.live import without_force
from forceskill.services.progression import schedules
from forceskill.storage.engine import transaction
from forceskill.storage.models import Calibration, Trial
from forceskill.storage.models_ingest import IngestState, IngestStream


def _incision(incision: Any) -> dict[str, Any]:
    """Peak and mean over the stored cut (up to its last non-zero sample: the segmenter pads)."""
    force = np.asarray(incision.force_n or incision.force_normalised, dtype=float)
    nonzero = np.flatnonzero(force)
    cut = force[: nonzero[-1] + 1] if nonzero.size else force[:1]
    calibrated = incision.force_n is not None
    return {
        "index": incision.index,
        "side": incision.side.value,
        "excision": incision.excision_number,
        "onset_seq": incision.first_seq,
        "peak_n": float(cut.max()) if calibrated else None,
        "mean_n": float(cut.mean()) if calibrated else None,
        "duration_s": float(cut.size / incision.sample_rate_hz),
        "profile_n": decimate(cut) if calibrated else None,
    }


def _device(session: Session, trial: Trial) -> dict[str, Any]:
    """The instrument and calibration of the trial's newest stream (else the trial's own)."""
    stream = session.scalar(
        select(IngestStream)
        .where(IngestStream.trial_id == trial.id)
        .order_by(IngestStream.id.desc())
        .limit(1)
    )
    if stream is not None:
        return stream_calibration(session, stream)
    row = session.get(Calibration, trial.calibration_id) if trial.calibration_id else None
    instrument = row.instrument if row is not None else None
    return {
        "instrument": (
            {"id": instrument.id, "name": instrument.name, "serial": instrument.serial}
            if instrument is not None
            else None
        ),
        "calibration": (
            {
                "id": row.id,
                "sensitivity_counts_per_n": row.sensitivity_counts_per_n,
                "offset_counts": row.offset_counts,
                "nominal": False,
            }
            if row is not None
            else None
        ),
    }


def live_snapshot(
    session_factory: sessionmaker[Session], principal: Principal, trial_id: int
) -> dict[str, Any]:
    """The ``hello`` message: the trial, its incisions so far, the surgeons' target band, the
    subject's force alarm, the feedback schedule the trial records under (``feedback``; with
    ``withheld`` the incisions carry no force and the socket sends none), and the instrument and
    calibration it records with."""
    with transaction(session_factory) as session:
        trial = get_trial(session, principal, trial_id)
        running = session.scalars(
            select(IngestStream.id).where(
                IngestStream.trial_id == trial.id, IngestStream.state == IngestState.RUNNING
            )
        )
        feedback = schedules.live_feedback(session, principal, trial)
        incisions = [_incision(i) for i in trial.incisions]
        if feedback["withheld"]:
            incisions = [without_force({"type": "incision", **i}) for i in incisions]
        return {
            "type": "hello",
            "trial_id": trial.id,
            "label": trial.label,
            "status": trial.status.value,
            "sample_rate_hz": trial.sample_rate_hz,
            "reference_force_n": trial.reference_force_n,
            "incisions": incisions,
            "running_sessions": list(running),
            "target_band_n": target_band_n(trial.reference_force_n),
            "force_alarm_n": trial.subject.force_alarm_n,
            "feedback": feedback,
            **_device(session, trial),
        }
