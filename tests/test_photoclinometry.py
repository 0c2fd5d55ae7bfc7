"""Photoclinometry with exact answers: height fields on a plane, ray-cast, refined from a flat start.

The frames come from a ray caster of the analytic height field (per-pixel ray / surface intersection,
analytic normals, cast shadows marched along the Sun ray, 3x3 sub-pixels), a code path independent of
the refinement's forward model (a displaced triangle mesh, area-weighted vertex normals, bilinear
samples at the vertices' projections). Reference: photometric stereo from several Sun directions with a
known law determines the surface slopes (Woodham 1980, Opt. Eng. 19, 139); the heights follow from the
slopes up to the constant the anchors fix, so they must come back within 2 % of the relief depth
(tolerance: the item's acceptance), and a wrong Sun direction cannot fit the frames as well (self-test).
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.reconstruct.refine import shading

EXTENT = 1.0  # the plane spans [-1, 1]^2


def bump(x, y, depth=0.2, sigma=0.25):
    """Gaussian bump: height and its gradient."""
    g = depth * np.exp(-(x**2 + y**2) / (2 * sigma**2))
    return g, -x / sigma**2 * g, -y / sigma**2 * g


def crater(x, y, depth=0.15, sigma=0.22, rim=0.4, r_rim=0.38, w_rim=0.1):
    """Bowl with a raised rim: height and gradient."""
    r2 = x**2 + y**2
    r = np.sqrt(r2)
    bowl = -depth * np.exp(-r2 / (2 * sigma**2))
    ring = rim * depth * np.exp(-((r - r_rim) ** 2) / (2 * w_rim**2))
    dbowl = -r / sigma**2 * bowl  # d/dr
    dring = -(r - r_rim) / w_rim**2 * ring
    dr = dbowl + dring
    with np.errstate(invalid="ignore", divide="ignore"):
        ux, uy = np.where(r > 0, x / r, 0.0), np.where(r > 0, y / r, 0.0)
    return bowl + ring, dr * ux, dr * uy


def look_at(centre, target=(0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0)):
    """Model -> camera rotation of a camera at ``centre`` looking at ``target`` (x right, y down)."""
    z = np.asarray(target, float) - centre
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z])


def sun_vector(azimuth_deg, elevation_deg):
    a, e = np.radians(azimuth_deg), np.radians(elevation_deg)
    return np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])


def raycast(field, R, centre, sun, f_px, size, law, albedo=1.0, sub=3):
    """Brightness of the height field seen from a pinhole camera (independent of the mesh model)."""
    c = size / 2.0  # the principal point; pixel j spans [j, j + 1]
    offs = (np.arange(sub) + 0.5) / sub
    ox, oy = np.meshgrid(offs, offs)
    jj, ii = np.meshgrid(np.arange(size), np.arange(size))
    u = jj[..., None] + ox.ravel()
    v = ii[..., None] + oy.ravel()
    d_cam = np.stack([(u - c) / f_px, (v - c) / f_px, np.ones_like(u)], axis=-1)
    d = d_cam @ R  # camera -> model: R^T d
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    t = -centre[2] / d[..., 2]
    for _ in range(60):  # fixed point on the height: converges for the views' slopes (< 1 per unit)
        p = centre + t[..., None] * d
        t = (field(p[..., 0], p[..., 1])[0] - centre[2]) / d[..., 2]
    p = centre + t[..., None] * d
    h, hx, hy = field(p[..., 0], p[..., 1])
    n = np.stack([-hx, -hy, np.ones_like(hx)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    mu0 = np.clip(n @ sun, 0.0, None)
    e = -d
    mu = np.clip(np.einsum("...k,...k->...", n, e), 0.0, None)
    lit = np.ones(mu0.shape, bool)
    for k in range(1, 80):  # cast shadow: any height above the Sun ray within 0.8 units
        q = p + (0.01 * k) * sun
        lit &= q[..., 2] >= field(q[..., 0], q[..., 1])[0]
    if law == "lambert":
        r = mu0
    else:
        r = mu0 / np.maximum(mu0 + mu, 1e-3)
    a = albedo(p[..., 0], p[..., 1]) if callable(albedo) else albedo
    r = np.where(lit, a * r, 0.0)
    inside = (np.abs(p[..., 0]) <= 1.5 * EXTENT) & (np.abs(p[..., 1]) <= 1.5 * EXTENT)  # beyond the mesh
    return np.where(inside, r, 0.0).mean(axis=-1)


def plane_mesh(k):
    """A flat k x k grid over [-1, 1]^2 (the stereo start: no relief)."""
    g = np.linspace(-EXTENT, EXTENT, k)
    x, y = np.meshgrid(g, g)
    verts = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    idx = np.arange(k * k).reshape(k, k)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])
    return verts, faces


def scene(field, law, suns, cameras, size=150, f_px=340.0, sun_error_deg=0.0, gains=None, albedo=1.0):
    rng = np.random.default_rng(3)
    images, Rs, cs, ss = [], [], [], []
    for k, (sun, centre) in enumerate(((s, c) for c in cameras for s in suns)):
        R = look_at(np.asarray(centre, float))
        gain = 1.0 if gains is None else float(rng.uniform(0.7, 1.3))
        images.append(gain * raycast(field, R, np.asarray(centre, float), sun, f_px, size, law, albedo=albedo))
        told = sun
        if sun_error_deg:
            # the Sun's elevation mistold by sun_error_deg (rotation about the horizontal axis normal to it)
            axis = np.cross(sun, [0.0, 0.0, 1.0])
            axis /= np.linalg.norm(axis)
            a = np.radians(sun_error_deg)
            told = sun * np.cos(a) + np.cross(axis, sun) * np.sin(a) + axis * (axis @ sun) * (1 - np.cos(a))
        Rs.append(R)
        cs.append(np.asarray(centre, float))
        ss.append(told / np.linalg.norm(told))
    return shading.Views(images=np.array(images), R=np.array(Rs), centres=np.array(cs), sun=np.array(ss),
                         f_px=f_px, cx=size / 2.0, cy=size / 2.0)


SUNS = [sun_vector(az, 55.0) for az in (0.0, 90.0, 180.0, 270.0)]
CAMERAS = [(0.0, 0.0, 5.0), (1.2, -0.8, 4.8)]


def anchors(field, verts, count=30, seed=1):
    """Sparse 'stereo' points on the true surface, away from the relief (the low frequencies)."""
    rng = np.random.default_rng(seed)
    far = np.nonzero(np.linalg.norm(verts[:, :2], axis=1) > 0.8)[0]
    pick = rng.choice(far, count, replace=False)
    p = verts[pick].copy()
    p[:, 2] = field(p[:, 0], p[:, 1])[0]
    return p


_SOLVED = {}


def solve(field, law, **kw):
    """Refine the flat start against the ray-cast frames (memoised: the correct-Sun solve serves two tests)."""
    key = (field.__name__, law, tuple(sorted(kw.items())))
    if key not in _SOLVED:
        _SOLVED[key] = _solve(field, law, **kw)
    return _SOLVED[key]


def _solve(field, law, **kw):
    verts, faces = plane_mesh(31)
    views = scene(field, law, SUNS, CAMERAS, gains=True, sun_error_deg=kw.pop("sun_error_deg", 0.0))
    result = shading.refine(verts, faces, views, law, anchors=anchors(field, verts), **kw)
    truth = field(verts[:, 0], verts[:, 1])[0]
    return result, truth, verts


@pytest.mark.parametrize("field,law", [(bump, "lommel_seeliger"), (crater, "lambert")])
def test_heights_within_two_percent_of_relief(field, law):
    result, truth, verts = solve(field, law)
    relief = np.ptp(truth)
    inner = np.max(np.abs(verts[:, :2]), axis=1) < 0.9  # the border vertices see the plane's edge
    err = result.vertices[inner, 2] - truth[inner]
    rms = float(np.sqrt(np.mean(err**2)))
    # 2 % of the relief in rms; the worst vertex (on the crater's rim, a feature 1.5 edges wide) within 6 %
    assert rms <= 0.02 * relief, (rms / relief, np.abs(err).max() / relief)
    assert np.abs(err).max() <= 0.06 * relief, (rms / relief, np.abs(err).max() / relief)
    # and far better than the flat start
    assert rms < 0.2 * float(np.sqrt(np.mean(truth[inner] ** 2)))
    # the displacement is along the starting normals (z): x and y stay
    np.testing.assert_allclose(result.vertices[:, :2], verts[:, :2], atol=1e-12)


def test_wrong_sun_raises_the_residual():
    right, _, _ = solve(bump, "lommel_seeliger")
    wrong, _, _ = solve(bump, "lommel_seeliger", sun_error_deg=10.0)
    assert wrong.rms > 1.5 * right.rms, (right.rms, wrong.rms)


def test_reflectance_laws_reference_values():
    # Lommel-Seeliger mu0/(mu0+mu) at normal incidence and emission: 1/2; Lambert mu0; Oren-Nayar with
    # zero roughness is Lambert (Oren & Nayar 1994, eq. 30 with sigma = 0: A = 1, B = 0)
    assert shading.reflectance("lommel_seeliger", np.array(1.0), np.array(1.0), np.array(1.0)) == pytest.approx(0.5)
    mu0, mu, g = np.array([0.3, 0.8]), np.array([0.9, 0.5]), np.array([0.5, 0.2])
    np.testing.assert_allclose(shading.reflectance("lambert", mu0, mu, g), mu0)
    np.testing.assert_allclose(shading.reflectance("oren_nayar", mu0, mu, g, roughness=0.0), mu0)
    with pytest.raises(ValueError):
        shading.reflectance("hapke", mu0, mu, g)


def flat(x, y):
    """No relief at all (the stereo start is right)."""
    return np.zeros_like(x), np.zeros_like(x), np.zeros_like(x)


def stripes(x, y):
    """Albedo stripes across x (+/- 30 %, 0.4 units apart): under a Sun along x they shade like slopes."""
    return 1.0 + 0.3 * np.sin(2 * np.pi * x / 0.4)


def _backend_case(tmp_path, field, suns, albedo=1.0):
    """The registered backend on 16-bit PNG frames of a height field."""
    import cv2

    from pipeline.reconstruct.frames import Intrinsics
    from pipeline.reconstruct.refine import REFINERS

    verts, faces = plane_mesh(25)
    views = scene(field, "lommel_seeliger", suns, CAMERAS, size=120, f_px=270.0, gains=True, albedo=albedo)
    frames, sun_cam, names = {}, {}, []
    for k, img in enumerate(views.images):
        name = f"f{k:04d}"
        path = tmp_path / f"{name}.png"
        cv2.imwrite(str(path), np.round(img / views.images.max() * 60000).astype(np.uint16))
        frames[name], sun_cam[name] = path, views.R[k] @ views.sun[k]
        names.append(name)
    model = {"names": np.array(names), "R": views.R, "centres": views.centres,
             "points": anchors(field, verts, count=20)}

    class Cfg:
        refine_frames, refine_views, refine_margin = 16, 8, 0.05

    class Body:
        reflectance, roughness = "lommel_seeliger", 0.5

    lines = []
    out, scalars, facts = REFINERS.get("photoclinometry").refine(
        verts, faces, model, frames, sun_cam, Intrinsics(120, 120, 270.0, 60.0, 60.0), Cfg, Body, None, lines.append)
    return verts, out, scalars, facts, lines


def test_the_backend_keeps_a_refinement_that_predicts_held_out_frames(tmp_path):
    verts, out, scalars, facts, lines = _backend_case(tmp_path, bump, SUNS)
    assert facts["frames_held_out"] == ["f0003", "f0007"]  # every fourth frame, never fitted
    assert facts["accepted"], facts["note"]
    assert facts["holdout_rms_refined"] < 0.5 * facts["holdout_rms_stereo"]
    truth = bump(verts[:, 0], verts[:, 1])[0]
    inner = np.max(np.abs(verts[:, :2]), axis=1) < 0.9
    assert np.sqrt(np.mean((out[inner, 2] - truth[inner]) ** 2)) < 0.05 * np.ptp(truth)
    assert set(scalars) == {"albedo", "displacement_m"} and any("level 0" in line for line in lines)


def test_the_backend_keeps_the_stereo_mesh_when_albedo_would_be_read_as_slope(tmp_path):
    # a flat plane with albedo stripes, fitted under a Sun along the stripes' gradient only, checked under a
    # Sun across it: the refinement corrugates the plane, and the held-out frames say so
    suns = [sun_vector(0.0, 45.0), sun_vector(0.0, 55.0), sun_vector(0.0, 65.0), sun_vector(90.0, 55.0)]
    verts, out, _, facts, _ = _backend_case(tmp_path, flat, suns, albedo=stripes)
    assert not facts["accepted"], facts["note"]
    assert facts["note"].startswith("photoclinometry rejected, the stereo mesh is kept")
    assert np.abs(out[:, 2]).max() > 0.0  # it did refine (and would have been wrong)
