"""The one meaning of "the surgeons' range" that every report states: the lowest to the highest
value among the reference's surgeon trials, with how many trials that is.

Min-max, not mean +- 2 SD: with the shipped reference's two surgeon trials an SD has one degree
of freedom and the +- 2 SD band reaches far past both trials (for abruptness -3.5 to 0.7 around
trials at -2.16 and -0.68), so it would call a trial "inside" that lies beyond every surgeon.
The range claims only what the trials show, and says when there are too few of them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

INDICATIVE_BELOW = 5  # surgeon trials: a range resting on fewer is a thin yardstick
_WORDS = ("No", "One", "Two", "Three", "Four")  # the counts below INDICATIVE_BELOW, in words


def _trials(n: int) -> str:
    return f"{n} surgeon trial{'' if n == 1 else 's'}"


@dataclass(frozen=True)
class SurgeonRange:
    """Lowest (``low``) to highest (``high``) value of ``n`` surgeon trials."""

    low: float
    high: float
    n: int

    @property
    def indicative(self) -> bool:
        return self.n < INDICATIVE_BELOW

    @property
    def definition(self) -> str:
        """What the range is, in the words every page shows."""
        return f"the lowest to the highest value of the {_trials(self.n)} in the reference"

    @property
    def caveat(self) -> str | None:
        """What a range on few surgeon trials supports, in plain words (None from 5 on)."""
        if not self.indicative:
            return None
        trials = _trials(self.n).replace(str(self.n), _WORDS[self.n], 1)
        return (
            f"{trials} {'is' if self.n == 1 else 'are'} a thin yardstick: the range only spans "
            "where they fell, so a trial outside it may still cut like a surgeon and one inside "
            "it is no proof of skill."
        )

    @property
    def statement(self) -> str:
        """The sentence a page shows once: the definition and, on few trials, the caveat."""
        return " ".join(filter(None, (f"Surgeons' range: {self.definition}.", self.caveat)))

    def contains(self, value: float) -> bool:
        return self.low <= value <= self.high

    def to_dict(self) -> dict[str, Any]:
        return {
            "low": self.low,
            "high": self.high,
            "n": self.n,
            "definition": self.definition,
            "caveat": self.caveat,
            "statement": self.statement,
            "indicative": self.indicative,
        }


def surgeon_range(values: Sequence[float] | np.ndarray) -> SurgeonRange | None:
    """The surgeons' range of one quantity from its surgeon trials' values (None without any)."""
    array = np.asarray(values, dtype=float).ravel()
    if array.size == 0:
        return None
    return SurgeonRange(float(array.min()), float(array.max()), int(array.size))
