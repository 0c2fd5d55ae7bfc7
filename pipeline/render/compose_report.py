"""Report figures of the compose stage: science-frame strip and calibrated-vs-raw comparison."""

from __future__ import annotations

import numpy as np

from .. import report as rep
from .images import full_frame, pick_items, strip_png


def _science(entry) -> np.ndarray:
    import cv2

    return cv2.imread(str(entry.file("science.png")), cv2.IMREAD_UNCHANGED).astype(np.float64)


def science_strip(ctx, entry) -> bytes | None:
    """Evenly spaced science frames (raw ADU, common scale)."""
    picked = pick_items(entry)
    if not picked:
        return None
    inst = ctx.model.instrument
    return strip_png([_science(ctx.cache.get(key)) for _, key in picked], [n for n, _ in picked],
                     inst.height / inst.width)


def calibrated_vs_raw(ctx, entry) -> bytes | None:
    """Closest-approach frame: rendered radiance, science ADU, and a row profile of both in electrons."""
    from .sensor import gain_e_per_adu

    items = entry.meta.get("items", {})
    if not items:
        return None
    inst, sensor = ctx.model.instrument, ctx.model.sensor
    name = sorted(items)[len(items) // 2]
    render_items = ctx.cache.get(entry.meta.get("upstream", {}).get("render", "")) if entry.meta.get("upstream") else None
    science = _science(ctx.cache.get(items[name]))
    fig = rep.new_figure(10.0, 3.0)
    ax = fig.add_subplot(1, 3, 2)
    ax.imshow(science, cmap="gray")
    ax.set_title(f"science {name} [ADU, {inst.bit_depth} bit]", fontsize=8)
    ax.axis("off")
    if render_items is not None and name in render_items.meta.get("items", {}):
        radiance = full_frame(ctx.cache.get(render_items.meta["items"][name]), inst.width, inst.height)[0]
        ax0 = fig.add_subplot(1, 3, 1)
        ax0.imshow(radiance, cmap="gray")
        ax0.set_title("rendered radiance / irradiance [1/sr]", fontsize=8)
        ax0.axis("off")
    from .images import read_exr_layer

    expected = read_exr_layer(ctx.cache.get(items[name]).file("expected_e.exr"), "Y")
    row = int(np.argmax(expected.sum(axis=1)))
    ax2 = fig.add_subplot(1, 3, 3)
    gain = gain_e_per_adu(sensor, inst.bit_depth)
    ax2.plot((science[row] - sensor.bias) * gain, lw=0.8, label="science (ADU - bias) x gain")
    ax2.plot(expected[row], lw=1.0, label="expected e-")
    ax2.set_xlabel("column [px]")
    ax2.set_ylabel("electrons")
    ax2.legend(fontsize=7)
    ax2.set_title(f"row {row}", fontsize=8)
    fig.tight_layout()
    return rep.figure_png(fig)
