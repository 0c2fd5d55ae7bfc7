"""The stage contract: what a stage declares, what it sees while it runs, and how its results are committed.

A stage declares its name, ``depends_on``, ``STAGE_VERSION``, its output-affecting :meth:`Stage.params`,
its input files and its products (:attr:`Stage.outputs` for the stage entry, :attr:`Stage.item_outputs`
for each item entry), and computes them into a temporary folder. Its cache key (:func:`compute_key`)
combines the parameters in SI, the version, the keys of its upstream stages and the content hashes of
its input files (never paths). Executors (:mod:`pipeline.executors`) and the scheduler
(:mod:`pipeline.graph`) both build on this module and on nothing of each other.

Per-run state (arrays loaded from upstream, a mesh copy for the render workers) is built by
:meth:`Stage.prepare` on first use of :attr:`StageContext.state`, once per stage run and process, and
freed by :meth:`Stage.release`; a stage object keeps no state of its own, so one instance serves runs
of a study at once.
"""

from __future__ import annotations

import logging
import shutil
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, ClassVar

from .cache import Cache, Entry, declared, item_key, stage_key
from .fsutil import sha256_file
from .jobs import CancelToken, Cancelled, Progress

log = logging.getLogger("sispo.stage")

CommitFn = Callable[[str, Path, Any], None]
FailFn = Callable[[str, str], None]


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


class TaskError(RuntimeError):
    """A stage's final step raised in another process; ``reason`` is its one-line message, ``detail`` the traceback."""

    def __init__(self, reason: str, detail: str = ""):
        super().__init__(reason)
        self.reason = reason
        self.detail = detail


class OutputError(RuntimeError):
    """A stage wrote a file it does not declare among its outputs (a contract error, not a user error)."""


_UNSET = object()


@dataclass(frozen=True)
class StudyPoint:
    """One run of a study as a stage's :meth:`Stage.study_report` sees it.

    Attributes
    ----------
    run_id, label : str
        The run's identifier and its ``path=value`` label.
    overrides : dict
        Dotted field path -> value as written (the study axes of this run).
    entries : dict
        Stage name -> committed entry, for the stages that finished.
    status : str
        ``"ok"``, ``"failed"`` or ``"cancelled"``.
    """

    run_id: str
    label: str
    overrides: dict
    entries: dict[str, Entry]
    status: str = "ok"


@dataclass
class StageContext:
    """What a stage sees while it runs (and while its report is written).

    Attributes
    ----------
    project : Project
        The run's project (study overrides applied).
    cache : Cache
        Where entries are read and committed.
    key : str
        This stage's cache key.
    upstream : dict
        Upstream stage name -> its committed :class:`~pipeline.cache.Entry` (in ``run`` and in ``report``).
    progress, token
        Progress reporting and cooperative cancel.
    concurrency : int
        Task units of this stage that run at once on this host (``--jobs``; on a cluster, the workers
        sharing the host). See :attr:`threads`.
    stage : Stage or None
        The stage this context belongs to (builds :attr:`state`).
    refs : dict
        Sub-results the stage cached on its own (kept referenced for ``gc``).
    inputs : dict
        Input file role -> content hash (computed once, with the key).
    """

    project: Any
    cache: Cache
    key: str
    upstream: dict[str, Entry]
    progress: Progress
    token: CancelToken
    concurrency: int = 1
    stage: "Stage | None" = None
    refs: dict[str, str] = field(default_factory=dict)
    inputs: dict[str, str] = field(default_factory=dict)
    _state: Any = field(default=_UNSET, init=False, repr=False)
    _state_lock: threading.Lock = field(default_factory=threading.Lock, init=False, repr=False)

    @property
    def model(self):
        """The validated project model (SI)."""
        return self.project.model

    @property
    def threads(self) -> int:
        """CPU threads one task unit may use: this process's usable CPUs shared by the units running at once."""
        from .cpus import usable_cpus

        return max(1, usable_cpus() // max(1, self.concurrency))

    @property
    def state(self) -> Any:
        """The stage's per-run state (:meth:`Stage.prepare`), built on first use, once per context."""
        with self._state_lock:
            if self._state is _UNSET:
                if self.stage is None:
                    raise RuntimeError(f"stage context {self.key[:12]} has no stage to prepare its state")
                self._state = self.stage.prepare(self)
            return self._state

    def close(self) -> None:
        """Free the per-run state (:meth:`Stage.release`) when it was built; safe to call twice."""
        with self._state_lock:
            state, self._state = self._state, _UNSET
        if state is not _UNSET and self.stage is not None:
            self.stage.release(self, state)


class Stage:
    """Base class of pipeline stages.

    Subclasses set ``name``, ``title``, ``STAGE_VERSION``, ``depends_on`` and ``outputs`` /
    ``item_outputs`` and implement :meth:`params` and either :meth:`run` alone or :meth:`items` +
    :meth:`run_item` (+ optionally :meth:`run` to combine).

    ``outputs`` and ``item_outputs`` map a product's file name (or a ``fnmatch`` pattern; a name ending
    in ``/`` is a folder) to a one-line description. They are the stage's public products: readers
    import the names from the producing stage's module, :meth:`pipeline.cache.Entry.file` refuses a name
    the entry's stage does not declare, and a commit fails when the stage wrote an undeclared file.
    """

    name: ClassVar[str] = ""
    title: ClassVar[str] = ""
    STAGE_VERSION: ClassVar[int] = 1
    depends_on: ClassVar[tuple[str, ...]] = ()
    outputs: ClassVar[dict[str, str]] = {}
    item_outputs: ClassVar[dict[str, str]] = {}

    def params(self, model) -> dict:
        """Output-affecting parameters, JSON-native, SI."""
        raise NotImplementedError

    def input_files(self, project) -> dict[str, Path]:
        """Input files by role; their *content* hash enters the key."""
        return {}

    def prepare(self, ctx: StageContext) -> Any:
        """Per-run state shared by the stage's task units in this process (read as ``ctx.state``)."""
        return None

    def release(self, ctx: StageContext, state: Any) -> None:
        """Free what :meth:`prepare` built (memory, temporary inputs); called when the stage run is over."""

    def items(self, ctx: StageContext) -> list[str] | None:
        """Item identifiers for per-item caching, or None for a single unit."""
        return None

    def run_item(self, ctx: StageContext, item: str, folder: Path) -> Any:
        """Compute one item into ``folder``; return a JSON-native result."""
        raise NotImplementedError

    def item_work(self, ctx: StageContext, items: list[str]) -> dict[str, float] | None:
        """Expected work of each item still to compute (any unit, only ratios count), or None when the
        items cost about the same; the progress ETA weighs the items by it."""
        return None

    def chunk_size(self, ctx: StageContext) -> int:
        """How many items one :meth:`run_chunk` call takes (e.g. frames per render worker)."""
        return 1

    def run_chunk(self, ctx: StageContext, items: list[str], commit: CommitFn, fail: FailFn) -> None:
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

    def report(self, ctx: StageContext, entry: Entry) -> list[tuple[str, str]]:
        """Report sections ``(heading, html)`` for this stage's result (``ctx.upstream`` is filled)."""
        return []

    def headline(self, ctx: StageContext, entry: Entry) -> list[tuple[str, str]]:
        """Sections that open the run's report, before the project table: the numbers a reader must see
        first (the evaluation's mission / shape / bound scores). None by default."""
        return []

    def summary(self, entry: Entry) -> dict:
        """Numbers for ``summary.json``."""
        result = entry.result
        return result if isinstance(result, dict) else {}

    def study_report(self, points: list[StudyPoint]) -> list[tuple[str, str]]:
        """Report sections ``(heading, html)`` across the runs of a study (e.g. a quantity against the sweep)."""
        return []


def input_hashes(stage: Stage, project) -> dict[str, str]:
    """Content hashes of the stage's input files by role."""
    return {role: sha256_file(path) for role, path in stage.input_files(project).items()}


def compute_key(stage: Stage, project, upstream: dict[str, str], inputs: dict[str, str] | None = None) -> str:
    """The cache key of ``stage`` for ``project`` given upstream keys (and input hashes, if known)."""
    inputs = input_hashes(stage, project) if inputs is None else inputs
    return stage_key(stage.name, stage.STAGE_VERSION, stage.params(project.model), upstream, inputs)


def check_outputs(stage: Stage, folder: Path, patterns: dict[str, str], what: str) -> None:
    """Raise :class:`OutputError` when ``folder`` holds a file the stage does not declare."""
    stray = [str(p.relative_to(folder)) for p in sorted(folder.rglob("*")) if p.is_file()
             and not declared(str(p.relative_to(folder).as_posix()), patterns)]
    if stray:
        raise OutputError(f"stage '{stage.name}' wrote {what} files it does not declare: {', '.join(stray[:5])}"
                          f" (declared: {', '.join(patterns) or 'none'})")


def commit_item(ctx: StageContext, stage: Stage, item: str, folder: Path, result: Any) -> Entry:
    """Commit one finished item folder as the entry ``item_key(ctx.key, item)`` (atomic rename)."""
    try:
        check_outputs(stage, folder, stage.item_outputs, "item")
    except OutputError:
        shutil.rmtree(folder, ignore_errors=True)
        raise
    return ctx.cache.commit_folder(item_key(ctx.key, item), folder,
                                   {"stage": stage.name, "item": item, "parent": ctx.key,
                                    "outputs": sorted(stage.item_outputs)}, result)


def commit_stage(stage: Stage, ctx: StageContext, item_entries: dict[str, Entry]) -> Entry:
    """Run the stage's combining step (or its whole work, for a single unit) and commit its entry.

    Used by every executor: in this process for ``local``, inside a worker for ``dask``.
    """
    upstream = {n: e.key for n, e in ctx.upstream.items()}
    with ctx.cache.writer(ctx.key, {"stage": stage.name, "version": stage.STAGE_VERSION,
                                    "params": stage.params(ctx.project.model), "upstream": upstream,
                                    "outputs": sorted(stage.outputs)}) as writer:
        writer.result = stage.run(ctx, writer.folder, item_entries)
        check_outputs(stage, writer.folder, stage.outputs, "stage")
        writer.items = {item: e.key for item, e in item_entries.items()}
        writer.refs = dict(ctx.refs)  # sub-results the stage cached on its own stay referenced for gc
    return ctx.cache.committed(ctx.key)  # done only with a readable entry
