"""Many scenes at once: one command over a dataset, on a process pool or a Dask cluster.

A dataset (a folder of ``cdis-scene/1`` folders, or a scene list file) becomes one job per
scene (:mod:`~cdis_toolkit.batch.plans`); :func:`run_batch` skips the scenes whose
``done.json`` marker matches their inputs and parameters, runs the others on an
:class:`Executor` (``local`` process pool, in-process with one job, or ``dask``), records
failures in ``OUT/failures.json`` with a traceback log each, and shows one progress bar
over scenes. Outputs appear whole or not at all, and the temporaries of killed runs are
removed by the next one (:mod:`~cdis_toolkit.batch.staging`).

Modules: ``dataset`` (discovery), ``signature`` (input digests), ``markers`` (done.json),
``staging`` (lock, staging, clean-up), ``jobs`` (the per-scene work), ``executors``,
``progress``, ``runner`` (the driver), ``plans`` (the jobs of each command).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from cdis_toolkit.batch.dataset import (
        DatasetScene,
        discover_dataset,
        is_dataset,
        is_scene,
    )
    from cdis_toolkit.batch.executors import (
        DaskExecutor,
        Executor,
        InProcessExecutor,
        ProcessPoolExecutor,
        available_cores,
        make_executor,
    )
    from cdis_toolkit.batch.jobs import (
        ConvertJob,
        JobResult,
        MaskJob,
        SceneJob,
        SegmentJob,
        execute,
    )
    from cdis_toolkit.batch.plans import convert_plan, masks_plan, segment_plan
    from cdis_toolkit.batch.runner import (
        BATCH_FILE,
        FAILURES_FILE,
        BatchPlan,
        BatchSummary,
        run_batch,
    )

_HOMES = {
    "dataset": ["DatasetScene", "discover_dataset", "is_dataset", "is_scene"],
    "executors": ["DaskExecutor", "Executor", "InProcessExecutor", "ProcessPoolExecutor",
                  "available_cores", "make_executor"],
    "jobs": ["ConvertJob", "JobResult", "MaskJob", "SceneJob", "SegmentJob", "execute"],
    "plans": ["convert_plan", "masks_plan", "segment_plan"],
    "runner": ["BATCH_FILE", "FAILURES_FILE", "BatchPlan", "BatchSummary", "run_batch"],
}
_HOME_OF = {name: module for module, names in _HOMES.items() for name in names}

__all__ = [
    "BATCH_FILE", "FAILURES_FILE", "BatchPlan", "BatchSummary", "ConvertJob", "DaskExecutor",
    "DatasetScene",
    "Executor", "InProcessExecutor", "JobResult", "MaskJob", "ProcessPoolExecutor", "SceneJob",
    "SegmentJob", "available_cores", "discover_dataset", "execute", "is_dataset", "is_scene",
    "convert_plan", "make_executor", "masks_plan", "run_batch", "segment_plan",
]


def __getattr__(name: str) -> Any:
    """The names above, imported from their module when first used: asking whether a path
    is a dataset (``batch.dataset``) must not import the executors, numba and the core."""
    if name not in _HOME_OF:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_HOME_OF[name]}"), name)
    globals()[name] = value
    return value
