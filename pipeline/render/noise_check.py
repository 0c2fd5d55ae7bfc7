"""Measured render noise of a run: the closest-approach frame rendered twice per sample count.

For N in {N/16, N/4, N} (N = the run's sample count) the frame is rendered with two seeds; the render
noise per pixel is the RMS of the difference over body pixels divided by sqrt(2), relative to the
mean signal, over the lit body pixels (above 20 % of the peak). It is compared with the sensor's shot noise at the same pixels (1/sqrt(e-), electrons
from the radiometric chain), the quantity ``render.samples = "auto"`` aims to stay below a fraction of.
This is the speed-against-error plot of a run's report; ``benchmarks/bench_render.py`` covers more.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np


def measure(setup, arrays: dict, instrument, exposure_s: float, noise_fraction: float, folder: Path,
            token) -> dict | None:
    """Render the check frames into ``folder/noise_check`` and return the measured points.

    ``setup`` is the run's :class:`pipeline.render.job.RenderSetup`, ``arrays`` the scene's per-frame
    arrays (``distance_m``, ``body_r_m``).
    """
    from ..boxes import EMPTY
    from .images import read_exr_layer
    from .job import Heartbeat, launch_worker
    from .photometry import pixel_reference_flux

    specs = [s for s in setup.specs.values() if s.get("crop") is not EMPTY and not s.get("zoom")]
    if not specs:
        return None
    k = min(range(len(specs)), key=lambda i: arrays["distance_m"][specs[i]["index"]])
    base = specs[k]
    n = setup.samples
    counts = sorted({max(1, n // 16), max(1, n // 4), n})
    out = folder / "noise_check"
    out.mkdir()
    frames = []
    for spp in counts:
        for rep in (0, 1):
            frames.append({**base, "id": f"s{spp}r{rep}", "samples": spp, "seed": base["seed"] + 7919 * (rep + 1),
                           "out": str(out / f"s{spp}r{rep}.exr")})
    seconds: dict[str, float] = {}

    def on_line(line: str) -> None:
        parts = line.split()
        if len(parts) == 3 and parts[0] == "FRAME":
            seconds[parts[1]] = float(parts[2])

    beat = Heartbeat(setup, frames)

    def on_line_beat(line: str) -> None:
        on_line(line)
        parts = line.split()
        if len(parts) == 3 and parts[0] == "FRAME":
            beat.finished(parts[1], float(parts[2]))

    launch_worker(setup.job, frames, out, token, None, on_line_beat, idle_timeout_s=beat.limit_s)
    inst = instrument
    d_sun = float(np.linalg.norm(arrays["body_r_m"][base["index"]]))
    rate = math.pi * pixel_reference_flux(d_sun, inst) * inst.quantum_efficiency * exposure_s
    points = []
    shot_rel = None
    for spp in counts:
        names = [f"s{spp}r{r}" for r in (0, 1)]
        if not all(n in seconds for n in names):
            continue
        a, b = (read_exr_layer(out / f"{n}.exr") for n in names)
        signal = 0.5 * (a[..., 0] + b[..., 0])
        # lit body pixels only: the unlit side has neither render nor shot noise worth comparing
        body = (a[..., 3] > 0.99) & (b[..., 3] > 0.99) & (signal > 0.2 * float(signal.max()))
        mean = float(0.5 * (a[..., 0][body] + b[..., 0][body]).mean()) if body.any() else 0.0
        if mean <= 0:
            continue
        noise = float(np.sqrt(np.mean((a[..., 0][body] - b[..., 0][body]) ** 2) / 2.0)) / mean
        electrons = 0.5 * (a[..., 0][body] + b[..., 0][body]) * rate
        shot_rel = float(np.sqrt(np.mean(1.0 / np.maximum(electrons, 1e-9)))) if electrons.size else None
        points.append({"spp": spp, "seconds": 0.5 * sum(seconds[n] for n in names), "noise_rel": noise})
    for f in out.glob("*.exr"):  # keep the folder small: the numbers are what matters
        f.unlink()
    out.rmdir()
    if not points:
        return None
    return {"frame": base["id"], "points": points, "shot_noise_rel": shot_rel,
            "target_rel": None if shot_rel is None else noise_fraction * shot_rel}


def excess_warning(check: dict) -> str | None:
    """A plain-language warning when the measured render noise exceeds its target, else ``None``.

    The target is ``render.noise_fraction`` x the sensor's shot noise at the same pixels: render noise
    at a third of the shot noise adds about 5 % to the total (sqrt(1 + 0.33²) = 1.053), so the frames'
    noise is the camera's. Above it the frames carry Monte-Carlo noise a real camera would not have.
    """
    if not check or not check.get("points") or not check.get("target_rel") or not check.get("shot_noise_rel"):
        return None
    last = check["points"][-1]
    noise, target, shot = last["noise_rel"], check["target_rel"], check["shot_noise_rel"]
    if noise <= target:
        return None
    added = 100 * (math.sqrt(1.0 + (noise / shot) ** 2) - 1.0)
    return (f"Render noise {100 * noise:.2f} % at {last['spp']} spp is {noise / target:.1f}x its target "
            f"{100 * target:.2f} % (render.noise_fraction = {target / shot:.2g} x the sensor's shot noise "
            f"{100 * shot:.2f} % at the same pixels): the frames carry Monte-Carlo noise a real camera would "
            f"not have: the total noise is {added:.0f} % above the shot noise alone. Raise render.samples, or set samples = \"auto\".")


def figure(check: dict) -> bytes:
    """Render noise against render time for the checked sample counts, with the shot-noise target."""
    from .. import report as rep

    fig = rep.new_figure(6.0, 3.2)
    ax = fig.add_subplot(111)
    pts = check["points"]
    ax.plot([p["seconds"] for p in pts], [100 * p["noise_rel"] for p in pts], "o-")
    rep.log_axis(ax, "x")
    rep.log_axis(ax, "y")
    for p in pts:
        ax.annotate(f"{p['spp']} spp", (p["seconds"], 100 * p["noise_rel"]), fontsize=7)
    if check.get("target_rel"):
        ax.axhline(100 * check["target_rel"], color="C3", ls="--", lw=1, label="noise_fraction x shot noise")
        ax.axhline(100 * check["shot_noise_rel"], color="gray", ls=":", lw=1, label="shot noise")
        ax.legend(fontsize=7)
    ax.set_xlabel(f"render time of frame {check['frame']} [s]")
    ax.set_ylabel("render noise, RMS over body [%]")
    ax.grid(alpha=0.3, which="both")
    warning = excess_warning(check)
    if warning:
        last = pts[-1]
        ax.plot([last["seconds"]], [100 * last["noise_rel"]], "o", ms=12, mfc="none", mec="#b00020", mew=2)
        ax.set_title(f"ABOVE TARGET: render noise {last['noise_rel'] / check['target_rel']:.1f}x the target "
                     f"at {last['spp']} spp", color="#b00020", fontsize=9, fontweight="bold")
    fig.tight_layout()
    return rep.figure_png(fig)
