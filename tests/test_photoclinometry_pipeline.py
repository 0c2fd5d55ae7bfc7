"""Photoclinometry through the real stages: reconstruct refines the stereo mesh, evaluate scores the refined
mesh like every other model, the report shows stereo against refined.

The refinement's own accuracy is tested on exact height fields (tests/test_photoclinometry.py) and measured in
benchmarks/bench_photoclinometry.py; this test holds the wiring: products declared and written, the keep/reject
decision stated with its reason, the refined scores in the summary next to the stereo ones.
"""

from __future__ import annotations

import json
import math

import numpy as np
import trimesh

from pipeline.batch import run_batch
from pipeline.project import load_project


def test_refined_mesh_is_written_scored_and_reported(quick_copy, tmp_path):
    load_project(quick_copy).with_changes({
        "sampling.frames": 12, "sampling.duration": "24 s", "compression.rd": [], "stars.enabled": False,
        "render.engine": "quicklook", "reconstruction.dense": "sgbm", "reconstruction.mesh_max_faces": 5000,
        "reconstruction.refine": "photoclinometry", "reconstruction.refine_frames": 8}).save(quick_copy)
    out = tmp_path / "o"
    outcome = run_batch(quick_copy, cache_dir=tmp_path / "c", out_dir=out)
    assert outcome.status == "ok", outcome.runs[0].error
    records = {r.name: r for r in outcome.runs[0].records}

    refine = records["reconstruct"].entry.result["refine"]
    assert isinstance(refine["accepted"], bool) and refine.get("note")  # the decision and why, either way
    mesh = trimesh.load(out / "stages" / "reconstruct" / "mesh_refined.ply", process=False)
    stereo = trimesh.load(out / "stages" / "reconstruct" / "mesh.ply", process=False)
    assert len(mesh.faces) == len(stereo.faces) > 0 and np.isfinite(mesh.vertices).all()

    evaluate = records["evaluate"].entry.result
    assert evaluate["refined"]["accepted"] == refine["accepted"]
    shape = evaluate["scores"]["shape"]
    for model in ("mesh", "refined"):  # both meshes scored the same way, finite
        assert math.isfinite(shape[model]["accuracy_median_m"]) and shape[model]["accuracy_median_m"] > 0
    assert (out / "stages" / "evaluate" / "refined_error.ply").exists()
    assert (out / "stages" / "evaluate" / "overlay_refined.png").exists()
    summary = json.loads((out / "summary.json").read_text())
    assert "refined" in json.dumps(summary["stages"]["evaluate"])
    assert "Photoclinometry: stereo against refined" in (out / "report.html").read_text()
