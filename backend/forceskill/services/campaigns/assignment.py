"""Who rates what, and in which order: a balanced assignment and per-rater shuffles from a seed.

Pure functions of the campaign's recorded seed, so an assignment can be redone and checked.
"""

from __future__ import annotations

import numpy as np

ALIAS_LETTERS = "ACEFHJKLMNPRTUVWXY"
"""Letters of an alias (no look-alikes of digits: B, D, G, I, O, Q, S, Z)."""


def balanced_assignment(n_items: int, n_raters: int, per_item: int, seed: int) -> list[list[int]]:
    """For each item, the ``per_item`` rater indices that rate it.

    Items are taken in a seeded random order; each goes to the raters with the fewest items so
    far (ties broken by a seeded random rank), so raters' loads differ by at most one and every
    rater rates every item when ``per_item == n_raters`` (fully crossed).
    """
    rng = np.random.default_rng([seed, 1])
    load = np.zeros(n_raters, dtype=int)
    chosen: list[list[int]] = [[] for _ in range(n_items)]
    for item in rng.permutation(n_items):
        rank = rng.permutation(n_raters)
        order = np.lexsort((rank, load))
        picked = sorted(int(r) for r in order[:per_item])
        load[picked] += 1
        chosen[int(item)] = picked
    return chosen


def item_order(n_items: int, seed: int) -> list[int]:
    """The order the campaign's items are stored in (so their ids follow no trial order)."""
    return [int(i) for i in np.random.default_rng([seed, 4]).permutation(n_items)]


def rater_order(n_assigned: int, seed: int, rater_id: int) -> list[int]:
    """A rater's queue: a permutation of their assigned items, seeded by (seed, rater id)."""
    return [int(i) for i in np.random.default_rng([seed, 2, rater_id]).permutation(n_assigned)]


def aliases(n_items: int, seed: int) -> list[str]:
    """Distinct aliases like ``K7-RM4`` for the items, from the seed (they say nothing of the
    trial, and a rater cannot tell the campaign's order from them)."""
    rng = np.random.default_rng([seed, 3])
    made: list[str] = []
    taken: set[str] = set()
    while len(made) < n_items:
        letters = rng.choice(list(ALIAS_LETTERS), size=4)
        digits = rng.integers(2, 10, size=2)
        alias = f"{letters[0]}{digits[0]}-{letters[1]}{letters[2]}{digits[1]}{letters[3]}"
        if alias not in taken:
            taken.add(alias)
            made.append(alias)
    return made
