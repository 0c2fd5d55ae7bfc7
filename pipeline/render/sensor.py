"""Sensor model: radiance -> expected electrons -> noisy electrons -> ADU (numpy/OpenCV, no GUI).

Chain per frame (all seeded by ``numpy.random.default_rng((sensor.seed, frame))``):

1. body signal: ``e = L * pi * pixel_reference_flux(d_sun) * QE * t`` with ``L`` the rendered radiance
   per unit solar irradiance (an albedo-1 Lambertian plate facing the Sun has L = 1/pi);
2. optics: the body image is convolved with the pixel-integrated Gaussian PSF (sigma from
   :func:`pipeline.render.photometry.psf_sigma_px`); stars (and sub-pixel bodies) are deposited directly
   as pixel-integrated PSFs at their sub-pixel positions, stars hidden where the body covers them;
3. smear: a line kernel of length ``jitter_rate * t * f_px`` pixels along the jitter direction;
4. dark current ``* t``, shot noise Poisson(mean) (normal approximation above 1e7 e-), read noise;
5. full-well clipping, gain (``auto``: full well maps to full scale), bias, ADC to ``bit_depth`` bits.

No per-frame normalisation: science frames keep their physical scale.
"""

from __future__ import annotations

import math

import numpy as np

POISSON_NORMAL_ABOVE = 1e7


def pixel_integrated_gaussian_1d(offsets_px: np.ndarray, centre: float, sigma: float) -> np.ndarray:
    """Share of a 1-D Gaussian falling in pixels [i, i+1) for integer ``offsets_px`` i."""
    from scipy.special import erf

    s = math.sqrt(2.0) * max(sigma, 1e-9)
    return 0.5 * (erf((offsets_px + 1.0 - centre) / s) - erf((offsets_px - centre) / s))


def psf_kernel(sigma_px: float) -> np.ndarray:
    """Odd-sized, unit-sum kernel of a pixel-integrated Gaussian centred on the middle pixel."""
    half = max(1, int(math.ceil(4.0 * sigma_px)))
    x = np.arange(-half, half + 1, dtype=np.float64)
    k1 = pixel_integrated_gaussian_1d(x, 0.5, sigma_px)  # pixel 0 covers [0, 1): centre 0.5
    kernel = np.outer(k1, k1)
    return kernel / kernel.sum()


def convolve(image: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """Flux-conserving 2-D convolution (zero outside the frame); even kernels are centred on the lower-right
    of their middle pair of pixels, odd kernels on their middle pixel."""
    import cv2

    kh, kw = kernel.shape
    anchor = (kw // 2, kh // 2)
    return cv2.filter2D(image.astype(np.float64), cv2.CV_64F, np.flip(kernel), anchor=anchor,
                        borderType=cv2.BORDER_CONSTANT)


def convolve_window(image: np.ndarray, kernel: np.ndarray, window) -> np.ndarray:
    """:func:`convolve` of an image that is zero outside ``window`` (x0, y0, x1, y1), computed on the
    window grown by the kernel only (the render window of a small body is a few % of the frame).

    Same values as convolving the whole frame: outside the grown window the result is zero, and inside
    every output pixel sums the same kernel-weighted inputs.
    """
    if window is None:
        return convolve(image, kernel)
    kh, kw = kernel.shape
    h, w = image.shape
    x0, y0 = max(0, int(window[0]) - kw), max(0, int(window[1]) - kh)
    x1, y1 = min(w, int(math.ceil(window[2])) + kw), min(h, int(math.ceil(window[3])) + kh)
    out = np.zeros((h, w), np.float64)
    if x1 > x0 and y1 > y0:
        out[y0:y1, x0:x1] = convolve(image[y0:y1, x0:x1], kernel)
    return out


def deposit_points(image: np.ndarray, u: np.ndarray, v: np.ndarray, electrons: np.ndarray, sigma: float) -> None:
    """Add point sources (pixel-integrated Gaussians) at sub-pixel positions ``u, v`` [px] in place."""
    h, w = image.shape
    half = max(1, int(math.ceil(4.0 * sigma)))
    for x, y, e in zip(u, v, electrons):
        ix, iy = int(math.floor(x)), int(math.floor(y))
        xs = np.arange(ix - half, ix + half + 1)
        ys = np.arange(iy - half, iy + half + 1)
        wx = pixel_integrated_gaussian_1d(xs.astype(np.float64), x, sigma)
        wy = pixel_integrated_gaussian_1d(ys.astype(np.float64), y, sigma)
        okx, oky = (xs >= 0) & (xs < w), (ys >= 0) & (ys < h)
        if okx.any() and oky.any():
            image[np.ix_(ys[oky], xs[okx])] += e * np.outer(wy[oky], wx[okx])


def deposit_bilinear(image: np.ndarray, u: np.ndarray, v: np.ndarray, electrons: np.ndarray) -> None:
    """Add point sources split bilinearly over the four pixels around (u, v) (before a user PSF kernel)."""
    h, w = image.shape
    x, y = np.asarray(u) - 0.5, np.asarray(v) - 0.5  # pixel centres at i + 0.5
    ix, iy = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - ix, y - iy
    for dx, dy, wgt in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)), (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
        px, py = ix + dx, iy + dy
        ok = (px >= 0) & (px < w) & (py >= 0) & (py < h)
        np.add.at(image, (py[ok], px[ok]), (electrons * wgt)[ok])


def load_kernel(path) -> np.ndarray:
    """A user PSF kernel from a text file (``numpy.loadtxt``), normalised to unit sum."""
    kernel = np.atleast_2d(np.loadtxt(path, dtype=np.float64))
    if kernel.ndim != 2 or not np.all(np.isfinite(kernel)) or kernel.sum() <= 0 or (kernel < 0).any():
        raise ValueError(f"{path}: a PSF kernel must be a 2-D table of non-negative numbers")
    return kernel / kernel.sum()


def smear_kernel(rate_cam: np.ndarray, exposure_s: float, focal_px: float) -> np.ndarray | None:
    """Line kernel for the image motion during the exposure; None when below 0.1 px.

    A rotation rate (wx, wy) of the camera moves the image by (-wy, +wx) * f (small angles).
    """
    dx, dy = -rate_cam[1] * exposure_s * focal_px, rate_cam[0] * exposure_s * focal_px
    length = math.hypot(dx, dy)
    if length < 0.1:
        return None
    half = int(math.ceil(length / 2)) + 1
    size = 2 * half + 1
    kernel = np.zeros((size, size))
    steps = max(8, int(8 * length))
    for s in np.linspace(-0.5, 0.5, steps):
        x, y = half + 0.5 + s * dx, half + 0.5 + s * dy
        ix, iy = int(math.floor(x)), int(math.floor(y))
        fx, fy = x - ix - 0.5, y - iy - 0.5  # bilinear split of each sample over neighbouring pixels
        for ddx, wxx in ((0, 1 - abs(fx)), (1 if fx > 0 else -1, abs(fx))):
            for ddy, wyy in ((0, 1 - abs(fy)), (1 if fy > 0 else -1, abs(fy))):
                if 0 <= ix + ddx < size and 0 <= iy + ddy < size:
                    kernel[iy + ddy, ix + ddx] += wxx * wyy
    return kernel / kernel.sum()


def shot_noise(mean_e: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Poisson samples of ``mean_e`` (normal approximation for very large means)."""
    mean = np.maximum(mean_e, 0.0)
    big = mean > POISSON_NORMAL_ABOVE
    out = rng.poisson(np.where(big, 0.0, mean)).astype(np.float64)
    if big.any():
        out[big] = rng.normal(mean[big], np.sqrt(mean[big]))
    return out


def gain_e_per_adu(sensor, bit_depth: int) -> float:
    """Gain [e-/ADU]; ``auto`` maps the full well to full scale."""
    if sensor.gain == "auto":
        return sensor.full_well / (2**bit_depth - 1)
    return float(sensor.gain)


def digitise(electrons: np.ndarray, sensor, bit_depth: int) -> np.ndarray:
    """Full-well clip, gain, bias and ADC: unsigned integers (uint8 for <= 8 bits, else uint16), never wrapping."""
    e = np.clip(electrons, 0.0, sensor.full_well)
    adu = np.floor(e / gain_e_per_adu(sensor, bit_depth) + sensor.bias + 0.5)
    adu = np.clip(adu, 0, 2**bit_depth - 1)
    return adu.astype(np.uint8 if bit_depth <= 8 else np.uint16)


def noisy_electrons(mean_e: np.ndarray, sensor, exposure_s: float, rng: np.random.Generator) -> np.ndarray:
    """Add dark current, shot noise and read noise to an expected-electron image."""
    noisy = shot_noise(mean_e + sensor.dark_current * exposure_s, rng)
    if sensor.read_noise > 0:
        noisy += rng.normal(0.0, sensor.read_noise, noisy.shape)
    return noisy


def bayer_factors(shape: tuple[int, int], sensor, instrument, sun_distance_m: float) -> np.ndarray:
    """Per-pixel signal factor of an RGGB mosaic relative to the monochrome V-band chain.

    A spectrally neutral surface reflects sunlight: the photon flux behind filter c scales as the Sun's
    flux in band c (B, V, R) times the filter's QE, over the V flux times the monochrome QE.
    """
    from .photometry import solar_photon_flux

    base = solar_photon_flux(sun_distance_m, "V") * instrument.quantum_efficiency
    r, g, b = (solar_photon_flux(sun_distance_m, band) * qe / base
               for band, qe in zip(("R", "V", "B"), sensor.qe_rgb))
    factors = np.empty(shape)
    factors[0::2, 0::2], factors[0::2, 1::2], factors[1::2, 0::2], factors[1::2, 1::2] = r, g, g, b
    return factors
