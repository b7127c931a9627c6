"""A fitted force model in words for the trainee (thesis 5.3-5.5): force levels, how often force
drops against the surgeons, one suggestion, and whether the fit can be trusted.

In the Maxwell body (5.1) a blade held at a constant virtual velocity ``v`` settles at the force
``eta * v``, so the two velocity regimes are two force levels: ``L`` (lower) and ``U`` (upper).
The stationary distribution says how much of the time each level is held; the mean dwell time in
``U`` is how long the upper level lasts before force drops.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from forceskill.analysis.surgeon_range import INDICATIVE_BELOW
from forceskill.views.style import FigureInputError

STABLE_SHARE = 0.5  # a fit is stable when at least half of the starts reach its optimum
CONSENSUS = "consensus"

FEATURE_WORDS = {
    "abruptness": "Abruptness",
    "smoothness": "Smoothness",
    "energy": "Energy",
    "confidence": "Confidence",
    "amplitude": "Amplitude",
    "consistency": "Consistency",
}
# What to try when a feature lies away from the surgeons: (if yours is higher, if lower).
ADVICE = {
    "abruptness": (
        "keep the blade moving at one even pace and hold the skin under steady tension, so the "
        "force does not drop and recover suddenly",
        "you cut more evenly than the surgeons here; keep doing so",
    ),
    "smoothness": (
        "you cut more evenly than the surgeons here; keep doing so",
        "keep the blade moving at one even pace and hold the skin under steady tension, so the "
        "force does not drop and recover suddenly",
    ),
    "energy": (
        "ease the pressure: you hold more force for longer than the surgeons",
        "keep the cutting pressure through the whole incision instead of easing off midway",
    ),
    "confidence": (
        "your force is steadier than the surgeons'; keep it",
        "settle on one cutting pressure early and hold it, re-tensioning the skin before the "
        "cut rather than during it",
    ),
    "amplitude": (
        "press a little lighter: the surgeons cut with less force",
        "press a little firmer: the surgeons cut with more force",
    ),
    "consistency": (
        "your force varies less than the surgeons'; keep it",
        "keep a steady depth so the force varies less within each incision",
    ),
}


def _force(value: float, unit: str) -> str:
    return f"{value:.2f} N" if unit == "newton" else f"{value:.2f} F_ref"


def _incisions(numbers: Sequence[int]) -> str:
    words = [str(n) for n in numbers]
    if len(words) == 1:
        return f"Incision {words[0]} is"
    return f"Incisions {', '.join(words[:-1])} and {words[-1]} are"


def stability_reading(n_best: int, n_starts: int, unstable_incisions: Sequence[int] = ()) -> str:
    """Fit stability in plain words; names the incisions that make an unstable fit unstable."""
    if n_best >= STABLE_SHARE * n_starts:
        return (
            f"The model describes this trial consistently ({n_best} of {n_starts} fits from "
            "different starting points agree)."
        )
    sentence = (
        f"The model could not settle on one description of this trial (only {n_best} of "
        f"{n_starts} fits from different starting points agree), so read its numbers with care."
    )
    if unstable_incisions:
        return sentence + (
            f" {_incisions(unstable_incisions)} unlike the rest; check them for a restart or a "
            "slip."
        )
    return sentence + " No single incision stands out: the trial may mix two ways of cutting."


def suggestion(positions: Sequence[Mapping[str, Any]]) -> str | None:
    """One concrete suggestion: the feature furthest from the surgeons, where they agree."""
    away = [
        p
        for p in positions
        if p.get("toward_surgeons") is False and p.get("surgeon_min") is not None
    ]
    if not away:
        return None

    def distance(p: Mapping[str, Any]) -> float:
        return max(p["surgeon_min"] - p["value"], p["value"] - p["surgeon_max"])

    worst = max(away, key=distance)
    higher = worst["value"] > worst["surgeon_max"]
    advice = ADVICE[worst["name"]][0 if higher else 1]
    n = int(worst.get("n_surgeon_trials", 0))
    basis = f"from {n} surgeon trial{'s' if n != 1 else ''}"
    if n < INDICATIVE_BELOW:
        basis += ", a thin yardstick"
    return (
        f"Try this: {advice}. {FEATURE_WORDS[worst['name']]} is where you differ most from the "
        f"surgeons (yours {worst['value']:.2f}, the surgeons' range {worst['surgeon_min']:.2f} "
        f"to {worst['surgeon_max']:.2f}, {basis})."
    )


def model_reading(
    fit: Mapping[str, Any],
    *,
    damping: float,
    force_scale: float,
    unit: str,
    positions: Sequence[Mapping[str, Any]] = (),
    surgeon_drop_every_s: Sequence[float] | None = None,
    unstable_incisions: Sequence[int] = (),
) -> list[str]:
    """What the fit says about the cut, in words for the trainee, with one suggestion.

    Parameters
    ----------
    fit : mapping
        ``ForceModelFit.to_dict()``: ``means``, ``stationary``, ``dwell_time_s``, ``transmat``,
        ``n_best``, ``n_starts``.
    damping : float
        Maxwell ``eta`` (N s/cm) used in the fit; the settled force of a regime is ``eta * v``.
    force_scale : float
        Force that turns the model's normalised force back into `unit` (1 when normalised).
    unit : str
        "newton" or "normalised".
    positions : sequence of ``FeaturePosition`` dicts, optional
        For the suggestion (the feature furthest on the wrong side of the surgeons).
    surgeon_drop_every_s : (low, high), optional
        The surgeons' range of the mean time between sudden drops of force.
    unstable_incisions : sequence of int, optional
        1-based numbers of incisions the fit describes worst (named when the fit is unstable).

    Returns
    -------
    list of str
    """
    means = list(fit.get("means", []))
    if len(means) != 2:
        raise FigureInputError(
            f"a plain reading exists for two-regime fits only, this one has {len(means)}"
        )
    stationary, dwell = fit["stationary"], fit["dwell_time_s"]
    upper, lower = (damping * v * force_scale for v in (means[1], means[0]))
    drops = f"Your force dropped suddenly on average every {dwell[1]:.1f} s"
    if surgeon_drop_every_s is not None:
        low, high = surgeon_drop_every_s
        drops += f"; the surgeons' every {low:.1f} to {high:.1f} s"
    sentences = [
        f"You held your working force (about {_force(upper, unit)}) {100 * stationary[1]:.0f} % "
        f"of the time and a lower force (about {_force(lower, unit)}) "
        f"{100 * stationary[0]:.0f} % of the time.",
        f"{drops}, and took about {dwell[0]:.1f} s to get back to your working force.",
    ]
    advice = suggestion(positions)
    if advice:
        sentences.append(advice)
    sentences.append(
        stability_reading(int(fit["n_best"]), int(fit["n_starts"]), unstable_incisions)
    )
    return sentences


def _who(target: str) -> str:
    return "the experts' consensus" if target == CONSENSUS else f"expert {target}"


def _outside_reason(answer: Mapping[str, Any]) -> str | None:
    """Why one answer's score would be an extrapolation for this trial, or None."""
    if answer["outside"]:
        names = ", ".join(f"{m['name']} ({m['side']})" for m in answer["outside"])
        return f"this trial lies outside the reference trials on {names}"
    return None


def _p(answer: Mapping[str, Any]) -> str:
    return f"p = {answer['permutation_p_holm']:.3f} after Holm's correction"


def unreliable_sentence(target: str, answer: Mapping[str, Any]) -> str:
    """The plain-words sentence a page shows instead of a score force does not predict."""
    whose = "the experts' consensus" if target == CONSENSUS else f"expert {target}'s"
    return (
        f"Force does not predict {whose} scores better than their average yet ({_p(answer)}; "
        f"on the reference, off by {answer['held_out_mae']:.2f} points against "
        f"{answer['baseline_mae']:.2f} for always guessing the average)."
    )


def _interval_words(answer: Mapping[str, Any]) -> str:
    level = 100 * float(answer["level"])
    return (
        f"{level:.0f} % {answer['interval_method']} interval {answer['low']:.1f} to "
        f"{answer['high']:.1f}; always guessing the average: {answer['constant_low']:.1f} to "
        f"{answer['constant_high']:.1f}"
    )


def prediction_headline(evidence: Mapping[str, Any]) -> dict[str, Any]:
    """The one predicted score a trainee sees first, or why there is none.

    ``evidence`` is a trial's answers on its reference's stored evidence
    (``services.assessment.evidence_answers.trial_answers``). The consensus is the headline only
    where it is reliable (Holm-corrected permutation p below 0.05) and the trial lies inside the
    reference; while the evidence is computed, or where it does not hold, ``shown`` is false and
    ``reason`` says why in words. ``basis`` states what the evidence measured.
    """
    answer = evidence["targets"].get(CONSENSUS)
    if evidence["state"] != "ready":
        return {"shown": False, "sentence": "No predicted score is shown yet.",
                "reason": evidence["message"]}  # fmt: skip
    if answer is None:
        reason = "the reference has too few rated trials to judge the experts' consensus"
    elif not answer["reliable"]:
        reason = unreliable_sentence(CONSENSUS, answer).rstrip(".")
    else:
        reason = _outside_reason(answer)
        if reason is not None:
            reason += ", so its predicted score would be an extrapolation"
    if reason is not None:
        return {"shown": False, "sentence": "No predicted score is shown.", "reason": reason}
    spec = evidence["prespecified"]
    unit = "each subject's trials" if evidence["unit"] == "subject" else "each trial"
    held = " (this trial by the reference learnt without its subject)" if answer["held_out"] else ""
    return {
        "shown": True,
        "score": answer["score"],
        "low": answer["low"],
        "high": answer["high"],
        "level": answer["level"],
        "sentence": (
            f"Predicted consensus score {answer['score']:.1f} of 3 ({_interval_words(answer)})"
            f"{held}."
        ),
        "basis": (
            f"The predictor fixed in advance ({spec['family'].replace('_', ' ')} on "
            f"{' and '.join(spec['features'])}), judged on the reference with {unit} held out: "
            f"off by {answer['held_out_mae']:.2f} points on average against "
            f"{answer['baseline_mae']:.2f} for always guessing the average, {_p(answer)} "
            f"({evidence['permutations']} shuffles of the scores); its intervals are "
            f"{answer['mean_width']:.1f} points wide on average, the average's "
            f"{answer['constant_mean_width']:.1f}."
        ),
        "reason": None,
    }


def expert_answers_note(evidence: Mapping[str, Any]) -> str:
    """Which experts' own scores force predicts, and, for each it does not, the sentence."""
    if evidence["state"] != "ready":
        return f"No expert's score is shown yet: {evidence['message']}."
    experts = {t: a for t, a in evidence["targets"].items() if t != CONSENSUS}
    shown = [t for t, a in experts.items() if a["reliable"]]
    sentences = [
        "Each expert's predictor learns from that expert's ratings alone, so these are not the "
        "headline."
    ]
    if shown:
        sentences.append(
            f"Force predicts the scores of {', '.join(_who(t) for t in shown)} better than their "
            "average on the reference."
        )
    beyond = [t for t in shown if _outside_reason(experts[t]) is not None]
    if beyond:
        sentences.append(
            f"For {', '.join(_who(t) for t in beyond)} this trial lies outside the reference, "
            "so those scores are extrapolations."
        )
    sentences += [unreliable_sentence(t, a) for t, a in experts.items() if not a["reliable"]]
    sentences += [
        f"Not judged for {_who(t)}: {reason}." for t, reason in evidence["skipped"].items()
    ]
    return " ".join(sentences)


def coverage_reading(check: Mapping[str, Any]) -> str:
    """One sentence on the posterior predictive check of the force envelope."""
    return (
        f"The model's synthetic profiles cover {100 * check['band_coverage']:.0f} % of the "
        f"observed mean +- SD band and {100 * check['range_coverage']:.0f} % of its min-max "
        f"envelope; the observed mean lies inside the synthetic band at "
        f"{100 * check['mean_inside']:.0f} % of samples ({check['n_synthetic']} draws)."
    )


_METRICS = (
    ("mean_force", "mean force", "{force}"),
    ("force_sd", "force SD", "{force}"),
    ("peak_force", "peak force", "{force}"),
    ("scaled_force", "scaled force (mean / peak)", "1"),
    ("mean_abs_derivative", "mean |dF/dt|", "{force}/s"),
    ("force_integral", "force integral per incision", "{force} s"),
)


def metric_rows(metrics: Mapping[str, float], unit: str) -> list[dict[str, Any]]:
    """The descriptive metrics (``ForceMetrics.to_dict()``) with their label and unit.

    Parameters
    ----------
    metrics : mapping of metric name to value, in the units of the fitted profiles
    unit : str
        "newton" or "normalised": the unit of those profiles.
    """
    if unit not in ("newton", "normalised"):
        raise FigureInputError(f"unknown force unit {unit!r}; use 'newton' or 'normalised'")
    force = "N" if unit == "newton" else "F_ref"
    return [
        {
            "name": name,
            "label": label,
            "value": float(metrics[name]),
            "unit": template.format(force=force),
        }
        for name, label, template in _METRICS
        if name in metrics
    ]
