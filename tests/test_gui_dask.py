"""The jobs panel's runs on a Dask cluster: the same controller, tasks shown from the cluster's events."""

from __future__ import annotations

import pytest

pytest.importorskip("PySide6")
pytest.importorskip("distributed")


def test_run_controller_on_a_local_cluster(qtbot, quick_copy, tmp_path):
    from app.jobs_panel import RunController
    from pipeline.cache import Cache
    from pipeline.project import load_project
    from pipeline.stages import default_graph

    controller = RunController()
    controller.scheduler = "local-cluster:1"
    events, lines = [], []
    controller.task_event.connect(lambda label, event, task: events.append((label, event, task["name"])))
    controller.log_line.connect(lines.append)
    with qtbot.waitSignal(controller.run_finished, timeout=180_000) as finished:
        assert controller.start([("main", load_project(quick_copy))], Cache(tmp_path / "cache"), default_graph(),
                                stages=["scene"])
    status, error, results = finished.args
    assert status == "ok", error
    assert any(line.startswith("executor: dask at local-cluster:1") for line in lines)
    assert ("main", "finish", "scene") in events
    assert [r.name for r in results["main"]] == ["scene"] and results["main"][0].status == "done"
