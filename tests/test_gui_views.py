"""The views of issue 21 in the window: calendar readout, body in the whole-fly-by view, camera view.

Screenshots go to docs/screenshots/ (referenced in docs/gui.md).
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("PySide6")
pytest.importorskip("pyvistaqt")

from gui_helpers import close_window, gui_state, open_window, save_shot  # noqa: E402,F401


@pytest.fixture
def window(qtbot, quick_copy, monkeypatch, tmp_path):
    win = open_window(qtbot, quick_copy, cache_dir=tmp_path / "cache")
    win.resize(1500, 950)
    yield win
    close_window(win, monkeypatch)


def _orange(rgb: np.ndarray) -> np.ndarray:
    """Pixels of the body marker's colour (#ff7043)."""
    r, g, b = (rgb[..., i].astype(int) for i in range(3))
    return (r > 200) & (g > 80) & (g < 150) & (b < 110)


def test_timeline_shows_utc_and_tdb(window, qtbot):
    from datetime import datetime, timedelta

    k = window.timeline.frame  # closest approach: the example's encounter date is 2017-08-15 12:00:00 TDB
    t = float(window.scene_arrays[0]["t_s"][k])  # mid-exposure time from closest approach [s, TDB]
    text = window.timeline.clock.text()
    assert text == window.timeline.clock_text(k)
    utc, tdb = (datetime.fromisoformat(part.split(" ", 1)[1]) for part in text.split("  ·  "))
    encounter = datetime(2017, 8, 15, 12)
    assert abs((tdb - encounter).total_seconds() - t) <= 1e-3
    # TDB - UTC in August 2017: 32.184 s + 37 leap seconds + the periodic TDB - TT term (1.6 ms then)
    assert abs((tdb - utc).total_seconds() - 69.184) <= 2e-3
    window.timeline.step(1)
    later = encounter + timedelta(seconds=float(window.scene_arrays[0]["t_s"][k + 1]))
    qtbot.waitUntil(lambda: f"TDB {later:%Y-%m-%d %H:%M:%S}" in window.timeline.clock.text(), timeout=5000)
    save_shot(window.timeline, "timeline_clock", readme=True)


def test_whole_flyby_view_shows_the_body(window, qtbot):
    view = window.scene_view
    view.view_all()
    shot = view.screenshot()
    h, w = shot.shape[:2]
    x0, y1 = int(0.68 * w), int((1 - 0.36) * h)  # the inset viewport, lower right
    marker = _orange(shot)
    marker[int(0.8 * h):, :int(0.25 * w)] = False  # not the axes widget's x label (lower left)
    marker[y1:, x0:] = False  # nor the inset
    assert marker.sum() >= 100  # the 16 px marker: the 780 m body is a few pixels against the 40 km arc
    inset = shot[y1:, x0:]
    background = np.array([0x1B, 0x22, 0x30])
    body = np.abs(inset.astype(int) - background).max(axis=-1) > 40
    assert body.mean() > 0.05  # the magnified body fills part of the inset
    save_shot(view, "view_3d_flyby", readme=True)
    view.view_body()  # close-up: the marker is not drawn over the body
    assert _orange(view.screenshot()).sum() < marker.sum()


def test_camera_view_overlays_the_frame(window, qtbot):
    view = window.scene_view
    k = window.timeline.frame
    view.camera_button.setChecked(True)
    qtbot.waitUntil(lambda: view.overlay_label.startswith("quick-look"), timeout=30000)  # no run: the preview
    assert view.camera_mode and f"frame {k} through the camera" in view.caption.text()
    view.opacity.setValue(0)
    bare = view.screenshot()
    view.opacity.setValue(100)
    covered = view.screenshot()
    assert np.abs(bare.astype(int) - covered.astype(int)).max() > 30  # the overlay is drawn
    view.opacity.setValue(50)
    save_shot(view, "view_3d_camera", readme=True)
    window.timeline.step(-1)  # the camera view follows the timeline
    qtbot.waitUntil(lambda: view.shown_frame == k - 1 and view.overlay_label == f"quick-look of frame {k - 1}",
                    timeout=30000)
    view.fit_all.click()
    assert not view.camera_mode and not view.camera_button.isChecked() and view.overlay_label == ""
