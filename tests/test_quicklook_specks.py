"""Black specks in the quick-look preview (issue 21): isolated dark pixels inside the lit body and
background pixels inside its silhouette.

Causes found (diagnosed per pixel by writing mu0, the shadow lookup and mu into the render target):

* interior specks under a Sun near the normal: the shadow map is drawn from a coarser mesh, whose surface
  lies above the drawn one by up to its edge length; that gap was added to the normal offset scaled by
  sin(incidence), i.e. not at all where the Sun is overhead, so the drawn surface shadowed itself there;
* background-coloured holes: vertex clustering flips some triangles of the decimated levels, and back-face
  culling (checked on the full mesh only) removed them;
* limb specks: one shading sample per preview pixel of the interpolated normal of grazing facets (aliasing
  of sub-pixel relief); the preview now averages 2 x 2 sub-pixels, as Cycles' pixel filter averages.

Reference: the same frames of the full mesh at 4 x 4 sub-pixels (no level of detail), the closest the
renderer comes to a converged pixel average; its own count of what the detector flags (real sub-pixel
features at the limb) is the allowance. Self-test: the detector flags the images the old code rendered
(tests/fixtures/quicklook_specks_before.npz, frames 15 and 19 of quick.sispo's preview, made with the code
before this fix).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import convolve, median_filter

from conftest import EXAMPLES, FIXTURES

FRAMES = (15, 19)


def specks(radiance: np.ndarray, alpha: np.ndarray) -> tuple[int, int]:
    """(isolated dark pixels inside the lit body, background pixels inside the silhouette).

    A dark speck is a body pixel darker than 10 % of its 5 x 5 median with at least 7 of its 8 neighbours lit
    (above 30 % of that median), where the median is above 5 % of the peak: a single pixel, not a shadow or
    terminator, which are connected regions. A hole is a background pixel with at least 7 body neighbours.
    """
    body = alpha > 0.5
    med = median_filter(np.where(body, radiance, 0.0), size=5)
    ring = np.ones((3, 3))
    ring[1, 1] = 0
    lit = body & (radiance > 0.3 * med)
    lit_n = convolve(lit.astype(int), ring, mode="constant")
    body_n = convolve(body.astype(int), ring, mode="constant")
    dark = body & (radiance < 0.1 * med) & (lit_n >= 7) & (med > 0.05 * radiance.max())
    holes = ~body & (body_n >= 7)
    return int(dark.sum()), int(holes.sum())


@pytest.fixture(scope="module")
def quick_scene():
    from pipeline.project import load_project
    from pipeline.scene.compute import build_scene
    from pipeline.scene.shapes import build_truth

    project = load_project(EXAMPLES / "quick.sispo")
    arrays = build_scene(project.model, project.directory).arrays
    truth = build_truth(project.model.body, project.directory, float(arrays["gsd_m"].min()))
    return project.model, arrays, truth


def test_detector_flags_the_old_speckled_previews():
    old = np.load(FIXTURES / "quicklook_specks_before.npz")
    counts = [specks(old[f"radiance_f{k}"], old[f"alpha_f{k}"]) for k in FRAMES]
    assert sum(d for d, _ in counts) >= 20 and sum(h for _, h in counts) >= 3, counts


def test_preview_has_no_more_specks_than_a_converged_render(quick_scene):
    from pipeline.render.quicklook import QuickLookRenderer
    from viewer.quicklook_widget import _preview_options, preview_request

    model, arrays, truth = quick_scene
    preview = QuickLookRenderer(truth.vertices, truth.faces, **_preview_options())  # as the widget's service
    reference = QuickLookRenderer(truth.vertices, truth.faces)
    old = np.load(FIXTURES / "quicklook_specks_before.npz")
    shots = []
    for k in FRAMES:
        args, kwargs = preview_request(arrays, model, k, 1024)
        rad, alpha = preview.render(*args, **kwargs)
        ref = reference.render(*args, supersample=4)
        got, allowed, before = specks(rad, alpha), specks(*ref), specks(old[f"radiance_f{k}"], old[f"alpha_f{k}"])
        assert got[1] == 0, (k, got)  # no holes
        assert got[0] <= allowed[0] + 2, (k, got, allowed)  # no more than the converged render's limb features
        assert got[0] + got[1] < before[0] + before[1], (k, got, before)
        body = alpha > 0.5
        assert abs(body.sum() / (ref[1] > 0.5).sum() - 1) < 0.01  # the same silhouette
        shots.append(np.hstack([_grey(old[f"radiance_f{k}"]), _grey(rad), _grey(ref[0])]))
    preview.release()
    reference.release()
    _save_shot(np.vstack(shots), "quicklook_specks")


def _grey(radiance: np.ndarray) -> np.ndarray:
    """The preview's display (as the widget: gamma 2.2 of radiance over its peak), cropped to the body."""
    g = (255 * np.clip(radiance / (float(radiance.max()) or 1.0), 0, 1) ** (1 / 2.2)).astype(np.uint8)
    return np.kron(g[50:210, 70:250], np.ones((2, 2), np.uint8))  # 2x, nearest: single pixels stay visible


def _save_shot(image: np.ndarray, name: str) -> None:
    """Before (old preview) | after (preview) | reference (full mesh, 4 x 4 sub-pixels), frames 15 and 19."""
    import cv2

    from conftest import ROOT, artifacts_dir

    cv2.imwrite(str(artifacts_dir() / f"{name}.png"), image)
    cv2.imwrite(str(ROOT / "docs" / "screenshots" / f"{name}.png"), image)
