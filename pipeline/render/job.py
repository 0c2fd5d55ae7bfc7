"""Render jobs: what a Cycles worker needs, built from the scene stage's output (no bpy here).

* Albedo conventions: with ``albedo_convention = "geometric"`` the project's albedo is the geometric
  albedo p and is converted to each model's parameter: Lambert rho = 3p/2, Lommel-Seeliger single
  scattering albedo w = 8p (a Lommel-Seeliger sphere has p = w/8), Oren-Nayar rho = 3p/2 (exact at
  roughness 0, an approximation above). With ``"lambert"`` the value is the model's own parameter.
* Render region: the body's projected box (from the convex hull of the truth mesh, exact for a
  pinhole camera outside the hull) plus ``render.crop_margin`` pixels.
* Sub-pixel bodies (below :data:`SUBPIXEL_PX` across): the frame is rendered through a zoomed camera
  on the nominal boresight so that the body spans about :data:`ZOOM_TARGET_PX` pixels; the compose
  stage deposits the integrated flux through the PSF at the body's true sub-pixel position.
* Samples from physics (``render.samples = "auto"``): render noise at 1 sample per pixel is about
  :data:`RENDER_NOISE_1SPP` of the signal (measured on this renderer: 8.5 % RMS vs 256 spp), falling as
  1/sqrt(N); shot noise at the brightest expected signal (I/F = p) is 1/sqrt(e-). The sample count is
  the smallest N with render noise <= ``render.noise_fraction`` x shot noise.
* Under ``sensor.exposure_mode = "auto"`` the compose stage sets each frame's exposure so that its
  brightest pixel (before the PSF) collects :data:`AUTO_EXPOSURE_FILL` of the full well. The samples
  are then planned for that signal, not for the nominal exposure: the brightest pixel is exactly at
  ``AUTO_EXPOSURE_FILL x full_well`` electrons, and as the render/shot-noise ratio grows as
  sqrt(signal), every other pixel stays below the target too (:func:`planned_exposure`). The compose
  stage reports the ratio achieved with the exposures it used (:func:`render_noise_ratio`).
"""

from __future__ import annotations

import json
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..boxes import projection_window

PACKAGE_ROOT = Path(__file__).resolve().parents[2]

SUN_RADIUS_M = 6.957e8  # IAU 2015 Resolution B3 nominal solar radius
RENDER_NOISE_1SPP = 0.085
SUBPIXEL_PX = 4.0
ZOOM_TARGET_PX = 24.0
ZOOM_SIZE_PX = 48
MAX_AUTO_SAMPLES = 4096
AUTO_EXPOSURE_FILL = 0.8  # auto exposure: the brightest pixel (before the PSF) at 80 % of the full well
# Worker heartbeat (render.frame_timeout = "auto"): a worker is killed when no frame finished for longer
# than TIMEOUT_SAFETY x the frame's expected seconds (pixels x samples x rate), at least TIMEOUT_FLOOR_S,
# plus WORKER_STARTUP_S before its first frame. The rate is the slowest measured on this run's frames;
# before any, RATE_PRIOR_CPU_S / threads (the Didymos closest-approach frame, ~1.2 Mpx x 20 spp with 2
# bounces: 25 s wall on 2 free cores = 2e-6 CPU-s per pixel-sample).
RATE_PRIOR_CPU_S = 2e-6
TIMEOUT_SAFETY = 4.0
TIMEOUT_FLOOR_S = 120.0
WORKER_STARTUP_S = 120.0
FRAME_OVERHEAD_PX_SPP = 2e5  # per-frame fixed work (scene update, EXR write) in pixel-samples, ~0.2 CPU-s


def model_albedo(body) -> float:
    """The reflectance parameter of the chosen model (see module notes)."""
    if body.albedo_convention == "lambert":
        return body.albedo
    return 8.0 * body.albedo if body.reflectance == "lommel_seeliger" else 1.5 * body.albedo


def expected_peak_electrons(model, sun_distance_m: float, exposure_s: float | None = None) -> float:
    """Electrons in a pixel of radiance factor I/F = p (the brightest a lit pixel typically is) in
    ``exposure_s`` (default: the nominal ``sampling.exposure``)."""
    from .photometry import pixel_reference_flux

    inst = model.instrument
    exposure = model.sampling.exposure if exposure_s is None else exposure_s
    return pixel_reference_flux(sun_distance_m, inst) * inst.quantum_efficiency * exposure * model.body.albedo


def planned_exposure(model, sun_distance_m: float) -> float:
    """The exposure [s] the samples and the star selection are planned for.

    Fixed exposure: ``sampling.exposure``. Auto exposure: the longest the compose stage can choose,
    i.e. the one putting :data:`AUTO_EXPOSURE_FILL` of the full well into a pixel of I/F = p (the
    brightest pixel of a lit body is at least that bright: a Lommel-Seeliger surface reaches 2p at the
    bright limb, a Lambert one 1.5p at the sub-solar point; only a high-phase Lambert view is dimmer).
    """
    if model.sensor.exposure_mode != "auto":
        return model.sampling.exposure
    nominal = expected_peak_electrons(model, sun_distance_m)
    return model.sampling.exposure * AUTO_EXPOSURE_FILL * model.sensor.full_well / max(nominal, 1e-30)


def render_noise_ratio(samples: int, electrons: float) -> float:
    """Render noise / shot noise of a pixel collecting ``electrons`` rendered with ``samples`` spp
    (render noise RENDER_NOISE_1SPP / sqrt(N), shot noise 1 / sqrt(e-), both relative)."""
    return RENDER_NOISE_1SPP * math.sqrt(max(electrons, 0.0) / max(samples, 1))


def auto_samples(model, sun_distance_m: float) -> tuple[int, str]:
    """Samples per pixel keeping render noise below ``noise_fraction`` of the shot noise; and why."""
    auto = model.sensor.exposure_mode == "auto"
    electrons = (AUTO_EXPOSURE_FILL * model.sensor.full_well if auto
                 else expected_peak_electrons(model, sun_distance_m))
    fraction = model.render.noise_fraction
    n = math.ceil(RENDER_NOISE_1SPP**2 * electrons / fraction**2)
    n = int(min(max(n, 1), MAX_AUTO_SAMPLES))
    shot = 1.0 / math.sqrt(max(electrons, 1e-30))
    basis = (f"auto exposure puts the brightest pixel at {AUTO_EXPOSURE_FILL:g} x full well = {electrons:.0f} e-"
             if auto else f"peak signal {electrons:.0f} e- (I/F = p, {1e3 * model.sampling.exposure:.3g} ms)")
    why = (f"{n} spp: {basis}, {100 * shot:.2f} % shot noise; render noise "
           f"{100 * RENDER_NOISE_1SPP:.1f} %/sqrt(N) kept below {fraction:g} of it")
    if n == MAX_AUTO_SAMPLES:
        why += (f" (capped at {MAX_AUTO_SAMPLES}: ratio {render_noise_ratio(n, electrons):.2f}, above the "
                f"{fraction:g} asked)")
    return n, why


def frame_work(spec: dict, width: int, height: int) -> float:
    """Expected work of one frame in pixel-samples: its render window (crop, zoomed square or full frame)
    times its samples, plus a fixed per-frame overhead. Weighs the render ETA and the heartbeat limit."""
    from ..boxes import EMPTY

    crop = spec.get("crop")
    if crop is EMPTY:
        return FRAME_OVERHEAD_PX_SPP  # out of view: committed empty, not rendered
    if spec.get("zoom"):
        pixels = ZOOM_SIZE_PX**2
    elif crop:
        pixels = max(1, (crop[2] - crop[0]) * (crop[3] - crop[1]))
    else:
        pixels = width * height
    return float(pixels) * max(1, int(spec.get("samples", 1))) + FRAME_OVERHEAD_PX_SPP


class Heartbeat:
    """The silence a render worker is allowed before it counts as hung (``render.frame_timeout = "auto"``).

    Parameters
    ----------
    setup : RenderSetup
        Its ``measured_rate_s`` (wall seconds per pixel-sample, the slowest frame of this run so far)
        is shared by all workers of the run and updated by :meth:`finished`.
    frames : list of dict
        The worker's frame specs, in the order it renders them.
    """

    def __init__(self, setup: "RenderSetup", frames: list[dict]):
        self.setup, self.frames = setup, list(frames)
        self.done: set[str] = set()

    def finished(self, frame_id: str, seconds: float) -> None:
        """A frame finished after ``seconds`` of rendering: update the measured rate."""
        self.done.add(frame_id)
        spec = next((f for f in self.frames if f["id"] == frame_id), None)
        if spec is not None and seconds > 0:
            rate = seconds / frame_work(spec, self.setup.width, self.setup.height)
            self.setup.measured_rate_s = max(self.setup.measured_rate_s or 0.0, rate)

    def rate_s(self) -> float:
        """Wall seconds per pixel-sample: measured on this run, else the prior for the worker's threads."""
        threads = max(1, int(self.setup.job.get("render", {}).get("threads") or 1))
        return self.setup.measured_rate_s or RATE_PRIOR_CPU_S / threads

    def expected_s(self) -> float:
        """Expected seconds of the frame in progress (the first unfinished one in the worker's order)."""
        current = next((f for f in self.frames if f["id"] not in self.done), None)
        return 0.0 if current is None else frame_work(current, self.setup.width, self.setup.height) * self.rate_s()

    def limit_s(self) -> float:
        """Silence allowed now: a fixed ``frame_timeout``, or the scaled limit of the frame in progress."""
        if self.setup.frame_timeout_s is not None:
            return self.setup.frame_timeout_s + (60.0 if not self.done else 0.0)
        startup = WORKER_STARTUP_S if not self.done else 0.0
        return startup + max(TIMEOUT_FLOOR_S, TIMEOUT_SAFETY * self.expected_s())

    def describe(self) -> str:
        """One line for the log: what the limit was based on."""
        current = next((f["id"] for f in self.frames if f["id"] not in self.done), "?")
        if self.setup.frame_timeout_s is not None:
            return f"frame {current}: render.frame_timeout = {self.setup.frame_timeout_s:g} s"
        basis = "measured" if self.setup.measured_rate_s else "prior"
        return (f"frame {current}: expected {self.expected_s():.0f} s at {1e9 * self.rate_s():.0f} ns per "
                f"pixel-sample ({basis}), limit {self.limit_s():.0f} s")


def frame_seed(seed: int, index: int) -> int:
    """Deterministic per-frame Cycles seed."""
    return int((seed * 1_000_003 + index * 7919) % 2_147_483_647)


def projected_box(points_body: np.ndarray, cam_pos: np.ndarray, R_cam_from_body: np.ndarray, focal_px: float,
                  cx: float, cy: float) -> tuple[float, float, float, float] | None:
    """Pixel box (u0, v0, u1, v1) of points seen by a pinhole camera; None if any point is behind it."""
    cam = (points_body - cam_pos) @ R_cam_from_body.T
    if np.any(cam[:, 2] <= 0):
        return None
    u = cx + focal_px * cam[:, 0] / cam[:, 2]
    v = cy + focal_px * cam[:, 1] / cam[:, 2]
    return float(u.min()), float(v.min()), float(u.max()), float(v.max())


def system_box(extent, others):
    """The union of projected boxes; None (the whole frame) when any is None (a point behind the camera)."""
    boxes = [extent, *others]
    if any(b is None for b in boxes):
        return None
    return (min(b[0] for b in boxes), min(b[1] for b in boxes), max(b[2] for b in boxes), max(b[3] for b in boxes))


def frame_specs(model, arrays: dict, hull_body_m: np.ndarray, samples: int,
                secondary_hulls: list[np.ndarray] = ()) -> list[dict]:
    """Per-frame worker specs (pose, Sun, crop or zoom, seed) from the scene arrays.

    ``crop`` is the render window (:func:`pipeline.boxes.projection_window`): a box, None for the whole
    frame, or :data:`pipeline.boxes.EMPTY` when the body is out of view (such a frame is not rendered).
    A multiple system (``secondary_hulls``, one per secondary, in its own body frame): each frame's spec
    also has ``secondaries`` (each one's centre ``pos_m`` and rotation ``R_primary_from_sec`` in the
    primary's body frame), the window covers every body, and no frame is zoomed (a sub-pixel system is
    rendered at the frame's own pixels, the flux sampled by Cycles' box filter there).
    """
    inst, r = model.instrument, model.render
    focal_px = inst.focal_length / inst.pixel_pitch
    cx, cy = inst.width / 2.0, inst.height / 2.0
    specs = []
    for k in range(arrays["t_s"].size):
        R_cb = arrays["R_cam_from_body"][k]
        pos = arrays["cam_pos_body_m"][k]
        d_sun = float(np.linalg.norm(arrays["body_r_m"][k]))
        spec = {"id": f"f{k:04d}", "index": k, "cam_pos_m": pos.tolist(), "R_body_from_cam": R_cb.T.tolist(),
                "sun_dir": arrays["sun_dir_body"][k].tolist(), "sun_angle_rad": 2.0 * math.asin(SUN_RADIUS_M / d_sun),
                "seed": frame_seed(r.seed, k), "samples": samples}
        others = []
        if len(secondary_hulls):
            spec["secondaries"] = []
            for j, hull in enumerate(secondary_hulls):
                p_j, R_j = arrays["sec_pos_body_m"][k, j], arrays["R_body_from_sec"][k, j]
                spec["secondaries"].append({"pos_m": p_j.tolist(), "R_primary_from_sec": R_j.tolist()})
                others.append(projected_box(hull @ R_j.T + p_j, pos, R_cb, focal_px, cx, cy))
        if others:
            spec["crop"] = projection_window(system_box(projected_box(hull_body_m, pos, R_cb, focal_px, cx, cy),
                                                        others), r.crop_margin, inst.width, inst.height)
        elif arrays["apparent_diameter_px"][k] < SUBPIXEL_PX:
            # zoomed render on the nominal boresight; the compose stage places the flux
            R_nom = arrays["R_cam_from_icrf_nominal"][k] @ arrays["R_body_from_icrf"][k].T
            zoom = ZOOM_TARGET_PX / max(arrays["apparent_diameter_px"][k], 1e-6)
            spec.update(R_body_from_cam=R_nom.T.tolist(), zoom=zoom, crop=None)
            cam = -pos @ R_cb.T  # body centre in the actual camera
            spec["body_centre_px"] = [cx + focal_px * cam[0] / cam[2], cy + focal_px * cam[1] / cam[2]]
        else:
            extent = projected_box(hull_body_m, pos, R_cb, focal_px, cx, cy)
            spec["crop"] = projection_window(extent, r.crop_margin, inst.width, inst.height)
        specs.append(spec)
    return specs


@dataclass
class RenderSetup:
    """What every render engine needs for one stage run, built once (see :func:`render_setup`).

    Attributes
    ----------
    folder : Path
        Temporary folder holding the mesh copies (``vertices.npy``, ``faces.npy``) and job files.
    vertices, faces : ndarray
        The truth mesh [m], body-fixed frame.
    samples : int
        Samples per pixel; ``samples_why`` says how they were chosen.
    specs : dict
        Frame id -> worker spec (pose, Sun, crop or zoom, seed) from :func:`frame_specs`.
    job : dict
        The Cycles worker's job without its frames (JSON-native).
    width, height : int
        Frame size [px].
    focal_px : float
        Focal length [px].
    reflectance : str
        Reflectance law; ``albedo`` its parameter (:func:`model_albedo`), ``roughness`` Oren-Nayar's.
    frame_timeout_s : float or None
        A worker silent this long per frame is stopped; None: scaled from the expected work
        (:class:`Heartbeat`).
    measured_rate_s : float or None
        Wall seconds per pixel-sample of the slowest frame rendered so far in this run.
    device_used : str or None
        The device a worker reported (``NOTE device``), once one has.
    engine_state : object
        What the render engine keeps for the run (:meth:`pipeline.render.engines.RenderEngine.prepare`).
    """

    folder: Path
    vertices: np.ndarray
    faces: np.ndarray
    samples: int
    samples_why: str
    specs: dict
    job: dict
    width: int
    height: int
    focal_px: float
    reflectance: str
    albedo: float
    roughness: float
    frame_timeout_s: float | None
    device_used: str | None = None
    measured_rate_s: float | None = None
    engine_state: object = None
    secondaries: list = field(default_factory=list)  # multiple system: SecondarySetup per secondary


@dataclass
class SecondarySetup:
    """A secondary's mesh [m] (its own body frame) and surface, as the engines need them."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    reflectance: str
    albedo: float
    roughness: float


def material_spec(body) -> dict:
    """The worker's material of a body (reflectance law, its parameter, texture)."""
    return {"model": body.reflectance, "albedo": model_albedo(body), "roughness": body.roughness,
            "variation": body.albedo_variation, "seed": body.seed}


def render_setup(model, arrays: dict, vertices: np.ndarray, faces: np.ndarray, folder: Path,
                 threads: int, secondaries: list = ()) -> RenderSetup:
    """The run's :class:`RenderSetup` from the project model, the scene arrays and the truth mesh.

    The mesh is saved into ``folder`` for the worker processes; ``threads`` is each worker's CPU share.
    ``secondaries``: the truth meshes ``(vertices, faces)`` of a multiple system's secondaries (in the
    order of ``model.secondaries``), each in its own body frame.
    """
    from scipy.spatial import ConvexHull

    np.save(folder / "vertices.npy", vertices)
    np.save(folder / "faces.npy", faces)
    hull = vertices[ConvexHull(vertices).vertices]
    d_sun = float(np.linalg.norm(arrays["body_r_m"][arrays["t_s"].size // 2]))
    if model.render.samples == "auto":
        samples, why = auto_samples(model, d_sun)
    else:
        samples, why = int(model.render.samples), "set in the project"
    inst, body = model.instrument, model.body
    job = {
        "scene_unit_m": 0.5 * body.diameter, "max_radius_m": float(np.linalg.norm(vertices, axis=1).max()),
        "mesh": {"vertices": str(folder / "vertices.npy"), "faces": str(folder / "faces.npy")},
        "material": material_spec(body),
        # the worker resolves 'AUTO' and 'GPU' to an available GPU backend, else the CPU (it reports which)
        "render": {"samples": samples, "max_bounces": model.render.max_bounces, "denoise": model.render.denoise,
                   "device": model.render.device, "adaptive_threshold": model.render.adaptive_threshold,
                   "passes": list(model.render.passes), "threads": threads},
        "camera": {"width": inst.width, "height": inst.height, "focal_mm": inst.focal_length * 1e3,
                   "pitch_mm": inst.pixel_pitch * 1e3},
        "zoom_size_px": ZOOM_SIZE_PX,
    }
    extra, hulls = [], []
    for k, ((v_k, f_k), sec) in enumerate(zip(secondaries, model.secondaries)):
        np.save(folder / f"vertices_{k + 1}.npy", v_k)
        np.save(folder / f"faces_{k + 1}.npy", f_k)
        hulls.append(v_k[ConvexHull(v_k).vertices])
        extra.append(SecondarySetup(sec.name, v_k, f_k, sec.reflectance, model_albedo(sec), sec.roughness))
        job.setdefault("secondaries", []).append({
            "name": sec.name, "max_radius_m": float(np.linalg.norm(v_k, axis=1).max()), "material": material_spec(sec),
            "mesh": {"vertices": str(folder / f"vertices_{k + 1}.npy"), "faces": str(folder / f"faces_{k + 1}.npy")}})
    return RenderSetup(folder, vertices, faces, samples, why,
                       {s["id"]: s for s in frame_specs(model, arrays, hull, samples, hulls)}, job,
                       inst.width, inst.height, inst.focal_length / inst.pixel_pitch, body.reflectance,
                       model_albedo(body), body.roughness,
                       None if model.render.frame_timeout == "auto" else float(model.render.frame_timeout),
                       secondaries=extra)


def launch_worker(job: dict, frames: list[dict], folder: Path, token, timeout_s: float | None, on_line,
                  idle_timeout_s=None):
    """Run one Cycles worker process on ``frames`` (its job file is written to, and removed from, ``folder``;
    a unique name, so chunks can run in parallel); ``idle_timeout_s`` (a callable) is the heartbeat
    limit of :func:`pipeline.jobs.run_process`, e.g. :meth:`Heartbeat.limit_s`.

    Returns the :class:`pipeline.jobs.ProcessResult`; frame progress arrives through ``on_line``.
    """
    import tempfile

    from ..jobs import run_process

    fd, name = tempfile.mkstemp(prefix="job-", suffix=".json", dir=folder)
    job_path = Path(name)
    with os.fdopen(fd, "w") as handle:
        handle.write(json.dumps({**job, "frames": frames}))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(PACKAGE_ROOT), os.environ.get("PYTHONPATH", "")]))
    try:
        return run_process([sys.executable, "-m", f"{__package__}.worker", str(job_path)], token=token,
                           timeout_s=timeout_s, env=env, on_line=on_line, idle_timeout_s=idle_timeout_s)
    finally:
        job_path.unlink(missing_ok=True)
