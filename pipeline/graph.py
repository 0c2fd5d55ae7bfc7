"""The stage graph: stages declare inputs, output-affecting parameters and a version.

A stage's cache key (see :func:`pipeline.cache.stage_key`) combines its
parameters in SI, its ``STAGE_VERSION``, the keys of its upstream stages and
the content hashes of its input files. Running a graph walks the stages in
order: a stage whose key is in the cache is reused; otherwise it is computed.
Stages with items (frames, codec levels) commit each item as its own entry as
soon as it is done, so a killed run resumes with the finished items reused.
"""

from __future__ import annotations

import logging
import shutil
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from .cache import Cache, Entry, item_key, stage_key
from .fsutil import sha256_file
from .jobs import CancelToken, Cancelled, Progress

log = logging.getLogger("sispo.graph")


def section_params(section: Any, exclude: tuple[str, ...] = ()) -> dict:
    """JSON-native SI parameters of a schema section, without fields that do not affect output.

    Fields whose schema extra says ``affects_output = False`` (labels, colours,
    output folder, device choice, chunk size) are left out, as are ``exclude``.
    """
    out = {}
    dumped = section.model_dump(mode="json")
    for name, info in type(section).model_fields.items():
        extra = info.json_schema_extra if isinstance(info.json_schema_extra, dict) else {}
        if extra.get("affects_output", True) and name not in exclude:
            out[name] = dumped[name]
    return out


class StageFailed(RuntimeError):
    """A stage raised; ``stage`` names it and the message is the user-facing reason."""

    def __init__(self, stage: str, message: str, detail: str = ""):
        super().__init__(f"stage '{stage}' failed: {message}")
        self.stage = stage
        self.detail = detail


@dataclass
class StageContext:
    """What a stage sees while it runs."""

    project: Any
    cache: Cache
    key: str
    upstream: dict[str, Entry]
    progress: Progress
    token: CancelToken
    jobs: int = 1
    refs: dict[str, str] = field(default_factory=dict)
    inputs: dict[str, str] = field(default_factory=dict)  # input role -> content hash (computed once)

    @property
    def model(self):
        """The validated project model (SI)."""
        return self.project.model


class Stage:
    """Base class of pipeline stages.

    Subclasses set ``name``, ``title``, ``STAGE_VERSION`` and ``depends_on``
    and implement :meth:`params` and either :meth:`run` alone or
    :meth:`items` + :meth:`run_item` (+ optionally :meth:`run` to combine).
    """

    name: ClassVar[str] = ""
    title: ClassVar[str] = ""
    STAGE_VERSION: ClassVar[int] = 1
    depends_on: ClassVar[tuple[str, ...]] = ()

    def params(self, model) -> dict:
        """Output-affecting parameters, JSON-native, SI."""
        raise NotImplementedError

    def input_files(self, project) -> dict[str, Path]:
        """Input files by role; their *content* hash enters the key."""
        return {}

    def items(self, ctx: StageContext) -> list[str] | None:
        """Item identifiers for per-item caching, or None for a single unit."""
        return None

    def run_item(self, ctx: StageContext, item: str, folder: Path) -> Any:
        """Compute one item into ``folder``; return a JSON-native result."""
        raise NotImplementedError

    def chunk_size(self, ctx: StageContext) -> int:
        """How many items one :meth:`run_chunk` call takes (e.g. frames per render worker)."""
        return 1

    def run_chunk(self, ctx: StageContext, items: list[str], commit, fail) -> None:
        """Compute several items; call ``commit(item, folder, result)`` as each finishes.

        ``folder`` is a temporary folder from ``ctx.cache.new_folder()`` holding the item's files;
        ``fail(item, message)`` records an item that could not be computed while the others go on.
        The default runs :meth:`run_item` for each item.
        """
        for item in items:
            ctx.token.check()
            folder = ctx.cache.new_folder(item)
            try:
                result = self.run_item(ctx, item, folder)
            except Cancelled:
                raise
            except Exception as exc:  # one item failing must not lose the others
                log.debug("item %s of %s failed", item, self.name, exc_info=True)
                shutil.rmtree(folder, ignore_errors=True)
                fail(item, f"{type(exc).__name__}: {exc}")
                continue
            commit(item, folder, result)

    def run(self, ctx: StageContext, folder: Path, items: dict[str, Entry]) -> Any:
        """Compute (or combine items) into ``folder``; return a JSON-native result."""
        return {"items": len(items)}

    def release(self, ctx: StageContext) -> None:
        """Free what the stage kept for this run (memory, temporary inputs); called after every run."""

    def report(self, ctx: StageContext, entry: Entry) -> list[tuple[str, str]]:
        """Report sections ``(heading, html)`` for this stage's result."""
        return []

    def summary(self, entry: Entry) -> dict:
        """Numbers for ``summary.json``."""
        result = entry.result
        return result if isinstance(result, dict) else {}


@dataclass
class StageRecord:
    """What happened to one stage in one run (goes into the manifest)."""

    name: str
    key: str = ""
    status: str = "pending"
    cache_hit: bool = False
    seconds: float = 0.0
    items_total: int = 0
    items_cached: int = 0
    items_failed: int = 0
    error: str = ""
    entry: Entry | None = field(default=None, repr=False)

    def to_json(self) -> dict:
        """Manifest form."""
        return {k: v for k, v in self.__dict__.items() if k != "entry"}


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


def input_hashes(stage: Stage, project) -> dict[str, str]:
    """Content hashes of the stage's input files by role."""
    return {role: sha256_file(path) for role, path in stage.input_files(project).items()}


def compute_key(stage: Stage, project, upstream: dict[str, str],
                inputs: dict[str, str] | None = None) -> str:
    """The cache key of ``stage`` for ``project`` given upstream keys (and input hashes, if known)."""
    inputs = input_hashes(stage, project) if inputs is None else inputs
    return stage_key(stage.name, stage.STAGE_VERSION, stage.params(project.model), upstream, inputs)


def _run_items(stage: Stage, ctx: StageContext, record: StageRecord, force: bool, items: list[str],
               executor) -> dict[str, Entry]:
    record.items_total = len(items)
    ctx.progress.start(stage.name, total=len(items), message=stage.title)
    done: dict[str, Entry] = {}
    todo = []
    for item in items:
        if force:
            ctx.cache.drop(item_key(ctx.key, item))
        entry = None if force else ctx.cache.get(item_key(ctx.key, item))
        if entry is not None:
            done[item] = entry
            record.items_cached += 1
            ctx.progress.advance(stage.name, cached=True)
        else:
            todo.append(item)
    failures: dict[str, str] = {}

    def on_done(item: str, entry: Entry) -> None:
        done[item] = entry
        ctx.progress.advance(stage.name)

    def on_fail(item: str, message: str) -> None:
        failures[item] = message
        ctx.progress.advance(stage.name, failed=True, message=f"{item} failed")

    size = max(1, stage.chunk_size(ctx))
    chunks = [todo[i:i + size] for i in range(0, len(todo), size)]
    if chunks:
        executor.run_chunks(stage, ctx, chunks, on_done, on_fail)
    record.items_failed = len(failures)
    if failures:
        first = next(iter(failures.items()))
        raise StageFailed(stage.name, f"{len(failures)} of {len(items)} items failed; first: {first[0]}: {first[1]}")
    return {item: done[item] for item in items}


def commit_item(ctx: StageContext, stage: Stage, item: str, folder: Path, result: Any) -> Entry:
    """Commit one finished item folder as the entry ``item_key(ctx.key, item)`` (atomic rename)."""
    return ctx.cache.commit_folder(item_key(ctx.key, item), folder,
                                   {"stage": stage.name, "item": item, "parent": ctx.key}, result)


def commit_stage(stage: Stage, ctx: StageContext, item_entries: dict[str, Entry]) -> Entry:
    """Run the stage's combining step (or its whole work, for a single unit) and commit its entry.

    Used by every executor: in this process for ``local``, inside a worker for ``dask``.
    """
    upstream = {n: e.key for n, e in ctx.upstream.items()}
    with ctx.cache.writer(ctx.key, {"stage": stage.name, "version": stage.STAGE_VERSION,
                                    "params": stage.params(ctx.project.model), "upstream": upstream}) as writer:
        writer.result = stage.run(ctx, writer.folder, item_entries)
        writer.items = {item: e.key for item, e in item_entries.items()}
        writer.refs = dict(ctx.refs)  # sub-results the stage cached on its own stay referenced for gc
    return ctx.cache.get(ctx.key)


def _cached_record(stage: Stage, record: StageRecord, cached: Entry, progress: Progress) -> None:
    record.cache_hit, record.status, record.entry = True, "cached", cached
    record.items_total = record.items_cached = len(cached.meta.get("items", {}))
    progress.start(stage.name, total=1, message=stage.title)
    progress.advance(stage.name, cached=True)
    progress.finish(stage.name, "cached")


def run_stage(stage: Stage, project, cache: Cache, upstream: dict[str, Entry], progress: Progress,
              token: CancelToken, force: bool = False, jobs: int = 1,
              record: StageRecord | None = None, executor=None) -> StageRecord:
    """Run (or reuse) one stage; fills and returns ``record`` with ``entry`` set on success.

    ``executor`` (see :mod:`pipeline.executors`) computes the stage's task units; the default runs them in
    this process with ``jobs`` threads. The executor never changes the key or the result.
    """
    if executor is None:
        from .executors import LocalExecutor

        executor = LocalExecutor()
    record = record if record is not None else StageRecord(stage.name)
    started = time.monotonic()
    inputs = input_hashes(stage, project)
    record.key = compute_key(stage, project, {name: e.key for name, e in upstream.items()}, inputs)
    ctx = StageContext(project, cache, record.key, upstream, progress, token, jobs, inputs=inputs)
    if force:
        cache.drop(record.key)  # --force replaces the entry instead of keeping the first one written
    try:
        with executor.claim(record.key):  # runs of a study that share this stage compute it once
            cached = None if force else cache.get(record.key)
            if cached is not None:
                _cached_record(stage, record, cached, progress)
                return record
            items = stage.items(ctx)
            if items is None:
                item_entries = {}
                progress.start(stage.name, total=1, message=stage.title)
            else:
                item_entries = _run_items(stage, ctx, record, force, items, executor)
            token.check()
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
        from .executors import TaskError

        remote = isinstance(exc, TaskError)  # raised on a worker: its own one-line reason and traceback
        record.status, record.error = "failed", exc.reason if remote else f"{type(exc).__name__}: {exc}"
        progress.finish(stage.name, "failed")
        raise StageFailed(stage.name, record.error, exc.detail if remote else traceback.format_exc()) from exc
    finally:
        stage.release(ctx)
        executor.release(stage, ctx)
        record.seconds = time.monotonic() - started
    return record


def run_graph(project, graph: Graph, cache: Cache, *, stages: list[str] | None = None, force: bool = False,
              jobs: int = 1, progress: Progress | None = None, token: CancelToken | None = None,
              records: list[StageRecord] | None = None, executor=None) -> list[StageRecord]:
    """Run the closure of ``stages`` for ``project``.

    ``force`` recomputes the explicitly requested stages (all, when none are
    named); their upstream stages are still reused from the cache. Records are
    appended to ``records`` (when given) as stages finish, so a caller can
    write a manifest even when a later stage fails. ``executor`` chooses where
    task units run (:mod:`pipeline.executors`; default: this process).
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
