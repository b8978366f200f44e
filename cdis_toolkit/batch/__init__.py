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

from cdis_toolkit.batch.dataset import DatasetScene, discover_dataset, is_dataset, is_scene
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

__all__ = [
    "BATCH_FILE", "FAILURES_FILE", "BatchPlan", "BatchSummary", "ConvertJob", "DaskExecutor",
    "DatasetScene",
    "Executor", "InProcessExecutor", "JobResult", "MaskJob", "ProcessPoolExecutor", "SceneJob",
    "SegmentJob", "available_cores", "discover_dataset", "execute", "is_dataset", "is_scene",
    "convert_plan", "make_executor", "masks_plan", "run_batch", "segment_plan",
]
