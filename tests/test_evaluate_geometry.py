"""Evaluation geometry: exact distances, alignment, visibility and metrics on cases with known answers."""

from __future__ import annotations

import numpy as np
import pytest

trimesh = pytest.importorskip("trimesh")

from pipeline.evaluate import align, metrics, visibility  # noqa: E402
from pipeline.evaluate.distance import MeshDistance, brute_force_distance, closest_on_triangles  # noqa: E402
from pipeline.reconstruct.frames import Intrinsics  # noqa: E402

from conftest import look_at_origin  # noqa: E402


def _rot(axis, angle):
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(np.asarray(axis, float) / np.linalg.norm(axis) * angle).as_matrix()


def test_closest_point_regions_of_one_triangle():
    """Ericson's seven Voronoi regions of a right triangle, checked by hand."""
    a, b, c = np.array([0.0, 0, 0]), np.array([1.0, 0, 0]), np.array([0.0, 1, 0])
    cases = {(0.2, 0.2, 1.0): (0.2, 0.2, 0), (-1, -1, 0): (0, 0, 0), (2, -1, 0): (1, 0, 0), (-1, 2, 0): (0, 1, 0),
             (0.5, -1, 0): (0.5, 0, 0), (-1, 0.5, 3): (0, 0.5, 0), (1, 1, 0): (0.5, 0.5, 0)}
    for p, expected in cases.items():
        q = closest_on_triangles(np.array(p, float), a, b, c)
        np.testing.assert_allclose(q, expected, atol=1e-12)


def test_mesh_distance_is_exact_against_brute_force():
    """Against testing every face, including a long sliver that defeats a plain centroid search."""
    sphere = trimesh.creation.icosphere(3, radius=100.0)
    n = len(sphere.vertices)
    V = np.vstack([sphere.vertices, [[0, 0, 300], [10, 0, 300], [0, 900, 300]]])
    F = np.vstack([sphere.faces, [[n, n + 1, n + 2]]])
    P = np.random.default_rng(3).normal(size=(1500, 3)) * 200
    d, q, f = MeshDistance(V, F).query(P)
    np.testing.assert_allclose(d, brute_force_distance(P, V, F), rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(q - P, axis=1), d, atol=1e-9)


def test_signed_distance_of_a_sphere_and_vertex_to_vertex_is_not_used():
    """Points 1 m outside/inside a fine sphere: |signed - (+-1)| is the chord sag, far below vertex spacing."""
    sphere = trimesh.creation.icosphere(5, radius=100.0)
    u = np.random.default_rng(0).normal(size=(500, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    md = MeshDistance(sphere.vertices, sphere.faces)
    tri = sphere.vertices[sphere.faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    plane = np.abs(np.einsum("ij,ij->i", n / np.linalg.norm(n, axis=1, keepdims=True), tri[:, 0]))
    sag = 100.0 - plane.min()  # the facets' largest depth below the sphere
    np.testing.assert_allclose(md.signed(u * 101.0), 1.0, atol=sag + 1e-6)
    np.testing.assert_allclose(md.signed(u * 99.0), -1.0, atol=sag + 1e-6)
    vertex_spacing = np.linalg.norm(sphere.vertices[sphere.edges[:, 0]] - sphere.vertices[sphere.edges[:, 1]], axis=1)
    assert sag < 0.1 * vertex_spacing.mean()


def _cameras_on_a_line(n=12):
    """A straight fly-by: collinear centres along x at y = -20 km, all looking at the origin."""
    centres = np.stack([np.linspace(-8000, 8000, n), np.full(n, -20000.0), np.zeros(n)], axis=1)
    return look_at_origin(centres), centres


def test_alignment_from_cameras_recovers_a_similarity_with_collinear_centres():
    """Umeyama on collinear centres leaves the roll free; orientations fix it (exact to 1e-9)."""
    R_body, c_body = _cameras_on_a_line()
    s, A, T = 0.37, _rot([0.3, -1, 2], 1.1), np.array([5.0, -7.0, 11.0])
    # model = inverse similarity of the body frame: x_model = A^T (x_body - T) / s
    c_model = (c_body - T) @ A / s
    R_model = R_body @ A
    s2, A2, T2 = align.from_cameras(R_model, c_model, R_body, c_body)
    assert s2 == pytest.approx(s, rel=1e-9)
    np.testing.assert_allclose(A2, A, atol=1e-9)
    np.testing.assert_allclose(T2, T, atol=1e-6)
    errs = align.camera_errors(s2, A2, T2, R_model, c_model, R_body, c_body)
    assert errs["position_error_m_max"] < 1e-6 and errs["rotation_error_deg_max"] < 1e-6
    # self-test: plain Umeyama on the same collinear centres does not determine the rotation
    _, A_u, _ = align.umeyama(c_model, c_body)
    assert np.degrees(align.rotation_angle(A_u.T @ A)) > 1.0


def test_icp_removes_a_small_rigid_offset():
    body = trimesh.creation.box(extents=(200.0, 160.0, 120.0))
    md = MeshDistance(body.vertices, body.faces)
    pts, _ = metrics.sample_surface(body.vertices, body.faces, 3000, 1)
    pts = pts[pts[:, 0] > 0]  # a partial model, as a fly-by sees
    s, A, T, info = align.icp(pts, md, 1.0, _rot([0, 0, 1], np.radians(2.0)), np.array([3.0, -2.0, 1.0]))
    assert s == 1.0 and info["rms_last_m"] < 0.3 < info["rms_first_m"]
    assert np.degrees(align.rotation_angle(A)) < 0.2


def test_visibility_of_a_sphere_lit_from_the_camera_side_and_occluded_from_behind():
    sphere = trimesh.creation.icosphere(4, radius=100.0)
    pts, normals = metrics.sample_surface(sphere.vertices, sphere.faces, 60000, 2)
    intr = Intrinsics(256, 256, 2000.0, 128.0, 128.0)
    centre = np.array([0.0, -10000.0, 0.0])
    z = -centre / np.linalg.norm(centre)
    R = np.stack([np.array([1.0, 0, 0]), np.cross(z, [1.0, 0, 0]), z])
    scene = {"R_cam_from_body": R[None], "cam_pos_body_m": centre[None], "sun_dir_body": np.array([[1.0, 0, 0]])}
    obs, seen = visibility.observed(pts, normals, scene, [0], intr, 128)
    # seen: the hemisphere facing the camera (y < 0); lit: x > 0; observed: the quarter with both
    assert seen.mean() == pytest.approx(0.5, abs=0.03)
    assert obs.mean() == pytest.approx(0.25, abs=0.03)
    assert not np.any(seen & (pts[:, 1] > 5.0))  # nothing on the far side is "seen" through the body
    # a second sphere between camera and body hides the middle of the near side
    blocker = trimesh.creation.icosphere(3, radius=30.0)
    bp, bn = metrics.sample_surface(blocker.vertices + [0, -3000.0, 0], blocker.faces, 20000, 3)
    obs2, seen2 = visibility.observed(np.vstack([pts, bp]), np.vstack([normals, bn]), scene, [0], intr, 128)
    hidden = (np.hypot(pts[:, 0], pts[:, 2]) < 20) & (pts[:, 1] < 0)
    assert hidden.any() and not seen2[: len(pts)][hidden].any()


def test_metrics_of_a_perfect_and_of_a_wrong_reconstruction():
    """A reconstruction equal to the truth scores zero error and full completeness; a shrunk one fails."""
    body = trimesh.creation.icosphere(4, radius=200.0)
    md = MeshDistance(body.vertices, body.faces)
    radius = metrics.volume_radius(body.vertices, body.faces)
    assert radius == pytest.approx(200.0, rel=0.01)
    samples, _ = metrics.sample_surface(body.vertices, body.faces, 5000, 4)
    observed = samples[:, 0] > 0
    tau = 0.01 * radius
    recon, _ = metrics.sample_surface(body.vertices, body.faces, 20000, 5)
    signed = md.signed(recon)
    good = metrics.scores(np.abs(signed), signed, md.query(samples)[0], observed, radius, tau)
    assert good["accuracy_p95_m"] < 1e-6 and good["completeness_observed"] == 1.0 and good["fscore"] == 1.0
    wrong_v = body.vertices * 0.95
    signed_w = md.signed(recon * 0.95)
    comp_w = MeshDistance(wrong_v, body.faces).query(samples)[0]
    bad = metrics.scores(np.abs(signed_w), signed_w, comp_w, observed, radius, tau)
    assert bad["accuracy_median_pct_R"] == pytest.approx(5.0, abs=0.3) and bad["bias_m"] < 0
    assert bad["completeness_observed"] < 0.05 and bad["fscore"] < 0.05


def test_far_points_get_the_nearest_vertex_within_one_edge():
    """Beyond ``exact_below`` the distance is the nearest vertex's: never below exact, at most an edge above."""
    sphere = trimesh.creation.icosphere(4, radius=100.0)
    md = MeshDistance(sphere.vertices, sphere.faces)
    P = np.random.default_rng(0).normal(size=(300, 3)) * 300
    exact = brute_force_distance(P, sphere.vertices, sphere.faces)
    fast = md.query(P, exact_below=10.0)[0]
    assert np.all(fast >= exact - 1e-9) and np.all(fast - exact <= md.edge_max)
    np.testing.assert_allclose(fast[exact < 10.0], exact[exact < 10.0], atol=1e-9)


def test_overlay_splat_shows_only_the_near_side_without_pinholes():
    """The report's z-buffer: a sphere labelled +1 on the near and -1 on the far hemisphere."""
    from pipeline.evaluate.figures import splat

    rng = np.random.default_rng(3)
    size = 120
    p = rng.standard_normal((12 * size * size, 3))  # as overlay_figure: ~20 near-side samples per footprint
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    view = np.array([1.0, 0.2, 0.1])
    label = np.sign(p @ view)
    img = splat(p, label, view, np.array([0.0, 0.0, 1.0]), size, 1.1)
    yy, xx = np.mgrid[:size, :size]
    inner = np.hypot(xx - (size - 1) / 2, yy - (size - 1) / 2) < 0.85 * (size - 1) / 2 / 1.1
    assert not np.isnan(img[inner]).any()  # no pinholes inside the disc
    assert (img[inner] == 1).all()  # the far side never shows through
    # self-test: seen from the other side the same labels read -1, so a wrong depth order would fail
    back = splat(p, label, -view, np.array([0.0, 0.0, 1.0]), size, 1.1)
    assert (back[inner] == -1).all()
