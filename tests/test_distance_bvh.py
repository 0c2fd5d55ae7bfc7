"""The Numba BVH distance path is exact: against testing every face, and against the NumPy k-d tree path."""

from __future__ import annotations

import numpy as np
import pytest

trimesh = pytest.importorskip("trimesh")

from pipeline.evaluate.distance import MeshDistance, brute_force_distance  # noqa: E402


def _sphere_with_sliver():
    """A sphere plus one long sliver far outside it (its box spans much of the tree's root box)."""
    sphere = trimesh.creation.icosphere(3, radius=100.0)
    n = len(sphere.vertices)
    V = np.vstack([sphere.vertices, [[0, 0, 300], [10, 0, 300], [0, 900, 300]]])
    F = np.vstack([sphere.faces, [[n, n + 1, n + 2]]])
    return V, F


@pytest.mark.parametrize("method", MeshDistance.METHODS)
def test_both_methods_equal_brute_force_near_and_far(method):
    V, F = _sphere_with_sliver()
    rng = np.random.default_rng(11)
    P = np.vstack([rng.normal(size=(800, 3)) * 200,  # around and inside
                   rng.normal(size=(100, 3)) * 5000])  # far away: many boxes at almost the same distance
    d, q, f = MeshDistance(V, F, method=method).query(P)
    exact = brute_force_distance(P, V, F)
    np.testing.assert_allclose(d, exact, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(q - P, axis=1), d, atol=1e-9)  # q is the closest point itself
    # and it lies on the face returned: the distance to that one face is d
    own = np.array([brute_force_distance(P[i:i + 1], V, F[f[i]:f[i] + 1])[0] for i in range(0, len(P), 37)])
    np.testing.assert_allclose(own, d[::37], atol=1e-9)


def test_bvh_handles_degenerate_faces_and_a_single_face():
    """Zero-area faces (a repeated vertex, all three equal) would divide by zero in the region tests."""
    V = np.array([[0, 0, 0], [0, 0, 0], [1, 0, 0], [1, 1, 1.0], [2, 0, 0]])
    F = np.array([[0, 1, 2], [0, 0, 0], [2, 2, 3], [2, 4, 2]])
    P = np.random.default_rng(1).normal(size=(300, 3)) * 2
    d = MeshDistance(V, F).query(P)[0]
    assert np.all(np.isfinite(d))
    np.testing.assert_allclose(d, brute_force_distance(P, V, F), atol=1e-12)
    one = MeshDistance(V[2:5], np.array([[0, 1, 2]]))
    np.testing.assert_allclose(one.query(P)[0], brute_force_distance(P, V[2:5], np.array([[0, 1, 2]])), atol=1e-12)


def test_bvh_and_kdtree_agree_on_a_fine_uneven_mesh():
    """Level-5 sphere with radial noise (uneven faces, as a shape model), points within a few metres."""
    s = trimesh.creation.icosphere(5, radius=1.0)
    rng = np.random.default_rng(2)
    V = s.vertices * (390.0 * (1 + 0.01 * rng.standard_normal(len(s.vertices))))[:, None]
    u = rng.normal(size=(3000, 3))
    P = u / np.linalg.norm(u, axis=1, keepdims=True) * (390.0 + 5.0 * rng.standard_normal((3000, 1)))
    bvh, kd = MeshDistance(V, s.faces), MeshDistance(V, s.faces, method="kdtree")
    np.testing.assert_allclose(bvh.query(P)[0], kd.query(P)[0], rtol=0, atol=1e-9)
    sd_b, sd_k = bvh.signed(P), kd.signed(P)
    assert np.mean(np.sign(sd_b) == np.sign(sd_k)) > 0.999  # the sign may differ only at a tie on a crease
    np.testing.assert_allclose(np.abs(sd_b), np.abs(sd_k), atol=1e-9)


def test_unknown_method_is_refused():
    with pytest.raises(ValueError, match="unknown distance method"):
        MeshDistance(np.eye(3), np.array([[0, 1, 2]]), method="octree")
