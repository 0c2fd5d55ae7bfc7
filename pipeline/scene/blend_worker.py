"""Blend-file mesh reader worker: ``python -m pipeline.scene.blend_worker FILE.blend OBJECT OUT.npz``.

Like the Cycles render worker (:mod:`pipeline.render.worker`) this is a separate process and the only
place of the scene code that imports ``bpy`` (inside :func:`main`), so neither the GUI nor a stage
process ever loads Blender. The parent side is :func:`pipeline.scene.blend.read_blend_mesh`.

The object is evaluated through the file's dependency graph (its modifiers applied with their
viewport settings, as Blender's viewport shows it), triangulated with Blender's own loop triangles,
and its vertices carried into world coordinates by the evaluated ``matrix_world`` (parents and
constraints included) in float64. The result is written as ``vertices`` (float64, n x 3, world coordinates in Blender units) and ``faces``
(int64, m x 3) to ``OUT.npz``; the last stdout line is ``OK <vertices> <faces>``.

A problem the user can fix is one line ``ERROR <message>`` on stdout and exit status 2 (object not
found, with the file's mesh objects listed; object not a mesh; mesh without faces; file Blender cannot
open). An empty OBJECT asks only for that list (``ERROR`` naming them), so the parent can say which
object to choose.
"""

from __future__ import annotations

import sys


def _mesh_objects(bpy) -> list[str]:
    return sorted(o.name for o in bpy.data.objects if o.type == "MESH")


def _listing(bpy) -> str:
    names = _mesh_objects(bpy)
    return ("its mesh objects: " + ", ".join(repr(n) for n in names)) if names else "it has no mesh objects"


def _depsgraph_for(bpy, obj):
    """The depsgraph of a view layer that holds ``obj`` (the active one first), or None if none does."""
    layer = bpy.context.view_layer
    if layer is not None and obj.name in layer.objects:
        return bpy.context.evaluated_depsgraph_get()
    for scene in obj.users_scene:
        for view_layer in scene.view_layers:
            if obj.name in view_layer.objects:
                return view_layer.depsgraph
    return None


def read(bpy, path: str, name: str):
    """Vertices (world, float64) and triangle faces of object ``name``; raises ValueError (one line)."""
    import numpy as np

    try:
        bpy.ops.wm.open_mainfile(filepath=path, load_ui=False, use_scripts=False)
    except Exception as exc:  # Blender's RuntimeError text for an unreadable file
        raise ValueError(f"not a .blend file Blender can open ({str(exc).strip().splitlines()[-1]})") from None
    if not name:
        raise ValueError(f"no object name given; {_listing(bpy)}")
    obj = bpy.data.objects.get(name)
    if obj is None:
        raise ValueError(f"no object {name!r} in the file; {_listing(bpy)}")
    if obj.type != "MESH":
        kind = obj.type.lower().replace("_", " ")
        article = "an" if kind[0] in "aeiou" else "a"
        raise ValueError(f"object {name!r} is not a mesh (it is {article} {kind}); {_listing(bpy)}")
    depsgraph = _depsgraph_for(bpy, obj)
    if depsgraph is not None:
        depsgraph.update()
        evaluated = obj.evaluated_get(depsgraph)
        mesh = evaluated.to_mesh()
        matrix = evaluated.matrix_world
    else:  # an object in no scene: nothing evaluates it, so its own mesh and matrix are what the file holds
        print(f"NOTE object {name!r} is in no scene: modifiers not applied", flush=True)
        evaluated, mesh, matrix = None, obj.data, obj.matrix_world
    try:
        mesh.calc_loop_triangles()
        n = len(mesh.vertices)
        local = np.empty(3 * n, dtype=np.float32)
        mesh.vertices.foreach_get("co", local)
        tris = np.empty(3 * len(mesh.loop_triangles), dtype=np.int32)
        mesh.loop_triangles.foreach_get("vertices", tris)
    finally:
        if evaluated is not None:
            evaluated.to_mesh_clear()
    if tris.size == 0:
        raise ValueError(f"object {name!r} has no faces ({n} vertices)")
    M = np.array([list(row) for row in matrix], dtype=np.float64)  # 4 x 4, row-major
    world = local.reshape(n, 3).astype(np.float64) @ M[:3, :3].T + M[:3, 3]
    return world, tris.reshape(-1, 3).astype(np.int64)


def main(argv: list[str]) -> int:
    """Read object ``argv[1]`` of ``argv[0]`` into ``argv[2]``; 0 on success, 2 with one ERROR line."""
    import numpy as np

    path, name, out = argv
    import bpy  # only here: the worker process

    try:
        vertices, faces = read(bpy, path, name)
    except ValueError as exc:
        print(f"ERROR {exc}".replace("\n", " "), flush=True)
        return 2
    with open(out, "wb") as handle:
        np.savez(handle, vertices=vertices, faces=faces)
    print(f"OK {len(vertices)} {len(faces)}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
