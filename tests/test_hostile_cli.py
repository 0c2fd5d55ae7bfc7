"""Hostile inputs through the real command line (issue #14, items 4-5): never a traceback, exit 2 or 3 with one
line, nothing created before the arguments are checked; refs keyed by the project file's path."""

from __future__ import annotations

import errno
import json
import shutil
from pathlib import Path

import pytest

from pipeline import batch
from pipeline.batch import ref_name, run_batch
from pipeline.cache import Cache
from pipeline.project import load_project

from conftest import EXAMPLES, replace_line, run_cli
from graph_stages import make_graph




def _one_line(err: str) -> str:
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    return lines[0]


DEEP = {
    "arrays": "x = " + "[" * 600 + "]" * 600,
    "arrays-500": "x = " + "[" * 500 + "]" * 500,
    "inline tables": "x = " + "{a = " * 600 + "1" + "}" * 600,
    "dotted tables": "[" + ".".join(["a"] * 5000) + "]\nb = 1",
}


@pytest.mark.parametrize("case", sorted(DEEP))
def test_deep_nesting_is_refused_in_one_line(tmp_path, case):
    path = tmp_path / "deep.sispo"
    path.write_text(EXAMPLES.joinpath("quick.sispo").read_text() + "\n" + DEEP[case] + "\n")
    code, err = run_cli(["validate", str(path)])
    assert code == 2 and "nesting too deep" in _one_line(err)


def test_cache_or_out_that_is_a_file_is_refused_before_anything_is_created(quick_copy, tmp_path):
    a_file = tmp_path / "a-file"
    a_file.write_text("not a folder")
    out, cache = tmp_path / "out-new", tmp_path / "cache-new"
    for argv, what in ((["--cache", str(a_file), "--out", str(out)], "cache folder"),
                       (["--cache", str(a_file / "sub"), "--out", str(out)], "cache folder"),
                       (["--cache", str(cache), "--out", str(a_file)], "output folder"),
                       (["--cache", str(cache), "--out", str(a_file / "sub")], "output folder")):
        code, err = run_cli(["--batch", str(quick_copy), "-q", "--stages", "scene", *argv])
        line = _one_line(err)
        assert code == 2 and what in line and "is a file" in line, line
        assert not out.exists() and not cache.exists()


def _disk_full_on(names):
    real = batch.atomic_write_text

    def write(path, text, backup=False):
        if Path(path).name in names:
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        return real(path, text, backup=backup)

    return write


def test_disk_full_while_writing_the_report_is_exit_3_with_a_manifest(quick_copy, tmp_path, monkeypatch):
    monkeypatch.setattr(batch, "atomic_write_text", _disk_full_on({"report.html"}))
    out = tmp_path / "o"
    code, err = run_cli(["--batch", str(quick_copy), "-q", "--stages", "scene", "--cache", str(tmp_path / "c"),
                      "--out", str(out)])
    assert code == 3 and "Traceback" not in err and "No space left on device" in err
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["status"] == "failed" and "No space left" in manifest["error"]


def test_disk_full_everywhere_is_exit_3_in_one_line(quick_copy, tmp_path, monkeypatch):
    monkeypatch.setattr(batch, "atomic_write_text", _disk_full_on({"report.html", "manifest.json", "summary.json"}))
    code, err = run_cli(["--batch", str(quick_copy), "-q", "--stages", "scene", "--cache", str(tmp_path / "c"),
                      "--out", str(tmp_path / "o")])
    assert code == 3 and "Traceback" not in err and "No space left on device" in err


def test_disk_full_in_the_cache_ref_is_exit_3(quick_copy, tmp_path, monkeypatch):
    import pipeline.cache as cache_mod

    monkeypatch.setattr(cache_mod, "atomic_write_text", _disk_full_on({f"{ref_name(load_project(quick_copy))}.json"}))
    code, err = run_cli(["--batch", str(quick_copy), "-q", "--stages", "scene", "--cache", str(tmp_path / "c"),
                      "--out", str(tmp_path / "o")])
    assert code == 3 and "No space left on device" in _one_line(err)


def test_a_300_character_project_name_runs(quick_copy, tmp_path):
    replace_line(quick_copy, 'name = "Quick end-to-end check"', f'name = "{"N" * 300}"')
    long_file = quick_copy.with_name("q" * 200 + ".sispo")
    quick_copy.rename(long_file)
    outcome = run_batch(long_file, cache_dir=tmp_path / "c", out_dir=tmp_path / "o", graph=make_graph())
    assert outcome.status == "ok"
    refs = list((tmp_path / "c" / "refs").glob("*.json"))
    assert len(refs) == 1 and len(refs[0].name) <= 160


def test_refs_are_per_project_file_and_partial_runs_add_to_them(tmp_path):
    a, b = tmp_path / "a" / "quick.sispo", tmp_path / "b" / "quick.sispo"
    for path in (a, b):
        path.parent.mkdir()
        shutil.copy(EXAMPLES / "quick.sispo", path)
    replace_line(b, 'distance = "20 km"', 'distance = "30 km"')
    cache_dir = tmp_path / "c"
    run_batch(a, cache_dir=cache_dir, out_dir=tmp_path / "oa", graph=make_graph())
    run_batch(b, cache_dir=cache_dir, out_dir=tmp_path / "ob", graph=make_graph())
    cache = Cache(cache_dir)
    assert len(list(cache.refs.glob("*.json"))) == 2  # same file name, different folders: two refs
    assert cache.gc()["removed"] == 0  # a's entries survive b's run
    full = len(cache.keys())
    # a partial run of a (codec only) adds its keys instead of replacing the full run's ref
    replace_line(a, 'codec = "png"', 'codec = "jpeg"')
    run_batch(a, cache_dir=cache_dir, out_dir=tmp_path / "oa", graph=make_graph(), stages=["codec"])
    assert cache.gc()["removed"] == 0 and len(cache.keys()) == full + 1


def test_gc_during_a_running_batch_removes_nothing_it_uses(quick_copy, tmp_path):
    """A batch in another process commits items; gc meanwhile must neither delete them nor its temp folders."""
    import os
    import subprocess
    import sys
    import time

    from conftest import ROOT

    cache_dir, out = tmp_path / "c", tmp_path / "o"
    log = tmp_path / "child.log"
    env = dict(os.environ, SISPO_TEST_ITEM_SLEEP="0.1", SISPO_TEST_LOG=str(log),
               PYTHONPATH=os.pathsep.join([str(ROOT), str(ROOT / "tests")]))
    proc = subprocess.Popen([sys.executable, str(ROOT / "tests" / "graph_stages.py"), str(quick_copy), str(cache_dir),
                             str(out)], env=env)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            if log.exists() and sum(line.startswith("pixels f") for line in log.read_text().splitlines()) >= 5:
                break
            assert proc.poll() is None, "the batch ended before gc could run beside it"
            time.sleep(0.05)
        code, err = run_cli(["cache", "gc", "--cache", str(cache_dir)])
        assert code == 3 and "in use" in _one_line(err)
        assert proc.poll() is None  # gc ran while the batch was still going
    finally:
        assert proc.wait(120) == 0
    assert (out / "finished").exists()
    assert len(list((out / "stages" / "pixels" / "items").iterdir())) == 40  # no frame lost to gc
    assert run_cli(["cache", "gc", "--cache", str(cache_dir)])[0] == 0  # after the run: gc runs, keeps what is used
    _, rec = _run_graph(quick_copy, cache_dir, tmp_path / "o2")
    assert all(r.cache_hit for r in rec.values())


def _run_graph(project, cache_dir, out):
    outcome = run_batch(project, cache_dir=cache_dir, out_dir=out, graph=make_graph())
    return outcome, {r.name: r for r in outcome.runs[0].records}


def test_gc_keeps_a_live_writers_temp_folder_and_removes_a_dead_ones(tmp_path):
    import os
    import time

    cache = Cache(tmp_path / "c")
    live = cache.new_folder("render")  # this process: alive
    dead = cache.tmp / f"render~999999999~{live.name.split('~')[2]}~deadbeef"
    dead.mkdir()
    foreign_new = cache.tmp / "render~123~other-host~cafe0001"
    foreign_old = cache.tmp / "render~123~other-host~cafe0002"
    foreign_new.mkdir()
    foreign_old.mkdir()
    os.utime(foreign_old, (time.time() - 7 * 3600,) * 2)
    cache.gc()
    assert live.exists() and foreign_new.exists()
    assert not dead.exists() and not foreign_old.exists()


def test_cache_commands_on_a_file_fail_in_one_line(tmp_path):
    a_file = tmp_path / "a-file"
    a_file.write_text("x")
    for action in ("info", "gc", "verify"):
        code, err = run_cli(["cache", action, "--cache", str(a_file)])
        assert code == 2 and "cache folder" in _one_line(err), err


def test_gc_without_file_locks_removes_nothing_and_says_why(tmp_path, monkeypatch):
    import fcntl

    import pipeline.cache as cache_mod

    cache = Cache(tmp_path / "c")
    orphan = cache._path("ab" * 32)
    orphan.mkdir(parents=True)
    (orphan / "x").write_text("unreferenced")

    def no_locks(fd, op):
        raise OSError(37, "No locks available")

    monkeypatch.setattr(cache_mod.fcntl, "flock", no_locks)
    code, err = run_cli(["cache", "gc", "--cache", str(tmp_path / "c")])
    assert code == 3 and "cannot lock" in _one_line(err) and orphan.exists()
    assert fcntl is not None
