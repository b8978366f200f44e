"""Stage 3 of CDIS: consolidation of overlapping instances, then the final superpoint vote.

For every pair of instances with

    IoMin_3D(u, v) = |S_u and S_v| / min(|S_u|, |S_v|) > tau_IoMin3D                 (Eq. 5)

the temporal co-occurrence over the frames T_u, T_v where each is observed (has a mask)

    CO(u, v) = |T_u and T_v| / min(|T_u|, |T_v|)                                     (Eq. 6)

decides: CO > tau_co means both were seen side by side, so they are distinct objects and
the shared superpoints are removed from the larger set; otherwise they are one object seen
at different times and are merged (counts and frames summed). This repeats until no pair
exceeds tau_IoMin3D. Finally every superpoint goes to the instance it was associated with
most often across all frames (Eq. 7); ties go to the lower instance.

Order (a choice the paper leaves open): each round takes the qualifying pairs by IoMin
descending (then by index) and acts on a pair only when neither instance was changed
earlier in the round; the others wait for the next round, which sees the updated sets.
With ``defer_share`` s > 0, a merge whose CO lies in (s x tau_co, tau_co] (seen side by
side fairly often, yet under the threshold) also waits while any other pair qualifies: the
clear merges and the splits first change the sets and frames it is judged on (a wall
gathered from the identities of its stretches of frames co-occurs with the poster on it
more than any one of them). Each round merges (fewer instances) or shrinks sets, so the
loop ends.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from cdis_toolkit.core.merging import (
    consistent_counts,
    indicator,
    join_pairs,
    overlapping_pairs,
    set_sizes,
    superpoint_sets,
)

__all__ = ["Consolidated", "best_other_counts", "consolidate", "honour_splits", "vote",
           "vote_strength"]


@dataclass(frozen=True)
class Consolidated:
    """Instances after stage 3.

    ``counts`` CSR (instances x superpoints, int64): association counts, with the entries
    removed by splits zeroed; ``presence`` CSR (instances x frames, 0/1);
    ``instance_of_identity`` int64: which instance each stage-2 identity ended in;
    ``removed`` CSR (instances x superpoints, 0/1): where a split took a superpoint from the
    larger instance of a pair (None when not recorded).
    """

    counts: sp.csr_matrix
    presence: sp.csr_matrix
    instance_of_identity: np.ndarray
    rounds: int
    merges: int
    splits: int
    removed: sp.csr_matrix | None = None


def _rowwise_dot(a: sp.csr_matrix, b: sp.csr_matrix, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """sum_k a[x_i, k] * b[y_i, k] for every i."""
    if len(x) == 0:
        return np.zeros(0, dtype=np.int64)
    return np.asarray(a[x].multiply(b[y]).sum(axis=1)).ravel().astype(np.int64)


def _round(sets: sp.csr_matrix, presence: sp.csr_matrix, weights: np.ndarray, tau_iomin: float,
           tau_co: float, defer_share: float = 0.0
           ) -> tuple[list[tuple[int, int]], list[tuple[int, int]]]:
    """One round: the merges (x, y) and splits (larger, other) to apply; merges with CO in
    (``defer_share`` x tau_co, tau_co] wait while another pair qualifies."""
    size = set_sizes(sets, weights)
    x, y, shared = overlapping_pairs(sets, weights)
    iomin = shared / np.maximum(np.minimum(size[x], size[y]), 1)
    qualifying = iomin > tau_iomin
    x, y, iomin = x[qualifying], y[qualifying], iomin[qualifying]
    if len(x) == 0:
        return [], []
    order = np.lexsort((y, x, -iomin))
    x, y = x[order], y[order]
    frames = np.asarray(presence.sum(axis=1)).ravel().astype(np.int64)
    together = _rowwise_dot(presence, presence, x, y)
    co = together / np.maximum(np.minimum(frames[x], frames[y]), 1)
    if defer_share > 0:
        doubtful = (co <= tau_co) & (co > defer_share * tau_co)
        if not doubtful.all():
            x, y, co = x[~doubtful], y[~doubtful], co[~doubtful]
    touched = np.zeros(sets.shape[0], dtype=bool)
    merges: list[tuple[int, int]] = []
    splits: list[tuple[int, int]] = []
    for a, b, c in zip(x.tolist(), y.tolist(), co.tolist(), strict=True):
        if touched[a] or touched[b]:
            continue
        touched[a] = touched[b] = True
        if c > tau_co:
            larger, other = (b, a) if size[b] > size[a] else (a, b)
            splits.append((larger, other))
        else:
            merges.append((a, b))
    return merges, splits


def _split_mask(sets: sp.csr_matrix, splits: list[tuple[int, int]]) -> sp.csr_matrix:
    """0/1 (instances x superpoints): the superpoints each split takes from its larger side."""
    if not splits:
        return sp.csr_matrix(sets.shape, dtype=np.int64)
    larger = np.array([pair[0] for pair in splits], dtype=np.int64)
    other = np.array([pair[1] for pair in splits], dtype=np.int64)
    shared = sets[larger].multiply(sets[other]).tocoo()
    mask = sp.csr_matrix((np.ones(shared.nnz, dtype=np.int64),
                          (larger[shared.row], shared.col)), shape=sets.shape)
    mask.data[:] = 1
    return mask


def _apply_splits(counts: sp.csr_matrix, mask: sp.csr_matrix) -> sp.csr_matrix:
    """Zero the counts where ``mask`` (from :func:`_split_mask`) is set."""
    if mask.nnz == 0:
        return counts
    result = (counts - counts.multiply(mask)).tocsr()
    result.eliminate_zeros()
    return result


def _merged_consistent(filtered: sp.csr_matrix, counts: sp.csr_matrix, presence: sp.csr_matrix,
                       merged: np.ndarray, seen: tuple[np.ndarray, np.ndarray],
                       min_ratio: float) -> sp.csr_matrix:
    """``filtered`` with the rows of ``merged`` instances replaced by their summed
    ``counts`` through the consistency rule (rows spliced as arrays: the instances that
    merged in a round are few)."""
    rows = np.flatnonzero(merged)
    if len(rows) == 0:
        return filtered
    fresh = consistent_counts(counts[rows], presence[rows], seen[0], seen[1], min_ratio)
    filtered = filtered.tocsr()
    filtered.sort_indices()
    old_lengths = np.diff(filtered.indptr)
    old_rows = np.repeat(np.arange(filtered.shape[0]), old_lengths)
    kept = ~merged[old_rows]
    new_rows = rows[np.repeat(np.arange(len(rows)), np.diff(fresh.indptr))]
    row = np.concatenate([old_rows[kept], new_rows])
    order = np.argsort(row, kind="stable")  # each row's columns stay sorted
    lengths = np.bincount(row, minlength=filtered.shape[0])
    indptr = np.zeros(filtered.shape[0] + 1, dtype=np.int64)
    np.cumsum(lengths, out=indptr[1:])
    indices = np.concatenate([filtered.indices[kept], fresh.indices])[order]
    data = np.concatenate([filtered.data[kept], fresh.data.astype(filtered.dtype)])[order]
    return sp.csr_matrix((data, indices, indptr), shape=filtered.shape)


def consolidate(counts: sp.csr_matrix, presence: sp.csr_matrix, weights: np.ndarray,
                tau_iomin3d: float, tau_co: float, min_support: int,
                seen: tuple[np.ndarray, np.ndarray] | None = None,
                min_ratio: float = 0.0, defer_share: float = 0.0) -> Consolidated:
    """Stage 3 over instances with association ``counts`` and frame ``presence``;
    ``weights`` vertices per superpoint (set sizes count vertices, as in stage 2).

    With ``seen`` (frame, superpoint pairs sorted by frame) and ``min_ratio`` > 0, the sets
    keep the consistency rule of stage 2
    (:func:`~cdis_toolkit.core.merging.consistent_counts`) as instances merge: an instance
    that took in a short-lived identity (a mask that joined a picture and its wall in two
    frames) does not carry that identity's stray claims in its set. The rule is applied to
    the input once, then to each merged instance's summed ``counts`` (the others keep
    their frames, and a split only removes entries, so their sets stay consistent).
    ``defer_share`` > 0: doubtful merges wait for the clear ones (module docstring).
    """
    counts = counts.tocsr()
    presence = presence.tocsr()
    num = counts.shape[0]
    instance_of_identity = np.arange(num, dtype=np.int64)
    rounds = merges_total = splits_total = 0
    removed = sp.csr_matrix(counts.shape, dtype=np.int64)
    rule = seen if min_ratio > 0 else None
    # the counts the sets are taken from: ``counts`` itself, or through the consistency rule
    # (the pipeline's identities pass it already; the rule is idempotent)
    filtered = counts if rule is None else consistent_counts(counts, presence, *rule, min_ratio)
    while True:
        sets = superpoint_sets(filtered, min_support)
        merges, splits = _round(sets, presence, weights, tau_iomin3d, tau_co, defer_share)
        if not merges and not splits:
            break
        rounds += 1
        mask = _split_mask(sets, splits)
        counts = _apply_splits(counts, mask)
        filtered = counts if rule is None else _apply_splits(filtered, mask)
        removed = (removed + mask).tocsr()
        if merges:
            a = np.array([pair[0] for pair in merges], dtype=np.int64)
            b = np.array([pair[1] for pair in merges], dtype=np.int64)
            groups, num = join_pairs(counts.shape[0], a, b)
            to_group = indicator(groups, num)
            counts = (to_group @ counts).tocsr()
            presence = (to_group @ presence).tocsr()
            presence.data[:] = 1
            removed = (to_group @ removed).tocsr()
            instance_of_identity = groups[instance_of_identity]
            filtered = counts if rule is None else _merged_consistent(
                (to_group @ filtered).tocsr(), counts, presence,
                np.bincount(groups, minlength=num) > 1, rule, min_ratio)
        merges_total += len(merges)
        splits_total += len(splits)
    removed.data[:] = 1
    return Consolidated(counts, presence, instance_of_identity, rounds, merges_total,
                        splits_total, removed)


def best_other_counts(counts: sp.csr_matrix, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """For each (row, col): the largest count in column ``col`` of any row but ``row``
    (int64; 0 where there is none)."""
    coo = counts.tocoo()
    order = np.lexsort((coo.row, -coo.data, coo.col))  # per column: largest first
    col, row, data = coo.col[order], coo.row[order], coo.data[order]
    num = counts.shape[1]
    start = np.searchsorted(col, np.arange(num))
    length = np.bincount(col, minlength=num)
    has1, has2 = length >= 1, length >= 2
    top_row = np.where(has1, row[np.minimum(start, len(row) - 1)] if len(row) else -1, -1)
    top = np.where(has1, data[np.minimum(start, len(data) - 1)] if len(data) else 0, 0)
    second = np.where(has2, data[np.minimum(start + 1, len(data) - 1)] if len(data) else 0, 0)
    return np.where(top_row[cols] == rows, second[cols], top[cols]).astype(np.int64)


def honour_splits(instance_counts: sp.csr_matrix, removed: sp.csr_matrix,
                  seen_frames: np.ndarray, min_share: float) -> sp.csr_matrix:
    """Drop the vote of the larger instance of a split where the split is well supported.

    ``instance_counts`` (instances x superpoints): associations, as the vote counts them;
    ``removed`` (0/1, same shape) from :func:`consolidate`; ``seen_frames`` per superpoint:
    frames that see it. Where a split took superpoint s from instance L, L's count on s is
    dropped when another instance claimed s in at least ``min_share`` of the frames that
    see it (a distinct object seen beside L, such as a picture on a wall); otherwise L keeps
    it (the other side is a fragment the segmenter produced in a few frames). ``min_share``
    0 = off (the vote ignores splits).
    """
    counts = instance_counts.tocsr()
    if min_share <= 0 or removed is None or removed.nnz == 0:
        return counts
    marked = removed.tocoo()
    if counts.shape[0] == 0:
        return counts
    taken = np.asarray(counts[marked.row, marked.col]).ravel()
    best_other = best_other_counts(counts, marked.row, marked.col)
    drop = (taken > 0) & (best_other > 0) & (best_other >= min_share * seen_frames[marked.col])
    if not drop.any():
        return counts
    mask = sp.csr_matrix((np.ones(int(drop.sum()), dtype=np.int64),
                          (marked.row[drop], marked.col[drop])), shape=counts.shape)
    result = (counts - counts.multiply(mask)).tocsr()
    result.eliminate_zeros()
    return result


def vote(track_counts: sp.csr_matrix, instance_of_track: np.ndarray, num_instances: int,
         min_support: int, strength: sp.csr_matrix | None = None
         ) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 7: the instance of every superpoint (int64, -1 = none) and its vote count.

    ``track_counts`` (tracks x superpoints): frames in which each track was associated with
    each superpoint; ``instance_of_track`` maps tracks to final instances. A superpoint goes
    to the instance it was associated with most often across all frames, counting the
    associations of all its tracks, whether or not a split removed the superpoint from the
    instance's set (the set decides the merges and splits; the majority decides the label,
    so a sub-part that the segmenter split off in a few frames stays with its object).
    Instances with fewer than ``min_support`` associations do not vote; ties go to the
    lower instance index. With ``strength`` (instances x superpoints, float; see
    :func:`vote_strength`), the eligible instance of the largest strength wins instead of
    the one of the largest count; the vote count returned is still its count.
    """
    counts = (indicator(instance_of_track, num_instances) @ track_counts).tocoo()
    num_superpoints = counts.shape[1]
    eligible = counts.data >= max(1, min_support)
    rows = counts.row[eligible].astype(np.int64)
    cols = counts.col[eligible].astype(np.int64)
    data = counts.data[eligible].astype(np.int64)
    key = data if strength is None else np.asarray(strength.tocsr()[rows, cols]).ravel()
    winner = np.full(num_superpoints, -1, dtype=np.int64)
    votes = np.zeros(num_superpoints, dtype=np.int64)
    if len(rows) == 0:
        return winner, votes
    order = np.lexsort((rows, -key, cols))
    cols_sorted = cols[order]
    first = np.ones(len(order), dtype=bool)
    first[1:] = cols_sorted[1:] != cols_sorted[:-1]
    chosen = order[first]
    winner[cols[chosen]] = rows[chosen]
    votes[cols[chosen]] = data[chosen]
    return winner, votes


def vote_strength(counts: sp.csr_matrix, chances: np.ndarray, power: float) -> sp.csr_matrix:
    """C[u, s] x (C[u, s] / chances)^``power`` for every stored entry of ``counts``
    (instances x superpoints, CSR with sorted indices), where ``chances`` (one per stored
    entry) are the frames in which u has a mask and s is seen
    (:func:`~cdis_toolkit.core.merging.opportunities`): float64 CSR of the same pattern.
    An instance that claims a superpoint whenever it has the chance (a picture's own masks)
    outweighs one that claims it in a few of its many frames (the wall, through the masks
    that joined the picture to it), unless it claimed it far less often. ``power`` 0 = the
    plain count."""
    data = counts.data.astype(np.float64)
    if power != 0:
        data = data * (data / np.maximum(chances, 1)) ** power
    return sp.csr_matrix((data, counts.indices, counts.indptr), shape=counts.shape)
