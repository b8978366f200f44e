"""Instance confidence: a score per instance that ranks real objects above spurious ones.

The paper gives every instance the same confidence; AP, however, depends on the ranking,
so this is an addition (see ``docs/method.md`` for the measurement that motivates it).
Two pieces of evidence are available for free after the final vote:

- *support*: the number of frames in which the instance was observed (had a mask). A real
  object seen along the scan collects many frames; a spurious mask a few.
- *agreement*: of all associations of the instance's superpoints (over all frames, with any
  track), the share that went to this instance, weighted by superpoint size. A clean
  instance has agreement near 1; a fragment that competes with other instances for its
  superpoints has a low one.
- *margin*: over the instance's superpoints, weighted by size, its vote count less the
  largest count of any other instance, as a share of its own (0 where another counts as
  many): an instance that won its superpoints narrowly (a half of a split object, a wall
  patch contested by the object in front) ranks below one that won them clearly.

Rules (``CdisParams.scoring``): ``margin`` = margin x agreement x F / (F +
``_HALF_SUPPORT``), with F the frame count (default); ``support`` = agreement x F / (F +
``_HALF_SUPPORT``); ``agreement``; ``frames`` = F / (F + ``_HALF_SUPPORT``); ``constant`` = 1
for all (the paper).
"""

from __future__ import annotations

import numpy as np

__all__ = ["instance_scores"]

_HALF_SUPPORT = 3.0
"""Frames at which the support factor reaches one half."""


def instance_scores(winner: np.ndarray, votes: np.ndarray, associations_per_superpoint: np.ndarray,
                    superpoint_sizes: np.ndarray, frames_per_instance: np.ndarray,
                    rule: str, runner_up: np.ndarray | None = None) -> np.ndarray:
    """float32 confidence in [0, 1] per instance.

    ``winner`` int per superpoint (instance index, -1 = none), ``votes`` its vote count,
    ``associations_per_superpoint`` all associations of each superpoint, ``superpoint_sizes``
    vertices per superpoint, ``frames_per_instance`` frames where each instance has a mask;
    ``runner_up`` (rule ``margin``) the largest count of another instance per superpoint.
    """
    num = len(frames_per_instance)
    if rule == "constant":
        return np.ones(num, dtype=np.float32)
    frames = frames_per_instance.astype(np.float64)
    support = frames / (frames + _HALF_SUPPORT)
    if rule == "frames":
        return support.astype(np.float32)
    chosen = winner >= 0
    weight = superpoint_sizes[chosen].astype(np.float64)
    share = votes[chosen] / np.maximum(associations_per_superpoint[chosen], 1)
    weighted = np.bincount(winner[chosen], weights=weight * share, minlength=num)
    total = np.bincount(winner[chosen], weights=weight, minlength=num)
    agreement = np.divide(weighted, total, out=np.zeros(num), where=total > 0)
    if rule == "agreement":
        return agreement.astype(np.float32)
    if rule == "support":
        return (agreement * support).astype(np.float32)
    if rule == "margin":
        if runner_up is None:
            raise ValueError("scoring rule 'margin' needs the runner-up counts")
        lead = np.clip((votes[chosen] - runner_up[chosen]) / np.maximum(votes[chosen], 1), 0, 1)
        led = np.bincount(winner[chosen], weights=weight * lead, minlength=num)
        margin = np.divide(led, total, out=np.zeros(num), where=total > 0)
        return (margin * agreement * support).astype(np.float32)
    raise ValueError(f"unknown scoring rule {rule!r}")
