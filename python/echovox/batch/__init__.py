"""Batch processing on Dask: many recordings through one task (reconstruct, amode-track,
track, calibrate), one Dask task each, on a LocalCluster or an existing cluster; resumable,
outputs written atomically, failures reported per recording."""

from .runner import BatchResult, run
from .tasks import TASKS

__all__ = ["run", "BatchResult", "TASKS"]
