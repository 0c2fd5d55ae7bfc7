"""Reading stage results from the cache for the result tabs (no Qt).

The tabs look up each stage's entry by the key the current project gives it
(:func:`pipeline.staleness.stage_states`), so they always show the results of
the parameters on screen, and "not run yet" when that key has no entry.
"""

from __future__ import annotations

import numpy as np

STRETCHES = ("linear", "log", "asinh")


def item_entry(cache, entry, item: str):
    """The cache entry of one item (e.g. ``"f0007"``) of a stage entry, or None (not run, or gone)."""
    if entry is None or item not in entry.item_names():
        return None
    try:
        return entry.item(item)
    except FileNotFoundError:  # removed from the cache since the key was looked up: show "missing"
        return None


def frame_item(k: int) -> str:
    """Item id of frame ``k``."""
    return f"f{k:04d}"


def read_png(path) -> np.ndarray | None:
    """A PNG as an array (8/16 bit kept), or None when absent."""
    import cv2

    if not path.is_file():
        return None
    return cv2.imread(str(path), cv2.IMREAD_UNCHANGED)


def frame_image(cache, states: dict, kind: str, k: int, instrument) -> tuple[np.ndarray | None, str]:
    """One frame of a stage for display: ``kind`` is 'raw', 'composed' or 'compressed'.

    Returns the image (float radiance per unit irradiance for raw, ADU otherwise) and
    its unit, or ``(None, reason)``.
    """
    stage = {"raw": "render", "composed": "compose", "compressed": "compress"}[kind]
    state = states.get(stage)
    if state is None or state.entry is None:
        return None, f"{stage} not run yet for these parameters"
    entry = item_entry(cache, state.entry, frame_item(k))
    if entry is None:
        return None, f"{stage}: frame {k} missing"
    if kind == "raw":
        from pipeline.stages.render import rendered_frame

        return rendered_frame(entry, instrument)[0], "radiance / irradiance [1/sr]"
    from pipeline.stages.compose import SCIENCE
    from pipeline.stages.compress import DECODED

    image = read_png(entry.file(SCIENCE if kind == "composed" else DECODED))
    if image is None:
        return None, f"{stage}: frame {k} has no image (lost on the link?)"
    return image, "ADU"


def stretch(image: np.ndarray, how: str, lo: float | None = None, hi: float | None = None) -> np.ndarray:
    """Display stretch to 0..1: 'linear', 'log' (log1p of 1000 x) or 'asinh' (soft 2 % of the peak)."""
    x = image.astype(np.float64)
    lo = float(np.min(x)) if lo is None else lo
    hi = float(np.max(x)) if hi is None else hi
    span = hi - lo if hi > lo else 1.0
    x = np.clip((x - lo) / span, 0.0, 1.0)
    if how == "log":
        return np.log1p(1000.0 * x) / np.log1p(1000.0)
    if how == "asinh":
        return np.arcsinh(x / 0.02) / np.arcsinh(1.0 / 0.02)
    return x


def settings(model) -> list[tuple[str, float | None]]:
    """Codec settings of a project: the one sent first, then the rate-distortion ones."""
    from pipeline.stages.compress import codec_settings

    return codec_settings(model.compression)


def difference(cache, states: dict, k: int, setting: tuple[str, float | None] | None = None):
    """Signed difference decoded - composed of frame ``k`` (int64) on the pixels that were sent.

    ``setting`` None: the frame as received (the stage's ``decoded.png``); otherwise that codec setting
    is applied to the composed frame here (as the stage measured it). Returns ``(diff, label)`` or None.
    See :mod:`app.compression_results`, which also gives the original and decoded pixels.
    """
    from .compression_results import difference as _difference

    return _difference(cache, states, k, setting)


def per_frame_metrics(cache, entry) -> list[dict]:
    """The metrics of every compressed frame (item results), sorted by frame."""
    rows = []
    for item in entry.item_names():
        e = item_entry(cache, entry, item)
        if e is not None:
            rows.append({"frame": item, **{k: v for k, v in e.result.items() if not isinstance(v, (list, dict))}})
    return rows


def flat_numbers(result: dict, prefix: str = "") -> dict[str, float]:
    """Numeric leaves of a nested result mapping as ``{"a.b": value}`` (lists left out)."""
    out: dict[str, float] = {}
    for key, value in (result or {}).items():
        if isinstance(value, bool):
            continue
        if isinstance(value, (int, float)):
            out[prefix + key] = float(value)
        elif isinstance(value, dict):
            out.update(flat_numbers(value, f"{prefix}{key}."))
    return out


def format_axis(value):
    """A study axis value for a table cell: numbers stay numbers, quantities and tables become text."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return value
    if isinstance(value, dict):
        return ", ".join(f"{k}={v}" for k, v in value.items())
    return str(value)


def largest_error(cache, entry) -> int:
    """Largest |error| [ADU] over every frame and codec setting of a compress entry (the fixed scale)."""
    worst = int(entry.result.get("max_abs_error") or 0)
    for item in entry.item_names():
        e = item_entry(cache, entry, item)
        if e is not None:
            worst = max([worst] + [int(p.get("max_abs_error", 0)) for p in e.result.get("rd", [])])
    return worst


def overlay_frame(ctx, k: int, preview=None) -> tuple[np.ndarray, str] | None:
    """The frame laid over the 3D camera view: ``(image, label)`` or None.

    The render stage's frame ``k`` (Cycles, or the engine the project names) when the render stage has it for the parameters on screen
    (radiance, asinh-stretched so that a dim limb still shows its outline), else the quick-look
    preview when it shows frame ``k``.
    """
    if ctx is not None and ctx.project is not None and ctx.states:
        state = ctx.states.get("render")
        entry = item_entry(ctx.cache, state.entry, frame_item(k)) if state is not None else None
        if entry is not None:
            from pipeline.render.images import asinh_stretch
            from pipeline.stages.render import rendered_frame

            radiance = rendered_frame(entry, ctx.project.model.instrument)[0]
            return asinh_stretch(radiance), f"rendered frame {k} ({ctx.project.model.render.engine})"
    if preview is not None and getattr(preview, "shown_frame", -1) == k and preview.last_image is not None:
        return preview.last_image, f"quick-look of frame {k}"
    return None
