"""The CPUs this process may use (the default of ``--jobs`` and each task unit's thread share)."""

from __future__ import annotations

import os


def usable_cpus() -> int:
    """CPUs this process may run on: its affinity mask where the OS has one (a batch-queue job or
    ``taskset`` may own fewer than the node's ``os.cpu_count()``), else the CPU count; at least 1."""
    if hasattr(os, "sched_getaffinity"):
        try:
            return max(1, len(os.sched_getaffinity(0)))
        except OSError:
            pass
    return max(1, os.cpu_count() or 1)
