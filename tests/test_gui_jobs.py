"""Jobs panel: every stage row visible at the default window size, and the run-status state machine
(idle / stale / running / cancelling / done / failed) that the status line shows."""

from __future__ import annotations

import threading

import pytest

pytest.importorskip("PySide6")
pytest.importorskip("pyvistaqt")

from gui_helpers import close_window, gui_state, open_window, save_shot  # noqa: E402,F401

from app.jobs_panel import RunStatus  # noqa: E402


def test_run_status_transitions():
    s = RunStatus()
    assert s.state == "idle" and s.text() == "no project"
    assert s.refreshed(["render", "compose"]) == "stale" and s.text() == "stale: render, compose"
    assert s.start() == "running" and s.text() == "running..."
    s.progress("render", "3/40")
    assert s.refreshed(["render", "compose"]) == "running"  # a refresh during the run: never 'stale'
    assert s.text() == "running: render 3/40"
    assert s.cancel() == "cancelling" and s.text().startswith("cancelling")
    assert s.refreshed(["render"]) == "cancelling"
    assert s.finished("cancelled") == "stale" and s.text() == "cancelled; stale: render"
    s.start()
    assert s.finished("failed", "ValueError: bad") == "failed" and s.text() == "failed: ValueError: bad"
    assert s.refreshed(["render"]) == "failed"  # stays on screen ...
    assert s.refreshed(["render"], edited=True) == "stale"  # ... until an edit
    s.start()
    assert s.finished("ok") == "done" and s.refreshed([]) == "done" and s.text() == "up to date"
    s.start()
    s.finished("ok")
    assert s.refreshed(["compress"]) == "stale"  # edited while it ran
    assert s.refreshed(None) == "idle"
    for wrong in (s.cancel, lambda: s.finished("ok")):
        with pytest.raises(ValueError):
            wrong()
    s.start()
    with pytest.raises(ValueError):
        s.start()


def test_all_stage_rows_visible_and_status_line_during_a_run(qtbot, quick_copy, monkeypatch, tmp_path):
    win = open_window(qtbot, quick_copy, cache_dir=tmp_path / "cache", wait_preview=False)
    assert win.size().width() == 1500 and win.size().height() == 950  # the default window size
    table = win.jobs.table
    stages = list(win.graph.stages)
    assert len(stages) == 6 and [table.item(r, 1).text() for r in range(table.rowCount())] == stages
    qtbot.waitUntil(lambda: table.viewport().height() > 0)
    viewport = table.viewport().rect()
    for r in range(table.rowCount()):  # every row wholly inside the viewport: no scrolling needed
        assert viewport.contains(table.visualItemRect(table.item(r, 1))), (r, viewport, table.visualItemRect(table.item(r, 1)))
    assert table.verticalScrollBar().maximum() == 0
    assert win.stale_label.text().startswith("stale: scene, render")
    save_shot(win, "jobs_plan", readme=True)

    # a run through the real controller whose body waits for cancel (a stand-in workload, so the test does
    # not depend on how long a stage takes): the status line follows the run, not the stale stages
    started = threading.Event()

    def body(token, results):
        started.set()
        while not token.wait(0.05):
            pass
        token.check()
        return "ok", ""

    assert win.jobs.begin(lambda c, jobs: c._launch(body))
    assert started.wait(10)
    assert win.stale_label.text().startswith("running")
    win.refresh_states()  # what an edit, the scene worker or a finished item does meanwhile
    assert win.stale_label.text().startswith("running") and "stale" not in win.stale_label.text().split("[")[0]
    save_shot(win, "jobs_running", readme=True)
    win.jobs.cancel_button.click()
    assert win.jobs.status.state == "cancelling" and win.stale_label.text().startswith("cancelling")
    qtbot.waitUntil(lambda: win.jobs.last_status == "cancelled", timeout=10000)
    assert win.jobs.status.state == "stale" and win.stale_label.text().startswith("cancelled; stale: scene")
    close_window(win, monkeypatch)
