"""Cache integrity (issue #14, items 1-3 and 10): damaged entries are found, quarantined and recomputed
byte-identical; commits never report success without an entry; entries and their links are read-only;
atomic saves keep a file at the target, its mode and its symlink, and respect the umask."""

from __future__ import annotations

import io
import json
import logging
import os
import stat
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import pytest

from pipeline import cli
from pipeline import cache as cache_mod
from pipeline.batch import materialize, run_batch
from pipeline.cache import ENTRY_FILE, Cache, CacheError, EntryWriter, stage_key
from pipeline.fsutil import atomic_write_text

from graph_stages import make_graph


def _run(project, cache_dir, out, **kw):
    outcome = run_batch(project, cache_dir=cache_dir, out_dir=out, graph=make_graph(), **kw)
    return outcome, {r.name: r for r in outcome.runs[0].records}


def _stage_files(out: Path) -> dict[str, bytes]:
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted((out / "stages").rglob("*")) if p.is_file()}


def _writable(path: Path) -> Path:
    os.chmod(path, 0o644)  # entries are 0444; a hostile edit (or root) gets past that
    return path


def _flip(cache, rec):
    path = _writable(cache.get(rec["pixels"].key).item("f0003").file("px.json"))
    data = bytearray(path.read_bytes())
    data[5] ^= 0x01
    path.write_bytes(bytes(data))
    return "pixels item f0003", "does not match its SHA-256"


def _truncate(cache, rec):
    path = _writable(cache.get(rec["times"].key).file("dist.npy"))
    path.write_bytes(path.read_bytes()[:-8])
    return "times", "truncated"


def _delete(cache, rec):
    cache.get(rec["codec"].key).file("codec.txt").unlink()
    return "codec", "codec.txt is missing"


def _edit_result(cache, rec):
    meta_file = _writable(cache.get(rec["pixels"].key).item("f0010").path / ENTRY_FILE)
    meta = json.loads(meta_file.read_text())
    meta["result"]["px"] *= 1.5  # a plausible number, silently wrong
    meta_file.write_text(json.dumps(meta))
    return "pixels item f0010", "own checksum"


def _cut_entry_json(cache, rec):
    meta_file = _writable(cache.get(rec["times"].key).path / ENTRY_FILE)
    meta_file.write_bytes(meta_file.read_bytes()[:40])
    return "times", "not valid JSON"


@pytest.mark.parametrize("damage", [_flip, _truncate, _delete, _edit_result, _cut_entry_json])
def test_damaged_entry_is_quarantined_and_recomputed_byte_identical(quick_copy, cache_dir, tmp_path, damage,
                                                                    caplog):
    clean, rec = _run(quick_copy, cache_dir, tmp_path / "clean")
    assert clean.status == "ok"
    expected = _stage_files(tmp_path / "clean")
    name, why = damage(Cache(cache_dir), rec)
    with caplog.at_level(logging.WARNING, logger="sispo.cache"):
        again, rec2 = _run(quick_copy, cache_dir, tmp_path / "again")
    assert again.status == "ok"
    lines = [r.getMessage() for r in caplog.records if r.name == "sispo.cache"]
    assert len(lines) == 1 and name in lines[0] and why in lines[0] and "quarantine" in lines[0], lines
    assert "\n" not in lines[0]
    assert _stage_files(tmp_path / "again") == expected  # byte-identical to the clean run
    manifest = json.loads((tmp_path / "again" / "manifest.json").read_text())
    assert manifest["cache_damaged"] == lines
    assert any(Cache(cache_dir).quarantine.iterdir())
    # the repaired cache verifies and the next run is a full hit
    assert Cache(cache_dir).verify() == []
    _, rec3 = _run(quick_copy, cache_dir, tmp_path / "third")
    assert all(r.cache_hit for r in rec3.values())


def test_a_cached_run_hashes_each_file_once(quick_copy, cache_dir, tmp_path, monkeypatch):
    _run(quick_copy, cache_dir, tmp_path / "o")
    hashed: list[str] = []
    real = cache_mod.sha256_file
    monkeypatch.setattr(cache_mod, "sha256_file", lambda p, *a: hashed.append(str(p)) or real(p, *a))
    _, rec = _run(quick_copy, cache_dir, tmp_path / "o")
    assert all(r.cache_hit for r in rec.values())
    cache = Cache(cache_dir)
    files = [str(cache._path(k) / name) for k in cache.keys() for name in cache.peek(k).meta["files"]]
    assert sorted(hashed) == sorted(files)  # every file once, none twice


def _cli(argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with redirect_stderr(err), redirect_stdout(out):
        try:
            code = cli.main(argv)
        except SystemExit as exc:
            code = exc.code
    return code, out.getvalue(), err.getvalue()


def test_cache_verify_and_repair(quick_copy, cache_dir, tmp_path):
    _, rec = _run(quick_copy, cache_dir, tmp_path / "o")
    assert _cli(["cache", "verify", "--cache", str(cache_dir)])[0] == 0
    _flip(Cache(cache_dir), rec)
    code, out, err = _cli(["cache", "verify", "--cache", str(cache_dir)])
    assert code == 3 and "pixels item f0003" in out and "--repair" in err and "Traceback" not in err
    code, out, err = _cli(["cache", "verify", "--repair", "--cache", str(cache_dir)])
    assert code == 0 and "quarantined" in out
    code, out, _ = _cli(["cache", "verify", "--cache", str(cache_dir)])
    assert code == 3 and "item f0003" in out and "not in the cache" in out  # the stage entry misses it now
    _, rec = _run(quick_copy, cache_dir, tmp_path / "o")
    assert rec["pixels"].items_cached == 39 and rec["pixels"].status == "done"
    assert _cli(["cache", "verify", "--cache", str(cache_dir)])[0] == 0


def test_commit_replaces_a_damaged_final_and_never_swallows_a_failed_rename(tmp_path, monkeypatch):
    cache = Cache(tmp_path / "c")
    key = stage_key("x", 1, {"a": 1}, {}, {})
    final = cache._path(key)
    final.mkdir(parents=True)
    (final / ENTRY_FILE).write_text('{"key": "')  # a cut entry.json from a crashed writer
    with cache.writer(key, {"stage": "x"}) as w:
        (w.folder / "f.txt").write_text("new")
    entry = cache.get(key)
    assert entry is not None and entry.file("f.txt").read_text() == "new"

    other = stage_key("x", 1, {"a": 2}, {}, {})
    folder = cache.new_folder()
    (folder / "f.txt").write_text("x")

    def refuse(src, dst):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(cache_mod.os, "rename", refuse)
    with pytest.raises(CacheError, match="cannot commit"):
        EntryWriter(other, folder, {}).commit(cache._path(other), cache)


def test_materialize_refuses_a_missing_item(quick_copy, cache_dir, tmp_path):
    _, rec = _run(quick_copy, cache_dir, tmp_path / "o")
    cache = Cache(cache_dir)
    entry = cache.get(rec["pixels"].key)
    cache.drop(entry.meta["items"]["f0005"])
    with pytest.raises(FileNotFoundError, match="f0005"):
        materialize(entry, cache, tmp_path / "m")


def test_entries_and_results_links_are_read_only(quick_copy, cache_dir, tmp_path):
    out = tmp_path / "o"
    _run(quick_copy, cache_dir, out)
    cache = Cache(cache_dir)
    for key in cache.keys():
        for path in cache._path(key).rglob("*"):
            if path.is_file():
                assert stat.S_IMODE(path.stat().st_mode) == 0o444, path
    for path in (out / "stages").rglob("*"):
        if path.is_file():
            assert stat.S_IMODE(path.stat().st_mode) == 0o444, path  # a link or copy, never writable


def test_save_with_backup_keeps_a_file_at_the_target(tmp_path, monkeypatch):
    target = tmp_path / "p.sispo"
    target.write_text("old")
    real = os.replace
    seen = []

    def watch(src, dst):
        seen.append(target.exists())
        return real(src, dst)

    monkeypatch.setattr(os, "replace", watch)
    atomic_write_text(target, "new", backup=True)
    assert all(seen) and seen
    assert target.read_text() == "new" and (tmp_path / "p.sispo.bak").read_text() == "old"


def test_save_keeps_mode_and_writes_through_a_symlink(tmp_path):
    real = tmp_path / "real.sispo"
    real.write_text("old")
    os.chmod(real, 0o640)
    link = tmp_path / "link.sispo"
    link.symlink_to(real)
    atomic_write_text(link, "new", backup=True)
    assert link.is_symlink() and real.read_text() == "new"
    assert stat.S_IMODE(real.stat().st_mode) == 0o640
    assert (tmp_path / "real.sispo.bak").read_text() == "old"


def test_written_files_respect_the_umask(quick_copy, cache_dir, tmp_path):
    old = os.umask(0o022)
    try:
        _run(quick_copy, cache_dir, tmp_path / "o")
        for name in ("manifest.json", "summary.json", "report.html"):
            assert stat.S_IMODE((tmp_path / "o" / name).stat().st_mode) == 0o644, name
        from pipeline.project import load_project

        project = load_project(quick_copy)
        saved = tmp_path / "saved.sispo"
        project.save(saved)
        assert stat.S_IMODE(saved.stat().st_mode) == 0o644
        os.umask(0o027)
        project.save(tmp_path / "group.sispo")
        assert stat.S_IMODE((tmp_path / "group.sispo").stat().st_mode) == 0o640
    finally:
        os.umask(old)
