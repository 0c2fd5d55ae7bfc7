"""Background runs of the stage graph and the jobs panel (progress, ETA, cancel, retry, log).

:class:`RunController` runs one or more projects (a study's runs) through :func:`pipeline.runs.drive`,
the batch mode's driver, in a worker thread. The pipeline's :class:`~pipeline.jobs.Progress` events and
``sispo.*`` log records are forwarded to the GUI thread by queued signals; cancel sets the
run's :class:`~pipeline.jobs.CancelToken`, which the stages check between items and the render
workers every 50 ms (their process groups are killed). Finished items are cached one by one,
so *Retry failed* re-runs the graph and computes only what failed or was not reached.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from pathlib import Path

from PySide6.QtCore import QObject, Qt, Signal
from PySide6.QtWidgets import (QHBoxLayout, QLabel, QLineEdit, QPlainTextEdit, QProgressBar, QPushButton, QSpinBox, QSplitter,
                               QTableWidget, QTableWidgetItem, QVBoxLayout, QWidget)

from pipeline.cpus import usable_cpus
from pipeline.jobs import CancelToken, Cancelled, Progress


class _LogForwarder(logging.Handler):
    def __init__(self, emit_line):
        super().__init__(logging.INFO)
        self._emit_line = emit_line
        self.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s", "%H:%M:%S"))

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self._emit_line(self.format(record))
        except RuntimeError:  # the panel is gone
            pass


class RunController(QObject):
    """Runs projects through the graph off the GUI thread; signals arrive in the GUI thread."""

    task_event = Signal(str, str, object)  # run label, event, task snapshot (dict)
    log_line = Signal(str)
    run_finished = Signal(str, str, object)  # status ('ok', 'failed', 'cancelled'), error, {label: records}

    def __init__(self, parent=None):
        super().__init__(parent)
        self._thread: threading.Thread | None = None
        self.token: CancelToken | None = None
        self.cancel_requested_at = 0.0
        self.scheduler = ""  # empty: the local executor; else a Dask scheduler (tcp://HOST:PORT, local-cluster:N)

    def _executor(self):
        """A started executor for this run (None: local), closed by the caller."""
        if not self.scheduler:
            return None
        from pipeline.executors import make_executor

        self._send(self.log_line, f"executor: dask at {self.scheduler}")
        return make_executor("dask", self.scheduler).open()

    @property
    def running(self) -> bool:
        """True while a run is in progress."""
        return self._thread is not None and self._thread.is_alive()

    def start(self, runs: list[tuple[str, object]], cache, graph, jobs: int = 1, stages=None) -> bool:
        """Start running ``runs`` (label, project) pairs; False when a run is already going.

        The runs go through :func:`pipeline.runs.drive`, the batch mode's driver: the same ``--stages``
        check, and a study's runs at once when the executor runs several (a Dask cluster).
        """
        from pipeline.executors import LocalExecutor
        from pipeline.project.study import StudyRun
        from pipeline.runs import drive

        study = [StudyRun(label, label, {}, project) for label, project in runs]

        def body(token, results) -> tuple[str, str]:
            executor = self._executor() or LocalExecutor()

            def done(result) -> None:
                self._send(self.log_line, f"run {result.run.label}: {result.status}"
                           + (f": {result.error}" if result.error and result.status == "failed" else ""))
                if result.detail:
                    self._send(self.log_line, result.detail.rstrip())

            try:
                for run in study:
                    results[run.label] = []
                    self._send(self.log_line, f"run {run.label}: started")
                outcomes = drive(study, graph, cache, executor=executor, token=token, stages=stages, jobs=jobs,
                                 progress=lambda run: self._progress(run.label), on_done=done)
            finally:
                executor.close()
            for outcome in outcomes:
                results[outcome.run.label] = outcome.records
            token.check()
            failed = [o for o in outcomes if o.status == "failed"]
            return ("failed", failed[-1].error) if failed else ("ok", "")

        return self._launch(body)

    def start_export(self, path, out_dir, cache, jobs: int = 1) -> bool:
        """Write a results folder with ``report.html`` for a saved project (:func:`pipeline.batch.run_batch`)."""
        from pipeline.batch import run_batch

        def body(token, results) -> tuple[str, str]:
            executor = self._executor()
            try:
                outcome = run_batch(path, out_dir=out_dir, cache_dir=cache.root, jobs=jobs,
                                    progress=self._progress("export"), token=token, executor=executor)
            finally:
                if executor is not None:
                    executor.close()
            for run in outcome.runs:
                results[run.run.run_id] = run.records
            self._send(self.log_line, f"report: {Path(outcome.folder) / 'report.html'} ({outcome.status})")
            return outcome.status, "; ".join(r.error for r in outcome.runs if r.error)

        return self._launch(body)

    def cancel(self) -> None:
        """Request cancellation (stages stop between items; workers are killed)."""
        if self.token is not None and self.running:
            self.cancel_requested_at = time.monotonic()
            self.token.cancel("cancelled from the GUI")

    def wait(self, timeout: float | None = None) -> bool:
        """Join the worker thread; True when it ended."""
        if self._thread is not None:
            self._thread.join(timeout)
        return not self.running

    def _send(self, signal, *args) -> None:
        try:
            signal.emit(*args)
        except RuntimeError:  # the window was closed while the run went on
            pass

    def _progress(self, label: str) -> Progress:
        progress = Progress()
        progress.subscribe(lambda event, task: self._send(self.task_event, label, event, _snapshot(task)))
        return progress

    def _launch(self, body) -> bool:
        if self.running:
            return False
        self.token = CancelToken()
        self._thread = threading.Thread(target=self._work, args=(body, self.token), daemon=True, name="sispo-run")
        self._thread.start()
        return True

    def _work(self, body, token) -> None:
        handler = _LogForwarder(lambda line: self._send(self.log_line, line))
        logger = logging.getLogger("sispo")
        logger.addHandler(handler)
        if logger.level == logging.NOTSET or logger.level > logging.INFO:
            logger.setLevel(logging.INFO)
        results: dict = {}
        try:
            status, error = body(token, results)
        except Cancelled as exc:
            status, error = "cancelled", str(exc)
            self._send(self.log_line, f"cancelled: {exc}")
        except Exception as exc:  # never lost silently: shown in the log and the status line
            status, error = "failed", f"{type(exc).__name__}: {exc}"
            self._send(self.log_line, f"run failed: {error}")
        finally:
            logger.removeHandler(handler)
        self._send(self.run_finished, status, error, results)


class RunStatus:
    """What the window says about its runs: a small state machine (no Qt).

    States: ``idle`` (no project), ``stale`` (stages to run), ``done`` (up to date, or the last run
    finished), ``running``, ``cancelling`` (cancel requested, the run not yet stopped), ``failed``.
    The stage-state refreshes that edits and finished items cause (``refreshed``) never take a running or
    cancelling run back to ``stale``: while a run goes on, the line says what it is doing.

    Transitions (anything else raises ``ValueError``, so a wrong sequence is loud in the tests)::

        idle/stale/done/failed --refreshed(stale?)--> stale | done   (failed stays failed until an edit)
        idle/stale/done/failed --start--> running
        running --cancel--> cancelling
        running/cancelling --finished(ok)--> done                 (then refreshed: stale if edited meanwhile)
        running/cancelling --finished(cancelled)--> stale
        running/cancelling --finished(failed)--> failed
    """

    STATES = ("idle", "stale", "running", "cancelling", "done", "failed")

    def __init__(self):
        self.state = "idle"
        self.stale: list[str] = []
        self.current = ""  # running: the stage at work and its items
        self.note = ""  # the last run's outcome ('cancelled', the error)

    def _need(self, *allowed: str, event: str) -> None:
        if self.state not in allowed:
            raise ValueError(f"run status: '{event}' is not allowed in state '{self.state}'")

    def refreshed(self, stale: list[str] | None, edited: bool = False) -> str:
        """New stage states (``None``: no project). A running or cancelling run keeps its state."""
        self.stale = list(stale or [])
        if self.state in ("running", "cancelling"):
            return self.state
        if stale is None:
            self.state, self.note = "idle", ""
        elif self.state == "failed" and not edited:
            pass  # the failure stays on screen until the next edit or run
        else:
            self.state = "stale" if self.stale else "done"
            if edited:
                self.note = ""
        return self.state

    def start(self) -> str:
        """A run was started."""
        self._need("idle", "stale", "done", "failed", event="start")
        self.state, self.current, self.note = "running", "", ""
        return self.state

    def progress(self, stage: str, items: str) -> None:
        """A stage of the running run reported progress."""
        if self.state in ("running", "cancelling"):
            self.current = f"{stage} {items}".strip()

    def cancel(self) -> str:
        """Cancel was requested."""
        self._need("running", "cancelling", event="cancel")
        self.state = "cancelling"
        return self.state

    def finished(self, status: str, error: str = "") -> str:
        """The run ended with ``status`` 'ok', 'cancelled' or 'failed'."""
        self._need("running", "cancelling", event=f"finished({status})")
        self.current = ""
        if status == "failed":
            self.state, self.note = "failed", error
        elif status == "cancelled":
            self.state, self.note = "stale", "cancelled"
        else:  # the window's refresh of the stage states that follows says whether an edit made it stale
            self.state, self.note = "done", ""
        return self.state

    def text(self) -> str:
        """The status line's first part."""
        if self.state == "idle":
            return "no project"
        if self.state == "running":
            return "running" + (f": {self.current}" if self.current else "...")
        if self.state == "cancelling":
            return "cancelling" + (f" ({self.current})" if self.current else "...")
        if self.state == "failed":
            return "failed" + (f": {self.note}" if self.note else "")
        if self.state == "stale":
            return ("cancelled; " if self.note == "cancelled" else "") + "stale: " + ", ".join(self.stale)
        return "up to date"


def _snapshot(task) -> dict:
    return {"name": task.name, "total": task.total, "done": task.done, "cached": task.cached, "failed": task.failed,
            "status": task.status, "message": task.message, "fraction": task.fraction, "eta_s": task.eta_s}


def format_eta(seconds: float | None) -> str:
    """``None`` -> '', 75 -> '1:15'."""
    if seconds is None:
        return ""
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


class JobsPanel(QWidget):
    """Per-stage progress rows, Run/Cancel/Retry buttons, worker count and the run log."""

    COLUMNS = ("run", "stage", "status", "progress", "items", "ETA", "message")
    VISIBLE_ROWS = 6  # the six stages of the default graph

    status_changed = Signal()

    def __init__(self, parent=None):
        super().__init__(parent)
        self.run_button = QPushButton("Run")
        self.run_button.setToolTip("Run the stale stages in the background (F5)")
        self.cancel_button = QPushButton("Cancel")
        self.cancel_button.setEnabled(False)
        self.retry_button = QPushButton("Retry failed")
        self.retry_button.setToolTip("Run again: finished frames come from the cache, failed ones are computed")
        self.retry_button.setEnabled(False)
        self.workers = QSpinBox()
        self.workers.setRange(1, max(1, os.cpu_count() or 1))
        self.workers.setValue(usable_cpus())  # as the batch mode's --jobs default
        self.workers.setPrefix("workers ")
        self.scheduler = QLineEdit()
        self.scheduler.setPlaceholderText("local executor (or tcp://HOST:8786, local-cluster:N)")
        self.scheduler.setToolTip("Empty: run here. A Dask scheduler address, or local-cluster:N to start N workers.")
        self.state = QLabel("idle")
        top = QHBoxLayout()
        for w in (self.run_button, self.cancel_button, self.retry_button, self.workers, self.scheduler):
            top.addWidget(w)
        top.addWidget(self.state, 1)
        self.table = QTableWidget(0, len(self.COLUMNS))
        self.table.setHorizontalHeaderLabels(self.COLUMNS)
        self.table.verticalHeader().setVisible(False)
        self.table.horizontalHeader().setStretchLastSection(True)
        # compact rows, and the table beside the log (not above it): every stage of a run is visible at the
        # default window size without scrolling (it showed two rows)
        self.table.verticalHeader().setDefaultSectionSize(self.fontMetrics().height() + 6)
        self.table.setMinimumHeight(self.rows_height(self.VISIBLE_ROWS))
        self.log = QPlainTextEdit()
        self.log.setReadOnly(True)
        self.log.setMaximumBlockCount(5000)
        split = QSplitter(Qt.Horizontal)
        split.addWidget(self.table)
        split.addWidget(self.log)
        split.setStretchFactor(0, 3)
        split.setStretchFactor(1, 2)
        self.split = split
        layout = QVBoxLayout(self)
        layout.setContentsMargins(2, 2, 2, 2)
        layout.addLayout(top)
        layout.addWidget(split, 1)
        self._rows: dict[tuple[str, str], int] = {}
        self.controller = RunController(self)
        self.controller.task_event.connect(self.on_task, Qt.QueuedConnection)
        self.controller.log_line.connect(self.log.appendPlainText, Qt.QueuedConnection)
        self.controller.run_finished.connect(self._on_finished, Qt.QueuedConnection)
        self.cancel_button.clicked.connect(self.cancel)
        self.last_status = ""
        self.status = RunStatus()

    def rows_height(self, rows: int) -> int:
        """Pixel height of the table showing ``rows`` rows, its header and frame, without a scroll bar."""
        return (rows * self.table.verticalHeader().defaultSectionSize() + self.table.horizontalHeader().sizeHint().height()
                + 2 * self.table.frameWidth() + 2)

    def cancel(self) -> None:
        """Request cancellation of the running run (the status says 'cancelling' until it has stopped)."""
        if self.controller.running and self.status.state == "running":
            self.status.cancel()
            self.state.setText("cancelling...")
            self.status_changed.emit()
        self.controller.cancel()

    def show_plan(self, states: dict) -> None:
        """Between runs: one row per stage of the parameters on screen (stale, or cached)."""
        if self.controller.running:
            return
        self.table.setRowCount(0)
        self._rows.clear()
        for name, state in states.items():
            self.on_task("", "plan", {"name": name, "total": 0, "done": 0, "cached": 0, "failed": 0,
                                      "status": "stale" if state.stale else "cached", "message": state.error or "",
                                      "fraction": 0.0 if state.stale else 1.0, "eta_s": None})

    def begin(self, launch) -> bool:
        """Clear the rows and start a run: ``launch(controller, jobs)`` calls one of the controller's starts."""
        self.controller.scheduler = self.scheduler.text().strip()
        if self.status.state in ("running", "cancelling"):  # the last run's end not yet delivered
            return False
        if not launch(self.controller, self.workers.value()):
            return False
        self.table.setRowCount(0)
        self._rows.clear()
        self.last_status = "running"
        self.status.start()
        self.state.setText("running...")
        self.run_button.setEnabled(False)
        self.retry_button.setEnabled(False)
        self.cancel_button.setEnabled(True)
        self.status_changed.emit()
        return True

    def on_task(self, label: str, event: str, task: dict) -> None:
        """Update (or add) the row of one stage of one run."""
        key = (label, task["name"])
        if key not in self._rows:
            row = self.table.rowCount()
            self.table.insertRow(row)
            self._rows[key] = row
            bar = QProgressBar()
            bar.setRange(0, 1000)
            self.table.setCellWidget(row, 3, bar)
        row = self._rows[key]
        items = f"{task['done']}/{task['total']}" + (f" ({task['cached']} cached)" if task["cached"] else "") + (
            f", {task['failed']} failed" if task["failed"] else "")
        if event == "plan":
            items = ""
        elif task["status"] == "running":
            self.status.progress(task["name"], f"{task['done']}/{task['total']}")
            self.status_changed.emit()
        for col, text in ((0, label), (1, task["name"]), (2, task["status"]), (4, items),
                          (5, format_eta(task["eta_s"]) if task["status"] == "running" else ""),
                          (6, task["message"])):
            self.table.setItem(row, col, QTableWidgetItem(text))
        self.table.cellWidget(row, 3).setValue(int(1000 * task["fraction"]))

    def _on_finished(self, status: str, error: str, _results) -> None:
        self.last_status = status
        self.status.finished(status, error)
        extra = ""
        if status == "cancelled" and self.controller.cancel_requested_at:
            extra = f" ({time.monotonic() - self.controller.cancel_requested_at:.2f} s after cancel)"
            self.controller.cancel_requested_at = 0.0
        self.state.setText(f"{status}{extra}" + (f": {error}" if error and status == "failed" else ""))
        self.run_button.setEnabled(True)
        self.cancel_button.setEnabled(False)
        self.retry_button.setEnabled(status in ("failed", "cancelled"))
        self.status_changed.emit()
