"""Superpoint visibility and the per-frame association A_t(s) of superpoints with masks.

A mesh vertex is visible in frame t where it projects inside the image in front of the
camera onto a pixel with valid depth and |z - D_t| <= ``visibility_tolerance``. The visible
vertices of superpoint s form its footprint Pi_t(s); s is associated with the mask that
covers the largest share of the footprint (Eq. 3; equations are numbered as in
docs/method.md):

    A_t(s) = argmax_u |Pi_t(s) and {M_t = u}| / |Pi_t(s)|

only when at least ``min_visible_vertices`` vertices of s are visible and the winning share
is at least ``association_share`` (pixels without a mask count in the denominator, so a
superpoint that is mostly unmasked in a frame stays unassociated there). Ties go to the
lower mask id. One numba pass over frames x vertices does projection, depth test and the
footprint counts, superpoint by superpoint, skipping superpoints whose bounding sphere lies
outside the view frustum; ranges of frames run on threads (:mod:`~cdis_toolkit.core.chunks`),
each writing only its own rows, so the result does not depend on the thread count.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from cdis_toolkit.core.chunks import for_chunks
from cdis_toolkit.core.labels import FrameLabels
from cdis_toolkit.core.params import CdisParams
from cdis_toolkit.scene import Intrinsics

__all__ = ["Associations", "associate_superpoints"]

_BATCH_CELLS = 1 << 22
"""Frames are processed in batches of at most this many (frame, superpoint) cells."""


@dataclass(frozen=True)
class Associations:
    """Every (frame, superpoint, mask) association, sorted by frame then superpoint.

    ``frame``, ``superpoint`` int64; ``slot`` int64: the mask's slot (see
    :class:`~cdis_toolkit.core.labels.FrameLabels`); ``share`` float32: the winning share of
    the footprint. ``seen_frame``/``seen_superpoint`` (int64, sorted by frame then
    superpoint): every (frame, superpoint) where the superpoint had at least
    ``min_visible_vertices`` visible vertices, associated or not.
    """

    frame: np.ndarray
    superpoint: np.ndarray
    slot: np.ndarray
    share: np.ndarray
    seen_frame: np.ndarray
    seen_superpoint: np.ndarray

    def __len__(self) -> int:
        return len(self.frame)


@numba.njit(cache=True, nogil=True)
def _footprints(vertices: np.ndarray, first_vertex: np.ndarray, centres: np.ndarray,
                radii: np.ndarray, depths: np.ndarray, labels: np.ndarray, lut: np.ndarray,
                raw_offsets: np.ndarray, max_masks: int, world_to_camera: np.ndarray,
                frames: np.ndarray, tolerance: float, fx: float, fy: float, cx: float,
                cy: float, first: int, last: int, best_label: np.ndarray,
                best_count: np.ndarray, visible: np.ndarray) -> None:  # pragma: no cover
    """Rows ``first..last-1`` (of ``frames``) of the three int32 batch x S outputs."""
    height, width = depths.shape[1], depths.shape[2]
    num_superpoints = len(first_vertex) - 1
    # frustum side planes through the camera centre (pixel centres -0.5 .. size - 0.5)
    nl = np.array([fx, 0.0, cx + 0.5]) / np.sqrt(fx * fx + (cx + 0.5) ** 2)
    nr = np.array([-fx, 0.0, width - 0.5 - cx]) / np.sqrt(fx * fx + (width - 0.5 - cx) ** 2)
    nt = np.array([0.0, fy, cy + 0.5]) / np.sqrt(fy * fy + (cy + 0.5) ** 2)
    nb = np.array([0.0, -fy, height - 0.5 - cy]) / np.sqrt(fy * fy + (height - 0.5 - cy) ** 2)
    for b in range(first, last):
        t = frames[b]
        m = world_to_camera[t]
        raw0 = raw_offsets[t]
        raw_n = raw_offsets[t + 1] - raw0
        counts = np.zeros(max_masks + 1, dtype=np.int32)
        touched = np.empty(max_masks + 1, dtype=np.int64)
        for s in range(num_superpoints):
            # cull superpoints whose bounding sphere lies outside the view frustum
            gx, gy, gz = centres[s, 0], centres[s, 1], centres[s, 2]
            qx = m[0, 0] * gx + m[0, 1] * gy + m[0, 2] * gz + m[0, 3]
            qy = m[1, 0] * gx + m[1, 1] * gy + m[1, 2] * gz + m[1, 3]
            qz = m[2, 0] * gx + m[2, 1] * gy + m[2, 2] * gz + m[2, 3]
            r = radii[s]
            if (qz <= -r or nl[0] * qx + nl[2] * qz < -r or nr[0] * qx + nr[2] * qz < -r
                    or nt[1] * qy + nt[2] * qz < -r or nb[1] * qy + nb[2] * qz < -r):
                continue
            seen = 0
            used = 0
            for i in range(first_vertex[s], first_vertex[s + 1]):
                vx, vy, vz = vertices[i, 0], vertices[i, 1], vertices[i, 2]
                z = m[2, 0] * vx + m[2, 1] * vy + m[2, 2] * vz + m[2, 3]
                if not z > 0.0:
                    continue
                x = m[0, 0] * vx + m[0, 1] * vy + m[0, 2] * vz + m[0, 3]
                u = np.floor(x * fx / z + cx + 0.5)
                if u < 0 or u >= width:
                    continue
                y = m[1, 0] * vx + m[1, 1] * vy + m[1, 2] * vz + m[1, 3]
                v = np.floor(y * fy / z + cy + 0.5)
                if v < 0 or v >= height:
                    continue
                iu, iv = int(u), int(v)
                d = depths[t, iv, iu]
                if not d > 0.0 or abs(z - d) > tolerance:
                    continue
                seen += 1
                raw = labels[t, iv, iu]
                label = lut[raw0 + raw] if 0 < raw < raw_n else 0
                if label == 0:
                    continue
                if counts[label] == 0:
                    touched[used] = label
                    used += 1
                counts[label] += 1
            visible[b, s] = seen
            top, top_label = 0, 0
            for j in range(used):
                label = touched[j]
                if counts[label] > top or (counts[label] == top and label < top_label):
                    top, top_label = counts[label], label
                counts[label] = 0
            best_count[b, s] = top
            best_label[b, s] = top_label


def _superpoint_spheres(vertices: np.ndarray, superpoints: np.ndarray, num_superpoints: int
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Vertices grouped by superpoint (stable), group offsets, bounding-sphere centres/radii."""
    order = np.argsort(superpoints, kind="stable")
    grouped = np.ascontiguousarray(vertices[order])
    sizes = np.bincount(superpoints, minlength=num_superpoints)
    first = np.zeros(num_superpoints + 1, dtype=np.int64)
    np.cumsum(sizes, out=first[1:])
    sums = np.zeros((num_superpoints, 3))
    np.add.at(sums, superpoints[order], grouped)
    centres = sums / np.maximum(sizes, 1)[:, None]
    distance = np.linalg.norm(grouped - np.repeat(centres, sizes, axis=0), axis=1)
    radii = np.zeros(num_superpoints)
    np.maximum.at(radii, superpoints[order], distance)
    return grouped, first, np.ascontiguousarray(centres), radii * (1 + 1e-9) + 1e-6


def associate_superpoints(vertices: np.ndarray, superpoints: np.ndarray, num_superpoints: int,
                          depths: np.ndarray, labels: np.ndarray, frame_labels: FrameLabels,
                          poses: np.ndarray, intrinsics: Intrinsics,
                          params: CdisParams) -> Associations:
    """A_t(s) for every frame and superpoint (see the module docstring).

    ``vertices`` float Nx3 world metres, ``superpoints`` int N (0..S-1), ``depths`` float32
    TxHxW metres, ``labels`` integer TxHxW, ``poses`` Tx4x4 camera-to-world.
    """
    frames_total = frame_labels.num_frames
    world_to_camera = np.ascontiguousarray(np.linalg.inv(poses))
    max_masks = int(frame_labels.counts.max()) if frames_total else 0
    batch = max(1, _BATCH_CELLS // max(1, num_superpoints))
    grouped, first, centres, radii = _superpoint_spheres(vertices, superpoints, num_superpoints)
    pieces: list[tuple[np.ndarray, ...]] = []
    seen_pieces: list[tuple[np.ndarray, np.ndarray]] = []
    for start in range(0, frames_total, batch):
        frames = np.arange(start, min(frames_total, start + batch), dtype=np.int64)
        label, count, visible = (np.zeros((len(frames), num_superpoints), dtype=np.int32)
                                 for _ in range(3))

        def batch_rows(a: int, b: int, frames: np.ndarray = frames, label: np.ndarray = label,
                 count: np.ndarray = count, visible: np.ndarray = visible) -> None:
            _footprints(grouped, first, centres, radii, depths, labels, frame_labels.lut,
                        frame_labels.raw_offsets, max_masks, world_to_camera, frames,
                        float(params.visibility_tolerance), intrinsics.fx, intrinsics.fy,
                        intrinsics.cx, intrinsics.cy, a, b, label, count, visible)

        for_chunks(len(frames), batch_rows)
        enough = visible >= max(1, params.min_visible_vertices)
        seen_rows, seen_cols = np.nonzero(enough)
        seen_pieces.append((frames[seen_rows], seen_cols.astype(np.int64)))
        with np.errstate(invalid="ignore", divide="ignore"):
            share = count / np.maximum(visible, 1)
        ok = enough & (label > 0) & (share >= params.association_share)
        rows, cols = np.nonzero(ok)
        frame = frames[rows]
        slot = frame_labels.offsets[frame] + label[rows, cols]
        pieces.append((frame, cols.astype(np.int64), slot.astype(np.int64),
                       share[rows, cols].astype(np.float32)))
    if pieces:
        frame, superpoint, slot, share_all = (np.concatenate(parts) for parts in zip(*pieces, strict=True))
        seen_frame, seen_superpoint = (np.concatenate(parts) for parts in zip(*seen_pieces, strict=True))
    else:
        frame = superpoint = slot = seen_frame = seen_superpoint = np.zeros(0, dtype=np.int64)
        share_all = np.zeros(0, dtype=np.float32)
    return Associations(frame, superpoint, slot, share_all, seen_frame, seen_superpoint)
