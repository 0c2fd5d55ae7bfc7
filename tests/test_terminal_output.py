"""What a batch run prints: COLMAP's glog lines kept out at the default verbosity, ``-q`` quieter,
``-v`` with COLMAP's warnings explained once, the last line naming ``report.html``; and ``sispo validate``
printing the SI values the README promises.

The end-to-end check is a real run of every stage at a small size (20 frames, SGBM stereo), its stdout
and stderr into one log file as ``sispo --batch ... > log 2>&1`` does.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest

from pipeline import cli, colmap_log

from conftest import EXAMPLES, ROOT, replace_line

GLOG_LINE = re.compile(r"^[IWEF]\d{4}(\d{4})? \d\d:\d\d:\d\d")  # glog's prefix: I1222 or I20261222, then the time


def _env(**extra) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("GLOG_") and k != "_SISPO_GLOG_SET"}
    env["PYTHONPATH"] = str(ROOT)
    env.update(extra)
    return env


# the real command line, with every report figure's tick labels checked as it is saved (prints nothing)
FIGURE_CHECK = """
import json, sys
from pipeline import figure_ticks as ft
real, record = ft.declutter, open(sys.argv.pop(1), "w")
def declutter(fig, renderer=None):
    hidden = real(fig, renderer)
    record.write(json.dumps({"axes": len(fig.get_axes()), "hidden": hidden,
                             "overlaps": ft.overlapping_tick_labels(fig)}) + "\\n")
    record.flush()
    return hidden
ft.declutter = declutter
from app.cli import main
sys.exit(main(sys.argv[1:]))
"""


def _batch_to_log(args, log, env=None, figures=None) -> int:
    """``python -m app.cli --batch ARGS > log 2>&1``; returns the exit code (``figures``: record the tick
    label check of every saved figure there)."""
    cmd = [sys.executable, "-m", "app.cli"] if figures is None else [sys.executable, "-c", FIGURE_CHECK, str(figures)]
    with open(log, "w") as handle:
        return subprocess.run([*cmd, "--batch", *map(str, args)], cwd=ROOT,
                              stdout=handle, stderr=subprocess.STDOUT, env=env or _env(), timeout=600).returncode


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """quick.sispo at 20 frames with SGBM stereo: every stage (pycolmap included) in about 40 s."""
    folder = tmp_path_factory.mktemp("small")
    path = folder / "small.sispo"
    path.write_text((EXAMPLES / "quick.sispo").read_text())
    replace_line(path, 'duration = "40 s"\nframes = 40', 'duration = "20 s"\nframes = 20')
    replace_line(path, 'dense = "patchmatch"', 'dense = "sgbm"')
    replace_line(path, "dense_max_pairs = 20", "dense_max_pairs = 8")
    replace_line(path, "sample_points = 20000", "sample_points = 5000")
    return path


@pytest.fixture(scope="module")
def default_run(small, tmp_path_factory):
    folder = tmp_path_factory.mktemp("run")
    log = folder / "log"
    rc = _batch_to_log([small, "--out", folder / "out", "--cache", folder / "cache"], log,
                       figures=folder / "figures.jsonl")
    return rc, log.read_text().splitlines(), folder


def test_default_run_log_is_short_has_no_glog_lines_and_ends_with_the_report(default_run):
    rc, lines, folder = default_run
    assert rc == 0, "\n".join(lines[-30:])
    glog = [line for line in lines if GLOG_LINE.match(line)]
    assert not glog, glog[:5]
    assert len(lines) <= 80, len(lines)
    report = (folder / "out" / "report.html").resolve()
    assert report.is_file()
    assert lines[-1] == f"report: {report}"
    assert lines[-2] == f"results: {(folder / 'out').resolve()}"
    assert any(line.startswith("[") and "reconstruct: started" in line for line in lines)  # pycolmap did run


def test_every_report_figure_of_the_run_has_readable_tick_labels(default_run):
    import json

    _, _, folder = default_run
    figures = [json.loads(line) for line in (folder / "figures.jsonl").read_text().splitlines()]
    assert len(figures) >= 8  # scene, render strip and noise, compose, compression x2, timing, evaluation x2
    assert [f["overlaps"] for f in figures if f["overlaps"]] == []


def _report_text(folder) -> tuple[str, str]:
    import html
    import re

    page = (folder / "out" / "report.html").read_text()
    return page, html.unescape(re.sub(r"<[^>]+>", " ", re.sub(r"<img[^>]*>", "", page)))


def test_report_warns_on_render_noise_marks_the_chosen_model_and_fills_every_ratio(default_run):
    import re

    _, _, folder = default_run
    page, text = _report_text(folder)
    # quick.sispo renders 4 spp: its render noise is above the target, and the report says so and why
    assert re.search(r"Warning: Render noise [\d.]+ % at 4 spp is [\d.]+x its target [\d.]+ % "
                     r"\(render.noise_fraction = 0.33 x the sensor's shot noise", text), text[:3000]
    # the chosen (scored) model leads each candidate table, marked
    recon = page[page.index("<th>mapper</th>"):]
    first = re.search(r"<tbody><tr><td>(.*?)</td>", recon).group(1)
    assert first.startswith("<b>&#9654; ")
    evaluation = page[page.index("<th>reconstruction</th><th>state</th>"):]
    row = re.search(r"<tbody><tr><td>(.*?)</td><td>(.*?)</td>", evaluation)
    assert row.group(1).startswith("<b>&#9654; ") and "chosen: scored" in row.group(2)
    # every codec row of the compression table has its ratio
    comp = page[page.index("<th>setting</th><th>bytes</th><th>ratio</th>"):]
    comp = comp[:comp.index("</table>")]
    rows = re.findall(r"<tr><td>([^<]*)</td><td[^>]*>([^<]*)</td><td[^>]*>([^<]*)</td>", comp)
    assert len(rows) == 11, rows  # the sent png and the ten rate-distortion settings
    for setting, nbytes, ratio in rows:
        raw = 20 * 320 * 256
        assert abs(float(ratio) - raw / int(nbytes.replace(",", ""))) < 0.01, (setting, nbytes, ratio)


def test_quiet_prints_only_the_final_lines(default_run, small):
    _, _, folder = default_run
    log = folder / "quiet.log"
    rc = _batch_to_log([small, "--out", folder / "out", "--cache", folder / "cache", "-q"], log)  # from the cache
    lines = log.read_text().splitlines()
    assert rc == 0, lines
    assert not [line for line in lines if GLOG_LINE.match(line)]
    assert not [line for line in lines if line.startswith("[")]  # no progress lines
    assert len(lines) == 3 and lines[-1].startswith("report: ") and lines[-1].endswith("report.html"), lines


def test_glog_level_follows_the_options_and_a_users_setting_wins(monkeypatch):
    assert [colmap_log.glog_level(v) for v in (0, 1, 2, 3)] == [2, 1, 0, 0]
    assert colmap_log.glog_level(2, quiet=True) == 3
    monkeypatch.delenv("GLOG_minloglevel", raising=False)
    monkeypatch.delenv("_SISPO_GLOG_SET", raising=False)
    monkeypatch.setattr(colmap_log, "_USER_SET", False)
    assert colmap_log.configure(1) == 1 and os.environ["GLOG_minloglevel"] == "1"
    assert colmap_log.configure(0, quiet=True) == 3 and os.environ["GLOG_minloglevel"] == "3"  # ours: may change
    monkeypatch.setenv("GLOG_minloglevel", "0")  # exported by the user before SISPO Studio started
    monkeypatch.delenv("_SISPO_GLOG_SET")
    monkeypatch.setattr(colmap_log, "_USER_SET", True)
    assert colmap_log.configure(0) == 0 and os.environ["GLOG_minloglevel"] == "0"


def test_level_reaches_an_already_loaded_pycolmap(monkeypatch):
    pycolmap = pytest.importorskip("pycolmap")
    before = pycolmap.logging.minloglevel
    monkeypatch.delenv("_SISPO_GLOG_SET", raising=False)
    monkeypatch.setattr(colmap_log, "_USER_SET", False)
    monkeypatch.setenv("GLOG_minloglevel", "2")
    try:
        colmap_log.configure(1)
        assert pycolmap.logging.minloglevel == 1
        colmap_log.configure(0)
        assert pycolmap.logging.minloglevel == 2
    finally:
        pycolmap.logging.minloglevel = before


def test_worker_processes_import_pycolmap_quiet():
    """A process that imports the reconstruction package (a Dask worker) gets the default level before pycolmap."""
    code = ("import pipeline.reconstruct, pycolmap, sys; pycolmap.logging.info('chatter'); "
            "pycolmap.logging.error('an error'); print(pycolmap.logging.minloglevel)")
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=_env(), capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "2"
    assert "chatter" not in res.stderr and "an error" in res.stderr  # errors still reach the terminal


def test_verbose_explains_the_known_colmap_warnings_once(small, tmp_path):
    log = tmp_path / "v.log"
    rc = _batch_to_log([small, "--out", tmp_path / "out", "--cache", tmp_path / "cache", "--stages", "scene",
                        "-v"], log)
    text = log.read_text()
    assert rc == 0, text
    assert text.count("Failed to fix Gauge") == 1 and text.count("maximum number of threads") == 1
    assert "harmless" in text
    assert text.splitlines()[-1].startswith("report: ")


def test_validate_prints_the_si_values_the_readme_promises(capsys):
    readme = (ROOT / "README.md").read_text()
    assert re.search(r"sispo validate PROJECT\.sispo +check a project and print its SI values", readme)
    assert cli.main(["validate", str(EXAMPLES / "quick.sispo")]) == 0
    out = capsys.readouterr().out
    assert 'encounter.distance = "20 km" -> 20000 m' in out
    assert 'encounter.speed = "1 km/s" -> 1000 m/s' in out
    assert 'orbit.i = "3.408231185574551 deg" -> 0.0594848559 rad' in out
    assert 'instrument.pixel_pitch = "13.8 um" -> 1.38e-05 m' in out
    assert "sampling.frames = 40" in out
    assert 'encounter.date = "2017-08-15T12:00:00 TDB" -> JD 2457981.00000000 TDB' in out
