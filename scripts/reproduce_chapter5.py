"""Measure the thesis' chapter 5 claims on the shipped cohort (the numbers in docs/reproduction.md).

Prints JSON: rater agreement (Table A.1 as shipped, and with subject I's expert-A score 2), the
Spearman correlations of each expert's scores with the force-model parameters against the
critical value 0.446 (N = 15), single-start hmmlearn fits of H and J against our multi-start
optimum, and the nested leave-one-out record of every expert and the consensus.

Run: ``python3 scripts/reproduce_chapter5.py`` (about a minute on two cores).
"""

from __future__ import annotations

import json
import logging

import numpy as np
from hmmlearn.hmm import GaussianHMM
from scipy import stats
from threadpoolctl import threadpool_limits

from forceskill.analysis.experts import intraclass_correlations
from forceskill.analysis.features import PARAMETER_NAMES
from forceskill.analysis.force_model import fit_force_model
from forceskill.analysis.maxwell import virtual_velocity
from forceskill.analysis.pipeline import build_reference
from forceskill.reference_data import EXPERTS, load_trials

CRITICAL_RHO = 0.446  # thesis 5.5, N = 15, two-sided 0.05 [172]
PUBLISHED_CORRELATIONS = {
    "B": ("v_L", "sigma2_L", "q11", "q22"),
    "C": ("sigma2_U", "q22"),
    "D": ("sigma2_U", "q22"),
}


def agreement() -> dict[str, float]:
    trials = [t for t in load_trials() if all(t.scores[e] is not None for e in EXPERTS)]
    table = np.array([[t.scores[e] for e in EXPERTS] for t in trials], dtype=float)
    as_shipped = next(f for f in intraclass_correlations(table) if f.form == "ICC2")
    i = [t.label for t in trials].index("I")
    table[i, EXPERTS.index("A")] = 2.0
    notebook = next(f for f in intraclass_correlations(table) if f.form == "ICC2")
    return {
        "n_trials": len(trials),
        "icc2_table_a1": as_shipped.icc,
        "icc2_table_a1_ci": [as_shipped.ci_low, as_shipped.ci_high],
        "icc2_subject_i_expert_a_2": notebook.icc,
    }


def correlations(reference) -> dict[str, dict[str, float]]:
    parameters = np.array(reference.parameters)
    result = {}
    for expert in EXPERTS:
        scores = reference.scores[expert]
        rated = [i for i, s in enumerate(scores) if s is not None]
        y = np.array([scores[i] for i in rated], dtype=float)
        result[expert] = {
            name: float(stats.spearmanr(parameters[rated, j], y).statistic)
            for j, name in enumerate(PARAMETER_NAMES)
        }
    return result


def single_starts(labels=("H", "J"), seeds=range(10)) -> dict[str, dict[str, float]]:
    trials = {t.label: t for t in load_trials()}
    out = {}
    for label in labels:
        profiles = trials[label].profiles
        v = virtual_velocity(profiles[:, :120], 1 / 30)
        x, lengths = v.reshape(-1, 1), [v.shape[1]] * v.shape[0]
        ours = fit_force_model(profiles).loglik
        gaps = [
            ours - GaussianHMM(n_components=2, random_state=s).fit(x, lengths).score(x, lengths)
            for s in seeds
        ]
        out[label] = {"ours": ours, "gap_min": min(gaps), "gap_max": max(gaps), "n": len(gaps)}
    return out


def main() -> None:
    logging.getLogger("hmmlearn").setLevel(logging.ERROR)
    with threadpool_limits(limits=1):
        reference = build_reference(load_trials())
        rho = correlations(reference)
        report = {
            "agreement": agreement(),
            "spearman": rho,
            "published_significant": {
                expert: {name: rho[expert][name] for name in names}
                for expert, names in PUBLISHED_CORRELATIONS.items()
            },
            "significant_here": {
                expert: [n for n, r in values.items() if abs(r) >= CRITICAL_RHO]
                for expert, values in rho.items()
            },
            "single_start_gaps": single_starts(),
            "explained_variance_ratio": list(reference.transform.explained_variance_ratio),
            "assessment": {t: r.to_dict() for t, r in reference.assessment.records.items()},
        }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
