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


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels (no distortion: the simulated optics have none)."""

    width: int
    height: int
    f_px: float
    cx: float
    cy: float

    @classmethod
    def from_instrument(cls, inst) -> "Intrinsics":
        """From the project's instrument section (SI values)."""
        return cls(inst.width, inst.height, inst.focal_length / inst.pixel_pitch, inst.width / 2.0, inst.height / 2.0)

    @property
    def matrix(self) -> np.ndarray:
        """3x3 camera matrix K."""
        return np.array([[self.f_px, 0.0, self.cx], [0.0, self.f_px, self.cy], [0.0, 0.0, 1.0]])

    def colmap_params(self) -> str:
        """``fx,fy,cx,cy`` for a COLMAP PINHOLE camera."""
        return f"{self.f_px!r},{self.f_px!r},{self.cx!r},{self.cy!r}"


def received_frames(compress_entry, cache) -> dict[str, Path]:
    """Frame name -> received image file, in frame order; frames lost on the link are absent.

    With a downlink budget the received frames are the stage's ``downlink/fXXXX.png``; otherwise
    each compress item's ``decoded.png``.
    """
    folder = compress_entry.path / "downlink"
    if folder.is_dir():
        return {p.stem: p for p in sorted(folder.glob("f*.png"))}
    out = {}
    for name, key in sorted(compress_entry.meta.get("items", {}).items()):
        path = cache.get(key).file("decoded.png")
        if path.exists():
            out[name] = path
    return out


def stretch(image: np.ndarray, mode: str) -> np.ndarray:
    """8-bit frame for SIFT: a monotonic contrast stretch of the received values.

    ``stretch`` maps the 1st..99.5th percentile of the non-zero pixels to 0..255 (the body of a dark
    asteroid often spans a few tens of ADU, below SIFT's peak threshold); ``clahe`` applies OpenCV's
    contrast-limited adaptive histogram equalisation; ``none`` only rescales 16-bit data to 8 bits.
    An all-black frame stays black.
    """
    import cv2

    img = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    values = img[img > 0]
    if values.size == 0:
        return np.zeros(img.shape, np.uint8)
    if mode == "none":
        scale = 255.0 / (65535.0 if img.dtype == np.uint16 else 255.0)
        return np.clip(img * scale + 0.5, 0, 255).astype(np.uint8)
    lo, hi = np.percentile(values, [1.0, 99.5])
    hi = max(hi, lo + 1.0)
    out = np.clip((img.astype(np.float64) - lo) * (255.0 / (hi - lo)), 0, 255).astype(np.uint8)
    if mode == "clahe":
        out = cv2.createCLAHE(clipLimit=3.0, tileGridSize=(8, 8)).apply(out)
    return out


def prepare_images(frames: dict[str, Path], folder: Path, mode: str) -> dict[str, dict]:
    """Write the stretched 8-bit frames as ``folder/<name>.png``; returns per-frame facts.

    Facts per frame: ``lit_px`` (pixels above the dark level) and ``black`` (nothing received).
    """
    import cv2

    folder.mkdir(parents=True, exist_ok=True)
    facts = {}
    for name, path in frames.items():
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        out = stretch(image, mode)
        cv2.imwrite(str(folder / f"{name}.png"), out)
        lit = int(np.count_nonzero(out > 8))
        facts[name] = {"lit_px": lit, "black": lit == 0}
    return facts


def frame_index(name: str) -> int:
    """Frame number of an image name such as ``f0012`` or ``f0012.png``."""
    return int(Path(name).stem[1:])
