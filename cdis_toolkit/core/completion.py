"""Completion: superpoints no frame sees take the instance of their neighbours.

The final vote (Eq. 7) can only label superpoints that some frame associated with a mask.
Parts of an object that no frame of the scan sees well enough (the side facing a corner,
the top of a tall cabinet, a face seen only at grazing angles where the sensor gives no
depth) stay unlabelled, and cap the IoU of the object however good the masks are. This step
(not in the paper; see docs/method.md) gives such a superpoint the instance of the
superpoints around it:

- *unseen*: the superpoint never had ``min_visible_vertices`` visible vertices in any frame
  (seen superpoints that no mask claimed are left alone: the camera saw them unmasked);
- *neighbours*: with the mesh's faces, two superpoints touch where a mesh edge joins a
  vertex of one to a vertex of the other, and the faces along such edges weigh the contact
  (:func:`adjacent_superpoints`; a superpoint that no edge joins to another, a separate
  part of the mesh, has no neighbours and stays unlabelled); without faces (a point cloud,
  or ``completion_faces`` off), they touch when vertices of both fall in one cell of a grid
  of ``completion_cell`` metres (two grids, offset by half a cell), and the number of
  shared cells weighs it (:func:`touching_superpoints`). Distance cannot tell an object's
  hidden bottom from the floor it stands on (both lie in one plane) nor a panel's back from
  the wall behind it; the mesh's edges can, wherever the two are separate surfaces;
- *vote*: over its touching neighbours, each labelled one votes for its instance, each seen
  unlabelled one (a wall, the floor) for "no instance"; unseen unlabelled ones abstain. The
  superpoint takes the instance with the most weight when that is at least half of all
  weight; ties go to the lower instance. Rounds repeat so that labels spread across unseen
  regions larger than one superpoint, until nothing changes.

Pure and deterministic: sorts and sparse products, no order-dependent iteration.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = ["adjacent_superpoints", "complete_unseen", "touching_superpoints"]

_MAX_ROUNDS = 64
"""Bound on the propagation rounds (a round labels at least one superpoint or stops)."""
_DENSE_CELLS = 1 << 26
"""Grids up to this many cells mark the wanted cells in a dense table (else a sort)."""


def touching_superpoints(vertices: np.ndarray, superpoints: np.ndarray, num_superpoints: int,
                         cell: float, among: np.ndarray | None = None) -> sp.csr_matrix:
    """Symmetric S x S contact weights (int64): grid cells shared by two superpoints.

    ``vertices`` float Nx3 metres, ``superpoints`` int64 per vertex, ``cell`` metres. Two
    grids, the second offset by half a cell, so that a contact across a cell border counts.
    ``among`` (bool per superpoint): only the contacts of these superpoints are needed;
    the others may be missing (the cells without a vertex of theirs are skipped, for speed).
    """
    points = np.asarray(vertices, np.float64) / cell
    low = np.floor(points.min(axis=0)) - 1.0
    span = (np.floor(points.max(axis=0)) - low + 2).astype(np.int64)
    wanted = None if among is None else np.asarray(among, bool)[superpoints]
    total = sp.csr_matrix((num_superpoints, num_superpoints), dtype=np.int64)
    for shift in (0.0, 0.5):
        grid = (np.floor(points + shift) - low).astype(np.int64)
        key = (grid[:, 0] * span[1] + grid[:, 1]) * span[2] + grid[:, 2]
        segment = superpoints
        if wanted is not None:
            if int(span.prod()) <= _DENSE_CELLS:
                marked = np.zeros(int(span.prod()), dtype=bool)
                marked[key[wanted]] = True
                inside = marked[key]
            else:
                inside = np.isin(key, key[wanted])
            key, segment = key[inside], superpoints[inside]
        pairs = np.unique(key * num_superpoints + segment)
        _, cell_index = np.unique(pairs // num_superpoints, return_inverse=True)
        members = sp.csr_matrix((np.ones(len(pairs), np.int64),
                                 (cell_index, pairs % num_superpoints)),
                                shape=(int(cell_index.max()) + 1 if len(pairs) else 0,
                                       num_superpoints))
        total = total + (members.T @ members).tocsr()
    total.setdiag(0)
    total.eliminate_zeros()
    return total.tocsr()


def adjacent_superpoints(faces: np.ndarray, superpoints: np.ndarray, num_superpoints: int,
                         among: np.ndarray | None = None) -> sp.csr_matrix:
    """Symmetric S x S contact weights (int64): the face edges that join two superpoints.

    ``faces`` int Fx3 vertex indices (triangles), ``superpoints`` int64 per vertex. An edge
    counts once for each face it borders (twice inside the mesh, once on its border).
    ``among`` (bool per superpoint): only the contacts of these superpoints are needed;
    the others are left out (for speed).
    """
    corners = superpoints[np.asarray(faces).reshape(-1, 3)]
    a = corners.ravel()
    b = corners[:, [1, 2, 0]].ravel()
    across = a != b
    if among is not None:
        wanted = np.asarray(among, bool)
        across &= wanted[a] | wanted[b]
    a, b = a[across], b[across]
    ones = np.ones(2 * len(a), np.int64)
    total = sp.csr_matrix((ones, (np.concatenate([a, b]), np.concatenate([b, a]))),
                          shape=(num_superpoints, num_superpoints))
    total.sum_duplicates()
    return total


def complete_unseen(superpoint_instances: np.ndarray, seen: np.ndarray,
                    contacts: sp.csr_matrix, num_instances: int) -> np.ndarray:
    """The instance per superpoint (int64, -1 = none) after completion (module docstring).

    ``superpoint_instances`` int per superpoint from the final vote; ``seen`` bool per
    superpoint; ``contacts`` from :func:`touching_superpoints`.
    """
    instances = np.asarray(superpoint_instances, np.int64).copy()
    candidate = (instances < 0) & ~np.asarray(seen, bool)
    none = num_instances  # the vote column of "no instance"
    contacts = contacts.tocsr()
    for _ in range(_MAX_ROUNDS):
        todo = np.flatnonzero(candidate & (instances < 0))
        if not todo.size:
            break
        voting = ~(candidate & (instances < 0))
        column = np.where(instances >= 0, instances, none)
        voters = np.flatnonzero(voting)
        ballot = sp.csr_matrix((np.ones(len(voters), np.int64), (voters, column[voters])),
                               shape=(len(instances), num_instances + 1))
        votes = (contacts[todo] @ ballot).toarray()
        weight = votes.sum(axis=1)
        best = votes[:, :num_instances].argmax(axis=1) if num_instances else np.zeros(
            len(todo), np.int64)
        top = votes[np.arange(len(todo)), best] if num_instances else np.zeros(len(todo))
        accepted = (weight > 0) & (top > 0) & (2 * top >= weight)
        if not accepted.any():
            break
        instances[todo[accepted]] = best[accepted]
    return instances
