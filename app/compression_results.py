"""What the Compression tab shows for a chosen codec setting, read from the compress stage's cache (no Qt).

The compress stage measures every setting of ``compression.rd`` on every frame (each item result's
``rd`` list) besides the setting that is sent. The tab's headline, per-frame table and images follow the
setting picked in the tab: index 0 is the sent one (the stage's own numbers and ``decoded.png``), any
other index is a rate-distortion setting, whose per-frame numbers are the stage's measurements and whose
decoded frame is made here by the same codec on the same sent window.
"""

from __future__ import annotations

import numpy as np

from .results import frame_item, item_entry, read_png


def setting_label(codec: str, level) -> str:
    """``("jpeg", 50)`` -> ``"jpeg @ 50"``; a level of None is the codec's default."""
    return f"{codec} @ {format(level, 'g') if level is not None else 'default'}"


def _same_level(a, b) -> bool:
    if a is None or b is None:
        return a is b
    return float(a) == float(b)


def _point(result: dict, setting) -> dict | None:
    codec, level = setting
    return next((p for p in result.get("rd", []) if p.get("codec") == codec and _same_level(p.get("level"), level)),
                None)


def per_frame(cache, entry, settings: list, index: int = 0) -> list[dict]:
    """One row per compressed frame for ``settings[index]``: the stage's metrics of that setting.

    Index 0 (the sent setting) gives the item results' own numbers (as :func:`app.results.per_frame_metrics`);
    another index gives the item's measurement of that rate-distortion setting.
    """
    rows = []
    for item in entry.item_names():
        e = item_entry(cache, entry, item)
        if e is None:
            continue
        if index <= 0:
            rows.append({"frame": item, **{k: v for k, v in e.result.items() if not isinstance(v, (list, dict))}})
            continue
        p = _point(e.result, settings[index])
        if p is not None:
            rows.append({"frame": item, **{k: v for k, v in p.items() if k not in ("codec", "level")
                                           and not isinstance(v, (list, dict))}})
    return rows


def summary(cache, entry, settings: list, index: int, bit_depth: int) -> dict:
    """Headline numbers of ``settings[index]`` over all frames, in the sent setting's terms.

    Keys: ``codec``, ``level``, ``sent`` (bool), ``frames``, ``bytes``, ``ratio`` (raw bytes / bytes),
    ``bpp`` (bits per pixel of the whole frames), ``psnr_db_mean`` (None: lossless on every frame),
    ``ssim_mean``, ``max_abs_error`` [ADU].
    """
    r = entry.result
    if index <= 0:
        return {"codec": r["codec"], "level": r["level"], "sent": True, "frames": r["frames"], "bytes": r["bytes"],
                "ratio": r["ratio"], "bpp": r["bpp"], "psnr_db_mean": r["psnr_db_mean"], "ssim_mean": r["ssim_mean"],
                "max_abs_error": r["max_abs_error"]}
    rows = per_frame(cache, entry, settings, index)
    codec, level = settings[index]
    total = int(sum(p["bytes"] for p in rows))
    pixels = r["raw_bytes"] / ((bit_depth + 7) // 8) * (len(rows) / max(r["frames"], 1))

    def mean(key):
        vals = [p[key] for p in rows if p.get(key) is not None]
        return float(np.mean(vals)) if vals else None

    return {"codec": codec, "level": level, "sent": False, "frames": len(rows), "bytes": total,
            "ratio": (r["raw_bytes"] * len(rows) / max(r["frames"], 1)) / max(total, 1),
            "bpp": 8.0 * total / max(pixels, 1.0), "psnr_db_mean": mean("psnr_db"), "ssim_mean": mean("ssim"),
            "max_abs_error": max((int(p.get("max_abs_error", 0)) for p in rows), default=0)}


def headline(s: dict) -> str:
    """One-line rich text of a :func:`summary`."""
    psnr = "lossless" if s["psnr_db_mean"] is None else f"mean PSNR {s['psnr_db_mean']:.2f} dB"
    ssim = "" if s["ssim_mean"] is None else f", SSIM {s['ssim_mean']:.4f}"
    what = "sent" if s["sent"] else "rate-distortion setting, not sent"
    return (f"<b>{setting_label(s['codec'], s['level'])}</b> ({what}): {s['frames']} frames, {s['bytes']:,} bytes "
            f"(ratio {s['ratio']:.2f}, {s['bpp']:.3f} bit/px), {psnr}{ssim}, max |error| {s['max_abs_error']} ADU")


def decoded_frame(cache, states: dict, k: int, setting=None):
    """Original and decoded pixels of frame ``k`` on the window that was sent.

    ``setting`` None: the frame as received (the stage's ``decoded.png``); otherwise that codec setting is
    applied to the composed frame here, as the stage measured it. Returns ``(original, decoded, label)``
    (arrays of the composed frame's dtype) or None when the frame or a stage result is missing.
    """
    comp, compose = states.get("compress"), states.get("compose")
    if comp is None or comp.entry is None or compose is None or compose.entry is None:
        return None
    sent_entry = item_entry(cache, comp.entry, frame_item(k))
    ref_entry = item_entry(cache, compose.entry, frame_item(k))
    if sent_entry is None or ref_entry is None:
        return None
    from pipeline.stages.compose import SCIENCE
    from pipeline.stages.compress import DECODED

    reference = read_png(ref_entry.file(SCIENCE))
    if reference is None:
        return None
    window = sent_entry.result.get("crop")
    x0, y0, x1, y1 = window or (0, 0, reference.shape[1], reference.shape[0])
    sent = np.ascontiguousarray(reference[y0:y1, x0:x1])
    if setting is None:
        received = read_png(sent_entry.file(DECODED))
        if received is None:
            return None
        result = comp.entry.result
        return sent, received[y0:y1, x0:x1], f"{result['codec']} @ {result['level']} (received)"
    from pipeline.compress.codecs import get_codec

    codec_name, level = setting
    codec = get_codec(codec_name)
    decoded = codec.decode(codec.encode(sent, level), sent.shape, sent.dtype)
    return sent, decoded, setting_label(codec_name, level)


def difference(cache, states: dict, k: int, setting=None):
    """Signed difference decoded - composed of frame ``k`` (int64) on the pixels that were sent, and its
    label; None when missing (see :func:`decoded_frame`)."""
    got = decoded_frame(cache, states, k, setting)
    if got is None:
        return None
    original, decoded, label = got
    return decoded.astype(np.int64) - original.astype(np.int64), label
