"""The fitted force model (regime means, variances, transitions) and its JSON form."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from hmmlearn.hmm import GaussianHMM

from forceskill.analysis.force_model.profiles import InvalidSettingsError


@dataclass(frozen=True)
class ForceModelFit:
    """A fitted excision force model and how it was obtained; JSON-safe via :meth:`to_dict`.

    Regimes are ordered by mean velocity (index 0 = ``L``, last = ``U``). ``transmat[i][j]`` is
    ``P(s_t = j | s_{t-1} = i)``, so for two regimes ``q12 = transmat[0][1]`` (L to U, a sudden
    rise) and ``q21 = transmat[1][0]`` (U to L, a sudden drop).
    """

    means: tuple[float, ...]
    variances: tuple[float, ...]
    transmat: tuple[tuple[float, ...], ...]
    startprob: tuple[float, ...]
    stationary: tuple[float, ...]
    dwell_time_s: tuple[float, ...]
    occupancy: tuple[float, ...]
    loglik: float
    loglik_per_sample: float
    bic: float
    n_samples: int
    n_sequences: int
    n_starts: int
    n_best: int
    n_screened: int
    start_logliks: tuple[float, ...]
    converged: bool
    n_iter_run: int
    degenerate: bool
    messages: tuple[str, ...]
    settings: dict[str, Any] = field(default_factory=dict)

    @property
    def n_states(self) -> int:
        return len(self.means)

    @property
    def stability(self) -> float:
        """Share of starts confirmed to reach the best optimum (screened starts count as not)."""
        return self.n_best / self.n_starts

    def _require_two_regimes(self) -> None:
        if self.n_states != 2:
            raise InvalidSettingsError(
                f"the L/U parameters exist only for 2 regimes, this fit has {self.n_states}"
            )

    @property
    def v_L(self) -> float:
        self._require_two_regimes()
        return self.means[0]

    @property
    def v_U(self) -> float:
        self._require_two_regimes()
        return self.means[1]

    @property
    def sigma2_L(self) -> float:
        self._require_two_regimes()
        return self.variances[0]

    @property
    def sigma2_U(self) -> float:
        self._require_two_regimes()
        return self.variances[1]

    def parameter_vector(self) -> np.ndarray:
        """``(v_L, v_U, sigma2_L, sigma2_U, q11, q12, q21, q22)``, shape ``(8,)`` (thesis 5.5)."""
        self._require_two_regimes()
        q = self.transmat
        return np.array(
            [*self.means, *self.variances, q[0][0], q[0][1], q[1][0], q[1][1]], dtype=float
        )

    def to_hmmlearn(self) -> GaussianHMM:
        """An hmmlearn ``GaussianHMM`` holding these parameters (for scoring or decoding)."""
        model = GaussianHMM(n_components=self.n_states, covariance_type="diag", init_params="")
        model.startprob_ = np.array(self.startprob)
        model.transmat_ = np.array(self.transmat)
        model.means_ = np.array(self.means)[:, None]
        model.covars_ = np.array(self.variances)[:, None]
        return model

    def to_dict(self) -> dict[str, Any]:
        """Plain floats, ints, strings and lists only (the services store it as JSON)."""
        data = asdict(self)
        for key, value in data.items():
            if isinstance(value, tuple):
                data[key] = [list(v) if isinstance(v, tuple) else v for v in value]
        data["settings"] = dict(self.settings)
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ForceModelFit:
        """Inverse of :meth:`to_dict`."""
        values = dict(data)
        for key in ("means", "variances", "startprob", "stationary", "dwell_time_s", "occupancy"):
            values[key] = tuple(float(v) for v in values[key])
        values["start_logliks"] = tuple(float(v) for v in values["start_logliks"])
        values["transmat"] = tuple(tuple(float(v) for v in row) for row in values["transmat"])
        values["messages"] = tuple(values["messages"])
        values["settings"] = dict(values.get("settings", {}))
        return cls(**values)
