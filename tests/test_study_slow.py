"""The thesis study at reduced size end to end, reconstruction and scores included (slow; `make test-slow`)."""

from __future__ import annotations

import json

import pytest

from pipeline.batch import run_batch

from conftest import EXAMPLES


@pytest.mark.slow
def test_thesis_study_small(tmp_path):
    outcome = run_batch(EXAMPLES / "thesis_study_small.sispo", cache_dir=tmp_path / "c", out_dir=tmp_path / "o")
    assert outcome.status == "ok" and len(outcome.runs) == 40
    # five compression runs per geometry share scene, render and compose through the cache
    hits = [sum(r.cache_hit for r in o.records if r.name not in ("compress", "reconstruct", "evaluate"))
            for o in outcome.runs]
    assert hits.count(3) == 32
    html = (tmp_path / "o" / "report.html").read_text()
    assert "Data volume against quality" in html and "Reconstruction against data volume" in html
    run = json.loads((tmp_path / "o" / "runs" / outcome.runs[4].run.run_id / "summary.json").read_text())
    assert run["stages"]["compress"]["codec"] == "jpeg2000" and run["stages"]["compress"]["level"] == 1.0
