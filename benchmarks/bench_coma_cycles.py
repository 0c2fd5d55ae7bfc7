"""The alternative to the marched/exact jets: a Cycles volume jet, timed once at a tiny size (docs/render.md).

A 30 deg cone with a Principled Volume whose density falls as 1/r^2 from the nucleus centre (scene unit: the
nucleus radius), one Sun lamp, no bounces, rendered twice with different seeds: wall and CPU seconds per frame
(the first render includes kernel loading) and the per-pixel sampling noise (std of the seed difference / sqrt 2
over the mean, on the brighter half of the jet's pixels). The same jet marched or integrated exactly by
pipeline/render/coma.py has no sampling noise; its cost is in benchmarks/bench_coma.py.

Usage: ``python benchmarks/bench_coma_cycles.py SIZE SAMPLES [OUT_JSON]`` (e.g. 64 16); writes EXR files and
the JSON under /tmp/sispo-bench-coma/ unless OUT_JSON is given.
"""
import json
import math
import os
import sys
import time

import numpy as np
import bpy

size, samples = int(sys.argv[1]), int(sys.argv[2])
work = "/tmp/sispo-bench-coma"
os.makedirs(work, exist_ok=True)

bpy.ops.wm.read_factory_settings(use_empty=True)
scene = bpy.context.scene
scene.render.engine = "CYCLES"
scene.cycles.device = "CPU"
scene.render.threads_mode, scene.render.threads = "FIXED", 1
scene.cycles.volume_bounces = 0
scene.cycles.max_bounces = 0
scene.render.resolution_x = scene.render.resolution_y = size
scene.render.film_transparent = True
world = bpy.data.worlds.new("w"); scene.world = world
# a cone of 30 deg full opening, apex at the surface point (0, 0, 1), 20 units long (scene unit = nucleus radius)
bpy.ops.mesh.primitive_cone_add(vertices=64, radius1=0.0, radius2=20 * math.tan(math.radians(15)), depth=20,
                                location=(0, 0, 11), rotation=(math.pi, 0, 0))
cone = bpy.context.active_object
mat = bpy.data.materials.new("jet"); mat.use_nodes = True
nt = mat.node_tree; nt.nodes.clear()
out = nt.nodes.new("ShaderNodeOutputMaterial")
vol = nt.nodes.new("ShaderNodeVolumePrincipled")
geo = nt.nodes.new("ShaderNodeNewGeometry")
length = nt.nodes.new("ShaderNodeVectorMath"); length.operation = "LENGTH"
pw = nt.nodes.new("ShaderNodeMath"); pw.operation = "POWER"; pw.inputs[1].default_value = -2.0
mul = nt.nodes.new("ShaderNodeMath"); mul.operation = "MULTIPLY"; mul.inputs[1].default_value = 0.05
nt.links.new(geo.outputs["Position"], length.inputs[0])
nt.links.new(length.outputs["Value"], pw.inputs[0])
nt.links.new(pw.outputs[0], mul.inputs[0])
nt.links.new(mul.outputs[0], vol.inputs["Density"])
nt.links.new(vol.outputs[0], out.inputs["Volume"])
cone.data.materials.append(mat)
cam_data = bpy.data.cameras.new("c"); cam = bpy.data.objects.new("c", cam_data)
scene.collection.objects.link(cam); scene.camera = cam
cam.location = (0, -60, 5); cam.rotation_euler = (math.radians(90), 0, 0)
cam_data.lens = 50 * 60 / 40  # ~ 40 units across
sun = bpy.data.lights.new("s", "SUN"); sun.energy = 1.0
so = bpy.data.objects.new("s", sun); scene.collection.objects.link(so); so.rotation_euler = (math.radians(60), 0, 0)
scene.cycles.samples = samples
imgs, times = [], []
for seed in (1, 2):
    scene.cycles.seed = seed
    scene.render.filepath = f"{work}/cyc_{seed}.exr"
    scene.render.image_settings.file_format = "OPEN_EXR"
    t = time.perf_counter(); c = time.process_time()
    bpy.ops.render.render(write_still=True)
    times.append((time.perf_counter() - t, time.process_time() - c))
import OpenEXR
for seed in (1, 2):
    ch = OpenEXR.File(f"{work}/cyc_{seed}.exr").channels()
    k = [n for n in ch if n.endswith("R") or n == "RGBA" or n == "RGB"][0]
    a = np.asarray(ch[k].pixels, dtype=np.float64)
    imgs.append(a[..., 0] if a.ndim == 3 else a)
a, b = imgs
m = (a + b) / 2
sel = m > np.percentile(m[m > 0], 50) if (m > 0).any() else m > 0
noise = float(np.std((a - b)[sel]) / np.sqrt(2) / np.mean(m[sel])) if sel.any() else float("nan")
result = ({"size": size, "samples": samples, "wall_s": [t[0] for t in times], "cpu_s": [t[1] for t in times],
                  "rel_noise_per_pixel": noise})
print(json.dumps(result))
out = sys.argv[3] if len(sys.argv) > 3 else f"{work}/coma_cycles.json"
with open(out, "w") as fh:
    json.dump(result, fh, indent=1)
