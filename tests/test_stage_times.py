"""Stage wall and CPU seconds and each stage's share in the manifest and the report."""

from __future__ import annotations

import json
import re

import pytest

from pipeline.batch import run_batch

from graph_stages import make_graph


def test_manifest_and_report_carry_stage_times_and_shares(quick_copy, tmp_path, monkeypatch):
    monkeypatch.setenv("SISPO_TEST_ITEM_SLEEP", "0.02")  # the items stage takes measurable time
    out = tmp_path / "o"
    outcome = run_batch(quick_copy, cache_dir=tmp_path / "c", out_dir=out, graph=make_graph())
    assert outcome.status == "ok"
    stages = json.loads((out / "manifest.json").read_text())["stages"]
    assert [s["name"] for s in stages] == ["times", "pixels", "codec"]
    assert sum(s["share"] for s in stages) == pytest.approx(1.0, abs=1e-3)
    pixels = next(s for s in stages if s["name"] == "pixels")
    assert pixels["seconds"] >= 40 * 0.02 * 0.9 and pixels["share"] == max(s["share"] for s in stages)
    assert all(s["cpu_s"] >= 0 for s in stages) and pixels["cpu_s"] < pixels["seconds"]  # sleeping costs no CPU
    html = (out / "report.html").read_text()
    assert "share of wall" in html and "CPU [s]" in html
    shown = [float(v) for v in re.findall(r"<td class=\"num\">([0-9.]+) %</td>", html)]
    assert len(shown) == 3 and sum(shown) == pytest.approx(100.0, abs=0.2)
    assert max(shown) == pytest.approx(100 * pixels["share"], abs=0.06)  # the manifest's share is rounded to 1e-4
