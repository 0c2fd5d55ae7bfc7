"""Validation (issue 20 item 2): Dimorphos in Didymos' umbra at the computed epoch goes dark in the render.

The geometry (pipeline/scene/satellites.py) predicts the middle and the totality of an eclipse of the secondary
by the primary's shadow; the scene and render stages then render frames around it through the real pipeline
(quick-look engine at 128 x 128 px; Cycles in the slow variant). The secondary's flux, summed over the pixels
the object-index channel assigns to it, must drop to <= 1 % of its unshadowed value within one frame of the
predicted middle (frames 20 min apart, totality ~1 h), and, as a self-test, not drop at the frames outside the
shadow (and at a quarter period away).

Configuration: Didymos-Dimorphos after Naidu et al. (2020, Icarus 348, 113777): a = 1.19 km, P = 11.92 h,
diameters 780 m / 160 m, synchronous; the orbit plane is set to contain the Sun direction (i = 90 deg in
ICRF, node at the Sun's right ascension) so that every orbit has a central eclipse.
"""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

from pipeline.batch import run_batch
from pipeline.project import load_project
from pipeline.render.images import body_index_frame, full_frame
from pipeline.scene.satellites import eclipse_events, period_s, primary_sun

from conftest import EXAMPLES

DT_S = 1200.0  # frame spacing around the predicted middle [s]
OFFSETS = (-3, -2, -1, 0, 1, 2, 3)


def binary_text(node: tuple[float, float] = (90.0, 0.0), times: list[float] = (0.0,), engine: str = "quicklook") -> str:
    text = (EXAMPLES / "quick.sispo").read_text()
    text = text.replace("[body]\n", '[[bodies]]\nrole = "primary"\n', 1)
    text = text.replace("max_faces = 330000", "max_faces = 20000")
    text = text.replace('distance = "20 km"\nspeed = "1 km/s"\nside = "with_sunnyside"',
                        'distance = "3 km"\nspeed = "0.01 m/s"\nside = "with_terminator"')
    text = text.replace('duration = "40 s"\nframes = 40\n',
                        f'duration = "1 s"\nframes = {len(times)}\nmode = "list"\ntimes = ['
                        + ", ".join(f'"{t!r} s"' for t in times) + "]\n")
    text = text.replace('width = 320\nheight = 256\npixel_pitch = "13.8 um"\nfocal_length = "50 mm"\naperture = "10 mm"',
                        'width = 128\nheight = 128\npixel_pitch = "10 um"\nfocal_length = "1.4 mm"\naperture = "1 mm"')
    text = text.replace("[render]\nsamples = 4", f'[render]\nengine = "{engine}"\nnoise_check = false\nsamples = 16')
    text = text.replace("[compression]", '[stars]\nenabled = false\n\n[pointing]\ntarget = "barycentre"\n\n[compression]')
    return text + f'''
[[bodies]]
name = "Dimorphos"
diameter = "160 m"
axis_ratios = [0.9, 0.8]
seed = 11
albedo = 0.15
max_faces = 20000

[bodies.orbit]
frame = "icrf"
a = "1.19 km"
i = "{node[0]!r} deg"
Omega = "{node[1]!r} deg"
period = "11.92 h"
'''


def predicted(tmp_path, engine: str = "quicklook"):
    """The project with its orbit plane through the Sun and normal to the line of sight at closest approach
    (the camera on the terminator side sees the moon circle the primary, never behind it), the predicted
    eclipse and the frame times; the project file is rewritten with those times."""
    from pipeline.scene.compute import build_scene

    path = tmp_path / "binary.sispo"
    path.write_text(binary_text())
    model = load_project(path).model
    h = build_scene(model).arrays["rel_r_m"][0]
    h = h / np.linalg.norm(h)  # the orbit normal: towards the camera
    node = (math.degrees(math.acos(h[2])), math.degrees(math.atan2(h[0], -h[1])))
    path.write_text(binary_text(node))
    model = load_project(path).model
    s, _ = primary_sun(model, np.array([0.0]))
    assert abs(float(s[0] @ h)) < 1e-9  # the Sun in the orbit plane: a central eclipse every orbit
    period = period_s(model.secondaries[0].orbit)
    event = eclipse_events(model, 0.0, period)[0]
    times = [event["t_mid_s"] + k * DT_S for k in OFFSETS] + [event["t_mid_s"] + period / 4]
    path.write_text(binary_text(node, times, engine))
    return path, event


def secondary_fluxes(path, out, cache_dir):
    """Per frame: the secondary's summed radiance, its pixel count and the primary's pixel count."""
    import json

    from pipeline.cache import Cache

    outcome = run_batch(path, stages=["scene", "render"], cache_dir=cache_dir, out_dir=out)
    assert outcome.status == "ok", outcome.runs[0].error
    model = load_project(path).model
    w, h = model.instrument.width, model.instrument.height
    key = {s["name"]: s["key"] for s in json.loads((out / "manifest.json").read_text())["stages"]}["render"]
    entry = Cache(cache_dir).get(key)
    fluxes, pixels, primary = [], [], []
    secondary_fluxes.index = {}  # the last run's body-number frames, by frame name
    secondary_fluxes.primary_flux = []  # ... and the primary's summed radiance per frame
    for name in sorted(entry.item_names()):
        item = entry.item(name)
        radiance, _ = full_frame(item.file("frame.exr"), item.result, w, h)
        index = body_index_frame(item.file("frame.exr"), item.result, w, h)
        secondary_fluxes.index[name] = index
        fluxes.append(float(radiance[index == 2].sum()))
        pixels.append(int((index == 2).sum()))
        primary.append(int((index == 1).sum()))
        secondary_fluxes.primary_flux.append(float(radiance[index == 1].sum()))
    return np.array(fluxes), np.array(pixels), np.array(primary)


def check_eclipse(fluxes, pixels, primary, event):
    assert np.all(pixels >= 20) and np.all(primary >= 500)  # both bodies in view in every frame, not occulted
    lit = 0.5 * (fluxes[0] + fluxes[-2])  # 60 min before and after the middle: wholly outside the shadow
    middle = OFFSETS.index(0)
    assert event["t_end_s"] - event["t_start_s"] > 2 * DT_S  # totality spans the frames next to the middle
    for k in (middle - 1, middle, middle + 1):  # within one frame of the predicted time: dark
        assert fluxes[k] <= 0.01 * lit, (k, fluxes[k] / lit)
    # self-test: outside the shadow the secondary is bright (an eclipse that darkened every frame would fail)
    assert fluxes[0] > 0 and fluxes[-2] > 0.5 * fluxes[0] and fluxes[-1] > 0.2 * lit


def test_eclipse_darkens_the_secondary_quicklook(tmp_path):
    path, event = predicted(tmp_path)
    check_eclipse(*secondary_fluxes(path, tmp_path / "out", tmp_path / "cache"), event)
    # the reconstruction's secondary masks (truth silhouettes rasterised from the scene) cover the pixels
    # the renderer gave the secondary
    from pipeline.reconstruct.bodies import secondary_masks
    from pipeline.reconstruct.frames import Intrinsics
    from pipeline.scene.compute import build_scene
    from pipeline.scene.shapes import read_ply

    model = load_project(path).model
    arrays = build_scene(model).arrays
    scene_dir = tmp_path / "out" / "stages" / "scene"
    names = sorted(secondary_fluxes.index)
    masks = secondary_masks(arrays, read_ply(scene_dir / "truth.ply"), [read_ply(scene_dir / "truth_secondary_1.ply")],
                            Intrinsics.from_instrument(model.instrument), names, grow_px=0)
    for name in names:
        rendered, mask = secondary_fluxes.index[name] == 2, masks[name]
        iou = (rendered & mask).sum() / (rendered | mask).sum()
        assert iou >= 0.8, (name, iou)  # a ~50 px silhouette: its edge pixels are a third of it
        grown = secondary_masks(arrays, read_ply(scene_dir / "truth.ply"),
                                [read_ply(scene_dir / "truth_secondary_1.ply")],
                                Intrinsics.from_instrument(model.instrument), [name])[name]
        assert (rendered & ~grown).sum() == 0 and not (grown & (secondary_fluxes.index[name] == 1)).sum() > 40


@pytest.mark.slow
def test_eclipse_darkens_the_secondary_cycles(tmp_path):
    path, event = predicted(tmp_path, engine="cycles")
    check_eclipse(*secondary_fluxes(path, tmp_path / "out", tmp_path / "cache"), event)


@pytest.mark.slow
def test_cycles_gives_each_body_its_own_albedo(tmp_path):
    """The worker builds one material per body: the secondary at twice the albedo is twice as bright (the
    Lommel-Seeliger factor is linear in it), the primary unchanged (same seed: the same samples)."""
    path, event = predicted(tmp_path, engine="cycles")
    text = path.read_text()
    times = text.split("times = [")[1].split("]")[0].split(", ")
    quarter = times[-1]  # a quarter period after the eclipse: the moon beside the primary, fully lit
    text = text.replace("times = [" + ", ".join(times) + "]", f"times = [{quarter}]").replace(
        f"frames = {len(times)}", "frames = 1")
    fluxes = {}
    for albedo in ("0.15", "0.3"):
        folder = tmp_path / albedo
        folder.mkdir()
        p = folder / "p.sispo"
        p.write_text(text.replace('seed = 11\nalbedo = 0.15', f'seed = 11\nalbedo = {albedo}'))
        secondary, _, primary_px = secondary_fluxes(p, folder / "out", folder / "cache")
        fluxes[albedo] = secondary[0], secondary_fluxes.primary_flux[0]
    assert fluxes["0.3"][0] == pytest.approx(2.0 * fluxes["0.15"][0], rel=0.05)
    # the primary: only the light the brighter moon reflects onto it changes (one bounce; ~1e-3 here)
    assert fluxes["0.3"][1] == pytest.approx(fluxes["0.15"][1], rel=0.01)
