"""Frame images: EXR reading with the crop window placed, stretches and report strips (no GUI)."""

from __future__ import annotations

import numpy as np


def read_exr_layer(path, layer: str = "ViewLayer.Combined") -> np.ndarray:
    """Pixels of one layer of a (multilayer) EXR file as float32 (H, W, C)."""
    import OpenEXR

    channels = OpenEXR.File(str(path)).channels()
    if layer in channels:
        return np.asarray(channels[layer].pixels, dtype=np.float32)
    for name, channel in channels.items():
        if name.endswith(layer.split(".")[-1]):
            return np.asarray(channel.pixels, dtype=np.float32)
    raise KeyError(f"{path}: no layer {layer!r} (has {', '.join(channels)})")


def write_exr(path, channels: dict[str, np.ndarray]) -> None:
    """Write float32 channels (each (H, W)) to a ZIP-compressed scanline EXR."""
    import OpenEXR

    data = {name: np.ascontiguousarray(a, dtype=np.float32) for name, a in channels.items()}
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}, data).write(str(path))


INDEX_CHANNEL = "ViewLayer.Object Index.X"  # a multiple system: body number per pixel (Cycles' object index pass)


def body_number(mean_index: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """The body number of each pixel (0: sky, 1: primary, k + 1: secondary k) from the coverage-weighted
    mean number of its sub-pixels: the body covering most of the pixel's covered part."""
    covered = np.where(alpha > 0, mean_index / np.maximum(alpha, 1e-12), 0.0)
    return np.where(alpha > 0.5, np.rint(covered), 0.0).astype(np.float32)


def body_index_frame(path, facts: dict, width: int, height: int) -> np.ndarray:
    """The body number of every pixel of a multiple system's frame, placed in the full frame (int16;
    0 sky, 1 primary, k + 1 secondary k); zeros for an empty frame."""
    out = np.zeros((height, width), dtype=np.int16)
    if facts.get("empty") or facts.get("zoom"):
        return out
    import OpenEXR

    # Blender writes each pass as its own part of a multi-part file; the quick-look one single-part file
    px = None
    for part in OpenEXR.File(str(path)).parts:
        for name, channel in part.channels.items():
            if "Object Index" in name or "IndexOB" in name:
                px = np.asarray(channel.pixels, dtype=np.float32)
    if px is None:
        raise KeyError(f"{path}: no object index channel (a multiple system's frame has one)")
    px = px[..., 0] if px.ndim == 3 else px
    x0, y0 = (facts["crop"][0], facts["crop"][1]) if facts.get("crop") else (0, 0)
    h, w = px.shape[:2]
    out[y0:y0 + h, x0:x0 + w] = np.rint(px).astype(np.int16)
    return out


def full_frame(path, facts: dict, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Radiance per unit irradiance and alpha of a rendered frame, placed in the full frame.

    ``path`` is the frame's EXR, ``facts`` its render facts (``crop`` window, ``empty``, ``zoom``):
    an empty or zoomed (sub-pixel) frame gives zeros.
    """
    radiance = np.zeros((height, width), dtype=np.float32)
    alpha = np.zeros((height, width), dtype=np.float32)
    if facts.get("empty") or facts.get("zoom"):
        return radiance, alpha
    px = read_exr_layer(path)
    x0, y0 = (facts["crop"][0], facts["crop"][1]) if facts.get("crop") else (0, 0)
    h, w = px.shape[:2]
    radiance[y0:y0 + h, x0:x0 + w] = px[..., 0]
    alpha[y0:y0 + h, x0:x0 + w] = px[..., 3]
    return radiance, alpha


def asinh_stretch(image: np.ndarray, soft: float = 0.02) -> np.ndarray:
    """Display stretch to [0, 1]: asinh(x / (soft * max)) normalised (keeps faint limbs and stars visible)."""
    peak = float(np.max(image)) if image.size else 0.0
    if peak <= 0:
        return np.zeros_like(image, dtype=np.float32)
    scale = soft * peak
    return (np.arcsinh(image / scale) / np.arcsinh(peak / scale)).astype(np.float32)


def pick_names(names: list[str], count: int = 8) -> list[str]:
    """Up to ``count`` evenly spaced names of the sorted ``names`` (a report's frame strip)."""
    names = sorted(names)
    if not names:
        return []
    return [names[round(i)] for i in np.linspace(0, len(names) - 1, min(count, len(names)))]


def strip_png(images: list[np.ndarray], names: list[str], aspect: float) -> bytes:
    """PNG of images side by side on a common, outlier-robust scale (gamma 2.2)."""
    from .. import report as rep

    lit = np.concatenate([im[im > 0].ravel() for im in images] + [np.zeros(1)])
    scale = float(np.percentile(lit, 99.5)) or 1.0
    fig = rep.new_figure(1.6 * len(images), 1.6 * aspect + 0.4)
    for k, (name, image) in enumerate(zip(names, images), start=1):
        ax = fig.add_subplot(1, len(images), k)
        ax.imshow(np.clip(image / scale, 0, 1) ** (1 / 2.2), cmap="gray", vmin=0, vmax=1)
        ax.set_title(name, fontsize=7)
        ax.axis("off")
    return rep.figure_png(fig)
