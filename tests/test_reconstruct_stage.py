"""Reconstruct + evaluate end to end on a small real render (Cycles -> sensor -> PNG -> pycolmap -> scores)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from conftest import replace_line
from pipeline.batch import run_batch
from pipeline.reconstruct.diagnose import collinearity, diagnoses


@pytest.fixture(scope="module")
def flyby(tmp_path_factory):
    """20 frames at 320x256 with the terminator in view (phase ~90 deg), reconstructed and scored once."""
    import shutil

    from conftest import EXAMPLES

    folder = tmp_path_factory.mktemp("recon")
    path = folder / "flyby.sispo"
    shutil.copy(EXAMPLES / "quick.sispo", path)
    replace_line(path, 'side = "with_sunnyside"', 'side = "with_terminator"')
    replace_line(path, 'focal_length = "50 mm"', 'focal_length = "80 mm"')
    replace_line(path, 'duration = "40 s"\nframes = 40', 'duration = "20 s"\nframes = 20')
    # images-only SfM and SGBM (the navigation mapper and PatchMatch have their own tests)
    replace_line(path, '# mappers: with the [navigation]', 'mappers = ["incremental", "prior", "known_poses"]\n#')
    replace_line(path, 'dense = "patchmatch"', 'dense = "sgbm"')
    # no navigation knowledge: the mission score places the model by the simulated poses
    replace_line(path, "[navigation]\n", "[navigation]\nenabled = false\n")
    replace_line(path, "rd = [", "rd_unused = [")
    text = path.read_text()
    start = text.index("rd_unused = [")
    path.write_text(text[:start] + text[text.index("]\n", text.index("jpegls")) + 2:])
    outcome = run_batch(path, cache_dir=folder / "cache", out_dir=folder / "out")
    assert outcome.status == "ok", outcome.runs[0].error
    return path, folder, outcome


def _result(outcome, stage):
    return {r.name: r for r in outcome.runs[0].records}[stage].entry.result


def test_all_frames_register_with_known_poses_and_sfm_gives_a_model(flyby):
    _, folder, outcome = flyby
    rec = _result(outcome, "reconstruct")
    cands = {c["name"]: c for c in rec["candidates"]}
    assert cands["known_poses"]["registered"] == 20 and cands["known_poses"]["points"] > 100
    assert rec["chosen"] in ("incremental", "prior")  # SfM, not the known poses, when SfM works
    assert rec["registered"] >= 10 and rec["points"] > 50
    assert 0 < cands["known_poses"]["reprojection_px"] < 2.0
    assert rec["mesh_faces"] > 1000 and rec["dense_points"] > 500
    stage = folder / "out" / "stages" / "reconstruct"
    for name in ("sparse/cameras.bin", "sparse/images.bin", "sparse/points3D.bin", "sparse_points.ply", "mesh.ply",
                 "mesh.obj", "mesh.glb", "dense_points.ply", "candidates/known_poses/model.npz"):
        assert (stage / name).exists(), name
    import pycolmap

    model = pycolmap.Reconstruction(str(stage / "sparse"))  # opens as a COLMAP model
    assert model.num_reg_images() == rec["registered"]


def test_scores_are_finite_and_within_loose_bounds(flyby):
    _, folder, outcome = flyby
    ev = _result(outcome, "evaluate")
    assert ev["radius_m"] == pytest.approx(390.0, rel=0.02)  # volume-equivalent diameter 780 m
    for cand in ev["candidates"].values():
        assert all(math.isfinite(v) for v in cand["metrics"].values())
    known = ev["candidates"]["known_poses"]
    # the exact-pose triangulation as it is (the bound): sparse median a few pixels (GSD 3.45 m = 0.9 % R)
    assert ev["scores"]["bound"]["model"] == "known_poses"
    assert ev["scores"]["bound"]["sparse"]["accuracy_median_pct_R"] < 5.0
    # its mission placement is by its cameras against the [navigation] knowledge: the cameras then carry
    # the orbit-determination offset the knowledge was given, and nothing of the truth
    from pipeline.project import load_project
    from pipeline.scene.navigation import knowledge
    from pipeline.stages.scene import FRAMES

    nav = load_project(folder / "flyby.sispo").model.navigation
    assert nav.enabled
    with np.load(folder / "out" / "stages" / "scene" / FRAMES) as arrays:
        offset = float(np.mean(knowledge(dict(arrays), nav).position_error_m))
    assert offset > 100.0 and known["cameras"]["position_error_m_mean"] == pytest.approx(offset, rel=0.05)
    assert known["alignment"]["scale"] == pytest.approx(1.0, abs=1e-6)
    mesh = ev["metrics"]
    assert 0.0 <= mesh["completeness_observed"] <= 1.0 and 0.0 <= mesh["fscore"] <= 1.0
    assert math.isfinite(mesh["accuracy_median_m"]) and ev["observed_fraction"] > 0.1
    assert ev["scores"]["shape"]["mesh"]["accuracy_median_pct_R"] < 50.0
    out = folder / "out" / "stages" / "evaluate"
    header = (out / "recon_error.ply").read_bytes()[:400]
    assert b"property float error_m" in header
    assert b"property float covered" in (out / "truth_completeness.ply").read_bytes()[:400]
    html = (folder / "out" / "report.html").read_text()
    assert "Evaluation against the truth" in html and "completeness observed" in html
    summary = json.loads((folder / "out" / "summary.json").read_text())
    assert summary["stages"]["evaluate"]["metrics"]["fscore"] == mesh["fscore"]


def test_the_report_opens_with_mission_shape_and_bound_and_says_what_was_scored(flyby):
    """An SfM model chosen: the headline is its mission score (no truth fit), beside shape and bound."""
    _, folder, outcome = flyby
    ev = _result(outcome, "evaluate")
    summary = json.loads((folder / "out" / "summary.json").read_text())["stages"]["evaluate"]
    assert ev["scored_model"] == summary["scored_model"] == "mission"
    assert summary["how_chosen"].startswith("chosen by observable quality")
    sc = summary["scores"]
    assert summary["metrics"] == sc["mission"]["mesh"] == ev["mesh"]  # the headline is the mission score
    assert sc["shape"]["mesh"] is not None and sc["shape"]["mesh_fit"]["shift_m"] >= 0.0
    assert sc["bound"]["sparse"] is not None and sc["bound"]["label"].startswith("upper bound: exact simulated poses")
    # the truth fit can only lower the median distance it minimises (trimmed): shape <= mission, up to noise
    assert sc["shape"]["mesh"]["accuracy_median_m"] <= 1.05 * sc["mission"]["mesh"]["accuracy_median_m"]
    html = (folder / "out" / "report.html").read_text()
    first = html.index("<h2>")
    assert html[first:].startswith("<h2>Scores: mission / shape / bound</h2>")
    assert html.index("Scored model: ") < html.index("<h2>Project</h2>")
    for cell in ("mission (the headline)", "F whole surface", "the fit moved it", "not available to a mission"):
        assert cell in html[first:html.index("<h2>Project</h2>")], cell


def test_an_evaluation_edit_reruns_only_the_evaluation(flyby):
    path, folder, _ = flyby
    replace_line(path, "sample_points = 20000", "sample_points = 20000\ntolerance = 0.02")
    again = run_batch(path, cache_dir=folder / "cache", out_dir=folder / "out2")
    hits = {r.name: r.cache_hit for r in again.runs[0].records}
    assert all(hits[s] for s in ("scene", "render", "compose", "compress", "reconstruct")) and not hits["evaluate"]
    assert _result(again, "evaluate")["tau_m"] == pytest.approx(0.02 * _result(again, "evaluate")["radius_m"])


def test_diagnoses_name_the_hard_cases():
    lines = diagnoses(frames_total=120, received=[f"f{k:04d}" for k in range(118)], black=["f0000"], registered=3,
                      chosen="incremental", apparent_px=np.full(118, 6.0), short_side_px=256,
                      features={"lossless_mean": 3000.0, "received_mean": 80.0}, keypoints={"f0001": 12},
                      candidates=[{"name": "incremental", "status": "ok", "note": ""},
                                  {"name": "global", "status": "failed", "note": "no model"}], collinear=False)
    text = " ".join(lines)
    assert "3 of 120 frames registered; apparent size below 6 px" in text
    assert "2 of 120 frames were not received" in text and "all black" in text
    assert "keypoints per frame fell from 3000 to 80" in text and "Mapper 'global' failed" in text
    filled = diagnoses(frames_total=120, received=["f0000"] * 120, black=[], registered=120, chosen="incremental",
                       apparent_px=np.r_[np.full(39, 300.0), np.full(81, 100.0)], short_side_px=256, features=None,
                       keypoints={}, candidates=[], collinear=False)
    assert filled == ["Body fills the frame in 39 of 120 frames: the limb is cut off, expect a flattened model."]
    assert collinearity(np.c_[np.linspace(0, 1, 10), np.zeros(10), np.zeros(10)]) < 1e-12


def test_spatial_matching_priors_and_perturbed_known_poses(flyby, tmp_path):
    """Spatial matching on the trajectory priors, the prior mapper, and known poses with a 5 m error model."""
    import shutil

    path, folder, _ = flyby
    variant = tmp_path / "variant.sispo"
    shutil.copy(path, variant)
    replace_line(variant, "[reconstruction]", '[reconstruction]\nmatcher = "spatial"\npose_position_error = "5 m"')
    replace_line(variant, 'mappers = ["incremental", "prior", "known_poses"]', 'mappers = ["prior", "known_poses"]')
    # the pose error model alone: without [navigation] the mission placement is against the simulated
    # poses (with it, the cameras would carry the knowledge's ~850 m OD offset, tested above)
    replace_line(variant, "[navigation]", "[navigation]\nenabled = false")
    outcome = run_batch(variant, cache_dir=folder / "cache", out_dir=tmp_path / "out")
    assert outcome.status == "ok", outcome.runs[0].error
    rec = _result(outcome, "reconstruct")
    cands = {c["name"]: c for c in rec["candidates"]}
    assert rec["verified_pairs"] > 20 and cands["known_poses"]["registered"] == 20
    assert rec["reference"] == "reference"  # perturbed poses are not the exact reference
    ev = _result(outcome, "evaluate")
    known = ev["candidates"]["known_poses"]["cameras"]
    # the camera-based alignment absorbs part of the random 5 m offsets; what is left is of that size
    assert 0.5 < known["position_error_m_mean"] < 15.0


def test_study_report_shows_reconstruction_against_data_volume(flyby, tmp_path):
    import shutil

    path, folder, _ = flyby
    study = tmp_path / "study.sispo"
    shutil.copy(path, study)
    study.write_text(study.read_text() + '\n[study.axes]\ncompression = [{ codec = "png", level = 9 }, '
                     '{ codec = "jpeg2000", level = 20 }]\n')
    outcome = run_batch(study, cache_dir=folder / "cache", out_dir=tmp_path / "out")
    assert outcome.status == "ok" and len(outcome.runs) == 2
    html = (tmp_path / "out" / "report.html").read_text()
    assert "Reconstruction against data volume" in html and "accuracy median [% R]" in html
    assert "compared on the <b>mission</b> score" in html and "scored model" in html


def test_a_forced_rerun_reproduces_the_reconstruction(flyby, tmp_path):
    """Seeded RANSAC and single-threaded mappers: the same inputs give the same choice and registrations.

    The point counts may still differ by a few (measured: 261 vs 263 for the known-poses triangulation),
    from pycolmap parts that stay multi-threaded; they must agree within 3 %.
    """
    path, folder, outcome = flyby
    again = run_batch(path, cache_dir=folder / "cache", out_dir=tmp_path / "out", stages=["reconstruct"], force=True)
    first, second = _result(outcome, "reconstruct"), _result(again, "reconstruct")
    assert second["chosen"] == first["chosen"]
    for a, b in zip(first["candidates"], second["candidates"]):
        assert (a["name"], a["status"], a["registered"]) == (b["name"], b["status"], b["registered"])
        assert b["points"] == pytest.approx(a["points"], rel=0.03)
