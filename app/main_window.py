"""Main window of SISPO Studio.

Left: parameter forms generated from the schema. Centre: tabs — *Fly-by* (pyvista 3D view and
the live quick-look preview with frame facts), *Frames*, *Compression*, *Reconstruction*,
*Performance*, *Study* — above a timeline shared by all of them. Bottom: the jobs panel. The
status bar says which stages are stale for the parameters on screen. Every edit goes through
:class:`app.document.ProjectDocument`, so ``sispo --batch`` on the saved file does the same work.
"""

from __future__ import annotations

import sys
import threading
from dataclasses import dataclass
from pathlib import Path

from PySide6.QtCore import Qt, QTimer, Signal
from PySide6.QtGui import QAction, QKeySequence
from PySide6.QtWidgets import (QApplication, QDockWidget, QLabel, QMainWindow, QSplitter, QTabWidget, QVBoxLayout,
                               QWidget)

from pipeline.cache import Cache
from pipeline.project import ProjectError
from pipeline.staleness import changed_stages, stage_states
from pipeline.stages import default_graph
from viewer.quicklook_widget import QuickLookWidget

from .document import ProjectDocument
from .file_actions import EXAMPLES, FileActions, settings
from .forms import ProjectForms
from .jobs_panel import JobsPanel
from .tab_analysis import PerformanceTab, StudyTab
from .tab_frames import CompressionTab, FramesTab
from .tab_reconstruction import ReconstructionTab
from .timeline import Timeline

AUTOSAVE_MS = 30_000


@dataclass
class ResultContext:
    """What a result tab reads: the project on screen, the cache, its stage states and the frame."""

    project: object
    cache: Cache
    graph: object
    states: dict | None
    frame: int
    last_records: list | None = None


class MainWindow(FileActions, QMainWindow):
    """The SISPO Studio window."""

    scene_ready = Signal(int, object)  # generation, payload

    def __init__(self, project_path: str | None = None, cache_dir: str | None = None, defer_3d: bool = True):
        super().__init__()
        self.setObjectName("SisPoMainWindow")
        self.setAcceptDrops(True)
        self.resize(1500, 950)
        self.document: ProjectDocument | None = None
        self.cache = Cache(cache_dir)
        self.graph = default_graph()
        self.states: dict | None = None
        self.last_records: list | None = None
        self.changed: list[str] = []
        self._scene_generation = 0
        self._closed = False
        self.scene_arrays = None
        self.forms = ProjectForms()
        self.forms.edited.connect(self.apply_edit)
        self.preview = QuickLookWidget()
        self.scene_view = None
        self._view_host = QWidget()
        self._view_layout = QVBoxLayout(self._view_host)
        self._view_layout.setContentsMargins(0, 0, 0, 0)
        self._view_placeholder = QLabel("3D view starting...")
        self._view_layout.addWidget(self._view_placeholder)
        flyby = QSplitter(Qt.Horizontal)
        flyby.addWidget(self._view_host)
        flyby.addWidget(self.preview)
        flyby.setSizes([700, 500])
        self.tabs = QTabWidget()
        self.tabs.addTab(flyby, "Fly-by")
        self.result_tabs = [FramesTab(), CompressionTab(), ReconstructionTab(), PerformanceTab(), StudyTab()]
        for tab in self.result_tabs:
            self.tabs.addTab(tab, tab.title)
        self.tabs.currentChanged.connect(lambda _: self.refresh_results())
        self.timeline = Timeline()
        self.timeline.frame_changed.connect(self._frame_requested)
        self.banner = QLabel()
        self.banner.setWordWrap(True)
        self.banner.setTextInteractionFlags(Qt.TextSelectableByMouse)
        central = QWidget()
        layout = QVBoxLayout(central)
        layout.setContentsMargins(4, 4, 4, 4)
        layout.addWidget(self.banner)
        layout.addWidget(self.tabs, 1)
        layout.addWidget(self.timeline)
        self.setCentralWidget(central)
        self.jobs = JobsPanel()
        self.jobs.run_button.clicked.connect(self.run)
        self.jobs.retry_button.clicked.connect(self.retry)
        self.jobs.controller.run_finished.connect(self._on_run_finished, Qt.QueuedConnection)
        for title, widget, area, name in (("Parameters", self.forms, Qt.LeftDockWidgetArea, "params"),
                                          ("Jobs", self.jobs, Qt.BottomDockWidgetArea, "jobs")):
            dock = QDockWidget(title)
            dock.setObjectName(f"dock_{name}")
            dock.setWidget(widget)
            self.addDockWidget(area, dock)
            setattr(self, f"{name}_dock", dock)
        self.resizeDocks([self.params_dock], [360], Qt.Horizontal)
        self.resizeDocks([self.jobs_dock], [self.jobs.rows_height(JobsPanel.VISIBLE_ROWS) + 48], Qt.Vertical)
        self.stale_label = QLabel("")
        self.jobs.status_changed.connect(self.show_status)
        self.statusBar().addPermanentWidget(self.stale_label, 1)
        self.scene_ready.connect(self._on_scene_ready, Qt.QueuedConnection)
        self._frame_timer = QTimer(self, singleShot=True, interval=0)
        self._frame_timer.timeout.connect(self._show_pending_frame)
        self._scene_timer = QTimer(self, singleShot=True, interval=250)
        self._scene_timer.timeout.connect(self._compute_scene)
        self.autosave_timer = QTimer(self, interval=AUTOSAVE_MS)
        self.autosave_timer.timeout.connect(self.autosave)
        self.autosave_timer.start()
        self._build_menus()
        self._restore_layout()
        self.update_title()
        if not defer_3d:
            self._make_scene_view()
        if project_path:
            self.open_project(project_path)
        else:
            self.notify("<b>No project open.</b> File → New from example, File → Open, or drop a .sispo file here.")

    # --- layout -------------------------------------------------------------------------------
    def _build_menus(self) -> None:
        bar = self.menuBar()
        file_menu = bar.addMenu("&File")
        new_menu = file_menu.addMenu("&New from example")
        for example in sorted(EXAMPLES.glob("*.sispo")):
            new_menu.addAction(example.name, lambda n=example.name: self.new_from_example(n))
        self._action(file_menu, "&Open...", self.open_dialog, QKeySequence.Open)
        self.recent_menu = file_menu.addMenu("Open &recent")
        self._fill_recent_menu()
        self._action(file_menu, "&Save", self.save, QKeySequence.Save)
        self._action(file_menu, "Save &As...", self.save_as, QKeySequence.SaveAs)
        file_menu.addSeparator()
        self._action(file_menu, "&Import SISPO definition.json...", self.import_dialog)
        self._action(file_menu, "&Export report...", self.export_report)
        file_menu.addSeparator()
        self._action(file_menu, "&Quit", self.close, QKeySequence.Quit)
        edit = bar.addMenu("&Edit")
        self.undo_action = self._action(edit, "&Undo", self.undo, QKeySequence.Undo)
        self.redo_action = self._action(edit, "&Redo", self.redo, QKeySequence.Redo)
        run = bar.addMenu("&Run")
        self._action(run, "&Run stale stages", self.run, QKeySequence("F5"))
        self._action(run, "Run the whole &study", self.run_study, QKeySequence("Shift+F5"))
        self._action(run, "&Cancel", self.jobs.cancel, QKeySequence("Esc"))
        view = bar.addMenu("&View")
        view.addAction(self.params_dock.toggleViewAction())
        view.addAction(self.jobs_dock.toggleViewAction())

    def _action(self, menu, text, slot, shortcut=None) -> QAction:
        action = menu.addAction(text, slot)
        if shortcut is not None:
            action.setShortcut(shortcut)
        return action

    def _make_scene_view(self) -> None:
        from viewer.scene3d_widget import SceneView

        if self.scene_view is not None:
            return
        self.scene_view = SceneView(self._view_host)
        self._view_layout.removeWidget(self._view_placeholder)
        self._view_placeholder.deleteLater()
        self._view_layout.addWidget(self.scene_view)
        from . import results  # the rendered frame (or the preview) over the 3D camera view

        self.scene_view.frame_source = lambda k: results.overlay_frame(self.result_context(), k, self.preview)
        self.preview.frame_shown.connect(self.scene_view.refresh_overlay)
        if self.scene_arrays is not None:
            self.scene_view.set_scene(*self.scene_arrays)
            self.scene_view.show_frame(self.timeline.frame)

    def showEvent(self, event) -> None:  # noqa: N802 (Qt naming)
        super().showEvent(event)
        if self.scene_view is None:  # after the first frame is on screen: VTK costs about a second
            QTimer.singleShot(50, self._make_scene_view)

    def _restore_layout(self) -> None:
        s = settings()
        if s.value("geometry") is not None:
            self.restoreGeometry(s.value("geometry"))
        if s.value("state") is not None:
            self.restoreState(s.value("state"))

    def save_layout(self) -> None:
        """Remember window geometry and dock layout."""
        s = settings()
        s.setValue("geometry", self.saveGeometry())
        s.setValue("state", self.saveState())
        s.sync()

    def notify(self, html: str, error: bool = False) -> None:
        """Show a message in the banner above the tabs."""
        self.banner.setText(html)
        self.banner.setStyleSheet("color: #c62828;" if error else "")

    def update_title(self) -> None:
        """Window title with the project name, file and the dirty marker."""
        d = self.document
        if d is None:
            self.setWindowTitle("SISPO Studio")
            return
        name = d.path.name if d.path else "unsaved"
        self.setWindowTitle(f"{d.project.model.project.name} ({name})[*] — SISPO Studio")
        self.setWindowModified(d.dirty)
        self.undo_action.setEnabled(d.can_undo)
        self.redo_action.setEnabled(d.can_redo)

    # --- document -----------------------------------------------------------------------------
    def set_document(self, document: ProjectDocument) -> None:
        """Show a document: forms, stage states, scene (computed in the background)."""
        self.document = document
        self.forms.load(document)
        self.states, self.changed, self.last_records = None, [], None
        self._project_changed(reset_frame=True)
        m = document.project.model
        scene = (f"closest approach {m.encounter.distance / 1e3:.6g} km at {m.encounter.speed / 1e3:.6g} km/s, "
                 f"{m.sampling.frames} frames over {m.sampling.duration:g} s"
                 if m.scene.kind == "flyby" else f"{m.sampling.frames} frames from "
                 + ("given states" if m.scene.kind == "states" else "CCSDS OEM/AEM files"))
        self.notify(f"<b>{m.project.name}</b> ({document.path.name if document.path else 'unsaved'}, schema "
                    f"{m.schema_version}): {scene}, {m.instrument.width}×{m.instrument.height} px")

    def apply_edit(self, path: str, value) -> bool:
        """Apply one form edit; an invalid value shows the batch mode's message under the field."""
        if self.document is None:
            return False
        try:
            changed = self.document.edit({path: value})
        except ProjectError as exc:
            self.forms.show_error(path, str(exc), exc.field)
            self.statusBar().showMessage(f"not applied: {exc}", 10000)
            return False
        self.forms.editors[path].set_error("") if path in self.forms.editors else None
        self.forms.clear_errors()
        if changed:
            self.forms.editors[path].set_value(self.document.value(path)) if path in self.forms.editors else None
            if path.split(".")[0] in ("body", "bodies"):  # the Body page and the Bodies list show the primary
                self.forms.load(self.document)
            self._project_changed()
        return True

    def undo(self) -> None:
        """Undo the last parameter edit."""
        if self.document is not None and self.document.undo():
            self.forms.load(self.document)
            self._project_changed()

    def redo(self) -> None:
        """Redo the last undone edit."""
        if self.document is not None and self.document.redo():
            self.forms.load(self.document)
            self._project_changed()

    def _project_changed(self, reset_frame: bool = False) -> None:
        self.update_title()
        self.refresh_states(edited=True)
        self._reset_frame = reset_frame
        self._scene_timer.start()

    # --- staleness ----------------------------------------------------------------------------
    def refresh_states(self, edited: bool = False) -> None:
        """Recompute the stage keys; the status line says what runs or lists stale stages and those the
        last edit changed (:class:`app.jobs_panel.RunStatus`: never 'stale' while a run is going)."""
        if self.document is None:
            self.jobs.status.refreshed(None)
            self.show_status()
            return
        before = self.states
        self.states = stage_states(self.document.project, self.graph, self.cache)
        if before is not None:
            self.changed = changed_stages(before, self.states)
        self.jobs.status.refreshed([n for n, s in self.states.items() if s.stale], edited=edited)
        if edited or not self.jobs.last_status:  # after a run its rows stay until the next edit
            self.jobs.show_plan(self.states)
        self.show_status()
        self.refresh_results()

    def show_status(self) -> None:
        """The status line: the run state, a ✓/✗ per stage, and the stages the last edit changed."""
        text = self.jobs.status.text()
        if not self.jobs.last_status:  # no run yet in this window: the panel says what a run would do
            self.jobs.state.setText(self.jobs.status.state)
        if self.states is not None and self.document is not None:
            text += "   [" + "  ".join(f"{n} {'✗' if s.stale else '✓'}" for n, s in self.states.items()) + "]"
            if self.changed:
                text += "   last edit changed: " + ", ".join(self.changed)
        self.stale_label.setText(text)

    def stale_stages(self) -> list[str]:
        """Names of the stages that must run for the parameters on screen."""
        return [n for n, s in (self.states or {}).items() if s.stale]

    # --- scene, timeline ----------------------------------------------------------------------
    def _compute_scene(self) -> None:
        self._scene_generation += 1
        generation, project = self._scene_generation, self.document.project
        self.preview.facts.setText("computing the scene and truth shape...")
        threading.Thread(target=self._scene_worker, args=(generation, project), daemon=True).start()

    def _scene_worker(self, generation: int, project) -> None:
        """Scene geometry and truth mesh off the GUI thread; comes back by a queued signal (latest wins)."""
        try:
            from pipeline.scene.compute import build_scene
            from pipeline.scene.shapes import build_truth

            table = build_scene(project.model, project.directory)
            truth = build_truth(project.model.body, project.directory, float(table.arrays["gsd_m"].min()))
            arrays = table.arrays
            if project.model.secondaries:  # a multiple system: the other bodies' meshes ride with the arrays
                from viewer.scene3d_bodies import MESHES

                gsd = float(table.arrays["gsd_m"].min())
                arrays = {**arrays, MESHES: [(t.vertices, t.faces) for t in
                                             (build_truth(b, project.directory, gsd) for b in project.model.secondaries)]}
            payload = (project, arrays, truth)
        except Exception as exc:  # shown in the preview pane, never a crash
            payload = exc
        try:
            self.scene_ready.emit(generation, payload)
        except RuntimeError:  # the window was closed while the scene was computed
            pass

    def _on_scene_ready(self, generation: int, payload) -> None:
        if generation != self._scene_generation or self._closed:
            return  # an edit came after this scene was started, or the window is closed
        if isinstance(payload, Exception):
            self.preview.facts.setText(f"preview unavailable: {type(payload).__name__}: {payload}")
            return
        project, arrays, truth = payload
        model = project.model
        self.scene_arrays = (arrays, truth.vertices, truth.faces, model.instrument)
        self.preview.set_scene(arrays, truth.vertices, truth.faces, model)
        if self.scene_view is not None:
            self.scene_view.set_scene(*self.scene_arrays)
        count = int(arrays["t_s"].size)
        import numpy as np

        closest = int(np.argmin(arrays["distance_m"]))
        current = closest if getattr(self, "_reset_frame", True) else min(self.timeline.frame, count - 1)
        self.timeline.set_clock(arrays["tdb_jd1"], arrays["tdb_jd2"])  # UTC / TDB readout
        self.timeline.set_count(count, current)

    def _frame_requested(self, _k: int) -> None:
        self._frame_timer.start()  # coalesced: the latest frame is shown once the event queue is idle

    def _show_pending_frame(self) -> None:
        k = self.timeline.frame
        if self.scene_arrays is None or k >= int(self.scene_arrays[0]["t_s"].size):
            return
        self.preview.show_frame(k)
        if self.scene_view is not None and self.tabs.currentIndex() == 0:
            self.scene_view.show_frame(k)
        self.refresh_results(frame_only=True)

    # --- results ------------------------------------------------------------------------------
    def result_context(self) -> ResultContext:
        """The context the result tabs read."""
        return ResultContext(self.document.project if self.document else None, self.cache, self.graph, self.states,
                             self.timeline.frame, self.last_records)

    def refresh_results(self, frame_only: bool = False) -> None:
        """Update the visible result tab (the others update when shown)."""
        tab = self.tabs.currentWidget()
        if self.document is None or not hasattr(tab, "update_results"):
            if tab is self.tabs.widget(0) and self.scene_view is not None and self.scene_arrays is not None:
                self.scene_view.show_frame(self.timeline.frame)
            return
        if frame_only and not isinstance(tab, (FramesTab, CompressionTab)):
            return
        try:
            tab.update_results(self.result_context())
        except Exception as exc:  # a broken result must not break the window
            self.statusBar().showMessage(f"{tab.title}: {type(exc).__name__}: {exc}", 15000)

    # --- runs ---------------------------------------------------------------------------------
    def run(self) -> bool:
        """Run the stale stages of the project on screen in the background."""
        if self.document is None:
            return False
        project = self.document.project
        return self.jobs.begin(lambda c, jobs: c.start([("main", project)], self.cache, self.graph, jobs=jobs))

    def retry(self) -> bool:
        """Run again: finished items come from the cache, failed and missing ones are computed."""
        return self.run()

    def run_study(self) -> bool:
        """Run every run of the project's study (one run when it has no axes)."""
        from pipeline.project.study import expand_study

        if self.document is None:
            return False
        try:
            runs = [(r.run_id, r.project) for r in expand_study(self.document.project)]
        except ProjectError as exc:
            self.notify(f"study: {exc}", error=True)
            return False
        return self.jobs.begin(lambda c, jobs: c.start(runs, self.cache, self.graph, jobs=jobs))

    def start_export(self, path: Path, folder: Path) -> bool:
        """Export a results folder and report in the background (stages from the cache)."""
        return self.jobs.begin(lambda c, jobs: c.start_export(path, folder, self.cache, jobs=jobs))

    def _on_run_finished(self, status: str, error: str, results: dict) -> None:
        self.last_records = next(iter(results.values()), None) if results else None
        self.statusBar().showMessage(f"run {status}" + (f": {error}" if error else ""), 15000)
        if status == "failed":
            self.notify(f"<b>Run failed</b>: {error}", error=True)
        self.refresh_states()

    def closeEvent(self, event) -> None:  # noqa: N802 (Qt naming)
        if not self.confirm_discard():
            event.ignore()
            return
        if self.jobs.controller.running:
            self.jobs.controller.cancel()
            self.jobs.controller.wait(5.0)
        self.autosave_timer.stop()
        self._closed = True
        if self.document is not None:
            self.document.discard_recovery()
        self.save_layout()
        self.preview.close_service()
        if self.scene_view is not None:
            self.scene_view.close_view()
        super().closeEvent(event)


def run_gui(project_path: str | None = None) -> int:
    """Start the Qt event loop with the main window."""
    app = QApplication.instance() or QApplication(sys.argv[:1])
    app.setApplicationName("SISPO Studio")
    window = MainWindow(project_path)
    window.show()
    return app.exec()
