"""Physical sanity, confined inputs and meshes users have (issue #14, items 6-8): exit 2 naming the field,
through the real command line."""

from __future__ import annotations

import io
import os
from contextlib import redirect_stderr, redirect_stdout

import numpy as np
import pytest

from pipeline import cli

from conftest import replace_line


def _validate(path) -> tuple[int, str]:
    err = io.StringIO()
    with redirect_stderr(err), redirect_stdout(io.StringIO()):
        try:
            code = cli.main(["validate", str(path)])
        except SystemExit as exc:
            code = exc.code
    assert "Traceback" not in err.getvalue()
    lines = [line for line in err.getvalue().splitlines() if line.strip()]
    assert len(lines) <= 1, err.getvalue()
    return code, lines[0] if lines else ""


ABSURD = [  # (old line, new line, field named, words of the reason)
    ('distance = "20 km"', 'distance = "1e300 km"', "encounter.distance", "closest approach"),
    ('distance = "20 km"', 'distance = "0.2 km"', "encounter.distance", "inside the body"),
    ('focal_length = "50 mm"', 'focal_length = "1e-320 mm"', "instrument.focal_length", "focal length"),
    ('a = "1.644641475071416 au"', 'a = "1e-320 au"', "orbit.a", "heliocentric orbit"),
    ('duration = "40 s"', 'duration = "1e308 s"', "sampling.duration", "10 years"),
    ('speed = "', 'speed = "1e200 km/s" #', "encounter.speed", "relative speed"),
    ('diameter = "', 'diameter = "1e-300 m" #', "body.diameter", "small body"),
]


@pytest.mark.parametrize("old,new,field,reason", ABSURD, ids=[c[1] for c in ABSURD])
def test_absurd_finite_values_are_refused_with_a_reason(quick_copy, old, new, field, reason):
    replace_line(quick_copy, old, new)
    code, line = _validate(quick_copy)
    assert code == 2 and field in line and reason in line, line


def test_a_study_of_more_than_10000_runs_is_refused_before_expanding(quick_copy):
    replace_line(quick_copy, "[output]", "[study]\n[study.axes]\n"
                 f"\"encounter.distance\" = [{', '.join(repr(f'{20 + i} km').replace(chr(39), chr(34)) for i in range(100))}]\n"
                 f"\"sampling.frames\" = {list(range(10, 110))}\n"
                 f"\"instrument.width\" = {list(range(100, 110))}\n\n[output]")
    code, line = _validate(quick_copy)
    assert code == 2 and "100000 runs" in line and "100 x 100 x 10" in line, line


def test_input_files_are_confined_to_the_project_folder(quick_copy, tmp_path):
    outside = tmp_path / "outside.obj"
    outside.write_text("v 0 0 0\n")
    for value, words in ((str(outside), "inside the project folder"), ("../outside.obj", "inside the project folder"),
                         ("a\0b.obj", "expected a file name"), (".", "is a folder, not a mesh")):
        text = quick_copy.read_text().replace('shape = "procedural"', 'shape = "file"\nshape_file = "X"', 1)
        quick_copy.with_name("c.sispo").write_text(text.replace('"X"', '"' + value.replace("\0", "\\u0000") + '"'))
        code, line = _validate(quick_copy.with_name("c.sispo"))
        assert code == 2 and "body.shape_file" in line and words in line, (value, line)
    link = quick_copy.parent / "link.obj"
    link.symlink_to(outside)  # a link inside pointing out is outside too
    text = quick_copy.read_text().replace('shape = "procedural"', 'shape = "file"\nshape_file = "link.obj"', 1)
    quick_copy.with_name("c.sispo").write_text(text)
    code, line = _validate(quick_copy.with_name("c.sispo"))
    assert code == 2 and "inside the project folder" in line
    # the PSF kernel too
    text = quick_copy.read_text() + f'\n[sensor]\npsf = "kernel"\npsf_kernel_file = "{outside}"\n'
    assert "[sensor]" not in quick_copy.read_text()
    quick_copy.with_name("c.sispo").write_text(text)
    code, line = _validate(quick_copy.with_name("c.sispo"))
    assert code == 2 and "sensor.psf_kernel_file" in line and "inside the project folder" in line, line
    # allowed with the permission
    text = text.replace("[output]", "[output]\nallow_outside = true", 1)
    quick_copy.with_name("c.sispo").write_text(text)
    assert _validate(quick_copy.with_name("c.sispo"))[0] == 0


def _mesh_project(quick_copy, name, vertices, faces):
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in vertices] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    (quick_copy.parent / name).write_text("\n".join(lines) + "\n")
    text = quick_copy.read_text().replace('shape = "procedural"', f'shape = "file"\nshape_file = "{name}"', 1)
    path = quick_copy.with_name(f"{name}.sispo")
    path.write_text(text)
    return path


def test_meshes_users_have(quick_copy):
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=2)
    flipped = sphere.faces.copy()
    flipped[:7] = flipped[:7, ::-1]  # mixed winding: needs trimesh's repair (networkx)
    code, line = _validate(_mesh_project(quick_copy, "mixed.obj", sphere.vertices, flipped))
    assert code == 0, line
    code, line = _validate(_mesh_project(quick_copy, "nan.obj", np.full_like(sphere.vertices, np.nan), sphere.faces))
    assert code == 2 and "NaN" in line and "body.shape_file" in line, line
    flat = sphere.vertices.copy()
    flat[:, 2] = 0.0
    code, line = _validate(_mesh_project(quick_copy, "flat.obj", flat, sphere.faces))
    assert code == 2 and "mesh has no volume" in line, line
    code, line = _validate(_mesh_project(quick_copy, "one.obj", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 2)]))
    assert code == 2 and "mesh has no volume" in line, line


def test_mixed_winding_mesh_becomes_a_closed_truth_shape(tmp_path):
    import trimesh

    from pipeline.scene.shapes import load_shape

    sphere = trimesh.creation.icosphere(subdivisions=2)
    faces = sphere.faces.copy()
    faces[0] = faces[0][::-1]
    path = tmp_path / "mixed.obj"
    trimesh.Trimesh(sphere.vertices, faces, process=False).export(path)
    shape = load_shape(path, 1000.0, 780.0)
    mesh = shape.to_trimesh()
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    assert abs(2 * shape.volume_equivalent_radius - 780.0) < 1e-6 * 780.0
    assert os.path.exists(path)
