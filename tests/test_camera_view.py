"""The 3D view's look-through-the-camera view registers with the rendered frames.

Reference: the Cycles render of the same frame (its alpha is the body's silhouette, independent of the
illumination). The quick example's frames 1 s apart around closest approach are rendered with a
0.1 deg per-frame random pointing error (a small spacecraft's pointing accuracy), so that a frame's
pose differs visibly from its neighbours': with the example's perfect pointing the camera tracks the
body centre and one frame's step (2.9 deg of aspect) changes the silhouette by less than the test's
tolerance (measured: IoU 0.984-0.991 for the right frame and for either neighbour alike).
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from conftest import EXAMPLES

pv = pytest.importorskip("pyvista")

from pipeline.batch import run_batch  # noqa: E402
from pipeline.cache import Cache  # noqa: E402
from pipeline.project import load_project  # noqa: E402
from pipeline.staleness import stage_states  # noqa: E402
from pipeline.stages import default_graph  # noqa: E402
from pipeline.stages.render import rendered_frame  # noqa: E402
from pipeline.stages.scene import frame_arrays, truth_mesh  # noqa: E402
from viewer import scene3d  # noqa: E402

IOU_MIN = 0.95


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """Three Cycles frames of quick.sispo at -1, 0, +1 s from closest approach (scene arrays, truth, masks)."""
    tmp = tmp_path_factory.mktemp("camera_view")
    path = tmp / "quick.sispo"
    shutil.copy(EXAMPLES / "quick.sispo", path)
    load_project(path).with_changes({"sampling.mode": "list", "sampling.frames": 3,
                                     "sampling.times": ["-1 s", "0 s", "1 s"],
                                     "pointing.random_sigma": "0.1 deg"}).save(path)
    outcome = run_batch(path, cache_dir=tmp / "cache", out_dir=tmp / "out", stages=["render"])
    assert outcome.status == "ok", outcome.runs[0].error
    project = load_project(path)
    states = stage_states(project, default_graph(), Cache(tmp / "cache"))
    inst = project.model.instrument
    masks = [rendered_frame(states["render"].entry.item(f"f{k:04d}"), inst)[1] > 0.5 for k in range(3)]
    return frame_arrays(states["scene"].entry), truth_mesh(states["scene"].entry), inst, masks


def _camera_view(arrays, truth, inst, k_pose, k_body, overlay=None):
    """Silhouette of the body (white, unlit) seen by frame ``k_pose``'s camera, the body at ``k_body``.

    With ``overlay`` (an image), the body is hidden and the camera sees the image plane textured with it.
    """
    plotter = pv.Plotter(off_screen=True, window_size=(inst.width, inst.height))
    try:
        plotter.set_background("black")
        if overlay is None:
            actor = plotter.add_mesh(scene3d.truth_mesh(*truth), color="white", lighting=False)
            actor.user_matrix = scene3d.body_matrix(arrays, k_body)
        else:
            distance = 0.5 * float(np.linalg.norm(arrays["rel_r_m"][k_pose]))
            plotter.add_mesh(scene3d.image_plane(arrays, k_pose, inst, distance),
                             texture=scene3d.frame_texture(overlay), lighting=False)
        scene3d.camera_view(plotter.camera, arrays, k_pose, inst, inst.width / inst.height)
        image = plotter.screenshot(return_img=True)
    finally:
        plotter.close()
    assert image.shape[:2] == (inst.height, inst.width)
    return scene3d.silhouette(image, (0, 0, 0), tolerance=127 if overlay is not None else 12)


def test_camera_view_silhouette_matches_the_rendered_frame(rendered):
    arrays, truth, inst, masks = rendered
    for k, mask in enumerate(masks):
        assert mask.sum() > 5000  # the body fills a good part of the frame (about 140 px across)
        assert scene3d.iou(_camera_view(arrays, truth, inst, k, k), mask) >= IOU_MIN, k


def test_off_by_one_frame_pose_fails_the_registration(rendered):
    """Self-test: the neighbour's pose (body at the right frame) falls below the threshold."""
    arrays, truth, inst, masks = rendered
    for k, j in ((0, 1), (1, 0), (1, 2), (2, 1)):
        assert scene3d.iou(_camera_view(arrays, truth, inst, j, k), masks[k]) < IOU_MIN, (k, j)


def test_overlay_plane_registers_with_the_frame(rendered):
    """The rendered frame as a texture on the frustum's cross-section lands on its own pixels."""
    arrays, truth, inst, masks = rendered
    for k in (0, 2):
        seen = _camera_view(arrays, truth, inst, k, k, overlay=masks[k].astype(float))
        assert scene3d.iou(seen, masks[k]) >= IOU_MIN, k
        for axis in (0, 1):  # no flip or half-frame shift: centroids within half a pixel
            assert abs(np.nonzero(seen)[axis].mean() - np.nonzero(masks[k])[axis].mean()) < 0.5, (k, axis)
