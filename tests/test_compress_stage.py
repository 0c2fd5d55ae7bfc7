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


def test_allocation_fits_budget_and_favours_priority():
    from pipeline.compress.downlink import allocate

    sizes = np.array([[100, 40, 10]] * 5, dtype=float)
    priority = np.array([4, 0, 1, 2, 3])  # frame 1 most important
    choice, notes = allocate(sizes, priority, budget_bytes=250)
    spent = sizes[np.arange(5), choice].sum()
    assert spent <= 250 and choice[1] == 0 and choice[0] == 2  # best to the top frame, cheapest to the last
    choice, notes = allocate(sizes, priority, budget_bytes=25)
    assert (choice < 0).sum() == 3 and choice[1] == 2 and "not sent" in notes[0]


def test_packet_loss_models_are_seeded_and_bursty():
    from pipeline.compress.downlink import lost_packets, transmit

    a = lost_packets(10000, "independent", np.random.default_rng(1), p_loss=0.1)
    b = lost_packets(10000, "independent", np.random.default_rng(1), p_loss=0.1)
    assert np.array_equal(a, b) and abs(a.mean() - 0.1) < 0.01
    ge = lost_packets(20000, "gilbert_elliott", np.random.default_rng(2), p_good_to_bad=0.01, p_bad_to_good=0.2,
                      loss_good=0.0, loss_bad=1.0)
    # stationary bad share 0.01 / 0.21; bursts: mean run length of losses ~ 1 / p(B->G) = 5
    assert abs(ge.mean() - 0.01 / 0.21) < 0.015
    edges = np.diff(np.r_[0, ge.astype(int), 0])
    runs = np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)
    assert 3.5 < runs.mean() < 6.5
    assert transmit(b"abcdefgh", 3, np.array([False, True, False])) == b"abc\x00\x00\x00gh"


def test_budget_and_lossy_link_in_the_stage(quick_copy, tmp_path):
    load_project(quick_copy).with_changes({
        "sampling.frames": 6, "compression.rd": [], "compression.crop": True,
        "compression.downlink": {"budget": "0.2 Mbit", "ladder": [{"codec": "png", "level": 9},
                                                                {"codec": "jpeg", "level": 60},
                                                                {"codec": "jpeg", "level": 10}],
                                 "loss": "independent", "loss_probability": 0.05, "packet_bytes": 256}}).save(quick_copy)
    outcome = run_batch(quick_copy, cache_dir=tmp_path / "c", out_dir=tmp_path / "o")
    assert outcome.status == "ok", outcome.runs[0].error
    d = json.loads((tmp_path / "o" / "summary.json").read_text())["stages"]["compress"]["downlink"]
    assert d["sent_bytes"] <= d["budget_bytes"]
    received = sorted(p.name for p in (tmp_path / "o" / "stages" / "compress" / "downlink").glob("*.png"))
    assert len(received) == d["frames_sent"] - len(d["lost"])
    assert set(d["lost"]).isdisjoint({r[:-4] for r in received})  # a lost frame is never silently replaced
