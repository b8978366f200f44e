"""Pairing frames with poses (or colour with depth) by node id or by nearest time stamp.

Stamp matching is one-to-one and greedy in order of increasing time difference, the rule of
the TUM RGB-D benchmark's ``associate.py``: the closest pair is taken first, and no stamp is
used twice. Pairs further apart than the tolerance are not made. Results are index arrays
(int64, -1 = no partner), so callers count and report what was left out.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np

__all__ = ["match_ids", "match_stamps", "natural_key"]


def match_stamps(queries: np.ndarray, targets: np.ndarray, tolerance: float) -> np.ndarray:
    """For each query stamp (seconds), the index of its target stamp, or -1.

    One-to-one, closest pairs first; ``|query - target| <= tolerance`` seconds. Ties are
    broken by query, then target index, so the result does not depend on sort stability.
    """
    queries = np.asarray(queries, np.float64).reshape(-1)
    targets = np.asarray(targets, np.float64).reshape(-1)
    result = np.full(len(queries), -1, np.int64)
    if not len(queries) or not len(targets):
        return result
    order = np.argsort(targets, kind="stable")
    sorted_targets = targets[order]
    # Candidate pairs: every target within the tolerance window of each query.
    lo = np.searchsorted(sorted_targets, queries - tolerance, side="left")
    hi = np.searchsorted(sorted_targets, queries + tolerance, side="right")
    counts = hi - lo
    query_index = np.repeat(np.arange(len(queries)), counts)
    offsets = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    target_sorted_index = np.repeat(lo, counts) + offsets
    target_index = order[target_sorted_index]
    gaps = np.abs(queries[query_index] - targets[target_index])
    within = gaps <= tolerance
    query_index, target_index, gaps = query_index[within], target_index[within], gaps[within]
    taken = np.zeros(len(targets), bool)
    for k in np.lexsort((target_index, query_index, gaps)):
        q, t = query_index[k], target_index[k]
        if result[q] < 0 and not taken[t]:
            result[q], taken[t] = t, True
    return result


def match_ids(queries: Sequence[int], targets: Sequence[int]) -> np.ndarray:
    """For each query id, the index of the equal target id (the first one), or -1."""
    first: dict[int, int] = {}
    for index, value in enumerate(targets):
        first.setdefault(int(value), index)
    return np.array([first.get(int(value), -1) for value in queries], np.int64)


def natural_key(text: str) -> tuple[tuple[int, float | str], ...]:
    """Sort key that orders embedded numbers by value (``frame-2`` before ``frame-10``)."""
    parts = re.split(r"(\d+(?:\.\d+)?)", text)
    key: list[tuple[int, float | str]] = []
    for part in parts:
        if not part:
            continue
        try:
            key.append((0, float(part)))
        except ValueError:
            key.append((1, part))
    return tuple(key)
