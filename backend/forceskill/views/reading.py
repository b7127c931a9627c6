"""A fitted force model in plain words (thesis 5.3-5.5): levels, how often force drops, fit quality.

In the Maxwell body (5.1) a blade held at a constant virtual velocity ``v`` settles at the force
``eta * v``, so the two velocity regimes are two force levels: ``L`` (lower) and ``U`` (upper).
The stationary distribution says how much of the time each level is held; the mean dwell time in
``U`` is how long the upper level lasts before force drops.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from forceskill.views.style import FigureInputError

STABLE_SHARE = 0.5  # a fit is stable when at least half of the starts reach its optimum


def _force(value: float, unit: str) -> str:
    return f"{value:.2f} N" if unit == "newton" else f"{value:.2f} F_ref"


def model_reading(
    fit: Mapping[str, Any], *, damping: float, force_scale: float, unit: str
) -> list[str]:
    """Sentences describing a two-regime fit.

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
    q = fit["transmat"]
    upper, lower = (damping * v * force_scale for v in (means[1], means[0]))
    sentences = [
        f"Holds the upper force level (about {_force(upper, unit)}) {100 * stationary[1]:.0f} % "
        f"of the time and the lower level (about {_force(lower, unit)}) "
        f"{100 * stationary[0]:.0f} % of the time.",
        f"Force drops on average every {dwell[1]:.1f} s; a drop lasts about {dwell[0]:.1f} s "
        "before force rises again.",
        f"Each sample, the chance of a sudden drop is {100 * q[1][0]:.1f} % and of a sudden rise "
        f"{100 * q[0][1]:.1f} %.",
    ]
    n_best, n_starts = int(fit["n_best"]), int(fit["n_starts"])
    stable = n_best >= STABLE_SHARE * n_starts
    agreement = "a stable fit" if stable else "an unstable fit: check the data before trusting it"
    sentences.append(f"{n_best} of {n_starts} starts reached the best optimum ({agreement}).")
    return sentences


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
