"""The window on an example: forms, 3D view, live preview, timeline, edits with stale markers, validation."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("PySide6")
pytest.importorskip("pyvistaqt")

from conftest import EXAMPLES  # noqa: E402
from gui_helpers import close_window, gui_state, open_window, save_shot  # noqa: E402,F401

from pipeline.project import ProjectError, load_project  # noqa: E402


@pytest.fixture
def window(qtbot, quick_copy, monkeypatch, tmp_path):
    win = open_window(qtbot, quick_copy, cache_dir=tmp_path / "cache")
    yield win
    close_window(win, monkeypatch)


def test_window_shows_example_in_forms_3d_and_preview(window):
    assert "Quick end-to-end check" in window.windowTitle()
    assert "20 km" in window.banner.text() and "320×256" in window.banner.text()
    distance = window.forms.editors["encounter.distance"]
    assert distance.input.text() == "20" and distance.unit.currentText() == "km"
    assert window.forms.editors["compression.codec"].input.currentText() == "png"
    assert window.forms.editors["body.reflectance"].input.currentText() == "lommel_seeliger"  # default shown
    assert "stale: scene, render, compose, compress" in window.stale_label.text()
    assert all(f"{name} ✗" in window.stale_label.text() for name in window.graph.stages)
    assert "distance 20.0" in window.preview.facts.text() and "GSD" in window.preview.facts.text()
    assert window.timeline.slider.maximum() == 39
    pixels = window.scene_view.screenshot()
    assert pixels.std() > 5  # the 3D view drew something on its background
    save_shot(window, "main_window", readme=True)


def test_scrubbing_updates_preview_and_3d_view(window, qtbot):
    first = window.preview.last_image.copy()
    before = window.scene_view.screenshot()
    window.timeline.slider.setValue(0)
    qtbot.waitUntil(lambda: window.preview.shown_frame == 0 and window.scene_view.shown_frame == 0, timeout=30000)
    assert not np.array_equal(first, window.preview.last_image)
    assert not np.array_equal(before, window.scene_view.screenshot())  # body turned, frustum moved
    assert "frame 0" in window.preview.facts.text()
    for k in range(1, 30):  # fast scrubbing: latest request wins, the window keeps up
        window.timeline.slider.setValue(k)
    qtbot.waitUntil(lambda: window.preview.shown_frame == 29, timeout=30000)
    window.timeline.step(1)
    qtbot.waitUntil(lambda: window.preview.shown_frame == 30, timeout=30000)
    window.timeline.play.setChecked(True)
    qtbot.waitUntil(lambda: window.timeline.frame >= 33, timeout=10000)
    window.timeline.play.setChecked(False)
    window.scene_view.view_body()
    save_shot(window.scene_view, "view_3d_body", readme=True)


def _commit(editor, text):
    editor.input.setText(text)
    editor.input.editingFinished.emit()


def test_edit_marks_stale_stages_and_updates_preview(window, qtbot):
    window.states = None  # baseline: keys before any edit
    window.refresh_states()
    image = window.preview.last_image.copy()
    _commit(window.forms.editors["compression.level"], "9")
    stages = list(window.graph.stages)
    downstream = stages[stages.index("compress"):]  # compress and what depends on it (reconstruct, evaluate)
    assert window.changed == downstream  # only the stages whose keys changed
    assert window.isWindowModified() and window.document.dirty
    _commit(window.forms.editors["encounter.distance"], "12")
    assert window.changed == stages
    assert window.document.project.model.encounter.distance == 12e3
    qtbot.waitUntil(lambda: window.preview.last_image is not None and "distance 12.0" in window.preview.facts.text()
                    and not np.array_equal(image, window.preview.last_image), timeout=60000)
    unit = window.forms.editors["encounter.distance"].unit
    unit.setCurrentText("m")  # choosing another unit converts the number, same quantity
    assert window.document.value("encounter.distance") == "12000 m"
    assert window.document.project.model.encounter.distance == 12e3
    window.undo()
    window.undo()
    assert window.document.value("encounter.distance") == "20 km"
    assert window.forms.editors["encounter.distance"].input.text() == "20"
    window.redo()
    assert window.document.value("encounter.distance") == "12 km"
    save_shot(window, "edited")


def test_invalid_value_shows_the_batch_message_inline(window, quick_copy):
    editor = window.forms.editors["encounter.distance"]
    _commit(editor, "-5")
    with pytest.raises(ProjectError) as batch:
        load_project(quick_copy).with_changes({"encounter.distance": "-5 km"})
    assert not editor.error.isHidden() and editor.error.text() == str(batch.value)
    assert window.document.project.model.encounter.distance == 20e3 and not window.document.dirty
    samples = window.forms.editors["render.samples"]
    _commit(samples, "many")
    assert "render.samples" in samples.error.text() and "auto" in samples.error.text()
    _commit(editor, "25")
    assert editor.error.isHidden() and window.document.project.model.encounter.distance == 25e3


def test_invalid_project_is_reported_not_raised(qtbot, tmp_path, monkeypatch):
    bad = tmp_path / "bad.sispo"
    bad.write_text((EXAMPLES / "quick.sispo").read_text().replace('distance = "20 km"', 'distance = "20"'))
    win = open_window(qtbot, bad, wait_preview=False)
    assert win.document is None and "encounter.distance" in win.banner.text()
    close_window(win, monkeypatch)


def test_sispo_command_opens_the_window(tmp_path):
    """`sispo PROJECT.sispo` starts the GUI event loop (kept alive until terminated)."""
    import os
    import subprocess
    import sys
    import time

    from conftest import ROOT

    env = dict(os.environ, SISPO_SETTINGS_DIR=str(tmp_path / "s"), SISPO_RECOVERY_DIR=str(tmp_path / "r"))
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", str(EXAMPLES / "quick.sispo")], cwd=ROOT,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(6.0)
    alive = proc.poll() is None
    proc.terminate()
    _, err = proc.communicate(timeout=10)
    assert alive, err
    assert "Traceback" not in err


def test_quicklook_service_beside_qt_and_vtk(qtbot):
    """A VTK render window (GLX, main thread), a Qt widget and the EGL quick-look thread in one process."""
    import pyvista as pv

    from pipeline.render.quicklook import QuickLookFrame, QuickLookService
    from pipeline.scene.shapes import procedural_shape

    shape = procedural_shape(1000.0, (0.9, 0.8), seed=2, subdivisions=4)
    plotter = pv.Plotter(off_screen=True, window_size=(200, 150))
    plotter.set_background("black")
    plotter.add_mesh(pv.Sphere(), color="red")
    before = plotter.screenshot(return_img=True)
    service = QuickLookService(shape.vertices, shape.faces)
    R = np.column_stack([[1, 0, 0], [0, 0, -1], [0, 1, 0]])
    rad, alpha = service.submit(QuickLookFrame(np.array([0.0, -2e4, 0.0]), R, np.array([0.0, -1.0, 0.0])),
                                64, 64, 1000.0, 32, 32).result(timeout=30)
    plotter.add_mesh(pv.Cube(center=(2, 0, 0)), color="blue")
    plotter.reset_camera()
    after = plotter.screenshot(return_img=True)  # VTK still renders after the EGL context was made
    service.close()
    plotter.close()
    assert alpha.sum() > 50 and rad.max() > 0
    assert before.shape == after.shape and not np.array_equal(before, after) and after[..., 2].max() > 0


def test_study_tab_lists_one_row_per_run(qtbot, monkeypatch):
    from pipeline.project.study import expand_study

    win = open_window(qtbot, EXAMPLES / "thesis_study_small.sispo", wait_preview=False)
    study = win.result_tabs[-1]
    win.tabs.setCurrentWidget(study)
    runs = expand_study(win.document.project)
    assert len(runs) > 1 and study.table.rowCount() == len(runs)
    headers = [study.table.horizontalHeaderItem(c).text() for c in range(study.table.columnCount())]
    assert headers[0] == "run" and all(axis in headers for axis in runs[0].overrides)
    assert [study.x_axis.itemText(i) for i in range(study.x_axis.count())] == list(runs[0].overrides)
    assert f"{len(runs)} runs" in study.note.text() and not study.filled  # nothing run in this cache
    study.table.sortItems(0)
    assert study.table.item(0, 0).text() == runs[0].run_id
    close_window(win, monkeypatch)
