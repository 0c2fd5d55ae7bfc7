"""Worker side of the Dask executor: the task functions and the per-worker stage state.

A task carries only picklable, path-free data (:class:`TaskSpec`): the stage class (pickled by
reference), its key, the upstream keys, the run's project mapping, the cache root and the name of the
run's cancel event. The worker rebuilds the project and the stage context once per stage key and keeps
them until the client calls :func:`release_task`, so a stage's per-run preparation (render inputs,
compose arrays) is done once per worker, not once per task.

Entries are committed here, on the worker, with the cache's atomic temp-folder-and-rename, so a worker
killed mid-task leaves at most a folder under ``tmp/`` and never a visible half-written entry; a retried
chunk reuses the items its lost attempt had already committed.
"""

from __future__ import annotations

import copy
import math
import threading
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

from ..cache import Cache, item_key
from ..jobs import Cancelled, CancelToken, Progress
from ..project.io import project_from_raw
from ..stage import StageContext, commit_item, commit_stage
from .base import run_guarded_chunk

_STATE: dict[str, tuple] = {}  # stage key -> (stage, ctx), for the lifetime of the stage on this worker
_STATE_LOCK = threading.Lock()


@dataclass(frozen=True)
class TaskSpec:
    """Everything a worker needs to rebuild a stage's context.

    Attributes
    ----------
    stage : type
        The :class:`pipeline.stage.Stage` subclass (importable on the workers).
    key : str
        The stage's cache key (computed by the client; the worker does not recompute it).
    upstream : dict
        Upstream stage name -> entry key.
    project_raw : dict
        The run's project mapping (study overrides applied).
    project_path : str or None
        The project file, against which relative paths in the project resolve.
    cache_root : str
        Cache folder; it must be the same folder on the client and every worker (a shared filesystem).
    inputs : dict
        Input file role -> content hash, as computed by the client.
    cancel_event : str
        Name of the :class:`distributed.Event` the client sets to cancel.
    jobs_by_host : dict
        Worker processes per host, so that a render worker's Blender threads share the host's CPUs.
    """

    stage: type
    key: str
    upstream: dict
    project_raw: dict
    project_path: str | None
    cache_root: str
    inputs: dict = field(default_factory=dict)
    cancel_event: str = ""
    jobs_by_host: dict = field(default_factory=dict)


class RemoteToken(CancelToken):
    """A cancel token that also follows the client's :class:`distributed.Event` (polled every 0.5 s)."""

    POLL_S = 0.5

    def __init__(self, event_name: str):
        super().__init__()
        self._event_name = event_name
        self._remote = None
        self._next_poll = 0.0

    @property
    def cancelled(self) -> bool:
        """True once the client set the run's cancel event."""
        if self._event.is_set() or not self._event_name:
            return self._event.is_set()
        now = time.monotonic()
        if now >= self._next_poll:
            self._next_poll = now + self.POLL_S
            try:
                if self._remote is None:
                    from distributed import Event

                    self._remote = Event(self._event_name)
                if self._remote.is_set():
                    self.cancel("cancelled by the client")
            except Exception:  # not on a worker or scheduler gone: the client cancels the futures anyway
                pass
        return self._event.is_set()


def _worker_host() -> str:
    try:
        from distributed import get_worker

        return get_worker().address.split("://")[-1].rsplit(":", 1)[0]
    except Exception:
        return ""


def worker_jobs(workers_on_host: int) -> int:
    """``ctx.concurrency`` for a worker sharing its host with ``workers_on_host`` workers.

    Stages split the usable CPUs by ``ctx.concurrency`` (:attr:`pipeline.stage.StageContext.threads`,
    a render worker's Blender threads); a batch-queue job may own fewer CPUs than the node has, so both
    the share and the total are the CPUs this process may use (:func:`pipeline.cpus.usable_cpus`).
    """
    from ..cpus import usable_cpus

    usable = usable_cpus()
    share = max(1, usable // max(1, workers_on_host))
    return max(1, math.ceil(usable / share))


def _context(spec: TaskSpec):
    with _STATE_LOCK:
        if spec.key in _STATE:
            return _STATE[spec.key]
        cache = Cache(spec.cache_root)
        upstream = {}
        for name, key in spec.upstream.items():
            entry = cache.get(key)
            if entry is None:
                raise FileNotFoundError(
                    f"upstream '{name}' entry {key[:12]} is not in the cache {spec.cache_root} on worker "
                    f"{_worker_host() or '?'}: the cache must be on a filesystem shared by the client and the workers")
            upstream[name] = entry
        project = project_from_raw(copy.deepcopy(spec.project_raw), Path(spec.project_path) if spec.project_path else None)
        stage = spec.stage()
        progress = Progress()
        progress.start(stage.name, total=1, message=stage.title)  # stages may post messages to their task
        ctx = StageContext(project, cache, spec.key, upstream, progress, RemoteToken(spec.cancel_event),
                           worker_jobs(int(spec.jobs_by_host.get(_worker_host(), 1))), stage,
                           inputs=dict(spec.inputs))
        _STATE[spec.key] = (stage, ctx)
        return stage, ctx


def run_chunk_task(spec: TaskSpec, chunk: list[str]) -> dict[str, list]:
    """Compute a chunk of items on a worker and commit each to the cache.

    Returns
    -------
    dict
        Item -> ``["ok", entry key]`` or ``["failed", reason]``. Items already in the cache (committed by a
        lost attempt of this task) are reported as done without recomputing them.
    """
    stage, ctx = _context(spec)
    out: dict[str, list] = {}
    todo = []
    for item in chunk:
        if ctx.cache.get(item_key(spec.key, item)) is not None:
            out[item] = ["ok", item_key(spec.key, item)]
        else:
            todo.append(item)

    def commit(item: str, folder: Path, result) -> None:
        out[item] = ["ok", commit_item(ctx, stage, item, folder, result).key]

    def fail(item: str, message: str) -> None:
        out[item] = ["failed", message]

    if todo:
        ctx.token.check()
        run_guarded_chunk(stage, ctx, todo, commit, fail)
    return out


def finalize_task(spec: TaskSpec, item_keys: dict[str, str]) -> dict:
    """Run a stage's final step on a worker (see :func:`pipeline.stage.commit_stage`).

    Returns
    -------
    dict
        ``{"key": entry key}``, or ``{"error": reason, "detail": traceback}`` when the stage raised (a stage
        error is deterministic, so it is reported rather than retried).
    """
    stage, ctx = _context(spec)
    entries = {}
    for item, key in item_keys.items():
        entry = ctx.cache.get(key)
        if entry is None:
            raise FileNotFoundError(f"item {item} ({key[:12]}) is not in the cache {spec.cache_root} on this "
                                    "worker: the cache must be on a filesystem shared by the client and the workers")
        entries[item] = entry
    try:
        return {"key": commit_stage(stage, ctx, entries).key}
    except Cancelled:
        raise
    except Exception as exc:
        return {"error": f"{type(exc).__name__}: {exc}", "detail": traceback.format_exc()}


def release_task(key: str) -> bool:
    """Drop this worker's state of stage ``key`` (its stage's :meth:`release`); True if it had some."""
    with _STATE_LOCK:
        state = _STATE.pop(key, None)
    if state is None:
        return False
    _, ctx = state
    ctx.close()
    return True


def cache_visible(root: str, probe: str) -> bool:
    """True when the probe file the client wrote under ``root`` is visible here (a shared cache)."""
    return (Path(root) / "tmp" / probe).is_file()
