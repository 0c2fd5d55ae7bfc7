"""Compression tab: the headline and per-frame table follow the chosen codec setting; decoded-frame and
original | decoded | difference views. The frames come from a real run of scene → compress with the
quick-look render engine (6 frames), so the tab reads the compress stage's own cache entries."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("PySide6")
pytest.importorskip("pyvistaqt")

from conftest import replace_line  # noqa: E402
from gui_helpers import close_window, gui_state, open_window, save_shot  # noqa: E402,F401


@pytest.fixture
def compressed(quick_copy, tmp_path):
    from pipeline.batch import run_batch

    replace_line(quick_copy, "samples = 4\n", 'samples = 4\nengine = "quicklook"\n')
    replace_line(quick_copy, 'duration = "40 s"\nframes = 40', 'duration = "6 s"\nframes = 6')
    cache = tmp_path / "cache"
    outcome = run_batch(quick_copy, cache_dir=cache, out_dir=tmp_path / "out", stages=["compress"])
    assert outcome.status == "ok", [r.error for r in outcome.runs]
    return quick_copy, cache


def test_compression_tab_follows_the_chosen_setting(qtbot, compressed, monkeypatch):
    path, cache = compressed
    win = open_window(qtbot, path, cache_dir=cache, wait_preview=False)
    tab = win.result_tabs[1]
    win.tabs.setCurrentWidget(tab)
    qtbot.waitUntil(lambda: tab.filled, timeout=30000)
    entry = win.states["compress"].entry
    assert "png @ 6" in tab.summary.text() and "(sent)" in tab.summary.text()
    assert tab.table.rowCount() == 6 and tab.shown_difference is not None and not tab.shown_difference.any()

    tab.setting.setCurrentText("jpeg @ 50")
    s = tab.shown_summary
    assert "jpeg @ 50" in tab.summary.text() and "not sent" in tab.summary.text() and "png" not in tab.summary.text()
    aggregate = next(p for p in entry.result["rd"] if p["codec"] == "jpeg" and p["level"] == 50)
    assert s["bytes"] == aggregate["bytes"]  # the stage's own sum over frames
    assert s["psnr_db_mean"] == pytest.approx(aggregate["psnr_db"], rel=1e-12)
    assert s["ratio"] == pytest.approx(entry.result["raw_bytes"] / aggregate["bytes"], rel=1e-12)
    headers = [tab.table.horizontalHeaderItem(c).text() for c in range(tab.table.columnCount())]
    assert tab.table.rowCount() == 6 and "psnr_db" in headers and "bytes" in headers
    col, frame_col = headers.index("bytes"), headers.index("frame")
    item_bytes = {}
    for name in entry.item_names():
        point = next(p for p in entry.item(name).result["rd"] if p["codec"] == "jpeg" and p["level"] == 50)
        item_bytes[name] = point["bytes"]
    shown = {tab.table.item(r, frame_col).text(): int(float(tab.table.item(r, col).text())) for r in range(6)}
    assert shown == item_bytes  # the per-frame table is the jpeg @ 50 rows, not the sent png's
    assert np.count_nonzero(tab.shown_difference) > 0
    save_shot(win, "tab_compression_setting", readme=True)

    tab.view.setCurrentText("decoded frame")
    assert tab.shown_decoded is not None and tab.shown_decoded.shape == tab.shown_original.shape
    assert not np.array_equal(tab.shown_decoded, tab.shown_original)  # lossy at quality 50
    assert len(tab.plot.figure.axes[0].images) == 1
    save_shot(win, "tab_compression_decoded", readme=True)

    tab.view.setCurrentText("original | decoded | difference")
    d = tab.shown_decoded.astype(np.int64) - tab.shown_original.astype(np.int64)
    assert np.array_equal(tab.shown_difference, d)
    assert sum(len(ax.images) for ax in tab.plot.figure.axes) == 3
    save_shot(win, "tab_compression_side_by_side", readme=True)

    tab.setting.setCurrentIndex(0)  # back to the sent setting: its numbers again
    assert "png @ 6" in tab.summary.text() and tab.shown_summary["bytes"] == entry.result["bytes"]
    close_window(win, monkeypatch)
