"""The body mask of the reconstruction's frame preparation: stars and sky noise out, the body in."""

import numpy as np
import pytest

from pipeline.reconstruct.frames import body_mask, prepare_frame


def _frame(shape=(256, 320), centre=(128, 160), radius=60.0, sky=2.0, noise=1.5, seed=0):
    """Noisy sky with stars and a textured disc that has a black crater inside its outline."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[: shape[0], : shape[1]]
    img = sky + noise * rng.standard_normal(shape)
    disc = (yy - centre[0]) ** 2 + (xx - centre[1]) ** 2 <= radius ** 2
    img[disc] = 120 + 20 * rng.standard_normal(disc.sum())
    crater = (yy - centre[0]) ** 2 + (xx - centre[1] - 20) ** 2 <= 10 ** 2
    img[crater] = sky  # a shadow: as dark as the sky, but inside the body
    stars = rng.integers(0, [shape[0], shape[1]], size=(40, 2))
    far = (stars[:, 0] - centre[0]) ** 2 + (stars[:, 1] - centre[1]) ** 2 > (radius + 15) ** 2
    for y, x in stars[far]:
        img[y, x] = 250
    return np.clip(img, 0, 255).astype(np.uint8), disc, crater, stars[far]


def test_mask_keeps_the_body_and_its_shadows_and_drops_stars():
    img, disc, crater, stars = _frame()
    mask = body_mask(img, grow_px=0)
    assert mask[disc].mean() > 0.999 and mask[crater].all()  # holes (shadows) inside the outline stay
    assert not mask[stars[:, 0], stars[:, 1]].any()
    assert mask.sum() < 1.01 * disc.sum()
    grown = body_mask(img, grow_px=4)
    assert grown.sum() > mask.sum() and grown[disc].all()


def test_mask_fails_on_a_wrong_frame():  # self-test: a frame without a body gives no body
    img, *_ = _frame(radius=0.0)
    assert body_mask(img).sum() <= 100  # at most one star's grown blob, never the sky
    assert not body_mask(np.zeros((64, 64), np.uint8)).any()


def test_body_filling_the_frame_is_kept_whole():
    img, disc, _, _ = _frame(radius=400.0)
    assert body_mask(img, grow_px=0)[disc].mean() > 0.99


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_distant_body_frame_has_no_sky_keypoints(dtype):
    """A body a few pixels across: unmasked, the stretch lifts the sky noise into thousands of keypoints."""
    import cv2

    img, disc, _, _ = _frame(radius=8.0, noise=3.0, sky=6.0)
    img = img.astype(dtype) * (257 if dtype == np.uint16 else 1)
    out, area = prepare_frame(img, "stretch", True)
    bare, _ = prepare_frame(img, "stretch", False)
    assert out.dtype == np.uint8 and disc.sum() <= area <= 3 * disc.sum()
    sift = cv2.SIFT_create()
    masked = sift.detect(out, None)
    assert all(np.hypot(k.pt[0] - 160, k.pt[1] - 128) < 8 + 8 for k in masked)  # on the body or its limb
    assert len(sift.detect(bare, None)) > 10 * max(1, len(masked))


def test_faint_body_on_a_zero_sky_and_a_sky_clipped_at_zero():
    """Regressions measured on real frames: a 1-4 ADU body on an all-zero sky (1280x1024 benchmark),
    and a sky whose noise is clipped at 0 so that most pixels are 0 (Didymos example)."""
    yy, xx = np.mgrid[:200, :240]
    disc = (yy - 100) ** 2 + (xx - 120) ** 2 <= 50 ** 2
    rng = np.random.default_rng(2)
    faint = np.zeros((200, 240), np.uint8)
    faint[disc] = np.round(1 + 3 * np.clip((xx[disc] - 70) / 100, 0, 1))  # shading from 1 to 4 ADU
    assert body_mask(faint, grow_px=0)[disc].mean() > 0.99
    clipped = np.clip(np.round(rng.normal(-0.5, 1.5, (200, 240))), 0, 255)
    clipped[disc] = 150
    mask = body_mask(clipped.astype(np.uint8), grow_px=0)
    assert mask[disc].all() and mask.sum() < 1.02 * disc.sum()
