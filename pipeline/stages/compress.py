"""Compress stage: the chosen codec on every science frame, plus an optional rate-distortion sweep.

Per frame (one cache item): the codestream :func:`stream_name` (``frame.<ext>``; and ``ladder<i>.<ext>``
per budget setting), :data:`DECODED` (the frame as received, written losslessly for reconstruction; zeros
outside the crop window when cropping) and the metrics of :func:`pipeline.compress.metrics.frame_metrics`.
With ``compression.crop`` the frame is cut to the body's box plus ``crop_margin`` (the window is stored in
the item result) and the uncropped stream is measured as well, so the report compares data volumes.
``compression.rd`` lists extra (codec, levels) settings measured on the same frames for rate-distortion
curves. Frames are independent items, run ``--jobs`` at a time (the codecs release the GIL), at most that
many frames in memory. With a downlink budget the frames as received are the stage's :data:`DOWNLINK`.
"""

from __future__ import annotations

import time
from pathlib import Path

from .. import report as rep
from ..boxes import EMPTY, from_json
from ..registry import backend_key
from ..stage import Stage, StageContext, section_params
from .compose import science_frame
from .render import rendered_frame
from .scene import frame_arrays

DECODED = "decoded.png"
DOWNLINK = "downlink/"


def stream_name(extension: str, ladder: int | None = None) -> str:
    """File name of a frame's codestream (``ladder``: the budget ladder setting it was coded with)."""
    return f"frame.{extension}" if ladder is None else f"ladder{ladder}.{extension}"


def codec_settings(compression) -> list[tuple[str, float | None]]:
    """The (codec, level) settings of a compression section: the one sent first, then the rate-distortion ones."""
    return [(compression.codec, compression.level)] + [(s.codec, lv) for s in compression.rd for lv in s.levels]


def received_frames(entry) -> dict[str, Path]:
    """Frame name -> received image file of a compress entry, in frame order; frames lost are absent.

    With a downlink budget the received frames are the stage's :data:`DOWNLINK` ``fXXXX.png``;
    otherwise each item's :data:`DECODED`.
    """
    folder = entry.file(DOWNLINK)
    if folder.is_dir():
        return {p.stem: p for p in sorted(folder.glob("f*.png"))}
    out = {}
    for name, item in entry.items().items():
        path = item.file(DECODED)
        if path.exists():
            out[name] = path
    return out


class CompressStage(Stage):
    """Lossless and lossy codecs, metrics, difference images and rate-distortion."""

    name = "compress"
    title = "Compression"
    STAGE_VERSION = 3  # 3: the level's cost against the codec's default level measured on the middle frame
    depends_on = ("scene", "render", "compose")
    outputs = {DOWNLINK: "with a downlink budget: fXXXX.png, each frame as received (lost and unsent frames absent)"}
    item_outputs = {"frame.*": "the codestream sent (extension per codec)",
                    "ladder*.*": "with a downlink budget: the codestream of ladder setting i",
                    DECODED: "the frame as received, lossless PNG (zeros outside the crop window); absent when lost"}

    def params(self, model) -> dict:
        """The compression section, the bit depth, and the versions of the codecs it names."""
        from ..compress.codecs import get_codec

        comp = model.compression
        names = {comp.codec, *(s.codec for s in comp.rd), *(s.codec for s in comp.downlink.ladder)}
        return {"compression": section_params(comp), "bits": model.instrument.bit_depth,
                "codecs": {name: backend_key(get_codec(name)) for name in sorted(names)}}

    def items(self, ctx: StageContext) -> list[str]:
        return [f"f{k:04d}" for k in range(ctx.model.sampling.frames)]

    def run_item(self, ctx: StageContext, item: str, folder: Path) -> dict:
        import cv2
        import numpy as np

        from ..compress.codecs import get_codec

        comp, bits = ctx.model.compression, ctx.model.instrument.bit_depth
        frame = science_frame(ctx.upstream["compose"].item(item))
        rendered = ctx.upstream["render"].item(item)
        body = rendered_frame(rendered, ctx.model.instrument)[1] > 0.5  # for the metrics over the body
        box = from_json(rendered.result["body_box"])  # the box the render stage measured on these pixels
        window = box.grow(comp.crop_margin, frame.shape[1], frame.shape[0]) if comp.crop and box is not EMPTY else None
        x0, y0, x1, y1 = window or (0, 0, frame.shape[1], frame.shape[0])
        sent, sent_body = frame[y0:y1, x0:x1], body[y0:y1, x0:x1]
        codec = get_codec(comp.codec)
        pixels = frame.size
        metrics, received, stream = _measure(codec, comp.level, sent, sent_body, bits, pixels)
        (folder / stream_name(codec.extension)).write_bytes(stream)
        result = {"crop": list(window) if window else None, **metrics}
        link = comp.downlink
        if link.loss != "none" and link.budget is None:
            received, loss = _through_link(codec, stream, sent, link, int(item[1:]))
            result["link"] = loss
        if received is not None:
            decoded = np.zeros_like(frame)
            decoded[y0:y1, x0:x1] = received
            cv2.imwrite(str(folder / DECODED), decoded)
        if link.budget is not None:  # streams kept for the allocation, which then encodes nothing again
            result["ladder_bytes"] = []
            for i, setting in enumerate(link.ladder):
                ladder_codec = get_codec(setting.codec)
                data = ladder_codec.encode(sent, setting.level)
                (folder / stream_name(ladder_codec.extension, i)).write_bytes(data)
                result["ladder_bytes"].append(len(data))
        if window:  # only the size matters for the comparison
            result["uncropped_bytes"] = len(codec.encode(frame, comp.level))
        result["rd"] = []
        for spec in comp.rd:
            rd_codec = get_codec(spec.codec)
            for level in spec.levels:
                m = _measure(rd_codec, level, sent, sent_body, bits, pixels)[0]
                result["rd"].append({"codec": spec.codec, "level": level, **m})
        return result

    def run(self, ctx: StageContext, folder: Path, items) -> dict:
        import numpy as np

        results = [e.result for e in items.values()]
        total = sum(r["bytes"] for r in results)
        inst = ctx.model.instrument
        raw = len(results) * inst.width * inst.height * ((inst.bit_depth + 7) // 8)

        def mean(key, rows):
            vals = [r[key] for r in rows if r.get(key) is not None]
            return float(np.mean(vals)) if vals else None

        downlink = _budget(ctx, folder, items) if ctx.model.compression.downlink.budget is not None else None
        level_cost = _level_cost(ctx, items)
        rd: dict[str, dict] = {}
        for r in results:
            for point in r["rd"]:
                rd.setdefault(f"{point['codec']}@{point['level']:g}", []).append(point)
        return {
            "codec": ctx.model.compression.codec, "level": ctx.model.compression.level, "frames": len(results),
            "bytes": total, "raw_bytes": raw, "ratio": raw / max(total, 1), "bpp": 8.0 * total / (raw / ((inst.bit_depth + 7) // 8)),
            "uncropped_bytes": sum(r.get("uncropped_bytes", r["bytes"]) for r in results),
            "psnr_db_mean": mean("psnr_db", results), "psnr_body_db_mean": mean("psnr_body_db", results),
            "ssim_mean": mean("ssim", results), "max_abs_error": max(r["max_abs_error"] for r in results),
            "altered_percent_mean": mean("altered_percent", results),
            "encode_s_mean": mean("encode_s", results), "decode_s_mean": mean("decode_s", results),
            "rd": [{"codec": pts[0]["codec"], "level": pts[0]["level"], "bytes": sum(p["bytes"] for p in pts),
                    "bpp": mean("bpp", pts), "psnr_db": mean("psnr_db", pts), "ssim": mean("ssim", pts),
                    "altered_percent": mean("altered_percent", pts)} for pts in rd.values()],
            "link_lost_frames": [k for k, e in sorted(items.items()) if e.result.get("link", {}).get("lost")],
            "downlink": downlink, "level_cost": level_cost,
        }

    def report(self, ctx: StageContext, entry) -> list[tuple[str, str]]:
        import numpy as np

        from ..compress.figures import difference_figure, rd_figure

        r = entry.result
        fmt = lambda v, f="{:.2f}": "lossless" if v is None else f.format(v)  # noqa: E731
        rows = [[f"{r['codec']} @ {r['level']}", f"{r['bytes']:,}", f"{r['ratio']:.2f}", f"{r['bpp']:.3f}",
                 fmt(r["psnr_db_mean"]), fmt(r["psnr_body_db_mean"]), f"{r['ssim_mean']:.4f}", r["max_abs_error"],
                 f"{r['altered_percent_mean']:.2f}", f"{1e3 * r['encode_s_mean']:.1f} / {1e3 * r['decode_s_mean']:.1f}"]]
        # the rate-distortion settings encode the same (cropped) frames as the sent codec: the same raw size
        # divided by their bytes is their compression ratio
        rows += [[f"{p['codec']} @ {p['level']:g}", f"{p['bytes']:,}", _ratio(r["raw_bytes"], p["bytes"]),
                  f"{p['bpp']:.3f}", fmt(p["psnr_db"]), "–", f"{p['ssim']:.4f}", "–", f"{p['altered_percent']:.2f}",
                  "–"] for p in r["rd"]]
        html = rep.table(["setting", "bytes", "ratio", "bits/px", "PSNR [dB]", "PSNR body [dB]", "SSIM",
                          "max |err|", "altered [%]", "enc/dec [ms]"], rows, (1, 2, 3, 4, 5, 6, 7, 8))
        if r["rd"]:
            html += (f"<p class='muted'>First row: the sent setting. Ratio: raw frames ({r['raw_bytes']:,} bytes, "
                     f"{r['frames']} x {ctx.model.instrument.width} x {ctx.model.instrument.height} px) / bytes. "
                     "The other rows are the rate-distortion settings (compression.rd) on the same frames; '–': "
                     "body PSNR, max error and codec times are measured for the sent setting only.</p>")
        if r.get("link_lost_frames"):
            html += (f"<p class='failed'>Link losses: {len(r['link_lost_frames'])} frames could not be decoded "
                     f"and are reported lost: {', '.join(r['link_lost_frames'])}.</p>")
        if r.get("downlink"):
            d = r["downlink"]
            html += (f"<p>Downlink budget {d['budget_bytes'] * 8 / 1e6:.3f} Mbit: sent {d['sent_bytes'] * 8 / 1e6:.3f} Mbit; "
                     f"{d['frames_sent']} frames sent, {len(d['not_sent'])} not sent, {len(d['lost'])} lost on the link. "
                     + " ".join(d["notes"]) + "</p>")
            html += rep.table(["setting", "frames"], [[k, v] for k, v in d["settings_used"].items()])
        cost = r.get("level_cost")
        if cost:
            verdict = ("costs much and buys little" if cost["cpu_ratio"] >= 2 and cost["size_gain"] < 0.05 else
                       "worth its cost" if cost["size_gain"] >= 0.05 else "cheap")
            html += (f"<p class='{'failed' if verdict.startswith('costs') else 'muted'}'>Level {cost['level']:g} against "
                     f"the default {cost['default']:g} on the middle frame: {cost['cpu_ratio']:.1f}x the encode CPU "
                     f"({1e3 * cost['cpu_s']:.0f} ms against {1e3 * cost['default_cpu_s']:.0f} ms) for "
                     f"{100 * cost['size_gain']:.1f} % smaller ({cost['bytes']:,} against {cost['default_bytes']:,} "
                     f"bytes): {verdict}.</p>")
        if r["uncropped_bytes"] != r["bytes"]:
            html += (f"<p>Cropping to the body: {r['bytes']:,} bytes sent instead of {r['uncropped_bytes']:,} "
                     f"({100 * r['bytes'] / r['uncropped_bytes']:.1f} %).</p>")
        names = entry.item_names()
        if names:  # the middle frame, on the pixels the metrics were computed on
            name = names[len(names) // 2]
            reference = science_frame(ctx.upstream["compose"].item(name))
            window = entry.item(name).result.get("crop")
            if window:
                x0, y0, x1, y1 = window
                reference = np.ascontiguousarray(reference[y0:y1, x0:x1])
            html += rep.img_tag(difference_figure(reference, codec_settings(ctx.model.compression)),
                                "difference images")
        png = rd_figure(r)
        if png:
            html += rep.img_tag(png, "rate-distortion")
        return [(self.title, html)]


    def study_report(self, points) -> list[tuple[str, str]]:
        """PSNR and data volume of the sent frames across runs, one line per setting of the other axes."""
        groups: dict[str, list[tuple[float, float, str]]] = {}
        for p in points:
            entry = p.entries.get(self.name)
            if entry is None:
                continue
            r = entry.result
            others = ", ".join(f"{k}={v}" for k, v in p.overrides.items() if not k.startswith("compression"))
            psnr = r["psnr_db_mean"] if r["psnr_db_mean"] is not None else float("nan")
            groups.setdefault(others or "all", []).append((r["bpp"], psnr, f"{r['codec']}@{r['level']}"))
        if not groups:
            return []
        fig = rep.new_figure(8.0, 4.0)
        ax = fig.add_subplot(111)
        for label, pts in sorted(groups.items()):
            pts.sort()
            ax.plot([q[0] for q in pts], [q[1] for q in pts], "o-", ms=4, label=label)
        rep.log_axis(ax, "x")
        ax.set_xlabel("bits per pixel sent")
        ax.set_ylabel("PSNR of the sent frames [dB] (lossless runs not drawn)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
        return [("Data volume against quality", rep.img_tag(rep.figure_png(fig), "study rate-distortion"))]


def _ratio(raw_bytes: int, sent_bytes: int) -> str:
    """Compression ratio cell: raw / compressed, or why there is none."""
    if sent_bytes <= 0:
        return "– (no bytes: every frame empty or lost)"
    return f"{raw_bytes / sent_bytes:.2f}"


def _level_cost(ctx, items) -> dict | None:
    """A lossless codec at a level other than its default: both encoded on the middle frame (as sent), CPU
    seconds and bytes, so the report can say when a level costs much and buys little."""
    import numpy as np

    from ..compress.codecs import get_codec

    comp = ctx.model.compression
    codec = get_codec(comp.codec)
    if not codec.lossless or codec.level is None or comp.level is None or comp.level == codec.level.default or not items:
        return None
    names = sorted(items)
    name = names[len(names) // 2]
    frame = science_frame(ctx.upstream["compose"].item(name))
    window = items[name].result.get("crop")
    if window:
        x0, y0, x1, y1 = window
        frame = np.ascontiguousarray(frame[y0:y1, x0:x1])
    out = {}
    for key, level in (("", comp.level), ("default_", codec.level.default)):
        start = time.process_time()
        out[f"{key}bytes"] = len(codec.encode(frame, level))
        out[f"{key}cpu_s"] = time.process_time() - start
    return {"level": comp.level, "default": codec.level.default, "frame": name, **out,
            "cpu_ratio": out["cpu_s"] / max(out["default_cpu_s"], 1e-9),
            "size_gain": 1.0 - out["bytes"] / max(out["default_bytes"], 1)}


def _measure(codec, level, frame, body, bits: int, frame_pixels: int):
    """Encode, decode and score one frame; returns (metrics, decoded frame, codestream)."""
    from ..compress.metrics import frame_metrics

    start = time.perf_counter()
    data = codec.encode(frame, level)
    encode_s = time.perf_counter() - start
    start = time.perf_counter()
    decoded = codec.decode(data, frame.shape, frame.dtype)
    decode_s = time.perf_counter() - start
    return frame_metrics(frame, decoded, len(data), bits, body, encode_s, decode_s, frame_pixels), decoded, data


def _through_link(codec, stream: bytes, sent, link, frame_index: int):
    """Send a stream through the lossy link; returns (decoded or None, facts)."""
    import numpy as np

    from ..compress.codecs import CodecError
    from ..compress.downlink import lost_packets, transmit

    rng = np.random.default_rng((link.seed, frame_index))
    n = -(-len(stream) // link.packet_bytes)
    lost = lost_packets(n, link.loss, rng, link.loss_probability, link.p_good_to_bad, link.p_bad_to_good,
                        link.loss_good, link.loss_bad)
    facts = {"packets": int(n), "packets_lost": int(lost.sum()), "lost": False}
    try:
        decoded = codec.decode(transmit(stream, link.packet_bytes, lost), sent.shape, sent.dtype)
    except CodecError as exc:
        facts.update(lost=True, error=str(exc))
        return None, facts
    facts["damaged_pixels"] = int(np.count_nonzero(decoded != sent))
    return decoded, facts


def _budget(ctx, folder: Path, items) -> dict:
    """Allocate ladder settings under the budget, send them through the link, write ``downlink/f*.png``."""
    import cv2
    import numpy as np

    from ..compress.codecs import get_codec
    from ..compress.downlink import allocate

    comp, link = ctx.model.compression, ctx.model.compression.downlink
    names = sorted(items)
    sizes = np.array([items[n].result["ladder_bytes"] for n in names], dtype=np.float64)
    if link.priority == "closest_approach":
        dist = frame_arrays(ctx.upstream["scene"])["distance_m"]
        priority = np.argsort(np.argsort(dist, kind="stable"), kind="stable")
    else:
        priority = np.arange(len(names))
    choice, notes = allocate(sizes, priority, link.budget / 8.0)
    out = folder / DOWNLINK
    out.mkdir()
    used: dict[str, int] = {}
    lost, sent_bytes = [], 0
    for k, name in enumerate(names):
        if choice[k] < 0:
            continue
        setting = link.ladder[int(choice[k])]
        label = f"{setting.codec} @ {setting.level if setting.level is not None else 'default'}"
        used[label] = used.get(label, 0) + 1
        frame = science_frame(ctx.upstream["compose"].item(name))
        window = items[name].result.get("crop")
        x0, y0, x1, y1 = window or (0, 0, frame.shape[1], frame.shape[0])
        sent = np.ascontiguousarray(frame[y0:y1, x0:x1])
        codec = get_codec(setting.codec)
        stream = items[name].file(stream_name(codec.extension, int(choice[k]))).read_bytes()
        sent_bytes += len(stream)
        received, facts = _through_link(codec, stream, sent, link, k) if link.loss != "none" else \
            (codec.decode(stream, sent.shape, sent.dtype), {"lost": False})
        if facts["lost"]:
            lost.append(name)
            continue
        decoded = np.zeros_like(frame)
        decoded[y0:y1, x0:x1] = received
        cv2.imwrite(str(out / f"{name}.png"), decoded)
    return {"budget_bytes": link.budget / 8.0, "sent_bytes": sent_bytes, "frames_sent": int((choice >= 0).sum()),
            "not_sent": [n for k, n in enumerate(names) if choice[k] < 0], "lost": lost,
            "settings_used": used, "choice": [int(c) for c in choice], "notes": notes}
