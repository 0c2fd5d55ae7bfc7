"""Running from the GUI: one end-to-end run fills every result tab; cancel stops a render within 2 s."""

from __future__ import annotations

import time

import numpy as np
import pytest

pytest.importorskip("PySide6")
pytest.importorskip("pyvistaqt")

from conftest import replace_line  # noqa: E402
from gui_helpers import close_window, gui_state, open_window, save_shot  # noqa: E402,F401


def _reduced(path):
    """quick.sispo at 20 frames with the terminator in view (reconstructs), two RD codecs."""
    replace_line(path, 'side = "with_sunnyside"', 'side = "with_terminator"')
    replace_line(path, 'focal_length = "50 mm"', 'focal_length = "80 mm"')
    replace_line(path, 'duration = "40 s"\nframes = 40', 'duration = "20 s"\nframes = 20')
    replace_line(path, '  { codec = "jpegls", levels = [0, 2, 8] },\n', "")
    return path


def _wait_run(win, qtbot, timeout_s):
    qtbot.waitUntil(lambda: win.jobs.last_status not in ("", "running"), timeout=int(timeout_s * 1000))
    return win.jobs.last_status


def test_run_fills_every_result_tab(qtbot, quick_copy, monkeypatch, tmp_path):
    from PySide6.QtCore import QPointF, Qt
    from PySide6.QtGui import QMouseEvent

    path = _reduced(quick_copy)
    win = open_window(qtbot, path, cache_dir=tmp_path / "cache")
    assert win.stale_stages() == list(win.graph.stages)
    assert win.run()
    status = _wait_run(win, qtbot, 600)
    assert status == "ok", win.jobs.state.text() + "\n" + win.jobs.log.toPlainText()[-3000:]
    assert win.stale_stages() == [] and win.stale_label.text().startswith("up to date")
    stages = [win.jobs.table.item(r, 1).text() for r in range(win.jobs.table.rowCount())]
    assert stages == list(win.graph.stages)
    assert all(win.jobs.table.cellWidget(r, 3).value() == 1000 for r in range(len(stages)))
    save_shot(win, "after_run", readme=True)

    frames = win.result_tabs[0]
    win.tabs.setCurrentWidget(frames)
    win.timeline.slider.setValue(10)
    qtbot.waitUntil(lambda: frames.filled and frames._ctx.frame == 10, timeout=10000)
    shown = {}
    for kind in ("raw", "composed", "compressed"):
        frames.kind.setCurrentText(kind)
        assert frames.filled, kind
        shown[kind] = frames.view.data.copy()
    assert shown["raw"].dtype.kind == "f" and shown["composed"].shape == shown["raw"].shape == (256, 320)
    for stretch in ("linear", "log", "asinh"):
        frames.stretch.setCurrentText(stretch)
        assert frames.filled
    frames.kind.setCurrentText("composed")
    view = frames.view
    centre = QPointF(view.width() / 2, view.height() / 2)
    view.mouseMoveEvent(QMouseEvent(QMouseEvent.MouseMove, centre, centre, Qt.NoButton, Qt.NoButton, Qt.NoModifier))
    x, y = view.pixel_at(centre.x(), centre.y())
    assert frames.pixel.text() == f"pixel ({x}, {y}) = {float(shown['composed'][y, x]):.6g} ADU"
    save_shot(win, "tab_frames", readme=True)

    for tab, name in zip(win.result_tabs[1:], ("tab_compression", "tab_reconstruction", "tab_performance",
                                                "tab_study")):
        win.tabs.setCurrentWidget(tab)
        qtbot.waitUntil(lambda tab=tab: tab.filled, timeout=20000)
        save_shot(win, name, readme=name in ("tab_compression", "tab_reconstruction"))
    compression, recon, performance, study = win.result_tabs[1:]
    assert performance.candidates_drawn >= 1  # reconstruction candidates: time against error
    assert compression.table.rowCount() == 20 and "png @ 6" in compression.summary.text()
    assert compression.shown_difference is not None and not compression.shown_difference.any()  # lossless
    win.tabs.setCurrentWidget(compression)
    compression.setting.setCurrentText("jpeg @ 50")
    assert np.count_nonzero(compression.shown_difference) > 0
    save_shot(win, "tab_compression_jpeg", readme=True)
    win.tabs.setCurrentWidget(recon)
    assert recon.metrics.rowCount() > 5 and recon.plotter is not None
    quantities = [recon.metrics.item(r, 0).text() for r in range(recon.metrics.rowCount())]
    assert any(q.startswith("accuracy") for q in quantities) and "reconstruct.chosen" in quantities
    # the three scores first: what was scored, then mission (the headline), shape with its fit, bound
    assert quantities[:2] == ["scored model", "how chosen"]
    scored = recon.metrics.item(0, 1).text()
    if scored.endswith("(mission)"):
        assert any(q.startswith("mission (") and q.endswith("accuracy median [m]") for q in quantities)
    else:  # every SfM model rejected: the mission row says so
        assert scored.endswith("(bound)") and "mission" in quantities
    assert any(q.startswith("shape (") and q.endswith("fit shift [m]") for q in quantities)
    assert "bound" in quantities or any(q.startswith("bound (") for q in quantities)
    assert recon.shown_scalar == "error_m"
    recon.view_choice.setCurrentIndex(1)  # completeness view of the truth
    assert recon.shown_scalar == "distance_m"
    save_shot(win, "tab_reconstruction_completeness")
    # which model is shown, the switcher, sparse points with both sets of cameras, matches, exact poses labelled
    from app.tab_reconstruction import EXACT

    names = [m["name"] for m in recon._models]
    assert recon.model_choice.count() == len(names) >= 2 and recon._models[0]["chosen"]
    assert recon.shown.text().startswith(f"Showing the chosen model <b>{names[0]}</b>") and "mapper kind" in \
        recon.shown.text() and "dense: patchmatch" in recon.shown.text()
    recon.view_choice.setCurrentIndex(2)
    assert recon.drawn_counts["points"] > 50 and recon.drawn_counts["cameras"] == recon.drawn_counts["true_cameras"]
    recon.side.setCurrentIndex(2)  # matches per frame and for a pair
    assert recon.matches.rowCount() == 20 and recon.shown_pair is not None and len(recon.shown_pair[0]) > 10
    save_shot(win, "tab_reconstruction_sparse", readme=True)
    recon.fit_choice.setCurrentIndex(1)  # the body's points close up (the cameras are 20 km away)
    assert np.linalg.norm(recon.plotter.camera.position) < 5000.0
    save_shot(win, "tab_reconstruction_sparse_body", readme=True)
    recon.fit_choice.setCurrentIndex(0)
    exact = next(i for i, m in enumerate(recon._models) if m["exact"])  # known_poses without pose errors
    recon.model_choice.setCurrentIndex(exact)
    assert recon.shown_model == names[exact] and recon.view_choice.currentIndex() == 2
    recon.side.setCurrentIndex(1)
    headers = [recon.cameras.horizontalHeaderItem(c).text() for c in range(recon.cameras.columnCount())]
    assert EXACT in recon.camera_note.text() and all(EXACT in h for h in headers[1:])
    save_shot(win, "tab_reconstruction_exact_poses", readme=True)
    assert study.table.rowCount() == 1

    out = tmp_path / "exported"
    assert win.start_export(path, out)
    assert _wait_run(win, qtbot, 300) == "ok", win.jobs.log.toPlainText()[-2000:]
    assert (out / "report.html").is_file() and (out / "manifest.json").is_file()
    close_window(win, monkeypatch)


def test_cancel_a_running_render(qtbot, quick_copy, monkeypatch, tmp_path):
    """Cancel stops the run and its Blender workers (the latency, goal <= 2 s, is measured by
    benchmarks/bench_cancel.py, not asserted here: wall time is noisy on shared machines)."""
    win = open_window(qtbot, quick_copy, cache_dir=tmp_path / "cache", wait_preview=False)
    assert win.run()

    def render_running():
        rows = [r for r in range(win.jobs.table.rowCount()) if win.jobs.table.item(r, 1).text() == "render"]
        return bool(rows) and win.jobs.table.item(rows[0], 2).text() == "running"

    qtbot.waitUntil(render_running, timeout=120000)
    time.sleep(1.0)  # the Blender workers are busy
    win.refresh_states()  # as an edit or a finished item would: the status line keeps saying what runs
    assert win.stale_label.text().startswith("running"), win.stale_label.text()
    win.jobs.cancel_button.click()
    assert win.jobs.status.state in ("cancelling", "stale")  # 'stale' once the run has already stopped
    status = _wait_run(win, qtbot, 60)  # a hang guard, not a speed check
    assert status == "cancelled", status
    assert "cancelled" in win.jobs.state.text() and win.jobs.retry_button.isEnabled()
    assert "render" in win.stale_stages()
    assert win.stale_label.text().startswith("cancelled; stale:"), win.stale_label.text()
    save_shot(win.jobs, "jobs_cancelled")
    close_window(win, monkeypatch)
