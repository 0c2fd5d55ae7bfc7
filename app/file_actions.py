"""File actions of the main window: new from an example, open, save, recent files, import, export,
the unsaved-changes prompt, autosave to a recovery file with a restore offer, and drag and drop.
"""

from __future__ import annotations

import os
from pathlib import Path

from PySide6.QtCore import QSettings
from PySide6.QtWidgets import QFileDialog, QMessageBox

from pipeline.project import ProjectError

from .document import ProjectDocument, pending_recovery, restore_recovery

EXAMPLES = Path(__file__).resolve().parents[1] / "resources" / "examples"
MAX_RECENT = 8


def settings() -> QSettings:
    """Window layout and recent files: ``$SISPO_SETTINGS_DIR/settings.ini`` when set, else Qt's user scope."""
    folder = os.environ.get("SISPO_SETTINGS_DIR")
    if folder:
        return QSettings(str(Path(folder) / "settings.ini"), QSettings.IniFormat)
    return QSettings(QSettings.IniFormat, QSettings.UserScope, "sispo-studio", "sispo-studio")


class FileActions:
    """Mixin of :class:`app.main_window.MainWindow` (uses its ``document``, ``set_document`` and ``notify``)."""

    document: ProjectDocument | None

    # --- recent files -------------------------------------------------------------------------
    def recent_files(self) -> list[str]:
        """Recently opened projects that still exist, newest first."""
        value = settings().value("recent", []) or []
        value = [value] if isinstance(value, str) else list(value)
        return [p for p in value if Path(p).is_file()][:MAX_RECENT]

    def _remember(self, path: Path) -> None:
        entries = [str(Path(path).resolve())] + [p for p in self.recent_files() if p != str(Path(path).resolve())]
        s = settings()
        s.setValue("recent", entries[:MAX_RECENT])
        s.sync()
        self._fill_recent_menu()

    def _fill_recent_menu(self) -> None:
        menu = self.recent_menu
        menu.clear()
        for path in self.recent_files():
            menu.addAction(path, lambda p=path: self.open_project(p))
        menu.setEnabled(not menu.isEmpty())

    # --- open / new / import ------------------------------------------------------------------
    def open_dialog(self) -> None:
        """Ask for a project file and open it."""
        if not self.confirm_discard():
            return
        path, _ = QFileDialog.getOpenFileName(self, "Open project", "", "SISPO projects (*.sispo)")
        if path:
            self.open_project(path, ask=False)

    def open_project(self, path: str | os.PathLike, ask: bool = True) -> bool:
        """Open a project file (offering its recovery file when one is left over); errors are shown, not raised."""
        if ask and not self.confirm_discard():
            return False
        path = Path(path)
        recovery = pending_recovery(path)
        try:
            if recovery is not None and self.ask_restore(recovery):
                document = restore_recovery(recovery, path)
            else:
                document = ProjectDocument.open(path)
        except ProjectError as exc:
            self.notify(f"<b>Invalid project</b> {path.name}: {exc}", error=True)
            if self.isVisible():
                QMessageBox.warning(self, "Invalid project", str(exc))
            return False
        self.set_document(document)
        self._remember(path)
        return True

    def new_from_example(self, name: str) -> None:
        """A new, unsaved project from one of the shipped examples."""
        if not self.confirm_discard():
            return
        example = EXAMPLES / name
        self.set_document(ProjectDocument.from_text(example.read_text("utf-8"), None, base_path=example))
        self.notify(f"New project from the example {name}; Save As to keep it.")

    def import_dialog(self) -> None:
        """Import a SISPO 0.1.0 / 0.2.0 ``definition.json`` as a new unsaved project; its warnings in a list."""
        from pipeline.project.legacy import LegacyError, import_definition

        if not self.confirm_discard():
            return
        path, _ = QFileDialog.getOpenFileName(self, "Import SISPO definition", "",
                                              "SISPO 0.1.0 / 0.2.0 definition (*.json)")
        if not path:
            return
        try:
            project, warnings = import_definition(path)
        except (LegacyError, ProjectError) as exc:
            problems = getattr(exc, "problems", [str(exc)])
            self.show_import_messages(f"Cannot import {Path(path).name}", problems, error=True)
            return
        self.set_document(ProjectDocument.from_text(project.to_toml(), None, base_path=Path(path)))
        for w in warnings:
            self.jobs.log.appendPlainText(f"import: {w}")
        self.show_import_messages(f"Imported {Path(path).name}: {len(warnings)} warnings", warnings)
        self.notify(f"Imported {Path(path).name} with {len(warnings)} warnings (listed in the import window); "
                    "Save As to keep it.")

    def show_import_messages(self, title: str, lines: list[str], error: bool = False) -> None:
        """A window listing an import's warnings (or problems), one per row, selectable and copyable."""
        from PySide6.QtWidgets import QDialog, QDialogButtonBox, QLabel, QListWidget, QVBoxLayout

        dialog = QDialog(self)
        dialog.setWindowTitle(title)
        layout = QVBoxLayout(dialog)
        layout.addWidget(QLabel(("Problems (nothing was imported):" if error else
                                 "What was converted, and how it differs from what SISPO did or meant:")))
        listing = QListWidget(dialog)
        listing.setWordWrap(True)
        listing.setObjectName("import_messages")
        listing.addItems(lines)
        layout.addWidget(listing)
        buttons = QDialogButtonBox(QDialogButtonBox.Close, parent=dialog)
        buttons.rejected.connect(dialog.close)
        layout.addWidget(buttons)
        dialog.resize(900, 480)
        self.import_messages = dialog  # kept (non-modal) so it stays open beside the project
        dialog.show()

    # --- save ---------------------------------------------------------------------------------
    def save(self) -> bool:
        """Save to the project's file (Save As when it has none)."""
        if self.document is None:
            return False
        if self.document.path is None:
            return self.save_as()
        return self._save_to(self.document.path)

    def save_as(self) -> bool:
        """Ask for a file name and save there."""
        if self.document is None:
            return False
        path, _ = QFileDialog.getSaveFileName(self, "Save project as", str(self.document.path or "project.sispo"),
                                              "SISPO projects (*.sispo)")
        if not path:
            return False
        return self._save_to(Path(path if path.endswith(".sispo") else path + ".sispo"))

    def _save_to(self, path: Path) -> bool:
        try:
            self.document.save(path)
        except (ProjectError, OSError) as exc:
            QMessageBox.warning(self, "Save failed", str(exc))
            return False
        self._remember(path)
        self.update_title()
        self.notify(f"Saved {path}")
        return True

    # --- unsaved changes, recovery ------------------------------------------------------------
    def confirm_discard(self) -> bool:
        """True when there are no unsaved changes, or the user saved or discarded them."""
        if self.document is None or not self.document.dirty:
            return True
        answer = QMessageBox.question(self, "Unsaved changes",
                                      f"Save the changes to {self.document.path.name if self.document.path else 'the new project'}?",
                                      QMessageBox.Save | QMessageBox.Discard | QMessageBox.Cancel, QMessageBox.Save)
        if answer == QMessageBox.Save:
            return self.save()
        if answer == QMessageBox.Discard:
            self.document.discard_recovery()
            return True
        return False

    def ask_restore(self, recovery: Path) -> bool:
        """Offer to restore unsaved changes left by a crash."""
        answer = QMessageBox.question(self, "Restore unsaved changes?",
                                      f"SISPO Studio was closed without saving. Restore the unsaved changes "
                                      f"from {recovery.name}? (Your project file is unchanged either way.)",
                                      QMessageBox.Yes | QMessageBox.No, QMessageBox.Yes)
        if answer == QMessageBox.No:
            recovery.unlink(missing_ok=True)
            return False
        return True

    def autosave(self) -> None:
        """Write unsaved changes to the recovery file (the project file is never touched)."""
        if self.document is not None and self.document.dirty:
            try:
                self.document.write_recovery()
            except OSError as exc:
                self.notify(f"autosave failed: {exc}", error=True)

    # --- export -------------------------------------------------------------------------------
    def export_report(self) -> None:
        """Write a results folder with report.html for the saved project (stages come from the cache)."""
        if self.document is None:
            return
        if self.document.dirty and not self.save():
            return
        default = str(self.document.project.output_dir)
        folder = QFileDialog.getExistingDirectory(self, "Export report into", default)
        if folder:
            self.start_export(self.document.path, Path(folder))

    # --- drag and drop ------------------------------------------------------------------------
    def dragEnterEvent(self, event) -> None:  # noqa: N802 (Qt naming)
        if any(u.toLocalFile().endswith(".sispo") for u in event.mimeData().urls()):
            event.acceptProposedAction()

    def dropEvent(self, event) -> None:  # noqa: N802 (Qt naming)
        paths = [u.toLocalFile() for u in event.mimeData().urls() if u.toLocalFile().endswith(".sispo")]
        if paths:
            event.acceptProposedAction()
            self.open_project(paths[0])
