"""Shared pieces of the GUI tests: a window fixture kept alive until closed, and screenshots."""

from __future__ import annotations

import shutil
import time

import numpy as np
import pytest

from conftest import ARTIFACTS, ROOT

SCREENSHOTS = ROOT / "docs" / "screenshots"


@pytest.fixture(autouse=True)
def gui_state(tmp_path, monkeypatch):
    """Settings and recovery files of the GUI in the test's folder, never the user's."""
    monkeypatch.setenv("SISPO_SETTINGS_DIR", str(tmp_path / "settings"))
    monkeypatch.setenv("SISPO_RECOVERY_DIR", str(tmp_path / "recovery"))


def answer_prompts(monkeypatch, answer):
    """Make QMessageBox.question return ``answer``; returns the list of questions asked (titles)."""
    from PySide6.QtWidgets import QMessageBox

    asked = []

    def question(parent, title, text, *args, **kwargs):
        asked.append(title)
        return answer

    monkeypatch.setattr(QMessageBox, "question", staticmethod(question))
    return asked


def _forget_changes(win) -> None:
    """Treat unsaved changes as saved, so that closing at teardown asks nothing (a modal would block)."""
    import copy

    if getattr(win, "document", None) is not None:
        win.document._saved_raw = copy.deepcopy(win.document.project.raw)


def open_window(qtbot, path=None, cache_dir=None, wait_preview=True):
    """A shown main window on ``path`` (waiting for the quick-look preview and the 3D view)."""
    from app.main_window import MainWindow

    win = MainWindow(str(path) if path else None, cache_dir=str(cache_dir) if cache_dir else None)
    qtbot.addWidget(win, before_close_func=_forget_changes)  # pytest-qt closes it before fixtures end
    win.show()
    qtbot.waitExposed(win)
    if wait_preview:
        qtbot.waitUntil(lambda: win.preview.last_image is not None and win.scene_view is not None
                        and win.scene_view.shown_frame >= 0, timeout=90000)
    return win


def open_forms(qtbot, path, size):
    """A shown :class:`app.forms.ProjectForms` of the project file ``path`` at ``size`` (w, h); (forms, document)."""
    from app.document import ProjectDocument
    from app.forms import ProjectForms

    doc = ProjectDocument.open(path)
    forms = ProjectForms()
    qtbot.addWidget(forms)
    forms.load(doc)
    forms.resize(*size)
    forms.show()
    qtbot.waitExposed(forms)
    return forms, doc


def close_window(win, monkeypatch) -> None:
    """Close a window, discarding unsaved changes."""
    from PySide6.QtWidgets import QMessageBox

    answer_prompts(monkeypatch, QMessageBox.Discard)
    win.close()


def save_shot(widget, name: str, readme: bool = False) -> np.ndarray:
    """Save a screenshot under tests/artifacts (and docs/screenshots for the README); returns its pixels."""
    from PySide6.QtWidgets import QApplication

    for _ in range(5):
        QApplication.processEvents()
        time.sleep(0.02)
    ARTIFACTS.mkdir(exist_ok=True)
    image = widget.grab().toImage()
    target = ARTIFACTS / f"{name}.png"
    image.save(str(target))
    if readme:
        SCREENSHOTS.mkdir(parents=True, exist_ok=True)
        shutil.copy(target, SCREENSHOTS / f"{name}.png")
    ptr = image.constBits()
    return np.frombuffer(ptr, np.uint8).reshape(image.height(), image.bytesPerLine())
