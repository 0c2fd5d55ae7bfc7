"""Headless batch runs: project -> stage graph -> results folder.

Results folder layout (one run)::

    <output>/
      .sispo-results        marker: this folder is managed by SISPO Studio
      manifest.json         what ran, cache hits, times, versions, seeds, host
      summary.json          the numbers of every stage
      report.html           self-contained report (figures embedded)
      stages/<stage>/...    the stage's files (hard links into the cache)

A study writes one such folder per run under ``<output>/runs/<run_id>/`` and
a study-level ``summary.json`` and ``report.html`` that link them.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from .cache import Cache, Entry, default_cache_dir
from .fsutil import atomic_write_text, check_writable_dir
from .graph import Graph, StageRecord
from .jobs import CancelToken, Progress
from .manifest import build_manifest
from .project import ProjectError, load_project
from .project.study import StudyRun, expand_study
from .runs import REPORT_LOCK, RunResult, check_stages, drive, run_sections, study_sections
from . import report as rep

log = logging.getLogger("sispo.batch")
MARKER = ".sispo-results"
RESULTS_LAYOUT = 1  # version of the results folder layout (docs/batch.md); bump when a path changes


@dataclass
class RunOutcome:
    """Result of one run of a batch."""

    run: StudyRun
    folder: Path
    records: list[StageRecord]
    status: str
    error: str = ""


@dataclass
class BatchOutcome:
    """Result of a whole batch (one or many runs)."""

    folder: Path
    runs: list[RunOutcome] = field(default_factory=list)

    @property
    def status(self) -> str:
        """'ok', 'failed' or 'cancelled' (the worst over runs)."""
        states = {r.status for r in self.runs}
        if "cancelled" in states:
            return "cancelled"
        return "failed" if "failed" in states else "ok"


def check_results_dir(folder: Path) -> None:
    """Raise :class:`ProjectError` unless ``folder`` is absent, empty or ours, and writable (creates nothing)."""
    if folder.exists():
        if not folder.is_dir():
            raise ProjectError(f"output folder {folder} is a file")
        if any(folder.iterdir()) and not (folder / MARKER).exists():
            raise ProjectError(
                f"output folder {folder} exists and was not made by SISPO Studio; "
                "choose another output.dir or empty it"
            )
    try:
        check_writable_dir(folder, "output folder")
    except NotADirectoryError as exc:
        raise ProjectError(str(exc)) from None


def prepare_results_dir(folder: Path) -> None:
    """Create ``folder`` or check it is ours; never write into a user's folder."""
    check_results_dir(folder)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / MARKER).write_text("This folder is managed by SISPO Studio; its content is rewritten by batch runs.\n")


def _link_tree(entry: Entry, dst: Path) -> None:
    """Link the files the entry lists (and verified), never a stray file put into its folder."""
    for name in sorted(entry.meta.get("files", {})):
        path = entry.path / name
        target = dst / name
        target.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.link(path, target)
        except OSError:
            shutil.copy2(path, target)


def materialize(entry: Entry, cache: Cache, folder: Path) -> None:
    """Expose a stage entry (and its items) under ``folder`` as read-only hard links (copies across filesystems).

    Entry files are 0444, and so are their links: a result cannot be edited in place by accident, and one
    edited anyway fails its SHA-256 on the next run and is recomputed.

    Raises
    ------
    FileNotFoundError
        An item the entry lists is not in the cache (a results folder is never written with a frame missing).
    """
    items = {item: entry.item(item) for item in entry.item_names()}  # every item, verified, before any link
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    _link_tree(entry, folder)
    for item, item_entry in items.items():
        _link_tree(item_entry, folder / "items" / item)


def _run_report(run: StudyRun, graph: Graph, result: RunResult, manifest: dict, cache: Cache,
                progress: Progress, token: CancelToken) -> str:
    model = run.project.model
    records = result.records
    sections = run_sections(graph, result, cache, progress, token, hook="headline")  # e.g. mission / shape / bound
    sections.append(("Project", _project_table(run)))
    rows = []
    total = sum(r.seconds for r in records)
    for r in records:
        state = "cache hit" if r.cache_hit else r.status
        cls = "hit" if r.cache_hit else ("failed" if r.status == "failed" else "miss")
        items = f"{r.items_cached}/{r.items_total} cached" if r.items_total else ""
        share = f"{100 * r.seconds / total:.1f} %" if total > 0 else ""
        rows.append([r.name, rep.Raw(f"<span class='{cls}'>{rep.escape(state)}</span>"), f"{r.seconds:.3f}",
                     f"{r.cpu_s:.1f}", share, items, rep.Raw(f"<code>{r.key[:12]}</code>"), r.error])
    timing = rep.img_tag(rep.timing_figure([r.to_json() for r in records]), "stage times") if records else ""
    sections.append(("Stages", rep.table(["stage", "result", "wall [s]", "CPU [s]", "share of wall", "items",
                                          "cache key", "error"], rows, (2, 3, 4)) + timing
                     + f"<p class='muted'>Stage wall times sum to {total:.1f} s; CPU is this process's and its "
                       f"finished workers' ({manifest['host']['cpus']} CPUs).</p>"))
    sections.extend(run_sections(graph, result, cache, progress, token))
    host = manifest["host"]
    sections.append(("Run", rep.table(["field", "value"], [
        ["run", run.run_id], ["status", manifest["status"]], ["project hash", manifest["project"]["hash"][:16]],
        ["started (UTC)", manifest["started_utc"]], ["wall time [s]", manifest["wall_s"]],
        ["host", f"{host['hostname']} ({host['cpus']} CPUs, {host['platform']})"],
        ["seeds", ", ".join(f"{k}={v}" for k, v in manifest["seeds"].items())],
    ])))
    return rep.page(model.project.name, sections, subtitle=f"SISPO Studio batch report, run {run.run_id}: {run.label}")


def _project_table(run: StudyRun) -> str:
    rows = []
    for section, values in run.project.raw.items():
        if isinstance(values, dict) and section != "study":
            for key, value in values.items():
                rows.append([f"{section}.{key}", value])
    return rep.table(["field", "value (as written)"], rows)


def _write_run(result: RunResult, folder: Path, graph: Graph, cache: Cache, *, progress, token, argv,
               executor) -> RunOutcome:
    """The results folder of one finished (or failed, or cancelled) run.

    A folder that cannot be written (disk full, permissions) fails the run with one line, and the
    manifest is still written if it fits.
    """
    try:
        return _write_run_files(result, folder, graph, cache, progress=progress, token=token, argv=argv,
                                executor=executor)
    except OSError as exc:
        why = f"cannot write the results folder {folder}: {exc.strerror or exc}"
        log.info(why)  # the command line prints the run error once
        result.status, result.error = "failed", f"{result.error}; {why}" if result.error else why
        try:
            manifest = build_manifest(result.run.project, result.run.run_id, result.run.label, result.records,
                                      result.started, "failed", str(cache.root), argv)
            manifest["error"] = result.error
            atomic_write_text(folder / "manifest.json", json.dumps(manifest, indent=1))
        except OSError:
            pass  # the disk is full: the one line on stderr is all that can be said
        return RunOutcome(result.run, folder, result.records, "failed", result.error)


def _write_run_files(result: RunResult, folder: Path, graph: Graph, cache: Cache, *, progress, token, argv,
                     executor) -> RunOutcome:
    run, records, status = result.run, result.records, result.status
    prepare_results_dir(folder)
    for r in records:
        if r.entry is not None:
            try:
                materialize(r.entry, cache, folder / "stages" / r.name)
            except (FileNotFoundError, KeyError) as exc:  # damaged after the stage ran: the run cannot be trusted
                r.status, r.error = "failed", f"results folder: {exc}"
                status = "failed"
                result.status, result.error = "failed", result.error or f"{r.name}: {r.error}"
    manifest = build_manifest(run.project, run.run_id, run.label, records, result.started, status, str(cache.root),
                              argv)
    manifest["executor"] = executor.describe()  # where the tasks ran; never part of a cache key
    manifest["results_layout"] = RESULTS_LAYOUT
    if cache.damaged:
        manifest["cache_damaged"] = list(cache.damaged)  # entries found damaged, quarantined and recomputed
    atomic_write_text(folder / "manifest.json", json.dumps(manifest, indent=1))
    summary = {"run_id": run.run_id, "label": run.label, "status": status, "error": result.error,
               "overrides": run.overrides,
               "stages": {r.name: graph.stages[r.name].summary(r.entry) for r in records if r.entry is not None}}
    atomic_write_text(folder / "summary.json", json.dumps(summary, indent=1))
    if run.project.model.output.report:
        with REPORT_LOCK:
            html = _run_report(run, graph, result, manifest, cache, progress, token)
        atomic_write_text(folder / "report.html", html)
    return RunOutcome(run, folder, records, status, result.error)


def _study_report(project, graph: Graph, results: list[RunResult], outcomes: list[RunOutcome]) -> str:
    rows = []
    for o in outcomes:
        link = rep.Raw(f"<a href='runs/{rep.escape(o.run.run_id)}/report.html'>{rep.escape(o.run.run_id)}</a>")
        hits = sum(r.cache_hit for r in o.records)
        rows.append([link, o.run.label, o.status, f"{hits}/{len(o.records)}",
                     f"{sum(r.seconds for r in o.records):.2f}", o.error])
    body = rep.table(["run", "parameters", "status", "stages from cache", "time [s]", "error"], rows, (4,))
    with REPORT_LOCK:
        sections = [("Study runs", body)] + study_sections(graph, results)
    return rep.page(project.model.project.name, sections,
                    subtitle=f"{len(outcomes)} runs ({project.model.study.mode} of {len(project.model.study.axes)} axes)")


def ref_name(project) -> str:
    """The cache ref of a project file: a hash of its resolved path plus its (capped) file name."""
    import hashlib

    where = str(project.path.resolve()) if project.path else f"unsaved:{project.model.project.name}"
    stem = project.path.stem if project.path else "unsaved"
    return f"{hashlib.sha256(where.encode('utf-8', 'surrogatepass')).hexdigest()[:16]}-{stem[:48]}"


def run_batch(path: str | os.PathLike, *, stages: list[str] | None = None, force: bool = False, jobs: int = 1,
              cache_dir: str | os.PathLike | None = None, out_dir: str | os.PathLike | None = None,
              progress: Progress | None = None, token: CancelToken | None = None, graph: Graph | None = None,
              argv: list[str] | None = None, executor=None) -> BatchOutcome:
    """Run a project file (or study) headless and write its results folder.

    The runs go through :func:`pipeline.runs.drive` (the GUI's driver too): one after the other, or up
    to ``executor.parallel_runs`` at once; each run's folder is written as soon as the run ends.

    Parameters
    ----------
    executor : pipeline.executors.Executor, optional
        Where task units run, already opened (the caller closes it); default: this process with ``jobs``
        threads. The results and cache keys do not depend on it.

    Raises
    ------
    ProjectError
        Invalid project or stage list (before anything is written).
    ExecutorError
        The executor's workers cannot use the cache (before anything is written).
    """
    project = load_project(path)
    if graph is None:
        from .stages import default_graph

        graph = default_graph()
    check_stages(graph, stages)
    runs = expand_study(project)
    root = Path(out_dir).resolve() if out_dir is not None else project.output_dir
    try:  # both checked before either is created
        check_writable_dir(cache_dir if cache_dir is not None else default_cache_dir(), "cache folder")
    except NotADirectoryError as exc:
        raise ProjectError(str(exc)) from None
    check_results_dir(root)
    cache = Cache(cache_dir)
    if executor is None:
        from .executors import LocalExecutor

        executor = LocalExecutor()
    executor.prepare(cache)
    prepare_results_dir(root)
    progress = progress or Progress()
    token = token or CancelToken()
    outcome = BatchOutcome(root)
    written: dict[str, RunOutcome] = {}

    def _done(result: RunResult) -> None:
        folder = root if len(runs) == 1 else root / "runs" / result.run.run_id
        written[result.run.run_id] = _write_run(result, folder, graph, cache, progress=progress, token=token,
                                                argv=argv, executor=executor)

    with cache.in_use():  # until the ref names this run's entries, gc must not see them as unused
        results = drive(runs, graph, cache, executor=executor, token=token, progress=progress, stages=stages,
                        force=force, jobs=jobs, on_done=_done)
        outcome.runs = [written[r.run.run_id] for r in results]
        keys = [r.key for o in outcome.runs for r in o.records if r.entry is not None]
        # one ref per project file (by its resolved path, so two quick.sispo in different folders keep their
        # own); a partial run (--stages) adds its keys to the file's ref instead of replacing the full run's
        cache.put_ref(ref_name(project), keys, {"project": str(project.path.resolve()) if project.path else None},
                      merge=bool(stages))
    if len(runs) > 1:
        atomic_write_text(root / "summary.json", json.dumps({
            "study": project.model.project.name, "mode": project.model.study.mode,
            "runs": [{"run_id": o.run.run_id, "label": o.run.label, "status": o.status,
                      "folder": str(o.folder.relative_to(root))} for o in outcome.runs]}, indent=1))
        atomic_write_text(root / "report.html", _study_report(project, graph, results, outcome.runs))
    return outcome
