"""The Didymos example (the thesis scenario, 120 frames at 2464x2054) end to end: about 22 minutes of
CPU on 2 cores, so slow (`make test-slow`). ``SISPO_TEST_CACHE`` points it at an existing cache."""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np
import pytest

from pipeline.batch import run_batch

from conftest import EXAMPLES


@pytest.mark.slow
def test_didymos_report_shows_the_error_coloured_mesh_and_the_metric_table(tmp_path):
    cache = Path(os.environ.get("SISPO_TEST_CACHE", tmp_path / "cache"))
    outcome = run_batch(EXAMPLES / "didymos_flyby.sispo", cache_dir=cache, out_dir=tmp_path / "o")
    assert outcome.status == "ok", outcome.runs[0].error
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())["stages"]
    rec, ev = summary["reconstruct"], summary["evaluate"]
    assert rec["frames"] == 120 and rec["chosen"] is not None and rec["mesh_faces"] > 1000
    # the headline (mission) score is placed by the 1 km navigation knowledge, so its size is that of
    # the OD offset; the shape score (rigid fit to the truth) is the one that measures the reconstruction
    mesh, shape = ev["mesh"], ev["scores"]["shape"]["mesh"]
    assert ev["scored_model"] == "mission" and np.isfinite(mesh["accuracy_median_m"])
    assert 0.0 <= mesh["fscore"] <= 1.0
    assert 0 < shape["accuracy_median_pct_R"] < 5.0
    assert 0.0 < shape["completeness_observed"] <= 1.0 and 0.0 < shape["fscore"] <= 1.0
    html = (tmp_path / "o" / "report.html").read_text()
    section = html[html.index("Evaluation against the truth"):]
    assert "accuracy median [m] (% R)" in section and "completeness observed [%]" in section
    assert re.search(r"<td>\w+ mesh</td><td>[0-9.]+ \([0-9.]+ %\)", section)  # the mesh's row of the table
    assert 'alt="overlay.png" src="data:image/png;base64,' in section
    overlay = tmp_path / "o" / "stages" / "evaluate" / "overlay.png"
    assert overlay.stat().st_size > 20_000
    ply = (tmp_path / "o" / "stages" / "evaluate" / "recon_error.ply").read_bytes()[:600]
    assert b"property float error_m" in ply or b"property double error_m" in ply
