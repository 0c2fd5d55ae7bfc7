"""CCSDS OEM/AEM: read back what is written, interpolate against exact motion, and the AEM's convention.

References: exact two-body states (pipeline.scene.orbit, itself tested against Vallado) for the OEM's
Hermite interpolation; a constant-rate rotation about a fixed axis (slerp is exact for it) for the AEM;
the CCSDS A2B quaternion read as a frame transformation (Orekit/Hipparchus): a frame B turned +90 deg
about z from A has B's x along A's y.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pipeline.project.io import project_from_raw
from pipeline.scene.ccsds import (CcsdsError, aem_text, interpolate_attitude, interpolate_states, parse_aem,
                                  parse_oem)
from pipeline.scene.compute import SceneError, build_scene
from pipeline.scene.oem import oem_text
from pipeline.scene.orbit import state_from_elements
from pipeline.timescales import astropy_time, parse_epoch

EPOCH = parse_epoch("2020-01-01T00:00:00 TDB")
EL = (1.5e11, 0.3, 0.1, 1.0, 2.0, 0.5, 1.32712440018e20)


def _isot(t_s):
    time_cls = astropy_time()
    return list(time_cls(np.full(len(t_s), EPOCH.jd1), EPOCH.jd2 + np.asarray(t_s) / 86400.0, format="jd",
                         scale="tdb", precision=6).isot)


def test_oem_round_trip_and_hermite_interpolation_against_two_body_motion():
    grid = np.arange(-600.0, 601.0, 60.0)
    r, v = state_from_elements(*EL, grid)
    eph = parse_oem(oem_text("SC", _isot(grid), r, v, creation_date="2020-01-01T00:00:00"))
    assert np.allclose(eph.r_m, r, rtol=0, atol=1e-3) and np.allclose(eph.v_mps, v, rtol=0, atol=1e-9)
    t = np.linspace(-590.0, 590.0, 37)
    ri, vi = interpolate_states(eph, EPOCH.jd1, EPOCH.jd2, t)
    r_true, v_true = state_from_elements(*EL, t)
    assert np.abs(ri - r_true).max() < 2e-3  # metres (the file's 1 mm digits dominate)
    assert np.abs(vi - v_true).max() < 1e-6
    with pytest.raises(CcsdsError, match="outside"):
        interpolate_states(eph, EPOCH.jd1, EPOCH.jd2, np.array([700.0]))


def test_oem_time_scale_and_frame_checks():
    text = oem_text("SC", ["2020-01-01T00:00:00.000000"], np.ones((1, 3)) * 1e11, np.zeros((1, 3)), "2020-01-01T00:00:00")
    utc = parse_oem(text.replace("TIME_SYSTEM = TDB", "TIME_SYSTEM = UTC"))
    assert (utc.jd1[0] - EPOCH.jd1 + utc.jd2[0] - EPOCH.jd2) * 86400 == pytest.approx(69.184, abs=1e-3)
    eme = parse_oem(text.replace("REF_FRAME = ICRF", "REF_FRAME = EME2000"))
    assert "EME2000 read as ICRF" in eme.notes[0]
    for old, new, why in (("CENTER_NAME = SUN", "CENTER_NAME = EARTH", "CENTER_NAME"),
                          ("REF_FRAME = ICRF", "REF_FRAME = ITRF", "REF_FRAME"),
                          ("TIME_SYSTEM = TDB", "TIME_SYSTEM = GPS", "TIME_SYSTEM"),
                          ("CCSDS_OEM_VERS = 2.0", "", "not an OEM")):
        with pytest.raises(CcsdsError, match=why):
            parse_oem(text.replace(old, new))


def test_aem_convention_round_trip_and_slerp():
    q = [math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)]  # +90 deg about z
    text = "\n".join(["CCSDS_AEM_VERS = 1.0", "META_START", "REF_FRAME_A = ICRF", "REF_FRAME_B = SC_BODY_1",
                      "ATTITUDE_DIR = A2B", "TIME_SYSTEM = TDB", "ATTITUDE_TYPE = QUATERNION",
                      "QUATERNION_TYPE = FIRST", "META_STOP", "DATA_START",
                      "2020-01-01T00:00:00 " + " ".join(map(str, q)), "DATA_STOP", ""])
    R = interpolate_attitude(parse_aem(text), EPOCH.jd1, EPOCH.jd2, np.zeros(1))[0]
    assert np.allclose(R @ [0.0, 1.0, 0.0], [1.0, 0.0, 0.0])  # A's y is B's x
    last = text.replace("QUATERNION_TYPE = FIRST", "QUATERNION_TYPE = LAST").replace(
        " ".join(map(str, q)), " ".join(map(str, q[1:] + q[:1])))
    assert np.allclose(interpolate_attitude(parse_aem(last), EPOCH.jd1, EPOCH.jd2, np.zeros(1))[0], R)
    b2a = text.replace("A2B", "B2A")
    assert np.allclose(interpolate_attitude(parse_aem(b2a), EPOCH.jd1, EPOCH.jd2, np.zeros(1))[0], R.T)
    # constant-rate spin about a fixed axis: written every 10 s, read and slerped in between
    axis = np.array([0.3, -0.5, 0.81]) / np.linalg.norm([0.3, -0.5, 0.81])
    rate = 0.02
    grid = np.arange(0.0, 101.0, 10.0)
    Rs = np.array([Rotation.from_rotvec(axis * rate * t).as_matrix().T for t in grid])
    att = parse_aem(aem_text("SC", "CAMERA", _isot(grid), Rs, "2020-01-01T00:00:00"))
    t = np.array([3.0, 47.5, 99.0])
    got = interpolate_attitude(att, EPOCH.jd1, EPOCH.jd2, t)
    want = np.array([Rotation.from_rotvec(axis * rate * x).as_matrix().T for x in t])
    assert np.abs(got - want).max() < 1e-9
    with pytest.raises(CcsdsError, match="unit quaternion"):
        parse_aem(text.replace(" ".join(map(str, q)), "1 1 0 0"))


def _files(tmp_path, with_aem: bool):
    grid = np.arange(-30.0, 31.0, 5.0)
    body_r, body_v = state_from_elements(*EL, grid)
    u = np.array([0.0, 1.0, 0.0])
    rel = np.array([5e3, 0.0, 0.0]) + np.outer(grid, 1e3 * u)
    (tmp_path / "body.oem").write_text(oem_text("BODY", _isot(grid), body_r, body_v, "2020-01-01T00:00:00"))
    (tmp_path / "sc.oem").write_text(oem_text("SC", _isot(grid), body_r + rel, body_v + 1e3 * u, "2020-01-01T00:00:00"))
    if with_aem:  # a camera (opencv axes) with its boresight along -x ICRF, fixed
        R = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])
        (tmp_path / "cam.aem").write_text(aem_text("SC", "CAMERA", _isot(grid), np.repeat(R[None], grid.size, 0),
                                                   "2020-01-01T00:00:00"))
    return rel


def _oem_project(tmp_path, **scene):
    raw = {"schema_version": 1, "body": {"name": "b", "diameter": "500 m"},
           "scene": {"kind": "oem", "epoch": "2020-01-01T00:00:00 TDB", "sc_oem": "sc.oem", "body_oem": "body.oem",
                     **scene},
           "sampling": {"duration": "40 s", "frames": 5},
           "instrument": {"width": 64, "height": 48, "pixel_pitch": "10 um", "focal_length": "100 mm",
                          "aperture": "2 cm"}, "reconstruction": {"enabled": False}}
    return project_from_raw(raw, tmp_path / "p.sispo")


def test_an_oem_scene_reads_its_files(tmp_path):
    _files(tmp_path, with_aem=True)
    table = build_scene(_oem_project(tmp_path).model, tmp_path)
    a = table.arrays
    t = np.linspace(-20.0, 20.0, 5)
    assert np.allclose(a["t_s"], t)
    assert np.allclose(a["rel_r_m"], np.array([5e3, 0.0, 0.0]) + np.outer(t, [0.0, 1e3, 0.0]), atol=1e-3)
    assert np.allclose(a["R_cam_from_icrf"][2][2], [-1.0, 0.0, 0.0])  # pointed at the body (boresight -x)
    a2 = build_scene(_oem_project(tmp_path, camera_aem="cam.aem").model, tmp_path).arrays
    assert np.allclose(a2["R_cam_from_icrf"], [[[0, 1, 0], [0, 0, -1], [-1, 0, 0]]] * 5, atol=1e-12)
    with pytest.raises(SceneError, match="outside"):
        build_scene(_oem_project(tmp_path).model.model_copy(
            update={"sampling": _oem_project(tmp_path).model.sampling.model_copy(update={"duration": 100.0})}),
            tmp_path)
    with pytest.raises(SceneError, match="cannot read"):
        build_scene(_oem_project(tmp_path, body_aem="missing.aem").model, tmp_path)


def test_every_example_validates_and_the_oem_example_matches_its_source(capsys):
    from pipeline import cli
    from pipeline.project import load_project

    from conftest import EXAMPLES, assert_scene_matches_quick

    for path in sorted(EXAMPLES.glob("*.sispo")):
        assert cli.main(["validate", str(path)]) == 0, path
    capsys.readouterr()
    oem = load_project(EXAMPLES / "oem_flyby.sispo")
    # the AEM is slerped between 0.25 s attitudes
    assert_scene_matches_quick(build_scene(oem.model, oem.directory).arrays, arcsec=3.0)
