"""The ``scannetpp``  dataset adapter (under construction in this change)."""

from __future__ import annotations

from cdis_toolkit.hookspecs import DatasetAdapterSpec, hookimpl


@hookimpl
def cdis_dataset_adapters() -> list[DatasetAdapterSpec]:
    return []
