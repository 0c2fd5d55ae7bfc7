"""Camera optics (pipeline/render/optics.py): distortion, vignetting, field PSF, veiling glare.

References and tolerances:
* distortion: flux of each source kept (area ratio: the Jacobian, checked numerically to 1e-8) to 1 %;
  COLMAP's own OPENCV / FULL_OPENCV projection (``pycolmap.Camera.img_from_cam``) to 1e-9 px;
  undistorting a distorted frame with the known coefficients returns the pinhole frame's point positions
  to <= 0.05 px (issue 20), measured by centroids of pixel-integrated Gaussian spots; a wrong k1 fails it;
* vignetting: the cos^4 law (Smith, Modern Optical Engineering, 4th ed., sect. 9.5) to 1e-12 relative;
* field PSF: the measured second moment of point sources equals sigma(r)^2 within 2 %;
* glare: PST (Fest 2013) monotonic in the Sun's off-axis angle, zero beyond the exclusion angle, and its
  radiance conversion checked against the photometry's pixel rate to 1e-12.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.render import optics
from pipeline.render.optics import Lens
from pipeline.render.sensor import deposit_points

LENS = Lens(320, 256, 400.0, 160.0, 128.0, k1=-0.15, k2=0.02, p1=1e-3, p2=-5e-4)  # corner moved ~8 px
LENS_K3 = Lens(320, 256, 400.0, 160.0, 128.0, k1=0.08, k2=-0.01, k3=0.02, p1=-8e-4, p2=6e-4)


class Cfg:
    """A stand-in for the ``[optics]`` section with the fields the functions read (schema defaults)."""

    def __init__(self, **kw):
        self.enabled, self.vignetting, self.vignetting_profile = True, "none", []
        self.psf_centre_sigma = self.psf_edge_sigma = 0.0
        self.psf_exponent = 2.0
        self.glare, self.glare_pst, self.glare_reference_angle = False, 1e-6, math.radians(10)
        self.glare_slope, self.glare_exclusion_angle, self.glare_gradient = 2.0, math.radians(40), 0.5
        self.__dict__.update(kw)


@pytest.mark.parametrize("lens", [LENS, LENS_K3])
def test_distortion_is_colmaps_opencv_camera(lens):
    import pycolmap

    camera = pycolmap.Camera(model=lens.colmap_model, width=lens.width, height=lens.height,
                             params=lens.colmap_params())
    rng = np.random.default_rng(1)
    x, y = rng.uniform(-0.45, 0.45, 200), rng.uniform(-0.35, 0.35, 200)
    ours = np.column_stack(optics.distort_points(x * lens.f_px + lens.cx, y * lens.f_px + lens.cy, lens))
    theirs = camera.img_from_cam(np.column_stack([x, y, np.ones_like(x)]))
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-9)
    assert lens.colmap_model == ("FULL_OPENCV" if lens.k3 else "OPENCV")


def test_undistort_inverts_distort_to_1e_12():
    x, y = optics.pixel_grid(LENS)
    xd, yd = optics.distort(x, y, LENS)
    xu, yu = optics.undistort(xd, yd, LENS)
    assert max(np.abs(xu - x).max(), np.abs(yu - y).max()) < 1e-12


def spots(lens: Lens, sigma: float = 1.3, step: int = 32) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A pinhole frame of pixel-integrated Gaussian spots on a grid (to the frame's edge) and their positions."""
    rng = np.random.default_rng(5)
    u = np.arange(step / 2, lens.width - 4, step) + rng.uniform(-0.5, 0.5)
    v = np.arange(step / 2, lens.height - 4, step) + rng.uniform(-0.5, 0.5)
    uu, vv = (a.ravel() for a in np.meshgrid(u, v))
    uu, vv = uu + rng.uniform(-0.5, 0.5, uu.size), vv + rng.uniform(-0.5, 0.5, vv.size)
    image = np.zeros((lens.height, lens.width))
    deposit_points(image, uu, vv, np.full(uu.size, 1000.0), sigma)
    return image, uu, vv


def centroids(image: np.ndarray, u: np.ndarray, v: np.ndarray, half: int = 6) -> np.ndarray:
    """Intensity centroids [px, pixel centres at i + 0.5] in windows around the expected positions."""
    out = []
    for x, y in zip(u, v):
        ix, iy = int(round(x)), int(round(y))
        win = image[iy - half:iy + half, ix - half:ix + half]
        ys, xs = np.mgrid[iy - half:iy + half, ix - half:ix + half] + 0.5
        out.append(((win * xs).sum() / win.sum(), (win * ys).sum() / win.sum()))
    return np.array(out)


def interior(u, v, lens, margin=10):
    return (u > margin) & (u < lens.width - margin) & (v > margin) & (v < lens.height - margin)


@pytest.mark.parametrize("lens", [LENS, LENS_K3])
def test_undistorting_the_distorted_frame_returns_the_pinhole_frame_to_005_px(lens):
    pinhole, u, v = spots(lens)
    distorted = optics.remap(pinhole, optics.distortion_maps(lens))
    # the spots sit where the lens puts them (positions distorted analytically)
    ud, vd = optics.distort_points(u, v, lens)
    keep = interior(ud, vd, lens) & interior(u, v, lens)
    moved = np.hypot(ud - u, vd - v)[keep]
    assert moved.max() > 3.0  # a distortion worth measuring
    err_d = np.hypot(*(centroids(distorted, ud[keep], vd[keep]) - np.column_stack([ud, vd])[keep]).T)
    assert err_d.max() <= 0.05, err_d.max()
    # and undistorting with the known coefficients gives the pinhole positions back
    back = optics.remap(distorted, optics.undistortion_maps(lens))
    err = np.hypot(*(centroids(back, u[keep], v[keep]) - np.column_stack([u, v])[keep]).T)
    assert err.max() <= 0.05, err.max()


def test_a_wrong_k1_fails_the_005_px_check():
    pinhole, u, v = spots(LENS)
    distorted = optics.remap(pinhole, optics.distortion_maps(LENS))
    wrong = Lens(**{**LENS.__dict__, "k1": LENS.k1 * 0.9})
    back = optics.remap(distorted, optics.undistortion_maps(wrong))
    keep = interior(u, v, LENS)
    err = np.hypot(*(centroids(back, u[keep], v[keep]) - np.column_stack([u, v])[keep]).T)
    assert err.max() > 0.3  # 10 % of k1 is ~0.8 px at the corner: far outside the 0.05 px tolerance


def test_samples_beyond_the_pinhole_field_are_counted_when_the_body_reaches_the_edge():
    import types

    model = types.SimpleNamespace(
        instrument=types.SimpleNamespace(width=320, height=256, focal_length=400 * 1e-5, pixel_pitch=1e-5,
                                         aperture=1e-3),
        optics=Cfg(k1=-0.15, k2=0.0, k3=0.0, p1=0.0, p2=0.0))
    fo = optics.FrameOptics(model)
    sky = np.zeros((256, 320))
    sky[100:150, 100:200] = 0.05  # a body well inside: barrel distortion samples past the edge see sky
    out, facts = fo.radiance(sky, np.array([0.0, 0.0, -1.0]))
    assert facts["unrendered_px"] == 0 and out.sum() > 0
    edge = sky.copy()
    edge[:, :40] = 0.05  # the body reaches the left border: the corners' samples are unknown
    out, facts = fo.radiance(edge, np.array([0.0, 0.0, -1.0]))
    assert facts["unrendered_px"] > 0
    assert facts["unrendered_px"] == int(optics.outside(fo.maps, 320, 256).sum())


def test_a_folding_distortion_is_refused():
    with pytest.raises(ValueError, match="fold the field"):
        optics.check_monotonic(Lens(320, 256, 200.0, 160.0, 128.0, k1=-1.5))
    optics.check_monotonic(LENS)


@pytest.mark.parametrize("theta_deg", [0.0, 5.0, 12.0, 20.0])
def test_cos4_vignetting_is_exact_at_field_angles(theta_deg):
    # a pixel centre at field angle theta on the x axis of a lens whose principal point is a pixel corner
    f = 400.0
    lens = Lens(320, 256, f, 160.0, 128.0)
    cfg = Cfg(vignetting="cos4")
    u = lens.cx + f * math.tan(math.radians(theta_deg))
    i = int(u)
    exact_theta = math.atan(math.hypot(i + 0.5 - lens.cx, 128.5 - lens.cy) / f)
    import types

    model = types.SimpleNamespace(instrument=types.SimpleNamespace(width=320, height=256, focal_length=f * 1e-5,
                                                                   pixel_pitch=1e-5, aperture=1e-3),
                                  optics=Cfg(vignetting="cos4", k1=0.0, k2=0.0, k3=0.0, p1=0.0, p2=0.0))
    out, _ = optics.FrameOptics(model).radiance(np.ones((256, 320)), np.array([0.0, 0.0, -1.0]))
    assert out[128, i] == pytest.approx(math.cos(exact_theta) ** 4, rel=1e-12)
    assert optics.vignetting(math.radians(theta_deg), "cos4") == pytest.approx(math.cos(math.radians(theta_deg)) ** 4,
                                                                               rel=1e-15)
    del cfg


def test_a_measured_vignetting_profile_is_interpolated_and_held():
    table = [(0.0, 1.0), (math.radians(10), 0.8), (math.radians(20), 0.5)]
    got = optics.vignetting(np.radians([0, 5, 10, 15, 20, 30]), "profile", table)
    np.testing.assert_allclose(got, [1.0, 0.9, 0.8, 0.65, 0.5, 0.5], rtol=0, atol=1e-12)


def second_moment(image, x, y, half=14):
    ix, iy = int(x), int(y)
    win = image[iy - half:iy + half + 1, ix - half:ix + half + 1]
    ys, xs = np.mgrid[iy - half:iy + half + 1, ix - half:ix + half + 1]
    w = win / win.sum()
    cx, cy = (w * xs).sum(), (w * ys).sum()
    return float(np.sqrt(0.5 * ((w * (xs - cx) ** 2).sum() + (w * (ys - cy) ** 2).sum())))


def test_field_psf_widths_measured_on_point_sources():
    lens = Lens(320, 256, 400.0, 160.0, 128.0)
    cfg = Cfg(psf_centre_sigma=0.8, psf_edge_sigma=3.0, psf_exponent=2.0)
    sigma = optics.field_sigma_map(lens, cfg)
    image = np.zeros((256, 320))
    places = [(160, 128), (240, 128), (160, 200), (290, 225), (40, 40)]
    for x, y in places:
        image[y, x] = 1.0
    out = optics.field_psf(image, sigma)
    corner = math.hypot(160, 128)
    for x, y in places:
        expected = 0.8 + 2.2 * (math.hypot(x + 0.5 - 160, y + 0.5 - 128) / corner) ** 2
        assert sigma[y, x] == pytest.approx(expected, rel=1e-12)
        assert second_moment(out, x, y) == pytest.approx(expected, rel=0.02), (x, y)
    assert out.sum() == pytest.approx(image.sum(), rel=1e-3)  # flux kept (each level has unit sum)


def test_glare_is_monotonic_in_the_sun_angle_and_zero_far_away():
    lens = Lens(320, 256, 400.0, 160.0, 128.0)
    cfg = Cfg(glare=True, glare_pst=1e-6, glare_reference_angle=math.radians(10), glare_slope=2.5,
              glare_exclusion_angle=math.radians(40))
    levels = []
    for deg in (2, 5, 10, 20, 30, 39.9, 40.1, 60, 120, 180):
        t = math.radians(deg)
        sun = np.array([math.sin(t), 0.0, math.cos(t)])
        frame, facts = optics.glare_radiance(lens, sun, cfg, aperture_m=0.01, focal_m=0.05)
        assert facts["sun_off_axis_deg"] == pytest.approx(deg, abs=1e-9)
        levels.append(float(frame.mean()))
    assert all(a > b for a, b in zip(levels[:6], levels[1:6]))  # falls with the angle inside the baffle's cone
    assert levels[6:] == [0.0] * 4  # zero beyond the exclusion angle
    assert optics.glare_pst(math.radians(10), cfg) == pytest.approx(1e-6, rel=1e-15)
    off = Cfg(glare=False)
    assert optics.glare_radiance(lens, np.array([0.1, 0.0, 0.99]), off, 0.01, 0.05)[0].max() == 0.0


def test_glare_radiance_gives_the_pst_irradiance_and_is_brighter_on_the_sun_side():
    from types import SimpleNamespace

    from pipeline.render.photometry import pixel_reference_flux, solar_photon_flux

    lens = Lens(320, 256, 400.0, 160.0, 128.0)
    cfg = Cfg(glare=True, glare_gradient=0.5)
    t = math.radians(15)
    frame, facts = optics.glare_radiance(lens, np.array([math.sin(t), 0.0, math.cos(t)]), cfg, 0.01, 0.05)
    inst = SimpleNamespace(aperture=0.01, focal_length=0.05, pixel_pitch=13.8e-6)
    d = 1.5e11
    # pixel rate of a radiance L: L * pi * pixel_reference_flux; of a focal-plane irradiance PST * E_sun: PST Phi a_pix
    rate = facts["glare_radiance"] * math.pi * pixel_reference_flux(d, inst)
    assert rate == pytest.approx(facts["glare_pst"] * solar_photon_flux(d) * inst.pixel_pitch**2, rel=1e-12)
    assert frame[:, -1].mean() > frame[:, 0].mean()  # the Sun is at +x
    assert frame.mean() == pytest.approx(facts["glare_radiance"], rel=1e-9)


def test_the_jacobian_is_the_numerical_derivative_of_the_distortion():
    rng = np.random.default_rng(2)
    x, y = rng.uniform(-0.5, 0.5, 50), rng.uniform(-0.4, 0.4, 50)
    h = 1e-6
    for lens in (LENS, LENS_K3):
        ax = (np.array(optics.distort(x + h, y, lens)) - np.array(optics.distort(x - h, y, lens))) / (2 * h)
        ay = (np.array(optics.distort(x, y + h, lens)) - np.array(optics.distort(x, y - h, lens))) / (2 * h)
        numeric = ax[0] * ay[1] - ay[0] * ax[1]
        np.testing.assert_allclose(optics.jacobian_det(x, y, lens), numeric, rtol=1e-8)


def test_distortion_keeps_the_flux_of_each_source():
    """The entrance pupil collects a source's flux whatever the lens does: resampled spots (like the
    analytically moved stars) keep their flux to 0.3 %, though barrel distortion shrinks their images."""
    import types

    pinhole, u, v = spots(LENS)
    model = types.SimpleNamespace(
        instrument=types.SimpleNamespace(width=320, height=256, focal_length=400 * 1e-5, pixel_pitch=1e-5,
                                         aperture=1e-3),
        optics=Cfg(k1=LENS.k1, k2=LENS.k2, k3=0.0, p1=LENS.p1, p2=LENS.p2))
    out, facts = optics.FrameOptics(model).radiance(pinhole, np.array([0.0, 0.0, -1.0]))
    ud, vd = optics.distort_points(u, v, LENS)
    keep = interior(ud, vd, LENS) & interior(u, v, LENS)
    sums = np.array([out[int(round(y)) - 7:int(round(y)) + 7, int(round(x)) - 7:int(round(x)) + 7].sum()
                     for x, y in zip(ud[keep], vd[keep])])
    # per spot within 1 % (resampling a 1.3 px spot at scattered sub-pixel phases), on average within 0.3 %
    assert np.abs(sums / 1000.0 - 1).max() < 0.01 and abs(sums.mean() / 1000.0 - 1) < 3e-3
    without = optics.remap(pinhole, optics.distortion_maps(LENS))  # sampling the radiance alone loses flux
    assert without.sum() < 0.97 * pinhole.sum()
    assert facts["wall_s"] > 0 and facts["cpu_s"] >= 0
