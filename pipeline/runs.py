"""The run driver shared by the batch mode and the GUI: the runs of a study through the stage graph.

:func:`drive` runs each :class:`~pipeline.project.study.StudyRun` through :func:`pipeline.graph.run_graph`,
one after the other, or up to ``executor.parallel_runs`` at once (runs driven at once share the executor
and compute a shared upstream stage once). :func:`check_stages` is the ``--stages`` check both fronts
make before anything runs. Report sections come from the stages themselves: :func:`run_sections` asks
each stage for its run's sections (with the upstream entries it ran on), :func:`study_sections` for its
sections across a study's runs.
"""

from __future__ import annotations

import logging
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Callable

from . import report as rep
from .cache import Cache, Entry
from .graph import Graph, StageRecord, report_context, run_graph
from .jobs import CancelToken, Cancelled, Progress, ScopedProgress
from .project.study import StudyRun
from .project.validate import ProjectError
from .stage import StageFailed, StudyPoint

log = logging.getLogger("sispo.runs")
REPORT_LOCK = threading.RLock()  # matplotlib is not thread-safe: runs driven at once report in turn


@dataclass
class RunResult:
    """What one run of a study did.

    Attributes
    ----------
    run : StudyRun
        The run (its project has the study's overrides applied).
    records : list
        One :class:`~pipeline.graph.StageRecord` per stage reached, in graph order.
    status : str
        ``"ok"``, ``"failed"`` or ``"cancelled"``.
    error : str
        The one-line reason when not ok; ``detail`` the traceback of a failed stage.
    started : float
        Wall-clock start (``time.time()``).
    """

    run: StudyRun
    records: list[StageRecord] = field(default_factory=list)
    status: str = "ok"
    error: str = ""
    detail: str = ""
    started: float = 0.0

    @property
    def entries(self) -> dict[str, Entry]:
        """Stage name -> its committed entry, for the stages that finished."""
        return {r.name: r.entry for r in self.records if r.entry is not None}

    def point(self) -> StudyPoint:
        """This run as a point of its study (what :meth:`pipeline.stage.Stage.study_report` gets)."""
        return StudyPoint(self.run.run_id, self.run.label, dict(self.run.overrides), self.entries, self.status)


def check_stages(graph: Graph, stages: list[str] | None) -> None:
    """Raise :class:`ProjectError` for a requested stage the graph does not have (before anything runs)."""
    for name in stages or ():
        if name not in graph.stages:
            raise ProjectError(f"--stages: '{name}' is not a stage (available: {', '.join(graph.stages)})")


def run_one(run: StudyRun, graph: Graph, cache: Cache, *, executor, progress: Progress, token: CancelToken,
            stages: list[str] | None = None, force: bool = False, jobs: int = 1) -> RunResult:
    """Run one study run; a failed or cancelled stage is recorded in the result, not raised."""
    result = RunResult(run, started=time.time())
    try:
        run_graph(run.project, graph, cache, executor=executor, stages=stages, force=force, jobs=jobs,
                  progress=progress, token=token, records=result.records)
    except Cancelled as exc:
        result.status, result.error = "cancelled", str(exc)
    except StageFailed as exc:
        result.status, result.error, result.detail = "failed", str(exc), exc.detail
        if exc.detail:
            log.debug(exc.detail)
    return result


def drive(runs: list[StudyRun], graph: Graph, cache: Cache, *, executor, token: CancelToken,
          progress: Progress | Callable[[StudyRun], Progress], stages: list[str] | None = None,
          force: bool = False, jobs: int = 1,
          on_done: Callable[[RunResult], None] | None = None) -> list[RunResult]:
    """Run the study's runs: one after the other, or up to ``executor.parallel_runs`` at once.

    Parameters
    ----------
    progress : Progress or callable
        One :class:`~pipeline.jobs.Progress` for all runs (runs driven at once then name their tasks
        ``<run_id>/<stage>``), or a function giving each run its own.
    on_done : callable, optional
        Called with each run's :class:`RunResult` as it ends, in the thread that drove it (the batch
        mode writes the run's results folder there).

    Returns
    -------
    list
        The results of the runs that started, in the order of ``runs`` (runs not started because of a
        cancel are left out).
    """
    check_stages(graph, stages)
    cache.begin_run()  # every entry this run uses is verified on its first use, once
    width = min(len(runs), executor.parallel_runs)

    def _one(run: StudyRun) -> RunResult | None:
        if token.cancelled:
            return None
        if callable(progress) and not isinstance(progress, Progress):
            scoped = progress(run)
        else:
            scoped = ScopedProgress(progress, run.run_id) if width > 1 else progress
        result = run_one(run, graph, cache, executor=executor, progress=scoped, token=token, stages=stages,
                         force=force, jobs=jobs)
        if on_done is not None:
            on_done(result)
        return result

    with cache.in_use():  # cache gc removes nothing while this is held
        if width <= 1:
            results = [_one(run) for run in runs]
        else:
            with ThreadPoolExecutor(max_workers=width, thread_name_prefix="sispo-run") as pool:
                results = list(pool.map(_one, runs))
    return [r for r in results if r is not None]


def run_sections(graph: Graph, result: RunResult, cache: Cache, progress: Progress,
                 token: CancelToken, hook: str = "report") -> list[tuple[str, str]]:
    """Each finished stage's report sections for one run (a broken figure becomes a note, not a lost run).

    ``hook`` is ``"report"`` (the stage's own sections) or ``"headline"`` (those that open the report).
    """
    sections = []
    with REPORT_LOCK:
        for record in result.records:
            if record.entry is None:
                continue
            stage = graph.stages[record.name]
            try:
                sections.extend(getattr(stage, hook)(report_context(stage, result.run.project, cache, record,
                                                                    progress, token), record.entry))
            except Exception as exc:
                log.warning("report section of %s failed: %s", record.name, exc)
                sections.append((stage.title, f"<p class='failed'>report section failed: {rep.escape(exc)}</p>"))
    return sections


def study_sections(graph: Graph, results: list[RunResult]) -> list[tuple[str, str]]:
    """Each stage's sections across the runs of a study (figures of a quantity against the sweep)."""
    points = [r.point() for r in results]
    sections = []
    with REPORT_LOCK:
        for stage in graph.stages.values():
            try:
                sections.extend(stage.study_report(points))
            except Exception as exc:
                log.warning("study section of %s failed: %s", stage.name, exc)
                sections.append((stage.title, f"<p class='failed'>study section failed: {rep.escape(exc)}</p>"))
    return sections
