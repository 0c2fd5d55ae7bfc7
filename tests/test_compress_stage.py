"""Compress stage end to end on real rendered frames: decoded frames, metrics, crop, RD sweep, report."""

from __future__ import annotations

import json

import cv2
import numpy as np

from pipeline.batch import run_batch
from pipeline.project import load_project


def test_compress_stage_outputs(quick_copy, tmp_path):
    project = load_project(quick_copy).with_changes({
        "sampling.frames": 4, "compression.codec": "jpeg2000", "compression.level": 100, "compression.crop": True,
        "compression.rd": [{"codec": "png", "levels": [9]}, {"codec": "jpegls", "levels": [0, 4]}]})
    project.save(quick_copy)
    outcome = run_batch(quick_copy, cache_dir=tmp_path / "c", out_dir=tmp_path / "o")
    assert outcome.status == "ok", outcome.runs[0].error
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())["stages"]["compress"]
    assert summary["frames"] == 4 and summary["codec"] == "jpeg2000"
    assert summary["bytes"] < summary["uncropped_bytes"] < summary["raw_bytes"]  # cropping pays off
    rd = {(p["codec"], p["level"]): p for p in summary["rd"]}
    assert rd[("png", 9.0)]["altered_percent"] == 0 and rd[("jpegls", 0.0)]["altered_percent"] == 0
    assert rd[("jpegls", 4.0)]["bpp"] < rd[("jpegls", 0.0)]["bpp"]
    item = tmp_path / "o" / "stages" / "compress" / "items" / "f0001"
    decoded = cv2.imread(str(item / "decoded.png"), cv2.IMREAD_UNCHANGED)
    science = cv2.imread(str(tmp_path / "o" / "stages" / "compose" / "items" / "f0001" / "science.png"),
                         cv2.IMREAD_UNCHANGED)
    assert decoded.shape == science.shape and decoded.dtype == science.dtype
    assert (item / "frame.jp2").stat().st_size > 0
    html = (tmp_path / "o" / "report.html").read_text()
    assert "Compression" in html and "rate-distortion" in html and "difference images" in html
    # changing only the codec reuses render and compose from the cache
    load_project(quick_copy).with_changes({"compression.codec": "png", "compression.level": 9}).save(quick_copy)
    again = run_batch(quick_copy, cache_dir=tmp_path / "c", out_dir=tmp_path / "o")
    records = {r.name: r for r in again.runs[0].records}
    assert records["render"].cache_hit and records["compose"].cache_hit and not records["compress"].cache_hit
