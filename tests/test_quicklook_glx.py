"""The quick-look renderer called on a thread where VTK's GLX context is current (the GUI's main thread
once the 3D view has drawn). Under libglvnd a thread has one current context across GLX and EGL, so an
EGL context made there never became current and every render read back zeros: after any GUI test,
tests/test_quicklook*.py failed in the same process (conftest ran tests/test_gui_run.py last as a
stopgap). The renderer now keeps its context on a private thread."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

pytest.importorskip("pyvista")

from pipeline.render.quicklook import QuickLookFrame, QuickLookRenderer  # noqa: E402
from pipeline.scene.shapes import procedural_shape  # noqa: E402

from render_helpers import camera_looking_along_y, sun_at_phase  # noqa: E402


def _render(renderer):
    pos, R = camera_looking_along_y(4e5)
    return renderer.render(QuickLookFrame(np.array(pos), np.array(R), np.array(sun_at_phase(30))), 64, 64,
                           2e4, 32, 32, "lommel_seeliger", 1.2)


def test_renderer_after_vtk_drew_on_the_same_thread():
    import pyvista as pv

    shape = procedural_shape(1000.0, (0.9, 0.8), seed=11, subdivisions=4, relief=0.05, craters=10, boulders=0)
    plotter = pv.Plotter(off_screen=True, window_size=(120, 90))
    plotter.add_mesh(pv.Sphere(), color="red")
    before = plotter.screenshot(return_img=True)  # VTK's context is now current on this thread
    renderer = QuickLookRenderer(shape.vertices, shape.faces)
    rad, alpha = _render(renderer)
    # 1 km body (largest radius ~0.5 km) at 400 km, 2e4 px focal: about 25 px across
    assert alpha.sum() > 200 and np.isfinite(rad).all() and 0 < rad.max() <= 1.2 / (4 * math.pi) + 1e-6
    plotter.add_mesh(pv.Cube(center=(2, 0, 0)), color="blue")
    plotter.reset_camera()
    after = plotter.screenshot(return_img=True)  # and VTK still draws on its thread
    assert not np.array_equal(before, after) and after[..., 2].max() > 0
    same = {}
    worker = threading.Thread(target=lambda: same.setdefault("alpha", _render(renderer)[1]))
    worker.start()
    worker.join(30)
    assert np.array_equal(same["alpha"], alpha)  # any calling thread: the same image
    renderer.release()
    plotter.close()
    with pytest.raises(RuntimeError, match="released"):
        _render(renderer)
