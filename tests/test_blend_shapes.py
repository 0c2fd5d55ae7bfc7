"""Shapes from .blend files: read through Blender in a worker, world transform and modifiers applied.

The .blend file is built here by Blender itself (in a subprocess, as the reader runs): a UV sphere
``Rock`` with a non-uniform scale, a rotation and a translation under a transformed parent empty; a
cube ``Smooth`` with one level of subdivision surface; a camera ``Cam``. The expected world
positions are computed independently in numpy from those transforms.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from pipeline import cli
from pipeline.project import load_project
from pipeline.scene.blend import BlendError, read_blend_mesh
from pipeline.scene.shapes import TruthShape, build_truth, load_shape, write_ply
from pipeline.stage import compute_key
from pipeline.stages.scene import SceneStage

from conftest import replace_line

ROCK_LOCATION = (10.0, -2.0, 3.0)
ROCK_EULER_XYZ = (0.3, 0.5, 1.1)  # rad
ROCK_SCALE = (2.0, 1.0, 0.5)
PARENT_LOCATION = (0.0, 5.0, 0.0)
PARENT_EULER_XYZ = (0.0, 0.0, 0.7)

BUILD = textwrap.dedent(f"""
    import sys, bpy
    bpy.ops.wm.read_factory_settings(use_empty=True)
    parent = bpy.data.objects.new("Frame", None)
    bpy.context.scene.collection.objects.link(parent)
    parent.location, parent.rotation_euler = {PARENT_LOCATION}, {PARENT_EULER_XYZ}
    bpy.ops.mesh.primitive_uv_sphere_add(segments=16, ring_count=8, radius=1.0)
    rock = bpy.context.active_object
    rock.name = "Rock"
    rock.location, rock.rotation_euler, rock.scale = {ROCK_LOCATION}, {ROCK_EULER_XYZ}, {ROCK_SCALE}
    rock.parent = parent  # matrix_parent_inverse stays identity: world = parent @ local
    bpy.ops.mesh.primitive_cube_add(size=2.0, location=(0.0, 0.0, -20.0))
    cube = bpy.context.active_object
    cube.name = "Smooth"
    sub = cube.modifiers.new("sub", "SUBSURF")
    sub.levels = sub.render_levels = 1
    bpy.ops.object.camera_add()
    bpy.context.active_object.name = "Cam"
    bpy.ops.wm.save_as_mainfile(filepath=sys.argv[-1])
""")


def euler_xyz(rx: float, ry: float, rz: float) -> np.ndarray:
    """Blender's XYZ Euler rotation: R = Rz Ry Rx."""
    cx, sx, cy, sy, cz, sz = math.cos(rx), math.sin(rx), math.cos(ry), math.sin(ry), math.cos(rz), math.sin(rz)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def rock_world() -> tuple[np.ndarray, np.ndarray]:
    """Linear part and translation of Rock's world matrix (parent @ T R S)."""
    Rp = euler_xyz(*PARENT_EULER_XYZ)
    A_local = euler_xyz(*ROCK_EULER_XYZ) @ np.diag(ROCK_SCALE)
    return Rp @ A_local, Rp @ np.array(ROCK_LOCATION) + np.array(PARENT_LOCATION)


@pytest.fixture(scope="module")
def blend_file(tmp_path_factory):
    folder = tmp_path_factory.mktemp("blend")
    script, path = folder / "build.py", folder / "rock.blend"
    script.write_text(BUILD)
    subprocess.run([sys.executable, str(script), str(path)], check=True, capture_output=True, timeout=300,
                   env=dict(os.environ, PYTHONPATH=""))
    return path


def test_reads_world_vertices_of_a_transformed_parented_object(blend_file):
    vertices, faces = read_blend_mesh(blend_file, "Rock")
    # UV sphere, 16 segments x 8 rings: 16*7 + 2 vertices; 16*6 quads (2 triangles each) + 2*16 pole triangles
    assert vertices.shape == (114, 3) and faces.shape == (224, 3)
    A, t = rock_world()
    local = np.linalg.solve(A, (vertices - t).T).T
    # every vertex back in the object's frame lies on the unit sphere (float32 storage: 1e-6)
    np.testing.assert_allclose(np.linalg.norm(local, axis=1), 1.0, atol=1e-6)
    # the poles (0, 0, +-1) land where the transform puts them, to float32 precision of |v| ~ 15
    for pole in (A @ [0, 0, 1] + t, A @ [0, 0, -1] + t):
        assert np.linalg.norm(vertices - pole, axis=1).min() < 1e-5
    assert np.isfinite(vertices).all() and faces.min() == 0 and faces.max() == 113


def test_modifiers_are_applied(blend_file):
    vertices, faces = read_blend_mesh(blend_file, "Smooth")
    # one Catmull-Clark level on a cube: 8 + 12 edge + 6 face points, 24 quads -> 48 triangles
    assert vertices.shape == (26, 3) and faces.shape == (48, 3)
    np.testing.assert_allclose(vertices.mean(axis=0), [0.0, 0.0, -20.0], atol=1e-5)
    assert np.abs(vertices[:, :2]).max() < 1.0  # the smoothed cube shrinks inside the 2 m cube


@pytest.mark.parametrize("name,why", [("Rok", "no object 'Rok' in the file; its mesh objects: 'Rock', 'Smooth'"),
                                      ("Cam", "object 'Cam' is not a mesh (it is a camera)"),
                                      ("Frame", "object 'Frame' is not a mesh (it is an empty)")])
def test_reader_errors_name_the_mesh_objects(blend_file, name, why):
    with pytest.raises(BlendError, match="^rock.blend: ") as info:
        read_blend_mesh(blend_file, name)
    assert why in str(info.value) and "\n" not in str(info.value)


def blend_project(quick_copy, blend_file, obj: str | None):
    shutil.copy(blend_file, quick_copy.parent / "rock.blend")
    line = 'shape = "file"\nshape_file = "rock.blend"' + (f'\nshape_object = "{obj}"' if obj else "")
    return replace_line(quick_copy, 'shape = "procedural"', line)


def test_truth_shape_keeps_the_world_orientation_and_the_key_rules(quick_copy, blend_file):
    project = load_project(blend_project(quick_copy, blend_file, "Rock"))
    body = project.model.body
    truth = build_truth(body, project.directory, gsd_at_ca_m=1.0)
    assert len(truth.faces) == 224 and "rock.blend object 'Rock'" in truth.notes[0]
    assert 2.0 * truth.volume_equivalent_radius == pytest.approx(body.diameter, rel=1e-9)
    # centred and scaled like any OBJ; the long axis is the world image of the local x axis (scale 2)
    v = truth.vertices - truth.vertices.mean(axis=0)
    long_axis = np.linalg.eigh(v.T @ v)[1][:, -1]
    A, _ = rock_world()
    expected = A[:, 0] / np.linalg.norm(A[:, 0])
    assert abs(long_axis @ expected) > 1 - 1e-3
    # key: the file's content and the object, never the file's name
    key_rock = compute_key(SceneStage(), project, {})
    replace_line(quick_copy, 'shape_object = "Rock"', 'shape_object = "Smooth"')
    assert compute_key(SceneStage(), load_project(quick_copy), {}) != key_rock
    replace_line(quick_copy, 'shape_object = "Smooth"', 'shape_object = "Rock"')
    (quick_copy.parent / "rock.blend").rename(quick_copy.parent / "other.blend")
    replace_line(quick_copy, 'shape_file = "rock.blend"', 'shape_file = "other.blend"')
    assert compute_key(SceneStage(), load_project(quick_copy), {}) == key_rock


def test_a_project_without_shape_object_keeps_its_keys(quick_copy):
    params = SceneStage().params(load_project(quick_copy).model)
    assert "shape_object" not in params["body"]


@pytest.mark.parametrize("obj,field,why", [
    ("Rok", "body.shape_object", "its mesh objects: 'Rock', 'Smooth'"),
    ("Cam", "body.shape_object", "is not a mesh (it is a camera)"),
    (None, "body.shape_object", "no object name given; its mesh objects: 'Rock', 'Smooth'"),
])
def test_bad_blend_object_exits_2_with_one_line(quick_copy, blend_file, tmp_path, capsys, obj, field, why):
    blend_project(quick_copy, blend_file, obj)
    code = cli.main(["--batch", str(quick_copy), "--cache", str(tmp_path / "c"), "-q"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert field in err[0] and why in err[0] and "Traceback" not in err[0], err[0]
    assert not (tmp_path / "c").exists()


def test_not_a_blend_file_exits_2_without_starting_blender(quick_copy, tmp_path, capsys):
    (quick_copy.parent / "rock.blend").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")  # an OBJ, misnamed
    replace_line(quick_copy, 'shape = "procedural"', 'shape = "file"\nshape_file = "rock.blend"\nshape_object = "Rock"')
    code = cli.main(["--batch", str(quick_copy), "--cache", str(tmp_path / "c"), "-q"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert "body.shape_file" in err[0] and "not a .blend file" in err[0], err[0]


def test_shape_object_only_for_blend_files(quick_copy, tmp_path, capsys):
    (quick_copy.parent / "a.obj").write_text("v 0 0 0\n")
    replace_line(quick_copy, 'shape = "procedural"', 'shape = "file"\nshape_file = "a.obj"\nshape_object = "Rock"')
    code = cli.main(["--batch", str(quick_copy), "--cache", str(tmp_path / "c"), "-q"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "only for a .blend" in err[0], err


def test_scene_stage_writes_the_same_truth_mesh_as_for_the_same_mesh_in_a_ply(quick_copy, blend_file, tmp_path):
    """The .blend path ends where an ordinary mesh file's does: the same truth.ply, byte for byte."""
    project = load_project(blend_project(quick_copy, blend_file, "Rock"))
    assert cli.main(["--batch", str(quick_copy), "--stages", "scene", "--cache", str(tmp_path / "c"),
                     "--out", str(tmp_path / "out"), "-q"]) == 0
    produced = (tmp_path / "out" / "stages" / "scene" / "truth.ply").read_bytes()
    vertices, faces = read_blend_mesh(blend_file, "Rock")  # the world mesh, written as an ordinary file
    write_ply(TruthShape(vertices, faces, []), tmp_path / "rock.ply")
    body = project.model.body
    write_ply(load_shape(tmp_path / "rock.ply", 1000.0 if body.shape_unit == "km" else 1.0, body.diameter),
              tmp_path / "expected.ply")
    assert produced == (tmp_path / "expected.ply").read_bytes()
