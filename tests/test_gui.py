"""The GUI entry: the window opens on the example project and shows its values (screenshot saved)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("PySide6")

from app.main_window import MainWindow  # noqa: E402

from conftest import EXAMPLES, artifacts_dir  # noqa: E402


@pytest.fixture
def window(qtbot):
    win = MainWindow(str(EXAMPLES / "didymos_flyby.sispo"))
    qtbot.addWidget(win)
    win.show()
    qtbot.waitExposed(win)
    yield win
    win.close()


def test_window_shows_project(window, qtbot):
    assert "Didymos" in window.windowTitle()
    assert "50 km" in window.banner.text() and "2464×2054" in window.banner.text()
    fields = [window.table.item(i, 0).text() for i in range(window.table.rowCount())]
    assert "encounter.distance" in fields and "orbit.a" in fields
    shot = window.grab()
    assert shot.width() > 100
    shot.save(str(artifacts_dir() / "main_window.png"))


def test_invalid_project_is_reported_not_raised(qtbot, tmp_path):
    bad = tmp_path / "bad.sispo"
    bad.write_text((EXAMPLES / "quick.sispo").read_text().replace('distance = "20 km"', 'distance = "20"'))
    win = MainWindow(str(bad))
    qtbot.addWidget(win)
    assert win.project is None and "encounter.distance" in win.banner.text()
    win.close()


def test_sispo_command_opens_the_window(tmp_path):
    """`sispo PROJECT.sispo` starts the GUI event loop (kept alive until terminated)."""
    import os
    import subprocess
    import sys
    import time

    from conftest import ROOT

    env = dict(os.environ)
    env.setdefault("QT_QPA_PLATFORM", "offscreen")
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", str(EXAMPLES / "didymos_flyby.sispo")], cwd=ROOT,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(4.0)
    alive = proc.poll() is None
    proc.terminate()
    _, err = proc.communicate(timeout=10)
    assert alive, err
    assert "Traceback" not in err


def test_live_preview_follows_the_slider(qtbot):
    """Open the quick example, wait for the preview, scrub, and the image changes (screenshot saved)."""
    win = MainWindow(str(EXAMPLES / "quick.sispo"))
    qtbot.addWidget(win)
    win.show()
    qtbot.waitUntil(lambda: win.preview.last_image is not None, timeout=60000)
    first = win.preview.last_image.copy()
    shot = win.grab()
    shot.save(str(artifacts_dir() / "main_window_preview.png"))
    win.preview.slider.setValue(0)
    qtbot.waitUntil(lambda: win.preview.shown_frame == 0, timeout=30000)
    assert not np.array_equal(first, win.preview.last_image)
    assert "distance" in win.preview.facts.text()
    win.close()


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
