"""Cycles render worker: ``python -m pipeline.render.worker JOB.json``.

The only place that imports ``bpy``. A job (see :mod:`pipeline.render.job`) holds the truth mesh,
the material and a chunk of frames (camera pose and Sun direction in the body frame); the scene and
its BVH are built once and the frames rendered with persistent data. Each finished frame is reported
on stdout as one line ``FRAME <id> <seconds>``; a frame that fails gives ``ERROR <id> <message>``.

Scene unit: 1 Blender unit = the body's volume-equivalent radius, so geometry and camera distances
(d/R up to a few thousand) sit where float32 keeps ~1e-7 relative precision: at a 400 km range from
a 1 km body the camera position carries ~1e-4 R of rounding, far below a pixel. Relative vectors are
formed in float64 by the scene stage before they are scaled and handed to Blender.

Radiometry: a sun lamp of strength 1 W/m^2 and the Sun's true angular size, a black world, and a
box pixel filter of one pixel, so a pixel's value is the pixel-averaged radiance per unit solar
irradiance [sr^-1] (an albedo-1 Lambertian plate facing the Sun gives 1/pi).
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

SENSOR_WIDTH_MM = 36.0


def _build_mesh(bpy, job: dict, spec: dict | None = None, name: str = "body"):
    """The mesh object ``name`` from the ``mesh`` entry of ``spec`` (default the job: the primary)."""
    import numpy as np

    unit = job["scene_unit_m"]
    spec = job if spec is None else spec
    verts = (np.load(spec["mesh"]["vertices"]) / unit).astype(np.float32)
    faces = np.load(spec["mesh"]["faces"]).astype(np.int32)
    mesh = bpy.data.meshes.new("truth" if name == "body" else f"truth_{name}")
    mesh.vertices.add(len(verts))
    mesh.vertices.foreach_set("co", verts.ravel())
    mesh.loops.add(faces.size)
    mesh.loops.foreach_set("vertex_index", faces.ravel())
    mesh.polygons.add(len(faces))
    mesh.polygons.foreach_set("loop_start", np.arange(0, faces.size, 3, dtype=np.int32))
    mesh.update()
    mesh.validate(verbose=False)
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def _math(nodes, links, operation: str, *inputs):
    """A Math node; each input is a constant or an output socket. Returns the node's output socket."""
    node = nodes.new("ShaderNodeMath")
    node.operation = operation
    for i, value in enumerate(inputs):
        if isinstance(value, (int, float)):
            node.inputs[i].default_value = float(value)
        else:
            links.new(value, node.inputs[i])
    return node.outputs[0]


def _dot(nodes, links, a, b):
    """Dot product of two vector sockets."""
    node = nodes.new("ShaderNodeVectorMath")
    node.operation = "DOT_PRODUCT"
    links.new(a, node.inputs[0])
    links.new(b, node.inputs[1])
    return node.outputs["Value"]


def _material(bpy, spec: dict):
    """Node material: Lambert / Oren-Nayar diffuse, or Lommel-Seeliger as a diffuse BSDF whose colour
    carries the factor albedo / (4 (mu0 + mu)) (exact for the directly sunlit term), times a seeded
    procedural albedo texture."""
    mat = bpy.data.materials.new("surface")
    mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    nodes.clear()
    out = nodes.new("ShaderNodeOutputMaterial")
    bsdf = nodes.new("ShaderNodeBsdfDiffuse")
    bsdf.inputs["Roughness"].default_value = spec.get("roughness", 0.0) if spec["model"] == "oren_nayar" else 0.0
    links.new(bsdf.outputs["BSDF"], out.inputs["Surface"])
    # texture: 1 +/- variation around the albedo, noise with W = seed (4-D noise as a seeded field)
    coord = nodes.new("ShaderNodeTexCoord")
    noise = nodes.new("ShaderNodeTexNoise")
    noise.noise_dimensions = "4D"
    noise.inputs["W"].default_value = float(spec.get("seed", 0)) * 1.618
    noise.inputs["Scale"].default_value = 6.0
    noise.inputs["Detail"].default_value = 6.0
    links.new(coord.outputs["Object"], noise.inputs["Vector"])
    variation = spec.get("variation", 0.0)
    texture = _math(nodes, links, "MULTIPLY_ADD", noise.outputs["Fac"], 2.0 * variation, 1.0 - variation)
    colour = _math(nodes, links, "MULTIPLY", texture, spec["albedo"])
    sun = None
    if spec["model"] == "lommel_seeliger":
        geom = nodes.new("ShaderNodeNewGeometry")
        sun = nodes.new("ShaderNodeCombineXYZ")  # Sun direction, updated per frame
        # facets seen or lit from behind contribute 0, never a tiny denominator
        mu0 = _math(nodes, links, "MAXIMUM", _dot(nodes, links, geom.outputs["Normal"], sun.outputs[0]), 0.0)
        mu = _math(nodes, links, "MAXIMUM", _dot(nodes, links, geom.outputs["Normal"], geom.outputs["Incoming"]), 0.0)
        denominator = _math(nodes, links, "MULTIPLY", _math(nodes, links, "MAXIMUM",
                                                              _math(nodes, links, "ADD", mu0, mu), 1e-3), 4.0)
        factor = _math(nodes, links, "DIVIDE", colour, denominator)
        # the factor exceeds 1 where both cosines are small; on camera rays that is the exact LS radiance
        # (bounded by w/(4 pi)), but as the throughput of an indirect bounce it would gain energy and make
        # fireflies: clamp it to 1 on all other rays
        capped = _math(nodes, links, "MINIMUM", factor, 1.0)
        path = nodes.new("ShaderNodeLightPath")
        mix = nodes.new("ShaderNodeMix")
        mix.data_type = "FLOAT"
        links.new(path.outputs["Is Camera Ray"], mix.inputs["Factor"])
        links.new(capped, mix.inputs["A"])
        links.new(factor, mix.inputs["B"])
        colour = mix.outputs["Result"]
    rgb = nodes.new("ShaderNodeCombineColor")
    for channel in ("Red", "Green", "Blue"):
        links.new(colour, rgb.inputs[channel])
    links.new(rgb.outputs["Color"], bsdf.inputs["Color"])
    return mat, sun


def _select_device(bpy, choice: str) -> str:
    """'GPU'/'AUTO': enable the first GPU backend with devices (OptiX, CUDA, HIP, oneAPI, Metal); else CPU.

    Prints ``NOTE device <name>`` so the parent can report what was used.
    """
    if choice in ("GPU", "AUTO"):
        try:
            prefs = bpy.context.preferences.addons["cycles"].preferences
            for backend in ("OPTIX", "CUDA", "HIP", "ONEAPI", "METAL"):
                try:
                    prefs.compute_device_type = backend
                except TypeError:
                    continue
                prefs.get_devices()
                gpus = [d for d in prefs.devices if d.type == backend]
                if gpus:
                    for d in prefs.devices:
                        d.use = d.type == backend
                    print(f"NOTE device {backend} ({', '.join(d.name for d in gpus)})", flush=True)
                    return "GPU"
        except (KeyError, AttributeError) as exc:
            print(f"NOTE device CPU (GPU query failed: {exc})", flush=True)
            return "CPU"
    print("NOTE device CPU", flush=True)
    return "CPU"


def _setup(bpy, job: dict):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    r, cyc = scene.render, scene.cycles
    r.engine = "CYCLES"
    spec = job["render"]
    cyc.device = _select_device(bpy, spec.get("device", "CPU"))
    cyc.samples = int(spec["samples"])
    cyc.use_adaptive_sampling = spec.get("adaptive_threshold", 0.0) > 0
    if cyc.use_adaptive_sampling:
        cyc.adaptive_threshold = spec["adaptive_threshold"]
    cyc.max_bounces = cyc.diffuse_bounces = int(spec["max_bounces"])
    cyc.glossy_bounces = cyc.transmission_bounces = cyc.volume_bounces = 0
    cyc.transparent_max_bounces = 0
    cyc.caustics_reflective = cyc.caustics_refractive = False
    cyc.use_denoising = bool(spec.get("denoise", False))
    cyc.pixel_filter_type = "BOX"
    cyc.filter_width = 1.0
    cyc.use_animated_seed = False
    cyc.sample_clamp_direct = 0.0
    # an indirect sample cannot be brighter than the brightest surface: clamping there removes the
    # fireflies the Lommel-Seeliger camera-ray factor would give to indirect light, without biasing direct light
    cyc.sample_clamp_indirect = max(job["material"]["albedo"], 1e-3) / math.pi
    if spec.get("threads"):
        r.threads_mode, r.threads = "FIXED", int(spec["threads"])
    r.use_persistent_data = True
    r.film_transparent = True
    # no wall-clock date, render time or host in the files: a frame is a cached product of its inputs only
    r.use_stamp = False
    for flag in ("date", "time", "render_time", "frame", "frame_range", "memory", "hostname", "camera", "lens",
                 "scene", "marker", "filename", "sequencer_strip", "note"):
        setattr(r, f"use_stamp_{flag}", False)
    cam = job["camera"]
    r.resolution_x, r.resolution_y, r.resolution_percentage = cam["width"], cam["height"], 100
    r.pixel_aspect_x = r.pixel_aspect_y = 1.0
    r.image_settings.media_type = "MULTI_LAYER_IMAGE"
    r.image_settings.file_format = "OPEN_EXR_MULTILAYER"
    r.image_settings.color_depth = "32"
    r.image_settings.exr_codec = "ZIP"
    scene.view_settings.view_transform = "Standard"
    layer = scene.view_layers[0]
    layer.use_pass_z = "depth" in spec.get("passes", [])
    layer.use_pass_normal = "normal" in spec.get("passes", [])
    world = bpy.data.worlds.new("black")
    world.color = (0.0, 0.0, 0.0)
    if world.node_tree is not None:  # new worlds come with a grey background node: no sky light in space
        for node in world.node_tree.nodes:
            if node.type == "BACKGROUND":
                node.inputs["Strength"].default_value = 0.0
                node.inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
    scene.world = world
    _build_mesh(bpy, job)
    mat, sun_node = _material(bpy, job["material"])
    bpy.data.objects["body"].data.materials.append(mat)
    sun_nodes = [sun_node]
    if job.get("secondaries"):
        # a multiple system: each secondary its own mesh and material, placed per frame; the object index
        # pass (primary 1, secondary k: k + 1) tells the bodies' pixels apart downstream. Shadows and
        # occultations between the bodies are the path tracer's own (shadow rays and camera rays see every
        # object), as is the light one body reflects onto the other (with max_bounces >= 1).
        layer.use_pass_object_index = True
        bpy.data.objects["body"].pass_index = 1
        for k, sec in enumerate(job["secondaries"]):
            obj = _build_mesh(bpy, job, sec, f"secondary_{k + 1}")
            obj.pass_index = k + 2
            obj.rotation_mode = "QUATERNION"
            sec_mat, sec_sun = _material(bpy, sec["material"])
            obj.data.materials.append(sec_mat)
            sun_nodes.append(sec_sun)
    sun_node = sun_nodes
    cam_data = bpy.data.cameras.new("camera")
    cam_data.sensor_fit = "HORIZONTAL"
    cam_data.sensor_width = SENSOR_WIDTH_MM
    camera = bpy.data.objects.new("camera", cam_data)
    scene.collection.objects.link(camera)
    scene.camera = camera
    lamp = bpy.data.lights.new("sun", "SUN")
    lamp.energy = 1.0  # irradiance [W/m^2]: pixel values are radiance per unit irradiance
    lamp_obj = bpy.data.objects.new("sun", lamp)
    scene.collection.objects.link(lamp_obj)
    return scene, camera, lamp, lamp_obj, sun_node


def _place(bpy, job: dict, frame: dict, camera, lamp, lamp_obj, sun_node) -> None:
    from mathutils import Matrix, Vector

    unit = job["scene_unit_m"]
    R = frame["R_body_from_cam"]  # columns: camera +x right, +y down, +z forward (body frame)
    cols = [[R[i][0], -R[i][1], -R[i][2]] for i in range(3)]  # Blender camera: +y up, looks along -z
    pos = [c / unit for c in frame["cam_pos_m"]]
    camera.matrix_world = Matrix([cols[0] + [pos[0]], cols[1] + [pos[1]], cols[2] + [pos[2]], [0, 0, 0, 1]])
    dist = math.sqrt(sum(p * p for p in pos))
    reach = job["max_radius_m"] / unit
    for k, sec in enumerate(frame.get("secondaries", [])):  # every body inside the clip range
        R_k, p_k = sec["R_primary_from_sec"], [c / unit for c in sec["pos_m"]]
        bpy.data.objects[f"secondary_{k + 1}"].matrix_world = Matrix(
            [R_k[0] + [p_k[0]], R_k[1] + [p_k[1]], R_k[2] + [p_k[2]], [0, 0, 0, 1]])
        reach = max(reach, math.sqrt(sum(c * c for c in p_k)) + job["secondaries"][k]["max_radius_m"] / unit)
    camera.data.clip_start = max(1e-6, 0.5 * (dist - reach))
    camera.data.clip_end = 2.0 * (dist + reach)
    sun = Vector(frame["sun_dir"]).normalized()
    lamp_obj.rotation_mode = "QUATERNION"
    lamp_obj.rotation_quaternion = sun.to_track_quat("Z", "Y")  # lamp shines along its -Z
    lamp.angle = frame["sun_angle_rad"]
    for node in sun_node if isinstance(sun_node, list) else [sun_node]:  # the Sun in the primary's body frame
        if node is not None:
            node.inputs[0].default_value, node.inputs[1].default_value, node.inputs[2].default_value = sun


def _frame_geometry(scene, camera, job: dict, frame: dict) -> None:
    """Resolution, lens and render region of one frame (zoomed for sub-pixel bodies)."""
    r, cam = scene.render, job["camera"]
    zoom = frame.get("zoom")
    size = (job["zoom_size_px"], job["zoom_size_px"]) if zoom else (cam["width"], cam["height"])
    r.resolution_x, r.resolution_y = size
    # Blender clamps sensor widths below 1 mm: keep a fixed 36 mm sensor and scale the lens so that
    # lens / sensor width = focal length / (pixels x pitch), i.e. the true focal length in pixels
    camera.data.lens = SENSOR_WIDTH_MM * cam["focal_mm"] * (zoom or 1.0) / (size[0] * cam["pitch_mm"])
    width, height = size
    crop = frame.get("crop")
    r.use_border = crop is not None
    r.use_crop_to_border = crop is not None
    if crop is not None:
        x0, y0, x1, y1 = crop  # pixel box, origin top-left, end exclusive
        r.border_min_x, r.border_max_x = x0 / width, x1 / width
        r.border_min_y, r.border_max_y = 1.0 - y1 / height, 1.0 - y0 / height


def main(argv: list[str]) -> int:
    """Render every frame of the job file ``argv[0]``."""
    job = json.loads(Path(argv[0]).read_text())
    import bpy  # only here: the worker process

    scene, camera, lamp, lamp_obj, sun_node = _setup(bpy, job)
    for frame in job["frames"]:
        start = time.monotonic()
        try:
            _place(bpy, job, frame, camera, lamp, lamp_obj, sun_node)
            _frame_geometry(scene, camera, job, frame)
            scene.cycles.seed = int(frame["seed"])
            scene.cycles.samples = int(frame.get("samples", job["render"]["samples"]))
            scene.render.filepath = frame["out"]
            bpy.ops.render.render(write_still=True)
        except Exception as exc:  # report and go on with the chunk
            print(f"ERROR {frame['id']} {type(exc).__name__}: {exc}".replace("\n", " "), flush=True)
            continue
        print(f"FRAME {frame['id']} {time.monotonic() - start:.3f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
