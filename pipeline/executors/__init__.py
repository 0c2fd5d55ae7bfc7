"""Executors: where a stage's task units run.

Task units are the same for every executor:

* a **chunk** of a stage's items (``Stage.chunk_size`` items: a render chunk of frames, one compose frame,
  one compression frame with all its codec settings), committed item by item to the cache;
* the stage's **final step** (:func:`pipeline.graph.commit_stage`): the combining ``run`` of a stage with
  items, or the whole work of a single-unit stage (scene, reconstruction, evaluation of one sweep point).

``local`` (:class:`LocalExecutor`, the default) runs the units in this process, ``--jobs`` chunks at once
in a thread pool (render chunks are Blender worker processes; the codecs release the GIL). ``dask``
(:class:`pipeline.executors.cluster.DaskExecutor`) sends them to a Dask cluster, started on this machine
(``local-cluster:N``) or reached at ``tcp://HOST:PORT``. An executor never changes a cache key or a
result: it only decides where :meth:`pipeline.graph.Stage.run_chunk` and ``run`` are called.
"""

from __future__ import annotations

import logging
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterator

from ..jobs import Cancelled

log = logging.getLogger("sispo.executors")

EXECUTORS = ("local", "dask")
DoneFn = Callable[[str, Any], None]
FailFn = Callable[[str, str], None]


class ExecutorError(ValueError):
    """An executor could not be set up (bad ``--scheduler``, unreachable scheduler, cache not shared).

    The message is one line for the user; the command line exits with code 2.
    """


class TaskError(RuntimeError):
    """A stage's final step raised on a worker; ``reason`` is its one-line message, ``detail`` the traceback."""

    def __init__(self, reason: str, detail: str = ""):
        super().__init__(reason)
        self.reason = reason
        self.detail = detail


class Executor:
    """Base class: runs task units and serialises the computation of each cache key.

    Attributes
    ----------
    name : str
        ``"local"`` or ``"dask"``.
    parallel_runs : int
        How many runs of a study :func:`pipeline.batch.run_batch` may drive at once.
    """

    name = ""
    parallel_runs = 1

    def __init__(self):
        self._claims: dict[str, threading.Lock] = {}
        self._claims_lock = threading.Lock()

    @contextmanager
    def claim(self, key: str) -> Iterator[None]:
        """Hold the key while its stage is computed, so concurrent study runs sharing it compute it once."""
        with self._claims_lock:
            lock = self._claims.setdefault(key, threading.Lock())
        with lock:
            yield

    def run_chunks(self, stage, ctx, chunks: list[list[str]], on_done: DoneFn, on_fail: FailFn) -> None:
        """Compute ``chunks`` of ``stage``'s items; call ``on_done(item, entry)`` / ``on_fail(item, why)``.

        Both callbacks are called in the caller's process (the progress and the records live there).
        """
        raise NotImplementedError

    def finalize(self, stage, ctx, item_entries: dict):
        """Run the stage's final step and return its committed :class:`pipeline.cache.Entry`."""
        raise NotImplementedError

    def prepare(self, cache) -> None:
        """Check that the workers can use ``cache`` (before anything runs); raises :class:`ExecutorError`."""

    def release(self, stage, ctx) -> None:
        """Free what task units kept for ``ctx.key`` (called when the stage is over)."""

    def describe(self) -> dict:
        """JSON description for the manifest (never part of a cache key)."""
        return {"name": self.name}

    def open(self) -> "Executor":
        """Start or connect to the workers; returns ``self``."""
        return self

    def close(self) -> None:
        """Stop what :meth:`open` started."""

    def __enter__(self) -> "Executor":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()


class LocalExecutor(Executor):
    """Task units in this process: ``ctx.jobs`` chunks at once in threads (the default)."""

    name = "local"

    def run_chunks(self, stage, ctx, chunks, on_done, on_fail) -> None:
        from ..graph import commit_item

        lock = threading.Lock()  # chunks report from several threads

        def commit(item: str, folder: Path, result: Any) -> None:
            entry = commit_item(ctx, stage, item, folder, result)
            with lock:
                on_done(item, entry)

        def fail(item: str, message: str) -> None:
            with lock:
                on_fail(item, message)

        def _chunk(chunk: list[str]) -> None:
            ctx.token.check()
            run_guarded_chunk(stage, ctx, chunk, commit, fail)

        if ctx.jobs > 1 and len(chunks) > 1:
            with ThreadPoolExecutor(max_workers=ctx.jobs) as pool:
                for future in [pool.submit(_chunk, chunk) for chunk in chunks]:
                    future.result()
        else:
            for chunk in chunks:
                _chunk(chunk)

    def finalize(self, stage, ctx, item_entries):
        from ..graph import commit_stage

        return commit_stage(stage, ctx, item_entries)

    def describe(self) -> dict:
        return {"name": self.name, "threads": "--jobs"}


def run_guarded_chunk(stage, ctx, chunk: list[str], commit, fail) -> None:
    """``stage.run_chunk``; a chunk that raises fails those of its items that neither committed nor failed.

    Shared by the local executor and the Dask worker task, so both treat a broken chunk alike.
    """
    settled: set[str] = set()

    def _commit(item: str, folder: Path, result: Any) -> None:
        commit(item, folder, result)
        settled.add(item)

    def _fail(item: str, message: str) -> None:
        settled.add(item)
        fail(item, message)

    try:
        stage.run_chunk(ctx, chunk, _commit, _fail)
    except Cancelled:
        raise
    except Exception as exc:  # a broken chunk fails its unfinished items, not the run
        log.debug("chunk of %s failed", stage.name, exc_info=True)
        for item in chunk:
            if item not in settled:
                fail(item, f"{type(exc).__name__}: {exc}")


def make_executor(kind: str = "local", scheduler: str | None = None) -> Executor:
    """The executor for ``--executor KIND [--scheduler ADDRESS]`` (not yet opened).

    Parameters
    ----------
    kind : {"local", "dask"}
        ``local`` runs in this process; ``dask`` on a Dask cluster.
    scheduler : str, optional
        For ``dask``: ``tcp://HOST:PORT`` (or ``tls://``) of a running scheduler, or ``local-cluster:N``
        to start N single-threaded worker processes here. Default: ``$SISPO_SCHEDULER``, else
        ``local-cluster:<CPUs>``. Giving a scheduler implies ``dask``.

    Raises
    ------
    ExecutorError
        Unknown kind, or a scheduler given for ``local``.
    """
    if kind not in EXECUTORS:
        raise ExecutorError(f"--executor = {kind!r}: expected one of {', '.join(EXECUTORS)}")
    if kind == "local":
        if scheduler:
            raise ExecutorError("--scheduler needs --executor dask")
        return LocalExecutor()
    from .cluster import DaskExecutor

    address = scheduler or os.environ.get("SISPO_SCHEDULER") or f"local-cluster:{os.cpu_count() or 1}"
    return DaskExecutor(address)

