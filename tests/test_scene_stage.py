"""The scene stage as a whole: files, OEM export, pointing errors, stars per frame, truth reuse."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from pipeline.batch import run_batch
from pipeline.project import load_project
from pipeline.scene.pointing import pointing_errors, rotation_from_vector

from conftest import replace_line


def _scene(project_path, cache, out):
    outcome = run_batch(project_path, cache_dir=cache, out_dir=out, stages=["scene"])
    assert outcome.status == "ok", outcome.runs[0].error
    return outcome.runs[0].records[0], out / "stages" / "scene"


def test_scene_files_and_oem(quick_copy, tmp_path):
    rec, folder = _scene(quick_copy, tmp_path / "c", tmp_path / "o")
    for name in ("frames.npz", "frames.csv", "truth.ply", "stars.npz", "trajectory.oem", "attitude.aem", "scene.json"):
        assert (folder / name).is_file(), name
    from pipeline.scene.ccsds import interpolate_attitude, parse_aem

    att = parse_aem((folder / "attitude.aem").read_text())
    frames_ = np.load(folder / "frames.npz")
    back = interpolate_attitude(att, frames_["tdb_jd1"][0], frames_["tdb_jd2"][0],
                                (frames_["tdb_jd2"] - frames_["tdb_jd2"][0]) * 86400.0)
    assert np.abs(back - frames_["R_cam_from_icrf"]).max() < 1e-7  # as written (epochs to 1 us, slew 0.05 rad/s)
    oem = (folder / "trajectory.oem").read_text().splitlines()
    assert oem[0] == "CCSDS_OEM_VERS = 2.0" and "REF_FRAME = ICRF" in oem and "TIME_SYSTEM = TDB" in oem
    data_lines = oem[oem.index("META_STOP") + 2:]
    assert len(data_lines) == 40
    frames = np.load(folder / "frames.npz")
    first = np.array(data_lines[0].split()[1:], dtype=float)
    np.testing.assert_allclose(first[:3] * 1e3, frames["sc_r_m"][0], rtol=0, atol=1e-3)  # written to 1 um
    assert data_lines[0].split()[0] == "2017-08-15T11:59:40.000000"
    csv = (folder / "frames.csv").read_text().splitlines()
    assert csv[0].startswith("frame,t_s,tdb_jd,utc") and "2017-08-15T11:58:30.8" in csv[1]  # UTC = TDB - 69.18 s
    stars = np.load(folder / "stars.npz")
    assert set(np.unique(stars["frame"])) == set(range(40))
    assert np.all((stars["u"] >= 0) & (stars["u"] < 320) & (stars["v"] >= 0) & (stars["v"] < 256))
    facts = json.loads((folder / "scene.json").read_text())["facts"]
    assert facts["truth_faces"] == 327_680 and 5 < facts["limiting_magnitude_v"] < 10


def test_truth_mesh_reused_when_only_the_encounter_changes(quick_copy, tmp_path):
    _scene(quick_copy, tmp_path / "c", tmp_path / "o")
    first = (tmp_path / "o" / "stages" / "scene" / "truth.ply").stat().st_ino
    replace_line(quick_copy, 'speed = "1 km/s"', 'speed = "1.1 km/s"')
    rec, folder = _scene(quick_copy, tmp_path / "c", tmp_path / "o")
    assert not rec.cache_hit
    assert (folder / "truth.ply").stat().st_ino == first  # the same cache file, hard-linked again


def test_pointing_errors_are_seeded_and_move_the_body():
    class P:
        bias_x, bias_y, random_sigma, jitter_rate, seed = 0.0, math.radians(10 / 3600), math.radians(2 / 3600), 1e-4, 5

    a, ja = pointing_errors(100, P)
    b, jb = pointing_errors(100, P)
    np.testing.assert_array_equal(a, b)
    assert np.mean(a[:, 1]) == pytest.approx(P.bias_y, abs=4 * P.random_sigma / 10)
    assert np.std(a[:, 0]) == pytest.approx(P.random_sigma, rel=0.2)
    np.testing.assert_allclose(np.linalg.norm(ja, axis=1), 1e-4)
    R = rotation_from_vector(np.array([0.0, 1e-3, 0.0]))
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-15)
    # rotating the camera about +y by +theta moves a boresight target to -x in the image
    target_cam = R.T @ np.array([0.0, 0.0, 1.0])
    assert target_cam[0] == pytest.approx(-math.sin(1e-3))


def test_bias_shifts_the_body_in_the_image(quick_copy):
    project = load_project(quick_copy).with_changes({"pointing.bias_y": "100 arcsec"})
    from pipeline.scene.compute import build_scene

    a = build_scene(project.model).arrays
    body_cam = np.einsum("nij,nj->ni", a["R_cam_from_icrf"], -a["rel_r_m"])
    f_px = project.model.instrument.focal_length / project.model.instrument.pixel_pitch
    u_offset = f_px * body_cam[:, 0] / body_cam[:, 2]
    np.testing.assert_allclose(u_offset, -f_px * math.tan(math.radians(100 / 3600)), rtol=1e-9)


def test_long_exposure_warns_or_adds_a_faint_population(quick_copy, tmp_path):
    replace_line(quick_copy, 'exposure = "1 ms"', 'exposure = "2 s"')
    rec, folder = _scene(quick_copy, tmp_path / "c", tmp_path / "o")
    facts = rec.entry.result
    assert facts["limiting_magnitude_v"] > 10 and any("catalogue limit" in w for w in facts["warnings"])
    replace_line(quick_copy, "[output]", "[stars]\nfaint_population = true\n\n[output]")
    rec, folder = _scene(quick_copy, tmp_path / "c", tmp_path / "o2")
    stars = np.load(folder / "stars.npz")
    synthetic = stars["source_id"] < -10**14
    assert synthetic.any() and np.all(np.isnan(stars["g"][synthetic]))
    assert stars["v_mag"][synthetic].min() >= 10 and stars["v_mag"][synthetic].max() <= facts["limiting_magnitude_v"]
    # counts grow with magnitude: more synthetic stars in the faintest magnitude than in 10-11
    v = stars["v_mag"][synthetic]
    assert np.sum(v > facts["limiting_magnitude_v"] - 1) > np.sum(v < 11)
    # fixed on the sky: the same synthetic star keeps its identity from frame to frame
    ids0 = set(stars["source_id"][synthetic & (stars["frame"] == 0)].tolist())
    ids1 = set(stars["source_id"][synthetic & (stars["frame"] == 1)].tolist())
    assert len(ids0 & ids1) > 0.5 * min(len(ids0), len(ids1))
