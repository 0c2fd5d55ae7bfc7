"""The three scores (pipeline/evaluate/scores.py): mission (no truth fit), shape (rigid truth fit), bound.

Cases with known answers: an inward sag the mission score must show and the shape score mostly hides
(the issue's case: a 22 m sag hidden by the truth fit); a moved copy of the truth with exact cameras,
zero in both; a mirror image flagged; how the scored model was chosen.
"""

from __future__ import annotations

import numpy as np
import pytest

trimesh = pytest.importorskip("trimesh")

from pipeline.evaluate import align, metrics, scores  # noqa: E402
from pipeline.evaluate.distance import MeshDistance  # noqa: E402
from pipeline.evaluate.figures import vertex_normals  # noqa: E402
from pipeline.evaluate.tracks import mirror_check  # noqa: E402

from conftest import look_at_origin  # noqa: E402

RADIUS = 400.0


def _rot(axis, angle):
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(np.asarray(axis, float) / np.linalg.norm(axis) * angle).as_matrix()


def _flyby(n=12):
    """Cameras on a straight line 6 km from the body (y < 0), all looking at the origin."""
    centres = np.stack([np.linspace(-3000, 3000, n), np.full(n, -6000.0), np.full(n, 500.0)], axis=1)
    return look_at_origin(centres), centres


@pytest.fixture(scope="module")
def body():
    """An ellipsoid (semi-axes 400, 360, 320 m), its exact distance, samples and the camera-facing half."""
    mesh = trimesh.creation.icosphere(5, radius=1.0)
    v = mesh.vertices * [RADIUS, 0.9 * RADIUS, 0.8 * RADIUS]
    f = np.asarray(mesh.faces)
    samples, normals = metrics.sample_surface(v, f, 20000, 1)
    observed = normals @ np.array([0.0, -1.0, 0.0]) > 0.2
    radius = metrics.volume_radius(v, f)
    return v, f, MeshDistance(v, f), samples, observed, radius


# a model frame: x_model = A^T (x_body - T) / s, cameras moved the same way
S, A, T = 0.37, _rot([0.3, -1.0, 2.0], 1.1), np.array([150.0, -70.0, 110.0])


def _to_model(x_body):
    return (x_body - T) @ A / S


def _measure(verts, faces, body):
    _, _, truth, samples, observed, radius = body
    return scores.measure(verts, faces, truth, samples, observed, radius, 0.01 * radius, 20000, 3)


def _cap(v, f, cos_min):
    """The faces of the camera-facing cap (normals within acos(cos_min) of -y), re-indexed."""
    dirs = v / np.linalg.norm(v, axis=1, keepdims=True)
    keep_v = dirs @ np.array([0.0, -1.0, 0.0]) > cos_min
    faces = f[keep_v[f].all(axis=1)]
    used, inverse = np.unique(faces, return_inverse=True)
    return used, inverse.reshape(faces.shape)


def test_an_inward_sag_counts_in_the_mission_score_and_the_shape_fit_mostly_hides_it(body):
    """The camera-facing cap shrunk 20 m along its normals, cameras exact: mission median ~20 m; the
    rigid truth fit moves the cap ~20 m outward and leaves a fraction of it (the issue's hidden sag)."""
    v, f, truth, _, _, radius = body
    used, faces = _cap(v, f, 0.7)
    sagged = v[used] - 20.0 * vertex_normals(v, f)[used]
    R_body, c_body = _flyby()
    R_model, c_model = R_body @ A, _to_model(c_body)  # the model's own cameras, exact up to the similarity
    mission = scores.mission_placement(R_model, c_model, R_body, c_body)
    placed = align.apply(*mission, _to_model(sagged))
    m_mission, signed = _measure(placed, faces, body)
    assert m_mission["accuracy_median_m"] == pytest.approx(20.0, abs=1.5)
    assert m_mission["bias_m"] < -15.0  # inside the truth
    rs, _ = metrics.sample_surface(placed, faces, 20000, 4)
    dR, dt, fit = scores.shape_fit(rs, truth, radius)
    m_shape, _ = _measure(placed @ dR.T + dt, faces, body)
    assert m_shape["accuracy_median_m"] < 0.4 * m_mission["accuracy_median_m"]
    assert 12.0 < fit["shift_m"] < 30.0 and fit["rotation_deg"] < 0.5  # the fit moved it outward
    assert (dR @ placed.mean(axis=0) + dt - placed.mean(axis=0))[1] < -10.0  # towards the cameras (-y)
    # self-test: without the sag the same cap scores ~0 in both
    m_clean, _ = _measure(align.apply(*mission, _to_model(v[used])), faces, body)
    assert m_clean["accuracy_median_m"] < 0.5


def test_a_moved_copy_of_the_truth_with_exact_cameras_scores_zero_in_both(body):
    v, f, truth, _, _, radius = body
    R_body, c_body = _flyby()
    mission = scores.mission_placement(R_body @ A, _to_model(c_body), R_body, c_body)
    assert mission[0] == pytest.approx(S, rel=1e-9)
    placed = align.apply(*mission, _to_model(v))
    m_mission, _ = _measure(placed, f, body)
    assert m_mission["accuracy_p95_m"] < 1e-6 and m_mission["fscore"] == 1.0 and m_mission["fscore_all"] == 1.0
    rs, _ = metrics.sample_surface(placed, f, 20000, 5)
    dR, dt, fit = scores.shape_fit(rs, truth, radius)
    m_shape, _ = _measure(placed @ dR.T + dt, f, body)
    assert m_shape["accuracy_p95_m"] < 0.05 and fit["shift_m"] < 0.05 and fit["rotation_deg"] < 0.01
    # self-test: the same surface (as points) 30 m off scores 30 m in the mission score, ~0 after the fit
    off = rs[:4000] + [0.0, 0.0, 30.0]
    assert _measure(off, None, body)[0]["accuracy_median_m"] > 10.0
    dR, dt, fit = scores.shape_fit(off, truth, radius)
    assert _measure(off @ dR.T + dt, None, body)[0]["accuracy_median_m"] < 0.5
    assert fit["shift_m"] == pytest.approx(30.0, abs=1.0)


def test_fscore_over_the_whole_surface_counts_the_unobserved_half(body):
    """The truth's observed half reconstructed exactly: F observed 1, F whole surface from ~half recall."""
    v, f, _, samples, observed, _ = body
    used, faces = _cap(v, f, 0.2)
    m, _ = _measure(v[used], faces, body)
    recall_all = m["completeness_all"]
    assert m["fscore"] == pytest.approx(1.0, abs=0.01) and 0.3 < recall_all < 0.6
    assert m["fscore_all"] == pytest.approx(2 * recall_all / (1 + recall_all), abs=0.01)
    assert m["observed_fraction"] == pytest.approx(observed.mean())


def test_a_mirror_image_is_flagged_and_a_proper_copy_is_not(body):
    """Corresponding points of a reflected (depth-reversed) copy fit far better with a reflection."""
    _, _, _, samples, observed, _ = body
    b = samples[observed][:2000]
    proper = _to_model(b)
    mirrored = _to_model(b * [1.0, -1.0, 1.0])  # depth (y, towards the cameras) reversed
    rng = np.random.default_rng(0)
    noise = rng.normal(scale=0.5 / S, size=proper.shape)
    assert not mirror_check(proper + noise, b)["mirrored"]
    check = mirror_check(mirrored + noise, b)
    assert check["mirrored"] and check["mirror_residual_median_m"] < 0.5 * check["residual_median_m"]


def _cand(name, kind, status="ok", shading=0.5, folder=None):
    return {"name": name, "kind": kind, "status": status, "note": "" if status == "ok" else "no model",
            "extra": {"shading_correlation": shading}, "folder": folder or f"candidates/{name}"}


def test_the_choice_says_when_the_bound_is_all_there_is():
    """Both SfM models mirror images: the exact known poses are scored, and the choice says so."""
    cands = [_cand("incremental", "sfm", shading=-0.4), _cand("global", "sfm", status="failed"),
             _cand("known_poses", "reference")]
    how = scores.choice(cands, "known_poses", "candidates/known_poses", {"incremental": True})
    assert how["scored_model"] == scores.BOUND
    assert how["how"].startswith("fallback: every SfM model was rejected (")
    assert "mirror image" in how["how"] and scores.BOUND_LABEL in how["how"]
    assert set(how["rejected"]) == {"incremental", "global"}
    # known poses with simulated errors are not the bound
    how = scores.choice(cands, "known_poses", "reference", {})
    assert how["scored_model"] == "reference" and scores.BOUND_LABEL not in how["how"]
    # the only mapper
    alone = scores.choice([_cand("known_poses", "reference")], "known_poses", "candidates/known_poses", {})
    assert alone["scored_model"] == scores.BOUND and alone["how"].startswith("the only mapper is known_poses")


def test_the_choice_of_an_sfm_model_and_a_mirror_flag_on_it():
    cands = [_cand("incremental", "sfm"), _cand("prior", "sfm", shading=-0.1), _cand("known_poses", "reference")]
    how = scores.choice(cands, "incremental", "candidates/known_poses", {})
    assert how["scored_model"] == scores.MISSION and not how["mirrored"]
    assert how["how"].startswith("chosen by observable quality") and "prior: mirror image" in how["how"]
    flagged = scores.choice(cands, "incremental", "candidates/known_poses", {"incremental": True})
    assert flagged["mirrored"] and "incremental itself is flagged as a mirror image" in flagged["how"]
