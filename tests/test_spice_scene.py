"""SPICE scenes: kernels built here with spiceypy's writers (SPK type 9, CK type 3, an SCLK and a frames
kernel, a meta-kernel), read back by the scene; references are the states and rotations written.
"""

from __future__ import annotations


import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pipeline.project import ProjectError
from pipeline.project.io import project_from_raw
from pipeline.scene.compute import SceneError, build_scene
from pipeline.scene.orbit import state_from_elements
from pipeline.scene.spice import et_of
from pipeline.timescales import parse_epoch

from conftest import EXAMPLES, assert_scene_matches_quick

spiceypy = pytest.importorskip("spiceypy")

EPOCH = parse_epoch("2020-01-01T00:00:00 TDB")
EL = (1.5e11, 0.3, 0.1, 1.0, 2.0, 0.5, 1.32712440018e20)
# the example's own SCLK and frames kernels (one text for both): the tests write the SPK and CK around them
SCLK = (EXAMPLES / "spice_flyby.tsc").read_text()
FK = (EXAMPLES / "spice_flyby.tf").read_text()
AXIS = np.array([0.2, 0.5, -0.8]) / np.linalg.norm([0.2, 0.5, -0.8])
RATE = 0.01  # rad/s


def _camera(t):  # v_cam = C v_J2000: a frame turning about AXIS
    return Rotation.from_rotvec(AXIS * (0.4 + RATE * t)).as_matrix().T


def _states(t):
    body_r, body_v = state_from_elements(*EL, t)
    rel = np.array([5e3, 0.0, 0.0]) + np.outer(t, [0.0, 1e3, 0.0])
    return body_r + rel, body_v + [0.0, 1e3, 0.0], body_r, body_v


@pytest.fixture
def kernels(tmp_path):
    spiceypy.kclear()
    grid = np.arange(-60.0, 61.0, 5.0)
    et = et_of(np.full_like(grid, EPOCH.jd1), EPOCH.jd2 + grid / 86400.0)
    sc_r, sc_v, body_r, body_v = _states(grid)
    sub = tmp_path / "kernels"
    sub.mkdir()
    spk = sub / "scene.bsp"
    handle = spiceypy.spkopn(str(spk), "SISPO test", 0)
    for naif, r, v in ((-999, sc_r, sc_v), (2000001, body_r, body_v)):
        states = np.hstack([r, v]) / 1e3
        spiceypy.spkw09(handle, naif, 10, "J2000", et[0], et[-1], "test", 7, len(et), states.tolist(), et.tolist())
    spiceypy.spkcls(handle)
    (sub / "sc.tsc").write_text(SCLK)
    (sub / "sc.tf").write_text(FK)
    spiceypy.furnsh(str(sub / "sc.tsc"))
    ticks = [spiceypy.sce2c(-999, float(e)) for e in et]
    quats = [spiceypy.m2q(np.ascontiguousarray(_camera(t))).tolist() for t in grid]
    ck = sub / "camera.bc"
    handle = spiceypy.ckopn(str(ck), "SISPO test", 0)
    spiceypy.ckw03(handle, ticks[0], ticks[-1], -999100, "J2000", False, "camera", len(ticks), ticks, quats,
                   np.zeros((len(ticks), 3)).tolist(), 1, [ticks[0]])
    spiceypy.ckcls(handle)
    spiceypy.kclear()
    (tmp_path / "scene.tm").write_text("KPL/MK\n\\begindata\nPATH_VALUES = ( 'kernels' )\nPATH_SYMBOLS = ( 'K' )\n"
                                       "KERNELS_TO_LOAD = ( '$K/scene.bsp' '$K/sc.tsc' '$K/sc.tf' '$K/camera.bc' )\n"
                                       "\\begintext\n")
    return tmp_path


def _project(folder, **scene):
    raw = {"schema_version": 1, "body": {"name": "b", "diameter": "500 m"},
           "scene": {"kind": "spice", "epoch": "2020-01-01T00:00:00 TDB", "spice_kernels": ["scene.tm"],
                     "spice_sc": "-999", "spice_body": "2000001", **scene},
           "sampling": {"duration": "40 s", "frames": 5},
           "instrument": {"width": 64, "height": 48, "pixel_pitch": "10 um", "focal_length": "100 mm",
                          "aperture": "2 cm"}, "reconstruction": {"enabled": False}}
    return project_from_raw(raw, folder / "p.sispo")


def test_spk_states_and_ck_attitude_from_a_meta_kernel(kernels):
    t = np.linspace(-20.0, 20.0, 5)
    a = build_scene(_project(kernels).model, kernels).arrays
    sc_r, _, body_r, _ = _states(t)
    assert np.abs(a["sc_r_m"] - sc_r).max() < 1e-3 and np.abs(a["rel_r_m"] - (sc_r - body_r)).max() < 1e-3
    assert np.allclose(a["R_cam_from_icrf"][2][2], [-1.0, 0.0, 0.0])  # no camera frame: pointed at the body
    b = build_scene(_project(kernels, spice_camera_frame="SC_CAMERA").model, kernels).arrays
    for k, tk in enumerate(t):
        assert np.abs(b["R_cam_from_icrf"][k] - _camera(tk)).max() < 1e-9
    assert spiceypy.ktotal("ALL") == 0  # the global kernel pool is left empty


def test_spice_errors_are_one_line_scene_errors(kernels):
    with pytest.raises(SceneError, match="SPICE"):
        build_scene(_project(kernels, spice_sc="-12345").model, kernels)
    (kernels / "bad.tm").write_text("KPL/MK\n\\begindata\nKERNELS_TO_LOAD = ( '/etc/passwd' )\n\\begintext\n")
    with pytest.raises(SceneError, match="inside the project folder"):
        build_scene(_project(kernels, spice_kernels=["bad.tm"]).model, kernels)
    with pytest.raises(ProjectError, match="inside the project folder"):
        _project(kernels, spice_kernels=["../x.bsp"])
    with pytest.raises(ProjectError, match="spice_sc: required"):
        _project(kernels, spice_sc=None)


def test_the_spice_example_matches_its_source():
    from pipeline.project import load_project

    spice = load_project(EXAMPLES / "spice_flyby.sispo")
    # CK type 3 interpolates between 0.25 s attitudes
    assert_scene_matches_quick(build_scene(spice.model, spice.directory).arrays, arcsec=3.0)
