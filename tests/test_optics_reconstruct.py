"""The reconstruction told the ``[optics]`` distortion (COLMAP OPENCV / FULL_OPENCV, fixed) or left to
estimate it (``reconstruction.intrinsics = 'estimate'``); a project without optics keeps its pinhole
camera and its cache key."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.project import load_project
from pipeline.reconstruct.frames import Intrinsics, undistort_folder
from pipeline.render import optics
from pipeline.stage import compute_key
from pipeline.stages import default_graph

DISTORTED = {"optics.enabled": True, "optics.k1": -8.0, "optics.p2": 2e-4}


def test_the_camera_given_to_colmap(quick_copy):
    project = load_project(quick_copy)
    assert Intrinsics.from_project(project.model) == Intrinsics.from_instrument(project.model.instrument)
    known = Intrinsics.from_project(project.with_changes(DISTORTED).model)
    f = 50e-3 / 13.8e-6
    assert known.model == "OPENCV" and known.distortion == (-8.0, 0.0, 0.0, 2e-4)
    assert [float(v) for v in known.colmap_params().split(",")] == pytest.approx([f, f, 160.0, 128.0, -8.0, 0.0,
                                                                                   0.0, 2e-4], rel=1e-15)
    full = Intrinsics.from_project(project.with_changes({**DISTORTED, "optics.k3": 50.0}).model)
    assert full.model == "FULL_OPENCV" and full.distortion == (-8.0, 0.0, 0.0, 2e-4, 50.0, 0.0, 0.0, 0.0)
    est = Intrinsics.from_project(project.with_changes({**DISTORTED, "reconstruction.intrinsics": "estimate"}).model)
    assert est.model == "OPENCV" and est.distortion == (0.0, 0.0, 0.0, 0.0)
    assert known.pinhole == Intrinsics.from_instrument(project.model.instrument)


def test_the_reconstruct_key_is_unchanged_without_optics_and_follows_the_lens(quick_copy):
    graph = default_graph()
    stage = graph.stages["reconstruct"]
    upstream = {"scene": "s", "compose": "c", "compress": "z"}
    project = load_project(quick_copy)
    base = compute_key(stage, project, upstream)
    assert "lens" not in stage.params(project.model)
    assert "intrinsics" not in stage.params(project.model)["reconstruction"]
    known = compute_key(stage, project.with_changes(DISTORTED), upstream)
    estimate = compute_key(stage, project.with_changes({**DISTORTED, "reconstruction.intrinsics": "estimate"}),
                           upstream)
    assert len({base, known, estimate}) == 3


def test_pycolmap_database_holds_the_known_opencv_camera(tmp_path, quick_copy):
    import cv2
    import pycolmap

    known = Intrinsics.from_project(load_project(quick_copy).with_changes(DISTORTED).model)
    images = tmp_path / "images"
    images.mkdir()
    cv2.imwrite(str(images / "f0000.png"), np.zeros((256, 320), np.uint8))
    db = tmp_path / "db.db"
    pycolmap.Database.open(db).close()
    reader = pycolmap.ImageReaderOptions(camera_model=known.model, camera_params=known.colmap_params())
    pycolmap.import_images(db, images, camera_mode=pycolmap.CameraMode.SINGLE, options=reader)
    d = pycolmap.Database.open(db)
    try:
        camera = d.read_all_cameras()[0]
    finally:
        d.close()
    assert camera.model.name == "OPENCV"
    np.testing.assert_allclose(camera.params, [float(v) for v in known.colmap_params().split(",")], rtol=1e-15)


def test_undistorted_frames_for_dense_stereo_are_the_pinhole_frames(tmp_path):
    import cv2

    from test_optics import LENS, centroids, interior, spots

    pinhole, u, v = spots(LENS, sigma=1.3)
    distorted = optics.remap(pinhole, optics.distortion_maps(LENS))
    scale = 250.0 / distorted.max()
    folder = tmp_path / "in"
    folder.mkdir()
    cv2.imwrite(str(folder / "f0000.png"), np.rint(distorted * scale).astype(np.uint8))
    intr = Intrinsics(320, 256, LENS.f_px, LENS.cx, LENS.cy, "OPENCV", (LENS.k1, LENS.k2, LENS.p1, LENS.p2))
    out = undistort_folder(folder, tmp_path / "out", intr.model, [float(x) for x in intr.colmap_params().split(",")])
    back = cv2.imread(str(out / "f0000.png"), cv2.IMREAD_UNCHANGED).astype(float)
    keep = interior(u, v, LENS)
    err = np.hypot(*(centroids(back, u[keep], v[keep]) - np.column_stack([u, v])[keep]).T)
    assert err.max() <= 0.1  # 8-bit quantisation on top of the 0.05 px resampling check
    with pytest.raises(ValueError, match="only OPENCV"):
        undistort_folder(folder, tmp_path / "x", "RADIAL", [1.0] * 6)
