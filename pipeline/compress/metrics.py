"""Image quality metrics of a decoded frame against the lossless original.

PSNR = 10 log10(peak^2 / MSE) with peak = 2^bits - 1; SSIM after Wang et al. (2004, IEEE TIP 13, 600):
Gaussian window sigma = 1.5, K1 = 0.01, K2 = 0.03, mean of the SSIM map.
"""

from __future__ import annotations

import math

import numpy as np


def psnr(reference: np.ndarray, test: np.ndarray, peak: float, mask: np.ndarray | None = None) -> float:
    """PSNR [dB] over all pixels or ``mask``; ``inf`` when identical."""
    diff = reference.astype(np.float64) - test.astype(np.float64)
    if mask is not None:
        diff = diff[mask]
    if diff.size == 0:
        return float("nan")
    mse = float(np.mean(diff * diff))
    return math.inf if mse == 0 else 10.0 * math.log10(peak * peak / mse)


def ssim(reference: np.ndarray, test: np.ndarray, peak: float) -> float:
    """Mean structural similarity (Gaussian window, sigma 1.5)."""
    import cv2

    x, y = reference.astype(np.float64), test.astype(np.float64)
    c1, c2 = (0.01 * peak) ** 2, (0.03 * peak) ** 2

    def blur(a):
        return cv2.GaussianBlur(a, (11, 11), 1.5, borderType=cv2.BORDER_REFLECT)

    mx, my = blur(x), blur(y)
    sxx, syy, sxy = blur(x * x) - mx * mx, blur(y * y) - my * my, blur(x * y) - mx * my
    s = ((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx * mx + my * my + c1) * (sxx + syy + c2))
    return float(s.mean())


def frame_metrics(reference: np.ndarray, decoded: np.ndarray, coded_bytes: int, bits: int,
                  body: np.ndarray | None, encode_s: float, decode_s: float, frame_pixels: int | None = None) -> dict:
    """All per-frame numbers of one codec setting (JSON-native).

    ``frame_pixels`` is the size of the whole frame when ``reference`` is a crop of it: ratio and bits
    per pixel are then relative to the whole frame, so cropping shows up as fewer bits per pixel.
    """
    peak = float(2**bits - 1)
    diff = np.abs(reference.astype(np.int64) - decoded.astype(np.int64))
    altered = int(np.count_nonzero(diff))
    pixels = frame_pixels or reference.size
    raw_bytes = pixels * ((bits + 7) // 8)
    finite = lambda v: None if v is None or not math.isfinite(v) else v  # noqa: E731  (JSON has no inf)
    return {
        "bytes": int(coded_bytes), "ratio": raw_bytes / max(coded_bytes, 1),
        "bpp": 8.0 * coded_bytes / pixels, "encode_s": encode_s, "decode_s": decode_s,
        "psnr_db": finite(psnr(reference, decoded, peak)),
        "psnr_body_db": finite(psnr(reference, decoded, peak, body)) if body is not None and body.any() else None,
        "ssim": ssim(reference, decoded, peak), "max_abs_error": int(diff.max()) if diff.size else 0,
        "altered_pixels": altered, "altered_percent": 100.0 * altered / reference.size,
    }
