"""End-to-end batch runs through the real command line: outputs, cache reuse, exit codes 0/2/3/130."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pipeline import cli

from conftest import EXAMPLES, ROOT, replace_line


def _sispo(*args, env=None, **kw):
    return subprocess.run([sys.executable, "-m", "app.cli", *args], cwd=ROOT, capture_output=True, text=True,
                          env=env or os.environ.copy(), timeout=300, **kw)


def test_quick_example_end_to_end_and_rerun_from_cache(tmp_path):
    out, cache = tmp_path / "out", tmp_path / "cache"
    res = _sispo("--batch", str(EXAMPLES / "quick.sispo"), "--out", str(out), "--cache", str(cache))
    assert res.returncode == 0, res.stderr
    assert (out / ".sispo-results").exists()
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["status"] == "ok" and manifest["project"]["hash"]
    from pipeline.stages import available_stages

    assert [s["name"] for s in manifest["stages"]] == [s.name for s in available_stages()]
    assert manifest["packages"]["numpy"] == "1.26.4" and manifest["host"]["cpus"] >= 1
    assert manifest["seeds"]["body.seed"] == 7
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stages"]["scene"]["closest_approach_m"] == 20000.0
    html = (out / "report.html").read_text()
    assert "Scene geometry" in html and "data:image/png;base64," in html and "Not yet available" not in html
    assert "Evaluation against the truth" in html and "completeness observed" in html
    assert (out / "stages" / "scene" / "frames.npz").exists()
    assert (out / "stages" / "reconstruct" / "sparse" / "cameras.bin").exists()
    assert (out / "stages" / "evaluate" / "recon_error.ply").exists()
    assert summary["stages"]["reconstruct"]["registered"] > 0
    again = _sispo("--batch", str(EXAMPLES / "quick.sispo"), "--out", str(out), "--cache", str(cache), "-q")
    assert again.returncode == 0
    assert all(s["cache_hit"] for s in json.loads((out / "manifest.json").read_text())["stages"])


def test_python_m_pipeline_is_the_same_entry(tmp_path):
    res = subprocess.run([sys.executable, "-m", "pipeline", "--batch", str(EXAMPLES / "quick.sispo"), "--stages", "scene", "--out",
                          str(tmp_path / "o"), "--cache", str(tmp_path / "c"), "-q"], cwd=ROOT, capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "o" / "report.html").exists()


def test_help_documents_everything():
    res = _sispo("--help")
    assert res.returncode == 0
    for flag in ("--batch", "--stages", "--force", "--jobs", "--cache", "-v", "import-sispo", "cache gc", "exit codes"):
        assert flag in res.stdout, flag


def test_unknown_stage_exits_2(tmp_path, capsys):
    base = ["--batch", str(EXAMPLES / "quick.sispo"), "--out", str(tmp_path / "o"), "--cache", str(tmp_path / "c"), "-q"]
    assert cli.main(base + ["--stages", "rendr"]) == 2
    assert "not a stage" in capsys.readouterr().err
    assert cli.main(base + ["--jobs", "0"]) == 2


def test_failing_stage_exits_3_and_still_writes_manifest(quick_copy, tmp_path, capsys):
    # a closest approach inside the body is now refused by validation (exit 2); a mesh file that is not there
    # is found only by the scene stage, which fails
    replace_line(quick_copy, 'shape = "procedural"', 'shape = "file"\nshape_file = "missing.obj"')
    code = cli.main(["--batch", str(quick_copy), "--out", str(tmp_path / "o"), "--cache", str(tmp_path / "c"), "-q"])
    assert code == 3
    assert "missing.obj not found" in capsys.readouterr().err
    manifest = json.loads((tmp_path / "o" / "manifest.json").read_text())
    assert manifest["status"] == "failed" and manifest["stages"][0]["status"] == "failed"


def test_refuses_to_write_into_a_users_folder(tmp_path, capsys):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.docx").write_text("precious")
    code = cli.main(["--batch", str(EXAMPLES / "quick.sispo"), "--out", str(mine), "--cache", str(tmp_path / "c"), "-q"])
    assert code == 2 and "not made by SISPO Studio" in capsys.readouterr().err
    assert sorted(p.name for p in mine.iterdir()) == ["thesis.docx"]


def test_sigint_cancels_with_exit_130(quick_copy, tmp_path):
    script = (
        "import sys, pipeline.stages as st\n"
        "sys.path.insert(0, 'tests')\n"
        "from graph_stages import make_graph\n"
        "st.default_graph = make_graph\n"
        "from pipeline import cli\n"
        "sys.exit(cli.main(sys.argv[1:]))\n")
    env = dict(os.environ, SISPO_TEST_ITEM_SLEEP="0.2", SISPO_TEST_LOG=str(tmp_path / "log"))
    proc = subprocess.Popen([sys.executable, "-c", script, "--batch", str(quick_copy), "--out", str(tmp_path / "o"),
                             "--cache", str(tmp_path / "c"), "-q"], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    log = tmp_path / "log"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (log.exists() and "pixels f0002" in log.read_text()):
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)  # latency: benchmarks/bench_cancel.py; the timeout only guards a hang
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    manifest = json.loads((tmp_path / "o" / "manifest.json").read_text())
    assert manifest["status"] == "cancelled"
