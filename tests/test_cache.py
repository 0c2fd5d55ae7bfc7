"""Content-addressed cache and stage graph: hits, selective reruns, resume after a kill, gc."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pipeline.batch import run_batch
from pipeline.cache import Cache, stage_key
from pipeline.canonical import canonical_json, content_key
from pipeline.stage import compute_key
from pipeline.project import load_project
from pipeline.stages.scene import SceneStage

from conftest import ROOT, replace_line
from graph_stages import make_graph


@pytest.fixture
def calls(tmp_path, monkeypatch):
    log = tmp_path / "calls.log"
    monkeypatch.setenv("SISPO_TEST_LOG", str(log))

    def _read():
        lines = log.read_text().splitlines() if log.exists() else []
        log.write_text("")
        return lines

    return _read


def _run(project, cache_dir, out, **kw):
    outcome = run_batch(project, cache_dir=cache_dir, out_dir=out, graph=make_graph(), **kw)
    return {r.name: r for r in outcome.runs[0].records}


def test_canonical_json_is_deterministic_and_strict():
    assert canonical_json({"b": 1, "a": [0.1, 2]}) == '{"a":[0.1,2],"b":1}'
    assert content_key({"x": 1.0000000000000002}) != content_key({"x": 1.0})
    with pytest.raises(TypeError):
        canonical_json({"p": Path("/abs")})
    with pytest.raises(ValueError):
        canonical_json({"x": float("nan")})


def test_key_independent_of_project_location(quick_copy, tmp_path):
    other = tmp_path / "elsewhere" / "deep" / "copy.sispo"
    other.parent.mkdir(parents=True)
    shutil.copy(quick_copy, other)
    a, b = load_project(quick_copy), load_project(other)
    assert compute_key(SceneStage(), a, {}) == compute_key(SceneStage(), b, {})


def test_cosmetic_edit_hits_the_cache(quick_copy, cache_dir, tmp_path, calls):
    first = _run(quick_copy, cache_dir, tmp_path / "o")
    assert all(not r.cache_hit for r in first.values())
    assert calls().count("times") == 1
    replace_line(quick_copy, 'name = "Quick end-to-end check"', 'name = "Renamed"\ncolor = "#ff00ff"')
    replace_line(quick_copy, 'description = "Didymos-like', 'description = "Another text, Didymos-like')
    second = _run(quick_copy, cache_dir, tmp_path / "o")
    assert all(r.cache_hit for r in second.values())
    assert calls() == []
    assert {n: r.key for n, r in first.items()} == {n: r.key for n, r in second.items()}


def test_real_edit_reruns_only_dependents(quick_copy, cache_dir, tmp_path, calls):
    _run(quick_copy, cache_dir, tmp_path / "o")
    calls()
    replace_line(quick_copy, 'focal_length = "50 mm"', 'focal_length = "60 mm"')  # affects 'pixels' only
    rec = _run(quick_copy, cache_dir, tmp_path / "o")
    assert rec["times"].cache_hit and rec["codec"].cache_hit and not rec["pixels"].cache_hit
    ran = calls()
    assert "times" not in ran and "codec" not in ran and len([c for c in ran if c.startswith("pixels f")]) == 40
    replace_line(quick_copy, 'distance = "20 km"', 'distance = "21 km"')  # upstream: everything reruns
    rec = _run(quick_copy, cache_dir, tmp_path / "o")
    assert not any(r.cache_hit for r in rec.values())


def test_force_recomputes_only_requested_stage(quick_copy, cache_dir, tmp_path, calls):
    _run(quick_copy, cache_dir, tmp_path / "o")
    calls()
    rec = _run(quick_copy, cache_dir, tmp_path / "o", stages=["codec"], force=True)
    assert set(rec) == {"times", "codec"} and rec["times"].cache_hit and not rec["codec"].cache_hit
    assert calls() == ["codec"]


def test_failed_item_keeps_the_others(quick_copy, cache_dir, tmp_path, calls, monkeypatch):
    monkeypatch.setenv("SISPO_TEST_FAIL_ITEM", "f0007")
    outcome = run_batch(quick_copy, cache_dir=cache_dir, out_dir=tmp_path / "o", graph=make_graph())
    assert outcome.status == "failed" and "f0007" in outcome.runs[0].error
    calls()
    monkeypatch.delenv("SISPO_TEST_FAIL_ITEM")
    rec = _run(quick_copy, cache_dir, tmp_path / "o")
    assert rec["pixels"].items_cached == 39
    assert [c for c in calls() if c.startswith("pixels f")] == ["pixels f0007"]


def test_killed_run_resumes_with_finished_items(quick_copy, cache_dir, tmp_path, calls):
    out = tmp_path / "o"
    env = dict(os.environ, SISPO_TEST_ITEM_SLEEP="0.15", SISPO_TEST_LOG=str(tmp_path / "child.log"),
               PYTHONPATH=os.pathsep.join([str(ROOT), str(ROOT / "tests")]))
    proc = subprocess.Popen([sys.executable, str(ROOT / "tests" / "graph_stages.py"), str(quick_copy),
                             str(cache_dir), str(out)], env=env, start_new_session=True)
    log = tmp_path / "child.log"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        done = [line for line in (log.read_text().splitlines() if log.exists() else []) if line.startswith("pixels f")]
        if len(done) >= 5:
            break
        assert proc.poll() is None, "worker ended before it could be killed"
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (out / "finished").exists()
    finished_before = len([line for line in log.read_text().splitlines() if line.startswith("pixels f")])
    rec = _run(quick_copy, cache_dir, out)
    assert rec["times"].cache_hit
    # an item logs before its commit (which fsyncs): the kill may fall between the two for the one item in flight
    assert finished_before - 1 <= rec["pixels"].items_cached < 40
    recomputed = [c for c in calls() if c.startswith("pixels f")]
    assert len(recomputed) == 40 - rec["pixels"].items_cached
    cache = Cache(cache_dir)
    keys = len(cache.keys())  # the killed run's items are the finished run's: every entry is referenced
    assert cache.gc() == {"removed": 0, "kept": keys, "bytes_freed": 0} and keys == 40 + 2 + 1
    assert not any(cache.tmp.iterdir())  # the killed worker's half-written item folder is gone


def test_writer_commits_nothing_on_error(tmp_path):
    cache = Cache(tmp_path / "c")
    key = stage_key("x", 1, {}, {}, {})
    with pytest.raises(RuntimeError):
        with cache.writer(key) as w:
            (w.folder / "half.bin").write_bytes(b"123")
            raise RuntimeError("boom")
    assert cache.get(key) is None and not any(cache.tmp.iterdir())


def test_entries_are_immutable_first_writer_wins(tmp_path):
    cache = Cache(tmp_path / "c")
    key = stage_key("x", 1, {"a": 1}, {}, {})
    with cache.writer(key) as w:
        (w.folder / "f.txt").write_text("first")
    with cache.writer(key) as w:
        (w.folder / "f.txt").write_text("second")
    assert cache.get(key).file("f.txt").read_text() == "first"


def test_gc_removes_unreferenced(quick_copy, cache_dir, tmp_path):
    _run(quick_copy, cache_dir, tmp_path / "o")
    cache = Cache(cache_dir)
    live_before = len(cache.keys())
    replace_line(quick_copy, 'distance = "20 km"', 'distance = "30 km"')
    _run(quick_copy, cache_dir, tmp_path / "o")
    assert len(cache.keys()) == 2 * live_before
    stats = cache.gc()
    assert stats["removed"] == live_before and len(cache.keys()) == live_before
    rec = _run(quick_copy, cache_dir, tmp_path / "o")
    assert all(r.cache_hit for r in rec.values())


def test_study_runs_share_upstream_entries(tmp_path, cache_dir, calls):
    from conftest import EXAMPLES

    path = tmp_path / "study.sispo"
    shutil.copy(EXAMPLES / "quick.sispo", path)
    replace_line(path, "[output]", '[study]\n[study.axes]\ncompression = [{codec = "png"}, {codec = "jpeg2000", level = 100}]\n\n[output]')
    outcome = run_batch(path, cache_dir=cache_dir, out_dir=tmp_path / "o", graph=make_graph())
    assert len(outcome.runs) == 2
    second = {r.name: r for r in outcome.runs[1].records}
    assert second["times"].cache_hit and second["pixels"].cache_hit and not second["codec"].cache_hit
    assert calls().count("times") == 1
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert [r["status"] for r in summary["runs"]] == ["ok", "ok"]
    assert (tmp_path / "o" / "runs" / outcome.runs[1].run.run_id / "report.html").exists()


def test_force_replaces_the_entry(quick_copy, cache_dir, tmp_path, calls):
    first = _run(quick_copy, cache_dir, tmp_path / "o")
    created = Cache(cache_dir).get(first["codec"].key).meta["created"]
    again = _run(quick_copy, cache_dir, tmp_path / "o", stages=["codec"], force=True)
    assert again["codec"].key == first["codec"].key
    assert Cache(cache_dir).get(again["codec"].key).meta["created"] > created
