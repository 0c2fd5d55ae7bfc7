"""The 3D view of a multiple system shows every body, each at its pose of the frame (Hera example)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

pytest.importorskip("PySide6")
pytest.importorskip("pyvistaqt")

from conftest import EXAMPLES  # noqa: E402
from gui_helpers import close_window, gui_state, open_window, save_shot  # noqa: E402,F401 (gui_state: fixture)



def test_3d_view_shows_the_secondary_at_its_pose(qtbot, tmp_path, monkeypatch):
    path = tmp_path / "hera.sispo"
    shutil.copy(EXAMPLES / "hera_didymos_dimorphos.sispo", path)
    win = open_window(qtbot, path, cache_dir=tmp_path / "cache")
    try:
        view = win.scene_view
        assert "secondary0" in view._actors  # Dimorphos beside Didymos ("body")
        arrays = view._arrays
        for k in (0, 23):
            view.show_frame(k)
            centre = np.array(view._actors["secondary0"].center)  # world bounds centre, user matrix applied
            assert np.linalg.norm(centre - arrays["sec_r_m"][k, 0]) < 60.0, k  # within the 160 m body's extent
            assert np.linalg.norm(np.array(view._actors["body"].center)) < 250.0
        view.show_frame(12)
        # seen from the mutual orbit's pole (the camera of the fly-by is near the Sun: phase 2 deg at CA)
        normal = np.cross(arrays["sec_r_m"][12, 0], arrays["sec_v_mps"][12, 0])
        middle = 0.5 * arrays["sec_r_m"][12, 0]
        view.plotter.camera.focal_point = tuple(middle)
        view.plotter.camera.position = tuple(middle + normal / np.linalg.norm(normal) * 4500.0)
        view.plotter.reset_camera_clipping_range()
        view.plotter.render()
        pixels = save_shot(view, "view_3d_binary", readme=True)
        assert pixels.std() > 5
        # the live quick-look draws the secondary too (its body number in the renderer's index)
        win.timeline.set_count(24, 12)
        qtbot.waitUntil(lambda: win.preview.shown_frame == 12, timeout=30000)
        save_shot(win.preview, "preview_binary", readme=True)
        assert win.preview.last_image is not None and win.preview.last_image.max() > 0
    finally:
        close_window(win, monkeypatch)
