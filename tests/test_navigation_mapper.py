"""The navigation mapper (pipeline/reconstruct/mappers/navigation.py) on quick.sispo with 10 arcsec / 1 km priors.

Exact answers it must give on every seed: every frame registered, a metric body-fixed model that is never a
mirror image (its points lie on the true surface once the orbit-determination offset, which no image can
see, is removed), a boresight pointing better than the star tracker's after the adjustment, the relative
camera positions kept, and the offset left where the knowledge put it (a common shift of cameras and points
leaves every image unchanged).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import EXAMPLES
from pipeline.batch import run_batch
from pipeline.project import ProjectError, load_project

SEEDS = (0, 1, 2)
ATTITUDE_SIGMA_ARCSEC = 10.0
GSD_M = 20e3 * 13.8e-6 / 50e-3  # quick.sispo at closest approach: 5.5 m


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """quick.sispo (its [navigation] section: 10 arcsec, 1 km) at 20 frames, reconstructed once per seed."""
    import shutil

    folder = tmp_path_factory.mktemp("nav")
    path = folder / "nav.sispo"
    shutil.copy(EXAMPLES / "quick.sispo", path)
    project = load_project(path)
    assert project.model.reconstruction.mappers == ["navigation", "known_poses"]  # the default with the table
    nav = project.model.navigation
    assert nav.enabled and nav.attitude_sigma == pytest.approx(math.radians(10 / 3600)) and nav.position_sigma == 1e3
    out = {}
    for seed in SEEDS:
        project.with_changes({"sampling.frames": 20, "compression.rd": [], "reconstruction.dense": "none",
                              "reconstruction.mesh": "none", "evaluation.enabled": False,
                              "navigation.seed": seed}).save(path)
        outcome = run_batch(path, cache_dir=folder / "cache", out_dir=folder / f"out{seed}", stages=["reconstruct"])
        assert outcome.status == "ok", outcome.runs[0].error
        out[seed] = ({r.name: r for r in outcome.runs[0].records}["reconstruct"].entry.result, folder / f"out{seed}")
    return path, folder, out


@pytest.mark.parametrize("seed", SEEDS)
def test_navigation_model_is_chosen_metric_and_never_mirrored(runs, seed):
    from scipy.spatial import cKDTree

    from pipeline.scene.shapes import read_ply

    _, _, out = runs
    result, folder = out[seed]
    cands = {c["name"]: c for c in result["candidates"]}
    nav = cands["navigation"]
    assert result["chosen"] == "navigation" and nav["status"] == "ok" and nav["frame"] == "body"
    assert nav["registered"] == 20 and nav["points"] > 100
    assert nav["extra"]["shading_correlation"] > 0.3
    errors = nav["extra"]["errors_truth_diagnostic"]
    model = np.load(folder / "stages" / "reconstruct" / "candidates" / "navigation" / "model.npz")
    scene = np.load(folder / "stages" / "scene" / "frames.npz")
    shift = np.mean(model["centres"] - scene["cam_pos_body_m"][model["frames"]], axis=0)
    # the offset is the knowledge's: the images cannot see it (1 km prior; 0.85-1.3 km drawn here)
    assert np.linalg.norm(shift) == pytest.approx(errors["knowledge"]["position_m_median"], rel=1e-3)
    assert errors["adjusted"]["relative_position_m_median"] < 0.5
    truth, _ = read_ply(folder / "stages" / "scene" / "truth.ply")
    tree = cKDTree(truth)
    nav_m = np.median(tree.query(model["points"] - shift)[0])
    bound = np.load(folder / "stages" / "reconstruct" / "candidates" / "known_poses" / "model.npz")
    exact_m = np.median(tree.query(bound["points"])[0])  # the same matches triangulated with the exact poses
    # on the true surface as closely as the exact poses put it: upright and at scale, never depth-reversed
    # (a mirror image lies hundreds of metres off)
    assert nav_m < 1.25 * exact_m + 0.5 and nav_m < 3 * GSD_M, (nav_m, exact_m)


@pytest.mark.parametrize("seed", SEEDS)
def test_the_images_improve_the_known_attitude(runs, seed):
    _, _, out = runs
    errors = {c["name"]: c for c in out[seed][0]["candidates"]}["navigation"]["extra"]["errors_truth_diagnostic"]
    known, adjusted = errors["knowledge"], errors["adjusted"]
    assert adjusted["pointing_arcsec_median"] < ATTITUDE_SIGMA_ARCSEC < known["pointing_arcsec_median"] + 5.0
    assert adjusted["pointing_arcsec_median"] < 0.8 * known["pointing_arcsec_median"]
    assert adjusted["attitude_arcsec_median"] < known["attitude_arcsec_median"]
    assert adjusted["position_m_median"] <= known["position_m_median"] + 0.5
    # optical navigation's centre of figure would tell the offset several times better (not applied)
    extra = {c["name"]: c for c in out[seed][0]["candidates"]}["navigation"]["extra"]
    assert extra["opnav_centre_error_m"] < 0.3 * known["position_m_median"]


def test_every_frame_lost_is_one_line(runs):
    path, folder, _ = runs
    lost = folder / "lost.sispo"
    load_project(path).with_changes({"compression.downlink.loss": "independent",
                                     "compression.downlink.loss_probability": 1.0}).save(lost)
    outcome = run_batch(lost, cache_dir=folder / "cache", out_dir=folder / "lost", stages=["reconstruct"])
    assert outcome.status == "failed"
    assert "0 of 20 frames received" in outcome.runs[0].error and "\n" not in outcome.runs[0].error


def test_navigation_mapper_without_knowledge_and_bad_sigmas_are_refused(quick_copy):
    project = load_project(quick_copy)
    with pytest.raises(ProjectError, match=r"reconstruction.mappers: navigation needs navigation knowledge"):
        project.with_changes({"reconstruction.mappers": ["navigation"], "navigation.enabled": False})
    for field, value, why in [("attitude_sigma", "-10 arcsec", ">= 0"), ("attitude_sigma", "10", "with unit"),
                              ("position_sigma", 1000, "no unit"), ("position_sigma", "1 kg", "got unit")]:
        with pytest.raises(ProjectError, match=why):
            project.with_changes({"navigation.enabled": True, f"navigation.{field}": value})


def test_colmap_dense_without_cuda_is_one_line(runs):
    import pycolmap

    if pycolmap.has_cuda:
        pytest.skip("this pycolmap has CUDA: the refusal does not apply")
    path, folder, _ = runs
    other = folder / "colmap.sispo"
    load_project(path).with_changes({"reconstruction.dense": "colmap"}).save(other)
    outcome = run_batch(other, cache_dir=folder / "cache", out_dir=folder / "colmap", stages=["reconstruct"])
    assert outcome.status == "failed"
    error = outcome.runs[0].error
    assert "needs a CUDA build of pycolmap" in error and "'patchmatch'" in error and "\n" not in error
