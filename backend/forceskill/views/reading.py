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
    if answer["extrapolated"]:
        return "this trial lies outside the span of the rated reference trials"
    return None


def prediction_headline(answers: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """The one predicted score a trainee sees first, or why there is none.

    The consensus answer (``ReferenceAssessment.predict``) with its interval is the headline
    only where its nested leave-one-out error beat always guessing the average and the trial
    lies inside the reference; otherwise ``shown`` is false and ``reason`` says why in words.
    ``basis`` states what the leave-one-out measured, so the number comes with its weight.
    """
    answer = answers.get(CONSENSUS)
    if answer is None:
        reason = "the reference has too few rated trials to predict the experts' consensus"
    elif not answer["beats_baseline"]:
        reason = answer["statement"]
    else:
        reason = _outside_reason(answer)
        if reason is not None:
            reason += ", so its predicted score would be an extrapolation"
    if reason is not None:
        return {"shown": False, "sentence": "No predicted score is shown.", "reason": reason}
    level = 100 * float(answer["level"])
    spearman = answer["spearman"]
    ranks = (
        "too few distinct scores to measure how well it ranks trials"
        if spearman is None
        else f"its ranking of those trials agreed with the consensus at Spearman {spearman:+.2f}"
        " (0 is chance, 1 perfect)"
    )
    return {
        "shown": True,
        "score": answer["score"],
        "low": answer["low"],
        "high": answer["high"],
        "level": answer["level"],
        "sentence": (
            f"Predicted consensus score {answer['score']:.1f} of 3 ({level:.0f} % interval "
            f"{answer['low']:.1f} to {answer['high']:.1f})."
        ),
        "basis": (
            "On the reference trials, each predicted by a reference built without it, this "
            f"predictor was off by {answer['loo_mae']:.2f} points on average against "
            f"{answer['baseline_mae']:.2f} for always guessing the average; its {level:.0f} % "
            f"interval held the consensus for {100 * answer['interval_coverage']:.0f} % of "
            f"them, and {ranks}."
        ),
        "reason": None,
    }


def expert_answers_note(answers: Mapping[str, Mapping[str, Any]]) -> str:
    """Why each expert's own prediction is folded away and why they may disagree, in words."""
    experts = {t: a for t, a in answers.items() if t != CONSENSUS}
    shown = {t: a for t, a in experts.items() if a["beats_baseline"]}
    sentences = [
        "Each expert's predictor learns from that expert's ratings alone, so these are not the "
        "headline."
    ]
    if len(shown) > 1:
        scores = [a["score"] for a in shown.values()]
        errors = [a["loo_mae"] for a in shown.values()]
        sentences.append(
            f"They range from {min(scores):.1f} to {max(scores):.1f} for this trial; on the "
            f"reference trials each was off by {min(errors):.2f} to {max(errors):.2f} points on "
            "average, so one expert's number is too uncertain to read alone."
        )
    beyond = [t for t, a in shown.items() if _outside_reason(a) is not None]
    if beyond:
        sentences.append(
            f"For {', '.join(_who(t) for t in beyond)} this trial lies outside the reference, "
            "so those scores are extrapolations."
        )
    silent = [t for t, a in experts.items() if not a["beats_baseline"]]
    if silent:
        sentences.append(
            f"Force does not predict the score of {', '.join(_who(t) for t in silent)} better "
            "than always guessing the average, so no score is shown for them."
        )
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
