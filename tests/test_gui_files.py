"""File actions: save and reopen, close prompt, recovery after a crash, new/recent/drop, layout, import."""

from __future__ import annotations

import shutil

import pytest

pytest.importorskip("PySide6")
pytest.importorskip("pyvistaqt")

from PySide6.QtWidgets import QMessageBox  # noqa: E402

from conftest import FIXTURES  # noqa: E402
from gui_helpers import answer_prompts, close_window, gui_state, open_window  # noqa: E402,F401

from app.document import pending_recovery, recovery_file  # noqa: E402
from pipeline.project import load_project  # noqa: E402


def _commit(win, path, text):
    editor = win.forms.editors[path]
    editor.input.setText(text)
    editor.input.editingFinished.emit()


def test_save_reopen_compare(qtbot, quick_copy, monkeypatch, tmp_path):
    win = open_window(qtbot, quick_copy, wait_preview=False)
    _commit(win, "encounter.distance", "35")
    _commit(win, "body.seed", "11")
    assert win.isWindowModified()
    assert win.save()
    assert not win.isWindowModified() and not win.document.dirty
    assert quick_copy.with_name("quick.sispo.bak").is_file()  # the previous file kept
    saved = win.document.project.model
    close_window(win, monkeypatch)
    again = open_window(qtbot, quick_copy, wait_preview=False)
    assert again.document.project.model == saved == load_project(quick_copy).model
    assert again.forms.editors["encounter.distance"].input.text() == "35"
    assert str(quick_copy.resolve()) in again.recent_files()
    close_window(again, monkeypatch)


def test_close_prompt_on_unsaved_changes(qtbot, quick_copy, monkeypatch):
    win = open_window(qtbot, quick_copy, wait_preview=False)
    assert win.close()  # clean: no question
    win = open_window(qtbot, quick_copy, wait_preview=False)
    _commit(win, "sampling.frames", "30")
    asked = answer_prompts(monkeypatch, QMessageBox.Cancel)
    assert not win.close() and win.isVisible() and asked == ["Unsaved changes"]
    asked = answer_prompts(monkeypatch, QMessageBox.Save)
    assert win.close() and asked == ["Unsaved changes"]
    assert load_project(quick_copy).model.sampling.frames == 30


def test_restore_from_recovery_file(qtbot, quick_copy, monkeypatch, tmp_path):
    original = quick_copy.read_text()
    win = open_window(qtbot, quick_copy, wait_preview=False)
    _commit(win, "encounter.speed", "2")
    win.autosave()
    rec = recovery_file(quick_copy)
    assert rec.is_file() and quick_copy.read_text() == original  # never the user's file
    crashed = tmp_path / "left-by-crash.sispo"
    shutil.copy(rec, crashed)
    close_window(win, monkeypatch)  # a clean close removes the recovery file ...
    assert not rec.exists()
    shutil.copy(crashed, rec)  # ... a crash leaves it behind
    assert pending_recovery(quick_copy) == rec
    asked = answer_prompts(monkeypatch, QMessageBox.Yes)
    again = open_window(qtbot, quick_copy, wait_preview=False)
    assert asked == ["Restore unsaved changes?"]
    assert again.document.project.model.encounter.speed == 2e3 and again.document.dirty
    assert quick_copy.read_text() == original
    assert again.save() and load_project(quick_copy).model.encounter.speed == 2e3
    assert not rec.exists()
    close_window(again, monkeypatch)
    shutil.copy(crashed, rec)  # declining the offer drops the recovery file and opens the file as saved
    answer_prompts(monkeypatch, QMessageBox.No)
    third = open_window(qtbot, quick_copy, wait_preview=False)
    assert not rec.exists() and not third.document.dirty
    close_window(third, monkeypatch)


def test_new_from_example_drop_and_layout(qtbot, quick_copy, monkeypatch, tmp_path):
    from PySide6.QtCore import QMimeData, QPoint, Qt, QUrl
    from PySide6.QtGui import QDropEvent

    win = open_window(qtbot, None, wait_preview=False)
    win.new_from_example("quick.sispo")
    assert win.document.path is None and win.document.dirty and "unsaved" in win.windowTitle()
    target = tmp_path / "mine.sispo"
    monkeypatch.setattr("app.file_actions.QFileDialog.getSaveFileName", lambda *a, **k: (str(target), ""))
    assert win.save()  # Save As for a project without a file
    assert target.is_file() and win.document.path == target and not win.document.dirty
    mime = QMimeData()
    mime.setUrls([QUrl.fromLocalFile(str(quick_copy))])
    win.dropEvent(QDropEvent(QPoint(10, 10), Qt.CopyAction, mime, Qt.LeftButton, Qt.NoModifier))
    assert win.document.path == quick_copy
    win.resize(1111, 777)
    win.params_dock.hide()
    close_window(win, monkeypatch)
    again = open_window(qtbot, None, wait_preview=False)
    assert again.size().width() == 1111 and not again.params_dock.isVisible()  # layout remembered
    assert again.recent_files()[:2] == [str(quick_copy.resolve()), str(target.resolve())]
    close_window(again, monkeypatch)


def test_import_sispo_definition(qtbot, monkeypatch):
    win = open_window(qtbot, None, wait_preview=False)
    monkeypatch.setattr("app.file_actions.QFileDialog.getOpenFileName",
                        lambda *a, **k: (str(FIXTURES / "legacy" / "sispo-0.2.0" / "oneshot_67p.json"), ""))
    win.import_dialog()
    assert win.document is not None and win.document.path is None
    assert "import:" in win.jobs.log.toPlainText() and "warnings" in win.banner.text()
    from PySide6.QtWidgets import QListWidget

    listing = win.import_messages.findChild(QListWidget, "import_messages")
    rows = [listing.item(k).text() for k in range(listing.count())]
    assert len(rows) > 20 and any("oneshot" in r for r in rows)  # every warning a row, not a 4-line log
    win.import_messages.close()
    close_window(win, monkeypatch)
