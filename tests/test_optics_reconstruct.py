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


def synthetic_model(k_true, noise_px: float, seed: int = 0, n_img: int = 8, n_pts: int = 400):
    """Points filling a 480x384 field seen from 8 translated cameras; keypoints projected through COLMAP's own
    OPENCV camera with ``k_true`` (+ Gaussian noise), the model's camera starting at zero distortion."""
    import pycolmap

    rng = np.random.default_rng(seed)
    w, h, f = 480, 384, 870.0
    true = pycolmap.Camera(model="OPENCV", width=w, height=h, params=[f, f, 240, 192, *k_true])
    rec = pycolmap.Reconstruction()
    rec.add_camera_with_trivial_rig(pycolmap.Camera(model="OPENCV", width=w, height=h,
                                                    params=[f, f, 240, 192, 0, 0, 0, 0], camera_id=1))
    pts = rng.uniform([-3, -2.5, 8], [3, 2.5, 12], (n_pts, 3))
    centres = [np.array([0.4 * (i - n_img / 2), 0.1 * i, 0.0]) for i in range(n_img)]

    def inside(uv):
        return (uv[:, 0] > 0) & (uv[:, 0] < w) & (uv[:, 1] > 0) & (uv[:, 1] < h)

    pts = pts[np.sum([inside(true.img_from_cam(pts - c)) for c in centres], axis=0) >= 3]
    ids = np.array([rec.add_point3D(p, pycolmap.Track()) for p in pts])
    for i, c in enumerate(centres):
        uv = true.img_from_cam(pts - c)
        ok = inside(uv)
        image = pycolmap.Image(name=f"f{i:04d}.png", keypoints=uv[ok] + rng.normal(0, noise_px, uv[ok].shape),
                               camera_id=1, image_id=i + 1)
        rec.add_image_with_trivial_frame(image, pycolmap.Rigid3d(pycolmap.Rotation3d(np.array([0.0, 0, 0, 1])), -c))
        for j, pid in enumerate(ids[ok]):
            rec.add_observation(int(pid), pycolmap.TrackElement(i + 1, j))
    return rec


@pytest.mark.parametrize("noise_px, tol_k1", [(0.0, 1e-3), (0.5, 0.10)])
def test_bundle_adjustment_estimates_the_distortion_only_when_asked(noise_px, tol_k1):
    """The mappers' options (``incremental_options(refine_distortion=...)``) drive COLMAP's bundle
    adjustment: asked, it recovers k1 = -0.4 from zero (to 1e-3 noise-free, within 10 % with 0.5 px keypoint
    noise: measured 6.3 %, 366 points; k2 is poorly determined); not asked, the coefficients stay zero."""
    import pycolmap

    from pipeline.reconstruct.sfm import incremental_options

    k_true = [-0.4, 0.1, 2e-4, -1e-4]
    for refine in (False, True):
        rec = synthetic_model(k_true, noise_px)
        pycolmap.bundle_adjustment(rec, incremental_options(0, refine_distortion=refine).get_global_bundle_adjustment())
        k = np.array(rec.cameras[1].params)[4:]
        if refine:
            assert abs(k[0] - k_true[0]) <= tol_k1 * (1 if noise_px == 0 else abs(k_true[0])), k
            assert rec.compute_mean_reprojection_error() < max(0.01, 1.2 * noise_px)
        else:
            assert np.all(k == 0.0)
