"""Camera optics applied to the rendered radiance (numpy/OpenCV, no GUI): the ``[optics]`` section.

The render stage draws an exact pinhole frame; this module turns it into what a real camera records,
as pure functions on float64 arrays called by the compose stage (order: vignetting and distortion
resampling on the radiance, veiling glare added on the distorted frame, the field-dependent PSF on the
expected electrons once stars are in). The truth (poses, mesh, pinhole frame) stays exact.

Models (each off unless the project asks for it):

* **Distortion** -- Brown--Conrady, the model of COLMAP's ``OPENCV`` camera (k1, k2, p1, p2) and, with k3,
  of ``FULL_OPENCV`` (k4..k6 = 0); COLMAP ``src/colmap/sensor/models.h``, ``OpenCVCameraModel::Distortion``
  and OpenCV's ``calib3d`` documentation. With normalised pinhole coordinates ``x = (u - cx) / f``,
  ``r^2 = x^2 + y^2``::

      x_d = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2)
      y_d = y (1 + k1 r^2 + k2 r^4 + k3 r^6) + p1 (r^2 + 2 y^2) + 2 p2 x y

  ``tests/test_optics.py`` checks these equations against ``pycolmap.Camera.img_from_cam`` itself.
  Applied by resampling: each output (distorted) pixel centre is undistorted (Newton iterations to
  1e-12) and the pinhole radiance is sampled there (Lanczos-4, its ringing clipped at 0: radiance is never
  negative; measured on Gaussian spots of sigma 0.8-1.3 px, the distort + undistort round trip moves
  centroids by <= 0.04 px with it, by up to 0.11 px with bilinear sampling). Radiance is conserved along a
  ray, but the entrance pupil collects the same flux from an object whatever the lens does with it, so each
  sample is multiplied by the local area ratio (the object-space solid angle of the distorted pixel over
  the pinhole pixel's: the Jacobian determinant of the undistortion). A barrel-compressed body is then
  brighter per pixel and keeps its total flux, as stars do (deposited with their flux at the distorted
  positions). Measured vignetting profiles that already include this are not what the cos^4 law assumes:
  a measured profile is applied as it is, on top. Samples that fall outside the rendered
  pinhole field are sky when the body's render window does not touch the frame edge (then exact); when
  it does, they are unknown: they are set to zero and *counted* in the item result
  (``optics_unrendered_px``, shown in the report), never silently.
* **Vignetting** -- the cos^4 law of relative illumination (e.g. Smith, *Modern Optical Engineering*,
  4th ed., section 9.5), or a measured profile (relative illumination against field angle, linear
  interpolation), as a function of the object-space field angle ``theta = atan(|x|)``.
* **Field PSF** -- a Gaussian defocus/field blur whose width grows from ``psf_centre_sigma`` on axis to
  ``psf_edge_sigma`` at the frame corner as ``(r / r_corner)^psf_exponent``. Computed as a per-pixel
  mixture of a few Gaussian blurs with weights linear in *variance*: a mixture of centred Gaussians has
  the weighted variance, so the second moment of the PSF is exactly ``sigma(r)^2`` at every pixel.
  It adds (in quadrature) to the sensor's diffraction PSF.
* **Veiling glare** -- stray sunlight scattered by the optics with the Sun outside the field, as a point
  source transmittance PST(theta) = E_focal / E_sun (Fest, *Stray Light Analysis and Control*, SPIE
  Press 2013, ch. 2) with the Harvey power law of scatter from the optics (PST ~ theta^-s, s ~ 2-3 for
  polished optics; Harvey 1976 / Fest ch. 5): ``PST = glare_pst * (glare_reference_angle / theta)^s`` for
  ``theta <= glare_exclusion_angle``, zero beyond (the Sun behind the baffle). The veil is spread over the
  frame with a linear ramp towards the Sun's side (``glare_gradient``). In the render's units (radiance
  per unit solar irradiance) a focal-plane irradiance ``PST * E_sun`` is ``L = PST * f^2 / A`` with
  ``A`` the aperture area (the pixel rate of a radiance L is ``L E_sun A a_pix / f^2``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

OPTICS_VERSION = 2  # in the compose key when [optics] is on; bump when these models' output changes (2: flux kept)
PSF_LEVELS = 6  # Gaussian blurs mixed for the field PSF (weights linear in variance: exact second moment)
MIN_SIGMA_PX = 0.05  # below this a blur is the identity


@dataclass(frozen=True)
class Lens:
    """Pinhole intrinsics [px] and Brown--Conrady coefficients (normalised coordinates)."""

    width: int
    height: int
    f_px: float
    cx: float
    cy: float
    k1: float = 0.0
    k2: float = 0.0
    k3: float = 0.0
    p1: float = 0.0
    p2: float = 0.0

    @classmethod
    def from_model(cls, model) -> "Lens":
        """The lens of a project model (the instrument's pinhole plus ``[optics]`` distortion when enabled)."""
        inst, opt = model.instrument, model.optics
        coeffs = dict(k1=opt.k1, k2=opt.k2, k3=opt.k3, p1=opt.p1, p2=opt.p2) if opt.enabled else {}
        return cls(inst.width, inst.height, inst.focal_length / inst.pixel_pitch, inst.width / 2.0,
                   inst.height / 2.0, **coeffs)

    @property
    def distorted(self) -> bool:
        """Whether any distortion coefficient is non-zero."""
        return any((self.k1, self.k2, self.k3, self.p1, self.p2))

    @property
    def colmap_model(self) -> str:
        """COLMAP camera model holding these coefficients: FULL_OPENCV when k3 is used, else OPENCV."""
        return "FULL_OPENCV" if self.k3 else "OPENCV"

    def colmap_params(self) -> list[float]:
        """Parameters of :attr:`colmap_model` in COLMAP's order (fx, fy, cx, cy, k1, k2, p1, p2[, k3..k6])."""
        base = [self.f_px, self.f_px, self.cx, self.cy, self.k1, self.k2, self.p1, self.p2]
        return base + [self.k3, 0.0, 0.0, 0.0] if self.colmap_model == "FULL_OPENCV" else base

    def opencv_coefficients(self) -> np.ndarray:
        """OpenCV's ``distCoeffs`` (k1, k2, p1, p2, k3)."""
        return np.array([self.k1, self.k2, self.p1, self.p2, self.k3])


def distort(x: np.ndarray, y: np.ndarray, lens: Lens) -> tuple[np.ndarray, np.ndarray]:
    """Brown--Conrady: normalised pinhole coordinates -> distorted normalised coordinates."""
    r2 = x * x + y * y
    radial = 1.0 + r2 * (lens.k1 + r2 * (lens.k2 + r2 * lens.k3))
    xd = x * radial + 2.0 * lens.p1 * x * y + lens.p2 * (r2 + 2.0 * x * x)
    yd = y * radial + lens.p1 * (r2 + 2.0 * y * y) + 2.0 * lens.p2 * x * y
    return xd, yd


def undistort(xd: np.ndarray, yd: np.ndarray, lens: Lens, iterations: int = 30,
              tolerance: float = 1e-12) -> tuple[np.ndarray, np.ndarray]:
    """Invert :func:`distort` by Newton iterations (analytic 2x2 Jacobian).

    Raises ValueError where it does not converge to ``tolerance`` (a distortion that folds the field).
    """
    xd, yd = np.asarray(xd, np.float64), np.asarray(yd, np.float64)
    x, y = xd.copy(), yd.copy()
    k1, k2, k3, p1, p2 = lens.k1, lens.k2, lens.k3, lens.p1, lens.p2
    for _ in range(iterations):
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dradial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)  # d radial / d r^2
        fx = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) - xd
        fy = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y - yd
        a = radial + 2 * x * x * dradial + 2 * p1 * y + 6 * p2 * x
        b = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y
        c = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y
        d = radial + 2 * y * y * dradial + 6 * p1 * y + 2 * p2 * x
        det = a * d - b * c
        det = np.where(np.abs(det) < 1e-300, 1e-300, det)
        x, y = x - (d * fx - b * fy) / det, y - (a * fy - c * fx) / det
        if max(float(np.max(np.abs(fx), initial=0)), float(np.max(np.abs(fy), initial=0))) < tolerance:
            break
    ex, ey = distort(x, y, lens)
    worst = float(np.max(np.hypot(ex - xd, ey - yd), initial=0.0))
    if not worst < 1e-9:
        raise ValueError(f"optics: the distortion (k1={lens.k1:g}, k2={lens.k2:g}, k3={lens.k3:g}, p1={lens.p1:g}, "
                         f"p2={lens.p2:g}) cannot be inverted over the frame (it folds the field); expected "
                         "coefficients of a real lens")
    return x, y


def check_monotonic(lens: Lens, samples: int = 512) -> None:
    """Refuse coefficients whose radial mapping folds (d r_d / d r <= 0) inside the frame's corner radius."""
    corner = math.hypot(max(lens.cx, lens.width - lens.cx), max(lens.cy, lens.height - lens.cy)) / lens.f_px
    r = np.linspace(0.0, 1.25 * corner, samples)  # the distorted corner may see past the pinhole corner
    rd = r * (1.0 + lens.k1 * r**2 + lens.k2 * r**4 + lens.k3 * r**6)
    if np.any(np.diff(rd) <= 0):
        raise ValueError(f"optics: k1={lens.k1:g}, k2={lens.k2:g}, k3={lens.k3:g} fold the field inside the frame "
                         f"(the distorted radius stops growing before 1.25 x the corner radius {corner:.3g}); "
                         "expected the coefficients of a real lens")


def pixel_grid(lens: Lens) -> tuple[np.ndarray, np.ndarray]:
    """Normalised coordinates of every pixel centre (pixel i covers [i, i+1): centre i + 0.5)."""
    u = (np.arange(lens.width, dtype=np.float64) + 0.5 - lens.cx) / lens.f_px
    v = (np.arange(lens.height, dtype=np.float64) + 0.5 - lens.cy) / lens.f_px
    return np.meshgrid(u, v)


def distortion_maps(lens: Lens) -> tuple[np.ndarray, np.ndarray]:
    """``cv2.remap`` maps (pinhole source pixel index, float32) for every distorted output pixel."""
    xd, yd = pixel_grid(lens)
    x, y = undistort(xd, yd, lens)
    return ((x * lens.f_px + lens.cx - 0.5).astype(np.float32), (y * lens.f_px + lens.cy - 0.5).astype(np.float32))


def jacobian_det(x: np.ndarray, y: np.ndarray, lens: Lens) -> np.ndarray:
    """det d(x_d, y_d) / d(x, y) of :func:`distort` at normalised pinhole coordinates (analytic)."""
    k1, k2, k3, p1, p2 = lens.k1, lens.k2, lens.k3, lens.p1, lens.p2
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    dradial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
    a = radial + 2 * x * x * dradial + 2 * p1 * y + 6 * p2 * x
    b = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y
    d = radial + 2 * y * y * dradial + 6 * p1 * y + 2 * p2 * x
    return a * d - b * b


def area_ratio(lens: Lens) -> np.ndarray:
    """Per distorted output pixel: the pinhole area it covers over its own area (1 / the forward Jacobian
    determinant at its undistorted position): the factor that keeps the flux of a resampled image."""
    xd, yd = pixel_grid(lens)
    x, y = undistort(xd, yd, lens)
    return 1.0 / jacobian_det(x, y, lens)


def undistortion_maps(lens: Lens) -> tuple[np.ndarray, np.ndarray]:
    """``cv2.remap`` maps (distorted source pixel index) for every pinhole output pixel (the inverse warp)."""
    x, y = pixel_grid(lens)
    xd, yd = distort(x, y, lens)
    return ((xd * lens.f_px + lens.cx - 0.5).astype(np.float32), (yd * lens.f_px + lens.cy - 0.5).astype(np.float32))


def remap(image: np.ndarray, maps: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Lanczos-4 resampling of ``image`` at ``maps``, clipped at 0; zero outside (see :func:`outside`)."""
    import cv2

    out = cv2.remap(np.ascontiguousarray(image, dtype=np.float64), maps[0], maps[1], cv2.INTER_LANCZOS4,
                    borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
    return np.maximum(out, 0.0, out=out)


def outside(maps: tuple[np.ndarray, np.ndarray], width: int, height: int) -> np.ndarray:
    """Output pixels whose source lies outside the rendered field (beyond its outermost pixel centres)."""
    mx, my = maps
    return (mx < -0.5) | (mx > width - 0.5) | (my < -0.5) | (my > height - 0.5)


def distort_points(u: np.ndarray, v: np.ndarray, lens: Lens) -> tuple[np.ndarray, np.ndarray]:
    """Pinhole pixel positions (stars, sub-pixel bodies) -> distorted pixel positions, exactly."""
    xd, yd = distort((np.asarray(u, np.float64) - lens.cx) / lens.f_px, (np.asarray(v, np.float64) - lens.cy) / lens.f_px,
                     lens)
    return xd * lens.f_px + lens.cx, yd * lens.f_px + lens.cy


def field_angle(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Object-space field angle [rad] of normalised pinhole coordinates."""
    return np.arctan(np.hypot(x, y))


def vignetting(theta: np.ndarray, mode: str, profile=()) -> np.ndarray:
    """Relative illumination at field angles ``theta`` [rad]: 1 for 'none', cos^4 for 'cos4', or the
    linearly interpolated ``profile`` [(angle rad, relative illumination), ...] (held beyond its ends)."""
    theta = np.asarray(theta, np.float64)
    if mode == "none":
        return np.ones_like(theta)
    if mode == "cos4":
        return np.cos(theta) ** 4
    if mode == "profile":
        table = np.asarray(profile, np.float64)
        return np.interp(theta, table[:, 0], table[:, 1])
    raise ValueError(f"optics.vignetting = {mode!r}: expected 'none', 'cos4' or 'profile'")


def sigma_field(r_over_corner: np.ndarray, centre: float, edge: float, exponent: float) -> np.ndarray:
    """Field PSF width [px] at relative radius r / r_corner: centre + (edge - centre) (r / r_corner)^n."""
    return centre + (edge - centre) * np.clip(r_over_corner, 0.0, None) ** exponent


def gaussian_blur(image: np.ndarray, sigma: float) -> np.ndarray:
    """Unit-sum sampled Gaussian (half width 4 sigma), zero outside the frame; identity below MIN_SIGMA_PX."""
    import cv2

    if sigma < MIN_SIGMA_PX:
        return image.astype(np.float64, copy=True)
    half = max(1, int(math.ceil(4.0 * sigma)))
    x = np.arange(-half, half + 1, dtype=np.float64)
    k = np.exp(-0.5 * (x / sigma) ** 2)
    k /= k.sum()
    return cv2.sepFilter2D(image.astype(np.float64), cv2.CV_64F, k, k, borderType=cv2.BORDER_CONSTANT)


def field_psf(image: np.ndarray, sigma_px: np.ndarray) -> np.ndarray:
    """Spatially varying Gaussian blur: per pixel a mixture of the two bracketing blur levels with weights
    linear in variance (so the local PSF's second moment is ``sigma_px^2``)."""
    top = float(np.max(sigma_px))
    if top < MIN_SIGMA_PX:
        return image.astype(np.float64, copy=True)
    lo = float(np.min(sigma_px))
    lo = 0.0 if lo < MIN_SIGMA_PX else lo  # level 0 is then the identity, of variance 0 exactly
    levels = np.unique(np.concatenate([[lo], np.linspace(lo, top, PSF_LEVELS)]))
    var = levels**2
    s2 = np.clip(sigma_px**2, var[0], var[-1])
    idx = np.clip(np.searchsorted(var, s2, side="right") - 1, 0, len(levels) - 2) if len(levels) > 1 else None
    if idx is None:
        return gaussian_blur(image, lo)
    out = np.zeros(image.shape, np.float64)
    blurred_prev = None
    for i in range(len(levels) - 1):
        sel = idx == i
        if not sel.any():
            blurred_prev = None
            continue
        a = blurred_prev if blurred_prev is not None else gaussian_blur(image, levels[i])
        b = gaussian_blur(image, levels[i + 1])
        w = (s2 - var[i]) / (var[i + 1] - var[i])  # weight of the wider level
        out[sel] = ((1.0 - w) * a + w * b)[sel]
        blurred_prev = b
    return out


def glare_pst(theta_sun: float, cfg) -> float:
    """Point source transmittance of the Sun at off-axis angle ``theta_sun`` [rad] (0 beyond the exclusion
    angle); the angle is held at the reference angle's 1/10 at least (a Sun almost in the field)."""
    if not cfg.glare or theta_sun > cfg.glare_exclusion_angle:
        return 0.0
    theta = max(theta_sun, 0.1 * cfg.glare_reference_angle)
    return cfg.glare_pst * (cfg.glare_reference_angle / theta) ** cfg.glare_slope


def glare_radiance(lens: Lens, sun_cam: np.ndarray, cfg, aperture_m: float, focal_m: float) -> tuple[np.ndarray, dict]:
    """The veiling-glare frame in the render's units (radiance per unit solar irradiance, sr^-1).

    ``sun_cam``: unit vector to the Sun in the camera frame (+z boresight, +x right, +y down).
    """
    s = np.asarray(sun_cam, np.float64)
    s = s / np.linalg.norm(s)
    theta = float(math.acos(max(-1.0, min(1.0, s[2]))))
    pst = glare_pst(theta, cfg)
    facts = {"sun_off_axis_deg": math.degrees(theta), "glare_pst": pst}
    if pst <= 0:
        return np.zeros((lens.height, lens.width)), facts
    level = pst * focal_m**2 / (math.pi * (0.5 * aperture_m) ** 2)
    xs, ys = pixel_grid(lens)
    side = np.hypot(s[0], s[1])
    ramp = np.zeros_like(xs)
    if side > 0 and cfg.glare_gradient > 0:  # +1 at the frame edge nearest the Sun, -1 at the far edge
        proj = (xs * s[0] + ys * s[1]) / side
        ramp = proj / max(float(np.max(np.abs(proj))), 1e-300)
    facts["glare_radiance"] = level
    return level * (1.0 + cfg.glare_gradient * ramp), facts


def apply_to_radiance(radiance: np.ndarray, lens: Lens, cfg, touches_edge: bool) -> tuple[np.ndarray, dict]:
    """Vignetting (object-space field angle) and distortion resampling of a pinhole radiance frame.

    ``touches_edge``: whether the body reaches the rendered frame's border (then the distorted frame's
    samples beyond the pinhole field are unknown and counted in ``unrendered_px``).
    """
    facts: dict = {}
    out = np.asarray(radiance, np.float64)
    if cfg.vignetting != "none":
        x, y = pixel_grid(lens)
        out = out * vignetting(field_angle(x, y), cfg.vignetting, cfg.vignetting_profile)
    if lens.distorted:
        maps = distortion_maps(lens)
        beyond = outside(maps, lens.width, lens.height)
        out = remap(out, maps)
        facts["unrendered_px"] = int(beyond.sum()) if touches_edge else 0
        facts["beyond_pinhole_px"] = int(beyond.sum())
    return out, facts


def star_factors(u: np.ndarray, v: np.ndarray, lens: Lens, cfg) -> np.ndarray:
    """Vignetting of point sources at pinhole positions ``u, v``."""
    x, y = (np.asarray(u, np.float64) - lens.cx) / lens.f_px, (np.asarray(v, np.float64) - lens.cy) / lens.f_px
    return vignetting(field_angle(x, y), cfg.vignetting, cfg.vignetting_profile)


def field_sigma_map(lens: Lens, cfg) -> np.ndarray:
    """Per-pixel field PSF width [px] of the distorted frame (radius measured on the detector)."""
    xs, ys = pixel_grid(lens)
    r = np.hypot(xs, ys) * lens.f_px
    corner = math.hypot(max(lens.cx, lens.width - lens.cx), max(lens.cy, lens.height - lens.cy))
    return sigma_field(r / corner, cfg.psf_centre_sigma, cfg.psf_edge_sigma, cfg.psf_exponent)


def has_field_psf(cfg) -> bool:
    """Whether the field PSF does anything."""
    return max(cfg.psf_centre_sigma, cfg.psf_edge_sigma) >= MIN_SIGMA_PX


class FrameOptics:
    """The ``[optics]`` of a run, prepared once (maps and per-pixel factors do not change between frames)
    and applied per frame by the compose stage. Read-only once built (frames run in threads); each call
    returns its own wall and CPU seconds (``time.thread_time``: this thread's CPU, not the process')."""

    def __init__(self, model):
        cfg, inst = model.optics, model.instrument
        self.cfg, self.lens = cfg, Lens.from_model(model)
        self.aperture_m, self.focal_m = inst.aperture, inst.focal_length
        self.maps = distortion_maps(self.lens) if self.lens.distorted else None
        self.area = area_ratio(self.lens) if self.lens.distorted else None
        if cfg.vignetting != "none":
            x, y = pixel_grid(self.lens)
            self.vignette = vignetting(field_angle(x, y), cfg.vignetting, cfg.vignetting_profile)
        else:
            self.vignette = None
        self.sigma = field_sigma_map(self.lens, cfg) if has_field_psf(cfg) else None

    @classmethod
    def of(cls, model) -> "FrameOptics | None":
        """The prepared optics of a project model, or None when ``[optics]`` is off."""
        return cls(model) if model.optics.enabled else None

    @staticmethod
    def _timed(fn, *args) -> tuple:
        import time

        wall, cpu = time.perf_counter(), time.thread_time()
        out = fn(*args)
        return out, time.perf_counter() - wall, time.thread_time() - cpu

    def radiance(self, radiance: np.ndarray, sun_cam: np.ndarray) -> tuple[np.ndarray, dict]:
        """Vignetting, distortion resampling and glare of one pinhole radiance frame (sr^-1); the facts
        carry this step's ``wall_s`` and ``cpu_s``."""
        (out, facts), wall, cpu = self._timed(self._radiance, radiance, sun_cam)
        return out, {**facts, "wall_s": wall, "cpu_s": cpu}

    def _radiance(self, radiance, sun_cam):
        out = np.asarray(radiance, np.float64)
        facts: dict = {}
        if self.vignette is not None:
            out = out * self.vignette
        if self.maps is not None:
            beyond = outside(self.maps, self.lens.width, self.lens.height)
            border = np.concatenate([out[0], out[-1], out[:, 0], out[:, -1]])
            out = remap(out, self.maps) * self.area  # flux-conserving: see the module's docstring
            # samples beyond the pinhole field are sky unless the body reaches the rendered frame's border
            facts["unrendered_px"] = int(beyond.sum()) if bool((border > 0).any()) else 0
        glare, gfacts = glare_radiance(self.lens, sun_cam, self.cfg, self.aperture_m, self.focal_m)
        facts.update(gfacts)
        if gfacts["glare_pst"] > 0:
            out = out + glare
        return out, facts

    def points(self, u: np.ndarray, v: np.ndarray, electrons: np.ndarray):
        """Point sources at pinhole positions -> distorted positions and vignetted electrons."""
        if self.lens.distorted:
            ud, vd = distort_points(u, v, self.lens)
        else:
            ud, vd = np.asarray(u, np.float64), np.asarray(v, np.float64)
        if self.vignette is not None:
            electrons = np.asarray(electrons, np.float64) * star_factors(u, v, self.lens, self.cfg)
        return ud, vd, electrons

    def blur(self, expected: np.ndarray, facts: dict) -> np.ndarray:
        """The field-dependent PSF on the expected electrons (identity when no field PSF is set); its
        seconds are added to ``facts`` (those of :meth:`radiance`)."""
        if self.sigma is None:
            return expected
        out, wall, cpu = self._timed(field_psf, expected, self.sigma)
        facts["wall_s"] += wall
        facts["cpu_s"] += cpu
        return out
