"""The scheduler: an ordered graph of stages (:mod:`pipeline.stage`) run against the cache.

Running a graph walks the stages in order: a stage whose key (:func:`pipeline.stage.compute_key`)
is in the cache is reused; otherwise it is computed by the executor the caller passes in. Stages
with items (frames, codec levels) commit each item as its own entry as soon as it is done, so a
killed run resumes with the finished items reused. This module knows no executor and no stage.
"""

from __future__ import annotations

import os
import time
import traceback
from dataclasses import dataclass, field

from .cache import Cache, Entry, item_key
from .jobs import CancelToken, Cancelled, Progress
from .stage import Stage, StageContext, StageFailed, TaskError, compute_key, input_hashes

# Code written against the former seam imported this from here; new code imports :mod:`pipeline.stage`.
from .stage import section_params  # noqa: F401


@dataclass
class StageRecord:
    """What happened to one stage in one run (goes into the manifest)."""

    name: str
    key: str = ""
    status: str = "pending"
    cache_hit: bool = False
    seconds: float = 0.0
    cpu_s: float = 0.0  # CPU seconds of this process and its finished workers while the stage ran
    items_total: int = 0
    items_cached: int = 0
    items_failed: int = 0
    error: str = ""
    entry: Entry | None = field(default=None, repr=False)
    upstream: dict[str, Entry] = field(default_factory=dict, repr=False)  # what the stage ran on (for its report)

    def to_json(self) -> dict:
        """Manifest form."""
        return {k: v for k, v in self.__dict__.items() if k not in ("entry", "upstream")}


class Graph:
    """An ordered set of stages with dependency checks."""

    def __init__(self, stages: list[Stage]):
        self.stages = {s.name: s for s in stages}
        seen: set[str] = set()
        for stage in stages:
            missing = [d for d in stage.depends_on if d not in seen]
            if missing:
                raise ValueError(f"stage {stage.name} depends on {missing} which do not precede it")
            seen.add(stage.name)

    def closure(self, requested: list[str] | None) -> list[str]:
        """Requested stages plus everything they depend on, in graph order."""
        if not requested:
            return list(self.stages)
        unknown = [r for r in requested if r not in self.stages]
        if unknown:
            raise KeyError(unknown[0])
        need: set[str] = set()

        def _add(name: str) -> None:
            if name not in need:
                need.add(name)
                for dep in self.stages[name].depends_on:
                    _add(dep)

        for name in requested:
            _add(name)
        return [n for n in self.stages if n in need]


def _cpu_seconds() -> float:
    """User + system CPU seconds of this process and of its reaped children (render workers).

    Stages running at the same time in one process (the runs of a study) share this clock, so a
    stage's figure then includes the others'; a single run's stages run one after the other.
    """
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def _run_items(stage: Stage, ctx: StageContext, record: StageRecord, force: bool, items: list[str],
               executor) -> dict[str, Entry]:
    record.items_total = len(items)
    ctx.progress.start(stage.name, total=len(items), message=stage.title)
    done: dict[str, Entry] = {}
    todo = []
    for item in items:
        if force:
            ctx.cache.drop(item_key(ctx.key, item))
        entry = None if force else ctx.cache.get(item_key(ctx.key, item), f"{stage.name} item {item}")
        if entry is not None:
            done[item] = entry
            record.items_cached += 1
            ctx.progress.advance(stage.name, cached=True)
        else:
            todo.append(item)
    failures: dict[str, str] = {}
    size = max(1, stage.chunk_size(ctx))
    chunks = [todo[i:i + size] for i in range(0, len(todo), size)]
    if chunks:  # before anything builds ctx.state, which may split the CPUs by ctx.threads
        # fewer chunks than jobs: each running chunk gets the idle jobs' CPUs as threads (ctx.threads)
        ctx.concurrency = max(1, min(ctx.concurrency, len(chunks)))
    work = stage.item_work(ctx, todo) if todo else None  # expected work per item: an ETA that weighs them
    if work:
        ctx.progress.set_work(stage.name, sum(work.values()))

    def on_done(item: str, entry: Entry) -> None:
        done[item] = entry
        ctx.progress.advance(stage.name, work=work.get(item, 0.0) if work else 0.0)

    def on_fail(item: str, message: str) -> None:
        failures[item] = message
        ctx.progress.advance(stage.name, failed=True, message=f"{item} failed",
                             work=work.get(item, 0.0) if work else 0.0)

    if chunks:
        executor.run_chunks(stage, ctx, chunks, on_done, on_fail)
    record.items_failed = len(failures)
    if failures:
        first = next(iter(failures.items()))
        raise StageFailed(stage.name, f"{len(failures)} of {len(items)} items failed; first: {first[0]}: {first[1]}")
    return {item: done[item] for item in items}


def _items_intact(stage: Stage, cache: Cache, entry: Entry) -> bool:
    """True when every item the stage entry lists is in the cache and verifies (damaged ones are quarantined)."""
    intact = True
    for name, key in sorted(entry.meta.get("items", {}).items()):
        if cache.get(key, f"{stage.name} item {name}") is None:
            intact = False  # go on: every damaged item is reported and quarantined now, not one per run
    return intact


def _cached_record(stage: Stage, record: StageRecord, cached: Entry, progress: Progress) -> None:
    record.cache_hit, record.status, record.entry = True, "cached", cached
    record.items_total = record.items_cached = len(cached.meta.get("items", {}))
    progress.start(stage.name, total=1, message=stage.title)
    progress.advance(stage.name, cached=True)
    progress.finish(stage.name, "cached")


def run_stage(stage: Stage, project, cache: Cache, upstream: dict[str, Entry], progress: Progress,
              token: CancelToken, *, executor, force: bool = False, jobs: int = 1,
              record: StageRecord | None = None) -> StageRecord:
    """Run (or reuse) one stage; fills and returns ``record`` with ``entry`` set on success.

    ``executor`` (an opened :class:`pipeline.executors.Executor`, chosen by the caller) computes the
    stage's task units, ``jobs`` of them at once on this host (no more than there are chunks to run; a
    single unit and the combining step run alone, with every usable CPU). The executor never changes the
    key or the result.
    """
    record = record if record is not None else StageRecord(stage.name)
    record.upstream = dict(upstream)
    started, cpu_started = time.monotonic(), _cpu_seconds()
    inputs = input_hashes(stage, project)
    record.key = compute_key(stage, project, {name: e.key for name, e in upstream.items()}, inputs)
    ctx = StageContext(project, cache, record.key, upstream, progress, token, jobs, stage, inputs=inputs)
    if force:
        cache.drop(record.key)  # --force replaces the entry instead of keeping the first one written
    try:
        with executor.claim(record.key):  # runs of a study that share this stage compute it once
            cached = None if force else cache.get(record.key, stage.name)
            if cached is not None and _items_intact(stage, cache, cached):
                _cached_record(stage, record, cached, progress)
                return record
            items = stage.items(ctx)
            if items is None:
                item_entries = {}
                progress.start(stage.name, total=1, message=stage.title)
            else:
                item_entries = _run_items(stage, ctx, record, force, items, executor)
            token.check()
            if cached is not None and sorted(item_entries) == cached.item_names():
                record.entry = cached  # only items were damaged: recomputed byte-identical, the stage entry stands
            else:
                ctx.concurrency = 1  # one unit (or the combining step) runs alone: all usable CPUs are its threads
                record.entry = executor.finalize(stage, ctx, item_entries)
        record.status = "done"
        if items is None:
            progress.advance(stage.name)
        progress.finish(stage.name, "done")
    except Cancelled:
        record.status = "cancelled"
        progress.finish(stage.name, "cancelled")
        raise
    except StageFailed as exc:
        record.status, record.error = "failed", str(exc)
        progress.finish(stage.name, "failed")
        raise
    except Exception as exc:
        remote = isinstance(exc, TaskError)  # raised on a worker: its own one-line reason and traceback
        record.status, record.error = "failed", exc.reason if remote else f"{type(exc).__name__}: {exc}"
        progress.finish(stage.name, "failed")
        raise StageFailed(stage.name, record.error, exc.detail if remote else traceback.format_exc()) from exc
    finally:
        ctx.close()
        executor.release(stage, ctx)
        record.seconds = time.monotonic() - started
        record.cpu_s = _cpu_seconds() - cpu_started
    return record


def run_graph(project, graph: Graph, cache: Cache, *, executor, stages: list[str] | None = None,
              force: bool = False, jobs: int = 1, progress: Progress | None = None,
              token: CancelToken | None = None, records: list[StageRecord] | None = None) -> list[StageRecord]:
    """Run the closure of ``stages`` for ``project``.

    ``force`` recomputes the explicitly requested stages (all, when none are
    named); their upstream stages are still reused from the cache. Records are
    appended to ``records`` (when given) as stages finish, so a caller can
    write a manifest even when a later stage fails. ``executor`` (opened by the
    caller, :mod:`pipeline.executors`) chooses where task units run.
    """
    progress = progress or Progress()
    token = token or CancelToken()
    records = records if records is not None else []
    forced = set(stages) if stages else set(graph.stages)
    entries: dict[str, Entry] = {}
    for name in graph.closure(stages):
        stage = graph.stages[name]
        upstream = {dep: entries[dep] for dep in stage.depends_on}
        record = StageRecord(name, status="running")
        records.append(record)
        run_stage(stage, project, cache, upstream, progress, token,
                  force=force and name in forced, jobs=jobs, record=record, executor=executor)
        entries[name] = record.entry
    return records


def report_context(stage: Stage, project, cache: Cache, record: StageRecord, progress: Progress,
                   token: CancelToken) -> StageContext:
    """The context a stage's :meth:`~pipeline.stage.Stage.report` gets: its key and real upstream entries."""
    return StageContext(project, cache, record.key, dict(record.upstream), progress, token, stage=stage)
