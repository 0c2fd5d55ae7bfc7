"""Main window of SISPO Studio.

This version shows the loaded project's key values, its validation state and
the pipeline stages; the full editor (3D view, timeline, quick-look, jobs and
result tabs) is the subject of the GUI work that follows.
"""

from __future__ import annotations

import sys
from pathlib import Path

import threading

from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import (QApplication, QFileDialog, QHBoxLayout, QLabel, QMainWindow, QMessageBox,
                               QTableWidget, QTableWidgetItem, QVBoxLayout, QWidget)

from pipeline.project import ProjectError, load_project
from viewer.quicklook_widget import QuickLookWidget


class MainWindow(QMainWindow):
    """Project overview window with a live quick-look preview of the camera."""

    scene_ready = Signal(object)

    def __init__(self, project_path: str | None = None):
        super().__init__()
        self.setWindowTitle("SISPO Studio")
        self.resize(1280, 640)
        self.project = None
        self.banner = QLabel()
        self.banner.setWordWrap(True)
        self.banner.setTextInteractionFlags(Qt.TextSelectableByMouse)
        self.table = QTableWidget(0, 2)
        self.table.setHorizontalHeaderLabels(["field", "value (as written)"])
        self.table.horizontalHeader().setStretchLastSection(True)
        self.table.verticalHeader().setVisible(False)
        note = QLabel("This build shows the project and a live camera preview; run it headless with "
                      "<code>sispo --batch PROJECT.sispo</code>. The editor, 3D view and result tabs are not in "
                      "this version yet.")
        note.setWordWrap(True)
        self.preview = QuickLookWidget()
        self.scene_ready.connect(self._on_scene_ready, Qt.QueuedConnection)
        central = QWidget()
        layout = QVBoxLayout(central)
        layout.addWidget(self.banner)
        row = QHBoxLayout()
        row.addWidget(self.table, 1)
        row.addWidget(self.preview, 1)
        layout.addLayout(row, 1)
        layout.addWidget(note)
        self.setCentralWidget(central)
        menu = self.menuBar().addMenu("&File")
        menu.addAction("&Open...", self.open_dialog)
        menu.addAction("&Quit", self.close)
        if project_path:
            self.open_project(project_path)
        else:
            self.banner.setText("<b>No project open.</b> Use File → Open, or start with "
                                "<code>sispo resources/examples/didymos_flyby.sispo</code>.")

    def open_dialog(self) -> None:
        """Ask for a project file and open it."""
        path, _ = QFileDialog.getOpenFileName(self, "Open project", "", "SISPO projects (*.sispo)")
        if path:
            self.open_project(path)

    def open_project(self, path: str) -> bool:
        """Load and show a project; invalid files are reported with the batch mode's one-line message."""
        try:
            project = load_project(path)
        except ProjectError as exc:
            self.banner.setText(f"<b>Invalid project</b> {Path(path).name}: {exc}")
            QMessageBox.warning(self, "Invalid project", str(exc)) if self.isVisible() else None
            return False
        self.project = project
        m = project.model
        self.setWindowTitle(f"SISPO Studio — {m.project.name}")
        self.banner.setText(
            f"<b>{m.project.name}</b> ({Path(path).name}, schema {m.schema_version}): "
            f"closest approach {m.encounter.distance / 1e3:.6g} km at {m.encounter.speed / 1e3:.6g} km/s, "
            f"{m.sampling.frames} frames over {m.sampling.duration:g} s, "
            f"{m.instrument.width}×{m.instrument.height} px")
        rows = [(f"{s}.{k}", str(v)) for s, vals in project.raw.items() if isinstance(vals, dict)
                for k, v in vals.items()]
        self.table.setRowCount(len(rows))
        for i, (field, value) in enumerate(rows):
            self.table.setItem(i, 0, QTableWidgetItem(field))
            self.table.setItem(i, 1, QTableWidgetItem(value))
        self.table.resizeColumnToContents(0)
        self.preview.facts.setText("computing the scene and truth shape...")
        threading.Thread(target=self._compute_scene, args=(project,), daemon=True).start()
        return True

    def _compute_scene(self, project) -> None:
        """Scene geometry and truth mesh off the GUI thread; the result comes back by a queued signal."""
        try:
            from pipeline.scene.compute import build_scene
            from pipeline.scene.shapes import build_truth

            table = build_scene(project.model)
            truth = build_truth(project.model.body, project.directory, float(table.arrays["gsd_m"].min()))
            payload = (project, table.arrays, truth)
        except Exception as exc:  # shown in the preview pane, never a crash
            payload = exc
        try:
            self.scene_ready.emit(payload)
        except RuntimeError:  # the window was closed while the scene was computed
            pass

    def _on_scene_ready(self, payload) -> None:
        if isinstance(payload, Exception):
            self.preview.facts.setText(f"preview unavailable: {payload}")
            return
        project, arrays, truth = payload
        if project is self.project:
            self.preview.set_scene(arrays, truth.vertices, truth.faces, project.model)

    def closeEvent(self, event) -> None:  # noqa: N802 (Qt naming)
        self.preview.close_service()
        super().closeEvent(event)


def run_gui(project_path: str | None = None) -> int:
    """Start the Qt event loop with the main window."""
    app = QApplication.instance() or QApplication(sys.argv[:1])
    app.setApplicationName("SISPO Studio")
    window = MainWindow(project_path)
    window.show()
    return app.exec()
