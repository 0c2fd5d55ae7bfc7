"""Stereo pair choice and the disparity search's points on fly-by geometry (no images needed)."""

import numpy as np

from pipeline.reconstruct.dense import choose_pairs, facing_points


def _flyby(n=121, ca_m=50e3, speed=10e3, duration=120.0):
    """Camera centres on a straight line past a body at the origin (the Didymos example's geometry)."""
    t = np.linspace(-duration / 2, duration / 2, n)
    return np.stack([speed * t, np.full(n, ca_m), np.zeros(n)], axis=1)


def test_pairs_keep_the_scale_and_the_wanted_angle():
    centres = _flyby()
    base = np.radians(10.0)
    pairs = choose_pairs(centres, np.zeros(3), base, 200)
    dist = np.linalg.norm(centres, axis=1)
    assert pairs, "closest approach must give pairs"
    for i, j in pairs:
        assert 1 / 1.25 <= dist[j] / dist[i] <= 1.25
        ang = np.arccos(np.clip(centres[i] @ centres[j] / dist[i] / dist[j], -1, 1))
        assert 0.4 * base <= ang <= 2.5 * base
    # far frames (600 km) see the view turn slowly: no partner at 10 deg within the scale limit
    assert all(dist[i] < 200e3 for i, _ in pairs)
    # without the scale limit the far frames pair with frames several times nearer (the measured bug)
    loose = choose_pairs(centres, np.zeros(3), base, 200, max_scale=1e9)
    assert max(dist[i] / dist[j] for i, j in loose) > 2.0


def test_facing_points_drop_the_far_side():
    rng = np.random.default_rng(0)
    pts = rng.standard_normal((400, 3))
    pts *= 400.0 / np.linalg.norm(pts, axis=1, keepdims=True)
    view = pts / np.linalg.norm(pts, axis=1, keepdims=True)  # each point seen along its outward normal
    cams = [np.array([50e3, 0.0, 0.0]), np.array([49e3, 8e3, 0.0])]
    near = facing_points(pts, view, cams)
    assert 0 < len(near) < len(pts) and (near[:, 0] > 0).all()
    assert len(facing_points(pts, None, cams)) == len(pts)
    assert len(facing_points(pts[:10], view[:10], cams)) == 10  # too few facing: all kept
