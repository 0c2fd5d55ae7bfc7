"""PatchMatch MVS (pipeline/reconstruct/mvs.py) on scenes with exact answers: a textured plane and a
textured sphere ray-cast with known poses (no SfM, no renderer: the depth of every pixel is known)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.reconstruct.frames import Intrinsics

SIZE, F_PX = 96, 160.0


def _look_at(centre: np.ndarray, target: np.ndarray) -> np.ndarray:
    z = (target - centre) / np.linalg.norm(target - centre)
    x = np.cross(z, [0.0, 1.0, 0.0] if abs(z[1]) < 0.9 else [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z])


def _texture(p: np.ndarray) -> np.ndarray:
    """A band-limited solid texture in [0.15, 0.85] (wavelengths 0.12-0.5 scene units: 3-12 px here)."""
    rng = np.random.default_rng(3)
    val = np.zeros(len(p))
    for _ in range(24):
        k = rng.normal(size=3)
        k *= 2 * np.pi / rng.uniform(0.12, 0.5) / np.linalg.norm(k)
        val += np.cos(p @ k + rng.uniform(0, 2 * np.pi))
    return 0.5 + 0.35 * np.tanh(val / 4.0)


def _render(intr, R, centre, hit):
    """Texture and depth of every pixel: ``hit(origins, dirs) -> (distance along the unit ray or nan)``."""
    v, u = np.mgrid[0:intr.height, 0:intr.width]
    rays = np.stack([(u + 0.5 - intr.cx) / intr.f_px, (v + 0.5 - intr.cy) / intr.f_px, np.ones(u.shape)], -1)
    rays = rays.reshape(-1, 3)
    dirs = rays @ R  # camera -> world
    s = hit(centre, dirs)
    points = centre + dirs * s[:, None]
    image = np.where(np.isfinite(s), _texture(np.nan_to_num(points)), 0.0)
    depth = np.where(np.isfinite(s), s, 0.0)  # rays have z = 1 in the camera: s is the depth
    return image.reshape(u.shape), depth.reshape(u.shape)


def _scene(tmp_path, centres, target, hit, surface_points):
    import cv2

    intr = Intrinsics(SIZE, SIZE, F_PX, SIZE / 2.0, SIZE / 2.0)
    names, Rs, ts, depths = [], [], [], {}
    for k, c in enumerate(centres):
        R = _look_at(c, target)
        image, depth = _render(intr, R, c, hit)
        name = f"f{k:04d}"
        cv2.imwrite(str(tmp_path / f"{name}.png"), np.round(image * 65535).astype(np.uint16))
        names.append(name)
        Rs.append(R)
        ts.append(-R @ c)
        depths[name] = depth
    view = np.mean([c - surface_points for c in centres], axis=0)
    model = {"names": np.array(names), "R": np.array(Rs), "t": np.array(ts), "centres": np.array(centres),
             "points": surface_points, "view_dir": view / np.linalg.norm(view, axis=1, keepdims=True)}
    return model, intr, depths


def _disparity_error(model, intr, maps, depths, src_angle):
    """|1/d - 1/d_true| * f * baseline per fused pixel: the depth error in pixels of disparity of the
    reference and a source at ``src_angle``."""
    errs = []
    for k, name in enumerate(model["names"]):
        depth, _, _, ok = maps[name]
        true = depths[name]
        sel = ok & (true > 0)
        dist = np.linalg.norm(model["centres"][k])
        baseline = 2 * dist * math.sin(src_angle / 2)
        errs.append(np.abs(1 / depth[sel] - 1 / true[sel]) * intr.f_px * baseline)
    return np.concatenate(errs)


def test_textured_plane_depths_within_a_tenth_of_a_pixel_of_disparity(tmp_path):
    from pipeline.reconstruct.mvs import patchmatch

    def plane(o, d):  # the plane z = 0, seen from z = 10
        s = -o[2] / d[:, 2]
        s[(s <= 0) | (np.abs(o[:2] + d[:, :2] * s[:, None]).max(axis=1) > 4.0)] = np.nan
        return s

    angles = np.radians([-16, -8, 0, 8, 16])
    centres = [np.array([10 * math.sin(a), 0.3 * math.sin(3 * a), 10 * math.cos(a)]) for a in angles]
    grid = np.random.default_rng(0).uniform(-2.5, 2.5, (300, 2))
    model, intr, depths = _scene(tmp_path, centres, np.zeros(3), plane, np.column_stack([grid, np.zeros(300)]))
    maps = {}
    points, view, normals, facts = patchmatch(model, tmp_path, intr, sources=4, iterations=3,
                                              baseline_rad=math.radians(8), keep_maps=maps)
    err = _disparity_error(model, intr, maps, depths, math.radians(8))
    assert len(err) > 0.5 * SIZE * SIZE * len(centres)
    assert np.median(err) <= 0.1, np.median(err)
    assert np.median(np.abs(points[:, 2])) < 0.01  # 0.01 scene units = 0.16 px footprint
    assert np.median(np.abs(normals[:, 2])) > 0.99  # the plane's normal


def _sphere_hit(o, d):
    """Ray parameter of the unit sphere at the origin (nearest hit; nan on a miss)."""
    a = np.einsum("ij,ij->i", d, d)
    b = 2 * d @ o
    c = o @ o - 1.0
    disc = b * b - 4 * a * c
    s = (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a)
    s[disc <= 0] = np.nan
    return s


def _fibonacci(n: int) -> np.ndarray:
    k = np.arange(n) + 0.5
    z = 1 - 2 * k / n
    phi = math.pi * (1 + 5 ** 0.5) * k
    r = np.sqrt(1 - z * z)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def test_textured_sphere_fused_over_the_visible_surface(tmp_path):
    from scipy.spatial import cKDTree

    from pipeline.reconstruct.mvs import patchmatch

    angles = np.radians(np.arange(-30, 31, 10))
    centres = [6.0 * np.array([math.sin(a), 0.1 * math.cos(2 * a), math.cos(a)]) for a in angles]
    sphere = _fibonacci(20_000)
    sparse = sphere[sphere[:, 2] > 0.3][::40]
    model, intr, depths = _scene(tmp_path, centres, np.zeros(3), _sphere_hit, sparse)
    maps = {}
    points, view, normals, facts = patchmatch(model, tmp_path, intr, sources=4, iterations=3,
                                              baseline_rad=math.radians(10), keep_maps=maps)
    err = _disparity_error(model, intr, maps, depths, math.radians(10))
    assert np.median(err) <= 0.1, np.median(err)
    radial = np.abs(np.linalg.norm(points, axis=1) - 1.0)
    footprint = 6.0 / F_PX
    assert np.median(radial) < 0.2 * footprint  # measured 0.16: about 0.03 px of disparity
    assert np.median(np.einsum("ij,ij->i", normals, points / np.linalg.norm(points, axis=1, keepdims=True))) > 0.98
    # the visible sphere: seen by at least two cameras at incidence below 75 deg (grazing views excluded)
    seen = np.zeros(len(sphere), int)
    for c in centres:
        to_cam = c - sphere
        seen += np.einsum("ij,ij->i", sphere, to_cam / np.linalg.norm(to_cam, axis=1, keepdims=True)) > 0.25
    visible = sphere[seen >= 2]
    dist, _ = cKDTree(points).query(visible)
    covered = np.mean(dist < 1.5 * footprint)
    assert covered >= 0.95, covered
    assert facts["visibility_median"] >= 2


@pytest.mark.parametrize("budget, chosen", [("1 h", "patchmatch"), ("1 us", "sgbm")])
def test_auto_chooses_by_measured_cost(tmp_path, budget, chosen):
    from pipeline.project.schema import Reconstruction
    from pipeline.reconstruct.dense_methods import DENSE_METHODS

    class Token:
        cancelled = False

        def check(self):
            pass

    angles = np.radians(np.arange(-20, 21, 10))
    centres = [6.0 * np.array([math.sin(a), 0.0, math.cos(a)]) for a in angles]
    sphere = _fibonacci(4000)
    model, intr, _ = _scene(tmp_path, centres, np.zeros(3), _sphere_hit, sphere[sphere[:, 2] > 0.3][::10])
    cfg = Reconstruction(dense="auto", dense_budget=budget, mvs_iterations=1)
    notes = []
    points, view, facts, *_ = DENSE_METHODS.get("auto").points(model, tmp_path, intr, cfg, Token(), notes)
    assert facts["auto"]["chosen"] == chosen and 0 < facts["auto"]["estimate_s"] < 60
    assert f"ran {chosen}" in notes[0]
    if chosen == "patchmatch":
        assert len(points) > 100
