"""Frames as received on the ground, prepared for feature extraction, and the camera intrinsics.

Conventions: pixel coordinates as in COLMAP/OpenCV (x right, y down, the centre of the top-left pixel
at (0.5, 0.5)), so the principal point of the simulated camera is (W/2, H/2) and the focal length in
pixels is ``focal_length / pixel_pitch``. Camera axes: +z boresight, +x right, +y down (the scene
stage's convention), i.e. ``x_cam = R_cam_from_body @ (x_body - c_body)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..boxes import aligned_box

# The feature-extraction crop around a frame's non-black pixels: SIFT's own margin (its descriptors reach
# a few pixels past a keypoint), and an aligned corner so that the halved octaves sample the crop at the
# full frame's pixel phase (the cropped keypoints then equal the full frame's, tests/test_feature_crop.py).
CROP_MARGIN_PX = 16
CROP_MIN_PX = 32
CROP_ALIGN_PX = 32

@dataclass(frozen=True)
class Intrinsics:
    """Camera intrinsics in pixels: a pinhole, or COLMAP's OPENCV / FULL_OPENCV camera when the project's
    ``[optics]`` distort the frames (or ``reconstruction.intrinsics = 'estimate'``).

    ``distortion`` holds the COLMAP parameters after fx, fy, cx, cy (k1, k2, p1, p2[, k3, k4, k5, k6]):
    the known coefficients, or zeros for bundle adjustment to refine.
    """

    width: int
    height: int
    f_px: float
    cx: float
    cy: float
    model: str = "PINHOLE"
    distortion: tuple[float, ...] = ()

    @classmethod
    def from_instrument(cls, inst) -> "Intrinsics":
        """From the project's instrument section (SI values): a pinhole."""
        return cls(inst.width, inst.height, inst.focal_length / inst.pixel_pitch, inst.width / 2.0, inst.height / 2.0)

    @classmethod
    def from_project(cls, model) -> "Intrinsics":
        """The camera the reconstruction is given: the instrument's pinhole; with an ``[optics]`` distortion,
        COLMAP's OPENCV (FULL_OPENCV when k3 is set) with the known coefficients (``intrinsics = 'known'``);
        under ``'estimate'`` an OPENCV camera whose k1, k2, p1, p2 start at zero and are refined."""
        from ..render.optics import Lens

        base = cls.from_instrument(model.instrument)
        lens = Lens.from_model(model)
        if model.reconstruction.intrinsics == "estimate":
            return cls(base.width, base.height, base.f_px, base.cx, base.cy, "OPENCV", (0.0, 0.0, 0.0, 0.0))
        if lens.distorted:
            return cls(base.width, base.height, base.f_px, base.cx, base.cy, lens.colmap_model,
                       tuple(lens.colmap_params()[4:]))
        return base

    @property
    def pinhole(self) -> "Intrinsics":
        """The same camera without distortion (the frames once undistorted)."""
        return Intrinsics(self.width, self.height, self.f_px, self.cx, self.cy)

    @property
    def matrix(self) -> np.ndarray:
        """3x3 camera matrix K."""
        return np.array([[self.f_px, 0.0, self.cx], [0.0, self.f_px, self.cy], [0.0, 0.0, 1.0]])

    def colmap_params(self) -> str:
        """``fx,fy,cx,cy[,distortion]`` for the COLMAP camera :attr:`model`."""
        return ",".join(repr(float(v)) for v in (self.f_px, self.f_px, self.cx, self.cy, *self.distortion)) \
            if self.distortion else f"{self.f_px!r},{self.f_px!r},{self.cx!r},{self.cy!r}"


def body_mask(image: np.ndarray, grow_px: int = 4) -> np.ndarray:
    """Boolean mask of the body in a frame: its largest bright region, holes filled, grown by ``grow_px``.

    The sky's level and noise come from :func:`_clipped_level`; pixels 8 sigmas
    above that level are bright. Stars, hot pixels and sky noise form small separate regions and are
    left out; shadows inside the outline (craters) stay in. When that level is not dark (above 10 % of
    the brightest pixel) the body covers most of the frame and the whole frame is kept. An all-black
    frame gives an empty mask.
    """
    import cv2

    img = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    top = float(img.max())
    if top <= 0:
        return np.zeros(img.shape, bool)
    level, sigma = _clipped_level(img)
    if level > 0.1 * top:
        return np.ones(img.shape, bool)
    # at least half a grey level: a noiseless (or clipped) sky of zeros has no spread at all, and a
    # faint body may span only 1-4 ADU (measured: the 1280x1024 benchmark frames)
    bright = (img > level + max(8.0 * sigma, 0.5)).astype(np.uint8)
    bright = cv2.morphologyEx(bright, cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8))
    count, labels, stats, _ = cv2.connectedComponentsWithStats(bright, connectivity=8)
    if count < 2:
        return np.zeros(img.shape, bool)
    body = (labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))).astype(np.uint8)
    flood = np.pad(body, 1)  # a zero border: the sky is one region reachable from the corner
    cv2.floodFill(flood, np.zeros((flood.shape[0] + 2, flood.shape[1] + 2), np.uint8), (0, 0), 2)
    body = (flood != 2)[1:-1, 1:-1].astype(np.uint8)  # body plus the holes the flood did not reach
    if grow_px > 0:
        body = cv2.dilate(body, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * grow_px + 1, 2 * grow_px + 1)))
    return body.astype(bool)


def _clipped_level(img: np.ndarray) -> tuple[float, float]:
    """The sky's level and noise sigma: the median of the pixels after clipping 5 sigma above it, and
    the noise from neighbour differences (MAD / sqrt 2).

    Neighbour differences measure the noise even where the sky is clipped at zero (most pixels 0, so a
    MAD of the values themselves would be 0) and are not inflated by a body that covers part of the frame.
    """
    step = max(1, img.size // 200_000)
    vals = img.ravel()[::step].astype(np.float64)
    level = float(np.median(vals))
    # every step-th horizontal neighbour pair, without a float copy of the whole frame
    rows, cols = np.divmod(np.arange(0, img.shape[0] * (img.shape[1] - 1), step), img.shape[1] - 1)
    left, right = img[rows, cols].astype(np.float64), img[rows, cols + 1].astype(np.float64)
    diffs = right - left
    sigma = 1.4826 * float(np.median(np.abs(diffs))) / np.sqrt(2.0)
    if sigma == 0.0:  # most neighbours equal (a sky mostly clipped to 0): RMS of the sky's small steps
        at_sky = (np.minimum(left, right) <= level) & (np.abs(diffs) <= 2.0)
        sigma = float(np.sqrt(np.mean(diffs[at_sky] ** 2)) / np.sqrt(2.0)) if at_sky.any() else 0.0
    level = float(np.median(vals[vals <= level + max(5.0 * sigma, 0.5)]))
    return level, sigma


def stretch(image: np.ndarray, mode: str = "stretch", mask: np.ndarray | None = None) -> np.ndarray:
    """8-bit frame for SIFT: a monotonic contrast stretch of the received values.

    ``stretch`` maps the 1st..99.5th percentile of the non-zero pixels (of the pixels in ``mask`` when
    given) to 0..255 (the body of a dark asteroid often spans a few tens of ADU, below SIFT's peak
    threshold); ``clahe`` applies OpenCV's contrast-limited adaptive histogram equalisation; ``none``
    only rescales 16-bit data to 8 bits. Pixels outside ``mask`` become 0. An all-black frame stays black.
    """
    import cv2

    img = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    keep = img > 0 if mask is None else mask & (img > 0)
    values = img[keep]
    if values.size == 0:
        return np.zeros(img.shape, np.uint8)
    if mode == "none":
        scale = 255.0 / (65535.0 if img.dtype == np.uint16 else 255.0)
        out = np.clip(img * scale + 0.5, 0, 255).astype(np.uint8)
    else:
        lo, hi = np.percentile(values, [1.0, 99.5])
        hi = max(hi, lo + 1.0)
        out = np.clip((img.astype(np.float64) - lo) * (255.0 / (hi - lo)), 0, 255).astype(np.uint8)
        if mode == "clahe":
            out = cv2.createCLAHE(clipLimit=3.0, tileGridSize=(8, 8)).apply(out)
    if mask is not None:
        out[~mask] = 0
    return out


def prepare_frame(image: np.ndarray, mode: str, mask_body: bool) -> tuple[np.ndarray, int]:
    """The 8-bit frame given to SIFT and dense stereo, and its body-mask area [px] (0 without a mask)."""
    mask = body_mask(image) if mask_body else None
    return stretch(image, mode, mask), int(mask.sum()) if mask is not None else 0


def prepare_images(frames: dict[str, Path], folder: Path, mode: str, mask_body: bool = True,
                   crops: Path | None = None, exclude: dict[str, np.ndarray] | None = None) -> dict[str, dict]:
    """Write the stretched 8-bit frames as ``folder/<name>.png``; returns per-frame facts.

    With ``mask_body`` only the body (:func:`body_mask`) is kept: stars and sky noise would otherwise
    give thousands of keypoints on a distant body's frames (measured: 21 000 per Didymos frame at
    600 km, against 300-2500 on the body itself near closest approach) that cost matching time and
    can only mislead the two-view geometry. Facts per frame: ``lit_px`` (pixels above the dark level),
    ``mask_px`` and ``black`` (nothing received). ``exclude`` (frame name -> bool mask): pixels set to 0
    before anything else (a multiple system's secondaries, :mod:`pipeline.reconstruct.bodies`).

    With ``crops`` (a folder) each prepared frame is also written there cut to the box around its
    non-black pixels (:func:`pipeline.boxes.aligned_box`: margin :data:`CROP_MARGIN_PX`, at least
    :data:`CROP_MIN_PX` on a side, corner on multiples of :data:`CROP_ALIGN_PX`), and the facts carry the
    box as ``crop``: feature extraction
    on the crops costs what the body needs, not the whole sensor (SIFT's pyramid is built over every
    pixel; the Didymos example spent 4.2 s per 2464x2054 frame on it).
    """
    import cv2

    folder.mkdir(parents=True, exist_ok=True)
    if crops is not None:
        crops.mkdir(parents=True, exist_ok=True)
    facts = {}
    for name, path in frames.items():
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if exclude is not None and name in exclude:  # a multiple system: the secondaries set to black first
            image = image.copy()
            image[exclude[name]] = 0
        out, mask_px = prepare_frame(image, mode, mask_body)
        cv2.imwrite(str(folder / f"{name}.png"), out)
        lit = int(np.count_nonzero(out > 8))
        facts[name] = {"lit_px": lit, "mask_px": mask_px, "black": lit == 0}
        if crops is not None:
            x0, y0, x1, y1 = aligned_box(out > 0, CROP_MARGIN_PX, CROP_MIN_PX, CROP_ALIGN_PX)
            cv2.imwrite(str(crops / f"{name}.png"), out[y0:y1, x0:x1])
            facts[name]["crop"] = [x0, y0, x1, y1]
    return facts


def frame_index(name: str) -> int:
    """Frame number of an image name such as ``f0012`` or ``f0012.png``."""
    return int(Path(name).stem[1:])


def undistort_folder(images: Path, out: Path, camera_model: str, params) -> Path:
    """The frames of ``images`` resampled to the pinhole camera of the same focal length and principal
    point (for dense stereo, which models a pinhole), with the given COLMAP OPENCV/FULL_OPENCV parameters
    (known or estimated). Pixels that see past the distorted field stay 0 (masked sky)."""
    import cv2

    from ..render.optics import Lens, remap, undistortion_maps

    p = [float(v) for v in params]
    if camera_model not in ("OPENCV", "FULL_OPENCV") or (camera_model == "FULL_OPENCV" and any(p[9:12])):
        raise ValueError(f"undistort_folder: camera {camera_model} with {p}: only OPENCV and FULL_OPENCV "
                         "with k4 = k5 = k6 = 0 are undistorted here")
    out.mkdir(parents=True, exist_ok=True)
    maps = None
    for path in sorted(images.iterdir()):
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if image is None:
            continue
        if maps is None:
            h, w = image.shape[:2]
            # fx = fy for the simulated cameras (focal length never refined)
            lens = Lens(w, h, p[0], p[2], p[3], k1=p[4], k2=p[5], p1=p[6], p2=p[7],
                        k3=p[8] if camera_model == "FULL_OPENCV" else 0.0)
            maps = undistortion_maps(lens)
        planes = [image] if image.ndim == 2 else [image[..., c] for c in range(image.shape[2])]
        done = [np.clip(np.rint(remap(pl.astype(np.float64), maps)), 0, np.iinfo(image.dtype).max).astype(image.dtype)
                for pl in planes]
        cv2.imwrite(str(out / path.name), done[0] if image.ndim == 2 else np.dstack(done))
    return out
